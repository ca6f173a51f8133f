//! `reentry report --station station.json [--correction reentry.json] [--uncompensated
//! FILE] [--history] [--cell FILE] --out report.html [--json]`: one self-contained HTML page
//! (inline SVG and CSS, no script, nothing loaded) with the verdict against the cell's
//! drilling tolerance, the errors beside the paper's, the re-entry correction, the plots
//! and the provenance (`reentry_report`). Written atomically; prints its path and SHA-256.

use anyhow::Context;
use reentry_report::load::{Sources, from_files};
use reentry_report::{Trend, TrendPoint};
use reentry_station::fsutil::write_atomic;
use reentry_station::station::{StationFile, sha256_hex, utc_now_rfc3339};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `report`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// station.json of the initial calibration.
    #[arg(long)]
    pub station: PathBuf,
    /// reentry.json of the compensation to report on.
    #[arg(long)]
    pub correction: Option<PathBuf>,
    /// The validation after the re-entry without compensation (`validate --json` output).
    #[arg(long)]
    pub uncompensated: Option<PathBuf>,
    /// Add the station's trend from the station history.
    #[arg(long)]
    pub history: bool,
    /// The history database (`sqlite://PATH` or `postgres://…`) for `--history`. Default:
    /// env REENTRY_DB, else history.sqlite next to station.json.
    #[arg(long, value_name = "URL", requires = "history")]
    pub db: Option<String>,
    /// The cell file (default: the one station.json's provenance names).
    #[arg(long)]
    pub cell: Option<PathBuf>,
    /// Where to write the page.
    #[arg(long)]
    pub out: PathBuf,
    /// Print the path and digest as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Run `report`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let trend = if a.history { Some(trend_of(&a)?) } else { None };
    let mut commands = produced_by(&a);
    commands.push(format!("{}  # this report", command_line(&a)));
    let src = Sources {
        station: a.station.clone(),
        correction: a.correction.clone(),
        uncompensated: a.uncompensated.clone(),
        cell: a.cell.clone(),
        generated_utc: utc_now_rfc3339(),
        commands,
        trend,
    };
    let sha = write(&src, &a.out)?;
    if a.json {
        let v = serde_json::json!({ "report": a.out.display().to_string(), "sha256": sha });
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("report  {}  (SHA-256 {sha})", a.out.display());
    }
    Ok(ExitCode::SUCCESS)
}

/// The station's trend: its calibrations, compensations and validations in the history
/// (`--db`, else `REENTRY_DB`, else history.sqlite next to station.json), oldest first.
fn trend_of(a: &Args) -> anyhow::Result<Trend> {
    use reentry_history::{Filter, Kind};
    let station = StationFile::load(&a.station)?;
    let url = crate::history_hook::resolve_url(
        a.db.as_deref(),
        &crate::history_hook::dir_of(&a.station),
    )?;
    let mut reg = crate::history_hook::open_to_read(&url).context("--history")?;
    let filter = Filter {
        station: Some(station.cell.clone()),
        since_unix: None,
    };
    let mut records = reg
        .records(&filter)
        .with_context(|| format!("--history: reading {}", reg.describe()))?;
    records.sort_by_key(|r| (r.unix_s().unwrap_or(i64::MIN), r.id));
    let points = records
        .iter()
        .filter_map(|r| {
            let f = &r.figures;
            let label = match r.kind {
                Kind::Calibration => "calibration".to_string(),
                Kind::Compensation => "re-entry".to_string(),
                Kind::Validation => format!(
                    "validation ({})",
                    f.frames.as_deref().unwrap_or("unknown frames")
                ),
                _ => return None,
            };
            Some(TrendPoint {
                utc: r.time_utc.clone(),
                label,
                predicted_95_mm: f.predicted_error_95_mm,
                measured_max_mm: f.validation_max_mm,
            })
        })
        .collect();
    Ok(Trend { points })
}

/// Build the page from `src` and write it atomically to `out`; returns its SHA-256.
pub(crate) fn write(src: &Sources, out: &Path) -> anyhow::Result<String> {
    let input = from_files(src)?;
    let html = reentry_report::render(&input);
    write_atomic(out, html.as_bytes()).with_context(|| format!("writing {}", out.display()))?;
    Ok(sha256_hex(html.as_bytes()))
}

/// The report's own command line, from its arguments.
fn command_line(a: &Args) -> String {
    let mut c = format!("reentry report --station {}", a.station.display());
    for (flag, v) in [
        ("--correction", &a.correction),
        ("--uncompensated", &a.uncompensated),
        ("--cell", &a.cell),
    ] {
        if let Some(p) = v {
            c.push_str(&format!(" {flag} {}", p.display()));
        }
    }
    if a.history {
        c.push_str(" --history");
    }
    if let Some(db) = &a.db {
        // Redacted: a password in the URL never reaches the page.
        let shown = reentry_history::DbUrl::parse(db)
            .map_or_else(|_| "(an invalid URL)".to_string(), |u| u.describe());
        c.push_str(&format!(" --db {shown}"));
    }
    c.push_str(&format!(" --out {}", a.out.display()));
    c
}

/// The commands that wrote the result files, as their provenance records them (the
/// `cell` input and the file's own path); nothing when station.json cannot be read (the
/// report then fails with that file's error).
fn produced_by(a: &Args) -> Vec<String> {
    let Ok(station) = StationFile::load(&a.station) else {
        return vec![];
    };
    let cell = station
        .provenance
        .inputs
        .iter()
        .find(|i| i.role == "cell")
        .map_or_else(|| "CELL".to_string(), |i| i.path.clone());
    let s = a.station.display();
    let mut out = vec![format!(
        "reentry calibrate --cell {cell} --station {s}  # station.json, {} UTC (from its provenance)",
        station.provenance.created_utc
    )];
    if let Some(r) = &a.correction {
        let r = r.display();
        out.push(format!(
            "reentry compensate --cell {cell} --station {s} --out {r}  # reentry.json (from its provenance)"
        ));
        out.push(format!(
            "reentry validate --cell {cell} --station {s} --correction {r}  # its eq. 23 validation, when present"
        ));
    }
    out
}

/// The demo's report: writes `DIR/validation_uncompensated.json` (the validation after the
/// re-entry without compensation, which no other file keeps) and `DIR/report.html` from the
/// demo's files; returns the report's path.
pub(crate) fn demo_report(
    out: &Path,
    cell: &Path,
    seed: u64,
    uncompensated: &reentry_station::station::Validation,
) -> anyhow::Result<PathBuf> {
    let unc = out.join("validation_uncompensated.json");
    reentry_station::fsutil::write_json_atomic(&unc, uncompensated)?;
    let a = Args {
        station: out.join("station.json"),
        correction: Some(out.join("reentry.json")),
        uncompensated: Some(unc),
        history: false,
        db: None,
        cell: Some(cell.to_path_buf()),
        out: out.join("report.html"),
        json: false,
    };
    let src = Sources {
        station: a.station.clone(),
        correction: a.correction.clone(),
        uncompensated: a.uncompensated.clone(),
        cell: a.cell.clone(),
        generated_utc: utc_now_rfc3339(),
        commands: vec![
            format!(
                "reentry demo --seed {seed} --out {}  # wrote every file above",
                out.display()
            ),
            format!("{}  # this report, again", command_line(&a)),
        ],
        trend: None,
    };
    write(&src, &a.out)?;
    Ok(a.out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(dir: &Path, history: bool) -> Args {
        Args {
            station: dir.join("station.json"),
            correction: None,
            uncompensated: None,
            history,
            db: None,
            cell: None,
            out: dir.join("report.html"),
            json: false,
        }
    }

    #[test]
    fn history_of_a_missing_station_names_it_and_writes_nothing() -> anyhow::Result<()> {
        let dir = tempfile::tempdir()?;
        let e = run(args(dir.path(), true))
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.contains("station.json"), "{e}");
        assert!(!dir.path().join("report.html").exists());
        assert!(!dir.path().join("history.sqlite").exists());
        Ok(())
    }

    #[test]
    fn a_bad_station_file_is_named_and_nothing_is_written() -> anyhow::Result<()> {
        let dir = tempfile::tempdir()?;
        let a = args(dir.path(), false);
        let e = run(a).map(|_| ()).unwrap_err().to_string();
        assert!(e.contains("station.json"), "{e}");
        std::fs::write(dir.path().join("station.json"), "{\"cell\": 3}")?;
        let e = run(args(dir.path(), false))
            .map(|_| ())
            .unwrap_err()
            .to_string();
        assert!(e.contains("station.json:1"), "{e}");
        assert!(!dir.path().join("report.html").exists());
        Ok(())
    }
}
