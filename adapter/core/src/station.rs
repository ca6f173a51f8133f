//! The result files of the workflow (DESIGN.md, Files): `station.json` (the initial
//! calibration) and `reentry.json` (one compensation), with their provenance (tool
//! version, UTC time, SHA-256 of every input file).
//!
//! Keys other tools read: station.json `base_in_tracker` (M_T_B), `product_in_tracker`
//! (M_T_P), `product_in_base` (B_T_P); reentry.json `correction` (ΔT = B'_T_B),
//! `product_in_base` (ΔT·B_T_P), `covariance` (6×6: rotation in rad, then translation in
//! mm). This module defines, reads and writes the files; it computes nothing.

use crate::error::{Error, Location, Result};
use crate::frames::{FrameJson, Transform};
use crate::fsutil::write_json_atomic;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use std::path::Path;

/// Where a result came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// `reentry` version that wrote the file.
    pub tool_version: String,
    /// UTC time of writing, RFC 3339.
    pub created_utc: String,
    /// Every input file with its SHA-256.
    pub inputs: Vec<InputDigest>,
}

/// One input file and its digest.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputDigest {
    /// Role of the input (e.g. `cell`, `features`, `station`).
    pub role: String,
    /// Path as given.
    pub path: String,
    /// Lower-case hex SHA-256 of the file's bytes.
    pub sha256: String,
}

impl Provenance {
    /// Provenance stamped now, over the given `(role, path)` inputs (each file is hashed).
    pub fn now(inputs: &[(&str, &Path)]) -> Result<Self> {
        let inputs = inputs
            .iter()
            .map(|(role, path)| {
                let bytes = std::fs::read(path)
                    .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
                Ok(InputDigest {
                    role: (*role).to_string(),
                    path: path.display().to_string(),
                    sha256: sha256_hex(&bytes),
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            tool_version: env!("CARGO_PKG_VERSION").to_string(),
            created_utc: utc_now_rfc3339(),
            inputs,
        })
    }

    /// Add an in-memory input (e.g. a built-in cell) by its bytes.
    pub fn with_bytes(mut self, role: &str, name: &str, bytes: &[u8]) -> Self {
        self.inputs.push(InputDigest {
            role: role.into(),
            path: name.into(),
            sha256: sha256_hex(bytes),
        });
        self
    }
}

/// Lower-case hex SHA-256.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The current UTC time as RFC 3339 (seconds).
pub fn utc_now_rfc3339() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs())
        .unwrap_or(0);
    rfc3339(secs)
}

/// RFC 3339 of a Unix time in seconds (proleptic Gregorian, UTC).
pub fn rfc3339(unix_secs: u64) -> String {
    let days = (unix_secs / 86_400) as i64;
    let rem = unix_secs % 86_400;
    // Civil date from days since 1970-01-01 (H. Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        (rem / 60) % 60,
        rem % 60
    )
}

/// The residual of one point of a fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Residual {
    /// Point name.
    pub name: String,
    /// Distance between the fitted and the measured point, mm.
    pub residual_mm: f64,
    /// Flagged by the χ² test (or removed by the robust fit).
    pub outlier: bool,
}

/// Mean and maximum of a set of errors, mm.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, Default)]
pub struct Stats {
    /// Mean, mm.
    pub mean: f64,
    /// Maximum, mm.
    pub max: f64,
}

impl Stats {
    /// Mean and max of a slice (zeros when empty).
    pub fn of(values: &[f64]) -> Self {
        if values.is_empty() {
            return Self::default();
        }
        Self {
            mean: values.iter().sum::<f64>() / values.len() as f64,
            max: values.iter().cloned().fold(f64::NEG_INFINITY, f64::max),
        }
    }
}

/// A fitted circle as stored in station.json.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CircleSummary {
    /// Centre in {M}, mm.
    pub center: [f64; 3],
    /// Unit normal in {M} (sign fixed by the joint's direction).
    pub normal: [f64; 3],
    /// Radius, mm.
    pub radius: f64,
    /// RMS of the geometric residuals, mm.
    pub rms_mm: f64,
    /// Arc spanned by the points, degrees.
    pub arc_deg: f64,
}

/// A validation run (paper eq. 22 or 23): errors per pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Validation {
    /// Mean and max error, mm.
    pub error_mm: Stats,
    /// Error at each pose, mm, in pose order.
    pub errors_mm: Vec<f64>,
    /// KUKA Status (arm configuration) of every validation pose: the workflow plans them
    /// all in the home pose's, the one the drilling programs keep, and the errors hold
    /// only for holes drilled in it. Absent in files written before it was recorded.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arm_status: Option<u8>,
}

/// `station.json`: the initial calibration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StationFile {
    /// Cell name.
    pub cell: String,
    /// M_T_B: the robot base in the tracker frame.
    pub base_in_tracker: FrameJson,
    /// M_T_P: the product in the tracker frame.
    pub product_in_tracker: FrameJson,
    /// B_T_P = inv(M_T_B)·M_T_P.
    pub product_in_base: FrameJson,
    /// The A1 sweep circle.
    pub a1_circle: CircleSummary,
    /// The A2 sweep circle.
    pub a2_circle: CircleSummary,
    /// Residuals of the product best-fit.
    pub product_residuals: Vec<Residual>,
    /// RMS of the product best-fit, mm.
    pub product_rms_mm: f64,
    /// Covariance of the product best-fit (6×6: rotation rad, translation mm).
    pub covariance: [[f64; 6]; 6],
    /// Validation at N poses (eq. 22), when run.
    #[serde(default)]
    pub validation: Option<Validation>,
    /// The rehearsal of the compensation (reference holes scanned at the calibration, with
    /// the eq. 22 error vectors), when run; older station files have none and their
    /// compensations predict from the fit alone.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rehearsal: Option<Rehearsal>,
    /// Provenance.
    pub provenance: Provenance,
}

/// The rehearsal of a compensation at the calibration (see
/// [`crate::advisor::RehearsalModel`]): what the honest predicted error needs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Rehearsal {
    /// Every reference hole scanned as a compensation scans it, before any re-entry.
    pub scans: Vec<RehearsalScan>,
    /// The eq. 22 validation poses with their error vectors.
    pub validation: Vec<ErrorVector>,
}

/// One reference hole of the rehearsal.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RehearsalScan {
    /// Hole name.
    pub name: String,
    /// q⁰ = B_T_T·T_p: the scanned centre in the calibration base, mm.
    pub q: [f64; 3],
}

/// One validation pose of eq. 22 with its error vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ErrorVector {
    /// Hole name.
    pub name: String,
    /// Nominal hole P_j in {P}, mm.
    pub p: [f64; 3],
    /// Error vector inv(M_T_P)·M_p − P_j in {P}, mm.
    pub error_mm: [f64; 3],
}

/// What a compensation's predicted error stands on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Prediction {
    /// The fit's uncertainty alone (no rehearsal in station.json): optimistic, it omits the
    /// arm's error at the drilling poses.
    #[default]
    FitOnly,
    /// The rehearsal model (honest: the study's coverage is ≈ 95 %).
    Rehearsal,
}

/// `reentry.json`: one compensation after a re-entry.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ReentryFile {
    /// Cell name.
    pub cell: String,
    /// ΔT = B'_T_B: maps calibrated-base coordinates to current-base coordinates.
    pub correction: FrameJson,
    /// ΔT·B_T_P: the product in the current base.
    pub product_in_base: FrameJson,
    /// Covariance of ΔT (6×6: rotation rad, then translation mm).
    pub covariance: [[f64; 6]; 6],
    /// Residuals of the reference holes.
    pub residuals: Vec<Residual>,
    /// RMS of the fit, mm.
    pub rms_mm: f64,
    /// Largest residual, mm.
    pub max_residual_mm: f64,
    /// σ used for the covariance, mm (given or estimated).
    pub sigma_mm: f64,
    /// Names of the holes the robust fit removed.
    pub removed: Vec<String>,
    /// Largest predicted 95 % error over the work holes, mm.
    pub predicted_max_error_95_mm: f64,
    /// What that prediction stands on (files without the key: fit only).
    #[serde(default)]
    pub prediction: Prediction,
    /// σ_n: sd per coordinate of the change of the reference readings since the
    /// rehearsal, mm (with [`Prediction::Rehearsal`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rehearsal_change_sigma_mm: Option<f64>,
    /// A refusal was overridden with `--force`: the plausibility limits, or readings that
    /// changed since the rehearsal by more than noise.
    pub forced: bool,
    /// Validation against the tracker (eq. 23), when run.
    #[serde(default)]
    pub validation: Option<Validation>,
    /// Provenance.
    pub provenance: Provenance,
}

fn load_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| Error::io(format!("reading {}", path.display()), e))?;
    serde_json::from_str(&text)
        .map_err(|e| Error::input(Location::file(path).at_line(e.line()), e.to_string()))
}

fn frame(path: &Path, field: &str, f: &FrameJson) -> Result<Transform> {
    f.to_transform()
        .map_err(|r| Error::input(Location::file(path).at_field(field), r))
}

impl StationFile {
    /// Read station.json, checking every frame is rigid.
    pub fn load(path: &Path) -> Result<Self> {
        let s: Self = load_json(path)?;
        s.base_in_tracker(path)?;
        s.product_in_tracker(path)?;
        s.product_in_base(path)?;
        Ok(s)
    }

    /// Write atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        write_json_atomic(path, self)
    }

    /// M_T_B (`path` names the file in errors).
    pub fn base_in_tracker(&self, path: &Path) -> Result<Transform> {
        frame(path, "base_in_tracker", &self.base_in_tracker)
    }

    /// M_T_P.
    pub fn product_in_tracker(&self, path: &Path) -> Result<Transform> {
        frame(path, "product_in_tracker", &self.product_in_tracker)
    }

    /// B_T_P.
    pub fn product_in_base(&self, path: &Path) -> Result<Transform> {
        frame(path, "product_in_base", &self.product_in_base)
    }
}

impl ReentryFile {
    /// Read reentry.json, checking every frame is rigid and the covariance finite.
    pub fn load(path: &Path) -> Result<Self> {
        let r: Self = load_json(path)?;
        r.correction(path)?;
        r.product_in_base(path)?;
        if r.covariance.iter().flatten().any(|v| !v.is_finite()) {
            return Err(Error::input(
                Location::file(path).at_field("covariance"),
                "non-finite value",
            ));
        }
        Ok(r)
    }

    /// Write atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        write_json_atomic(path, self)
    }

    /// ΔT = B'_T_B.
    pub fn correction(&self, path: &Path) -> Result<Transform> {
        frame(path, "correction", &self.correction)
    }

    /// Refuses to use this compensation (read from `path`) in cell `cell_name` when it was
    /// computed for another cell, or when `compensate --force` wrote it past its
    /// plausibility check and the caller did not `accept_forced`.
    pub fn check_usable(&self, path: &Path, cell_name: &str, accept_forced: bool) -> Result<()> {
        if self.cell != cell_name {
            return Err(Error::input(
                Location::file(path).at_field("cell"),
                format!(
                    "computed for cell `{}`, not for this cell `{cell_name}`",
                    self.cell
                ),
            ));
        }
        if self.forced && !accept_forced {
            return Err(Error::input(
                Location::file(path).at_field("forced"),
                "this compensation was forced past its plausibility check \
                 (compensate --force); use it only with --accept-forced",
            ));
        }
        Ok(())
    }

    /// ΔT·B_T_P.
    pub fn product_in_base(&self, path: &Path) -> Result<Transform> {
        frame(path, "product_in_base", &self.product_in_base)
    }
}

/// A 6×6 nalgebra matrix as nested arrays (rows).
pub fn matrix6_rows(m: &nalgebra::Matrix6<f64>) -> [[f64; 6]; 6] {
    let mut out = [[0.0; 6]; 6];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = m[(i, j)];
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::Kuka;

    #[test]
    fn rfc3339_known_dates() {
        assert_eq!(rfc3339(0), "1970-01-01T00:00:00Z");
        assert_eq!(rfc3339(951_782_400), "2000-02-29T00:00:00Z");
        assert_eq!(rfc3339(1_797_206_400 + 3_723), "2026-12-14T01:02:03Z");
    }

    #[test]
    fn sha256_of_abc() {
        assert_eq!(
            sha256_hex(b"abc"),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
    }

    #[test]
    fn reentry_file_round_trips_and_refuses_bad_frame() {
        let dir = tempfile::tempdir().unwrap();
        let t = Kuka::new(1.0, 2.0, 3.0, 0.1, 0.05, -0.02).to_transform();
        let r = ReentryFile {
            cell: "c".into(),
            correction: FrameJson::from_transform(&t),
            product_in_base: FrameJson::from_transform(&t),
            covariance: [[0.0; 6]; 6],
            residuals: vec![Residual {
                name: "R1".into(),
                residual_mm: 0.01,
                outlier: false,
            }],
            rms_mm: 0.01,
            max_residual_mm: 0.01,
            sigma_mm: 0.02,
            removed: vec![],
            predicted_max_error_95_mm: 0.05,
            prediction: Prediction::Rehearsal,
            rehearsal_change_sigma_mm: Some(0.03),
            forced: false,
            validation: None,
            provenance: Provenance::now(&[]).unwrap(),
        };
        let p = dir.path().join("reentry.json");
        r.save(&p).unwrap();
        assert_eq!(ReentryFile::load(&p).unwrap(), r);
        let mut bad = r.clone();
        bad.correction.matrix[0][0] = 2.0;
        bad.save(&p).unwrap();
        let e = ReentryFile::load(&p).unwrap_err().to_string();
        assert!(e.contains("field `correction`"), "{e}");
    }
}
