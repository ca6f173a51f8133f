//! `reentry cell-check --cell FILE [--json]`: parse a cell file, report the first problem
//! with file, line and field (a value outside its physical range included), or print the
//! cell with every default filled in, followed by the range of every numeric key (as TOML
//! comments; `--json` prints the cell only).

use anyhow::Context;
use reentry_station::cell::{Cell, RANGES};
use std::path::PathBuf;
use std::process::ExitCode;

/// Arguments of `cell-check`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The cell file (TOML).
    #[arg(long)]
    pub cell: PathBuf,
    /// Print the resolved cell as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `cell-check`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cell = Cell::load(&a.cell)?;
    if a.json {
        println!(
            "{}",
            serde_json::to_string_pretty(&cell).context("serialising cell")?
        );
    } else {
        let text = toml::to_string_pretty(&cell).context("serialising cell")?;
        println!("# {} — all defaults filled in\n{text}", a.cell.display());
        println!("# Allowed ranges (a value outside one is refused):");
        for r in RANGES {
            println!("#   {:<34} {r}", r.key);
        }
        println!(
            "#   {:<34} 4 (#IPO_FAST) or 12 (#IPO) ms\n#   {:<34} within the KR 500 R2830's joint limits",
            "controller.rsi_cycle_ms", "calibration.home, *_sweep angles"
        );
        println!(
            "#   {:<34} \"tracked\", \"cad\" or \"differential\"",
            "compensation.method"
        );
    }
    Ok(ExitCode::SUCCESS)
}
