//! Alarms read from the history (sans-IO: records in, alarms out).
//!
//! - **Docking outlier**: a compensation whose ΔT component is beyond the station's usual
//!   spread: robust z = (x − median) / s over the station's earlier compensations, with
//!   s = max(1.4826·MAD, σ of this ΔT component from its covariance) — the MAD-based
//!   modified z-score (Iglewicz & Hoaglin: |z| > 3.5 is an outlier), floored by the
//!   measurement's own noise so identical dockings do not make every tiny change an
//!   outlier. Over few records the MAD is itself uncertain, so the limit grows as the
//!   history shrinks: it is the quantile, at a false-alarm probability `outlier_alpha`
//!   per re-entry over the six components, of a t distribution with ν = n / 2.72 (the
//!   MAD's relative variance, 1.36 / n, matched to a χ²_ν scale) times √(1 + π / 2n) (the
//!   median's own spread), and at least `z_limit`. `normal_dockings_rarely_alarm` measures
//!   the resulting rate on Gaussian dockings. Needs `min_history` earlier compensations
//!   (at most the last `max_history` count).
//! - **Drift**: a least-squares trend over the last `drift_window` compensations of a
//!   station, in a ΔT translation component or in the compensated validation max: the
//!   slope's t² beyond the F(1, n − 2) quantile at `drift_confidence`, and the change over
//!   the window beyond 3σ of the quantity's noise (ΔT: its covariance; validation: the
//!   residual scatter).
//! - **Calibration due**: the station's latest calibration older than
//!   `calibration_max_age_days`; or a compensated validation whose max exceeds the
//!   tolerance: `tolerance_mm` if given, else what the compensation promised — the
//!   calibration's validation max (eq. 22) plus the compensation's predicted 95 % error.
//! - **Superseded correction**: programs (`krl`, `stream`) from a correction that a newer
//!   compensation of the station had replaced when they were generated; and the station's
//!   latest programs when a newer re-entry has replaced their correction since.

use crate::{Kind, Record};
use reentry_metrology::geometry::stats::f_quantile;
use serde::Serialize;
use std::collections::BTreeMap;

/// The kinds of alarm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum AlarmKind {
    /// ΔT beyond the station's usual spread.
    DockingOutlier,
    /// A trend in ΔT or in the validation error.
    Drift,
    /// The calibration is old, or a validation is beyond tolerance.
    CalibrationDue,
    /// Programs from a superseded correction.
    SupersededCorrection,
}

/// One alarm.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Alarm {
    /// What kind.
    pub kind: AlarmKind,
    /// Id of the record it comes from.
    pub record: i64,
    /// The station.
    pub station: String,
    /// One line for the operator.
    pub message: String,
}

/// Thresholds of the alarms.
#[derive(Debug, Clone, PartialEq)]
pub struct AlarmOptions {
    /// Robust z beyond which a docking is an outlier, however long the history.
    pub z_limit: f64,
    /// False-alarm probability per judged re-entry on normal dockings (0 … 0.5).
    pub outlier_alpha: f64,
    /// Earlier compensations a docking is judged against, at most.
    pub max_history: usize,
    /// Earlier compensations needed before a docking is judged.
    pub min_history: usize,
    /// Compensations the drift trend is fitted over (≥ 4).
    pub drift_window: usize,
    /// Confidence of the drift test (0.5 … 1).
    pub drift_confidence: f64,
    /// Age in days after which a calibration is due.
    pub calibration_max_age_days: f64,
    /// Validation tolerance, mm (default: what the compensation promised).
    pub tolerance_mm: Option<f64>,
    /// Now, Unix seconds.
    pub now_unix: i64,
}

impl AlarmOptions {
    /// The defaults at time `now_unix`: z ≥ 3.5 at a false-alarm rate of 0.2 % over 6 … 50
    /// earlier dockings, drift over the
    /// last 8 at 99.9 %, calibrations due after 90 days.
    pub fn at(now_unix: i64) -> Self {
        Self {
            z_limit: 3.5,
            outlier_alpha: 0.002,
            max_history: 50,
            min_history: 6,
            drift_window: 8,
            drift_confidence: 0.999,
            calibration_max_age_days: 90.0,
            tolerance_mm: None,
            now_unix,
        }
    }
}

/// Every alarm of `records` (any order; stations apart), ordered by record.
pub fn alarms(records: &[Record], o: &AlarmOptions) -> Vec<Alarm> {
    let mut by_station: BTreeMap<&str, Vec<&Record>> = BTreeMap::new();
    for r in records {
        by_station.entry(&r.station).or_default().push(r);
    }
    let mut out = Vec::new();
    for (_, mut rs) in by_station {
        rs.sort_by_key(|r| (r.unix_s().unwrap_or(i64::MIN), r.id));
        out.extend(docking_outliers(&rs, o));
        out.extend(drift(&rs, o));
        out.extend(calibration_due(&rs, o));
        out.extend(superseded(&rs));
    }
    out.sort_by_key(|a| a.record);
    out
}

const AXES: [&str; 6] = ["X", "Y", "Z", "A", "B", "C"];
const UNITS: [&str; 6] = ["mm", "mm", "mm", "°", "°", "°"];

/// σ of the KUKA components of ΔT from its covariance (rotation rad about x y z, then
/// translation mm): X Y Z from the translation block, A B C (about z, y, x for small
/// angles) from the rotation block, in degrees.
fn sigmas(r: &Record) -> [f64; 6] {
    let Some(c) = r.figures.covariance else {
        return [0.0; 6];
    };
    let s = |i: usize| c[i][i].max(0.0).sqrt();
    [
        s(3),
        s(4),
        s(5),
        s(2).to_degrees(),
        s(1).to_degrees(),
        s(0).to_degrees(),
    ]
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        f64::NAN
    } else if n % 2 == 1 {
        v[n / 2]
    } else {
        (v[n / 2 - 1] + v[n / 2]) / 2.0
    }
}

fn compensations<'a>(rs: &[&'a Record]) -> Vec<(&'a Record, [f64; 6])> {
    rs.iter()
        .filter(|r| r.kind == Kind::Compensation)
        .filter_map(|r| r.figures.correction.map(|c| (*r, c)))
        .collect()
}

fn docking_outliers(rs: &[&Record], o: &AlarmOptions) -> Vec<Alarm> {
    let comps = compensations(rs);
    let mut out = Vec::new();
    for (i, (r, dt)) in comps.iter().enumerate() {
        if i < o.min_history {
            continue;
        }
        let prior = &comps[i.saturating_sub(o.max_history)..i];
        let limit = outlier_limit(prior.len(), o);
        let sig = sigmas(r);
        let worst = (0..6)
            .map(|k| {
                let mut prior: Vec<f64> = prior.iter().map(|(_, d)| d[k]).collect();
                let med = median(&mut prior);
                let mut dev: Vec<f64> = prior.iter().map(|x| (x - med).abs()).collect();
                let scale = (1.4826 * median(&mut dev)).max(sig[k]);
                let z = if scale > 0.0 {
                    (dt[k] - med) / scale
                } else {
                    0.0
                };
                (k, z, med, scale)
            })
            .max_by(|a, b| a.1.abs().total_cmp(&b.1.abs()));
        if let Some((k, z, med, scale)) = worst.filter(|w| w.1.abs() > limit) {
            out.push(Alarm {
                kind: AlarmKind::DockingOutlier,
                record: r.id,
                station: r.station.clone(),
                message: format!(
                    "docking outlier: ΔT {} {:.3} {} is {:.1} robust σ (limit {:.1}) from the station's median {:.3} {} (spread {:.3} {}, {} earlier re-entries)",
                    AXES[k],
                    dt[k],
                    UNITS[k],
                    z.abs(),
                    limit,
                    med,
                    UNITS[k],
                    scale,
                    UNITS[k],
                    prior.len()
                ),
            });
        }
    }
    out
}

/// The robust-z limit over `n` earlier dockings (see the module doc).
fn outlier_limit(n: usize, o: &AlarmOptions) -> f64 {
    let n = n as f64;
    let per_component = 1.0 - (1.0 - o.outlier_alpha).powf(1.0 / 6.0);
    let nu = n / 2.72;
    let t = f_quantile(1.0, nu, 1.0 - per_component).sqrt();
    (t * (1.0 + std::f64::consts::PI / (2.0 * n)).sqrt()).max(o.z_limit)
}

/// Slope, its t², and the residual sd of `y` against 0, 1, …
fn trend(y: &[f64]) -> (f64, f64, f64) {
    let n = y.len() as f64;
    let xm = (n - 1.0) / 2.0;
    let ym = y.iter().sum::<f64>() / n;
    let sxx: f64 = (0..y.len()).map(|i| (i as f64 - xm).powi(2)).sum();
    let sxy: f64 = y
        .iter()
        .enumerate()
        .map(|(i, v)| (i as f64 - xm) * (v - ym))
        .sum();
    let slope = sxy / sxx;
    let sse: f64 = y
        .iter()
        .enumerate()
        .map(|(i, v)| (v - ym - slope * (i as f64 - xm)).powi(2))
        .sum();
    let s2 = sse / (n - 2.0);
    let t2 = if s2 > 0.0 {
        slope * slope * sxx / s2
    } else if slope != 0.0 {
        f64::INFINITY
    } else {
        0.0
    };
    (slope, t2, s2.sqrt())
}

fn drift(rs: &[&Record], o: &AlarmOptions) -> Vec<Alarm> {
    let w = o.drift_window.max(4);
    let f_crit = f_quantile(1.0, (w - 2) as f64, o.drift_confidence);
    let mut out = Vec::new();
    let comps = compensations(rs);
    if comps.len() >= w {
        let last = &comps[comps.len() - w..];
        let Some((newest, _)) = last.last() else {
            return out;
        };
        for k in 0..3 {
            let y: Vec<f64> = last.iter().map(|(_, d)| d[k]).collect();
            let mut noise: Vec<f64> = last.iter().map(|(r, _)| sigmas(r)[k]).collect();
            let (slope, t2, _) = trend(&y);
            let change = slope * (w - 1) as f64;
            if t2 > f_crit && change.abs() > 3.0 * median(&mut noise) {
                out.push(Alarm {
                    kind: AlarmKind::Drift,
                    record: newest.id,
                    station: newest.station.clone(),
                    message: format!(
                        "drift: ΔT {} changed by {change:+.3} mm over the last {w} re-entries (trend significant at {:.1} %)",
                        AXES[k],
                        100.0 * o.drift_confidence
                    ),
                });
            }
        }
    }
    let vals: Vec<&Record> = rs
        .iter()
        .copied()
        .filter(|r| {
            r.kind == Kind::Validation && r.figures.frames.as_deref() == Some("compensated")
        })
        .filter(|r| r.figures.validation_max_mm.is_some())
        .collect();
    if vals.len() >= w {
        let last = &vals[vals.len() - w..];
        let y: Vec<f64> = last
            .iter()
            .filter_map(|r| r.figures.validation_max_mm)
            .collect();
        let (slope, t2, sd) = trend(&y);
        let change = slope * (w - 1) as f64;
        if let Some(newest) = last.last().filter(|_| t2 > f_crit && change > 3.0 * sd) {
            out.push(Alarm {
                kind: AlarmKind::Drift,
                record: newest.id,
                station: newest.station.clone(),
                message: format!(
                    "drift: compensated validation max grew by {change:.3} mm over the last {w} validations (trend significant at {:.1} %)",
                    100.0 * o.drift_confidence
                ),
            });
        }
    }
    out
}

fn calibration_due(rs: &[&Record], o: &AlarmOptions) -> Vec<Alarm> {
    let mut out = Vec::new();
    if let Some(cal) = rs.iter().rev().find(|r| r.kind == Kind::Calibration) {
        let age_days = (o.now_unix - cal.unix_s().unwrap_or(o.now_unix)) as f64 / 86_400.0;
        if age_days > o.calibration_max_age_days {
            out.push(Alarm {
                kind: AlarmKind::CalibrationDue,
                record: cal.id,
                station: cal.station.clone(),
                message: format!(
                    "calibration due: the station's latest calibration ({}) is {age_days:.0} days old (limit {:.0})",
                    cal.time_utc, o.calibration_max_age_days
                ),
            });
        }
    }
    for (i, v) in rs.iter().enumerate() {
        if v.kind != Kind::Validation || v.figures.frames.as_deref() != Some("compensated") {
            continue;
        }
        let Some(max) = v.figures.validation_max_mm else {
            continue;
        };
        let promised = || {
            let cal = rs[..i]
                .iter()
                .rev()
                .find(|r| r.kind == Kind::Calibration)?
                .figures
                .validation_max_mm?;
            let key = v.figures.correction_key.as_deref()?;
            let comp = rs[..i].iter().rev().find(|r| {
                r.kind == Kind::Compensation && r.figures.correction_key.as_deref() == Some(key)
            })?;
            Some(cal + comp.figures.predicted_error_95_mm?)
        };
        let Some(tol) = o.tolerance_mm.or_else(promised) else {
            continue;
        };
        if max > tol {
            out.push(Alarm {
                kind: AlarmKind::CalibrationDue,
                record: v.id,
                station: v.station.clone(),
                message: format!(
                    "calibration due: compensated validation max {max:.4} mm exceeds the tolerance {tol:.4} mm"
                ),
            });
        }
    }
    out
}

fn superseded(rs: &[&Record]) -> Vec<Alarm> {
    let mut out = Vec::new();
    let comps: Vec<(usize, &Record)> = rs
        .iter()
        .enumerate()
        .filter(|(_, r)| r.kind == Kind::Compensation)
        .map(|(i, r)| (i, *r))
        .collect();
    let programs: Vec<(usize, &Record)> = rs
        .iter()
        .enumerate()
        .filter(|(_, r)| matches!(r.kind, Kind::Krl | Kind::Stream))
        .map(|(i, r)| (i, *r))
        .collect();
    let latest_program = programs.iter().rev().find(|(_, r)| r.kind == Kind::Krl);
    for &(pi, p) in &programs {
        let Some(key) = p.figures.correction_key.as_deref() else {
            continue;
        };
        let Some(&(ci, c)) = comps
            .iter()
            .rev()
            .find(|(_, c)| c.figures.correction_key.as_deref() == Some(key))
        else {
            continue;
        };
        let before = comps.iter().find(|&&(j, _)| j > ci && j < pi);
        let since = comps.iter().find(|&&(j, _)| j > pi);
        let latest = latest_program.is_some_and(|(j, _)| *j == pi);
        let what = if p.kind == Kind::Krl {
            "programs"
        } else {
            "stream"
        };
        let message = match (before, since) {
            (Some((_, n)), _) => format!(
                "superseded correction: {what} generated from the correction of record {} although re-entry record {} ({}) had replaced it",
                c.id, n.id, n.time_utc
            ),
            (None, Some((_, n))) if latest => format!(
                "superseded correction: the station's latest programs come from the correction of record {}, replaced since by re-entry record {} ({}): regenerate them",
                c.id, n.id, n.time_utc
            ),
            _ => continue,
        };
        out.push(Alarm {
            kind: AlarmKind::SupersededCorrection,
            record: p.id,
            station: p.station.clone(),
            message,
        });
    }
    out
}
