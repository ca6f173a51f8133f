//! The interface between the interpreter and the controller it runs on (the mock's
//! simulated robot, its I/O and its sockets): the [`Host`] trait and what a motion
//! hands to it.
//!
//! The interpreter does the KRL side of a motion — it evaluates the target, fills the
//! components a partial aggregate leaves out from the current position, and resolves a
//! Cartesian target (a TCP pose in `$BASE` with `$TOOL`) into the flange pose in the
//! robot's base: `flange = $BASE · target · inv($TOOL)`. The host does the robot side:
//! inverse kinematics with its model, limits, moving (instantly or in simulated time),
//! and reporting where the arm is. Nothing here blocks or knows about sockets; a host
//! that talks to sockets does so inside its methods.

use crate::ast::{Approx, MotionKind};
use crate::error::Location;
use crate::value::Value;
use reentry_kinematics::frames::{Kuka, Transform};

/// Why a host refused or stopped something.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct HostError {
    /// What happened, in words (e.g. `pose out of the arm's reach`).
    pub message: String,
}

impl HostError {
    /// An error with a message.
    pub fn new(message: impl Into<String>) -> Self {
        Self {
            message: message.into(),
        }
    }
}

/// Joint values: A1..A6 and E1..E6 in degrees (or mm for linear external axes).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Axes {
    /// A1..A6.
    pub a: [f64; 6],
    /// E1..E6.
    pub e: [f64; 6],
}

/// Where the flange is: its pose in the robot base with the arm's Status and Turn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlangePose {
    /// base_T_flange.
    pub pose: Transform,
    /// KUKA Status.
    pub status: u8,
    /// KUKA Turn.
    pub turn: u8,
}

/// A motion's target as handed to the host.
#[derive(Debug, Clone, PartialEq)]
pub enum Target {
    /// Axis values (an AXIS/E6AXIS target, unset components already filled from the
    /// current axes).
    Axes(Axes),
    /// A Cartesian target (FRAME/POS/E6POS).
    Cartesian {
        /// The programmed TCP pose in `$BASE` (unset components filled from `$POS_ACT`).
        tcp_in_base: Kuka,
        /// The flange pose the target requires, in the robot base:
        /// `$BASE · tcp_in_base · inv($TOOL)`.
        flange: Transform,
        /// Status if the target carried one (PTP uses it; LIN ignores it).
        status: Option<u8>,
        /// Turn if the target carried one.
        turn: Option<u8>,
        /// E1..E6 (unset components filled from the current axes).
        ext: [f64; 6],
    },
}

/// Motion settings in force when the motion was programmed.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionSettings {
    /// `$BASE`.
    pub base: Transform,
    /// `$TOOL`.
    pub tool: Transform,
    /// `$VEL.CP` in m/s.
    pub vel_cp: f64,
    /// `$VEL_AXIS[1..6]` in percent.
    pub vel_axis: [f64; 6],
    /// `$APO.CDIS` in mm.
    pub apo_cdis: f64,
    /// `$APO.CPTP` in percent.
    pub apo_cptp: f64,
}

/// One motion statement being executed.
#[derive(Debug, Clone, PartialEq)]
pub struct Motion {
    /// PTP or LIN (the interpolation the host moves with; `CIRC`, `SCIRC`, `SPL` hand
    /// their end point as a LIN: the mock does not follow the arc or the spline).
    pub kind: MotionKind,
    /// The statement's word: `PTP`, `LIN`, `CIRC`, `PTP_REL`, `LIN_REL`, `SPTP`, `SLIN`,
    /// `SCIRC`, `SPL`.
    pub word: &'static str,
    /// `CIRC`/`SCIRC`: the auxiliary point (TCP in `$BASE`).
    pub aux: Option<Kuka>,
    /// Where to go.
    pub target: Target,
    /// Approximation flag (`C_DIS`, ...). The interpreter always hands the exact target;
    /// a host may round the corner, but must end at the target.
    pub approx: Approx,
    /// Velocities, approximation distances, base and tool.
    pub settings: MotionSettings,
    /// The statement.
    pub location: Location,
}

/// What the interpreter needs from the controller it runs on.
pub trait Host {
    /// Execute a motion. Return an error when the target is unreachable or outside the
    /// joint limits: the program then stops with that message at the motion's line.
    fn motion(&mut self, motion: &Motion) -> Result<(), HostError>;

    /// The current axis values (`$AXIS_ACT`).
    fn axes(&mut self) -> Result<Axes, HostError>;

    /// The current flange pose in the robot base with Status and Turn (from which the
    /// interpreter computes `$POS_ACT` in the current `$BASE`/`$TOOL`).
    fn flange(&mut self) -> Result<FlangePose, HostError>;

    /// Inverse kinematics for KRL's `INVERSE`: the axes that put the flange at `flange`
    /// (robot base), with Status/Turn if given, else nearest to `start`. An error makes
    /// `INVERSE` report `IERR = -1`.
    fn inverse(
        &mut self,
        flange: &Transform,
        status: Option<u8>,
        turn: Option<u8>,
        start: &Axes,
    ) -> Result<Axes, HostError>;

    /// Forward kinematics for KRL's `FORWARD`: the flange pose of `axes`.
    fn forward(&mut self, axes: &Axes) -> Result<FlangePose, HostError>;

    /// The digital input `$IN[n]` (1-based).
    fn input(&mut self, n: usize) -> bool;

    /// The program set the digital output `$OUT[n]` (1-based) to `value`.
    fn output(&mut self, n: usize, value: bool);

    /// The flag `$FLAG[n]` (1-based). The host keeps the flags because EthernetKRL sets
    /// them from outside the program (connection alive, message received).
    fn flag(&mut self, n: usize) -> bool;

    /// The program set `$FLAG[n]` to `value`.
    fn set_flag(&mut self, n: usize, value: bool);

    /// The controller clock in seconds (drives `$TIMER[]`).
    fn now(&mut self) -> f64;

    /// `WAIT SEC seconds`: let that much (simulated) time pass.
    fn wait_sec(&mut self, seconds: f64) -> Result<(), HostError>;

    /// A `WAIT FOR` condition is false: let time pass until something may have changed
    /// (an input, a message, a timer). Return an error to stop the program (e.g. the host
    /// knows nothing will ever change). The interpreter also stops a `WAIT FOR` that stays
    /// false for longer than [`crate::RunOptions::wait_limit_s`] of host time.
    fn idle(&mut self) -> Result<(), HostError>;

    /// `HALT` was executed at `at`: return `Ok` to continue (the operator pressed start),
    /// an error to end the program.
    fn halt(&mut self, at: &Location) -> Result<(), HostError>;

    /// A host-provided function (EKI_*, RSI_*, or any [`crate::Signature`] the host
    /// declared), called with its arguments in order; OUT arguments are written back from
    /// `args` after the call. `None`: this host does not provide `name` (the program stops
    /// with an error). The name is upper-case.
    fn call(&mut self, name: &str, args: &mut [Value]) -> Option<Result<Value, HostError>>;
}
