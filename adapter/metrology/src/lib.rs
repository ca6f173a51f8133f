//! reentry's metrology: the mathematics that turns tracker and scanner measurements into
//! frames, and the point files it reads.
//!
//! - [`geometry`]: rigid fit, circle fit, base and product frames, uncertainty, the
//!   independent Horn check, the χ²/F quantiles they need.
//! - [`points`]: points and holes CSV files (name-matched, file:line:field errors).
//! - [`text`]: reading an input text file (size cap, NUL/UTF-8 checks, BOM dropped).
//! - [`error`]: the typed error by cause ([`Error`], [`Location`]) that `reentry-station`
//!   re-exports as its own.
//!
//! What it does not do: no I/O beyond reading a point file (no writes, sockets or clock),
//! no robot model (that is `reentry-kinematics`), no workflow or controller link (that
//! is `reentry-station`).
#![forbid(unsafe_code)]

pub mod error;
pub mod geometry;
pub mod points;
pub mod text;

pub use error::{Error, Location, Result};

// The moved modules name `crate::frames` and `crate::robot`.
use reentry_kinematics::frames;
