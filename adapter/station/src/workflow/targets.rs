//! Where the robot goes: sweep stops, the validation holes (a seeded, reproducible choice
//! of work holes the nominal arm can reach), the TCP pose at a hole and the scanner's
//! stand-off pose above a reference hole.
//!
//! The TCP pose at a hole is [`tool_frame`] (the drilling programs of `reentry krl` use
//! it too): origin at the hole's surface position, tool X into the material (along
//! −axis), tool Z from `krl.roll_reference`. This module computes poses and checks them
//! against the nominal model's joint limits; it moves nothing.

use crate::cell::{Cell, Sweep};
use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use reentry_kinematics::frames::Transform;
use reentry_kinematics::robot::{IkSolution, RobotModel};
use reentry_metrology::points::{Hole, printable};

use super::{Arm, WorkflowError};

/// Smallest sine of the angle between a hole axis and the roll reference (≈ 2.9°): closer
/// to parallel, the roll would swing wildly between neighbouring holes.
pub const MIN_ROLL_SIN: f64 = 0.05;

/// A hole whose axis is (nearly) parallel to the roll reference: its tool roll is undefined.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error(
    "hole {hole} (line {line}): its axis is within {deg:.1}° of krl.roll_reference, so the tool roll is undefined; choose another roll_reference"
)]
pub struct RollError {
    /// Hole name (printable).
    pub hole: String,
    /// Line in the holes file.
    pub line: usize,
    /// The angle limit, degrees.
    pub deg: f64,
}

/// The tool frame at a hole, in {P}: origin at the hole's surface position, X along −axis
/// (into the material), Z the component of `roll_reference` orthogonal to the axis.
/// `roll_reference` must be a unit vector.
pub fn tool_frame(hole: &Hole, roll_reference: &Vector3<f64>) -> Result<Transform, RollError> {
    let r = hole_rotation(hole, roll_reference)?;
    Ok(Transform::from_parts(
        Translation3::from(hole.p),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r)),
    ))
}

/// The rotation of [`tool_frame`] (columns: tool X, Y, Z in {P}).
pub fn hole_rotation(hole: &Hole, reference: &Vector3<f64>) -> Result<Matrix3<f64>, RollError> {
    let x = -hole.axis.into_inner();
    let z = reference - x * reference.dot(&x);
    let n = z.norm();
    if n.is_nan() || n < MIN_ROLL_SIN {
        return Err(RollError {
            hole: printable(&hole.name),
            line: hole.line,
            deg: MIN_ROLL_SIN.asin().to_degrees(),
        });
    }
    let z = z / n;
    let y = z.cross(&x);
    Ok(Matrix3::from_columns(&[x, y, z]))
}

/// One stop of a joint sweep.
#[derive(Debug, Clone, PartialEq)]
pub struct SweepStop {
    /// Measurement name (`A1_00`, …).
    pub name: String,
    /// Commanded angle of the swept joint, degrees.
    pub angle_deg: f64,
    /// All six commanded joints, degrees.
    pub joints: [f64; 6],
}

/// The stops of the sweep of joint `axis` (1-based) from `home`, named `A{axis}_{i:02}`,
/// every one checked against the joint limits before anything moves.
pub fn sweep_stops(
    robot: &RobotModel,
    home: &[f64; 6],
    axis: usize,
    sweep: &Sweep,
) -> Result<Vec<SweepStop>, WorkflowError> {
    sweep
        .angles()
        .into_iter()
        .enumerate()
        .map(|(i, angle_deg)| {
            let mut joints = *home;
            joints[axis - 1] = angle_deg;
            let name = format!("A{axis}_{i:02}");
            robot
                .check_limits(&joints)
                .map_err(|e| WorkflowError::Limits {
                    what: format!("sweep stop {name}"),
                    reason: e.to_string(),
                })?;
            Ok(SweepStop {
                name,
                angle_deg,
                joints,
            })
        })
        .collect()
}

/// The unit roll reference of the cell (`krl.roll_reference`).
pub fn roll_reference(cell: &Cell) -> Result<Vector3<f64>, WorkflowError> {
    let r = Vector3::from(cell.krl.roll_reference);
    let n = r.norm();
    if !(n.is_finite() && n > 1e-9) {
        return Err(WorkflowError::Config(
            "krl.roll_reference must be a non-zero finite vector".into(),
        ));
    }
    Ok(r / n)
}

/// P_T_T at a hole: the TCP pose in {P} (see the module docs).
pub fn hole_pose(hole: &Hole, roll: &Vector3<f64>) -> Result<Transform, WorkflowError> {
    tool_frame(hole, roll).map_err(|e| WorkflowError::Config(e.to_string()))
}

/// P_T_T of the scanner above a hole: the hole pose moved `standoff_mm` out along the hole
/// axis (tool X points into the material, so this is −standoff along tool X).
pub fn scan_pose(
    hole: &Hole,
    roll: &Vector3<f64>,
    standoff_mm: f64,
) -> Result<Transform, WorkflowError> {
    Ok(Translation3::from(hole.axis.into_inner() * standoff_mm) * hole_pose(hole, roll)?)
}

/// The joints the nominal arm needs to put the TCP at `base_t_tcp` in the arm
/// configuration of `current` (its KUKA Status), nearest to `current`, within the joint
/// limits: [`reach_in`] with `current`'s Status. Callers pass the home joints (or joints
/// reached from home this way), so this plans in the home configuration, the one a
/// drilling program keeps after its `PTP XHOME`.
pub fn reach(
    robot: &RobotModel,
    tool: &Transform,
    base_t_tcp: &Transform,
    current: &[f64; 6],
    what: &str,
) -> Result<IkSolution, WorkflowError> {
    let (status, _) = robot.status_turn(current);
    reach_in(robot, tool, base_t_tcp, status, current, what)
}

/// The joints the nominal arm needs to put the TCP at `base_t_tcp` with KUKA Status
/// `status`: among the solutions within the joint limits with that Status, the one
/// nearest to `current` (smallest largest joint change, then the sum of squared changes,
/// as [`RobotModel::ik_nearest`]); its Turn is whatever that solution has. Refused, naming
/// `what`, when the pose is out of reach or reachable only in another configuration: the
/// arm's error differs between configurations by tenths of a mm, so a target measured in
/// one says nothing about a hole drilled in another.
pub fn reach_in(
    robot: &RobotModel,
    tool: &Transform,
    base_t_tcp: &Transform,
    status: u8,
    current: &[f64; 6],
    what: &str,
) -> Result<IkSolution, WorkflowError> {
    reach_flange(robot, &(base_t_tcp * tool.inverse()), status, current, what)
}

/// [`reach_in`] of the flange pose `flange` (base_T_tcp · tool⁻¹).
fn reach_flange(
    robot: &RobotModel,
    flange: &Transform,
    status: u8,
    current: &[f64; 6],
    what: &str,
) -> Result<IkSolution, WorkflowError> {
    // The same solution as the search below, without building the list; the list only
    // to say why there is none.
    if let Some(s) = robot.ik_nearest_in_status(flange, status, current) {
        return Ok(s);
    }
    let all = robot.ik(flange);
    if all.is_empty() {
        // No solution at all: the model says why (out of reach, or which limit).
        let reason = match robot.ik_nearest(flange, current) {
            Err(e) => e.to_string(),
            Ok(_) => "no inverse solution within the joint limits".to_string(),
        };
        return Err(WorkflowError::Limits {
            what: what.to_string(),
            reason,
        });
    }
    let best = all
        .iter()
        .filter(|s| s.status == status)
        .map(|s| {
            (
                reentry_kinematics::robot::joint_move_cost(&s.joints, current),
                s,
            )
        })
        .min_by(|(a, _), (b, _)| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
    match best {
        Some((_, s)) => Ok(*s),
        None => {
            let mut others: Vec<u8> = all.iter().map(|s| s.status).collect();
            others.sort_unstable();
            others.dedup();
            let others: Vec<String> = others.iter().map(u8::to_string).collect();
            Err(WorkflowError::Limits {
                what: what.to_string(),
                reason: format!(
                    "reachable within the joint limits only in arm configuration Status {}, not in Status {status} (the home pose's, which the drilling programs keep)",
                    others.join(", ")
                ),
            })
        }
    }
}

/// [`Arm::reach`] with what every call shares computed once: the home pose's Status and
/// the tool's inverse (the accuracy study plans ~1800 targets per trial, and these were
/// a sixth of each). The same solutions, bit for bit.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HomeReach {
    robot: RobotModel,
    tool_inverse: Transform,
    status: u8,
    home: [f64; 6],
}

impl HomeReach {
    /// The planner of `arm`.
    pub fn of(arm: &Arm) -> Self {
        Self {
            robot: arm.robot,
            tool_inverse: arm.tool.inverse(),
            status: arm.status(),
            home: arm.home,
        }
    }

    /// [`Arm::reach`] from the home joints.
    pub fn from_home(
        &self,
        base_t_tcp: &Transform,
        what: &str,
    ) -> Result<IkSolution, WorkflowError> {
        self.reach(base_t_tcp, &self.home, what)
    }

    /// [`Arm::reach`]: the joints that put the TCP at `base_t_tcp` in the home
    /// configuration, nearest to `current`.
    pub fn reach(
        &self,
        base_t_tcp: &Transform,
        current: &[f64; 6],
        what: &str,
    ) -> Result<IkSolution, WorkflowError> {
        let flange = base_t_tcp * self.tool_inverse;
        reach_flange(&self.robot, &flange, self.status, current, what)
    }
}

/// A reproducible choice of `n` distinct work holes whose TCP pose (via `base_t_product`)
/// the nominal arm reaches within its limits in the home configuration ([`Arm::reach`]):
/// the holes are shuffled with `seed`
/// (SplitMix64 + Fisher–Yates, so the choice does not depend on a crate's version) and
/// taken in that order, skipping the unreachable ones. Fewer than `n` reachable holes is an
/// error.
pub fn validation_holes(
    arm: &Arm,
    holes: &[Hole],
    base_t_product: &Transform,
    n: usize,
    seed: u64,
) -> Result<Vec<Hole>, WorkflowError> {
    let chosen = validation_holes_reached(arm, holes, base_t_product, n, seed)?;
    Ok(chosen.into_iter().map(|(h, _)| h).collect())
}

/// [`validation_holes`] with the solution that reaches each (a caller that plans the
/// holes' approaches needs it again).
pub fn validation_holes_reached(
    arm: &Arm,
    holes: &[Hole],
    base_t_product: &Transform,
    n: usize,
    seed: u64,
) -> Result<Vec<(Hole, IkSolution)>, WorkflowError> {
    let mut order: Vec<usize> = (0..holes.len()).collect();
    let mut rng = SplitMix64(seed);
    for i in (1..order.len()).rev() {
        let j = (rng.next() % (i as u64 + 1)) as usize;
        order.swap(i, j);
    }
    let reach = HomeReach::of(arm);
    let mut out = Vec::with_capacity(n);
    for i in order {
        if out.len() == n {
            break;
        }
        let h = &holes[i];
        let Ok(pose) = hole_pose(h, &arm.roll) else {
            continue;
        };
        let target = base_t_product * pose;
        if let Ok(sol) = reach.from_home(&target, &h.name) {
            out.push((h.clone(), sol));
        }
    }
    if out.len() < n {
        return Err(WorkflowError::Config(format!(
            "only {} of {} work holes are reachable for validation, {n} asked for",
            out.len(),
            holes.len()
        )));
    }
    Ok(out)
}

/// SplitMix64 (Steele, Lea, Flood 2014): a tiny, fixed, well-mixed generator.
struct SplitMix64(u64);

impl SplitMix64 {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Unit};
    use reentry_kinematics::robot::HOME;

    fn hole(name: &str, p: Vector3<f64>) -> Hole {
        Hole {
            name: name.into(),
            p,
            axis: Unit::new_normalize(Vector3::new(0.0, 0.0, 1.0)),
            diameter: None,
            depth: None,
            line: 1,
        }
    }

    #[test]
    fn sweeps_are_checked_before_moving() {
        let robot = RobotModel::kr500_r2830();
        let ok = Sweep {
            from_deg: -40.0,
            to_deg: 40.0,
            points: 5,
        };
        let stops = sweep_stops(&robot, &HOME, 1, &ok).unwrap();
        assert_eq!(stops.len(), 5);
        assert_eq!(stops[4].name, "A1_04");
        assert_eq!(stops[4].joints, [40.0, -90.0, 90.0, 0.0, 90.0, 0.0]);
        let bad = Sweep {
            from_deg: -140.0,
            to_deg: -60.0,
            points: 5,
        };
        let e = sweep_stops(&robot, &HOME, 2, &bad).unwrap_err().to_string();
        assert!(e.contains("A2_00"), "{e}");
    }

    /// The default sweeps keep 5° from every joint limit, and on the A2 sweep the TCP of
    /// a 400 mm tool (the sample cell's) stays 0.5 m above the floor.
    #[test]
    fn default_sweeps_keep_off_the_limits_and_the_floor() {
        let robot = RobotModel::kr500_r2830();
        let cal = crate::cell::CalibrationSection::default();
        let tool = Transform::translation(400.0, 0.0, 0.0);
        for (axis, s) in [(1, &cal.a1_sweep), (2, &cal.a2_sweep)] {
            let lim = robot.limits[axis - 1];
            for st in sweep_stops(&robot, &cal.home, axis, s).unwrap() {
                let a = st.angle_deg;
                assert!(a >= lim.min_deg + 5.0 && a <= lim.max_deg - 5.0, "{st:?}");
                let z = (robot.fk(&st.joints) * tool).translation.vector.z;
                assert!(z > 500.0, "{st:?}: TCP {z:.0} mm above the floor");
            }
        }
    }

    #[test]
    fn scan_pose_stands_off_along_the_axis_and_looks_into_the_hole() {
        let h = hole("R1", Vector3::new(100.0, 50.0, 0.0));
        let roll = Vector3::new(1.0, 0.0, 0.0);
        let s = scan_pose(&h, &roll, 150.0).unwrap();
        assert!((s.translation.vector - Vector3::new(100.0, 50.0, 150.0)).norm() < 1e-12);
        // The hole centre seen from the scanner lies 150 mm along tool X.
        let seen = s.inverse() * Point3::from(h.p);
        assert!((seen.coords - Vector3::new(150.0, 0.0, 0.0)).norm() < 1e-9);
    }

    /// Targets are planned in the home configuration even where the other wrist branch
    /// is as near (at home both cost almost the same), and a target the arm reaches only
    /// in another configuration is refused with its name.
    #[test]
    fn targets_keep_the_home_configuration_or_are_refused_by_name() {
        let arm = Arm {
            robot: RobotModel::kr500_r2830(),
            tool: Transform::translation(400.0, 0.0, 0.0),
            roll: Vector3::new(1.0, 0.0, 0.0),
            home: HOME,
        };
        assert_eq!(arm.status(), 2);
        // A pose first solved with the wrist flipped (A5 < 0, Status 6): reachable in
        // Status 2 as well, and that is the solution taken.
        let flipped = [20.0, -70.0, 100.0, 150.0, -35.0, -120.0];
        assert_eq!(arm.robot.status_turn(&flipped).0, 6);
        let target = arm.robot.fk_tcp(&flipped, &arm.tool);
        let sol = arm.reach(&target, &arm.home, "validation hole H1").unwrap();
        assert_eq!(sol.status, 2);
        assert_eq!(arm.robot.status_turn(&sol.joints), (sol.status, sol.turn));
        let back = arm.robot.fk_tcp(&sol.joints, &arm.tool);
        assert!((back.translation.vector - target.translation.vector).norm() < 1e-6);
        // The nearest solution without the restriction may well be the flipped one: the
        // restriction is what decides.
        let any = arm.robot.ik(&(target * arm.tool.inverse()));
        assert!(any.iter().any(|s| s.status == 6), "{any:?}");
        // Overhead (Status 1): no solution of that pose has Status 2.
        let overhead = [0.0, -90.0, -95.0, 0.0, 60.0, 0.0];
        assert_eq!(arm.robot.status_turn(&overhead).0, 1);
        let e = arm
            .reach(
                &arm.robot.fk_tcp(&overhead, &arm.tool),
                &arm.home,
                "scan of reference hole R9",
            )
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("scan of reference hole R9: "), "{e}");
        assert!(e.contains("not in Status 2"), "{e}");
        // Out of reach altogether: the model's reason.
        let far = Transform::translation(9000.0, 0.0, 0.0);
        let e = arm.reach(&far, &arm.home, "H2").unwrap_err().to_string();
        assert!(e.starts_with("H2: ") && e.contains("reach"), "{e}");
    }

    #[test]
    fn validation_holes_are_reproducible_and_reachable() {
        let arm = Arm {
            robot: RobotModel::kr500_r2830(),
            tool: Transform::identity(),
            roll: Vector3::new(1.0, 0.0, 0.0),
            home: HOME,
        };
        // Holes on a table in front of the robot (reachable, pointing up), plus some far
        // away (unreachable).
        let mut holes: Vec<Hole> = (0..40)
            .map(|i| {
                let x = 1500.0 + 20.0 * f64::from(i % 8);
                let y = -200.0 + 50.0 * f64::from(i / 8);
                hole(&format!("H{i}"), Vector3::new(x, y, 500.0))
            })
            .collect();
        holes.push(hole("FAR", Vector3::new(9000.0, 0.0, 0.0)));
        let id = Transform::identity();
        let a = validation_holes(&arm, &holes, &id, 10, 7).unwrap();
        let b = validation_holes(&arm, &holes, &id, 10, 7).unwrap();
        let c = validation_holes(&arm, &holes, &id, 10, 8).unwrap();
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.iter().all(|h| h.name != "FAR"));
        assert!(validation_holes(&arm, &holes, &id, 41, 7).is_err());
    }
}
