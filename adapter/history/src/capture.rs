//! Records built from what the workflow wrote: station.json, reentry.json, a validation,
//! generated files. [`Context`] carries what every record of one command shares (station,
//! cell file and its SHA-256, host, tool version, time).

use crate::{Digest, Figures, HistoryError, HoleResidual, Kind, Record, Result};
use reentry_kinematics::frames::Kuka;
use reentry_station::cell::Cell;
use reentry_station::station::{
    Provenance, ReentryFile, Residual, StationFile, Validation, sha256_hex, utc_now_rfc3339,
};
use std::path::Path;

/// What every record of one command shares.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Context {
    /// Station name (the cell file's `name`).
    pub station: String,
    /// The cell file's name.
    pub cell: String,
    /// SHA-256 of the cell file.
    pub cell_sha256: String,
    /// Host name.
    pub host: String,
    /// reentry version.
    pub tool_version: String,
}

impl Context {
    /// The context of `cell` loaded from `cell_path`, run by `tool_version`.
    pub fn of_cell(cell: &Cell, cell_path: &Path, tool_version: &str) -> Result<Self> {
        Ok(Self {
            station: cell.name.clone(),
            cell: cell_path.file_name().map_or_else(
                || cell_path.display().to_string(),
                |n| n.to_string_lossy().into(),
            ),
            cell_sha256: file_digest("cell", cell_path)?.sha256,
            host: host_name(),
            tool_version: tool_version.to_string(),
        })
    }

    /// A record of `kind` stamped now.
    pub fn record(&self, kind: Kind) -> Record {
        Record {
            id: 0,
            kind,
            station: self.station.clone(),
            cell: self.cell.clone(),
            cell_sha256: self.cell_sha256.clone(),
            time_utc: utc_now_rfc3339(),
            host: self.host.clone(),
            tool_version: self.tool_version.clone(),
            inputs: Vec::new(),
            outputs: Vec::new(),
            residuals: Vec::new(),
            figures: Figures::default(),
        }
    }

    /// The calibration that wrote `station` to `path`.
    pub fn calibration(&self, station: &StationFile, path: &Path) -> Result<Record> {
        let mut r = self.record(Kind::Calibration);
        r.inputs = provenance_inputs(&station.provenance);
        r.outputs = vec![file_digest("station", path)?];
        r.residuals = residuals(&station.product_residuals, &[]);
        r.figures.covariance = Some(station.covariance);
        set_validation(&mut r.figures, station.validation.as_ref());
        Ok(r)
    }

    /// The compensation that wrote `reentry` to `path`.
    pub fn compensation(&self, reentry: &ReentryFile, path: &Path) -> Result<Record> {
        let mut r = self.record(Kind::Compensation);
        r.inputs = provenance_inputs(&reentry.provenance);
        r.outputs = vec![file_digest("reentry", path)?];
        r.residuals = residuals(&reentry.residuals, &reentry.removed);
        set_correction(&mut r.figures, reentry);
        r.figures.covariance = Some(reentry.covariance);
        r.figures.removed = reentry.removed.clone();
        r.figures.predicted_error_95_mm = Some(reentry.predicted_max_error_95_mm);
        r.figures.detail = serde_json::json!({
            "prediction": reentry.prediction,
            "forced": reentry.forced,
            "rms_mm": reentry.rms_mm,
        });
        Ok(r)
    }

    /// A validation with `frames` (`station`, `uncompensated`, `compensated`), under the
    /// correction when one was applied; the file it was stored in is the output.
    pub fn validation(
        &self,
        v: &Validation,
        frames: &str,
        correction: Option<&ReentryFile>,
        inputs: &[(&str, &Path)],
        stored_in: Option<&Path>,
    ) -> Result<Record> {
        let mut r = self.record(Kind::Validation);
        r.inputs = files(inputs)?;
        r.outputs = match stored_in {
            Some(p) => vec![file_digest("result", p)?],
            None => Vec::new(),
        };
        set_validation(&mut r.figures, Some(v));
        r.figures.frames = Some(frames.to_string());
        if let Some(c) = correction {
            set_correction(&mut r.figures, c);
        }
        r.figures.detail = serde_json::json!({ "poses": v.errors_mm.len() });
        Ok(r)
    }

    /// Generated programs or files (`krl`, `controller_files`, `stream`): inputs from
    /// disk, outputs as written (name and bytes), from `correction` when one was used.
    pub fn generated(
        &self,
        kind: Kind,
        inputs: &[(&str, &Path)],
        outputs: &[(&str, &[u8])],
        correction: Option<&ReentryFile>,
        detail: serde_json::Value,
    ) -> Result<Record> {
        let mut r = self.record(kind);
        r.inputs = files(inputs)?;
        r.outputs = outputs
            .iter()
            .map(|(name, bytes)| Digest {
                role: "output".into(),
                path: (*name).to_string(),
                sha256: sha256_hex(bytes),
            })
            .collect();
        if let Some(c) = correction {
            set_correction(&mut r.figures, c);
        }
        r.figures.detail = detail;
        Ok(r)
    }
}

/// Identity of a correction: SHA-256 of reentry.json's cell, ΔT and creation time (stays
/// the same when `validate` adds its result to the file).
pub fn correction_key(r: &ReentryFile) -> String {
    let k = &r.correction.kuka;
    sha256_hex(
        format!(
            "{}\n{:?}\n{}",
            r.cell,
            [k.x, k.y, k.z, k.a, k.b, k.c],
            r.provenance.created_utc
        )
        .as_bytes(),
    )
}

fn set_correction(f: &mut Figures, r: &ReentryFile) {
    let k: &Kuka = &r.correction.kuka;
    f.correction_key = Some(correction_key(r));
    f.correction = Some([k.x, k.y, k.z, k.a, k.b, k.c]);
    f.translation_mm = Some((k.x * k.x + k.y * k.y + k.z * k.z).sqrt());
    f.rotation_deg = Some(k.to_transform().rotation.angle().to_degrees());
}

fn set_validation(f: &mut Figures, v: Option<&Validation>) {
    if let Some(v) = v {
        f.validation_mean_mm = Some(v.error_mm.mean);
        f.validation_max_mm = Some(v.error_mm.max);
    }
}

fn residuals(rs: &[Residual], removed: &[String]) -> Vec<HoleResidual> {
    rs.iter()
        .map(|r| HoleResidual {
            name: r.name.clone(),
            residual_mm: r.residual_mm,
            outlier: r.outlier,
            removed: removed.contains(&r.name),
        })
        .collect()
}

fn provenance_inputs(p: &Provenance) -> Vec<Digest> {
    p.inputs
        .iter()
        .map(|i| Digest {
            role: i.role.clone(),
            path: i.path.clone(),
            sha256: i.sha256.clone(),
        })
        .collect()
}

fn files(inputs: &[(&str, &Path)]) -> Result<Vec<Digest>> {
    inputs
        .iter()
        .map(|(role, p)| file_digest(role, p))
        .collect()
}

/// The digest of a file.
pub fn file_digest(role: &str, path: &Path) -> Result<Digest> {
    let bytes = std::fs::read(path).map_err(|e| HistoryError::Io {
        path: path.display().to_string(),
        source: e,
    })?;
    Ok(Digest {
        role: role.to_string(),
        path: path.display().to_string(),
        sha256: sha256_hex(&bytes),
    })
}

/// This machine's name (Linux `/proc`, else `HOSTNAME` / `COMPUTERNAME`, else `unknown`).
pub fn host_name() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .ok()
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .or_else(|| std::env::var("HOSTNAME").ok())
        .or_else(|| std::env::var("COMPUTERNAME").ok())
        .unwrap_or_else(|| "unknown".into())
}
