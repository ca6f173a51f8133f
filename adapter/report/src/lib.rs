//! The station report: one self-contained HTML page per calibration and re-entry, for a
//! quality engineer to read, print (A4) and sign.
//!
//! [`ReportInput`] is plain data: everything the page shows, already computed.
//! [`load::from_files`] builds it from station.json, reentry.json and the cell (the
//! per-hole predicted errors recomputed from the files, see [`predict`]); [`render`] turns it
//! into the page (pure: the same input gives the same bytes, which the golden test pins).
//!
//! The page holds no script and loads nothing: inline CSS, inline SVG, a CSP meta tag
//! `default-src 'none'; style-src 'unsafe-inline'; img-src data:` that keeps it so.

#![forbid(unsafe_code)]

mod html;
pub mod load;
pub mod predict;
mod svg;

use reentry_kinematics::frames::Kuka;
use reentry_station::station::{Prediction, Residual, Validation};
use serde::{Deserialize, Serialize};

pub use html::{CSP, render};

/// The CSP meta tag of the page.
pub const CSP_META: &str = "<meta http-equiv=\"Content-Security-Policy\" content=\"default-src 'none'; style-src 'unsafe-inline'; img-src data:\">";

/// Errors of building a report from files.
#[derive(Debug, thiserror::Error)]
pub enum ReportError {
    /// A file was refused or could not be read (its path is in the message).
    #[error(transparent)]
    Core(#[from] reentry_metrology::Error),
    /// The files do not fit together (e.g. a correction of another cell).
    #[error("{path}: {reason}")]
    Mismatch {
        /// The file at fault.
        path: String,
        /// What does not fit.
        reason: String,
    },
}

/// Everything the report shows.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReportInput {
    /// Station (cell) name.
    pub station: String,
    /// When the report was made, UTC RFC 3339.
    pub generated_utc: String,
    /// `reentry` version that made the report.
    pub tool_version: String,
    /// SHA-256 of the cell file the report read.
    pub cell_sha256: String,
    /// The cell's drilling tolerance, mm (`compensation.drilling_tolerance_mm`).
    pub tolerance_mm: f64,
    /// The initial validation (eq. 22) of station.json.
    pub initial: Option<Validation>,
    /// The validation after the re-entry without compensation.
    pub uncompensated: Option<Validation>,
    /// The validation with the compensation (eq. 23) of reentry.json.
    pub compensated: Option<Validation>,
    /// The re-entry correction, when a reentry.json was given.
    pub reentry: Option<Reentry>,
    /// Where the holes are and what is predicted at them.
    pub panel: Panel,
    /// Result files and the inputs their provenance records.
    pub files: Vec<FileRecord>,
    /// The commands that produced the files and this report.
    pub commands: Vec<String>,
    /// Warnings a reader must see (e.g. a cell file changed since the calibration).
    pub notes: Vec<String>,
    /// The station's trend from the registry (`--history`).
    pub trend: Option<Trend>,
}

/// The re-entry correction of reentry.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Reentry {
    /// ΔT = B'_T_B as KUKA X Y Z (mm) A B C (degrees).
    pub correction: Kuka,
    /// Standard deviations of X Y Z (mm) and A B C (degrees), from the fit's covariance.
    pub sd: [f64; 6],
    /// Residual per reference hole.
    pub residuals: Vec<Residual>,
    /// Holes the robust fit removed.
    pub removed: Vec<String>,
    /// RMS of the fit, mm.
    pub rms_mm: f64,
    /// σ of the fit's covariance, mm.
    pub sigma_mm: f64,
    /// Largest predicted 95 % error over the work holes, mm (reentry.json).
    pub predicted_max_95_mm: f64,
    /// What the prediction stands on.
    pub prediction: Prediction,
    /// σ_n: change of the reference readings since the rehearsal, mm per coordinate.
    pub change_sigma_mm: Option<f64>,
    /// The limit on σ_n (4 σ of the scanner), mm.
    pub change_limit_mm: f64,
    /// Forced past a refusal.
    pub forced: bool,
    /// UTC time of the compensation (its provenance).
    pub created_utc: String,
}

/// The panel's holes in {P} (mm).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Panel {
    /// Work holes with their predicted 95 % error (None without a correction).
    pub work: Vec<MapHole>,
    /// Reference holes.
    pub reference: Vec<MapHole>,
    /// Holes of the validation poses (from the rehearsal; empty without one).
    pub validation: Vec<MapHole>,
}

/// One hole on the map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MapHole {
    /// Hole name.
    pub name: String,
    /// Nominal position in {P}, mm.
    pub p: [f64; 3],
    /// Predicted 95 % error, mm.
    pub predicted_95_mm: Option<f64>,
}

/// A file of the report's provenance.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FileRecord {
    /// Role (`station`, `correction`, `cell`, `features`, …).
    pub role: String,
    /// Path as given.
    pub path: String,
    /// SHA-256 (recorded in the provenance for inputs, computed now for results).
    pub sha256: String,
    /// Which file records it (`read now` for the files the report read).
    pub recorded_in: String,
    /// Whether the file at `path` still has that digest (`None`: not checked or missing).
    pub unchanged: Option<bool>,
}

/// The station's trend over earlier calibrations and re-entries (the registry's history).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Trend {
    /// Points in time order.
    pub points: Vec<TrendPoint>,
}

/// One earlier run of the station.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrendPoint {
    /// UTC time, RFC 3339.
    pub utc: String,
    /// What it was (e.g. `calibration`, `re-entry`).
    pub label: String,
    /// Predicted 95 % error over the work holes, mm.
    pub predicted_95_mm: Option<f64>,
    /// Largest measured validation error (eq. 22 or 23), mm.
    pub measured_max_mm: Option<f64>,
}

/// The paper's figures (Shi, Li, Tian 2022), mm.
pub mod paper {
    /// Eq. 22, the initial calibration: mean.
    pub const INITIAL_MEAN: f64 = 0.2779;
    /// Eq. 22: max.
    pub const INITIAL_MAX: f64 = 0.3905;
    /// After the re-entry without compensation: max.
    pub const UNCOMPENSATED_MAX: f64 = 2.4154;
    /// Eq. 23, compensated: mean.
    pub const COMPENSATED_MEAN: f64 = 0.3326;
    /// Eq. 23: max.
    pub const COMPENSATED_MAX: f64 = 0.4366;
}

/// The verdict of the report against the drilling tolerance.
#[derive(Debug, Clone, PartialEq)]
pub struct Verdict {
    /// Every check passed.
    pub within: bool,
    /// Each check: what, the figure, the limit, passed.
    pub checks: Vec<Check>,
}

/// One check of the verdict.
#[derive(Debug, Clone, PartialEq)]
pub struct Check {
    /// What is checked.
    pub what: String,
    /// The figure, mm (`None` for a yes/no check).
    pub value_mm: Option<f64>,
    /// Passed.
    pub ok: bool,
}

impl ReportInput {
    /// The verdict: with a correction, its predicted 95 % error over the work holes and
    /// the compensated (eq. 23) maximum must be within the tolerance and the compensation
    /// not forced; without one, the initial (eq. 22) maximum.
    pub fn verdict(&self) -> Verdict {
        let tol = self.tolerance_mm;
        let mut checks = Vec::new();
        let mut le = |what: &str, v: f64| {
            checks.push(Check {
                what: what.into(),
                value_mm: Some(v),
                ok: v <= tol,
            })
        };
        match &self.reentry {
            Some(r) => {
                le(
                    "predicted 95 % error, worst work hole",
                    r.predicted_max_95_mm,
                );
                if let Some(c) = &self.compensated {
                    le(
                        "measured error with compensation (eq. 23), max",
                        c.error_mm.max,
                    );
                }
            }
            None => {
                if let Some(i) = &self.initial {
                    le(
                        "measured error of the calibration (eq. 22), max",
                        i.error_mm.max,
                    );
                }
            }
        }
        if let Some(r) = &self.reentry {
            checks.push(Check {
                what: "compensation not forced past a refusal".into(),
                value_mm: None,
                ok: !r.forced,
            });
        }
        let within = !checks.is_empty() && checks.iter().all(|c| c.ok);
        Verdict { within, checks }
    }
}
