//! The EKI driver of the station sequence ([`super::sequence`]): it executes a [`Plan`]
//! over the EKI link with the tracker and scanner sources, and replays the stage journal.
//!
//! For each visit: when every take is already in the journal (an interrupted attempt of
//! the same run measured it), the records are replayed and the arm does not move;
//! otherwise the arm moves ([`Mover`]), the controller's pose is read when the visit asks,
//! and each missing take is measured (device failures retried) and journalled (fsynced)
//! before it is used. A plan that moves starts and ends at `calibration.home`.

use super::journal::{Device, Journal, Record};
use super::sequence::{Motion, Plan, Records, Take};
use super::{Arm, Mover, Progress, Recorder, WorkflowError};
use crate::cell::Cell;
use crate::eki::EkiLink;
use crate::measure::Instrument;
use reentry_kinematics::frames::Kuka;

/// The devices a plan runs with (an instrument the plan needs and the rig lacks is a
/// configuration error naming it).
pub struct Rig<'a> {
    /// The EKI link to the controller.
    pub link: &'a mut EkiLink,
    /// The laser tracker.
    pub tracker: Option<&'a mut Instrument>,
    /// The scanner.
    pub scanner: Option<&'a mut Instrument>,
}

/// Execute `plan` (see the module docs): one record per take, in plan order.
pub async fn drive(
    plan: &Plan,
    cell: &Cell,
    arm: &Arm,
    rig: Rig<'_>,
    journal: &mut Journal,
    progress: &dyn Progress,
) -> Result<Records, WorkflowError> {
    let Rig {
        link,
        mut tracker,
        mut scanner,
    } = rig;
    let mut mover = match plan.moves() {
        true => Some(Mover::home(link, arm).await?),
        false => None,
    };
    progress.begin(&plan.stage, plan.visits.len());
    let mut out = Vec::with_capacity(plan.visits.len());
    for v in &plan.visits {
        let found: Vec<Option<Record>> = v
            .takes
            .iter()
            .map(|t| journal.find(&t.stage, &t.name).cloned())
            .collect();
        let resumed = found.iter().all(Option::is_some);
        let mut records = Vec::with_capacity(v.takes.len());
        let mut pose = None;
        if !resumed {
            if let (Some(m), Some(motion)) = (mover.as_mut(), &v.motion) {
                go(m, motion).await?;
            }
            if v.read_pose {
                let m = mover.as_mut().ok_or_else(|| {
                    WorkflowError::Config(format!("{}: a pose read without a motion", v.label))
                })?;
                pose = Some(Kuka::from_transform(&m.pose().await?));
            }
        }
        for (t, f) in v.takes.iter().zip(found) {
            let r = match f {
                Some(r) => r,
                None => {
                    let instrument = match t.probe.device() {
                        Device::Tracker => tracker.as_deref_mut(),
                        Device::Scanner => scanner.as_deref_mut(),
                    };
                    take(t, instrument, cell, journal, pose).await?
                }
            };
            records.push(r);
        }
        progress.step(&v.label, resumed);
        out.push(records);
    }
    progress.end();
    if let Some(m) = mover.as_mut() {
        m.axis(&arm.home).await?;
    }
    Ok(out)
}

async fn go(m: &mut Mover<'_>, motion: &Motion) -> Result<(), WorkflowError> {
    match motion {
        Motion::Axis(joints) => m.axis(joints).await,
        Motion::Ptp { target, what } => m.tcp(target, what).await,
        Motion::Drill {
            approach,
            target,
            what,
        } => {
            m.tcp(approach, &format!("approach of {what}")).await?;
            m.lin(target, what).await
        }
    }
}

async fn take(
    t: &Take,
    instrument: Option<&mut Instrument>,
    cell: &Cell,
    journal: &mut Journal,
    pose: Option<Kuka>,
) -> Result<Record, WorkflowError> {
    let device = t.probe.device();
    let (instrument, retries) = match (instrument, device) {
        (Some(i), Device::Tracker) => (i, cell.tracker.retries),
        (Some(i), Device::Scanner) => (i, cell.scanner.retries),
        (None, d) => {
            return Err(WorkflowError::Config(format!(
                "{} {}: no {} connected",
                t.stage,
                t.name,
                match d {
                    Device::Tracker => "tracker",
                    Device::Scanner => "scanner",
                }
            )));
        }
    };
    let mut rec = Recorder::new(journal, instrument, device, retries);
    rec.take_as(&t.stage, &t.name, t.probe.reading(), t.angle_deg, pose)
        .await
}
