//! Live correction over RSI (`reentry stream`): the adapter answers the controller's
//! `<Rob>` datagram every interpolation cycle with a `<Sen>` reply that bends the running
//! nominal program from the calibrated base onto the current one (ΔT = B'_T_B from
//! reentry.json).
//!
//! - [`correction`]: the arithmetic — `RKorr` for ΔT at a pose (docs/design.md "Correction
//!   semantics"), apply/unapply, the per-cycle rate limiter, the limit checks. Pure.
//! - [`session`]: [`Streamer`], one stream sans-IO (time is an argument): peer filter,
//!   IPOC and `Delay` bookkeeping, ramp, limits → `Stop`/`EStr`, link timeout, [`Report`].
//! - [`server`]: the UDP loops around a [`Streamer`] — a dedicated thread, blocking or
//!   busy-polling, optionally pinned to a CPU (used by the CLI), and a tokio task — and
//!   the [`Control`] handle.
//! - [`latency`]: an allocation-free histogram of the handling and compute times.
//!
//! Safety rules enforced here (each one tested): the correction starts at zero and every
//! cycle moves by at most `max_step_mm` / `max_step_deg`; a new ΔT is ramped from the
//! correction in force; a correction whose target passes `max_translation_mm`,
//! `max_rotation_deg` or `max_axis_deg` is never sent — the stream ends with `Stop` and
//! `EStr` instead; no fresh datagram, no new correction. What the controller does with a
//! correction (its own POSCORR limits, soft limit switches) is not modelled here.
//!
//! What this crate does not do: it does not read the cell file or reentry.json (the caller
//! passes [`Settings`] and a [`Target`]; `reentry-station` builds both), it parses and writes
//! no datagram itself (the wire formats are `protocols`'), and it runs no real-time
//! scheduling class.
#![forbid(unsafe_code)]

pub mod correction;
pub mod error;
pub mod latency;
pub mod server;
pub mod session;

pub use correction::{Korr, Limits};
pub use error::{Error, Result};
pub use server::{Control, Wait, bind, pin_to_cpu, run_blocking, run_thread, run_tokio};
pub use session::{Action, EndReason, Mode, Report, Settings, Streamer, Target};

// The moved modules name `crate::frames` and `crate::robot`.
use reentry_kinematics::{frames, robot};
