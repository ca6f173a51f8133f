//! Validation against the tracker (paper eq. 22 and 23; see the module docs of
//! [`super`]): visit seeded work holes with the TCP, measure the reflector, compare with the
//! nominal hole in {P}.

use super::drive::{Rig, drive};
use super::journal::Journal;
use super::sequence::{finish_validation, validation_plan};
use super::{Arm, Progress, WorkflowError};
use crate::cell::Cell;
use crate::eki::EkiLink;
use crate::measure::Instrument;
use crate::station::{Stats, Validation};
use nalgebra::Vector3;
use reentry_kinematics::frames::Transform;
use reentry_metrology::points::Hole;

/// What a validation needs besides the devices.
#[derive(Debug, Clone)]
pub struct ValidateInput<'a> {
    /// The cell.
    pub cell: &'a Cell,
    /// The arm.
    pub arm: &'a Arm,
    /// M_T_P from station.json.
    pub product_in_tracker: Transform,
    /// B_T_P from station.json.
    pub product_in_base: Transform,
    /// ΔT to apply (`None`: the calibrated frames as they are).
    pub correction: Option<Transform>,
    /// The validation holes ([`super::targets::validation_holes`]).
    pub holes: &'a [Hole],
    /// Journal stage name (distinguishes validations in one journal).
    pub stage: &'a str,
}

/// Visit each hole and return the error per pose, mm, in hole order.
pub async fn validate(
    input: ValidateInput<'_>,
    link: &mut EkiLink,
    tracker: &mut Instrument,
    journal: &mut Journal,
    progress: &dyn Progress,
) -> Result<Validation, WorkflowError> {
    let status = input.arm.status();
    let vectors = validate_vectors(input, link, tracker, journal, progress).await?;
    Ok(validation_of(&vectors, status))
}

/// Mean, max and per-pose errors of the error vectors, measured in arm configuration
/// `status` (every pose: [`super::Mover::tcp`] plans them all in the home's).
pub(crate) fn validation_of(vectors: &[Vector3<f64>], status: u8) -> Validation {
    let errors: Vec<f64> = vectors.iter().map(|e| e.norm()).collect();
    Validation {
        error_mm: Stats::of(&errors),
        errors_mm: errors,
        arm_status: Some(status),
    }
}

/// [`validate()`] with the error vectors inv(M_T_P)·M_p − P_p in {P}, mm, in hole order.
pub(crate) async fn validate_vectors(
    input: ValidateInput<'_>,
    link: &mut EkiLink,
    tracker: &mut Instrument,
    journal: &mut Journal,
    progress: &dyn Progress,
) -> Result<Vec<Vector3<f64>>, WorkflowError> {
    let correction = input.correction.unwrap_or_else(Transform::identity);
    let base_t_product = correction * input.product_in_base;
    let plan = validation_plan(
        input.stage,
        input.holes,
        &base_t_product,
        &input.arm.roll,
        input.cell.krl.approach_mm,
    )?;
    let rig = Rig {
        link,
        tracker: Some(tracker),
        scanner: None,
    };
    let records = drive(&plan, input.cell, input.arm, rig, journal, progress).await?;
    finish_validation(input.holes, &input.product_in_tracker, &records)
}
