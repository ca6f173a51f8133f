//! The stream's error: settings it refuses and operating-system I/O on its socket. Its
//! messages read as `reentry_metrology::Error`'s `Config` and `Io` do.

/// Why a stream could not be set up or served.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The settings or the RSI configuration ask for something impossible.
    #[error("config: {0}")]
    Config(String),
    /// An operating-system I/O error, with what was being done.
    #[error("{context}: {source}")]
    Io {
        /// What was being done (e.g. `binding UDP 0.0.0.0:49152`).
        context: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
}

impl Error {
    /// An I/O error with context.
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        Self::Io {
            context: context.into(),
            source,
        }
    }
}

/// Result with the stream's [`Error`].
pub type Result<T, E = Error> = std::result::Result<T, E>;
