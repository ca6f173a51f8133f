//! The result files of the workflow (docs/contracts.md, Files): `station.json` (the initial
//! calibration) and `reentry.json` (one compensation), with their provenance (tool
//! version, UTC time, SHA-256 of every input file).
//!
//! Keys other tools read: station.json `base_in_tracker` (M_T_B), `product_in_tracker`
//! (M_T_P), `product_in_base` (B_T_P); reentry.json `correction` (ΔT = B'_T_B),
//! `product_in_base` (ΔT·B_T_P), `covariance` (6×6: rotation in rad, then translation in
//! mm). This module defines, reads and writes the files; it computes nothing.

use crate::cell::CompensationMethod;
use crate::fsutil::write_json_atomic;
use reentry_kinematics::frames::{FrameJson, Kuka, Transform};
use reentry_metrology::error::{Error, Location, Result};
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
                Ok(InputDigest {
                    role: (*role).to_string(),
                    path: path.display().to_string(),
                    sha256: sha256_of_file(path)?,
                })
            })
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            tool_version: env!("CARGO_PKG_VERSION").to_string(),
            created_utc: utc_now_rfc3339(),
            inputs,
        })
    }
}

/// Lower-case hex SHA-256 of a file, read in pieces, at most
/// [`crate::fsutil::MAX_TEXT_BYTES`] (every input is a text file under that cap).
fn sha256_of_file(path: &Path) -> Result<String> {
    use std::io::Read;
    let ctx = || format!("reading {}", path.display());
    let f = std::fs::File::open(path).map_err(|e| Error::io(ctx(), e))?;
    let mut r = f.take(crate::fsutil::MAX_TEXT_BYTES + 1);
    let mut h = Sha256::new();
    let mut buf = vec![0u8; 1 << 16];
    let mut total = 0u64;
    loop {
        let n = match r.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => continue,
            Err(e) => return Err(Error::io(ctx(), e)),
        };
        total += n as u64;
        if total > crate::fsutil::MAX_TEXT_BYTES {
            return Err(Error::input(
                Location::file(path),
                "larger than 1024 MiB, the cap on an input",
            ));
        }
        h.update(&buf[..n]);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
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
    rfc3339(unix_now())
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

/// The Unix time in seconds of an RFC 3339 UTC time as [`rfc3339`] writes it
/// (`YYYY-MM-DDTHH:MM:SSZ`, optional fractional seconds ignored), parsed by `jiff`: `None`
/// for anything else, an impossible date (`2025-02-31`), another offset than `Z`, or a
/// time before 1970.
pub fn parse_rfc3339(s: &str) -> Option<u64> {
    if !s.ends_with(['Z', 'z']) || !matches!(s.as_bytes().get(10), Some(b'T' | b't')) {
        return None;
    }
    let t: jiff::Timestamp = s.parse().ok()?;
    u64::try_from(t.as_second()).ok()
}

/// How far in the future a file's `created_utc` may be (clocks of two machines differ by
/// a little): 5 minutes. Beyond, the file is refused — it would never go stale.
pub const MAX_FUTURE_SECS: u64 = 300;

/// What a caller of [`ReentryFile::check_usable`] accepts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Accept {
    /// A compensation forced past its plausibility check.
    pub forced: bool,
    /// A compensation older than `max_age`.
    pub stale: bool,
    /// The largest age of a compensation (`None`: any age).
    pub max_age: Option<std::time::Duration>,
}

impl Accept {
    /// The cell's age limit (`compensation.max_age_h`, 0 = none) with the two overrides.
    pub fn new(max_age_h: f64, forced: bool, stale: bool) -> Self {
        // try_from: an age beyond Duration's range is no limit, never a panic.
        let max_age = (max_age_h > 0.0)
            .then(|| std::time::Duration::try_from_secs_f64(max_age_h * 3600.0).ok())
            .flatten();
        Self {
            forced,
            stale,
            max_age,
        }
    }
}

/// The current Unix time in seconds (0 if the clock is before 1970).
pub fn unix_now() -> u64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs())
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
    /// The compensation method this station was calibrated for (`compensation.method` at
    /// the calibration); `compensate` uses it. Files written before the key: `cad`.
    #[serde(default = "cad")]
    pub method: CompensationMethod,
    /// What method `tracked` measured at the calibration (present exactly with it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tracked: Option<TrackedCalibration>,
    /// Provenance.
    pub provenance: Provenance,
}

fn cad() -> CompensationMethod {
    CompensationMethod::Cad
}

/// What method `tracked` learned at the calibration ([`crate::workflow::tracked`]).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrackedCalibration {
    /// Every reference hole as the tracker measured it.
    pub holes: Vec<MeasuredHole>,
    /// The scanner's hand-eye offset estimated at the rehearsal scans.
    pub hand_eye: HandEyeJson,
}

/// How a reference hole's position was measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum HoleSource {
    /// The tracker, with a reflector in a hole adapter seated in the hole (`measure_hole`).
    HoleAdapter,
}

/// One reference hole measured by the tracker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeasuredHole {
    /// Hole name.
    pub name: String,
    /// Its centre in the tracker frame {M}, mm, as measured.
    pub in_tracker: [f64; 3],
    /// How it was measured.
    pub source: HoleSource,
    /// 1-σ the device reported, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sigma_mm: Option<f64>,
}

/// The hand-eye offset as stored.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HandEyeJson {
    /// δ in the tool frame, mm: subtracted (rotated by the reported TCP pose) from every
    /// scanner reading.
    pub offset_mm: [f64; 3],
    /// RMS scatter of the per-scan estimates about δ, mm (3 axes).
    pub rms_mm: f64,
    /// Number of rehearsal scans it stands on.
    pub scans: usize,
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
    /// The controller's reported TCP pose B_T_T at the scan (files written before it was
    /// recorded have none; method `tracked` needs it).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub pose: Option<Kuka>,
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
    /// The method that fitted ΔT (the station's; files written before the key: `cad`).
    #[serde(default = "cad")]
    pub method: CompensationMethod,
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
    let text = crate::fsutil::read_text(path)?;
    serde_json::from_str(&text)
        .map_err(|e| Error::input(Location::file(path).at_line(e.line()), e.to_string()))
}

fn check_cell(path: &Path, file_cell: &str, cell_name: &str, done: &str) -> Result<()> {
    if file_cell == cell_name {
        return Ok(());
    }
    Err(Error::input(
        Location::file(path).at_field("cell"),
        format!("{done} for cell `{file_cell}`, not for this cell `{cell_name}`"),
    ))
}

fn frame(path: &Path, field: &str, f: &FrameJson) -> Result<Transform> {
    f.to_transform()
        .map_err(|r| Error::input(Location::file(path).at_field(field), r))
}

impl StationFile {
    /// Read station.json, checking every frame is rigid and that the data its `method`
    /// needs is there and finite.
    pub fn load(path: &Path) -> Result<Self> {
        let s: Self = load_json(path)?;
        s.base_in_tracker(path)?;
        s.product_in_tracker(path)?;
        s.product_in_base(path)?;
        s.check_method(path)?;
        Ok(s)
    }

    fn check_method(&self, path: &Path) -> Result<()> {
        let bad = |field: &str, reason: String| {
            Err(Error::input(Location::file(path).at_field(field), reason))
        };
        let m = self.method;
        if m.needs_rehearsal() && self.rehearsal.as_ref().is_none_or(|r| r.scans.is_empty()) {
            return bad(
                "rehearsal",
                format!("method \"{m}\" needs the rehearsal scans of the reference holes"),
            );
        }
        match (&self.tracked, m) {
            (None, CompensationMethod::Tracked) => bad(
                "tracked",
                "method \"tracked\" needs the measured reference holes and the hand-eye offset"
                    .into(),
            ),
            (Some(t), _) => {
                let he = &t.hand_eye;
                if !(he.offset_mm.iter().all(|v| v.is_finite()) && he.rms_mm.is_finite()) {
                    return bad("tracked.hand_eye", "non-finite value".into());
                }
                if let Some(h) = t
                    .holes
                    .iter()
                    .find(|h| !h.in_tracker.iter().all(|v| v.is_finite()))
                {
                    return bad(
                        "tracked.holes",
                        format!("hole {}: non-finite position", h.name),
                    );
                }
                if m == CompensationMethod::Tracked
                    && let Some(r) = self.rehearsal.as_ref()
                    && let Some(s) = r.scans.iter().find(|s| s.pose.is_none())
                {
                    return bad(
                        "rehearsal.scans",
                        format!("hole {}: method \"tracked\" needs the scan's pose", s.name),
                    );
                }
                Ok(())
            }
            (None, _) => Ok(()),
        }
    }

    /// Write atomically.
    pub fn save(&self, path: &Path) -> Result<()> {
        write_json_atomic(path, self)
    }

    /// Refuses a station (read from `path`) calibrated in another cell than `cell_name`:
    /// its frames describe another robot and tracker.
    pub fn check_cell(&self, path: &Path, cell_name: &str) -> Result<()> {
        check_cell(path, &self.cell, cell_name, "calibrated")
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

    /// Refuses to use this compensation (read from `path`) when it was computed for
    /// another cell than `cell_name`; when `compensate --force` wrote it past its
    /// plausibility check, unless `accept.forced`; and when it is older than
    /// `accept.max_age` at `now` (Unix seconds; `None`: no limit), unless `accept.stale`
    /// — the platform may have moved since. A `created_utc` that is no real UTC time, or
    /// more than [`MAX_FUTURE_SECS`] after `now`, is always refused.
    pub fn check_usable(
        &self,
        path: &Path,
        cell_name: &str,
        now: u64,
        accept: &Accept,
    ) -> Result<()> {
        check_cell(path, &self.cell, cell_name, "computed")?;
        if self.forced && !accept.forced {
            return Err(Error::input(
                Location::file(path).at_field("forced"),
                "this compensation was forced past its plausibility check \
                 (compensate --force); use it only with --accept-forced",
            ));
        }
        let at = Location::file(path).at_field("provenance.created_utc");
        let created = parse_rfc3339(&self.provenance.created_utc).ok_or_else(|| {
            Error::input(
                at.clone(),
                format!(
                    "{:?} is not a UTC time (YYYY-MM-DDTHH:MM:SSZ, a real date)",
                    self.provenance.created_utc
                ),
            )
        })?;
        if created > now.saturating_add(MAX_FUTURE_SECS) {
            return Err(Error::input(
                at,
                format!(
                    "{} is {:.1} h in the future (more than {} min): a wrong clock or an edited file",
                    self.provenance.created_utc,
                    (created - now) as f64 / 3600.0,
                    MAX_FUTURE_SECS / 60
                ),
            ));
        }
        if let Some(max) = accept.max_age.filter(|_| !accept.stale) {
            let age = now.saturating_sub(created);
            if age > max.as_secs() {
                return Err(Error::input(
                    at,
                    format!(
                        "this compensation is {:.1} h old (compensation.max_age_h = {:.1}): \
                         run compensate after every re-entry, or use it with --accept-stale",
                        age as f64 / 3600.0,
                        max.as_secs_f64() / 3600.0
                    ),
                ));
            }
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

    #[test]
    fn rfc3339_parses_what_it_writes() {
        for secs in [
            0u64,
            59,
            86_399,
            951_782_400,
            1_709_164_800,
            1_797_292_800,
            4_102_444_800,
        ] {
            assert_eq!(
                parse_rfc3339(&rfc3339(secs)),
                Some(secs),
                "{}",
                rfc3339(secs)
            );
        }
        let mut x = 12_345u64;
        for _ in 0..2000 {
            x = x.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1) % 8_000_000_000;
            assert_eq!(parse_rfc3339(&rfc3339(x)), Some(x));
        }
        assert_eq!(
            parse_rfc3339("2026-12-15T01:02:03.250Z"),
            parse_rfc3339("2026-12-15T01:02:03Z")
        );
        for bad in [
            "",
            "2026-12-15",
            "2026-13-01T00:00:00Z",
            "2026-12-15T24:00:00Z",
            "2026-12-15T00:00:00",
            "2026-12-15T00:00:00+01:00",
            "20x6-12-15T00:00:00Z",
            "2026-12-15T00:00:00.Z",
            "2025-02-31T00:00:00Z",
            "2023-02-29T00:00:00Z",
            "1969-12-31T23:59:59Z",
            "2026-12-15 00:00:00Z",
        ] {
            assert_eq!(parse_rfc3339(bad), None, "{bad}");
        }
    }

    #[test]
    fn a_stale_compensation_is_refused_unless_accepted() {
        let mut r = sample_reentry();
        r.provenance.created_utc = rfc3339(1_000_000);
        let p = Path::new("reentry.json");
        let day = Accept::new(24.0, false, false);
        let cell = r.cell.clone();
        assert!(
            r.check_usable(p, &cell, 1_000_000 + 23 * 3600, &day)
                .is_ok()
        );
        let e = r
            .check_usable(p, &cell, 1_000_000 + 25 * 3600, &day)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("reentry.json") && e.contains("25.0 h old") && e.contains("--accept-stale"),
            "{e}"
        );
        assert!(
            r.check_usable(
                p,
                &cell,
                1_000_000 + 25 * 3600,
                &Accept::new(24.0, false, true)
            )
            .is_ok()
        );
        assert!(
            r.check_usable(p, &cell, u64::MAX, &Accept::new(0.0, false, false))
                .is_ok()
        );
        r.provenance.created_utc = "yesterday".into();
        let e = r.check_usable(p, &cell, 0, &day).unwrap_err().to_string();
        assert!(
            e.contains("provenance.created_utc") && e.contains("not a UTC time"),
            "{e}"
        );
        r.provenance.created_utc = rfc3339(0);
        r.forced = true;
        let e = r.check_usable(p, &cell, 0, &day).unwrap_err().to_string();
        assert!(e.contains("--accept-forced"), "{e}");
        assert!(
            r.check_usable(p, "other", 0, &Accept::new(0.0, true, true))
                .is_err()
        );
    }
    use super::*;
    use reentry_kinematics::frames::Kuka;

    #[test]
    fn a_future_or_impossible_date_is_refused_whatever_is_accepted() {
        let mut r = sample_reentry();
        let p = Path::new("reentry.json");
        let cell = r.cell.clone();
        let any = Accept::new(0.0, true, true);
        let now = 1_800_000_000;
        r.provenance.created_utc = rfc3339(now + MAX_FUTURE_SECS);
        assert!(r.check_usable(p, &cell, now, &any).is_ok());
        r.provenance.created_utc = rfc3339(now + MAX_FUTURE_SECS + 1);
        let e = r.check_usable(p, &cell, now, &any).unwrap_err().to_string();
        assert!(
            e.contains("provenance.created_utc") && e.contains("in the future"),
            "{e}"
        );
        r.provenance.created_utc = "2025-02-31T00:00:00Z".into();
        let e = r.check_usable(p, &cell, now, &any).unwrap_err().to_string();
        assert!(
            e.contains("2025-02-31") && e.contains("not a UTC time"),
            "{e}"
        );
    }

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

    fn sample_reentry() -> ReentryFile {
        let t = Kuka::new(1.0, 2.0, 3.0, 0.1, 0.05, -0.02).to_transform();
        ReentryFile {
            cell: "c".into(),
            method: CompensationMethod::Tracked,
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
        }
    }

    fn sample_station() -> StationFile {
        let t =
            FrameJson::from_transform(&Kuka::new(1.0, 2.0, 3.0, 0.1, 0.05, -0.02).to_transform());
        let circle = CircleSummary {
            center: [0.0; 3],
            normal: [0.0, 0.0, 1.0],
            radius: 1000.0,
            rms_mm: 0.01,
            arc_deg: 90.0,
        };
        StationFile {
            cell: "c".into(),
            base_in_tracker: t.clone(),
            product_in_tracker: t.clone(),
            product_in_base: t,
            a1_circle: circle.clone(),
            a2_circle: circle,
            product_residuals: vec![],
            product_rms_mm: 0.01,
            covariance: [[0.0; 6]; 6],
            validation: None,
            rehearsal: Some(Rehearsal {
                scans: vec![RehearsalScan {
                    name: "R1".into(),
                    q: [1.0, 2.0, 3.0],
                    pose: Some(Kuka::new(1.0, 2.0, 3.0, 0.0, 90.0, 0.0)),
                }],
                validation: vec![],
            }),
            method: CompensationMethod::Tracked,
            tracked: Some(TrackedCalibration {
                holes: vec![MeasuredHole {
                    name: "R1".into(),
                    in_tracker: [4.0, 5.0, 6.0],
                    source: HoleSource::HoleAdapter,
                    sigma_mm: Some(0.015),
                }],
                hand_eye: HandEyeJson {
                    offset_mm: [0.1, -0.2, 0.05],
                    rms_mm: 0.06,
                    scans: 1,
                },
            }),
            provenance: Provenance::now(&[]).unwrap(),
        }
    }

    /// station.json records its method; a file written before the key (no `method`, no
    /// `tracked`, rehearsal scans without poses) loads as `cad`; a `tracked` station
    /// without what the method needs is refused naming the field.
    #[test]
    fn station_method_round_trips_and_old_files_load_as_cad() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("station.json");
        let s = sample_station();
        s.save(&p).unwrap();
        let text = std::fs::read_to_string(&p).unwrap();
        assert!(text.contains("\"method\": \"tracked\""), "{text}");
        assert!(text.contains("\"source\": \"hole_adapter\""), "{text}");
        assert_eq!(StationFile::load(&p).unwrap(), s);
        // An older file: the keys removed.
        let mut v: serde_json::Value = serde_json::from_str(&text).unwrap();
        let o = v.as_object_mut().unwrap();
        o.remove("method");
        o.remove("tracked");
        o["rehearsal"]["scans"][0]
            .as_object_mut()
            .unwrap()
            .remove("pose");
        std::fs::write(&p, serde_json::to_string_pretty(&v).unwrap()).unwrap();
        let old = StationFile::load(&p).unwrap();
        assert_eq!(old.method, CompensationMethod::Cad);
        assert!(old.tracked.is_none());
        assert_eq!(old.rehearsal.unwrap().scans[0].pose, None);
        // `tracked` without its section, or without the rehearsal's poses: refused.
        v["method"] = "tracked".into();
        std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
        let e = StationFile::load(&p).unwrap_err().to_string();
        assert!(
            e.contains("station.json") && e.contains("field `tracked`"),
            "{e}"
        );
        let mut t = sample_station();
        t.rehearsal.as_mut().unwrap().scans[0].pose = None;
        t.save(&p).unwrap();
        let e = StationFile::load(&p).unwrap_err().to_string();
        assert!(e.contains("rehearsal.scans") && e.contains("R1"), "{e}");
        v["method"] = "best".into();
        std::fs::write(&p, serde_json::to_string(&v).unwrap()).unwrap();
        let e = StationFile::load(&p).unwrap_err().to_string();
        assert!(e.contains("unknown compensation method `best`"), "{e}");
        // `differential` needs the rehearsal.
        let mut d = sample_station();
        d.method = CompensationMethod::Differential;
        d.rehearsal = None;
        d.save(&p).unwrap();
        let e = StationFile::load(&p).unwrap_err().to_string();
        assert!(e.contains("field `rehearsal`"), "{e}");
    }

    #[test]
    fn reentry_file_round_trips_and_refuses_bad_frame() {
        let dir = tempfile::tempdir().unwrap();
        let r = sample_reentry();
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
