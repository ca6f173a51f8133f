//! What `reentry history` prints: a table per station (calibrations; re-entries with ΔT
//! and their compensated validation; programs generated), the alarms, the `--json` form
//! and an SVG of ΔT over time per station.

use crate::{Alarm, Kind, Record};
use reentry_station::plot::{PALETTE, Plot, Series};
use serde::Serialize;
use std::collections::BTreeMap;
use std::fmt::Write as _;

/// `--json`: `{"records": [...], "alarms": [...]}`.
#[derive(Debug, Serialize)]
pub struct Report<'a> {
    /// The records, oldest first.
    pub records: &'a [Record],
    /// Their alarms.
    pub alarms: &'a [Alarm],
}

fn by_station(records: &[Record]) -> BTreeMap<&str, Vec<&Record>> {
    let mut m: BTreeMap<&str, Vec<&Record>> = BTreeMap::new();
    for r in records {
        m.entry(r.station.as_str()).or_default().push(r);
    }
    m
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(|| "—".into(), |v| format!("{v:.digits$}"))
}

/// The compensated validation of a compensation (same correction, later).
fn validation_of<'a>(rs: &[&'a Record], comp: &Record) -> Option<&'a Record> {
    let key = comp.figures.correction_key.as_deref()?;
    rs.iter().copied().rfind(|r| {
        r.kind == Kind::Validation
            && r.figures.frames.as_deref() == Some("compensated")
            && r.figures.correction_key.as_deref() == Some(key)
    })
}

/// The text tables and alarms.
pub fn text(records: &[Record], alarms: &[Alarm]) -> String {
    let mut s = String::new();
    if records.is_empty() {
        s.push_str("no records\n");
    }
    for (station, rs) in by_station(records) {
        let _ = writeln!(s, "station {station}");
        let _ = writeln!(s, "  calibrations");
        let _ = writeln!(
            s,
            "    {:>5}  {:<20}  {:>9}  {:>9}  {:<}",
            "id", "time (UTC)", "val mean", "val max", "host"
        );
        for r in rs.iter().filter(|r| r.kind == Kind::Calibration) {
            let f = &r.figures;
            let _ = writeln!(
                s,
                "    {:>5}  {:<20}  {:>9}  {:>9}  {}",
                r.id,
                r.time_utc,
                opt(f.validation_mean_mm, 4),
                opt(f.validation_max_mm, 4),
                r.host
            );
        }
        let _ = writeln!(s, "  re-entries");
        let _ = writeln!(
            s,
            "    {:>5}  {:<20}  {:>9}  {:>9}  {:>9}  {:>9}  {:<}",
            "id", "time (UTC)", "ΔT mm", "ΔT °", "pred 95", "val max", "removed"
        );
        for r in rs.iter().filter(|r| r.kind == Kind::Compensation) {
            let f = &r.figures;
            let v = validation_of(&rs, r).and_then(|v| v.figures.validation_max_mm);
            let _ = writeln!(
                s,
                "    {:>5}  {:<20}  {:>9}  {:>9}  {:>9}  {:>9}  {}",
                r.id,
                r.time_utc,
                opt(f.translation_mm, 3),
                opt(f.rotation_deg, 4),
                opt(f.predicted_error_95_mm, 4),
                opt(v, 4),
                f.removed.join(" ")
            );
        }
        let _ = writeln!(s, "  programs");
        let _ = writeln!(
            s,
            "    {:>5}  {:<20}  {:<16}  {:<}",
            "id", "time (UTC)", "kind", "from"
        );
        for r in rs
            .iter()
            .filter(|r| matches!(r.kind, Kind::Krl | Kind::ControllerFiles | Kind::Stream))
        {
            let from = match r.figures.correction_key.as_deref() {
                Some(key) => rs
                    .iter()
                    .rfind(|c| {
                        c.kind == Kind::Compensation
                            && c.figures.correction_key.as_deref() == Some(key)
                    })
                    .map_or_else(
                        || "a correction not in this history".to_string(),
                        |c| format!("correction of record {}", c.id),
                    ),
                None if r.kind == Kind::ControllerFiles => "cell file".into(),
                None => "calibrated B_T_P (no correction)".into(),
            };
            let _ = writeln!(
                s,
                "    {:>5}  {:<20}  {:<16}  {from}",
                r.id,
                r.time_utc,
                r.kind.as_str()
            );
        }
    }
    let _ = writeln!(s, "alarms: {}", alarms.len());
    for a in alarms {
        let _ = writeln!(s, "  record {:>5}  {}", a.record, a.message);
    }
    s
}

/// The SVG of ΔT over time of each station: |ΔT translation| and the compensated
/// validation max (mm) per re-entry, oldest first.
pub fn svgs(records: &[Record]) -> Vec<(String, String)> {
    by_station(records)
        .into_iter()
        .filter_map(|(station, rs)| {
            let comps: Vec<&Record> = rs
                .iter()
                .copied()
                .filter(|r| r.kind == Kind::Compensation)
                .collect();
            let (first, last) = (comps.first()?, comps.last()?);
            let t: Vec<f64> = comps
                .iter()
                .map(|r| r.figures.translation_mm.unwrap_or(f64::NAN))
                .collect();
            let v: Vec<f64> = comps
                .iter()
                .map(|r| {
                    validation_of(&rs, r)
                        .and_then(|v| v.figures.validation_max_mm)
                        .unwrap_or(f64::NAN)
                })
                .collect();
            let mut series = vec![Series {
                label: "|ΔT| translation (mm)".into(),
                values: t,
                colour: PALETTE[0].into(),
            }];
            if v.iter().any(|x| x.is_finite()) {
                series.push(Series {
                    label: "compensated validation max (mm)".into(),
                    values: v,
                    colour: PALETTE[1].into(),
                });
            }
            let plot = Plot {
                title: format!("Station {station}: ΔT per re-entry"),
                x_label: format!("re-entry ({} … {})", first.time_utc, last.time_utc),
                y_label: "mm".into(),
                series,
                lines: Vec::new(),
            };
            Some((station.to_string(), plot.to_svg()))
        })
        .collect()
}
