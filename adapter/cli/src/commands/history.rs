//! `reentry history [--db URL] [--station NAME] [--since DATE] [--json] [--svg FILE]`: the
//! station history — per station the calibrations, the re-entries (ΔT translation and
//! rotation, the compensated validation) and the programs generated — and its alarms
//! (docking outlier, drift, calibration due, programs from a superseded correction), each
//! naming the record it comes from. `--json` prints `{"records": [...], "alarms": [...]}`;
//! `--svg FILE` writes ΔT per re-entry for each station (FILE, or FILE-STATION.svg when
//! there are several stations). Alarms are judged over each station's whole history;
//! `--since` only limits what is shown. Without `--db` (and `REENTRY_DB`) it reads
//! ./history.sqlite. See docs/history.md.

use crate::history_hook::resolve_url;
use anyhow::{Context, bail};
use reentry_history::report::{Report, svgs, text};
use reentry_history::{AlarmOptions, Filter, alarms};
use reentry_station::station::{parse_rfc3339, unix_now};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// Arguments of `history`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// History database: `sqlite://PATH` or `postgres://…` (default: env REENTRY_DB, else
    /// ./history.sqlite).
    #[arg(long, value_name = "URL")]
    pub db: Option<String>,
    /// Only this station (the cell file's `name`).
    #[arg(long)]
    pub station: Option<String>,
    /// Only records from this UTC date or time on (`YYYY-MM-DD` or `YYYY-MM-DDTHH:MM:SSZ`).
    #[arg(long, value_name = "DATE")]
    pub since: Option<String>,
    /// Validation tolerance in mm (default: what each compensation promised — the
    /// calibration's validation max plus the predicted 95 % error).
    #[arg(long, value_name = "MM")]
    pub tolerance_mm: Option<f64>,
    /// A calibration older than this many days is due.
    #[arg(long, value_name = "DAYS", default_value_t = 90.0)]
    pub calibration_max_age_days: f64,
    /// Re-entries the drift trend is fitted over.
    #[arg(long, value_name = "N", default_value_t = 8)]
    pub drift_window: usize,
    /// Write an SVG of ΔT per re-entry for each station.
    #[arg(long, value_name = "FILE")]
    pub svg: Option<PathBuf>,
    /// Print `{"records": [...], "alarms": [...]}`.
    #[arg(long)]
    pub json: bool,
}

/// The Unix time of `--since`.
fn since_unix(s: &str) -> anyhow::Result<i64> {
    let full = if s.len() == 10 {
        format!("{s}T00:00:00Z")
    } else {
        s.to_string()
    };
    parse_rfc3339(&full)
        .and_then(|t| i64::try_from(t).ok())
        .with_context(|| format!("--since {s:?}: expected YYYY-MM-DD or YYYY-MM-DDTHH:MM:SSZ"))
}

fn options(a: &Args) -> anyhow::Result<AlarmOptions> {
    if let Some(t) = a
        .tolerance_mm
        .filter(|t| !(t.is_finite() && *t > 0.0 && *t <= 100.0))
    {
        bail!("--tolerance-mm must be in (0, 100] mm, got {t}");
    }
    let d = a.calibration_max_age_days;
    if !(d.is_finite() && d > 0.0 && d <= 3650.0) {
        bail!("--calibration-max-age-days must be in (0, 3650], got {d}");
    }
    if !(4..=1000).contains(&a.drift_window) {
        bail!("--drift-window must be 4 … 1000, got {}", a.drift_window);
    }
    Ok(AlarmOptions {
        tolerance_mm: a.tolerance_mm,
        calibration_max_age_days: d,
        drift_window: a.drift_window,
        ..AlarmOptions::at(i64::try_from(unix_now()).unwrap_or(i64::MAX))
    })
}

/// Where the SVG of `station` goes.
fn svg_path(file: &Path, station: &str, several: bool) -> PathBuf {
    if !several {
        return file.to_path_buf();
    }
    let stem = file
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into());
    let safe: String = station
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                c
            } else {
                '_'
            }
        })
        .collect();
    file.with_file_name(format!("{stem}-{safe}.svg"))
}

/// Run `history`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let opts = options(&a)?;
    let since = a.since.as_deref().map(since_unix).transpose()?;
    let url = resolve_url(a.db.as_deref(), Path::new("."))?;
    let mut reg = crate::history_hook::open_to_read(&url)?;
    // Alarms need each station's whole history; --since only limits what is shown.
    let all = reg.records(&Filter {
        station: a.station.clone(),
        since_unix: None,
    })?;
    let all_alarms = alarms(&all, &opts);
    let shown: Vec<_> = match since {
        Some(t) => all
            .into_iter()
            .filter(|r| r.unix_s().is_ok_and(|u| u >= t))
            .collect(),
        None => all,
    };
    let alarms: Vec<_> = all_alarms
        .into_iter()
        .filter(|al| shown.iter().any(|r| r.id == al.record))
        .collect();
    if let Some(file) = &a.svg {
        let plots = svgs(&shown);
        for (station, svg) in &plots {
            let p = svg_path(file, station, plots.len() > 1);
            reentry_station::fsutil::write_atomic(&p, svg.as_bytes())?;
            if !a.json {
                println!("ΔT of station {station} → {}", p.display());
            }
        }
    }
    if a.json {
        let report = Report {
            records: &shown,
            alarms: &alarms,
        };
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        print!("{}", text(&shown, &alarms));
    }
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn since_takes_a_date_or_a_time() {
        assert_eq!(since_unix("1970-01-02").ok(), Some(86_400));
        assert_eq!(since_unix("1970-01-01T00:01:00Z").ok(), Some(60));
        assert!(since_unix("yesterday").is_err());
    }

    #[test]
    fn svg_names_per_station() {
        let f = Path::new("out/dt.svg");
        assert_eq!(svg_path(f, "A 1", false), PathBuf::from("out/dt.svg"));
        assert_eq!(svg_path(f, "A 1", true), PathBuf::from("out/dt-A_1.svg"));
    }
}
