//! `reentry krl-run PROGRAM.src|PROGRAM.sub [--cycles N] [--cell FILE] [--json]`: run any
//! KRL program (its main routine, with the `.src`/`.dat`/`.sub` files beside it) on the
//! nominal arm and print the motion trace, axes and TCP per motion (`--json`:
//! `{"trace": [...], "warnings": [...], "error": …}`). A submit program (`.sub`) runs its
//! cycle LOOP `--cycles` times (default 10) instead of forever. A program inside a
//! controller backup's `R1` folder is loaded with every KRL file under `R1`.
//! A run-time error stops the run and is printed with its file:line (exit 1). The cell
//! gives the tool (`TOOL_DATA[controller.tool]`); without one the default cell is used.
//! `mock --run` stays the command for drilling programs with the per-hole report.

use reentry_fixtures::krl_host::{krl_files, run_krl};
use reentry_station::cell::Cell;
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `krl-run`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The program's `.src` file (or a submit program's `.sub`).
    pub program: PathBuf,
    /// Cycles of a submit program's LOOP (`.sub` only).
    #[arg(long, default_value_t = 10)]
    pub cycles: u64,
    /// The cell file (TOML), for the tool.
    #[arg(long)]
    pub cell: Option<PathBuf>,
    /// Print the trace as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `krl-run`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cell = match &a.cell {
        Some(p) => Cell::load(p)?,
        None => Cell::default(),
    };
    let dir = a
        .program
        .parent()
        .map(|d| {
            if d.as_os_str().is_empty() {
                PathBuf::from(".")
            } else {
                d.to_path_buf()
            }
        })
        .unwrap_or_else(|| PathBuf::from("."));
    if !a.program.is_file() {
        anyhow::bail!("{}: no such file", a.program.display());
    }
    // In a controller backup (`KRC/R1/...`) every file of R1 is loaded, as the
    // controller holds them all ($config.dat in System, programs in Program).
    let root = dir
        .ancestors()
        .find(|d| d.file_name().is_some_and(|n| n.eq_ignore_ascii_case("R1")))
        .map_or(dir.clone(), std::path::Path::to_path_buf);
    let files = krl_files(&[root])?;
    let mut sources = Vec::with_capacity(files.len());
    for f in &files {
        let bytes = std::fs::read(f)?;
        let bytes = bytes.strip_prefix(b"\xef\xbb\xbf").unwrap_or(&bytes);
        let name = f
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        sources.push(reentry_fixtures::krl_host::source(name, bytes));
    }
    let main = a
        .program
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let submit = a
        .program
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("sub"));
    let run = run_krl(&sources, &main, &cell, submit.then_some(a.cycles))
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    let (trace, error) = (&run.trace, &run.error);
    for w in &run.warnings {
        eprintln!(
            "{}:{}: warning: {}",
            w.location.file, w.location.line, w.message
        );
    }
    if a.json {
        let v = serde_json::json!({
            "trace": trace,
            "warnings": run.warnings.iter().map(ToString::to_string).collect::<Vec<_>>(),
            "error": error.as_ref().map(|e| e.to_string()),
        });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        for t in trace {
            println!(
                "{}:{} {:<4} A1..A6 {:9.3} {:9.3} {:9.3} {:9.3} {:9.3} {:9.3}  TCP X {:9.3} Y {:9.3} Z {:9.3} A {:8.3} B {:8.3} C {:8.3}{}",
                t.file,
                t.line,
                t.kind,
                t.axes[0],
                t.axes[1],
                t.axes[2],
                t.axes[3],
                t.axes[4],
                t.axes[5],
                t.tcp[0],
                t.tcp[1],
                t.tcp[2],
                t.tcp[3],
                t.tcp[4],
                t.tcp[5],
                if t.rsi { " RSI" } else { "" }
            );
        }
        println!("{} motions", trace.len());
    }
    match error {
        Some(e) => {
            eprintln!("{e}");
            Ok(ExitCode::FAILURE)
        }
        None => Ok(ExitCode::SUCCESS),
    }
}
