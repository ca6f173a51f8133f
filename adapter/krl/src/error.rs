//! Errors of loading, checking and running KRL, each naming the file and line like a
//! controller's message (`drill.src:12: ...`).
//!
//! This module only defines the error type; it formats nothing else.

use std::fmt;
use std::sync::Arc;

/// Where in the KRL sources something is: file name (as given to the loader) and 1-based line.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Location {
    /// File name as given to the loader (e.g. `drill.src`).
    pub file: Arc<str>,
    /// 1-based line number.
    pub line: u32,
}

impl fmt::Display for Location {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}", self.file, self.line)
    }
}

/// What kind of problem an [`Error`] reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ErrorKind {
    /// The text is not KRL (lexer or parser).
    Syntax,
    /// The program is KRL but is refused before it runs: undeclared name, type mismatch,
    /// name over 24 characters, duplicate declaration, write to a write-protected variable.
    Check,
    /// The program failed while running: index out of range, invalid (unset) value,
    /// division by zero, an impossible motion, a WAIT that never ends.
    Runtime,
    /// The host (the simulated controller) refused or stopped the program.
    Host,
    /// A source file could not be read.
    Io,
}

/// An error with its location in the KRL sources.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{location}: {}{message}", kind_prefix(*.kind))]
pub struct Error {
    /// The kind of problem.
    pub kind: ErrorKind,
    /// File and line.
    pub location: Location,
    /// What went wrong, in words.
    pub message: String,
}

fn kind_prefix(k: ErrorKind) -> &'static str {
    match k {
        ErrorKind::Syntax => "syntax error: ",
        ErrorKind::Check => "",
        ErrorKind::Runtime => "",
        ErrorKind::Host => "",
        ErrorKind::Io => "",
    }
}

impl Error {
    /// An error of `kind` at `file:line`.
    pub fn new(kind: ErrorKind, file: &Arc<str>, line: u32, message: impl Into<String>) -> Self {
        Self {
            kind,
            location: Location {
                file: file.clone(),
                line,
            },
            message: message.into(),
        }
    }
}

/// Result with this crate's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
