//! The station sequence, sans-IO: every stage as the visits it makes and the solve of
//! what they measured. A [`Plan`] lists, in order, where the arm goes and what is measured
//! there; a driver executes it and hands back one [`Record`] per [`Take`]; the stage's
//! `finish` function turns the records into its result. Nothing here moves, reads a
//! socket, a file or the clock.
//!
//! Three drivers execute the same plans:
//! - the EKI driver ([`super::drive::drive`]): motions over the EKI link, measurements from
//!   the tracker and scanner sources, every record journalled before it is used;
//! - the journal: a take already in the stage journal is replayed instead of measured,
//!   and a visit whose takes are all there is not moved to (resume = replay);
//! - the in-process simulated cell (`reentry_fixtures::sim_cell`): the study and the
//!   advisor, without sockets.
//!
//! Motions: a plan with any motion starts and ends at `calibration.home` (the drivers add
//! those two axis moves). Cartesian targets are solved in the home configuration
//! ([`super::Arm::reach`]) by the driver, nearest to the joints it last commanded.

use super::journal::{Device, Record};
use super::targets::{SweepStop, hole_pose, scan_pose};
use super::{Arm, WorkflowError};
use crate::cell::Cell;
use crate::measure::Reading;
use nalgebra::{Point3, Vector3};
use reentry_kinematics::frames::{Kuka, Transform};
use reentry_metrology::geometry::base::{BaseFrame, base_frame, product_frame, product_in_base};
use reentry_metrology::geometry::fit::{FitOptions, RigidFit};
use reentry_metrology::points::{Hole, PointSet};

/// Journal stage of the A1 sweep.
pub const STAGE_A1: &str = "a1";
/// Journal stage of the A2 sweep.
pub const STAGE_A2: &str = "a2";
/// Journal stage of the product features.
pub const STAGE_FEATURES: &str = "features";
/// Journal stage of the calibration's validation (eq. 22).
pub const STAGE_VALIDATE: &str = "validate";
/// Journal stage of the rehearsal scans at the calibration.
pub const STAGE_REHEARSAL: &str = "rehearsal";
/// Journal stage of the tracker's hole-adapter readings of the reference holes (method
/// `tracked`).
pub const STAGE_HOLES: &str = "holes";
/// Journal stage of the compensation's scans after a re-entry.
pub const STAGE_SCAN: &str = "scan";

/// Where the arm goes before the takes of a visit.
#[derive(Debug, Clone, PartialEq)]
pub enum Motion {
    /// PTP_AXIS to these joints, degrees (limits checked when the plan was made).
    Axis([f64; 6]),
    /// PTP of the TCP to `target` (base coordinates).
    Ptp {
        /// B_T_T of the target.
        target: Transform,
        /// What the target is, for a refusal.
        what: String,
    },
    /// As a drilling program reaches a hole: PTP to `approach`, then LIN to `target`
    /// (the arm arrives from the side the drill does, which matters to its backlash).
    Drill {
        /// B_T_T of the approach point (`krl.approach_mm` out along the hole axis).
        approach: Transform,
        /// B_T_T at the hole.
        target: Transform,
        /// What the target is, for a refusal.
        what: String,
    },
}

/// What a take measures.
#[derive(Debug, Clone, PartialEq)]
pub enum Probe {
    /// The tracker, the reflector at the TCP.
    Reflector,
    /// The tracker, the operator's handheld reflector on a product feature (nominal in {P}).
    Feature {
        /// Nominal position in {P}, mm.
        nominal: Vector3<f64>,
    },
    /// The tracker, through a hole adapter in a product hole.
    HoleAdapter {
        /// The hole (nominal in {P}).
        hole: Hole,
    },
    /// The scanner: the hole centre in its view, in the tool frame.
    Scanner {
        /// The hole aimed at (nominal in {P}).
        hole: Hole,
    },
}

impl Probe {
    /// The instrument that takes it.
    pub fn device(&self) -> Device {
        match self {
            Self::Scanner { .. } => Device::Scanner,
            _ => Device::Tracker,
        }
    }

    /// What the instrument is asked for.
    pub fn reading(&self) -> Reading {
        match self {
            Self::HoleAdapter { .. } => Reading::HoleAdapter,
            _ => Reading::Point,
        }
    }
}

/// One measurement, journalled as (`stage`, `name`).
#[derive(Debug, Clone, PartialEq)]
pub struct Take {
    /// Journal stage.
    pub stage: String,
    /// Measurement name, unique within its stage.
    pub name: String,
    /// What is measured.
    pub probe: Probe,
    /// Commanded angle of a sweep stop, degrees (recorded with the measurement).
    pub angle_deg: Option<f64>,
}

/// One stop of a plan: an optional motion, the controller's TCP pose read when asked
/// (recorded with every take of the visit), then the takes in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Visit {
    /// Name shown in the progress.
    pub label: String,
    /// Where the arm goes first (`None`: it stays).
    pub motion: Option<Motion>,
    /// Read the controller's TCP pose (GET_POSE) after the motion.
    pub read_pose: bool,
    /// The measurements, in order.
    pub takes: Vec<Take>,
}

/// A stage's visits, in order.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Stage name shown in the progress.
    pub stage: String,
    /// The visits.
    pub visits: Vec<Visit>,
}

impl Plan {
    /// Whether any visit moves the arm (then the plan starts and ends at home).
    pub fn moves(&self) -> bool {
        self.visits.iter().any(|v| v.motion.is_some())
    }
}

/// The records of a plan, one list per visit, one record per take, in plan order.
pub type Records = Vec<Vec<Record>>;

fn one<'a>(records: &'a [Record], what: &str) -> Result<&'a Record, WorkflowError> {
    records
        .first()
        .ok_or_else(|| WorkflowError::Config(format!("no record of {what}")))
}

/// The sweep of one joint: at each stop the tracker reads the reflector at the TCP.
pub fn sweep_plan(stage: &str, stops: &[SweepStop]) -> Plan {
    Plan {
        stage: stage.into(),
        visits: stops
            .iter()
            .map(|s| Visit {
                label: s.name.clone(),
                motion: Some(Motion::Axis(s.joints)),
                read_pose: false,
                takes: vec![Take {
                    stage: stage.into(),
                    name: s.name.clone(),
                    probe: Probe::Reflector,
                    angle_deg: Some(s.angle_deg),
                }],
            })
            .collect(),
    }
}

/// A sweep's points in {M} with their commanded angles (the recorded angle if any).
pub fn finish_sweep(
    stops: &[SweepStop],
    records: &Records,
) -> Result<Vec<(Vector3<f64>, f64)>, WorkflowError> {
    stops
        .iter()
        .zip(records)
        .map(|(s, r)| {
            let r = one(r, &s.name)?;
            Ok((Vector3::from(r.p), r.angle_deg.unwrap_or(s.angle_deg)))
        })
        .collect()
}

/// The product features, by name, with the operator's handheld reflector (no motion).
pub fn features_plan(stage: &str, features: &PointSet) -> Plan {
    Plan {
        stage: stage.into(),
        visits: features
            .points
            .iter()
            .map(|f| Visit {
                label: f.name.clone(),
                motion: None,
                read_pose: false,
                takes: vec![Take {
                    stage: stage.into(),
                    name: f.name.clone(),
                    probe: Probe::Feature {
                        nominal: Vector3::from(f.p),
                    },
                    angle_deg: None,
                }],
            })
            .collect(),
    }
}

/// The first record of each visit, in {M} (features, hole adapters).
pub fn finish_points(plan: &Plan, records: &Records) -> Result<Vec<Record>, WorkflowError> {
    plan.visits
        .iter()
        .zip(records)
        .map(|(v, r)| one(r, &v.label).cloned())
        .collect()
}

/// What the calibration solves from its sweeps and features.
#[derive(Debug, Clone)]
pub struct CalibratedFrames {
    /// The base frame M_T_B with the two circles.
    pub base: BaseFrame,
    /// The product best fit nominal → measured (M_T_P, covariance, residuals).
    pub product_fit: RigidFit,
    /// B_T_P = inv(M_T_B)·M_T_P (paper eq. 2).
    pub product_in_base: Transform,
}

/// M_T_B from the A1 and A2 sweeps (points in {M} with their commanded angles).
pub fn solve_base(
    arm: &Arm,
    a1: &[(Vector3<f64>, f64)],
    a2: &[(Vector3<f64>, f64)],
) -> Result<BaseFrame, WorkflowError> {
    base_frame(a1, a2, arm.robot.geometry.a2_height)
        .map_err(WorkflowError::fit("base frame from the A1 and A2 sweeps"))
}

/// Solve the calibration from the base frame and the features (`nominal` in {P},
/// `measured` in {M}): M_T_P and B_T_P. The product fit is robust per
/// `compensation.robust`, σ estimated from the residuals (which carry the features' own
/// errors besides the tracker's) and floored at the cell's tracker noise: the covariance
/// and the collinearity refusal never assume a better tracker than the cell says.
pub fn calibrated_frames(
    cell: &Cell,
    base: BaseFrame,
    nominal: &[Vector3<f64>],
    measured: &[Vector3<f64>],
) -> Result<CalibratedFrames, WorkflowError> {
    let opts = FitOptions {
        robust: cell.compensation.robust,
        min_sigma_mm: cell.tracker.sigma_mm,
        ..FitOptions::default()
    };
    let product_fit = product_frame(nominal, measured, None, &opts)
        .map_err(WorkflowError::fit("product best fit (features)"))?;
    let product_in_base = product_in_base(&base.base_in_tracker, &product_fit.transform);
    Ok(CalibratedFrames {
        base,
        product_fit,
        product_in_base,
    })
}

/// Journal name of validation pose `i` (0-based) at `hole`: never a feature's name, the
/// tracker must measure the reflector at the TCP.
pub fn validation_name(i: usize, hole: &str) -> String {
    format!("V{:02}_{hole}", i + 1)
}

/// A validation (paper eq. 22 and 23): each hole is reached as the drilling program
/// reaches it, the TCP commanded to `base_t_product`·P_T_T(hole) from the approach point
/// `approach_mm` out along its axis, and the tracker reads the reflector.
pub fn validation_plan(
    stage: &str,
    holes: &[Hole],
    base_t_product: &Transform,
    roll: &Vector3<f64>,
    approach_mm: f64,
) -> Result<Plan, WorkflowError> {
    Ok(ValidationTargets::new(holes, roll, approach_mm)?.plan(stage, base_t_product))
}

/// What [`validation_plan`] computes per hole before `base_t_product` enters: the
/// approach and hole poses in {P} and the names. A caller that validates several
/// corrections at the same holes (the accuracy study: every variant) computes them once;
/// each plan is then two products and copies per hole, the same plan bit for bit.
#[derive(Debug, Clone, PartialEq)]
pub struct ValidationTargets {
    holes: Vec<ValidationTarget>,
}

#[derive(Debug, Clone, PartialEq)]
struct ValidationTarget {
    name: String,
    what: String,
    approach: Transform,
    hole: Transform,
}

impl ValidationTargets {
    /// The targets of `holes` (see [`validation_plan`]).
    pub fn new(
        holes: &[Hole],
        roll: &Vector3<f64>,
        approach_mm: f64,
    ) -> Result<Self, WorkflowError> {
        let holes = holes
            .iter()
            .enumerate()
            .map(|(i, h)| {
                Ok(ValidationTarget {
                    name: validation_name(i, &h.name),
                    what: format!("validation hole {}", h.name),
                    approach: scan_pose(h, roll, approach_mm)?,
                    hole: hole_pose(h, roll)?,
                })
            })
            .collect::<Result<_, WorkflowError>>()?;
        Ok(Self { holes })
    }

    /// `plan` (one of these targets' plans) moved to the product at `base_t_product`: what
    /// [`plan`](Self::plan) would return, without building its names again.
    pub fn retarget(
        &self,
        plan: &mut Plan,
        base_t_product: &Transform,
    ) -> Result<(), WorkflowError> {
        if plan.visits.len() != self.holes.len() {
            return Err(WorkflowError::Config(format!(
                "a plan of {} visits for {} validation holes",
                plan.visits.len(),
                self.holes.len()
            )));
        }
        for (v, t) in plan.visits.iter_mut().zip(&self.holes) {
            match &mut v.motion {
                Some(Motion::Drill {
                    approach, target, ..
                }) if v.label == t.name => {
                    *approach = base_t_product * t.approach;
                    *target = base_t_product * t.hole;
                }
                _ => {
                    return Err(WorkflowError::Config(format!(
                        "visit {} is not validation pose {}",
                        v.label, t.name
                    )));
                }
            }
        }
        Ok(())
    }

    /// The plan with the product at `base_t_product`.
    pub fn plan(&self, stage: &str, base_t_product: &Transform) -> Plan {
        let visits = self
            .holes
            .iter()
            .map(|t| Visit {
                label: t.name.clone(),
                motion: Some(Motion::Drill {
                    approach: base_t_product * t.approach,
                    target: base_t_product * t.hole,
                    what: t.what.clone(),
                }),
                read_pose: false,
                takes: vec![Take {
                    stage: stage.into(),
                    name: t.name.clone(),
                    probe: Probe::Reflector,
                    angle_deg: None,
                }],
            })
            .collect();
        Plan {
            stage: stage.into(),
            visits,
        }
    }
}

/// The error vectors inv(M_T_P)·M_p − P_p in {P}, mm, in hole order.
pub fn finish_validation(
    holes: &[Hole],
    product_in_tracker: &Transform,
    records: &Records,
) -> Result<Vec<Vector3<f64>>, WorkflowError> {
    let p_t_m = product_in_tracker.inverse();
    holes
        .iter()
        .zip(records)
        .map(|(h, r)| {
            let r = one(r, &h.name)?;
            Ok((p_t_m * Point3::from(r.p)).coords - h.p)
        })
        .collect()
}

/// Journal stage of the tracker's TCP readings at the scan poses of stage `stage`.
pub fn tcp_stage(stage: &str) -> String {
    format!("{stage}_tcp")
}

/// Journal name of the tracker's TCP reading at the scan of hole `hole` (never a
/// feature's name: the tracker must read the reflector at the TCP).
pub fn tcp_name(hole: &str) -> String {
    format!("TCP_{hole}")
}

/// Scans of reference holes: the TCP to each scan pose (`standoff_mm` out along the hole
/// axis, planned with `b_t_p`), the controller's pose read, then (with `tracker`) the
/// tracker's reading of the reflector at the TCP, and the scanner's reading of the hole.
pub fn scan_plan(
    stage: &str,
    holes: &[Hole],
    b_t_p: &Transform,
    roll: &Vector3<f64>,
    standoff_mm: f64,
    tracker: bool,
) -> Result<Plan, WorkflowError> {
    let tcp = tcp_stage(stage);
    let visits = holes
        .iter()
        .map(|h| {
            let mut takes = Vec::with_capacity(2);
            if tracker {
                takes.push(Take {
                    stage: tcp.clone(),
                    name: tcp_name(&h.name),
                    probe: Probe::Reflector,
                    angle_deg: None,
                });
            }
            takes.push(Take {
                stage: stage.into(),
                name: h.name.clone(),
                probe: Probe::Scanner { hole: h.clone() },
                angle_deg: None,
            });
            Ok(Visit {
                label: h.name.clone(),
                motion: Some(Motion::Ptp {
                    target: b_t_p * scan_pose(h, roll, standoff_mm)?,
                    what: format!("scan of reference hole {}", h.name),
                }),
                read_pose: true,
                takes,
            })
        })
        .collect::<Result<_, WorkflowError>>()?;
    Ok(Plan {
        stage: stage.into(),
        visits,
    })
}

/// What scans of reference holes give.
#[derive(Debug, Clone, PartialEq)]
pub struct Scans {
    /// Nominal p_i = B_T_P·P_i.
    pub nominal: Vec<Vector3<f64>>,
    /// Readings q_i = B'_T_T·T_p.
    pub measured: Vec<Vector3<f64>>,
    /// The controller's reported TCP pose B'_T_T at each scan.
    pub poses: Vec<Kuka>,
    /// With a tracker: its reading of the reflector at the TCP at each scan pose, in {M}.
    pub tcp_in_tracker: Vec<Vector3<f64>>,
}

/// The scans of [`scan_plan`]'s records.
pub fn finish_scans(
    holes: &[Hole],
    b_t_p: &Transform,
    records: &Records,
) -> Result<Scans, WorkflowError> {
    let n = holes.len();
    let mut out = Scans {
        nominal: Vec::with_capacity(n),
        measured: Vec::with_capacity(n),
        poses: Vec::with_capacity(n),
        tcp_in_tracker: Vec::with_capacity(n),
    };
    for (h, rs) in holes.iter().zip(records) {
        let scan = rs
            .iter()
            .find(|r| r.device == Device::Scanner)
            .ok_or_else(|| WorkflowError::Config(format!("no scan of {}", h.name)))?;
        let pose = scan.pose.ok_or_else(|| {
            WorkflowError::Config(format!(
                "journal record of {} lacks the controller's pose",
                h.name
            ))
        })?;
        out.measured
            .push((pose.to_transform() * Point3::from(scan.p)).coords);
        out.poses.push(pose);
        out.nominal.push((b_t_p * Point3::from(h.p)).coords);
        if let Some(t) = rs.iter().find(|r| r.device == Device::Tracker) {
            out.tcp_in_tracker.push(Vector3::from(t.p));
        }
    }
    Ok(out)
}

/// The tracker reads every hole through a hole adapter (no motion; method `tracked`).
pub fn hole_adapter_plan(stage: &str, holes: &[Hole]) -> Plan {
    Plan {
        stage: stage.into(),
        visits: holes
            .iter()
            .map(|h| Visit {
                label: h.name.clone(),
                motion: None,
                read_pose: false,
                takes: vec![Take {
                    stage: stage.into(),
                    name: h.name.clone(),
                    probe: Probe::HoleAdapter { hole: h.clone() },
                    angle_deg: None,
                }],
            })
            .collect(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Unit;

    fn hole(name: &str, x: f64) -> Hole {
        Hole {
            name: name.into(),
            p: Vector3::new(x, 100.0, 0.0),
            axis: Unit::new_normalize(Vector3::z()),
            diameter: None,
            depth: None,
            line: 2,
        }
    }

    fn record(stage: &str, name: &str, device: Device, p: [f64; 3], pose: Option<Kuka>) -> Record {
        Record {
            stage: stage.into(),
            name: name.into(),
            device,
            p,
            sigma_mm: None,
            angle_deg: None,
            pose,
            failures: 0,
        }
    }

    #[test]
    fn a_scan_plan_reads_the_pose_and_the_tracker_before_the_scanner() -> Result<(), WorkflowError>
    {
        let holes = [hole("R1", 0.0), hole("R2", 500.0)];
        let roll = Vector3::x();
        let plan = scan_plan(
            "rehearsal",
            &holes,
            &Transform::identity(),
            &roll,
            100.0,
            true,
        )?;
        assert_eq!(plan.visits.len(), 2);
        let v = &plan.visits[1];
        assert!(v.read_pose);
        assert_eq!(v.takes[0].stage, "rehearsal_tcp");
        assert_eq!(v.takes[0].name, "TCP_R2");
        assert_eq!(v.takes[1].probe.device(), Device::Scanner);
        // The scan pose stands off along the hole axis (tool X points into the part).
        let Some(Motion::Ptp { target, .. }) = &v.motion else {
            panic!("a scan moves by PTP");
        };
        assert!((target.translation.vector - Vector3::new(500.0, 100.0, 100.0)).norm() < 1e-9);
        // A reading of (0, 0, 0) in the tool frame at a pose 100 mm above the hole is q =
        // the pose's origin; the nominal is the hole through B_T_P.
        let pose = Kuka::from_transform(target);
        let records = vec![
            vec![
                record(
                    "rehearsal_tcp",
                    "TCP_R1",
                    Device::Tracker,
                    [1.0, 2.0, 3.0],
                    None,
                ),
                record("rehearsal", "R1", Device::Scanner, [0.0; 3], Some(pose)),
            ],
            vec![
                record(
                    "rehearsal_tcp",
                    "TCP_R2",
                    Device::Tracker,
                    [4.0, 5.0, 6.0],
                    None,
                ),
                record("rehearsal", "R2", Device::Scanner, [0.0; 3], Some(pose)),
            ],
        ];
        let s = finish_scans(&holes, &Transform::identity(), &records)?;
        assert!((s.measured[1] - Vector3::new(500.0, 100.0, 100.0)).norm() < 1e-9);
        assert_eq!(s.nominal[0], holes[0].p);
        assert_eq!(
            s.tcp_in_tracker,
            vec![Vector3::new(1.0, 2.0, 3.0), Vector3::new(4.0, 5.0, 6.0)]
        );
        Ok(())
    }

    #[test]
    fn a_retargeted_validation_plan_is_the_plan_built_for_its_product() -> Result<(), WorkflowError>
    {
        let holes = [hole("H1", 250.0), hole("H2", 900.0)];
        let targets = ValidationTargets::new(&holes, &Vector3::x(), 150.0)?;
        let moved = Transform::new(Vector3::new(3.0, -2.0, 1.5), Vector3::new(1e-3, 0.0, 2e-3));
        let mut plan = targets.plan("validate", &Transform::identity());
        targets.retarget(&mut plan, &moved)?;
        assert_eq!(
            plan,
            validation_plan("validate", &holes, &moved, &Vector3::x(), 150.0)?
        );
        // A plan of other holes is refused, not moved.
        let other = ValidationTargets::new(&holes[..1], &Vector3::x(), 150.0)?;
        assert!(other.retarget(&mut plan, &moved).is_err());
        let swapped = ValidationTargets::new(
            &[hole("H2", 900.0), hole("H1", 250.0)],
            &Vector3::x(),
            150.0,
        )?;
        assert!(swapped.retarget(&mut plan, &moved).is_err());
        Ok(())
    }

    #[test]
    fn a_validation_approaches_each_hole_like_the_drill() -> Result<(), WorkflowError> {
        let holes = [hole("H7", 250.0)];
        let plan = validation_plan(
            "validate",
            &holes,
            &Transform::identity(),
            &Vector3::x(),
            150.0,
        )?;
        let v = &plan.visits[0];
        assert_eq!(v.takes[0].name, "V01_H7");
        let Some(Motion::Drill {
            approach, target, ..
        }) = &v.motion
        else {
            panic!("a validation pose is reached as the drill reaches it");
        };
        let d = approach.translation.vector - target.translation.vector;
        assert!((d - Vector3::new(0.0, 0.0, 150.0)).norm() < 1e-9, "{d}");
        // A reflector read exactly at the hole gives a zero error vector.
        let records = vec![vec![record(
            "validate",
            "V01_H7",
            Device::Tracker,
            [250.0, 100.0, 0.0],
            None,
        )]];
        let e = finish_validation(&holes, &Transform::identity(), &records)?;
        assert!(e[0].norm() < 1e-12);
        Ok(())
    }

    #[test]
    fn a_missing_record_is_an_error_not_a_panic() {
        let holes = [hole("H1", 0.0)];
        let r = finish_validation(&holes, &Transform::identity(), &vec![Vec::new()]);
        assert!(r.is_err());
    }
}
