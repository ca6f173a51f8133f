//! A ready [`Host`]: instant motion on the nominal KR 500 R2830 model
//! (`reentry_kinematics::robot`), a simulated clock, digital I/O with optional wiring
//! (an output that drives an input after a delay, like a drill that reports "done"),
//! host functions supplied as closures, and a record of every motion.
//!
//! It models what a controller does with the targets: a Cartesian PTP target that
//! carries Status and Turn goes to exactly that configuration; a LIN target, or a PTP
//! target without S/T, goes to the solution nearest the current axes; joint limits are
//! enforced. It does not interpolate paths, check collisions or take motion time.

use crate::ast::MotionKind;
use crate::eki::EkiChannel;
use crate::error::Location;
use crate::host::{Axes, FlangePose, Host, HostError, Motion, Target};
use crate::rsi::RsiState;
use crate::value::Value;
use reentry_kinematics::frames::{Kuka, Transform};
use reentry_kinematics::robot::{HOME, RobotModel};
use std::collections::HashMap;

/// One executed motion.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionRecord {
    /// PTP or LIN.
    pub kind: MotionKind,
    /// The statement's word (`PTP`, `LIN`, `CIRC`, `LIN_REL`, `SPL`, ...).
    pub word: &'static str,
    /// The statement.
    pub location: Location,
    /// Axes after the motion.
    pub joints: [f64; 6],
    /// Flange pose after the motion (nominal model), robot base.
    pub flange: Transform,
    /// The programmed TCP pose in `$BASE` (Cartesian targets).
    pub tcp_in_base: Option<Kuka>,
    /// `$BASE` and `$TOOL` at the motion.
    pub base: Transform,
    /// `$TOOL` at the motion.
    pub tool: Transform,
    /// RSI was on (`RSI_ON` … `RSI_OFF`) during the motion.
    pub rsi: bool,
}

impl MotionRecord {
    /// Where the TCP went, in the robot base: flange · tool.
    pub fn tcp_in_robot(&self) -> Transform {
        self.flange * self.tool
    }
}

/// Called at every [`Host::idle`] with the simulated time and the EKI channels (a test's
/// client: connect, deliver messages, collect answers); an error ends the program.
pub type IdleHook = Box<dyn FnMut(f64, &mut [EkiChannel]) -> Result<(), HostError> + Send>;

/// A host function provided by a closure.
pub type HostFn = Box<dyn FnMut(&mut [Value]) -> Result<Value, HostError> + Send>;

/// The nominal-model host.
pub struct NominalHost {
    /// The arm.
    pub model: RobotModel,
    /// Current A1..A6.
    pub joints: [f64; 6],
    /// Current E1..E6.
    pub ext: [f64; 6],
    /// Simulated time, seconds.
    pub time: f64,
    /// `$IN[1..=4096]` (index 0 is `$IN[1]`).
    pub inputs: Vec<bool>,
    /// `$FLAG[1..=1024]` (index 0 is `$FLAG[1]`).
    pub flags: Vec<bool>,
    /// Every `$OUT` write: (time, n, value).
    pub output_log: Vec<(f64, usize, bool)>,
    /// Executed motions (when `record` is true).
    pub motions: Vec<MotionRecord>,
    /// Record motions in `motions`.
    pub record: bool,
    /// Number of motions executed.
    pub motion_count: u64,
    /// Time a `WAIT FOR` step advances the clock when nothing is scheduled, seconds.
    pub idle_step_s: f64,
    /// `HALT` continues (true) or ends the program (false, the default).
    pub continue_on_halt: bool,
    /// `HALT`s seen.
    pub halts: Vec<Location>,
    /// EthernetKRL channels serving `EKI_*` calls (by the channel name of the call).
    pub eki: Vec<EkiChannel>,
    /// RSI state serving `RSI_*` calls (no context files known until set).
    pub rsi: RsiState,
    idle_hook: Option<IdleHook>,
    wires: Vec<(usize, usize, f64)>,
    pending: Vec<(f64, usize, bool)>,
    functions: HashMap<String, HostFn>,
}

impl Default for NominalHost {
    fn default() -> Self {
        Self::new()
    }
}

impl NominalHost {
    /// The KR 500 R2830 at home, time 0, all inputs off.
    pub fn new() -> Self {
        Self {
            model: RobotModel::kr500_r2830(),
            joints: HOME,
            ext: [0.0; 6],
            time: 0.0,
            inputs: vec![false; crate::check::IO_COUNT],
            flags: vec![false; crate::check::FLAG_COUNT],
            output_log: vec![],
            motions: vec![],
            record: true,
            motion_count: 0,
            idle_step_s: 0.012,
            continue_on_halt: false,
            halts: vec![],
            eki: vec![],
            rsi: RsiState::default(),
            idle_hook: None,
            wires: vec![],
            pending: vec![],
            functions: HashMap::new(),
        }
    }

    /// When `$OUT[output]` is set, `$IN[input]` follows it `delay_s` seconds later.
    pub fn wire(&mut self, output: usize, input: usize, delay_s: f64) {
        self.wires.push((output, input, delay_s));
    }

    /// Provide a host function (e.g. `EKI_GETREAL`); `name` in any case.
    pub fn provide(&mut self, name: &str, f: HostFn) {
        self.functions.insert(name.to_ascii_uppercase(), f);
    }

    /// Run `hook` at every idle step (before the clock advances).
    pub fn on_idle(&mut self, hook: IdleHook) {
        self.idle_hook = Some(hook);
    }

    fn apply_eki_flags(&mut self) {
        let mut changes = vec![];
        for ch in &mut self.eki {
            changes.extend(ch.take_flags());
        }
        for (n, v) in changes {
            self.set_flag(n, v);
        }
    }

    /// Set `$IN[n]` (1-based).
    pub fn set_input(&mut self, n: usize, v: bool) {
        if let Some(s) = n.checked_sub(1).and_then(|i| self.inputs.get_mut(i)) {
            *s = v;
        }
    }

    fn apply_pending(&mut self) {
        let now = self.time;
        let mut due: Vec<(f64, usize, bool)> = vec![];
        self.pending.retain(|p| {
            if p.0 <= now {
                due.push(*p);
                false
            } else {
                true
            }
        });
        due.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (_, n, v) in due {
            self.set_input(n, v);
        }
    }
}

impl Host for NominalHost {
    fn motion(&mut self, m: &Motion) -> Result<(), HostError> {
        let (joints, tcp) = match &m.target {
            Target::Axes(a) => {
                self.model
                    .check_limits(&a.a)
                    .map_err(|e| HostError::new(e.to_string()))?;
                self.ext = a.e;
                (a.a, None)
            }
            Target::Cartesian {
                tcp_in_base,
                flange,
                status,
                turn,
                ext,
            } => {
                let sol = match (m.kind, status, turn) {
                    (MotionKind::Ptp, Some(s), Some(t)) => self.model.ik_with(flange, *s, *t),
                    _ => self.model.ik_nearest(flange, &self.joints),
                }
                .map_err(|e| HostError::new(e.to_string()))?;
                self.ext = *ext;
                (sol.joints, Some(*tcp_in_base))
            }
        };
        self.joints = joints;
        self.motion_count += 1;
        if self.record {
            self.motions.push(MotionRecord {
                kind: m.kind,
                word: m.word,
                location: m.location.clone(),
                joints,
                flange: self.model.fk(&joints),
                tcp_in_base: tcp,
                base: m.settings.base,
                tool: m.settings.tool,
                rsi: self.rsi.active().is_some(),
            });
        }
        Ok(())
    }

    fn axes(&mut self) -> Result<Axes, HostError> {
        Ok(Axes {
            a: self.joints,
            e: self.ext,
        })
    }

    fn flange(&mut self) -> Result<FlangePose, HostError> {
        let (status, turn) = self.model.status_turn(&self.joints);
        Ok(FlangePose {
            pose: self.model.fk(&self.joints),
            status,
            turn,
        })
    }

    fn inverse(
        &mut self,
        flange: &Transform,
        status: Option<u8>,
        turn: Option<u8>,
        start: &Axes,
    ) -> Result<Axes, HostError> {
        let sol = match (status, turn) {
            (Some(s), Some(t)) => self.model.ik_with(flange, s, t),
            _ => self.model.ik_nearest(flange, &start.a),
        }
        .map_err(|e| HostError::new(e.to_string()))?;
        Ok(Axes {
            a: sol.joints,
            e: start.e,
        })
    }

    fn forward(&mut self, axes: &Axes) -> Result<FlangePose, HostError> {
        let (status, turn) = self.model.status_turn(&axes.a);
        Ok(FlangePose {
            pose: self.model.fk(&axes.a),
            status,
            turn,
        })
    }

    fn flag(&mut self, n: usize) -> bool {
        n.checked_sub(1)
            .and_then(|i| self.flags.get(i))
            .copied()
            .unwrap_or(false)
    }

    fn set_flag(&mut self, n: usize, value: bool) {
        if let Some(s) = n.checked_sub(1).and_then(|i| self.flags.get_mut(i)) {
            *s = value;
        }
    }

    fn input(&mut self, n: usize) -> bool {
        n.checked_sub(1)
            .and_then(|i| self.inputs.get(i))
            .copied()
            .unwrap_or(false)
    }

    fn output(&mut self, n: usize, value: bool) {
        self.output_log.push((self.time, n, value));
        for &(o, i, d) in &self.wires {
            if o == n {
                self.pending.push((self.time + d, i, value));
            }
        }
        self.apply_pending();
    }

    fn now(&mut self) -> f64 {
        self.time
    }

    fn wait_sec(&mut self, seconds: f64) -> Result<(), HostError> {
        self.time += seconds;
        self.apply_pending();
        Ok(())
    }

    fn idle(&mut self) -> Result<(), HostError> {
        if let Some(hook) = &mut self.idle_hook {
            hook(self.time, &mut self.eki)?;
        }
        self.apply_eki_flags();
        let next = self
            .pending
            .iter()
            .map(|p| p.0)
            .fold(f64::INFINITY, f64::min);
        self.time = if next.is_finite() && next > self.time {
            next
        } else {
            self.time + self.idle_step_s
        };
        self.apply_pending();
        Ok(())
    }

    fn halt(&mut self, at: &Location) -> Result<(), HostError> {
        self.halts.push(at.clone());
        if self.continue_on_halt {
            Ok(())
        } else {
            Err(HostError::new("program halted"))
        }
    }

    fn call(&mut self, name: &str, args: &mut [Value]) -> Option<Result<Value, HostError>> {
        if let Some(f) = self.functions.get_mut(name) {
            return Some(f(args));
        }
        if let Some(r) = self.rsi.call(name, args) {
            return Some(r);
        }
        let r = self.eki.iter_mut().find_map(|ch| ch.call(name, args));
        self.apply_eki_flags();
        r
    }
}
