//! `reentry mock --run PROGRAM.src` end to end: a drilling program rendered for the true
//! product frame of the simulated cell (no re-entry) drills every work hole where the
//! true arm puts it; with `--reenter` the same program misses by the platform's move.

use krl::render::{Mode, render_drilling, write_files};
use reentry_fixtures::truth::{SimConfig, Truth};
use reentry_metrology::points::read_holes;
use reentry_station::cell::Cell;
use std::path::Path;
use std::process::Command;

fn run(cell: &Path, program: &Path, extra: &[&str]) -> anyhow::Result<serde_json::Value> {
    let out = Command::new(env!("CARGO_BIN_EXE_reentry"))
        .args(["mock", "--json", "--seed", "5", "--cell"])
        .arg(cell)
        .arg("--run")
        .arg(program)
        .args(extra)
        .output()?;
    anyhow::ensure!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(serde_json::from_slice(&out.stdout)?)
}

#[test]
fn a_program_for_the_true_product_drills_at_the_arms_accuracy() -> anyhow::Result<()> {
    let cell_path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../fixtures/data/cell.toml");
    let cell = Cell::load(&cell_path)?;
    let mut sim = SimConfig::from_cell(&cell)?;
    sim.seed = 5;
    let truth = Truth::new(&sim)?;
    let holes = read_holes(&cell.resolve(&cell.compensation.work_holes))?;
    let dir = tempfile::tempdir()?;
    let files = render_drilling(&cell, &holes, &truth.product_in_base(), Mode::Base)?;
    write_files(dir.path(), &files)?;
    let program = dir.path().join(format!("{}.src", cell.krl.program));

    let v = run(&cell_path, &program, &[])?;
    assert_eq!(v["holes"].as_array().map(Vec::len), Some(holes.len()));
    assert!(v["set_base"].is_string(), "the set-base program ran first");
    // The program is exact but for its three decimals (BASE_DATA's 0.0005° at ≤ 4 m:
    // 0.035 mm): what remains is the arm's own error.
    let program_max = v["program_error_mm"]["max"].as_f64().unwrap_or(f64::NAN);
    assert!(program_max < 0.035, "{program_max}");
    for h in v["holes"].as_array().into_iter().flatten() {
        let (e, arm) = (h["error_mm"].as_f64(), h["arm_error_mm"].as_f64());
        let (Some(e), Some(arm)) = (e, arm) else {
            anyhow::bail!("{h}");
        };
        assert!((e - arm).abs() <= program_max + 1e-9, "{h}");
    }

    // The platform moved (1–5 mm, ≤ 0.2°): the unchanged program misses by millimetres.
    let moved = run(&cell_path, &program, &["--reenter", "3"])?;
    let mean = moved["error_mm"]["mean"].as_f64().unwrap_or(f64::NAN);
    assert!(mean > 1.0, "{mean}");
    Ok(())
}
