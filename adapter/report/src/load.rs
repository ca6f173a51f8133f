//! Building a [`ReportInput`] from the files: station.json, an optional reentry.json, an
//! optional uncompensated validation (`validate --json` output or a `Validation` object)
//! and the cell file (given, or the one station.json's provenance names).

use crate::predict::{self, PredictionInput};
use crate::{FileRecord, MapHole, Panel, Reentry, ReportError, ReportInput, Trend};
use nalgebra::Matrix6;
use reentry_metrology::error::Location;
use reentry_metrology::points::{Hole, read_holes};
use reentry_station::advisor::MAX_CHANGE_FACTOR;
use reentry_station::cell::Cell;
use reentry_station::fsutil::read_text;
use reentry_station::station::{Provenance, ReentryFile, StationFile, Validation, sha256_hex};
use std::path::{Path, PathBuf};

/// Where the report's data comes from.
#[derive(Debug, Clone, Default)]
pub struct Sources {
    /// station.json.
    pub station: PathBuf,
    /// reentry.json (`None`: a station report).
    pub correction: Option<PathBuf>,
    /// The validation after the re-entry without compensation (JSON with `error_mm` and
    /// `errors_mm`, e.g. `validate --json` output).
    pub uncompensated: Option<PathBuf>,
    /// The cell file (`None`: the `cell` input of station.json's provenance).
    pub cell: Option<PathBuf>,
    /// The report's time, UTC RFC 3339.
    pub generated_utc: String,
    /// The commands that produced the files and the report, as the reader should see them.
    pub commands: Vec<String>,
    /// The station's trend (the registry's history), when asked for.
    pub trend: Option<Trend>,
}

fn mismatch(path: &Path, reason: impl Into<String>) -> ReportError {
    ReportError::Mismatch {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

fn sha_of(path: &Path) -> Result<String, ReportError> {
    let bytes = std::fs::read(path)
        .map_err(|e| reentry_metrology::Error::io(format!("reading {}", path.display()), e))?;
    Ok(sha256_hex(&bytes))
}

/// The cell file to read: the given one, or station.json's `cell` input.
fn cell_path(src: &Sources, station: &StationFile) -> Result<PathBuf, ReportError> {
    if let Some(c) = &src.cell {
        return Ok(c.clone());
    }
    station
        .provenance
        .inputs
        .iter()
        .find(|i| i.role == "cell")
        .map(|i| PathBuf::from(&i.path))
        .filter(|p| p.exists())
        .ok_or_else(|| {
            mismatch(
                &src.station,
                "its provenance names no cell file that exists here: pass --cell FILE",
            )
        })
}

/// Read the uncompensated validation.
fn load_validation(path: &Path) -> Result<Validation, ReportError> {
    let text = read_text(path)?;
    let v: Validation = serde_json::from_str(&text).map_err(|e| {
        reentry_metrology::Error::input(Location::file(path).at_line(e.line()), e.to_string())
    })?;
    if v.errors_mm.is_empty() || v.errors_mm.iter().any(|e| !(e.is_finite() && *e >= 0.0)) {
        return Err(mismatch(
            path,
            "field `errors_mm`: needs ≥ 1 finite error ≥ 0 mm",
        ));
    }
    Ok(v)
}

/// Build the report's input from the files.
pub fn from_files(src: &Sources) -> Result<ReportInput, ReportError> {
    let station = StationFile::load(&src.station)?;
    let (cell_file, cell) = load_cell(src, &station)?;
    let cell_sha256 = sha_of(&cell_file)?;
    let reentry = load_reentry(src, &station)?;
    let uncompensated = src
        .uncompensated
        .as_deref()
        .map(load_validation)
        .transpose()?;
    let work = read_holes(&cell.resolve(&cell.compensation.work_holes))?;
    let refs = read_holes(&cell.resolve(&cell.compensation.reference_holes))?;
    let (re, predicted) = match &reentry {
        Some((p, r)) => {
            let (re, pred) = reentry_part(&cell, &station, &src.station, p, r, &refs, &work)?;
            (Some(re), pred)
        }
        None => (None, None),
    };
    let mut notes = prediction_notes(reentry.is_some(), re.as_ref(), predicted.as_deref());
    let files = file_records(src, &station, reentry.as_ref(), &cell_file)?;
    if let Some(f) = files
        .iter()
        .find(|f| f.role == "cell" && f.recorded_in != "read now" && f.sha256 != cell_sha256)
    {
        notes.push(format!(
            "the cell file read now ({}) is not the one {} records: its digest differs",
            cell_file.display(),
            f.recorded_in
        ));
    }
    let panel = panel_of(&station, &work, &refs, predicted.as_deref());
    Ok(ReportInput {
        station: station.cell.clone(),
        generated_utc: src.generated_utc.clone(),
        tool_version: env!("CARGO_PKG_VERSION").to_string(),
        cell_sha256,
        tolerance_mm: cell.compensation.drilling_tolerance_mm,
        initial: station.validation.clone(),
        uncompensated,
        compensated: reentry.as_ref().and_then(|(_, r)| r.validation.clone()),
        reentry: re,
        panel,
        files,
        commands: src.commands.clone(),
        notes,
        trend: src.trend.clone(),
    })
}

/// The cell file and the cell, refused when it is not the station's.
fn load_cell(src: &Sources, station: &StationFile) -> Result<(PathBuf, Cell), ReportError> {
    let cell_file = cell_path(src, station)?;
    let cell = Cell::load(&cell_file)?;
    if cell.name != station.cell {
        return Err(mismatch(
            &src.station,
            format!(
                "field `cell`: station `{}`, but the cell file {} is `{}`",
                station.cell,
                cell_file.display(),
                cell.name
            ),
        ));
    }
    Ok((cell_file, cell))
}

/// reentry.json with its path, when given; refused when it is for another cell.
fn load_reentry(
    src: &Sources,
    station: &StationFile,
) -> Result<Option<(PathBuf, ReentryFile)>, ReportError> {
    match &src.correction {
        Some(p) => {
            let r = ReentryFile::load(p)?;
            if r.cell != station.cell {
                return Err(mismatch(
                    p,
                    format!(
                        "field `cell`: computed for cell `{}`, not `{}`",
                        r.cell, station.cell
                    ),
                ));
            }
            Ok(Some((p.clone(), r)))
        }
        None => Ok(None),
    }
}

/// The notes on the per-hole prediction: recomputed unlike reentry.json's, or not
/// rebuilt at all although there is a reentry.json.
fn prediction_notes(
    has_reentry: bool,
    re: Option<&Reentry>,
    predicted: Option<&[f64]>,
) -> Vec<String> {
    let mut notes = Vec::new();
    if let (Some(re), Some(pred)) = (re, predicted) {
        let max = pred.iter().copied().fold(0.0_f64, f64::max);
        if (max - re.predicted_max_95_mm).abs() > 1e-6 * re.predicted_max_95_mm.max(1.0) {
            notes.push(format!(
                "the predicted errors recomputed at the cell's work holes (largest {max:.4} mm) \
                 differ from reentry.json's {:.4} mm: the hole files changed since the compensation?",
                re.predicted_max_95_mm
            ));
        }
    }
    if has_reentry && predicted.is_none() {
        notes.push("the per-hole prediction could not be rebuilt from station.json's rehearsal: the map shows no colours".into());
    }
    notes
}

/// The files of the report: station.json and its inputs, reentry.json and its inputs,
/// the uncompensated validation, the cell file read now.
fn file_records(
    src: &Sources,
    station: &StationFile,
    reentry: Option<&(PathBuf, ReentryFile)>,
    cell_file: &Path,
) -> Result<Vec<FileRecord>, ReportError> {
    let mut files = vec![];
    record_files(&mut files, "station", &src.station, &station.provenance)?;
    if let Some((p, r)) = reentry {
        record_files(&mut files, "correction", p, &r.provenance)?;
    }
    if let Some(p) = &src.uncompensated {
        files.push(read_now("uncompensated validation", p)?);
    }
    files.push(read_now("cell", cell_file)?);
    Ok(files)
}

/// The panel map's holes: work holes with their prediction, reference holes, and the
/// holes of the rehearsal's validation poses.
fn panel_of(
    station: &StationFile,
    work: &[Hole],
    refs: &[Hole],
    predicted: Option<&[f64]>,
) -> Panel {
    Panel {
        work: work
            .iter()
            .enumerate()
            .map(|(i, h)| map_hole(h, predicted.and_then(|p| p.get(i).copied())))
            .collect(),
        reference: refs.iter().map(|h| map_hole(h, None)).collect(),
        validation: station
            .rehearsal
            .as_ref()
            .map(|r| {
                r.validation
                    .iter()
                    .map(|v| MapHole {
                        name: v.name.clone(),
                        p: v.p,
                        predicted_95_mm: None,
                    })
                    .collect()
            })
            .unwrap_or_default(),
    }
}

fn map_hole(h: &Hole, predicted: Option<f64>) -> MapHole {
    MapHole {
        name: h.name.clone(),
        p: [h.p.x, h.p.y, h.p.z],
        predicted_95_mm: predicted,
    }
}

/// The re-entry section and the per-hole predictions.
fn reentry_part(
    cell: &Cell,
    station: &StationFile,
    station_path: &Path,
    path: &Path,
    r: &ReentryFile,
    refs: &[Hole],
    work: &[Hole],
) -> Result<(Reentry, Option<Vec<f64>>), ReportError> {
    let dt = r.correction(path)?;
    let cov = Matrix6::from_fn(|i, j| r.covariance[i][j]);
    let input = PredictionInput {
        product_in_base: station.product_in_base(station_path)?,
        correction: dt,
        covariance: cov,
        sigma_mm: r.sigma_mm,
        prediction: r.prediction,
        change_sigma_mm: r.rehearsal_change_sigma_mm,
        station,
        base_in_tracker: station.base_in_tracker(station_path)?,
        reference_holes: refs,
        removed: &r.removed,
        // As the compensation: the product best-fit's error only for the methods that do
        // not absorb it.
        unseen: reentry_station::advisor::UnseenBudget::of_cell(
            cell,
            product_fit(station, station_path)?,
        ),
    };
    let re = Reentry {
        correction: r.correction.kuka,
        sd: predict::kuka_sd(&dt, &cov),
        residuals: r.residuals.clone(),
        removed: r.removed.clone(),
        rms_mm: r.rms_mm,
        sigma_mm: r.sigma_mm,
        predicted_max_95_mm: r.predicted_max_error_95_mm,
        prediction: r.prediction,
        change_sigma_mm: r.rehearsal_change_sigma_mm,
        change_limit_mm: MAX_CHANGE_FACTOR * cell.scanner.sigma_mm,
        forced: r.forced,
        created_utc: r.provenance.created_utc.clone(),
    };
    Ok((re, predict::per_hole(&input, work)))
}

fn read_now(role: &str, path: &Path) -> Result<FileRecord, ReportError> {
    Ok(FileRecord {
        role: role.into(),
        path: path.display().to_string(),
        sha256: sha_of(path)?,
        recorded_in: "read now".into(),
        unchanged: None,
    })
}

/// A result file (hashed now) and the inputs its provenance records (checked against the
/// files at their paths when they exist).
fn record_files(
    out: &mut Vec<FileRecord>,
    role: &str,
    path: &Path,
    prov: &Provenance,
) -> Result<(), ReportError> {
    let mut me = read_now(role, path)?;
    me.recorded_in = format!(
        "read now (written {} UTC by reentry {})",
        prov.created_utc, prov.tool_version
    );
    let name = path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    );
    out.push(me);
    for i in &prov.inputs {
        let p = Path::new(&i.path);
        let unchanged = std::fs::read(p).ok().map(|b| sha256_hex(&b) == i.sha256);
        out.push(FileRecord {
            role: i.role.clone(),
            path: i.path.clone(),
            sha256: i.sha256.clone(),
            recorded_in: name.clone(),
            unchanged,
        });
    }
    Ok(())
}

/// The product best-fit (covariance, M_T_P) when the station's method does not absorb its
/// error (`tracked`, `differential`), as the compensation adds it.
fn product_fit(
    station: &StationFile,
    station_path: &Path,
) -> Result<Option<(Matrix6<f64>, reentry_kinematics::frames::Transform)>, ReportError> {
    use reentry_station::cell::CompensationMethod;
    Ok(match station.method {
        CompensationMethod::Tracked | CompensationMethod::Differential => Some((
            Matrix6::from_fn(|i, j| station.covariance[i][j]),
            station.product_in_tracker(station_path)?,
        )),
        CompensationMethod::Cad => None,
    })
}
