//! `reentry calibrate --cell FILE [--station PATH] [--poses N] [--seed N] [--fresh]
//! [--json]`: the initial calibration against the cell's controller and tracker (A1 and A2
//! sweeps, product features), then validation at N poses (paper eq. 22) and the rehearsal
//! (the scanner scans the reference holes once, for the compensation's honest predicted
//! error; `--no-rehearsal` skips it) → station.json. Before anything moves, the
//! controller's `TOOL_DATA[controller.tool]` is checked against the cell's `tool`: a
//! different tool refuses the run unless `controller.set_tool = true` (then it is written
//! once and the output says so).
//!
//! Also holds what the workflow commands share: the indicatif progress bars, the tokio
//! runtime, the frame and statistics formatting.

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use reentry_kinematics::frames::Kuka;
use reentry_station::cell::Cell;
use reentry_station::station::{StationFile, Stats};
use reentry_station::workflow::Progress;
use reentry_station::workflow::run::{
    Devices, Instruments, StageOptions, ToolReport, journal_path, run_calibrate,
};
use serde_json::json;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Mutex;

/// Arguments of `calibrate`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The cell file (TOML).
    #[arg(long)]
    pub cell: PathBuf,
    /// Where to write station.json.
    #[arg(long, default_value = "station.json")]
    pub station: PathBuf,
    /// Validation poses (default: the cell's `calibration.validation_poses`; 0: none).
    #[arg(long)]
    pub poses: Option<usize>,
    /// Seed of the validation poses (default: the cell's `calibration.validation_seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Discard the journal of an interrupted run instead of resuming it.
    #[arg(long)]
    pub fresh: bool,
    /// Skip the rehearsal (the scan of the reference holes after the validation; needs the
    /// scanner): compensations of this station then predict from the fit alone. Refused
    /// with `compensation.method` `tracked` (the default) or `differential`, which need it.
    #[arg(long)]
    pub no_rehearsal: bool,
    /// Print the result as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Station history (`--db`, `--no-history`).
    #[command(flatten)]
    pub history: crate::history_hook::HistoryArgs,
}

/// Run `calibrate`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let cell = Cell::load(&a.cell)?;
    let poses = checked_poses(&cell, a.poses, true)?;
    let seed = a.seed.unwrap_or(cell.calibration.validation_seed);
    let opts = StageOptions {
        cell_file: a.cell.clone(),
        fresh: a.fresh,
    };
    check_result_path(&a.station, "--station")?;
    // Opened after the checks: a refused stage creates no database file either.
    let mut history = crate::history_hook::History::open(&a.history, &a.station, &a.cell)?;
    note_resume(&journal_path(&a.station, "calibrate"), a.fresh);
    let bars = Bars::new(a.json);
    let (station, tool) = runtime()?.block_on(async {
        let mut dev = Devices::connect(
            &cell,
            Instruments {
                tracker: true,
                scanner: !a.no_rehearsal,
            },
        )
        .await?;
        let s = run_calibrate(&cell, &opts, &a.station, poses, seed, &mut dev, &bars).await?;
        anyhow::Ok((s, dev.tool_report().cloned()))
    })?;
    history.record(|h| Ok(vec![h.calibration(&station, &a.station)?]))?;
    if a.json {
        let mut out = station_json(&station, &a.station);
        out["tool"] = serde_json::to_value(&tool)?;
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print_station(&station, &a.station);
        print_tool(tool.as_ref());
    }
    Ok(ExitCode::SUCCESS)
}

/// The number of validation poses (`--poses`, else the cell's
/// `calibration.validation_poses`), checked before anything moves: each pose is a distinct
/// work hole, so it is at most their number (0 only where `zero_ok`: no validation).
pub(crate) fn checked_poses(
    cell: &Cell,
    asked: Option<usize>,
    zero_ok: bool,
) -> anyhow::Result<usize> {
    let (n, what) = match asked {
        Some(n) => (n, "--poses"),
        None => (
            cell.calibration.validation_poses,
            "calibration.validation_poses",
        ),
    };
    let work = cell.resolve(&cell.compensation.work_holes);
    let holes = reentry_metrology::points::read_holes(&work)?.len();
    if n > holes || (n == 0 && !zero_ok) {
        anyhow::bail!(
            "{what} {n}: must be {} to {holes}, the number of work holes in {} (each pose is one of them)",
            u8::from(!zero_ok),
            work.display()
        );
    }
    Ok(n)
}

/// A result file path (`--out`, `--station`) checked before anything moves: not a folder,
/// and its folder is not a file.
pub(crate) fn check_result_path(path: &Path, flag: &str) -> anyhow::Result<()> {
    if path.is_dir() {
        anyhow::bail!(
            "{flag} {}: is a folder; give the result file's path (e.g. {})",
            path.display(),
            path.join("result.json").display()
        );
    }
    if let Some(d) = path
        .parent()
        .filter(|d| !d.as_os_str().is_empty() && d.exists() && !d.is_dir())
    {
        anyhow::bail!(
            "{flag} {}: {} is a file, not a folder",
            path.display(),
            d.display()
        );
    }
    if path.file_name().is_none() {
        anyhow::bail!("{flag} {}: not a file path", path.display());
    }
    Ok(())
}

/// The summary of a station as JSON.
pub(crate) fn station_json(s: &StationFile, path: &Path) -> serde_json::Value {
    json!({
        "station": path.display().to_string(),
        "base_in_tracker": s.base_in_tracker.kuka,
        "product_in_base": s.product_in_base.kuka,
        "product_rms_mm": s.product_rms_mm,
        "a1_circle": s.a1_circle,
        "a2_circle": s.a2_circle,
        "validation": s.validation,
        "rehearsal_scans": s.rehearsal.as_ref().map_or(0, |r| r.scans.len()),
        "method": s.method,
        "hand_eye_mm": s.tracked.as_ref().map(|t| t.hand_eye.offset_mm),
    })
}

/// The summary table of a station.
pub(crate) fn print_station(s: &StationFile, path: &Path) {
    println!("station.json        {}", path.display());
    println!("base in tracker     {}", kuka(&s.base_in_tracker.kuka));
    println!("product in tracker  {}", kuka(&s.product_in_tracker.kuka));
    println!("product in base     {}", kuka(&s.product_in_base.kuka));
    println!(
        "A1 circle           radius {:.3} mm, rms {:.4} mm, arc {:.1}°",
        s.a1_circle.radius, s.a1_circle.rms_mm, s.a1_circle.arc_deg
    );
    println!(
        "A2 circle           radius {:.3} mm, rms {:.4} mm, arc {:.1}°",
        s.a2_circle.radius, s.a2_circle.rms_mm, s.a2_circle.arc_deg
    );
    let outliers: Vec<&str> = s
        .product_residuals
        .iter()
        .filter(|r| r.outlier)
        .map(|r| r.name.as_str())
        .collect();
    println!(
        "product fit         rms {:.4} mm over {} features{}",
        s.product_rms_mm,
        s.product_residuals.len(),
        if outliers.is_empty() {
            String::new()
        } else {
            format!(", outliers: {}", outliers.join(" "))
        }
    );
    if let Some(v) = &s.validation {
        println!(
            "validation (eq. 22) {} over {} poses",
            stats(&v.error_mm),
            v.errors_mm.len()
        );
    }
    match &s.rehearsal {
        Some(r) => println!(
            "rehearsal           {} reference holes scanned, {} error vectors",
            r.scans.len(),
            r.validation.len()
        ),
        None => println!("rehearsal           none: compensations predict from the fit alone"),
    }
    match &s.tracked {
        Some(t) => {
            let d = t.hand_eye.offset_mm;
            println!(
                "method              {}: {} holes by hole adapter, hand-eye offset ({:.3}, {:.3}, {:.3}) mm, scatter {:.3} mm over {} scans",
                s.method,
                t.holes.len(),
                d[0],
                d[1],
                d[2],
                t.hand_eye.rms_mm,
                t.hand_eye.scans
            );
        }
        None => println!("method              {}", s.method),
    }
}

/// What the stage did about the controller's tool.
pub(crate) fn print_tool(t: Option<&ToolReport>) {
    if let Some(t) = t {
        println!("tool                {}", t.summary());
    }
}

/// `X … Y … Z … A … B … C …`.
pub(crate) fn kuka(k: &Kuka) -> String {
    format!(
        "X {:.3} Y {:.3} Z {:.3} A {:.4} B {:.4} C {:.4}",
        k.x, k.y, k.z, k.a, k.b, k.c
    )
}

/// `mean … / max … mm`.
pub(crate) fn stats(s: &Stats) -> String {
    format!("mean {:.4} / max {:.4} mm", s.mean, s.max)
}

/// Tell the operator a journal will be resumed.
pub(crate) fn note_resume(journal: &Path, fresh: bool) {
    if !fresh && journal.exists() {
        eprintln!(
            "resuming the interrupted run journalled in {} (--fresh to start over)",
            journal.display()
        );
    }
}

/// The tokio runtime of a command.
pub(crate) fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("starting the tokio runtime")
}

/// Progress bars on stderr (hidden when stderr is not a terminal or with `--json`).
pub(crate) struct Bars {
    bar: Mutex<Option<ProgressBar>>,
    hidden: bool,
}

impl Bars {
    /// Bars, hidden when `hidden`.
    pub(crate) fn new(hidden: bool) -> Self {
        Self {
            bar: Mutex::new(None),
            hidden,
        }
    }

    fn with(&self, f: impl FnOnce(&mut Option<ProgressBar>)) {
        f(&mut self.bar.lock().unwrap_or_else(|e| e.into_inner()));
    }
}

impl Progress for Bars {
    fn begin(&self, stage: &str, total: usize) {
        tracing::info!(stage, total, "stage starts");
        let bar = if self.hidden {
            ProgressBar::hidden()
        } else {
            ProgressBar::new(total as u64)
        };
        let style = ProgressStyle::with_template("{prefix:>22} [{bar:30}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> ");
        bar.set_style(style);
        bar.set_prefix(stage.to_string());
        self.with(|b| *b = Some(bar));
    }

    fn step(&self, name: &str, resumed: bool) {
        tracing::debug!(name, resumed, "measured");
        self.with(|b| {
            if let Some(b) = b {
                b.set_message(if resumed {
                    format!("{name} (from journal)")
                } else {
                    name.to_string()
                });
                b.inc(1);
            }
        });
    }

    fn end(&self) {
        self.with(|b| {
            if let Some(b) = b.take() {
                b.finish_and_clear();
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::super::{Cli, Command};
    use clap::Parser;

    #[test]
    fn parses_the_workflow_commands() {
        let c = Cli::try_parse_from(["reentry", "calibrate", "--cell", "c.toml", "--poses", "7"]);
        assert!(matches!(
            c.map(|c| c.command),
            Ok(Command::Calibrate(super::Args {
                poses: Some(7),
                fresh: false,
                ..
            }))
        ));
        let c = Cli::try_parse_from([
            "reentry",
            "compensate",
            "--cell",
            "c.toml",
            "--station",
            "s.json",
            "--force",
        ]);
        assert!(matches!(
            c.map(|c| c.command),
            Ok(Command::Compensate(super::super::compensate::Args {
                force: true,
                ..
            }))
        ));
        let c = Cli::try_parse_from([
            "reentry",
            "validate",
            "--cell",
            "c.toml",
            "--station",
            "s.json",
        ]);
        assert!(matches!(
            c.map(|c| c.command),
            Ok(Command::Validate(super::super::validate::Args {
                correction: None,
                ..
            }))
        ));
        let c = Cli::try_parse_from(["reentry", "demo", "--seed", "3", "--json"]);
        assert!(matches!(
            c.map(|c| c.command),
            Ok(Command::Demo(super::super::demo::Args {
                seed: 3,
                json: true,
                ..
            }))
        ));
        // compensate needs the station.
        let e = Cli::try_parse_from(["reentry", "compensate", "--cell", "c.toml"]);
        assert_eq!(e.map(|_| ()).map_err(|e| e.exit_code()), Err(2));
    }
}
