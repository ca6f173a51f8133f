//! Everything KRL (KUKA Robot Language): the files reentry generates, and a loader and
//! interpreter, so that the simulated controller can run the
//! very programs the adapter generates (drilling programs, the EKI server, the RSI
//! program) and tests can state where they drill.
//!
//! How a host runs a program:
//! ```no_run
//! use krl::{Interpreter, Program, Source};
//! # fn demo(host: &mut dyn krl::Host) -> krl::Result<()> {
//! let prog = Program::load(&[
//!     Source::new("drill.src", std::fs::read_to_string("drill.src").unwrap_or_default()),
//!     Source::new("drill.dat", std::fs::read_to_string("drill.dat").unwrap_or_default()),
//! ])?; // syntax and semantic errors: `drill.src:12: ...`
//! let mut run = Interpreter::new(&prog);
//! run.set_frame(host, "TOOL_DATA[1]", &reentry_kinematics::frames::Kuka::new(0.0, 0.0, 200.0, 0.0, 0.0, 0.0))?;
//! run.run(host, "DRILL")?; // motions, $OUT writes, $IN reads, EKI/RSI calls go to `host`
//! let x = run.eval(host, "$POS_ACT.X")?;
//! # let _ = x; Ok(()) }
//! ```
//!
//! - [`lexer`], [`parser`], [`ast`]: text to syntax tree, `file:line` syntax errors.
//! - [`check`]: [`Program::load`] resolves names, checks types and 24-character names.
//! - [`Interpreter`] runs it against a [`Host`] ([`host`]): the trait the mock controller
//!   implements (motions, axes, flange pose, `$IN`/`$OUT`, clock, EKI/RSI functions).
//! - [`sim::NominalHost`]: a ready host with instant motion on the nominal KR 500 R2830
//!   model (reentry_kinematics::robot), recording every motion, with EKI channels and RSI state.
//! - [`render`]: the files `reentry krl` and `controller-files` write (drilling programs,
//!   the EKI server and RSI program, their XML), from the askama templates in `templates/`.
//! - [`eki::EkiChannel`], [`rsi::RsiState`]: the controller side of EthernetKRL and RSI as
//!   sans-IO state (the `EKI_*`/`RSI_*` functions); a host binds them to its sockets.
//!
//! Not supported (refused with a message, never silently skipped): `ANIN`/`ANOUT`,
//! `CIRC_REL`, `IMPORT`, `$IPO_MODE = #TCP`, the channel functions (`COPEN`, `CREAD`). A system
//! name (`$...`) the interpreter does not model loads with a warning
//! ([`Program::warnings`]; an error with [`LoadOptions::strict`]) and stops the run if its
//! statement executes. Which semantics are simplified is listed in [`interp`]; what real
//! controller programs need, and what is still missing, in `docs/krl.md`.
#![forbid(unsafe_code)]

pub mod ast;
pub mod check;
pub mod eki;
pub mod error;
pub mod host;
pub mod interp;
mod ir;
pub mod lexer;
pub mod parser;
pub mod render;
pub mod rsi;
pub mod sim;
pub mod types;
pub mod value;

pub use check::{LoadOptions, Program, Signature, Source, kuka_externals};
pub use error::{Error, ErrorKind, Location, Result};
pub use host::{Axes, FlangePose, Host, HostError, Motion, MotionSettings, Target};
pub use interp::{Interpreter, KrlMessage, RunOptions};
pub use value::Value;
