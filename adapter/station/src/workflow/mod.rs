//! The station workflow: drive the robot through the calibration sweeps and the hole
//! visits over the EKI link, take the measurements, journal them, solve, check, and hand
//! back the result files' contents. The CLI (and the demo) call these stages; they do not
//! parse arguments or print.
//!
//! # Measurement model
//!
//! Frames as in docs/design.md: M tracker, B robot base at calibration, B' base now, P product,
//! T tool (TCP). The controller only knows its nominal kinematics: every pose it reports
//! or executes is a nominal-model pose.
//!
//! **The tool.** Every Cartesian target, and every pose the controller reports, is its
//! `TOOL_DATA[controller.tool]`; the workflow plans with the cell's `tool`, so the two
//! must agree. Before a stage moves anything, [`run::Devices::ensure_tool`] reads the
//! controller's tool back (two GET_POSEs at standstill, with tool 0 — the flange — and
//! with `controller.tool`: inv(flange)·TCP, in the controller's own kinematics, so a
//! controller with another model than the nominal one is checked as well) and compares
//! it with the cell's (within [`run::TOOL_TOLERANCE_MM`] / [`run::TOOL_TOLERANCE_DEG`]).
//! A different tool refuses the stage unless the cell says `controller.set_tool = true`;
//! then it is written (SET_TOOL) once, read back, and reported. The stages themselves
//! never write it.
//!
//! **The arm configuration.** Every Cartesian target (validation poses, reference-hole
//! scans) is planned in one arm configuration, the KUKA Status of `calibration.home`
//! ([`Arm::status`], 2 for the default home): among the inverse solutions with that
//! Status, the one nearest to the current joints ([`Arm::reach`]); a target reachable
//! only in another configuration is refused with its name, and validation holes are
//! chosen among those reachable in it. A drilling program keeps the same one (`PTP
//! XHOME`, then LINs keep the Status), so the validation measures the configuration the
//! holes are drilled in — the arm's error differs between the two wrist branches of one
//! pose by tenths of a mm, and at home both branches are about as near. station.json
//! records it (`validation.arm_status`); `compensate`, `validate` and `krl` refuse a
//! station validated in another ([`run::check_configuration`]).
//!
//! **Calibrate** ([`calibrate()`]): PTP_AXIS to `calibration.home`; the A1 sweep
//! (`calibration.a1_sweep` angles of A1, the other joints at home), then the A2 sweep —
//! every stop checked against the joint limits before the first motion. At each stop the
//! tracker measures the reflector at the TCP (`A1_00`, …, `A2_00`, …). The two circles
//! give M_T_B ([`reentry_metrology::geometry::base`], with the A2 height of the robot model). The
//! tracker then measures every product feature by name (the operator's handheld
//! reflector; features CSV, nominal in {P}); the best fit nominal → measured gives M_T_P;
//! B_T_P = inv(M_T_B)·M_T_P (paper eq. 2).
//!
//! **Validate** ([`validate()`], paper eq. 22 and 23): at N seeded work holes
//! ([`targets::validation_holes`]) the TCP is commanded, as a drilling program reaches a
//! hole (PTP to the approach point `krl.approach_mm` out along the hole axis, then LIN, so
//! the arm arrives from the drill's side: backlash), to `C·B_T_P·P_T_T(hole)` with C = I
//! (initial calibration, and the uncompensated figure after a re-entry) or C = ΔT (after
//! compensation); the tracker measures the reflector M_p; the error is
//! e = ‖inv(M_T_P)·M_p − P_p‖. For C = I before any re-entry this equals the paper's eq. 22
//! e = ‖inv(M_T_B)·M_p − B_T_P·P_p‖ (the two differ by the rigid map inv(M_T_B)).
//!
//! **Compensate** ([`compensate()`], after a re-entry, no tracker): for each reference hole
//! the TCP goes to the scan pose (`compensation.scan_standoff_mm` out along the hole axis,
//! computed with the calibrated B_T_P); GET_POSE reads the controller's TCP pose B'_T_T;
//! the scanner reports the hole centre T_p in the tool frame; q_i = B'_T_T·T_p and
//! p_i = B_T_P·P_i. The weighted rigid fit q ≈ ΔT·p ([`reentry_metrology::geometry::fit`]; robust per
//! `compensation.robust`) gives ΔT = B'_T_B with its covariance and outlier report. σ is
//! estimated from the residuals: a reference hole's error is dominated by the arm's
//! absolute accuracy at the scan pose, not by the scanner's noise. The product in the
//! current base is ΔT·B_T_P. A ΔT beyond `compensation.max_translation_mm` /
//! `max_rotation_deg` is refused ([`check_plausible`]) unless forced.
//!
//! **Methods** (`compensation.method`, recorded in station.json `method` by the
//! calibration; `compensate` uses the station's): `cad` fits p_i = B_T_P·P_i as above;
//! `differential` fits the rehearsal readings q⁰_i to the readings now; `tracked` (the
//! default) fits the reference holes as the tracker measured them at the calibration
//! (hole adapter, `measure_hole`; mapped into the base with inv(M_T_B)) to the readings
//! corrected by the scanner's hand-eye offset, which the calibration estimated from the
//! tracker's TCP reading at each rehearsal scan pose ([`tracked`], the study's math too).
//! `tracked` and `differential` need the rehearsal (the scanner at the calibration; with
//! them it runs even without validation poses, its `validation` then empty).
//!
//! **Rehearsal and predicted error.** While the tracker is still there, the calibration
//! (after its eq. 22 validation, and only with a scanner connected) scans every reference
//! hole once as a compensation would (journal stage `rehearsal`) and stores the readings
//! q⁰ with the eq. 22 error vectors in station.json (`rehearsal`). A compensation then
//! predicts with [`crate::advisor::RehearsalModel`] (the accuracy study's model, ≈ 95 %
//! coverage): the largest √(Q² + r95(TRE_n(x) + C_u(x))²) over the work holes (C_u: the cell's
//! declared budgets of what the validation does not see, `advisor::UnseenBudget`), and refuses (unless
//! forced) readings that changed since the rehearsal by σ_n > 4·σ_scanner, naming the hole
//! that changed most. Without a rehearsal (older station files) the prediction is the
//! largest 95 % radius of the fit's own uncertainty over the work holes — optimistic, it
//! omits the arm's error at the drilling poses; reentry.json says which (`prediction`:
//! `rehearsal` or `fit_only`).
//!
//! # Nothing lost
//!
//! Every measurement is appended to a [`journal::Journal`] (JSON lines, flushed and
//! fsynced) the moment it is taken. A stage finds what an interrupted attempt of the same
//! run already measured and skips both the move and the measurement. The EKI link itself
//! reconnects after a drop without losing or repeating a motion ([`crate::eki`]).
//!
//! # One sequence, three drivers
//!
//! Every stage is written once, sans-IO, in [`sequence`]: the plan of its visits (where the
//! arm goes, what is measured there) and the solve of its records. [`drive`] executes a
//! plan over EKI with the journal (a recorded take is replayed, not measured again); the
//! simulated cell's driver (`reentry_fixtures::sim_cell`) executes the same plans for the
//! study and the reference-hole advisor.
//!
//! This module does no argument parsing and no printing; progress goes to a
//! [`Progress`] the caller supplies.

mod calibrate;
mod compensate;
pub mod drive;
pub mod journal;
pub mod run;
pub mod sequence;
pub mod targets;
pub mod tracked;
mod validate;

pub use calibrate::{CalibrateInput, calibrate};
pub use compensate::{
    CompensateInput, Compensation, check_plausible, compensate, rehearsal_in_method_form,
};
pub use validate::{ValidateInput, validate};

use crate::cell::Cell;
use crate::eki::{EkiError, EkiLink};
use crate::measure::{Instrument, MeasureError, Measurement, Reading};
use journal::{Device, Journal, Record};
use nalgebra::Vector3;
use reentry_kinematics::frames::{Kuka, Transform};
use reentry_kinematics::robot::RobotModel;
use reentry_metrology::error::Error;
use reentry_metrology::geometry::FitError;

/// Why a workflow stage stopped.
#[derive(Debug, thiserror::Error)]
pub enum WorkflowError {
    /// The controller link failed or the controller refused a command.
    #[error(transparent)]
    Eki(#[from] EkiError),
    /// A measurement failed (after its retries) or the device misbehaved.
    #[error(transparent)]
    Measure(#[from] MeasureError),
    /// A fit refused its input.
    #[error("{what}: {source}")]
    Fit {
        /// Which fit.
        what: String,
        /// Why.
        #[source]
        source: FitError,
    },
    /// A target lies outside the joint limits or the nominal arm's reach.
    #[error("{what}: {reason}")]
    Limits {
        /// Which target.
        what: String,
        /// Why.
        reason: String,
    },
    /// The solved correction is beyond the cell's plausibility limits.
    #[error(
        "correction of {translation_mm:.3} mm / {rotation_deg:.4}° is beyond the plausibility limits ({max_translation_mm} mm / {max_rotation_deg}°): check the reference holes and the station, or force it"
    )]
    Implausible {
        /// Translation of ΔT, mm.
        translation_mm: f64,
        /// Rotation of ΔT, degrees.
        rotation_deg: f64,
        /// The translation limit, mm.
        max_translation_mm: f64,
        /// The rotation limit, degrees.
        max_rotation_deg: f64,
    },
    /// The reference readings changed since the calibration's rehearsal by more than
    /// noise explains (σ_n above [`crate::advisor::MAX_CHANGE_FACTOR`]·σ_scanner).
    #[error(
        "the reference readings changed since the rehearsal by σ {sigma_new_mm:.4} mm per coordinate (limit {limit_mm:.4} mm), most at hole {hole} ({change_mm:.3} mm): check that hole and the scanner, or force it"
    )]
    ChangedSinceRehearsal {
        /// The hole whose residual changed most.
        hole: String,
        /// ‖r_i − r⁰_i‖ of that hole, mm.
        change_mm: f64,
        /// σ_n, mm.
        sigma_new_mm: f64,
        /// The limit on σ_n, mm.
        limit_mm: f64,
    },
    /// The cell or the inputs ask for something the workflow cannot do.
    #[error("{0}")]
    Config(String),
    /// Reading or writing a file failed.
    #[error(transparent)]
    Core(#[from] Error),
}

impl WorkflowError {
    fn fit(what: &str) -> impl FnOnce(FitError) -> Self + '_ {
        move |source| Self::Fit {
            what: what.to_string(),
            source,
        }
    }
}

/// Feedback of a running stage (the CLI draws progress bars with it).
pub trait Progress: Sync {
    /// A stage starts with `total` steps.
    fn begin(&self, stage: &str, total: usize);
    /// One step done; `resumed` when it came from the journal.
    fn step(&self, name: &str, resumed: bool);
    /// The stage is over.
    fn end(&self);
}

/// A [`Progress`] that shows nothing.
#[derive(Debug, Clone, Copy, Default)]
pub struct Silent;

impl Progress for Silent {
    fn begin(&self, _: &str, _: usize) {}
    fn step(&self, _: &str, _: bool) {}
    fn end(&self) {}
}

/// The arm as the workflow plans with it: nominal model, tool, roll reference, home.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Arm {
    /// The nominal kinematics (what the controller believes).
    pub robot: RobotModel,
    /// flange_T_tool of the cell's tool.
    pub tool: Transform,
    /// Unit roll reference in {P} (`krl.roll_reference`).
    pub roll: Vector3<f64>,
    /// Home joints, degrees.
    pub home: [f64; 6],
}

impl Arm {
    /// The arm of a cell.
    pub fn of_cell(cell: &Cell) -> Result<Self, WorkflowError> {
        Ok(Self {
            robot: RobotModel::kr500_r2830(),
            tool: cell.tool.to_transform(),
            roll: targets::roll_reference(cell)?,
            home: cell.calibration.home,
        })
    }
}

impl Arm {
    /// KUKA Status of the home pose: the arm configuration (shoulder, elbow and wrist
    /// side) of every Cartesian target the workflow plans, and the one a drilling program
    /// keeps over its LINs after `PTP XHOME`.
    pub fn status(&self) -> u8 {
        self.robot.status_turn(&self.home).0
    }

    /// The joints that put the TCP at `base_t_tcp` in the home configuration
    /// ([`Self::status`]), nearest to `current`, within the joint limits; refused, naming
    /// `what`, when the pose is reachable only in another configuration
    /// ([`targets::reach_in`]).
    pub fn reach(
        &self,
        base_t_tcp: &Transform,
        current: &[f64; 6],
        what: &str,
    ) -> Result<reentry_kinematics::robot::IkSolution, WorkflowError> {
        targets::HomeReach::of(self).reach(base_t_tcp, current, what)
    }
}

/// Moves the arm over the link, keeping the last commanded joints to pick the nearest IK
/// solution in the home configuration (and to check limits) before every Cartesian
/// target.
pub(crate) struct Mover<'a> {
    link: &'a mut EkiLink,
    arm: &'a Arm,
    joints: [f64; 6],
}

impl<'a> Mover<'a> {
    /// A mover that sends the arm home. It never writes the controller's tool: the
    /// stages assume `TOOL_DATA[controller.tool]` is the cell's tool, which
    /// [`run::Devices::ensure_tool`] checks (and writes only when the cell allows it).
    pub(crate) async fn home(link: &'a mut EkiLink, arm: &'a Arm) -> Result<Self, WorkflowError> {
        arm.robot
            .check_limits(&arm.home)
            .map_err(|e| WorkflowError::Limits {
                what: "home pose".into(),
                reason: e.to_string(),
            })?;
        link.ptp_axis(&arm.home).await?;
        Ok(Self {
            link,
            arm,
            joints: arm.home,
        })
    }

    /// Axis move (limits checked by the caller, see [`targets::sweep_stops`]).
    pub(crate) async fn axis(&mut self, joints: &[f64; 6]) -> Result<(), WorkflowError> {
        self.link.ptp_axis(joints).await?;
        self.joints = *joints;
        Ok(())
    }

    /// Put the TCP at `base_t_tcp` (robot base coordinates) in the home configuration
    /// ([`Arm::reach`]; the PTP carries that Status and the solution's Turn): refused
    /// before moving when the nominal arm cannot reach it within its limits in that
    /// configuration.
    pub(crate) async fn tcp(
        &mut self,
        base_t_tcp: &Transform,
        what: &str,
    ) -> Result<(), WorkflowError> {
        let sol = self.arm.reach(base_t_tcp, &self.joints, what)?;
        self.link
            .ptp(&Kuka::from_transform(base_t_tcp), sol.status, sol.turn)
            .await?;
        self.joints = sol.joints;
        Ok(())
    }

    /// LIN of the TCP to `base_t_tcp`: it keeps the configuration, so the target is checked
    /// in the home configuration nearest to the joints last commanded (refused before
    /// moving when out of reach there).
    pub(crate) async fn lin(
        &mut self,
        base_t_tcp: &Transform,
        what: &str,
    ) -> Result<(), WorkflowError> {
        let sol = self.arm.reach(base_t_tcp, &self.joints, what)?;
        self.link.lin(&Kuka::from_transform(base_t_tcp)).await?;
        self.joints = sol.joints;
        Ok(())
    }

    /// The controller's TCP pose in its base (GET_POSE).
    pub(crate) async fn pose(&mut self) -> Result<Transform, WorkflowError> {
        Ok(self.link.pose().await?.to_transform())
    }
}

/// Takes the measurements of one instrument into the journal.
pub(crate) struct Recorder<'a> {
    pub(crate) journal: &'a mut Journal,
    instrument: &'a mut Instrument,
    device: Device,
    attempts: u32,
}

impl<'a> Recorder<'a> {
    pub(crate) fn new(
        journal: &'a mut Journal,
        instrument: &'a mut Instrument,
        device: Device,
        attempts: u32,
    ) -> Self {
        Self {
            journal,
            instrument,
            device,
            attempts,
        }
    }

    /// Measure `name` as `what` (retrying device failures) and journal it before
    /// returning it.
    pub(crate) async fn take_as(
        &mut self,
        stage: &str,
        name: &str,
        what: Reading,
        angle_deg: Option<f64>,
        pose: Option<Kuka>,
    ) -> Result<Record, WorkflowError> {
        let (m, failures): (Measurement, u32) = self
            .instrument
            .measure_retrying_as(name, what, self.attempts)
            .await?;
        let r = Record {
            stage: stage.into(),
            name: name.into(),
            device: self.device,
            p: [m.p.x, m.p.y, m.p.z],
            sigma_mm: m.sigma_mm,
            angle_deg,
            pose,
            failures,
        };
        self.journal.append(r.clone())?;
        Ok(r)
    }
}
