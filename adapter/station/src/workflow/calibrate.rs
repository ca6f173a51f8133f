//! The initial calibration (see the module docs of [`super`]): home, A1 and A2 sweeps,
//! product features, M_T_B, M_T_P, B_T_P. Validation is [`super::validate()`].

use super::drive::{Rig, drive};
use super::journal::Journal;
use super::sequence::{
    STAGE_A1, STAGE_A2, STAGE_FEATURES, calibrated_frames, features_plan, finish_points,
    finish_sweep, solve_base, sweep_plan,
};
use super::targets::sweep_stops;
use super::{Arm, Progress, WorkflowError};
use crate::cell::Cell;
use crate::eki::EkiLink;
use crate::measure::Instrument;
use crate::station::{CircleSummary, Provenance, Residual, StationFile, matrix6_rows};
use nalgebra::Vector3;
use reentry_kinematics::frames::FrameJson;
use reentry_metrology::points::PointSet;

/// What the calibration needs besides the devices.
#[derive(Debug, Clone)]
pub struct CalibrateInput<'a> {
    /// The cell.
    pub cell: &'a Cell,
    /// The arm.
    pub arm: &'a Arm,
    /// Product features, nominal in {P}.
    pub features: &'a PointSet,
    /// Provenance stamped into station.json.
    pub provenance: Provenance,
}

/// Run the calibration: sweeps, features, frames. The returned station has no
/// validation yet.
pub async fn calibrate(
    input: CalibrateInput<'_>,
    link: &mut EkiLink,
    tracker: &mut Instrument,
    journal: &mut Journal,
    progress: &dyn Progress,
) -> Result<StationFile, WorkflowError> {
    let cell = input.cell;
    let arm = input.arm;
    // Every sweep stop is checked against the limits before anything moves.
    let a1 = sweep_stops(&arm.robot, &arm.home, 1, &cell.calibration.a1_sweep)?;
    let a2 = sweep_stops(&arm.robot, &arm.home, 2, &cell.calibration.a2_sweep)?;
    if input.features.points.len() < 3 {
        return Err(WorkflowError::Config(format!(
            "{}: {} feature(s), the product best fit needs at least 3",
            input.features.source,
            input.features.points.len()
        )));
    }
    let (a1_pts, a2_pts) = {
        let p1 = sweep_plan(STAGE_A1, &a1);
        let p2 = sweep_plan(STAGE_A2, &a2);
        let r1 = drive(
            &p1,
            cell,
            arm,
            tracker_rig(link, tracker),
            journal,
            progress,
        )
        .await?;
        let r2 = drive(
            &p2,
            cell,
            arm,
            tracker_rig(link, tracker),
            journal,
            progress,
        )
        .await?;
        (finish_sweep(&a1, &r1)?, finish_sweep(&a2, &r2)?)
    };
    let base = solve_base(arm, &a1_pts, &a2_pts)?;
    let plan = features_plan(STAGE_FEATURES, input.features);
    let records = drive(
        &plan,
        cell,
        arm,
        tracker_rig(link, tracker),
        journal,
        progress,
    )
    .await?;
    let measured: Vec<Vector3<f64>> = finish_points(&plan, &records)?
        .iter()
        .map(|r| Vector3::from(r.p))
        .collect();
    let frames = calibrated_frames(cell, base, &input.features.coords(), &measured)?;
    let (base, fit) = (&frames.base, &frames.product_fit);
    let (m_t_b, m_t_p, b_t_p) = (base.base_in_tracker, fit.transform, frames.product_in_base);
    let residuals = input
        .features
        .points
        .iter()
        .zip(fit.residuals.iter().zip(&fit.outlier))
        .map(|(f, (r, o))| Residual {
            name: f.name.clone(),
            residual_mm: *r,
            outlier: *o,
        })
        .collect();
    Ok(StationFile {
        cell: cell.name.clone(),
        base_in_tracker: FrameJson::from_transform(&m_t_b),
        product_in_tracker: FrameJson::from_transform(&m_t_p),
        product_in_base: FrameJson::from_transform(&b_t_p),
        a1_circle: circle_summary(&base.circles[0]),
        a2_circle: circle_summary(&base.circles[1]),
        product_residuals: residuals,
        product_rms_mm: fit.rms_mm,
        covariance: matrix6_rows(&fit.covariance),
        validation: None,
        rehearsal: None,
        // What the station can compensate with so far: `run_calibrate` sets the cell's
        // method once it has measured what that method needs.
        method: crate::cell::CompensationMethod::Cad,
        tracked: None,
        provenance: input.provenance,
    })
}

fn tracker_rig<'a>(link: &'a mut EkiLink, tracker: &'a mut Instrument) -> Rig<'a> {
    Rig {
        link,
        tracker: Some(tracker),
        scanner: None,
    }
}

fn circle_summary(c: &reentry_metrology::geometry::circle::Circle) -> CircleSummary {
    CircleSummary {
        center: c.center.into(),
        normal: c.normal.into_inner().into(),
        radius: c.radius,
        rms_mm: c.rms_mm,
        arc_deg: c.arc_deg,
    }
}
