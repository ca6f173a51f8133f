//! Validation against the tracker (paper eq. 22 and 23; see the module docs of
//! [`super`]): visit seeded work holes with the TCP, measure the reflector, compare with the
//! nominal hole in {P}.

use super::journal::{Device, Journal};
use super::targets::hole_pose;
use super::{Arm, Mover, Progress, Recorder, WorkflowError};
use crate::cell::Cell;
use crate::eki::EkiLink;
use crate::frames::Transform;
use crate::measure::Instrument;
use crate::points::Hole;
use crate::station::{Stats, Validation};
use nalgebra::{Point3, Vector3};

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
    let p_t_m = input.product_in_tracker.inverse();
    let stage = input.stage;
    let mut mover = Mover::home(link, input.arm).await?;
    let mut rec = Recorder::new(
        journal,
        tracker,
        Device::Tracker,
        input.cell.tracker.retries,
    );
    progress.begin(stage, input.holes.len());
    let mut errors = Vec::with_capacity(input.holes.len());
    for (i, h) in input.holes.iter().enumerate() {
        // Never a feature's name: the tracker must measure the reflector at the TCP.
        let name = format!("V{:02}_{}", i + 1, h.name);
        let (r, resumed) = match rec.find(stage, &name) {
            Some(r) => (r, true),
            None => {
                let target = base_t_product * hole_pose(h, &input.arm.roll)?;
                mover
                    .tcp(&target, &format!("validation hole {}", h.name))
                    .await?;
                (rec.take(stage, &name, None, None).await?, false)
            }
        };
        progress.step(&name, resumed);
        let in_p = p_t_m * Point3::from(r.p);
        errors.push(in_p.coords - h.p);
    }
    progress.end();
    mover.axis(&input.arm.home).await?;
    Ok(errors)
}
