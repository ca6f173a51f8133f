//! The station: everything reentry knows about one cell and does at it, apart from the
//! command line, the KRL text and the live stream.
//!
//! - [`advisor`]: predicted error of a compensation, reference-hole advisor, coverage.
//! - [`cell`]: the cell file.
//! - [`eki`]: the EKI link to the controller (tokio, reconnect with `LAST`, heartbeat).
//! - [`fsutil`]: atomic file output.
//! - [`measure`]: tracker and scanner sources (JSON lines over TCP, CSV).
//! - [`plot`]: SVG plots of errors per pose.
//! - [`station`]: station.json and reentry.json.
//! - [`workflow`]: calibrate, validate, compensate, with the measurement journal.
//!
//! What it does not do: the robot model and frames are `reentry-kinematics`; fits, point
//! files and errors are `reentry-metrology`; KRL programs and controller files are
//! `reentry-krl`; the RSI stream is `reentry-stream`; wire formats are `protocols`. It never
//! depends on the simulated cell (`fixtures`) and never uses `anyhow`; it moves the
//! protocols' bytes over tokio sockets.
#![forbid(unsafe_code)]

pub mod advisor;
pub mod cell;
pub mod eki;
pub mod fsutil;
pub mod measure;
pub mod plot;
pub mod station;
pub mod workflow;
