//! The online compensation after a re-entry (see the module docs of [`super`]): scan the
//! reference holes, fit ΔT = B'_T_B with its covariance, check it is plausible.

use super::drive::{Rig, drive};
use super::journal::Journal;
use super::sequence::{finish_scans, scan_plan};
use super::tracked::{corrected_reading, hole_in_base};
use super::{Arm, Progress, WorkflowError};
use crate::advisor::{MAX_CHANGE_FACTOR, RehearsalModel, UnseenBudget};
use crate::cell::{Cell, CompensationMethod, CompensationSection};
use crate::eki::EkiLink;
use crate::measure::Instrument;
use crate::station::{
    Prediction, Provenance, ReentryFile, Rehearsal, Residual, StationFile, TrackedCalibration,
    matrix6_rows,
};
use nalgebra::{Point3, Vector3};
use reentry_kinematics::frames::{FrameJson, Transform, rotation_angle_deg};
use reentry_metrology::geometry::fit::{FitOptions, RigidFit, rigid_fit};
use reentry_metrology::points::Hole;

/// What the compensation needs besides the devices.
#[derive(Debug, Clone)]
pub struct CompensateInput<'a> {
    /// The cell.
    pub cell: &'a Cell,
    /// The arm.
    pub arm: &'a Arm,
    /// B_T_P from station.json.
    pub product_in_base: Transform,
    /// Reference holes (≥ 3), nominal in {P}.
    pub reference_holes: &'a [Hole],
    /// Work holes, nominal in {P} (for the predicted error).
    pub work_holes: &'a [Hole],
    /// The rehearsal of station.json (`None`: predict from the fit alone).
    pub rehearsal: Option<&'a Rehearsal>,
    /// The station's method.
    pub method: CompensationMethod,
    /// What method `tracked` measured at the calibration (station.json `tracked`).
    pub tracked: Option<&'a TrackedCalibration>,
    /// M_T_B from station.json (maps the tracked holes into the calibrated base).
    pub base_in_tracker: Transform,
    /// The product best-fit of station.json: its covariance (rotation rad, then translation
    /// mm) and M_T_P.
    pub product_fit: (nalgebra::Matrix6<f64>, Transform),
    /// Accept a correction beyond the plausibility limits, or readings that changed since
    /// the rehearsal by more than noise.
    pub force: bool,
    /// Provenance stamped into reentry.json.
    pub provenance: Provenance,
}

/// The result of a compensation.
#[derive(Debug, Clone)]
pub struct Compensation {
    /// The contents of reentry.json.
    pub file: ReentryFile,
    /// ΔT = B'_T_B.
    pub correction: Transform,
    /// The full fit (covariance, centroid, …).
    pub fit: RigidFit,
    /// The largest 95 % error of ΔT alone (the fit's uncertainty, no arm error) over the
    /// work holes, mm: `predicted_max_error_95_mm` of a station without a rehearsal.
    pub fit_max_error_95_mm: f64,
    /// The rehearsal model behind `predicted_max_error_95_mm` (`None`: fit only); its
    /// [`RehearsalModel::predicted_95`] is the per-hole figure.
    pub model: Option<RehearsalModel>,
    /// The CAD reference holes through B_T_P, p_i = B_T_P·P_i, in hole order (what the
    /// `cad` method and the paper's plain fit map).
    pub cad_nominal: Vec<Vector3<f64>>,
    /// The raw readings q_i = B'_T_T·T_p, in hole order.
    pub readings: Vec<Vector3<f64>>,
}

pub(crate) use super::sequence::STAGE_SCAN;

/// Refuse a ΔT beyond the cell's plausibility limits (translation of ΔT in mm, rotation
/// angle in degrees).
pub fn check_plausible(dt: &Transform, limits: &CompensationSection) -> Result<(), WorkflowError> {
    let translation_mm = dt.translation.vector.norm();
    let rotation_deg = rotation_angle_deg(dt);
    let ok = translation_mm <= limits.max_translation_mm && rotation_deg <= limits.max_rotation_deg;
    if ok {
        Ok(())
    } else {
        Err(WorkflowError::Implausible {
            translation_mm,
            rotation_deg,
            max_translation_mm: limits.max_translation_mm,
            max_rotation_deg: limits.max_rotation_deg,
        })
    }
}

pub(crate) use super::sequence::Scans;

/// Which holes a scan visits, planned with which frame, under which journal stage.
#[derive(Clone, Copy)]
pub(crate) struct ScanJob<'a> {
    /// The calibrated B_T_P every scan pose is computed from.
    pub b_t_p: &'a Transform,
    /// The holes, in scan order.
    pub holes: &'a [Hole],
    /// The journal stage of the scans.
    pub stage: &'a str,
}

/// Scan `job.holes` as a compensation does (journal stage `job.stage`): the TCP at each
/// scan pose (computed with the calibrated `job.b_t_p`), GET_POSE, the scanner's reading;
/// returns the nominal p_i = B_T_P·P_i and the measured q_i = B'_T_T·T_p, in hole order.
/// With the rig's tracker it also reads the reflector at the TCP at each scan pose, before
/// the scan (journal stage [`super::sequence::tcp_stage`]). A hole the journal already
/// holds is neither visited nor measured again; when an interrupted run journalled only
/// one reading of a pose, the arm goes there again for the other (the two then stand on
/// two arrivals, apart by the arm's repeatability).
pub(crate) async fn scan_holes(
    cell: &Cell,
    arm: &Arm,
    job: ScanJob<'_>,
    rig: Rig<'_>,
    journal: &mut Journal,
    progress: &dyn Progress,
) -> Result<Scans, WorkflowError> {
    let ScanJob {
        b_t_p,
        holes,
        stage,
    } = job;
    // Every scan pose is computed (and its reach checked when moving) from the calibration.
    let plan = scan_plan(
        stage,
        holes,
        b_t_p,
        &arm.roll,
        cell.compensation.scan_standoff_mm,
        rig.tracker.is_some(),
    )?;
    let records = drive(&plan, cell, arm, rig, journal, progress).await?;
    finish_scans(holes, b_t_p, &records)
}

/// Scan every reference hole and solve ΔT.
pub async fn compensate(
    input: CompensateInput<'_>,
    link: &mut EkiLink,
    scanner: &mut Instrument,
    journal: &mut Journal,
    progress: &dyn Progress,
) -> Result<Compensation, WorkflowError> {
    let cell = input.cell;
    let arm = input.arm;
    let holes = input.reference_holes;
    if holes.len() < 3 {
        return Err(WorkflowError::Config(format!(
            "{} reference hole(s), the compensation needs at least 3",
            holes.len()
        )));
    }
    let b_t_p = input.product_in_base;
    let job = ScanJob {
        b_t_p: &b_t_p,
        holes,
        stage: STAGE_SCAN,
    };
    let rig = Rig {
        link,
        tracker: None,
        scanner: Some(scanner),
    };
    let scans = scan_holes(cell, arm, job, rig, journal, progress).await?;
    let points = fit_points(&input, &scans)?;

    let opts = FitOptions {
        robust: cell.compensation.robust,
        ..FitOptions::default()
    };
    let what = format!(
        "re-entry correction (reference holes, method {})",
        input.method
    );
    let fit = rigid_fit(&points.p, &points.q, None, &opts).map_err(WorkflowError::fit(&what))?;
    let dt = fit.transform;
    let plausible = check_plausible(&dt, &cell.compensation);
    let mut forced = plausible.is_err();
    if !input.force {
        plausible?;
    }
    let model = model_of(&input, &points, &fit);
    if let Some(m) = &model
        && !m.consistent(cell.scanner.sigma_mm)
    {
        forced = true;
        if !input.force {
            return Err(changed_since_rehearsal(m, holes, cell));
        }
    }
    let (fit_only, predicted, prediction) = predict_work_holes(&input, &fit, model.as_ref());
    let file = ReentryFile {
        cell: cell.name.clone(),
        method: input.method,
        correction: FrameJson::from_transform(&dt),
        product_in_base: FrameJson::from_transform(&(dt * b_t_p)),
        covariance: matrix6_rows(&fit.covariance),
        residuals: residuals_of(holes, &fit),
        rms_mm: fit.rms_mm,
        max_residual_mm: fit.max_residual_mm,
        sigma_mm: fit.sigma_mm,
        removed: fit.removed.iter().map(|&i| holes[i].name.clone()).collect(),
        predicted_max_error_95_mm: predicted,
        prediction,
        rehearsal_change_sigma_mm: model.as_ref().map(|m| m.sigma_new_mm),
        forced,
        validation: None,
        provenance: input.provenance,
    };
    Ok(Compensation {
        file,
        correction: dt,
        fit,
        fit_max_error_95_mm: fit_only,
        model,
        cad_nominal: scans.nominal,
        readings: scans.measured,
    })
}

/// The rehearsal model of the compensation (`None` without a rehearsal of every hole),
/// with what the validation does not see: the cell's declared budgets, and the product
/// best-fit's error for the methods that do not absorb it (the fit against CAD through
/// B_T_P does).
fn model_of(
    input: &CompensateInput<'_>,
    points: &FitPoints,
    fit: &RigidFit,
) -> Option<RehearsalModel> {
    let product = matches!(
        input.method,
        CompensationMethod::Tracked | CompensationMethod::Differential
    )
    .then_some(input.product_fit);
    let FitPoints { p, q0, q } = points;
    match (input.rehearsal, q0) {
        (Some(r), Some(q0)) => rehearsal_model(r, p, q0, q, fit, &input.product_in_base),
        _ => None,
    }
    .map(|m| m.with_unseen(UnseenBudget::of_cell(input.cell, product)))
}

/// The refusal of readings that changed since the rehearsal by more than noise, naming
/// the hole that changed most.
fn changed_since_rehearsal(m: &RehearsalModel, holes: &[Hole], cell: &Cell) -> WorkflowError {
    let (hole, change_mm) = match m.most_changed {
        Some(i) => (holes[i].name.clone(), m.most_changed_mm),
        None => ("(none left)".to_string(), f64::NAN),
    };
    WorkflowError::ChangedSinceRehearsal {
        hole,
        change_mm,
        sigma_new_mm: m.sigma_new_mm,
        limit_mm: MAX_CHANGE_FACTOR * cell.scanner.sigma_mm,
    }
}

/// The largest predicted 95 % error over the work holes: of the fit alone, and the one
/// reentry.json carries (the rehearsal model's when there is one) with its kind.
fn predict_work_holes(
    input: &CompensateInput<'_>,
    fit: &RigidFit,
    model: Option<&RehearsalModel>,
) -> (f64, f64, Prediction) {
    let b_t_p = input.product_in_base;
    // Over the work holes (the study predicts at its validation poses, a sample of them):
    // with the rehearsal each hole's figure is √(Q² + r95(TRE_n + C_u)²), the largest at the hole
    // farthest from the reference holes' centroid. It holds for holes drilled in the arm
    // configuration of the validation poses (see `RehearsalModel`).
    let fit_only = input
        .work_holes
        .iter()
        .map(|h| fit.predicted_error_95(&(b_t_p * Point3::from(h.p)).coords))
        .fold(0.0_f64, f64::max);
    let predicted = match model {
        Some(m) => input
            .work_holes
            .iter()
            .map(|h| m.predicted_95(&b_t_p, &h.p))
            .fold(0.0_f64, f64::max),
        None => fit_only,
    };
    let prediction = match model {
        Some(_) => Prediction::Rehearsal,
        None => Prediction::FitOnly,
    };
    (fit_only, predicted, prediction)
}

/// The fit's residual and outlier flag per reference hole.
fn residuals_of(holes: &[Hole], fit: &RigidFit) -> Vec<Residual> {
    holes
        .iter()
        .zip(fit.residuals.iter().zip(&fit.outlier))
        .map(|(h, (r, o))| Residual {
            name: h.name.clone(),
            residual_mm: *r,
            outlier: *o,
        })
        .collect()
}

/// What a method fits: p → q, and the rehearsal's q⁰ in the same form (`None`: no
/// rehearsal of every hole), in hole order.
struct FitPoints {
    p: Vec<Vector3<f64>>,
    q0: Option<Vec<Vector3<f64>>>,
    q: Vec<Vector3<f64>>,
}

/// (p, q0) of [`rehearsal_in_method_form`], in hole order (mm, calibrated base).
pub type MethodPoints = (Vec<Vector3<f64>>, Vec<Vector3<f64>>);

/// The station's own side of the fit, for `holes`, in the form of `method`: (p, q0), the
/// points the re-entry fit maps from and the rehearsal's readings in the same form.
/// `cad`: the CAD holes through B_T_P and the rehearsal scans; `differential`: the
/// rehearsal scans twice; `tracked`: the hole-adapter measurements in the calibrated base
/// and the hand-eye-corrected rehearsal scans. `None` when station.json lacks a hole's
/// rehearsal scan (or, for `tracked`, its measurement or the scan's pose).
pub fn rehearsal_in_method_form(
    station: &StationFile,
    base_in_tracker: &Transform,
    product_in_base: &Transform,
    holes: &[&Hole],
) -> Option<MethodPoints> {
    let rehearsal = station.rehearsal.as_ref()?;
    let scan = |name: &str| rehearsal.scans.iter().find(|s| s.name == name);
    let raw: Vec<Vector3<f64>> = holes
        .iter()
        .map(|h| scan(&h.name).map(|s| Vector3::from(s.q)))
        .collect::<Option<_>>()?;
    match station.method {
        CompensationMethod::Cad => {
            let p = holes
                .iter()
                .map(|h| (product_in_base * Point3::from(h.p)).coords)
                .collect();
            Some((p, raw))
        }
        CompensationMethod::Differential => Some((raw.clone(), raw)),
        CompensationMethod::Tracked => {
            let t = station.tracked.as_ref()?;
            let b_t_m = base_in_tracker.inverse();
            let delta = Vector3::from(t.hand_eye.offset_mm);
            let mut p = Vec::with_capacity(holes.len());
            let mut q0 = Vec::with_capacity(holes.len());
            for h in holes {
                let m = t.holes.iter().find(|m| m.name == h.name)?;
                p.push(hole_in_base(&b_t_m, &Vector3::from(m.in_tracker)));
                let s = scan(&h.name)?;
                let rot = s.pose?.to_transform().rotation;
                q0.push(corrected_reading(&Vector3::from(s.q), &rot, &delta));
            }
            Some((p, q0))
        }
    }
}

/// The points the station's method fits (see [`crate::cell::CompensationMethod`]).
fn fit_points(input: &CompensateInput<'_>, scans: &Scans) -> Result<FitPoints, WorkflowError> {
    let holes = input.reference_holes;
    let rehearsed = |name: &str| {
        input
            .rehearsal
            .and_then(|r| r.scans.iter().find(|s| s.name == name))
    };
    let q0_raw: Option<Vec<Vector3<f64>>> = holes
        .iter()
        .map(|h| rehearsed(&h.name).map(|s| Vector3::from(s.q)))
        .collect();
    let missing = |what: &str, name: &str| {
        WorkflowError::Config(format!(
            "the station (method {}) has no {what} of reference hole {name}: calibrate again with this cell's reference holes",
            input.method
        ))
    };
    match input.method {
        CompensationMethod::Cad => Ok(FitPoints {
            p: scans.nominal.clone(),
            q0: q0_raw,
            q: scans.measured.clone(),
        }),
        CompensationMethod::Differential => {
            let q0 = holes
                .iter()
                .map(|h| {
                    rehearsed(&h.name)
                        .map(|s| Vector3::from(s.q))
                        .ok_or_else(|| missing("rehearsal scan", &h.name))
                })
                .collect::<Result<Vec<_>, _>>()?;
            Ok(FitPoints {
                p: q0.clone(),
                q0: Some(q0),
                q: scans.measured.clone(),
            })
        }
        CompensationMethod::Tracked => {
            let t = input
                .tracked
                .ok_or_else(|| missing("tracked calibration", "(any)"))?;
            let b_t_m = input.base_in_tracker.inverse();
            let delta = Vector3::from(t.hand_eye.offset_mm);
            let p = holes
                .iter()
                .map(|h| {
                    t.holes
                        .iter()
                        .find(|m| m.name == h.name)
                        .map(|m| hole_in_base(&b_t_m, &Vector3::from(m.in_tracker)))
                        .ok_or_else(|| missing("hole-adapter measurement", &h.name))
                })
                .collect::<Result<Vec<_>, _>>()?;
            let q = scans
                .measured
                .iter()
                .zip(&scans.poses)
                .map(|(q, pose)| corrected_reading(q, &pose.to_transform().rotation, &delta))
                .collect();
            // The rehearsal in the same form (for the prediction): corrected with the
            // poses of the rehearsal's own scans.
            let q0 = holes
                .iter()
                .map(|h| {
                    let s = rehearsed(&h.name)?;
                    let pose = s.pose?;
                    Some(corrected_reading(
                        &Vector3::from(s.q),
                        &pose.to_transform().rotation,
                        &delta,
                    ))
                })
                .collect();
            Ok(FitPoints { p, q0, q })
        }
    }
}

/// The rehearsal model of a re-entry `fit` of p → q_now with the rehearsal's readings q0
/// (all in hole order, in the method's form); `None` when it cannot be fitted or the
/// rehearsal has no validation vectors.
fn rehearsal_model(
    rehearsal: &Rehearsal,
    p: &[Vector3<f64>],
    q0: &[Vector3<f64>],
    q_now: &[Vector3<f64>],
    fit: &RigidFit,
    b_t_p: &Transform,
) -> Option<RehearsalModel> {
    let validation: Vec<(Vector3<f64>, Vector3<f64>)> = rehearsal
        .validation
        .iter()
        .map(|v| (Vector3::from(v.p), Vector3::from(v.error_mm)))
        .collect();
    RehearsalModel::new(p, q0, q_now, fit, b_t_p, &validation)
}

#[cfg(test)]
mod tests {
    use super::*;
    use reentry_kinematics::frames::Kuka;

    #[test]
    fn plausibility_limits() {
        let limits = CompensationSection::default();
        let ok = Kuka::new(3.0, -2.0, 1.0, 0.2, 0.0, 0.1).to_transform();
        assert!(check_plausible(&ok, &limits).is_ok());
        let far = Kuka::new(25.0, 0.0, 0.0, 0.0, 0.0, 0.0).to_transform();
        let e = check_plausible(&far, &limits).unwrap_err().to_string();
        assert!(e.contains("25.000 mm"), "{e}");
        let turned = Kuka::new(1.0, 0.0, 0.0, 1.5, 0.0, 0.0).to_transform();
        assert!(matches!(
            check_plausible(&turned, &limits),
            Err(WorkflowError::Implausible { rotation_deg, .. }) if (rotation_deg - 1.5).abs() < 1e-9
        ));
    }
}
