//! `reentry mock --cell FILE --run PROGRAM.src [--holes FILE] [--reenter SEED] [--seed N]
//! [--json]`: execute a generated drilling program on the simulated cell instead of
//! serving it, and report per hole where the TRUE TCP went against the TRUE hole.
//!
//! The program's files are those `reentry krl` writes beside it (`PROGRAM.src/.dat`, its
//! modules and set-base program: every `.src`/`.dat` named `PROGRAM` or `PROGRAM_…`).
//! The controller state is what the cell's controller would have: `TOOL_DATA[controller.
//! tool]` = the cell's tool, `BASE_DATA[controller.base]` set by the set-base program
//! when there is one (run first, as the operator does after a re-entry). The truth is the
//! cell's `[sim]` (seed from `--seed`), moved by one platform re-entry when `--reenter`
//! gives its seed (the same seed as the interactive `reenter SEED`). The holes (default:
//! the cell's work holes) give each hole's true place: the true product in the current
//! base times its {P} coordinates. What runs where is `reentry_fixtures::krl_host`.

use super::mock::Args;
use anyhow::Context;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use reentry_fixtures::krl_host::{DrillOptions, program_sources, run_drilling};
use reentry_fixtures::truth::{SimConfig, Truth};
use reentry_metrology::points::read_holes;
use reentry_station::cell::Cell;
use std::io::Write;
use std::path::Path;
use std::process::ExitCode;

/// Run `program` (a `.src` path) on the simulated cell and print the report.
pub fn run(a: &Args, cell: &Cell, sim: &SimConfig, program: &Path) -> anyhow::Result<ExitCode> {
    let stem = program
        .file_stem()
        .and_then(|s| s.to_str())
        .filter(|_| {
            program
                .extension()
                .is_some_and(|e| e.eq_ignore_ascii_case("src"))
        })
        .with_context(|| format!("{}: not a .src file", program.display()))?;
    if !program.is_file() {
        anyhow::bail!(
            "--run {}: no such file (give the .src that `reentry krl` wrote)",
            program.display()
        );
    }
    let dir = match program.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let sources =
        program_sources(dir, stem).with_context(|| format!("reading {}", dir.display()))?;
    let holes_path = match &a.holes {
        Some(h) => h.clone(),
        None => cell.resolve(&cell.compensation.work_holes),
    };
    let holes = read_holes(&holes_path)?;
    let mut truth = Truth::new(sim).context("the cell's [sim] table")?;
    if let Some(seed) = a.reenter {
        truth.reenter(&mut ChaCha8Rng::seed_from_u64(seed));
    }
    let report = run_drilling(
        &sources,
        stem,
        cell,
        &truth,
        &holes,
        &DrillOptions::default(),
    )?;
    // Written, not printed: a closed pipe (`| head`) is an error, not a panic.
    let mut out = std::io::stdout().lock();
    if a.json {
        writeln!(out, "{}", serde_json::to_string_pretty(&report)?)?;
        return Ok(ExitCode::SUCCESS);
    }
    writeln!(
        out,
        "{} on the simulated cell (sim seed {}, {}): {} motions, {} holes{}",
        report.program,
        sim.seed,
        a.reenter.map_or_else(
            || "no re-entry".to_string(),
            |s| format!("re-entry seed {s}")
        ),
        report.motions,
        report.holes.len(),
        report
            .set_base
            .as_ref()
            .map_or_else(String::new, |s| format!(", BASE_DATA set by {s}"))
    )?;
    writeln!(
        out,
        "{:<16} {:<22} {:>10} {:>10} {:>10}",
        "hole", "statement", "error mm", "arm mm", "program mm"
    )?;
    for h in &report.holes {
        writeln!(
            out,
            "{:<16} {:<22} {:>10.4} {:>10.4} {:>10.4}",
            h.name, h.statement, h.error_mm, h.arm_error_mm, h.program_error_mm
        )?;
    }
    for (what, m) in [
        ("true TCP vs true hole (mm)", &report.error_mm),
        ("  arm: true vs nominal TCP (mm)", &report.arm_error_mm),
        (
            "  program: nominal TCP vs true hole (mm)",
            &report.program_error_mm,
        ),
    ] {
        writeln!(out, "{what:<40} mean {:>8.4}  max {:>8.4}", m.mean, m.max)?;
    }
    Ok(ExitCode::SUCCESS)
}
