//! One live RSI stream, sans-IO: [`Streamer`] takes each datagram's bytes, its sender and
//! the time it arrived (`now` is always an argument; nothing here reads a clock or owns a
//! socket) and writes the `<Sen>` reply into a caller buffer. The servers in
//! [`super::server`] move those bytes.
//!
//! Per `<Rob>` datagram, in this order:
//! 1. **Peer**: with `controller.rsi_controller` (an `ip:port`, or an `ip` for any port)
//!    only that address is the controller. Without it the stream locks on to the first
//!    address that sends [`LOCK_ON_DATAGRAMS`] well-formed datagrams in a row with
//!    increasing IPOCs (logged; the datagrams before are ignored and counted in
//!    `before_lock`), so one stray `<Rob>` from another local address cannot take the
//!    link. Datagrams from anywhere else are ignored and counted.
//! 2. **Parse** with the protocols crate (reusing one [`RobState`], no allocation in steady
//!    state); a malformed datagram, or one lacking what the mode needs, is ignored and
//!    counted — it is not fresh input and neither refreshes the link nor moves the
//!    correction.
//! 3. **IPOC**: one not above the last answered one is stale (reordered, repeated) and is
//!    ignored; a jump of more than one cycle is an IPOC gap (counted, with the cycles
//!    missed). A jump further ahead than the stream could have been silent
//!    ([`Streamer::max_ipoc_jump`]: twice the link timeout plus 10 cycles) is an IPOC
//!    jump: ignored, counted and reported, and the last IPOC is kept — one far-future IPOC
//!    does not make every later datagram stale. When the controller keeps sending but
//!    every datagram is ignored for the link timeout, the stream ends saying why
//!    ([`EndReason::Ignored`]). The controller's `Delay` is tracked (last value and growth).
//! 4. **Correction** (see [`super::correction`]): the programmed pose x is `RSol` when the
//!    datagram carries it, else `RIst` with the correction in force removed; the target is
//!    `ΔT·x`; the correction sent moves toward it by one rate-limited step from the
//!    correction in force (so it ramps in from zero, and a new ΔT is ramped, never
//!    jumped). The correction in force is the last reply the controller applied: when its
//!    `Delay` count grows by more than the IPOC gap explains, our last reply was lost or
//!    late and the controller still holds the one before (HOLDON), so the step starts
//!    there — the controller never sees a change beyond one step, whatever the loss.
//!    If the target at this pose passes a limit, the stream ends: the reply carries
//!    `Stop` = 1 and `EStr` with the reason and holds the correction in force (when the
//!    RECEIVE layout has no `Stop`, nothing more is sent and the controller stops at its
//!    Timeout).
//!    In [`Mode::Axis`] the same Cartesian correction is computed for the flange pose of
//!    the programmed axes (`ASPos`, else `AIPos` minus the `AK` in force) and turned into
//!    `AK` = IK(corrected pose, nearest the programmed axes) − programmed axes.
//! 5. **Reply**: IPOC echoed unchanged, values in the layout of the RSI config's RECEIVE
//!    list.
//!
//! Link health: [`Streamer::poll`] ends the stream when the controller has sent nothing
//! usable for `link_timeout`. [`Streamer::request_stop`] (Ctrl-C, end of `--duration`) makes
//! the next reply a `Stop`. After a `Stop` (requested or for a limit) every further
//! datagram is answered with `Stop` too, holding the correction in force, until the
//! controller has been silent for 3 cycles — a `Stop` lost or late on the network is
//! repeated instead of leaving the controller to run into its Timeout. Only one datagram
//! moves the correction by one step, so a stream that receives nothing sends nothing new.
//!
//! Not done here: no extrapolation of the robot's motion, no filtering of `RIst` (the
//! controller's actual pose is used as reported), no re-arming after a stop (a new stream
//! is a new [`Streamer`]).

use super::correction::{
    self, Breach, Korr, Limits, ZERO, axis_breach, korr_breach, korr_for, step_norms, step_toward,
};
use super::latency::{Histogram, Summary};
use crate::error::Error;
use crate::frames::{Kuka, Transform};
use crate::robot::RobotModel;
use protocols::Cartesian;
use protocols::rsi::config::RsiConfig;
use protocols::rsi::reply::{SenLayout, SenReply};
use protocols::rsi::state::RobState;
use serde::Serialize;
use std::net::SocketAddr;
use std::time::{Duration, Instant};

/// Which correction the replies carry.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// Cartesian `RKorr` in the controller's active base (`AK` written as zero).
    Cartesian,
    /// Axis `AK` through the nominal model's IK (`RKorr` written as zero).
    Axis,
}

impl Mode {
    /// The mode an RSI config's RECEIVE list implies: Cartesian when it receives
    /// `RKorr.X..C`, else axis when it receives `AK.A1..A6`. Sending both would apply the
    /// correction twice, so one of them is always zero.
    pub fn of_config(config: &RsiConfig) -> Option<Mode> {
        if receives_all(config, "RKorr", &correction::KORR_NAMES) {
            Some(Mode::Cartesian)
        } else if receives_all(config, "AK", &protocols::AXIS_NAMES) {
            Some(Mode::Axis)
        } else {
            None
        }
    }
}

fn receives_all(config: &RsiConfig, elem: &str, attrs: &[&str]) -> bool {
    attrs.iter().all(|a| {
        config
            .receive
            .iter()
            .any(|e| e.split_tag() == (elem, Some(*a)))
    })
}

fn receives(config: &RsiConfig, tag: &str) -> bool {
    config.receive.iter().any(|e| e.split_tag() == (tag, None))
}

fn sends(config: &RsiConfig, tag: &str) -> bool {
    config.send.iter().any(|e| e.tag == tag)
}

/// The correction to stream: ΔT and the frame the controller reports poses in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Target {
    /// ΔT = B'_T_B in the robot base (reentry.json `correction`).
    pub delta: Transform,
    /// The controller's active `$BASE` in the robot base: `RIst`, `RSol` and `RKorr` are
    /// in this frame (identity when the program runs in `$NULLFRAME`; B_T_P when it runs
    /// under the nominal product base).
    pub base: Transform,
}

impl Target {
    /// ΔT with the program running in `base`.
    pub fn new(delta: Transform, base: Transform) -> Self {
        Self { delta, base }
    }

    /// ΔT expressed in the active base: inv(base)·ΔT·base.
    pub fn in_base(&self) -> Transform {
        self.base.inverse() * self.delta * self.base
    }
}

/// Settings of a stream: all the stream takes from the cell file (`reentry-station` builds
/// them from one, `Settings::try_from(&cell)`).
#[derive(Debug, Clone, PartialEq)]
pub struct Settings {
    /// Correction limits.
    pub limits: Limits,
    /// Correction mode; `None`: from the RSI config ([`Mode::of_config`]).
    pub mode: Option<Mode>,
    /// The controller's cycle in ms (IPOC advances by this much per datagram).
    pub cycle_ms: u32,
    /// The stream ends when nothing usable came for this long.
    pub link_timeout: Duration,
    /// Only this address is answered (port 0: any port of that IP); `None`: the first
    /// address that sends [`LOCK_ON_DATAGRAMS`] datagrams in a row with increasing IPOCs.
    pub controller: Option<SocketAddr>,
    /// The nominal robot model (axis mode).
    pub model: RobotModel,
}

/// `controller.rsi_controller`: `ip:port`, or `ip` alone (any port: returned with port 0).
pub fn controller_address(s: &str) -> Option<SocketAddr> {
    let s = s.trim();
    s.parse::<SocketAddr>().ok().or_else(|| {
        let ip = s.trim_start_matches('[').trim_end_matches(']');
        ip.parse::<std::net::IpAddr>()
            .ok()
            .map(|ip| SocketAddr::new(ip, 0))
    })
}

/// Why a stream ended.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EndReason {
    /// Asked to stop (Ctrl-C, end of the requested duration).
    Requested {
        /// Who asked.
        why: String,
    },
    /// The controller sent nothing usable for the link timeout.
    LinkLost {
        /// How long it was silent, ms.
        silent_ms: u64,
    },
    /// The correction at the current pose would pass a limit.
    Limit {
        /// The value and its limit.
        breach: Breach,
    },
    /// Axis mode: the corrected pose has no IK solution within the joint limits.
    Unreachable {
        /// The IK's reason.
        reason: String,
    },
    /// The controller kept sending for the link timeout, but every datagram was ignored.
    Ignored {
        /// How long nothing usable came, ms.
        silent_ms: u64,
        /// What the ignored datagrams were (IPOC jumps, stale IPOCs, malformed).
        what: String,
    },
}

impl std::fmt::Display for EndReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Requested { why } => write!(f, "stopped: {why}"),
            Self::LinkLost { silent_ms } => {
                write!(
                    f,
                    "link lost: no datagram from the controller for {silent_ms} ms"
                )
            }
            Self::Limit { breach } => write!(f, "correction limit: {breach}"),
            Self::Unreachable { reason } => write!(f, "corrected pose unreachable: {reason}"),
            Self::Ignored { silent_ms, what } => write!(
                f,
                "link lost: the controller kept sending for {silent_ms} ms but every datagram was ignored ({what})"
            ),
        }
    }
}

/// What the server does with a datagram after [`Streamer::handle`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    /// Nothing to send.
    Ignore,
    /// Send the buffer to the sender.
    Reply,
    /// Send the buffer: a `Stop` reply. The stream is ending: it answers every further
    /// datagram with `Stop` until the controller falls silent ([`Streamer::poll`]), so a
    /// lost or late `Stop` is repeated rather than left to the controller's Timeout.
    ReplyStop,
    /// End without sending.
    End,
}

#[derive(Debug, Clone, PartialEq)]
enum Phase {
    Waiting,
    Streaming,
    Stopping(EndReason),
    /// `Stop` sent at `since`; answering `Stop` until the controller falls silent.
    Draining {
        reason: EndReason,
        since: Instant,
    },
    Ended(EndReason),
}

/// After a `Stop`, the controller has stopped RSI once it has been silent this many
/// cycles.
const STOP_QUIET_CYCLES: u32 = 3;

/// Without a configured controller address, the stream locks on to the first address
/// that sends this many well-formed datagrams in a row with increasing IPOCs.
pub const LOCK_ON_DATAGRAMS: u32 = 3;

/// Counters and figures of a stream, reported on exit and in `--json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Report {
    /// Correction mode.
    pub mode: Mode,
    /// The controller answered (`ip:port`), once known.
    pub controller: Option<String>,
    /// Why the stream ended (`None` while it runs).
    pub end: Option<EndReason>,
    /// A `Stop` reply was sent.
    pub stop_sent: bool,
    /// After the `Stop`, the controller fell silent (it stopped RSI).
    pub stop_heeded: bool,
    /// Datagrams accepted from the controller.
    pub received: u64,
    /// Replies written.
    pub answered: u64,
    /// Datagrams from other addresses (ignored).
    pub foreign: u64,
    /// Datagrams that did not parse or lacked a needed value (ignored).
    pub malformed: u64,
    /// The last parse error.
    pub last_error: Option<String>,
    /// Datagrams whose IPOC was not above the last one (ignored).
    pub stale: u64,
    /// Datagrams whose IPOC jumped further ahead than the link could have been silent
    /// ([`Streamer::max_ipoc_jump`]; ignored, the last IPOC kept).
    pub ipoc_jumps: u64,
    /// The last IPOC jump, `IPOC n after m`.
    pub last_ipoc_jump: Option<String>,
    /// Datagrams ignored before the stream locked on to the controller (no
    /// `controller.rsi_controller`: [`LOCK_ON_DATAGRAMS`] in a row from one address).
    pub before_lock: u64,
    /// IPOC jumps of more than one cycle.
    pub ipoc_gaps: u64,
    /// Cycles missing in those jumps.
    pub missed_cycles: u64,
    /// Replies sent later than one cycle after their datagram arrived.
    pub late_replies: u64,
    /// Replies the socket refused to send.
    pub send_errors: u64,
    /// Replies the controller's `Delay` shows it did not apply (lost or late); the next
    /// step started from the correction it held.
    pub replies_missed: u64,
    /// First IPOC answered.
    pub first_ipoc: Option<u64>,
    /// Last IPOC answered.
    pub last_ipoc: Option<u64>,
    /// The controller's last `Delay` (its late-reply count).
    pub controller_delay: Option<u64>,
    /// Growth of the controller's `Delay` during the stream.
    pub controller_delay_increase: u64,
    /// Time from datagram received to reply sent.
    pub handling: Summary,
    /// The adapter's own share of `handling`: datagram received to reply written (parse,
    /// correction, limits, `<Sen>`), without the kernel's `send`.
    pub compute: Summary,
    /// The Cartesian correction in force (`RKorr`, or the flange correction in axis
    /// mode), `[X, Y, Z, A, B, C]`.
    pub correction: Korr,
    /// The axis correction in force (axis mode), degrees.
    pub axis_correction: [f64; 6],
    /// The correction the current ΔT asks for at the last pose.
    pub target: Korr,
    /// The correction in force equals the target (the ramp has converged).
    pub converged: bool,
    /// Largest translation step sent, from the correction in force, mm.
    pub max_step_mm: f64,
    /// Largest rotation step sent, from the correction in force, degrees.
    pub max_step_deg: f64,
    /// Largest |X|, |Y|, |Z| sent, mm.
    pub max_translation_mm: f64,
    /// Largest |A|, |B|, |C| sent, degrees.
    pub max_rotation_deg: f64,
    /// Largest |AK| sent, degrees.
    pub max_axis_deg: f64,
    /// The limits in force.
    pub limits: Limits,
}

/// The live correction of one RSI stream (see the module doc).
#[derive(Debug)]
pub struct Streamer {
    layout: SenLayout,
    mode: Mode,
    settings: Settings,
    has_stop: bool,
    in_base: Transform,
    delta: Transform,
    /// The correction the controller is believed to hold (the last reply it applied).
    held: Korr,
    held_ak: [f64; 6],
    /// The last reply sent, not yet known to be applied.
    pending: Option<(Korr, [f64; 6])>,
    desired: Korr,
    rob: RobState,
    reply: SenReply,
    peer: Option<SocketAddr>,
    /// No configured controller: the address trying to lock on, its last IPOC and how
    /// many datagrams in a row it sent.
    candidate: Option<(SocketAddr, u64, u32)>,
    /// Datagrams from the controller ignored since the last accepted one: IPOC jumps,
    /// stale, malformed.
    ignored: [u64; 3],
    /// When the controller's last datagram (accepted or not) arrived.
    seen_at: Option<Instant>,
    last_ipoc: Option<u64>,
    last_rx: Option<Instant>,
    phase: Phase,
    hist: Histogram,
    compute: Histogram,
    report: Report,
}

impl Streamer {
    /// A stream answering in the RECEIVE layout of `config`, ramping toward `target`.
    /// Refused: invalid limits, a zero cycle, a config with `ONLYSEND`, one that receives
    /// neither all of `RKorr.X..C` nor all of `AK.A1..A6` (or not the ones `mode` asks for),
    /// or one that sends no pose the mode can use.
    pub fn new(config: &RsiConfig, settings: Settings, target: Target) -> Result<Self, Error> {
        let mode = Self::checked_mode(config, &settings)?;
        let report = Self::initial_report(mode, &settings);
        Ok(Self {
            layout: SenLayout::from_config(config),
            mode,
            has_stop: receives(config, "Stop"),
            in_base: target.in_base(),
            delta: target.delta,
            peer: settings.controller.filter(|a| a.port() != 0),
            candidate: None,
            ignored: [0; 3],
            seen_at: None,
            settings,
            held: ZERO,
            held_ak: [0.0; 6],
            pending: None,
            desired: ZERO,
            rob: RobState::default(),
            reply: SenReply::default(),
            last_ipoc: None,
            last_rx: None,
            phase: Phase::Waiting,
            hist: Histogram::new(),
            compute: Histogram::new(),
            report,
        })
    }

    /// The correction mode (`settings.mode` or the config's), refusing invalid limits, a
    /// zero cycle, `ONLYSEND` and a config without what the mode needs.
    fn checked_mode(config: &RsiConfig, settings: &Settings) -> Result<Mode, Error> {
        if let Some(n) = settings.limits.invalid() {
            return Err(Error::Config(format!("rsi.{n} must be finite and > 0")));
        }
        if settings.cycle_ms == 0 {
            return Err(Error::Config("controller.rsi_cycle_ms must be > 0".into()));
        }
        if config.onlysend {
            return Err(Error::Config(
                "the RSI config has ONLYSEND=TRUE: the controller would ignore every reply".into(),
            ));
        }
        let mode = match settings.mode {
            Some(m) => m,
            None => Mode::of_config(config).ok_or_else(|| {
                Error::Config(
                    "the RSI config's RECEIVE list has neither RKorr.X..C nor AK.A1..A6".into(),
                )
            })?,
        };
        let (ok_rx, ok_tx, need) = match mode {
            Mode::Cartesian => (
                receives_all(config, "RKorr", &correction::KORR_NAMES),
                sends(config, "DEF_RIst") || sends(config, "DEF_RSol"),
                "RKorr.X..C in RECEIVE and DEF_RIst or DEF_RSol in SEND",
            ),
            Mode::Axis => (
                receives_all(config, "AK", &protocols::AXIS_NAMES),
                sends(config, "DEF_AIPos") || sends(config, "DEF_ASPos"),
                "AK.A1..A6 in RECEIVE and DEF_AIPos or DEF_ASPos in SEND",
            ),
        };
        if !(ok_rx && ok_tx) {
            return Err(Error::Config(format!(
                "{mode:?} correction needs {need} in the RSI config"
            )));
        }
        Ok(mode)
    }

    /// The report of a stream that has not started: nothing received, no correction.
    fn initial_report(mode: Mode, settings: &Settings) -> Report {
        Report {
            mode,
            controller: settings
                .controller
                .filter(|a| a.port() != 0)
                .map(|a| a.to_string()),
            end: None,
            stop_sent: false,
            stop_heeded: false,
            received: 0,
            answered: 0,
            foreign: 0,
            malformed: 0,
            last_error: None,
            stale: 0,
            ipoc_jumps: 0,
            last_ipoc_jump: None,
            before_lock: 0,
            ipoc_gaps: 0,
            missed_cycles: 0,
            late_replies: 0,
            send_errors: 0,
            replies_missed: 0,
            first_ipoc: None,
            last_ipoc: None,
            controller_delay: None,
            controller_delay_increase: 0,
            handling: Histogram::new().summary(),
            compute: Histogram::new().summary(),
            correction: ZERO,
            axis_correction: [0.0; 6],
            target: ZERO,
            converged: true,
            max_step_mm: 0.0,
            max_step_deg: 0.0,
            max_translation_mm: 0.0,
            max_rotation_deg: 0.0,
            max_axis_deg: 0.0,
            limits: settings.limits,
        }
    }

    /// The correction mode.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// A new ΔT: the correction sent moves toward it from where it stands, rate-limited.
    pub fn set_target(&mut self, target: Target) {
        self.in_base = target.in_base();
        self.delta = target.delta;
    }

    /// The Cartesian correction last sent.
    pub fn correction(&self) -> Korr {
        self.pending.map_or(self.held, |p| p.0)
    }

    /// The axis correction last sent (axis mode).
    pub fn axis_correction(&self) -> [f64; 6] {
        self.pending.map_or(self.held_ak, |p| p.1)
    }

    /// The Cartesian correction the controller is believed to hold: the last reply that
    /// its `Delay` count does not show as missed.
    pub fn held(&self) -> Korr {
        self.held
    }

    /// The stream has ended.
    pub fn is_ended(&self) -> bool {
        matches!(self.phase, Phase::Ended(_))
    }

    /// Why it ended.
    pub fn end_reason(&self) -> Option<&EndReason> {
        match &self.phase {
            Phase::Ended(r) => Some(r),
            _ => None,
        }
    }

    /// The stream has received its first datagram and not ended.
    pub fn is_streaming(&self) -> bool {
        matches!(
            self.phase,
            Phase::Streaming | Phase::Stopping(_) | Phase::Draining { .. }
        )
    }

    /// Asks the stream to end: the next reply carries `Stop` (a stream that has not
    /// started ends at once).
    pub fn request_stop(&mut self, why: &str) {
        let reason = EndReason::Requested {
            why: why.to_owned(),
        };
        match self.phase {
            Phase::Waiting => self.phase = Phase::Ended(reason),
            Phase::Streaming => {
                if self.has_stop {
                    self.phase = Phase::Stopping(reason);
                } else {
                    self.phase = Phase::Ended(reason);
                }
            }
            Phase::Stopping(_) | Phase::Draining { .. } | Phase::Ended(_) => {}
        }
    }

    /// Checks link health at `now`: ends the stream when the controller has sent nothing
    /// usable for the link timeout; after a `Stop`, once it has been silent for
    /// 3 cycles (it stopped RSI) or kept sending for the link timeout (it ignores `Stop`;
    /// reported). Returns true once the stream has ended.
    pub fn poll(&mut self, now: Instant) -> bool {
        let Some(last) = self.last_rx else {
            return self.is_ended();
        };
        let silent = now.saturating_duration_since(last);
        let quiet = Duration::from_millis(u64::from(self.settings.cycle_ms * STOP_QUIET_CYCLES));
        let timeout = self.settings.link_timeout;
        let silent_ms = u64::try_from(silent.as_millis()).unwrap_or(u64::MAX);
        let next = match &self.phase {
            Phase::Streaming
                if silent > timeout
                    && self.ignored.iter().any(|n| *n > 0)
                    && self
                        .seen_at
                        .is_some_and(|t| now.saturating_duration_since(t) <= timeout) =>
            {
                Some(EndReason::Ignored {
                    silent_ms,
                    what: self.ignored_text(),
                })
            }
            Phase::Streaming if silent > timeout => Some(EndReason::LinkLost { silent_ms }),
            Phase::Stopping(r) if silent > timeout => Some(r.clone()),
            Phase::Draining { reason, .. } if silent > quiet => {
                self.report.stop_heeded = true;
                Some(reason.clone())
            }
            Phase::Draining { reason, since }
                if now.saturating_duration_since(*since) > timeout.max(quiet) =>
            {
                Some(reason.clone())
            }
            _ => None,
        };
        if let Some(r) = next {
            self.phase = Phase::Ended(r);
        }
        self.is_ended()
    }

    /// What was ignored since the last accepted datagram, e.g. `3 IPOC jumps (last: IPOC
    /// 9000 after 1004), 2 stale`.
    fn ignored_text(&self) -> String {
        let [jumps, stale, malformed] = self.ignored;
        let mut parts = Vec::new();
        if jumps > 0 {
            let last = self.report.last_ipoc_jump.as_deref().unwrap_or("");
            parts.push(format!("{jumps} IPOC jumps (last: {last})"));
        }
        if stale > 0 {
            parts.push(format!("{stale} stale IPOCs (not above the last one)"));
        }
        if malformed > 0 {
            let last = self.report.last_error.as_deref().unwrap_or("");
            parts.push(format!("{malformed} malformed (last: {last})"));
        }
        parts.join(", ")
    }

    /// Records that the reply to a datagram received at `received`, written by
    /// [`Streamer::handle`] at `written`, left at `sent`.
    pub fn on_sent(&mut self, received: Instant, written: Instant, sent: Instant) {
        self.compute
            .record(written.saturating_duration_since(received));
        let d = sent.saturating_duration_since(received);
        self.hist.record(d);
        if d > Duration::from_millis(u64::from(self.settings.cycle_ms)) {
            self.report.late_replies += 1;
        }
    }

    /// Records that the socket refused to send a reply.
    pub fn on_send_error(&mut self) {
        self.report.send_errors += 1;
    }

    /// Handles one datagram from `from` that arrived at `now`; on [`Action::Reply`] or
    /// [`Action::ReplyStop`] the reply has been appended to `out`.
    pub fn handle(
        &mut self,
        from: SocketAddr,
        bytes: &[u8],
        now: Instant,
        out: &mut Vec<u8>,
    ) -> Action {
        if self.is_ended() {
            return Action::Ignore;
        }
        if !self.may_be_controller(from) {
            self.report.foreign += 1;
            return Action::Ignore;
        }
        if self.peer.is_some() {
            self.seen_at = Some(now);
        }
        if let Err(e) = self.rob.decode_into(bytes) {
            return self.malformed(e.to_string());
        }
        let ipoc = self.rob.ipoc;
        if let Some(last) = self.last_ipoc {
            if ipoc <= last {
                self.report.stale += 1;
                self.ignored[1] += 1;
                return Action::Ignore;
            }
            if ipoc - last > self.max_ipoc_jump() {
                self.report.ipoc_jumps += 1;
                self.report.last_ipoc_jump = Some(format!("IPOC {ipoc} after {last}"));
                self.ignored[0] += 1;
                return Action::Ignore;
            }
        }
        if let Some(why) = self.lacks_pose() {
            return self.malformed(why.to_owned());
        }
        if self.peer.is_none() && !self.lock_on(from, ipoc) {
            self.report.before_lock += 1;
            return Action::Ignore;
        }
        self.accept(ipoc, now);
        match &self.phase {
            Phase::Stopping(reason) => {
                let reason = reason.clone();
                return self.end_with(reason, now, out);
            }
            Phase::Draining { reason, .. } => {
                let msg = format!("reentry: {reason}");
                let (k, ak) = (self.held, self.held_ak);
                return match self.write_reply(ipoc, k, ak, Some(msg), out) {
                    true => Action::ReplyStop,
                    false => Action::Ignore,
                };
            }
            _ => {}
        }
        // The programmed pose (or axes) this datagram reports, with the correction in
        // force as settled by `accept`.
        let programmed = match self.programmed() {
            Ok(p) => p,
            Err(why) => return self.malformed(why.to_owned()),
        };
        let step = match programmed {
            Programmed::Pose(x) => self.step_cartesian(&x),
            Programmed::Axes(q) => self.step_axis(&q),
        };
        match step {
            Ok(())
                if self.write_reply(ipoc, self.correction(), self.axis_correction(), None, out) =>
            {
                Action::Reply
            }
            Ok(()) => Action::Ignore,
            Err(reason) => self.end_with(reason, now, out),
        }
    }

    fn malformed(&mut self, why: String) -> Action {
        self.report.malformed += 1;
        self.report.last_error = Some(why);
        if self.peer.is_some() {
            self.ignored[2] += 1;
        }
        Action::Ignore
    }

    /// The largest IPOC advance accepted from one datagram to the next, ms: twice the
    /// link timeout (the longest the stream survives without a datagram) plus 10 cycles.
    /// Further ahead is an IPOC jump.
    pub fn max_ipoc_jump(&self) -> u64 {
        let timeout = u64::try_from(self.settings.link_timeout.as_millis()).unwrap_or(u64::MAX);
        timeout
            .saturating_mul(2)
            .saturating_add(10 * u64::from(self.settings.cycle_ms))
    }

    /// Whether `from` may be (or become) the controller: the locked-on address once there
    /// is one, else the configured address (any port when it gives none), else anyone.
    fn may_be_controller(&self, from: SocketAddr) -> bool {
        match (self.peer, self.settings.controller) {
            (Some(p), _) => p == from,
            (None, Some(c)) => c.ip() == from.ip() && (c.port() == 0 || c.port() == from.port()),
            (None, None) => true,
        }
    }

    /// Counts `from`'s well-formed datagram toward locking on; true once it is the
    /// controller: at once when the cell names it, else after [`LOCK_ON_DATAGRAMS`] in a
    /// row from it with increasing IPOCs (a datagram from another address starts over).
    fn lock_on(&mut self, from: SocketAddr, ipoc: u64) -> bool {
        let n = match (self.settings.controller, self.candidate) {
            (Some(_), _) => LOCK_ON_DATAGRAMS,
            (None, Some((a, last, n))) if a == from && ipoc > last => n + 1,
            (None, _) => 1,
        };
        if n < LOCK_ON_DATAGRAMS {
            self.candidate = Some((from, ipoc, n));
            return false;
        }
        self.candidate = None;
        self.peer = Some(from);
        self.report.controller = Some(from.to_string());
        match self.settings.controller {
            Some(c) => tracing::info!(%from, configured = %c, "RSI: controller found"),
            None => tracing::info!(
                %from,
                datagrams = n,
                ignored_before = self.report.before_lock,
                "RSI: locked on to the controller after {n} datagrams in a row with increasing IPOC \
                 (no controller.rsi_controller in the cell)"
            ),
        }
        true
    }

    /// Why the datagram cannot give the programmed pose this mode needs.
    fn lacks_pose(&self) -> Option<&'static str> {
        let r = &self.rob;
        match self.mode {
            Mode::Cartesian => (r.rsol.is_none() && r.rist.is_none())
                .then_some("datagram has neither RSol nor RIst"),
            Mode::Axis => (r.aspos.is_none() && r.aipos.is_none())
                .then_some("datagram has neither ASPos nor AIPos"),
        }
    }

    fn programmed(&self) -> Result<Programmed, &'static str> {
        let r = &self.rob;
        match self.mode {
            Mode::Cartesian => match (r.rsol, r.rist) {
                (Some(s), _) => Ok(Programmed::Pose(pose(&s))),
                (None, Some(i)) => Ok(Programmed::Pose(correction::unapply(&self.held, &pose(&i)))),
                (None, None) => Err("datagram has neither RSol nor RIst"),
            },
            Mode::Axis => match (r.aspos, r.aipos) {
                (Some(s), _) => Ok(Programmed::Axes(s)),
                (None, Some(i)) => Ok(Programmed::Axes(std::array::from_fn(|k| {
                    i[k] - self.held_ak[k]
                }))),
                (None, None) => Err("datagram has neither ASPos nor AIPos"),
            },
        }
    }

    /// Takes a fresh datagram: IPOC and `Delay` bookkeeping, and the fate of the last
    /// reply. The controller's `Delay` grows by one per cycle it got no reply in time:
    /// one per datagram lost on its way here (the IPOC gap), plus one if our last reply
    /// was lost or late. Such a reply was not applied, so the correction in force is
    /// still the one before it, and the next step starts from there.
    fn accept(&mut self, ipoc: u64, now: Instant) {
        let cycle = u64::from(self.settings.cycle_ms);
        let mut missed = 0;
        if let Some(last) = self.last_ipoc {
            let d = ipoc - last;
            if d > cycle {
                missed = d.div_ceil(cycle) - 1;
                self.report.ipoc_gaps += 1;
                self.report.missed_cycles += missed;
            }
        }
        let reply_missed = match (self.report.controller_delay, self.rob.delay) {
            (Some(prev), Some(d)) => d.saturating_sub(prev) > missed,
            _ => false,
        };
        if let Some((k, ak)) = self.pending.take() {
            if reply_missed {
                self.report.replies_missed += 1;
            } else {
                self.held = k;
                self.held_ak = ak;
            }
        }
        self.report.first_ipoc.get_or_insert(ipoc);
        self.last_ipoc = Some(ipoc);
        self.report.last_ipoc = Some(ipoc);
        self.last_rx = Some(now);
        self.ignored = [0; 3];
        self.report.received += 1;
        if let Some(d) = self.rob.delay {
            if let Some(prev) = self.report.controller_delay {
                self.report.controller_delay_increase += d.saturating_sub(prev);
            }
            self.report.controller_delay = Some(d);
        }
        if self.phase == Phase::Waiting {
            self.phase = Phase::Streaming;
        }
    }

    fn limits(&self) -> &Limits {
        &self.settings.limits
    }

    fn step_cartesian(&mut self, x: &Transform) -> Result<(), EndReason> {
        let desired = korr_for(&self.in_base, x);
        self.desired = desired;
        if let Some(breach) = korr_breach(&desired, self.limits()) {
            return Err(EndReason::Limit { breach });
        }
        let l = *self.limits();
        let next = step_toward(&self.held, &desired, l.max_step_mm, l.max_step_deg);
        if let Some(breach) = korr_breach(&next, &l) {
            return Err(EndReason::Limit { breach });
        }
        self.commit(next, [0.0; 6]);
        Ok(())
    }

    fn ak_for(&self, k: &Korr, flange: &Transform, q: &[f64; 6]) -> Result<[f64; 6], EndReason> {
        let target = correction::apply(k, flange);
        let sol =
            self.settings
                .model
                .ik_nearest(&target, q)
                .map_err(|e| EndReason::Unreachable {
                    reason: e.to_string(),
                })?;
        let ak: [f64; 6] = std::array::from_fn(|i| sol.joints[i] - q[i]);
        if let Some(breach) = axis_breach(&ak, self.limits()) {
            return Err(EndReason::Limit { breach });
        }
        Ok(ak)
    }

    fn step_axis(&mut self, q: &[f64; 6]) -> Result<(), EndReason> {
        let flange = self.settings.model.fk(q);
        let desired = korr_for(&self.delta, &flange);
        self.desired = desired;
        if let Some(breach) = korr_breach(&desired, self.limits()) {
            return Err(EndReason::Limit { breach });
        }
        self.ak_for(&desired, &flange, q)?;
        let l = *self.limits();
        let next = step_toward(&self.held, &desired, l.max_step_mm, l.max_step_deg);
        if let Some(breach) = korr_breach(&next, &l) {
            return Err(EndReason::Limit { breach });
        }
        let ak = self.ak_for(&next, &flange, q)?;
        self.commit(next, ak);
        Ok(())
    }

    fn commit(&mut self, next: Korr, ak: [f64; 6]) {
        let (t, r) = step_norms(&self.held, &next);
        let rep = &mut self.report;
        rep.max_step_mm = rep.max_step_mm.max(t);
        rep.max_step_deg = rep.max_step_deg.max(r);
        for (i, v) in next.iter().enumerate() {
            if i < 3 {
                rep.max_translation_mm = rep.max_translation_mm.max(v.abs());
            } else {
                rep.max_rotation_deg = rep.max_rotation_deg.max(v.abs());
            }
        }
        for v in &ak {
            rep.max_axis_deg = rep.max_axis_deg.max(v.abs());
        }
        self.pending = Some((next, ak));
    }

    fn end_with(&mut self, reason: EndReason, now: Instant, out: &mut Vec<u8>) -> Action {
        if self.has_stop {
            let ipoc = self.rob.ipoc;
            let msg = format!("reentry: {reason}");
            // Hold what the controller has: no step on the stop cycle.
            let (k, ak) = (self.held, self.held_ak);
            self.pending = None;
            if self.write_reply(ipoc, k, ak, Some(msg), out) {
                self.report.stop_sent = true;
                self.phase = Phase::Draining { reason, since: now };
                return Action::ReplyStop;
            }
        }
        self.phase = Phase::Ended(reason);
        Action::End
    }

    /// Appends the reply; false when it could not be encoded (nothing appended).
    fn write_reply(
        &mut self,
        ipoc: u64,
        k: Korr,
        ak: [f64; 6],
        stop: Option<String>,
        out: &mut Vec<u8>,
    ) -> bool {
        let r = &mut self.reply;
        r.ipoc = ipoc;
        match self.mode {
            Mode::Cartesian => {
                r.rkorr = Some(Cartesian::from_array(k));
                r.ak = None;
            }
            Mode::Axis => {
                r.rkorr = None;
                r.ak = Some(ak);
            }
        }
        r.stop = Some(stop.is_some());
        r.estr = stop;
        // Every value is finite (checked against the limits), so encoding cannot fail; if
        // it ever did, nothing is sent and the controller counts a late reply.
        let ok = self.layout.encode(&self.reply, out).is_ok();
        if ok {
            self.report.answered += 1;
        }
        ok
    }

    /// The report as it stands.
    pub fn report(&self) -> Report {
        let mut r = self.report.clone();
        r.end = self.end_reason().cloned();
        r.handling = self.hist.summary();
        r.compute = self.compute.summary();
        r.correction = self.correction();
        r.axis_correction = self.axis_correction();
        r.target = self.desired;
        r.converged = r.correction == self.desired;
        r
    }
}

enum Programmed {
    Pose(Transform),
    Axes([f64; 6]),
}

fn pose(c: &Cartesian) -> Transform {
    Kuka::new(c.x, c.y, c.z, c.a, c.b, c.c).to_transform()
}

#[cfg(test)]
mod tests;
