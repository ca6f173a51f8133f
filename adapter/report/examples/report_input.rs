//! Print the report's input as JSON, built from the files:
//! `cargo run -p reentry-report --example report_input -- STATION [REENTRY [UNCOMPENSATED [CELL]]]`.
//! The golden test's `tests/data/input.json` was made this way from a demo run.

use reentry_report::load::{Sources, from_files};
use std::path::PathBuf;

fn main() -> anyhow::Result<()> {
    let args: Vec<PathBuf> = std::env::args_os().skip(1).map(PathBuf::from).collect();
    let Some(station) = args.first().cloned() else {
        anyhow::bail!("usage: report_input STATION [REENTRY [UNCOMPENSATED [CELL]]]");
    };
    let src = Sources {
        station,
        correction: args.get(1).cloned(),
        uncompensated: args.get(2).cloned(),
        cell: args.get(3).cloned(),
        generated_utc: reentry_station::station::utc_now_rfc3339(),
        commands: vec![],
        trend: None,
    };
    println!("{}", serde_json::to_string_pretty(&from_files(&src)?)?);
    Ok(())
}
