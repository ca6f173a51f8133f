//! The KR 500 R2830 arm: forward kinematics with KUKA's joint directions and flange
//! convention, closed-form inverse kinematics of the spherical wrist with every
//! configuration, KUKA's Status (S) and Turn (T) bits, and joint limits.
//!
//! This module does no motion planning, no dynamics and no calibration of kinematic
//! parameters; the closed-form [`RobotModel::ik`] is exact for the ideal (nominal)
//! geometry only. A deliberately imperfect arm (the simulated cell's "true" robot) is a
//! [`PerturbedModel`]: it has forward kinematics only.
//!
//! # Conventions
//!
//! Angles are degrees at the API, lengths millimetres. At the zero pose (all joints 0)
//! the arm points along +x of the base, every joint frame is parallel to the base, and
//! the joints turn about (as in the ROS-Industrial KUKA URDFs):
//! A1 −z, A2 +y, A3 +y, A4 −x, A5 +y, A6 −x ([`JOINT_AXES`]). The flange frame's X axis
//! points out of the flange (KUKA), so at the zero pose the flange reads A = B = C = 0.
//!
//! The kinematic chain, with `Rot_i(q)` the rotation of joint i about its axis:
//!
//! `base_T_flange = L0·Rot1(q1)·L1·Rot2(q2)·L2·Rot3(q3)·L3·Rot4(q4)·L4·Rot5(q5)·L5·Rot6(q6)·L6`
//!
//! with the nominal links ([`Geometry::links`]) L0 = I (A1 on the base z axis, base at
//! the floor plane), L1 = (500, 0, 1045) (A2), L2 = (1300, 0, 0) (A3),
//! L3 = (1025, 0, −55) (A4/A5 at the wrist centre: the A4 axis runs 55 mm below A3 at
//! zero), L4 = L5 = I (A5, A6 at the wrist centre) and L6 = (290, 0, 0) (the flange).
//!
//! # Home pose
//!
//! At home, [`HOME`] = (0, −90, 90, 0, 90, 0), the upper arm stands vertical
//! (A3 at z = 1045 + 1300 = 2345), the forearm is horizontal along +x with the wrist
//! centre at (500 + 1025, 0, 2345 − 55) = (1525, 0, 2290), and the flange points down,
//! 290 mm below the wrist centre: **base_T_flange at home = X 1525, Y 0, Z 2000,
//! A 0, B 90, C 0** (S = 2, T = 2). A test checks these numbers.
//!
//! # Status and Turn
//!
//! As KUKA defines them (KSS 8):
//! - S bit 0: 1 when the wrist centre lies behind the A1 axis (its x in the A1-rotated
//!   frame is negative, "overhead area"), 0 in the basic area.
//! - S bit 1: 1 when A3 ≥ φ, where φ is the A3 angle at which the arm is stretched
//!   (wrist centre on the line A2–A3): φ = −atan(55 / 1025) = −3.0713° here.
//! - S bit 2: 1 when A5 is in [−180°, 0°) (or ≥ 180°), 0 when A5 is in [0°, 180°).
//! - T bit i (i = 0..5): 1 when A(i+1) < 0°.
//!
//! The eight S values are the eight IK configurations; T then picks among the
//! joint vectors that differ by ±360° (A1, A4, A6 have ranges wider than 360°).

use crate::frames::Transform;
use nalgebra::{Isometry3, Matrix3, Point3, Rotation3, Translation3, Vector3};
use std::f64::consts::PI;

/// Home pose A1..A6 in degrees: the flange points down (see the module doc).
pub const HOME: [f64; 6] = [0.0, -90.0, 90.0, 0.0, 90.0, 0.0];

/// Unit axis of each joint in its own joint frame (= in the base at the zero pose).
pub const JOINT_AXES: [[f64; 3]; 6] = [
    [0.0, 0.0, -1.0],
    [0.0, 1.0, 0.0],
    [0.0, 1.0, 0.0],
    [-1.0, 0.0, 0.0],
    [0.0, 1.0, 0.0],
    [-1.0, 0.0, 0.0],
];

/// Below this value (mm for the shoulder, sin(A5) for the wrist) a singular
/// configuration is assumed and the free joint is taken from the hint.
const SINGULAR_EPS: f64 = 1e-9;

/// IK solutions this close beyond a joint limit (degrees) are clamped onto it.
const LIMIT_EPS_DEG: f64 = 1e-9;

/// Nominal dimensions of a spherical-wrist 6-axis arm of the KR QUANTEC kind, mm.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Geometry {
    /// Height of the A2 axis above the base (floor) plane.
    pub a2_height: f64,
    /// Offset of A2 from the A1 axis along x at zero.
    pub a2_offset: f64,
    /// Distance A2 → A3 (upper arm).
    pub upper_arm: f64,
    /// Distance of the A4 axis below A3 at the zero pose (positive = below).
    pub a4_drop: f64,
    /// Distance A3 → wrist centre along the A4 axis (forearm).
    pub forearm: f64,
    /// Distance wrist centre → flange along the flange X axis.
    pub flange_offset: f64,
}

impl Geometry {
    /// KR 500 R2830 nominal dimensions from its public dimension drawing.
    pub const KR500_R2830: Geometry = Geometry {
        a2_height: 1045.0,
        a2_offset: 500.0,
        upper_arm: 1300.0,
        a4_drop: 55.0,
        forearm: 1025.0,
        flange_offset: 290.0,
    };

    /// The seven fixed links L0..L6 of the chain (see the module doc).
    pub fn links(&self) -> [Transform; 7] {
        self.link_offsets()
            .map(|t| Isometry3::from_parts(Translation3::from(t), Default::default()))
    }

    /// The translations of [`links`](Self::links) (the nominal links do not rotate).
    fn link_offsets(&self) -> [Vector3<f64>; 7] {
        let z = Vector3::zeros();
        [
            z,
            Vector3::new(self.a2_offset, 0.0, self.a2_height),
            Vector3::new(self.upper_arm, 0.0, 0.0),
            Vector3::new(self.forearm, 0.0, -self.a4_drop),
            z,
            z,
            Vector3::new(self.flange_offset, 0.0, 0.0),
        ]
    }

    /// φ of Status bit 1: the A3 angle (degrees) at which the wrist centre lies on the
    /// line through A2 and A3 (the stretched arm).
    pub fn stretch_angle_deg(&self) -> f64 {
        atan2(-self.a4_drop, self.forearm).to_degrees()
    }
}

/// Range of one joint, degrees (inclusive).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointLimit {
    /// Lowest allowed angle.
    pub min_deg: f64,
    /// Highest allowed angle.
    pub max_deg: f64,
}

impl JointLimit {
    /// The angle lies within the range (NaN never does).
    pub fn contains(&self, deg: f64) -> bool {
        deg >= self.min_deg && deg <= self.max_deg
    }
}

/// A joint value outside its limit.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
#[error("A{axis} = {value:.4}° outside its range {min:.1}..{max:.1}°")]
pub struct LimitError {
    /// Axis number, 1..=6.
    pub axis: usize,
    /// The offending value, degrees.
    pub value: f64,
    /// Lower limit, degrees.
    pub min: f64,
    /// Upper limit, degrees.
    pub max: f64,
}

/// Why the inverse kinematics found no usable joint vector.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum IkError {
    /// The wrist centre is out of the arm's reach in every configuration.
    #[error("pose out of the arm's reach")]
    Unreachable,
    /// The pose is reachable only with a joint outside its limits (the first
    /// violation of the first configuration is given).
    #[error("pose reachable only outside the joint limits: {0}")]
    OutOfLimits(LimitError),
    /// Solutions exist within the limits but none has the requested Status/Turn.
    #[error("no solution within the joint limits has S = {status}, T = {turn}")]
    NoSuchConfiguration {
        /// Requested Status.
        status: u8,
        /// Requested Turn.
        turn: u8,
    },
}

/// One inverse-kinematics solution with its KUKA Status and Turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IkSolution {
    /// A1..A6 in degrees.
    pub joints: [f64; 6],
    /// KUKA Status (bits 0..2).
    pub status: u8,
    /// KUKA Turn (bits 0..5).
    pub turn: u8,
}

/// The ideal arm the controller believes in: nominal geometry and joint limits.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RobotModel {
    /// Dimensions.
    pub geometry: Geometry,
    /// Limits of A1..A6.
    pub limits: [JointLimit; 6],
}

/// How far a move from `current` to joints `q` is, as [`RobotModel::ik_nearest`] ranks
/// solutions: the largest joint change first, then the sum of squared changes (degrees).
pub fn joint_move_cost(q: &[f64; 6], current: &[f64; 6]) -> (f64, f64) {
    let d = q.iter().zip(current).map(|(a, b)| (a - b).abs());
    (d.clone().fold(0.0, f64::max), d.map(|x| x * x).sum())
}

impl RobotModel {
    /// The KR 500 R2830 with its nominal dimensions and the joint ranges of its data
    /// sheet: A1 ±185°, A2 −130..+20°, A3 −100..+144°, A4 ±350°, A5 ±120°, A6 ±350°.
    pub fn kr500_r2830() -> Self {
        let l = |min_deg, max_deg| JointLimit { min_deg, max_deg };
        Self {
            geometry: Geometry::KR500_R2830,
            limits: [
                l(-185.0, 185.0),
                l(-130.0, 20.0),
                l(-100.0, 144.0),
                l(-350.0, 350.0),
                l(-120.0, 120.0),
                l(-350.0, 350.0),
            ],
        }
    }

    /// Forward kinematics: base_T_flange at the joint angles (degrees).
    pub fn fk(&self, joints_deg: &[f64; 6]) -> Transform {
        chain(
            &Links::nominal(&self.geometry),
            &joints_deg.map(f64::to_radians),
        )
        .transform()
    }

    /// [`fk`](Self::fk) at `joints_deg` and, for each joint i, at `joints_deg` with joint i
    /// turned by `h_deg` more (a finite-difference stencil): the seven `fk` calls.
    pub fn fk_joint_steps(&self, joints_deg: &[f64; 6], h_deg: f64) -> (Transform, [Transform; 6]) {
        let steps = std::array::from_fn(|i| {
            let mut q = *joints_deg;
            q[i] += h_deg;
            self.fk(&q)
        });
        (self.fk(joints_deg), steps)
    }

    /// base_T_tcp = base_T_flange · flange_T_tool.
    pub fn fk_tcp(&self, joints_deg: &[f64; 6], tool: &Transform) -> Transform {
        self.fk(joints_deg) * tool
    }

    /// The height gradient of a point fixed in the flange frame (`point`, mm): ∂z/∂qᵢ in
    /// the base, mm per rad, at the joints given by their sines and cosines — the z row of
    /// the point's Jacobian (aᵢ × (p − oᵢ) per joint) to rounding. (aᵢ × (p − oᵢ))·ẑ with
    /// p − oᵢ from a pass from the flange back to the base (a vector per joint, as
    /// [`Links::point`]) and the base's ẑ in each joint's frame from a pass from the base
    /// out (a row vector), not the frames of the whole chain:
    /// the payload's gravity torques of a simulated placement need only this row.
    pub fn point_height_gradient(&self, trig: &JointTrig, point: &Point3<f64>) -> [f64; 6] {
        // The nominal links only translate.
        let offsets = self.geometry.link_offsets();
        // z_i: the base's z row in the frame before joint i turns (nominal links do not
        // rotate, so only the joints turn it).
        let mut z = [Vector3::z(); 6];
        for i in 1..6 {
            let (s, c) = trig.0[i - 1];
            // Row vector times Rot: the transpose turned the other way.
            z[i] = rotate(i - 1, -s, c, &z[i - 1]);
        }
        let mut v = point.coords + offsets[6];
        let mut grad = [0.0; 6];
        for i in (0..6).rev() {
            let (s, c) = trig.0[i];
            // p − oᵢ in the frame before joint i turns, where its axis is ±e_k.
            v = rotate(i, s, c, &v);
            let (a, b, sign) = TURNED[i];
            // e_k × v has components −v_b at a and v_a at b.
            grad[i] = sign * (z[i][b] * v[a] - z[i][a] * v[b]);
            v += offsets[i];
        }
        grad
    }

    /// Position of the wrist centre (intersection of A4, A5, A6) in the base, mm.
    pub fn wrist_centre(&self, joints_deg: &[f64; 6]) -> Vector3<f64> {
        let f = self.fk(joints_deg);
        f.translation.vector
            - self.geometry.flange_offset * f.rotation.transform_vector(&Vector3::x())
    }

    /// KUKA Status and Turn of a joint vector (see the module doc).
    pub fn status_turn(&self, joints_deg: &[f64; 6]) -> (u8, u8) {
        let g = &self.geometry;
        let s = arm_status_bits(g, forearm_polar(g), joints_deg[1], joints_deg[2])
            | wrist_status_bit(joints_deg[4]);
        (s, turn_bits(joints_deg))
    }

    /// Every joint within its limits, else the first axis that is not.
    pub fn check_limits(&self, joints_deg: &[f64; 6]) -> Result<(), LimitError> {
        for (i, (q, lim)) in joints_deg.iter().zip(&self.limits).enumerate() {
            if !lim.contains(*q) {
                return Err(LimitError {
                    axis: i + 1,
                    value: *q,
                    min: lim.min_deg,
                    max: lim.max_deg,
                });
            }
        }
        Ok(())
    }

    /// The (up to eight) configurations reaching `base_T_flange`, every joint in
    /// (−180°, 180°], joint limits ignored. One solution per Status value that is
    /// geometrically possible. At a wrist singularity (A5 = 0) A4 is set to 0 and A6
    /// takes the whole roll; with the wrist centre on the A1 axis, A1 is set to 0.
    pub fn ik_configurations(&self, base_t_flange: &Transform) -> Vec<IkSolution> {
        self.solve(base_t_flange, None)
            .into_iter()
            .map(|q| self.solution(q))
            .collect()
    }

    /// Every joint vector within the joint limits that reaches `base_T_flange`: each
    /// configuration of [`ik_configurations`](Self::ik_configurations) together with
    /// its ±360° variants of A1, A4, A6 that stay within their limits. Empty when the
    /// pose is unreachable or reachable only outside the limits.
    pub fn ik(&self, base_t_flange: &Transform) -> Vec<IkSolution> {
        self.solve(base_t_flange, None)
            .iter()
            .flat_map(|q| self.turn_variants(q))
            .map(|q| self.solution(q))
            .collect()
    }

    /// The one solution within the limits with Status `status` and Turn `turn`
    /// (as a controller executes a Cartesian PTP target that carries S and T).
    pub fn ik_with(
        &self,
        base_t_flange: &Transform,
        status: u8,
        turn: u8,
    ) -> Result<IkSolution, IkError> {
        let all = self.ik(base_t_flange);
        if all.is_empty() {
            return Err(self.why_none(base_t_flange));
        }
        all.into_iter()
            .find(|s| s.status == status && s.turn == turn)
            .ok_or(IkError::NoSuchConfiguration { status, turn })
    }

    /// The solution within the limits closest to `current` (as a controller executes a
    /// LIN target or a PTP target without S/T): smallest largest joint change, ties
    /// broken by the sum of squared changes. At a singularity the free joint keeps its
    /// current value.
    pub fn ik_nearest(
        &self,
        base_t_flange: &Transform,
        current: &[f64; 6],
    ) -> Result<IkSolution, IkError> {
        let best = self
            .solve(base_t_flange, Some(current))
            .iter()
            .flat_map(|q| self.turn_variants(q))
            .map(|q| (joint_move_cost(&q, current), q))
            .min_by(|(a, _), (b, _)| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal));
        match best {
            Some((_, q)) => Ok(self.solution(q)),
            None => Err(self.why_none(base_t_flange)),
        }
    }

    /// The solution of [`ik`](Self::ik) with Status `status` nearest to `current` by
    /// [`joint_move_cost`] — the first of equals in `ik`'s order, as `min_by` over `ik`'s
    /// list picks it — without building the list (the accuracy study solves ~2000 poses a
    /// trial). `None` when `ik` has no solution with that Status.
    ///
    /// Only the configurations of that Status are solved ([`Self::solve_in_status`]): the
    /// same numbers as [`solve`](Self::solve) for them, the others skipped before their
    /// wrist; when a skipped configuration comes within `solve`'s duplicate test of a
    /// solved one (a stretched elbow) all eight are solved, as before.
    pub fn ik_nearest_in_status(
        &self,
        base_t_flange: &Transform,
        status: u8,
        current: &[f64; 6],
    ) -> Option<IkSolution> {
        let mut principal = [[0.0; 6]; 8];
        match self.solve_in_status(base_t_flange, status, &mut principal) {
            // Every solution of solve_in_status has that Status (its bits were computed
            // from the same candidates as status_turn's).
            Some(n) => self.nearest_variant(&principal[..n], status, status < 8, current),
            None => self.nearest_variant(&self.solve(base_t_flange, None), status, false, current),
        }
    }

    /// The ±360° variants of `principal` (as [`turn_variants`](Self::turn_variants), in
    /// its order) with Status `status`, the nearest to `current` by [`joint_move_cost`],
    /// the first of equals. `known`: every principal solution is known to have that Status
    /// (then it is not recomputed).
    fn nearest_variant(
        &self,
        principal: &[[f64; 6]],
        status: u8,
        known: bool,
        current: &[f64; 6],
    ) -> Option<IkSolution> {
        let mut best: Option<((f64, f64), [f64; 6])> = None;
        for q in principal {
            // Per joint: how many candidates turn_variants tries, the first, and the
            // nearest to `current` (the first of equals).
            let mut counts = [0usize; 6];
            let mut first = [0.0; 6];
            let mut nearest = [0.0; 6];
            for i in 0..6 {
                self.each_candidate(i, q[i], |c| {
                    if counts[i] == 0 {
                        first[i] = c;
                        nearest[i] = c;
                    } else if (c - current[i]).abs() < (nearest[i] - current[i]).abs() {
                        nearest[i] = c;
                    }
                    counts[i] += 1;
                });
            }
            if counts.contains(&0) {
                continue;
            }
            // The Status depends on A2, A3 and A5 only: with one candidate each (ranges
            // narrower than 360°, as the KR 500's) it is that of every variant.
            let uniform = counts[1] == 1 && counts[2] == 1 && counts[4] == 1;
            if uniform && !known && self.status_turn(&first).0 != status {
                continue;
            }
            if uniform && current.iter().all(|c| c.is_finite()) {
                // Every variant has the Status, and the cost (largest change, then sum of
                // squared changes) is least, in both parts, for the variant nearest to
                // `current` joint by joint: the odometer's choice, the first of equals.
                let cost = joint_move_cost(&nearest, current);
                if best
                    .as_ref()
                    .is_none_or(|(b, _)| b.partial_cmp(&cost) == Some(std::cmp::Ordering::Greater))
                {
                    best = Some((cost, nearest));
                }
                continue;
            }
            let mut cands = [[0.0; 3]; 6];
            for i in 0..6 {
                cands[i] = self.turn_candidates(i, q[i]).0;
            }
            // An odometer over the candidates, the last joint turning fastest.
            let mut idx = [0usize; 6];
            'variants: loop {
                let joints: [f64; 6] = std::array::from_fn(|i| cands[i][idx[i]]);
                if uniform || self.status_turn(&joints).0 == status {
                    let cost = joint_move_cost(&joints, current);
                    let replace = match &best {
                        None => true,
                        Some((b, _)) => b.partial_cmp(&cost) == Some(std::cmp::Ordering::Greater),
                    };
                    if replace {
                        best = Some((cost, joints));
                    }
                }
                let mut k = 6;
                loop {
                    if k == 0 {
                        break 'variants;
                    }
                    k -= 1;
                    idx[k] += 1;
                    if idx[k] < counts[k] {
                        break;
                    }
                    idx[k] = 0;
                }
            }
        }
        // Every candidate kept above has Status `status` (known, or checked), so only its
        // Turn is computed: what `solution` would return.
        best.map(|(_, joints)| {
            debug_assert_eq!(self.status_turn(&joints).0, status);
            IkSolution {
                joints,
                status,
                turn: turn_bits(&joints),
            }
        })
    }

    /// The values of joint `i` that [`turn_variants`](Self::turn_variants) tries for the
    /// principal value `q` (degrees), in its order, and how many there are.
    fn turn_candidates(&self, i: usize, q: f64) -> ([f64; 3], usize) {
        let mut out = [0.0; 3];
        let mut n = 0;
        self.each_candidate(i, q, |c| {
            out[n] = c;
            n += 1;
        });
        (out, n)
    }

    /// [`turn_candidates`](Self::turn_candidates) one by one (no array indexed by a
    /// count: its stores stalled the next loads, a sixth of an IK).
    fn each_candidate(&self, i: usize, q: f64, mut f: impl FnMut(f64)) {
        let lim = &self.limits[i];
        for v in [q - 360.0, q, q + 360.0] {
            // A value a rounding error beyond a limit (a pose taught at the limit) is
            // taken as the limit itself.
            if v >= lim.min_deg - LIMIT_EPS_DEG && v <= lim.max_deg + LIMIT_EPS_DEG {
                f(v.clamp(lim.min_deg, lim.max_deg));
            }
        }
    }

    /// The one candidate of joint `i` for the principal value `q`: `Some(None)` when there
    /// is none, `None` when there are several (the caller then falls back to the general
    /// path).
    fn single_candidate(&self, i: usize, q: f64) -> Option<Option<f64>> {
        let (mut n, mut one) = (0, 0.0);
        self.each_candidate(i, q, |c| {
            one = c;
            n += 1;
        });
        match n {
            0 => Some(None),
            1 => Some(Some(one)),
            _ => None,
        }
    }

    /// The principal solutions of [`solve`](Self::solve) (no hint) with Status `status`
    /// (of their A2, A3, A5 candidates), bit for bit and in `solve`'s order: a
    /// shoulder/elbow branch whose Status bits 0 and 1 (of its A2, A3 candidates) differ
    /// from `status`'s is dropped before its wrist is solved, a wrist flip whose bit 2
    /// differs before its A4 and A6.
    /// `None` when the result could differ from filtering `solve`'s list — two branches
    /// within its duplicate test of each other in A1..A3, or two flips in A5, or a joint
    /// with several ±360° candidates among A2, A3, A5 — and the caller must use `solve`.
    /// The solutions are written to `out` (not returned: moving the arrays through the
    /// `?`s copied 400 bytes per IK), their number returned.
    fn solve_in_status(
        &self,
        pose: &Transform,
        status: u8,
        out: &mut [[f64; 6]; 8],
    ) -> Option<usize> {
        let g = &self.geometry;
        let rot = pose.rotation.to_rotation_matrix();
        let r = rot.matrix();
        let p = pose.translation.vector;
        let w = p - g.flange_offset * r.column(0);
        let mut arms = [([0.0; 3], [0.0; 3], false); 4];
        let n_arms = self.branches_in_status(&w, status, &mut arms)?;
        self.wrists_in_status(r, &arms[..n_arms], status, out)
    }

    /// The shoulder/elbow branches of [`solve_in_status`](Self::solve_in_status) for the
    /// wrist centre `w`, in `solve`'s order (see [`Branch`]); `None` when two of them
    /// are within `solve`'s duplicate test or a joint has several candidates.
    fn branches_in_status(
        &self,
        w: &Vector3<f64>,
        status: u8,
        arms: &mut [Branch; 4],
    ) -> Option<usize> {
        let g = &self.geometry;
        let rho = (w.x * w.x + w.y * w.y).sqrt();
        let q1_front = if rho < SINGULAR_EPS {
            0.0
        } else {
            atan2(-w.y, w.x)
        };
        let polar = forearm_polar(g);
        let (l, beta) = polar;
        // Status bit 0 of a shoulder branch is the sign of the wrist centre's x in the
        // A1-rotated frame, ±rho: beyond rounding (1e-12 mm, 1e-3 mm with the elbow
        // clamped at full stretch) when rho ≥ 1 mm, so the other shoulder is not solved.
        let shoulders: &[(f64, f64)] = match (rho >= 1.0, status & 1 == 1) {
            (true, false) => &[(q1_front, rho)],
            (true, true) => &[(q1_front + PI, -rho)],
            (false, _) => &[(q1_front, rho), (q1_front + PI, -rho)],
        };
        // The shoulder/elbow branches in solve's order: angles in rad, in degrees, and
        // whether the Status bits 0 and 1 of the branch are those wanted (an elbow with
        // the other bit 1 is not solved further: its A2 is NaN).
        let mut n_arms = 0;
        for &(q1, radial) in shoulders {
            let (u, v) = (radial - g.a2_offset, w.z - g.a2_height);
            let Some(gamma) = elbow_angle(g, l, u, v) else {
                continue;
            };
            let q1_deg = wrap_deg(q1.to_degrees());
            for q3 in [beta - gamma, beta + gamma] {
                let q3_deg = wrap_deg(q3.to_degrees());
                let a3 = self
                    .single_candidate(2, q3_deg)?
                    .filter(|a3| elbow_status_bit(polar, *a3) == status & 2);
                let (rad, deg, wanted) = if let Some(a3) = a3 {
                    let ang = beta - q3;
                    let (sa, ca) = sin_cos(ang);
                    let q2 = atan2(l * sa, g.upper_arm + l * ca) - atan2(v, u);
                    let q2_deg = wrap_deg(q2.to_degrees());
                    let wanted = match self.single_candidate(1, q2_deg)? {
                        // From 1 mm off the A1 axis the shoulder was chosen by its bit 0
                        // (above) and A3 by bit 1: both are the wanted ones without the
                        // two cosines of arm_status_bits.
                        Some(a2) => rho >= 1.0 || arm_status_bits(g, polar, a2, a3) == status & 3,
                        None => false,
                    };
                    ([q1, q2, q3], [q1_deg, q2_deg, q3_deg], wanted)
                } else {
                    ([q1, f64::NAN, q3], [q1_deg, f64::NAN, q3_deg], false)
                };
                // Two branches that solve's duplicate test could merge (A1 and A3 alike: a
                // stretched elbow): leave it to solve.
                for (_, other, _) in &arms[..n_arms] {
                    if (other[0] - deg[0]).abs() < 1e-9 && (other[2] - deg[2]).abs() < 1e-9 {
                        return None;
                    }
                }
                arms[n_arms] = (rad, deg, wanted);
                n_arms += 1;
            }
        }
        Some(n_arms)
    }

    /// The wrists of the wanted branches `arms` for the flange rotation `r`, those with
    /// Status bit 2 of `status`, without duplicates; `None` when two flips are alike in
    /// A5 or a joint has several candidates.
    fn wrists_in_status(
        &self,
        r: &Matrix3<f64>,
        arms: &[Branch],
        status: u8,
        out: &mut [[f64; 6]; 8],
    ) -> Option<usize> {
        let mut n = 0;
        let mut push = |q: [f64; 6], out: &mut [[f64; 6]; 8]| {
            if !out[..n].iter().any(|o| same_joints(o, &q)) {
                out[n] = q;
                n += 1;
            }
        };
        for (rad, deg, wanted) in arms {
            if !wanted {
                continue;
            }
            let [q1, q2, q3] = *rad;
            let r03 = arm_rotation(q1, q2 + q3);
            // The entries of m = R03ᵀ·R the wrist needs: column 0 and row 0 (the same sums,
            // in the same order, as the product's).
            let at = |i: usize, j: usize| r03.column(i).dot(&r.column(j));
            let (m00, m10, m20, m01, m02) = (at(0, 0), at(1, 0), at(2, 0), at(0, 1), at(0, 2));
            let sb = (m10 * m10 + m20 * m20).sqrt();
            let cb = m00;
            if sb < SINGULAR_EPS {
                let m = r03.transpose() * r;
                for (q4, q5, q6) in wrist(&m, None) {
                    let q = [q1, q2, q3, q4, q5, q6].map(|x| wrap_deg(x.to_degrees()));
                    match self.single_candidate(4, q[4])? {
                        Some(a5) if wrist_status_bit(a5) == status & 4 => push(q, out),
                        _ => {}
                    }
                }
                continue;
            }
            let b_abs = atan2(sb, cb);
            let flips = [1.0f64, -1.0].map(|s| {
                let b = s * b_abs;
                (s, b, wrap_deg(b.to_degrees()))
            });
            if (flips[0].2 - flips[1].2).abs() < 1e-9 {
                return None;
            }
            for (s, b, q5_deg) in flips {
                let Some(a5) = self.single_candidate(4, q5_deg)? else {
                    continue;
                };
                if wrist_status_bit(a5) != status & 4 {
                    continue;
                }
                let a = atan2(s * m10, -s * m20);
                let c = atan2(s * m01, s * m02);
                let q = [
                    deg[0],
                    deg[1],
                    deg[2],
                    wrap_deg((-a).to_degrees()),
                    wrap_deg(b.to_degrees()),
                    wrap_deg((-c).to_degrees()),
                ];
                push(q, out);
            }
        }
        Some(n)
    }

    fn solution(&self, joints: [f64; 6]) -> IkSolution {
        let (status, turn) = self.status_turn(&joints);
        IkSolution {
            joints,
            status,
            turn,
        }
    }

    fn why_none(&self, pose: &Transform) -> IkError {
        match self.solve(pose, None).first() {
            None => IkError::Unreachable,
            Some(q) => match self.check_limits(q) {
                Err(e) => IkError::OutOfLimits(e),
                // A principal solution within limits always has a variant: unreachable
                // only by a numerical accident at a limit.
                Ok(()) => IkError::Unreachable,
            },
        }
    }

    /// All ±360° variants of a principal joint vector within the limits.
    fn turn_variants(&self, q: &[f64; 6]) -> Vec<[f64; 6]> {
        let mut out = vec![[0.0; 6]];
        for (i, lim) in self.limits.iter().enumerate() {
            // A value a rounding error beyond a limit (a pose taught at the limit) is
            // taken as the limit itself.
            let cands: Vec<f64> = [q[i] - 360.0, q[i], q[i] + 360.0]
                .into_iter()
                .filter(|v| *v >= lim.min_deg - LIMIT_EPS_DEG && *v <= lim.max_deg + LIMIT_EPS_DEG)
                .map(|v| v.clamp(lim.min_deg, lim.max_deg))
                .collect();
            out = out
                .iter()
                .flat_map(|p| {
                    cands.iter().map(move |c| {
                        let mut n = *p;
                        n[i] = *c;
                        n
                    })
                })
                .collect();
        }
        out
    }

    /// Closed-form IK of the nominal geometry; principal angles in degrees.
    fn solve(&self, pose: &Transform, hint: Option<&[f64; 6]>) -> Vec<[f64; 6]> {
        let g = &self.geometry;
        let rot = pose.rotation.to_rotation_matrix();
        let r = rot.matrix();
        let p = pose.translation.vector;
        let w = p - g.flange_offset * r.column(0);
        let rho = (w.x * w.x + w.y * w.y).sqrt();
        let hint_rad = hint.map(|h| h.map(f64::to_radians));
        let q1_front = if rho < SINGULAR_EPS {
            hint_rad.map(|h| h[0]).unwrap_or(0.0)
        } else {
            atan2(-w.y, w.x)
        };
        let (l, beta) = forearm_polar(g);
        let mut out: Vec<[f64; 6]> = Vec::with_capacity(8);
        for (q1, radial) in [(q1_front, rho), (q1_front + PI, -rho)] {
            let (u, v) = (radial - g.a2_offset, w.z - g.a2_height);
            let Some(gamma) = elbow_angle(g, l, u, v) else {
                continue;
            };
            for q3 in [beta - gamma, beta + gamma] {
                let ang = beta - q3;
                let (sa, ca) = sin_cos(ang);
                let q2 = atan2(l * sa, g.upper_arm + l * ca) - atan2(v, u);
                let r03 = arm_rotation(q1, q2 + q3);
                let m = r03.transpose() * r;
                for (q4, q5, q6) in wrist(&m, hint_rad.map(|h| h[3])) {
                    let q = [q1, q2, q3, q4, q5, q6].map(|x| wrap_deg(x.to_degrees()));
                    if !out.iter().any(|o| same_joints(o, &q)) {
                        out.push(q);
                    }
                }
            }
        }
        out
    }
}

/// KUKA Turn of a joint vector: bit i set when joint i is negative.
fn turn_bits(joints_deg: &[f64; 6]) -> u8 {
    let mut t = 0u8;
    for (i, q) in joints_deg.iter().enumerate() {
        if *q < 0.0 {
            t |= 1 << i;
        }
    }
    t
}

/// Status bits 0 and 1 of A2, A3 (degrees): the wrist centre behind the A1 axis, the
/// elbow at or above the stretched angle (see the module doc); `polar` is
/// [`forearm_polar`] of `g`.
fn arm_status_bits(g: &Geometry, polar: (f64, f64), a2_deg: f64, a3_deg: f64) -> u8 {
    let q2 = a2_deg.to_radians();
    let q3 = a3_deg.to_radians();
    let (l, beta) = polar;
    // x of the wrist centre in the A1-rotated frame (planar arm, A2..A3 angles).
    let x_a1 = g.a2_offset + g.upper_arm * cos(q2) + l * cos(beta - q3 - q2);
    let shoulder = if x_a1 < 0.0 { 1 } else { 0 };
    shoulder | elbow_status_bit(polar, a3_deg)
}

/// Status bit 1 of A3 (degrees): A3 ≥ φ, the stretched angle (φ = β of [`forearm_polar`],
/// [`Geometry::stretch_angle_deg`] bit for bit).
fn elbow_status_bit(polar: (f64, f64), a3_deg: f64) -> u8 {
    if a3_deg >= polar.1.to_degrees() { 2 } else { 0 }
}

/// Status bit 2 of A5 (degrees): A5 in [−180°, 0°) or ≥ 180°.
fn wrist_status_bit(a5_deg: f64) -> u8 {
    if (-180.0..0.0).contains(&a5_deg) || a5_deg >= 180.0 {
        4
    } else {
        0
    }
}

/// The elbow's interior angle γ (rad) that puts the wrist centre at (`u`, `v`) from A2 in
/// the arm plane (law of cosines; `l` the forearm length of [`forearm_polar`]), or `None`
/// beyond reach (a rounding error past full stretch is taken as full stretch).
fn elbow_angle(g: &Geometry, l: f64, u: f64, v: f64) -> Option<f64> {
    let c = (u * u + v * v - g.upper_arm * g.upper_arm - l * l) / (2.0 * g.upper_arm * l);
    if !(-1.0 - 1e-12..=1.0 + 1e-12).contains(&c) {
        return None;
    }
    Some(libm::acos(c.clamp(-1.0, 1.0)))
}

/// Length and planar angle (rad) of the A3 → wrist centre vector in the arm plane at A3 = 0.
fn forearm_polar(g: &Geometry) -> (f64, f64) {
    thread_local! {
        /// The last geometry's forearm and a4_drop, then its polar form (NaN: none yet):
        /// every IK needs it, and its hypot and atan2 were a twelfth of one.
        static LAST: std::cell::Cell<[f64; 4]> = const { std::cell::Cell::new([f64::NAN; 4]) };
    }
    let [forearm, drop, l, beta] = LAST.get();
    if forearm.to_bits() == g.forearm.to_bits() && drop.to_bits() == g.a4_drop.to_bits() {
        return (l, beta);
    }
    let (l, beta) = (g.forearm.hypot(g.a4_drop), atan2(-g.a4_drop, g.forearm));
    LAST.set([g.forearm, g.a4_drop, l, beta]);
    (l, beta)
}

/// A shoulder/elbow branch of [`RobotModel::solve_in_status`]: A1..A3 in rad, in
/// degrees, and whether its Status bits 0 and 1 are the wanted ones.
type Branch = ([f64; 3], [f64; 3], bool);

/// Wrist angles (A4, A5, A6 in rad) solving Rx(−q4)·Ry(q5)·Rx(−q6) = m: two flips, or
/// one solution at the singularity (A4 from the hint, else 0).
fn wrist(m: &Matrix3<f64>, hint_q4: Option<f64>) -> Vec<(f64, f64, f64)> {
    let sb = (m[(1, 0)] * m[(1, 0)] + m[(2, 0)] * m[(2, 0)]).sqrt();
    let cb = m[(0, 0)];
    if sb < SINGULAR_EPS {
        // m = Rx(a)·Ry(b)·Rx(c) with a = −q4, c = −q6 and b = 0 or π.
        let a = -hint_q4.unwrap_or(0.0);
        if cb > 0.0 {
            let c = atan2(m[(2, 1)], m[(1, 1)]) - a;
            return vec![(-a, 0.0, -c)];
        }
        let c = a + atan2(-m[(2, 1)], m[(1, 1)]);
        return vec![(-a, PI, -c)];
    }
    [1.0, -1.0]
        .into_iter()
        .map(|s: f64| {
            let b = s * atan2(sb, cb);
            let a = atan2(s * m[(1, 0)], -s * m[(2, 0)]);
            let c = atan2(s * m[(0, 1)], s * m[(0, 2)]);
            (-a, b, -c)
        })
        .collect()
}

/// [`JOINT_AXES`] as (coordinate axis, sign): A1 −z, A2 +y, A3 +y, A4 −x, A5 +y, A6 −x.
const AXIS: [(usize, f64); 6] = {
    let mut out = [(0, 0.0); 6];
    let mut i = 0;
    while i < 6 {
        let mut k = 0;
        while k < 3 {
            if JOINT_AXES[i][k] != 0.0 {
                out[i] = (k, JOINT_AXES[i][k]);
            }
            k += 1;
        }
        i += 1;
    }
    out
};

/// The two coordinates each joint's rotation mixes (the others after its axis k, in
/// cyclic order: (k + 1) mod 3, (k + 2) mod 3) and the axis's sign, from [`AXIS`] at
/// compile time: the chains look them up instead of dividing by 3 at every step.
const TURNED: [(usize, usize, f64); 6] = {
    let mut out = [(0, 0, 0.0); 6];
    let mut i = 0;
    while i < 6 {
        let (k, sign) = AXIS[i];
        out[i] = ((k + 1) % 3, (k + 2) % 3, sign);
        i += 1;
    }
    out
};

/// (sin x, cos x) from the `libm` crate (musl's kernels): within 1 ulp of the standard
/// library's (glibc's), in 9.5 ns instead of 14.7 ns on the build machine; a placement
/// of the simulated arm takes twelve.
fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
}

/// atan2 from the `libm` crate, as [`sin_cos`]: within 1 ulp of glibc's, 14 ns instead of
/// 17 ns on the build machine; an IK takes six.
fn atan2(y: f64, x: f64) -> f64 {
    libm::atan2(y, x)
}

/// cos from the `libm` crate (the Status's shoulder bit, with [`atan2`]'s reasoning).
fn cos(x: f64) -> f64 {
    libm::cos(x)
}

/// `r`·Rot_i(q) for joint `i` with (`s`, `c`) = (sin q, cos q): a rotation about a
/// coordinate axis mixes two columns of `r` (the other two axes, in cyclic order).
fn turn(r: &mut Matrix3<f64>, i: usize, s: f64, c: f64) {
    let (a, b, sign) = TURNED[i];
    let s = sign * s;
    let (ca, cb) = (r.column(a).into_owned(), r.column(b).into_owned());
    r.set_column(a, &(ca * c + cb * s));
    r.set_column(b, &(cb * c - ca * s));
}

/// Rot1(q1)·Rot2(q23): the rotation of the arm's frame up to A3 (A2 and A3 turn about
/// the same axis), angles in radians.
fn arm_rotation(q1: f64, q23: f64) -> Matrix3<f64> {
    let mut r = Matrix3::identity();
    for (i, q) in [(0, q1), (1, q23)] {
        let (s, c) = sin_cos(q);
        turn(&mut r, i, s, c);
    }
    r
}

/// The seven links L0..L6 of a chain as rotation matrices and translations: a joint's
/// rotation turns two columns, cheaper than nalgebra's quaternion products (the true FK
/// took 286 ns with two `Isometry3` products per joint, 192 ns with these on the build
/// machine; docs/performance.md).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Links {
    rot: [Matrix3<f64>; 7],
    trans: [Vector3<f64>; 7],
    /// Whether link i has no rotation (every nominal link): its product is skipped.
    pure: [bool; 7],
}

impl Links {
    /// The links of `links`.
    pub fn of(links: &[Transform; 7]) -> Self {
        Self {
            rot: links.map(|l| *l.rotation.to_rotation_matrix().matrix()),
            trans: links.map(|l| l.translation.vector),
            pure: links.map(|l| l.rotation == nalgebra::UnitQuaternion::identity()),
        }
    }

    /// The nominal links of `g` ([`Geometry::links`]: translations only).
    fn nominal(g: &Geometry) -> Self {
        Self {
            rot: [Matrix3::identity(); 7],
            trans: g.link_offsets(),
            pure: [true; 7],
        }
    }

    /// base_T_flange of this chain at the joints given by `trig` (the sines and cosines of
    /// the turned angles).
    pub fn flange(&self, trig: &JointTrig) -> Transform {
        let mut f = Frame {
            r: self.rot[0],
            t: self.trans[0],
        };
        for (i, (s, c)) in trig.0.iter().enumerate() {
            f.step_trig(self, i, *s, *c);
        }
        f.transform()
    }

    /// Where this chain puts `point` (flange frame, mm) at the joints of `trig`, in the
    /// base: the position of `flange(trig) * point` to rounding, multiplied out from the
    /// flange back to the base (`L0·Rot1·(L1·…·(Rot6·(L6·p)))`): a vector per step
    /// instead of a frame, about a third of the flops.
    pub fn point(&self, trig: &JointTrig, point: &Vector3<f64>) -> Vector3<f64> {
        let mut v = self.link_times(6, point);
        for i in (0..6).rev() {
            let (s, c) = trig.0[i];
            v = rotate(i, s, c, &v);
            v = self.link_times(i, &v);
        }
        v
    }

    /// L_i·v.
    fn link_times(&self, i: usize, v: &Vector3<f64>) -> Vector3<f64> {
        if self.pure[i] {
            v + self.trans[i]
        } else {
            self.rot[i] * v + self.trans[i]
        }
    }
}

/// Rot_i(q)·v for joint `i` with (`s`, `c`) = (sin q, cos q) (the rotation of [`turn`]),
/// each axis written out: a vector built whole, not two coordinates stored by index (a
/// wide load after narrow stores stalls, two thirds of a gradient's time).
fn rotate(i: usize, s: f64, c: f64, v: &Vector3<f64>) -> Vector3<f64> {
    let (k, sign) = AXIS[i];
    let s = sign * s;
    match k {
        0 => Vector3::new(v.x, c * v.y - s * v.z, s * v.y + c * v.z),
        1 => Vector3::new(s * v.z + c * v.x, v.y, c * v.z - s * v.x),
        _ => Vector3::new(c * v.x - s * v.y, s * v.x + c * v.y, v.z),
    }
}

/// A frame of the chain as it is multiplied out.
struct Frame {
    r: Matrix3<f64>,
    t: Vector3<f64>,
}

impl Frame {
    /// This frame times Rot_i(q)·L(i+1).
    fn step(&mut self, links: &Links, i: usize, q: f64) {
        let (s, c) = sin_cos(q);
        self.step_trig(links, i, s, c);
    }

    /// [`step`](Self::step) with (`s`, `c`) = (sin q, cos q).
    fn step_trig(&mut self, links: &Links, i: usize, s: f64, c: f64) {
        turn(&mut self.r, i, s, c);
        self.t += self.r * links.trans[i + 1];
        if !links.pure[i + 1] {
            self.r *= links.rot[i + 1];
        }
    }

    fn transform(&self) -> Transform {
        Isometry3::from_parts(
            Translation3::from(self.t),
            nalgebra::UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(
                self.r,
            )),
        )
    }
}

/// The chain L0·Rot1·L1·…·Rot6·L6 (angles in radians).
fn chain(links: &Links, q_rad: &[f64; 6]) -> Frame {
    let mut f = Frame {
        r: links.rot[0],
        t: links.trans[0],
    };
    for (i, q) in q_rad.iter().enumerate() {
        f.step(links, i, *q);
    }
    f
}

/// Sines and cosines of six joint angles. A caller that evaluates a chain at fixed joint
/// vectors moved by a few angles that change (the simulated arm's zero offsets, scaled
/// per truth) adds the angles' sines and cosines instead of calling sin/cos: the error
/// scaling of each simulated truth evaluates 800 such poses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct JointTrig([(f64, f64); 6]);

impl JointTrig {
    /// Of joint angles in degrees.
    pub fn of_deg(joints_deg: &[f64; 6]) -> Self {
        Self(joints_deg.map(|q| sin_cos(q.to_radians())))
    }

    /// Of small joint angles in degrees: for |x| ≤ 0.01 rad the series of sin and cos to
    /// x⁵ and x⁴ (their next terms, below x⁷/5040 and x⁶/720, are under an ulp), else
    /// sin/cos. The simulated arm's zero offsets, backlash and deflection are hundredths
    /// of a degree.
    pub fn of_small_deg(angles_deg: &[f64; 6]) -> Self {
        Self(angles_deg.map(|a| {
            let x = a.to_radians();
            if x.abs() > 0.01 {
                return sin_cos(x);
            }
            let x2 = x * x;
            (
                x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0)),
                1.0 - x2 / 2.0 * (1.0 - x2 / 12.0),
            )
        }))
    }

    /// Of the sums of these angles and `other`'s (angle addition).
    pub fn plus(&self, other: &Self) -> Self {
        Self(std::array::from_fn(|i| {
            let ((sa, ca), (sb, cb)) = (self.0[i], other.0[i]);
            (sa * cb + ca * sb, ca * cb - sa * sb)
        }))
    }
}

/// An angle in degrees wrapped into (−180, 180].
fn wrap_deg(x: f64) -> f64 {
    // Already wrapped (every angle from atan2, acos): what the remainder gives, without
    // its libm call.
    if x > -180.0 && x <= 180.0 {
        return x;
    }
    let mut y = x % 360.0;
    if y > 180.0 {
        y -= 360.0;
    } else if y <= -180.0 {
        y += 360.0;
    }
    y
}

fn same_joints(a: &[f64; 6], b: &[f64; 6]) -> bool {
    a.iter().zip(b).all(|(x, y)| (x - y).abs() < 1e-9)
}

/// Small deviations of a real arm from its nominal geometry.
///
/// Link `i` of the real chain is `nominal_link_i · links[i]` (a general 6-DoF error
/// per link, expressed in the link's own frame), and joint `i` turns by
/// `q_i + joint_offsets_deg[i]` when commanded `q_i` (zero-offset errors).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicErrors {
    /// Right-multiplied error of each link L0..L6.
    pub links: [Transform; 7],
    /// Zero offsets of A1..A6, degrees.
    pub joint_offsets_deg: [f64; 6],
}

impl KinematicErrors {
    /// No error at all.
    pub fn none() -> Self {
        Self {
            links: [Transform::identity(); 7],
            joint_offsets_deg: [0.0; 6],
        }
    }

    /// The same errors multiplied by `k` (translations and rotation vectors scaled).
    pub fn scaled(&self, k: f64) -> Self {
        let scale =
            |t: &Transform| Isometry3::new(t.translation.vector * k, t.rotation.scaled_axis() * k);
        Self {
            links: self.links.map(|t| scale(&t)),
            joint_offsets_deg: self.joint_offsets_deg.map(|x| x * k),
        }
    }
}

impl Default for KinematicErrors {
    fn default() -> Self {
        Self::none()
    }
}

/// A real arm: a nominal model plus [`KinematicErrors`]. Forward kinematics only — the
/// controller computes joints with the nominal [`RobotModel::ik`] and the real arm then
/// stands at `PerturbedModel::fk(joints)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PerturbedModel {
    /// The model the controller believes in.
    pub nominal: RobotModel,
    /// How the real arm differs.
    pub errors: KinematicErrors,
}

impl PerturbedModel {
    /// A real arm from its nominal model and its errors.
    pub fn new(nominal: RobotModel, errors: KinematicErrors) -> Self {
        Self { nominal, errors }
    }

    /// True base_T_flange at the commanded joint angles (degrees).
    pub fn fk(&self, joints_deg: &[f64; 6]) -> Transform {
        self.fk_with_links(&self.links(), joints_deg)
    }

    /// The real arm's links L0..L6: each nominal link times its error (what [`fk`](Self::fk)
    /// multiplies out at every call).
    pub fn links(&self) -> Links {
        let mut links = self.nominal.geometry.links();
        for (l, e) in links.iter_mut().zip(&self.errors.links) {
            *l *= e;
        }
        Links::of(&links)
    }

    /// [`fk`](Self::fk) with the links of [`links`](Self::links) computed once by the
    /// caller (a simulation that places the arm thousands of times): bit for bit `fk`.
    pub fn fk_with_links(&self, links: &Links, joints_deg: &[f64; 6]) -> Transform {
        let mut q = [0.0; 6];
        for i in 0..6 {
            q[i] = (joints_deg[i] + self.errors.joint_offsets_deg[i]).to_radians();
        }
        chain(links, &q).transform()
    }

    /// True base_T_tcp = true base_T_flange · flange_T_tool.
    pub fn fk_tcp(&self, joints_deg: &[f64; 6], tool: &Transform) -> Transform {
        self.fk(joints_deg) * tool
    }

    /// The sines and cosines of the zero offsets: added to the commanded joints' (with
    /// [`JointTrig::plus`]), the turned angles [`Links::point`] and [`Links::flange`]
    /// take for this arm's [`links`](Self::links).
    pub fn offset_trig(&self) -> JointTrig {
        JointTrig::of_deg(&self.errors.joint_offsets_deg)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::frames::Kuka;
    use proptest::prelude::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// The reference for the Status fast path: the nearest of `ik`'s full list with
    /// that Status.
    fn nearest_in_status_of_ik(
        m: &RobotModel,
        pose: &Transform,
        status: u8,
        current: &[f64; 6],
    ) -> Option<IkSolution> {
        m.ik(pose)
            .into_iter()
            .filter(|s| s.status == status)
            .map(|s| (joint_move_cost(&s.joints, current), s))
            .min_by(|(a, _), (b, _)| a.partial_cmp(b).unwrap_or(std::cmp::Ordering::Equal))
            .map(|(_, s)| s)
    }

    fn max_diff(a: &Transform, b: &Transform) -> f64 {
        (a.to_homogeneous() - b.to_homogeneous()).abs().max()
    }

    fn angle_diff(a: f64, b: f64) -> f64 {
        (a - b).abs()
    }

    /// Joints within limits, away from the singularities (|A5| ≥ 1°, elbow ≥ 1° from
    /// stretched, wrist centre ≥ 10 mm off the A1 axis).
    fn regular(m: &RobotModel, q: &[f64; 6]) -> bool {
        let phi = m.geometry.stretch_angle_deg();
        let w = m.wrist_centre(q);
        q[4].abs() >= 1.0 && (q[2] - phi).abs() >= 1.0 && w.x.hypot(w.y) >= 10.0
    }

    fn random_joints(m: &RobotModel, rng: &mut ChaCha8Rng) -> [f64; 6] {
        let mut q = [0.0; 6];
        for (v, l) in q.iter_mut().zip(&m.limits) {
            *v = rng.random_range(l.min_deg..l.max_deg);
        }
        q
    }

    #[test]
    fn home_pose_is_1525_0_2000_a0_b90_c0() {
        let m = RobotModel::kr500_r2830();
        let f = m.fk(&HOME);
        let k = Kuka::from_transform(&f);
        let want = [1525.0, 0.0, 2000.0, 0.0, 90.0, 0.0];
        for (got, want) in k.to_array().iter().zip(want) {
            assert!((got - want).abs() < 1e-9, "{k:?}");
        }
        // Flange X points down.
        let x = f.rotation * Vector3::x();
        assert!((x - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        assert_eq!(m.status_turn(&HOME), (2, 2));
        let w = m.wrist_centre(&HOME);
        assert!((w - Vector3::new(1525.0, 0.0, 2290.0)).norm() < 1e-9);
    }

    #[test]
    fn zero_pose_points_along_x_with_identity_flange() {
        let m = RobotModel::kr500_r2830();
        let f = m.fk(&[0.0; 6]);
        let want = Vector3::new(500.0 + 1300.0 + 1025.0 + 290.0, 0.0, 1045.0 - 55.0);
        assert!((f.translation.vector - want).norm() < 1e-9);
        assert!(f.rotation.angle() < 1e-12);
    }

    #[test]
    fn joint_directions_follow_kuka() {
        let m = RobotModel::kr500_r2830();
        let home = m.fk(&HOME).translation.vector;
        // A1 positive turns about −z: from +x towards −y.
        let mut q = HOME;
        q[0] = 10.0;
        assert!(m.fk(&q).translation.vector.y < home.y - 100.0);
        // A2 positive (about +y) tilts the upright upper arm forward and down: +x, −z.
        let mut q = HOME;
        q[1] = -80.0;
        let p = m.fk(&q).translation.vector;
        assert!(p.x > home.x + 100.0 && p.z < home.z);
        // A3 positive (about +y) tips the forearm down.
        let mut q = HOME;
        q[2] = 100.0;
        assert!(m.fk(&q).translation.vector.z < home.z - 100.0);
        // A4 about −x: at the zero pose, +90° of A4 turns the flange's Y axis to −z.
        let mut q = [0.0; 6];
        q[3] = 90.0;
        let y = m.fk(&q).rotation * Vector3::y();
        assert!((y - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        // A6 about −x likewise.
        let mut q = [0.0; 6];
        q[5] = 90.0;
        let y = m.fk(&q).rotation * Vector3::y();
        assert!((y - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
        // A5 about +y: +90° points the flange down.
        let mut q = [0.0; 6];
        q[4] = 90.0;
        let x = m.fk(&q).rotation * Vector3::x();
        assert!((x - Vector3::new(0.0, 0.0, -1.0)).norm() < 1e-12);
    }

    /// The study's fast path gives what the general one gives, bit for bit: the nearest
    /// solution in a Status equals `min_by` over `ik`'s list filtered by it.
    #[test]
    fn fast_paths_are_bit_equal() {
        use rand::{Rng, SeedableRng};
        let m = RobotModel::kr500_r2830();
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut found = 0;
        for _ in 0..3000 {
            let q: [f64; 6] = std::array::from_fn(|i| {
                let l = m.limits[i];
                rng.random_range(l.min_deg..l.max_deg)
            });
            let current: [f64; 6] = std::array::from_fn(|i| q[i] + rng.random_range(-30.0..30.0));
            let pose = m.fk(&q);
            for status in 0..8u8 {
                let slow = nearest_in_status_of_ik(&m, &pose, status, &current);
                let fast = m.ik_nearest_in_status(&pose, status, &current);
                assert_eq!(fast, slow, "{q:?} status {status}");
                found += usize::from(fast.is_some());
            }
        }
        assert!(found > 3000, "{found}");
    }

    /// The Status fast path at the singular and boundary poses where `solve` drops
    /// duplicates or a Status bit sits on its boundary: stretched elbow, A5 = 0 and
    /// ±180°, wrist centre on the A1 axis, joints at their limits — the same solution as
    /// `min_by` over `ik`'s list, bit for bit, for every Status.
    #[test]
    fn status_fast_path_is_bit_equal_at_singularities() {
        let m = RobotModel::kr500_r2830();
        let phi = m.geometry.stretch_angle_deg();
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let mut poses = Vec::new();
        for _ in 0..400 {
            let q = random_joints(&m, &mut rng);
            let lim = |i: usize| m.limits[i];
            for (i, v) in [
                (2, phi),
                (2, phi + 1e-10),
                (2, phi - 1e-10),
                (4, 0.0),
                (4, 1e-12),
                (4, -1e-12),
                (1, lim(1).max_deg),
                (2, lim(2).min_deg),
                (4, lim(4).max_deg),
                (0, lim(0).max_deg),
                (3, lim(3).min_deg),
                (5, 10.0),
                (5, -10.0),
            ] {
                let mut p = q;
                p[i] = v;
                poses.push(p);
            }
            // Stretched elbow and A5 = 0 together.
            let mut p = q;
            p[2] = phi;
            p[4] = 0.0;
            poses.push(p);
        }
        // Wrist centre on the A1 axis: A2/A3 put it at x_a1 = 0 (solve A2 for A3 = 60°).
        let g = m.geometry;
        let (l, beta) = (g.forearm.hypot(g.a4_drop), atan2(-g.a4_drop, g.forearm));
        for k in 0..200 {
            let a3 = (40.0 + 0.3 * k as f64).to_radians();
            // x_a1(q2) = a2_offset + upper·cos q2 + l·cos(beta − a3 − q2) = 0 by bisection.
            let f = |q2: f64| g.a2_offset + g.upper_arm * cos(q2) + l * cos(beta - a3 - q2);
            let (mut lo, mut hi) = (-130f64.to_radians(), 20f64.to_radians());
            if f(lo).signum() == f(hi).signum() {
                continue;
            }
            for _ in 0..200 {
                let mid = 0.5 * (lo + hi);
                if f(mid).signum() == f(lo).signum() {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let mut q = random_joints(&m, &mut rng);
            q[1] = lo.to_degrees();
            q[2] = a3.to_degrees();
            poses.push(q);
        }
        let mut found = 0;
        for q in &poses {
            let pose = m.fk(q);
            let current: [f64; 6] = std::array::from_fn(|i| q[i] + rng.random_range(-30.0..30.0));
            for status in 0..9u8 {
                let slow = nearest_in_status_of_ik(&m, &pose, status, &current);
                let fast = m.ik_nearest_in_status(&pose, status, &current);
                assert_eq!(fast, slow, "{q:?} status {status}");
                found += usize::from(fast.is_some());
            }
        }
        assert!(found > poses.len(), "{found} of {}", poses.len());
    }

    /// The reference for the height gradient: a point fixed in the flange frame (mm) in
    /// the base — `fk * point` to rounding — and its derivative by each joint angle, mm
    /// per rad: column i is aᵢ × (p − oᵢ), aᵢ the unit axis of joint i and oᵢ the origin
    /// of its frame, both in the base, from the frames of the chain multiplied out from
    /// the base (the positional part of the geometric Jacobian).
    fn point_jacobian(
        m: &RobotModel,
        trig: &JointTrig,
        point: &Point3<f64>,
    ) -> (Vector3<f64>, [Vector3<f64>; 6]) {
        let links = Links::nominal(&m.geometry);
        let mut f = Frame {
            r: links.rot[0],
            t: links.trans[0],
        };
        let mut axes = [(Vector3::zeros(), Vector3::zeros()); 6];
        for (i, (s, c)) in trig.0.iter().enumerate() {
            // Joint i turns about its axis in the frame f (before its rotation), through
            // f's origin.
            let (k, sign) = AXIS[i];
            axes[i] = (f.r.column(k) * sign, f.t);
            f.step_trig(&links, i, *s, *c);
        }
        let p = f.r * point.coords + f.t;
        (p, axes.map(|(a, o)| a.cross(&(p - o))))
    }

    /// The point Jacobian against forward differences of the FK: a step h (rad) of joint
    /// i moves the point by h·J_i + e with |e| ≤ h²/2·|p − oᵢ| (the second derivative
    /// aᵢ × (aᵢ × (p − oᵢ)) is at most the distance from the joint's origin) plus the FK's
    /// rounding (a few ulp of |p|, divided by h).
    #[test]
    fn point_jacobian_matches_finite_differences() {
        let m = RobotModel::kr500_r2830();
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let point = Point3::new(350.0, -40.0, 120.0);
        let h_deg = 1e-4f64;
        let h = h_deg.to_radians();
        for _ in 0..2000 {
            let q = random_joints(&m, &mut rng);
            let (p, jac) = point_jacobian(&m, &JointTrig::of_deg(&q), &point);
            // The same chain; `fk` also turns its rotation matrix into a quaternion.
            let fk_p = (m.fk(&q) * point).coords;
            assert!(
                (p - fk_p).norm() <= 64.0 * f64::EPSILON * p.norm(),
                "{p} vs {fk_p}"
            );
            let (_, steps) = m.fk_joint_steps(&q, h_deg);
            let links = m.geometry.links();
            let mut t = links[0];
            for i in 0..6 {
                let o = t.translation.vector;
                let a = JOINT_AXES[i];
                t = t
                    * Isometry3::rotation(Vector3::new(a[0], a[1], a[2]) * q[i].to_radians())
                    * links[i + 1];
                let fd = ((steps[i] * point).coords - p) / h;
                let tol = 0.5 * h * (p - o).norm() + 64.0 * f64::EPSILON * p.norm() / h;
                assert!(
                    (fd - jac[i]).norm() <= tol,
                    "{q:?} A{}: {fd} vs {}",
                    i + 1,
                    jac[i]
                );
            }
        }
    }

    /// The passes from the flange back to the base agree with the frames multiplied out
    /// from the base to rounding: each of the 13 steps rounds a few ulp of values below the arm's reach
    /// plus the point's offset (< 4000 mm), so 64 ulp of that bounds the sum.
    #[test]
    fn flange_down_passes_agree_with_the_chain() {
        let m = RobotModel::kr500_r2830();
        let arm = PerturbedModel::new(m, {
            let mut e = KinematicErrors::none();
            e.links[2] = Isometry3::new(
                Vector3::new(0.3, -0.2, 0.1),
                Vector3::new(1e-3, 2e-3, -1e-3),
            );
            e.links[5] = Isometry3::new(
                Vector3::new(-0.1, 0.2, 0.4),
                Vector3::new(-2e-3, 1e-3, 3e-3),
            );
            e
        });
        let links = arm.links();
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let point = Point3::new(350.0, -40.0, 120.0);
        let tol = 64.0 * f64::EPSILON * 4000.0;
        for _ in 0..2000 {
            let q = random_joints(&m, &mut rng);
            let trig = JointTrig::of_deg(&q);
            let chained = (links.flange(&trig) * point).coords;
            let down = links.point(&trig, &point.coords);
            assert!((down - chained).norm() <= tol, "{q:?}: {down} vs {chained}");
            let (_, jac) = point_jacobian(&m, &trig, &point);
            let grad = m.point_height_gradient(&trig, &point);
            for i in 0..6 {
                assert!(
                    (grad[i] - jac[i].z).abs() <= tol,
                    "{q:?} A{}: {} vs {}",
                    i + 1,
                    grad[i],
                    jac[i].z
                );
            }
        }
    }

    /// The small-angle series and the angle addition give sin/cos of the sum to rounding:
    /// the sum's radians at |q| ≤ 350° carry up to 4 ulp of 1 (ulp(6.1) = 4ε), the
    /// products and sums of the addition ≤ 3 ulp, sin/cos themselves ≤ 1.
    #[test]
    fn joint_trig_adds_angles_to_rounding() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for _ in 0..20_000 {
            let q: [f64; 6] = std::array::from_fn(|_| rng.random_range(-350.0..350.0));
            // Up to 0.01 rad by the series, beyond it by sin/cos.
            let small: [f64; 6] = std::array::from_fn(|_| rng.random_range(-0.7..0.7));
            let sum = JointTrig::of_deg(&q).plus(&JointTrig::of_small_deg(&small));
            for i in 0..6 {
                let (s, c) = (q[i] + small[i]).to_radians().sin_cos();
                let tol = 8.0 * f64::EPSILON;
                assert!((sum.0[i].0 - s).abs() <= tol, "{} + {}", q[i], small[i]);
                assert!((sum.0[i].1 - c).abs() <= tol, "{} + {}", q[i], small[i]);
            }
        }
    }

    #[test]
    fn fk_tcp_appends_the_tool() {
        let m = RobotModel::kr500_r2830();
        let tool = Kuka::new(400.0, 0.0, 0.0, 0.0, 0.0, 0.0).to_transform();
        let p = m.fk_tcp(&HOME, &tool).translation.vector;
        assert!((p - Vector3::new(1525.0, 0.0, 1600.0)).norm() < 1e-9);
    }

    #[test]
    fn limits_are_checked_per_axis() {
        let m = RobotModel::kr500_r2830();
        assert_eq!(m.check_limits(&HOME), Ok(()));
        let mut q = HOME;
        q[1] = 25.0;
        let e = m.check_limits(&q).err();
        assert_eq!(
            e,
            Some(LimitError {
                axis: 2,
                value: 25.0,
                min: -130.0,
                max: 20.0
            })
        );
        let mut q = HOME;
        q[5] = f64::NAN;
        assert_eq!(m.check_limits(&q).map_err(|e| e.axis), Err(6));
        q[5] = 350.0;
        assert!(m.check_limits(&q).is_ok());
    }

    #[test]
    fn every_configuration_round_trips_and_all_status_values_occur() {
        let m = RobotModel::kr500_r2830();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut seen = [0usize; 8];
        let mut checked = 0;
        while checked < 2000 {
            let q = random_joints(&m, &mut rng);
            if !regular(&m, &q) {
                continue;
            }
            checked += 1;
            let pose = m.fk(&q);
            let (s, t) = m.status_turn(&q);
            seen[s as usize] += 1;
            let configs = m.ik_configurations(&pose);
            let statuses: Vec<u8> = configs.iter().map(|c| c.status).collect();
            for (i, a) in statuses.iter().enumerate() {
                assert!(
                    !statuses[i + 1..].contains(a),
                    "duplicate S in {statuses:?}"
                );
            }
            for c in &configs {
                assert!(max_diff(&m.fk(&c.joints), &pose) <= 1e-9, "{q:?} → {c:?}");
            }
            let back = m.ik_with(&pose, s, t);
            let back = back.map(|b| b.joints);
            let ok = back
                .as_ref()
                .map(|b| b.iter().zip(&q).all(|(a, b)| angle_diff(*a, *b) < 1e-7))
                .unwrap_or(false);
            assert!(ok, "{q:?} S{s} T{t} → {back:?}");
        }
        assert!(seen.iter().all(|n| *n > 0), "status values seen: {seen:?}");
    }

    #[test]
    fn poses_taught_at_a_joint_limit_are_solved() {
        let m = RobotModel::kr500_r2830();
        let q = [185.0, 20.0, -100.0, 350.0, 120.0, -350.0];
        let pose = m.fk(&q);
        let (s, t) = m.status_turn(&q);
        let back = m.ik_with(&pose, s, t).map(|b| b.joints);
        let ok = back
            .as_ref()
            .map(|b| b.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-7))
            .unwrap_or(false);
        assert!(ok, "{back:?}");
        assert!(back.map(|b| m.check_limits(&b).is_ok()).unwrap_or(false));
    }

    #[test]
    fn unreachable_and_out_of_limit_poses_are_refused() {
        let m = RobotModel::kr500_r2830();
        let far = Kuka::new(5000.0, 0.0, 1000.0, 0.0, 90.0, 0.0).to_transform();
        assert!(m.ik(&far).is_empty());
        assert_eq!(m.ik_nearest(&far, &HOME), Err(IkError::Unreachable));
        // Straight below the base: every configuration needs A2 or A3 beyond its limit.
        let below = Kuka::new(600.0, 0.0, -1500.0, 0.0, 90.0, 0.0).to_transform();
        assert!(!m.ik_configurations(&below).is_empty());
        assert!(matches!(
            m.ik_nearest(&below, &HOME),
            Err(IkError::OutOfLimits(_))
        ));
        let home = m.fk(&HOME);
        assert_eq!(
            m.ik_with(&home, 2, 63),
            Err(IkError::NoSuchConfiguration {
                status: 2,
                turn: 63
            })
        );
    }

    #[test]
    fn nearest_keeps_the_free_joint_at_the_wrist_singularity() {
        let m = RobotModel::kr500_r2830();
        let q = [10.0, -80.0, 80.0, 30.0, 0.0, -20.0];
        let pose = m.fk(&q);
        let s = m.ik_nearest(&pose, &q).map(|s| s.joints);
        let ok = s
            .as_ref()
            .map(|s| s.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-6))
            .unwrap_or(false);
        assert!(ok, "{s:?}");
        let s = m.ik_nearest(&pose, &HOME).map(|s| m.fk(&s.joints));
        assert!(s.map(|f| max_diff(&f, &pose) < 1e-9).unwrap_or(false));
    }

    #[test]
    fn perturbed_model_without_errors_is_nominal_and_errors_move_the_flange() {
        let m = RobotModel::kr500_r2830();
        let p = PerturbedModel::new(m, KinematicErrors::none());
        let q = [12.0, -70.0, 60.0, 40.0, -30.0, 100.0];
        assert!(max_diff(&p.fk(&q), &m.fk(&q)) < 1e-12);
        let mut e = KinematicErrors::none();
        e.joint_offsets_deg[0] = 0.01;
        let p = PerturbedModel::new(m, e);
        let d = (p.fk(&HOME).translation.vector - m.fk(&HOME).translation.vector).norm();
        // A1 offset 0.01° at 1525 mm from the A1 axis.
        assert!((d - 1525.0 * 0.01f64.to_radians()).abs() < 1e-9, "{d}");
        let mut e = KinematicErrors::none();
        e.links[2] = Isometry3::translation(0.2, 0.0, 0.0);
        let p = PerturbedModel::new(m, e);
        let d = p.fk(&HOME).translation.vector - m.fk(&HOME).translation.vector;
        // Upper arm 0.2 mm longer: at home it stands vertical.
        assert!((d - Vector3::new(0.0, 0.0, 0.2)).norm() < 1e-9, "{d}");
        let half = e.scaled(0.5);
        assert!((half.links[2].translation.vector.x - 0.1).abs() < 1e-15);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(256))]
        #[test]
        fn fk_ik_fk_round_trip(a1 in -185.0..185.0f64, a2 in -130.0..20.0f64, a3 in -100.0..144.0f64,
                               a4 in -350.0..350.0f64, a5 in -120.0..120.0f64, a6 in -350.0..350.0f64) {
            let m = RobotModel::kr500_r2830();
            let q = [a1, a2, a3, a4, a5, a6];
            prop_assume!(regular(&m, &q));
            let pose = m.fk(&q);
            let all = m.ik(&pose);
            prop_assert!(!all.is_empty());
            for s in &all {
                prop_assert!(m.check_limits(&s.joints).is_ok());
                prop_assert!(max_diff(&m.fk(&s.joints), &pose) <= 1e-9, "{:?}", s);
                prop_assert_eq!((s.status, s.turn), m.status_turn(&s.joints));
            }
            // The commanded vector itself is among the solutions.
            prop_assert!(all.iter().any(|s| s.joints.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-7)));
            // Nearest to itself is itself.
            let n = m.ik_nearest(&pose, &q).map_err(|e| TestCaseError::fail(e.to_string()))?;
            prop_assert!(n.joints.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-7));
        }
    }
}
