//! Error types shared across the core, split by cause: bad input (a file or a field),
//! bad configuration, a misbehaving peer, and I/O. Modules with richer failure modes
//! (geometry refusals, the EKI link) have their own enums that convert into [`Error`].
//! Defined here, the lowest crate that reads files; `reentry-station` re-exports it as its
//! own (`reentry_metrology::Error`).

use std::fmt;
use std::path::PathBuf;

/// Where in an input a problem sits: a file (or other source name), an optional line, an
/// optional field.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Location {
    /// File path or source name (e.g. `tracker`).
    pub source: String,
    /// 1-based line number, when known.
    pub line: Option<usize>,
    /// Field or column name, when known.
    pub field: Option<String>,
}

impl Location {
    /// A location naming only a file.
    pub fn file(path: impl Into<PathBuf>) -> Self {
        Self {
            source: path.into().display().to_string(),
            line: None,
            field: None,
        }
    }

    /// The same location at a line.
    pub fn at_line(mut self, line: usize) -> Self {
        self.line = Some(line);
        self
    }

    /// The same location at a field.
    pub fn at_field(mut self, field: impl Into<String>) -> Self {
        self.field = Some(field.into());
        self
    }
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.source)?;
        if let Some(l) = self.line {
            write!(f, ":{l}")?;
        }
        if let Some(fl) = &self.field {
            write!(f, ": field `{fl}`")?;
        }
        Ok(())
    }
}

/// The core's error, by cause.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Data from a file or a device was refused.
    #[error("{location}: {reason}")]
    Input {
        /// Where.
        location: Location,
        /// Why, in one line.
        reason: String,
    },
    /// The cell file or the command line asks for something impossible.
    #[error("config: {0}")]
    Config(String),
    /// The controller or a measurement device broke the protocol or refused.
    #[error("peer {peer}: {reason}")]
    Peer {
        /// Which peer (e.g. `EKI 127.0.0.1:54600`).
        peer: String,
        /// What it did.
        reason: String,
    },
    /// An operating-system I/O error, with what was being done.
    #[error("{context}: {source}")]
    Io {
        /// What was being done (e.g. `writing out/station.json`).
        context: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

impl Error {
    /// An input error at a location.
    pub fn input(location: Location, reason: impl Into<String>) -> Self {
        Self::Input {
            location,
            reason: reason.into(),
        }
    }

    /// An I/O error with context.
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        Self::Io {
            context: context.into(),
            source,
        }
    }
}

/// Result with the core's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
