//! Station history: every calibration, re-entry, validation and generated program of a
//! cell recorded in a real database, and the alarms read from it (docking outlier, drift,
//! calibration due, programs from a superseded correction).
//!
//! One [`Registry`] trait, two backends from kept crates with the same schema and the same
//! versioned migrations ([`schema`]): SQLite (`rusqlite`, bundled: the embedded default,
//! nothing to install) and PostgreSQL (the sync `postgres` client: a fleet shares one
//! server). [`DbUrl`] picks one: `sqlite://PATH` or `postgres://…` (a local socket with
//! `?host=/socket/dir`).
//!
//! Every [`Registry::insert`] is one transaction: a record and its digests and residuals
//! are all stored, or none of them (a kill -9 mid-write leaves the database as before).
//! [`capture`] builds records from the workflow's files; [`alarms`] reads them (sans-IO);
//! [`report`] renders the tables and the SVG.
#![forbid(unsafe_code)]

pub mod alarms;
pub mod capture;
mod pg;
pub mod report;
mod rows;
pub mod schema;
mod sqlite;

use serde::{Deserialize, Serialize};
use std::path::PathBuf;

pub use alarms::{Alarm, AlarmKind, AlarmOptions, alarms};

/// What can go wrong with the history.
#[derive(Debug, thiserror::Error)]
pub enum HistoryError {
    /// The `--db` URL or `REENTRY_DB` is not one this tool reads.
    #[error("history database URL {url:?}: {reason}")]
    Url {
        /// The URL as given (password removed).
        url: String,
        /// Why it is refused.
        reason: String,
    },
    /// SQLite failed (cannot open, locked past the timeout, corrupt…).
    #[error("history database {db}: {source}")]
    Sqlite {
        /// Which database.
        db: String,
        /// The driver's error.
        #[source]
        source: rusqlite::Error,
    },
    /// The disk (or the database's `max_page_count`) is full: nothing of the record was
    /// stored.
    #[error(
        "history database {db}: the disk or the database is full (nothing of this write was stored)"
    )]
    Full {
        /// Which database.
        db: String,
    },
    /// PostgreSQL failed (unreachable, refused, a statement failed…).
    #[error("history database {db}: {source}")]
    Postgres {
        /// Which database.
        db: String,
        /// The driver's error (its source names the cause).
        #[source]
        source: postgres::Error,
    },
    /// The database was migrated by a newer reentry.
    #[error(
        "history database {db}: schema version {found} is newer than this reentry's ({known}); upgrade reentry"
    )]
    NewerSchema {
        /// Which database.
        db: String,
        /// Version found.
        found: i64,
        /// Newest version this build knows.
        known: i64,
    },
    /// A stored row does not read back.
    #[error("history database {db}: record {id}: {reason}")]
    Corrupt {
        /// Which database.
        db: String,
        /// The record's id.
        id: i64,
        /// What is wrong.
        reason: String,
    },
    /// A file to hash could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A workflow file (station.json, reentry.json…) could not be read.
    #[error(transparent)]
    Core(#[from] reentry_metrology::Error),
    /// A record is not one the database may hold (a non-finite figure, bad time…).
    #[error("history record: {0}")]
    Invalid(String),
}

/// Result of this crate.
pub type Result<T> = std::result::Result<T, HistoryError>;

/// What a record records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// `calibrate`: station.json.
    Calibration,
    /// `compensate`: reentry.json after a re-entry.
    Compensation,
    /// `validate`: tracker validation, with or without a correction.
    Validation,
    /// `krl`: drilling programs.
    Krl,
    /// `controller-files`: the controller's config and server programs.
    ControllerFiles,
    /// `stream`: a live RSI correction session.
    Stream,
}

impl Kind {
    /// Every kind.
    pub const ALL: [Kind; 6] = [
        Kind::Calibration,
        Kind::Compensation,
        Kind::Validation,
        Kind::Krl,
        Kind::ControllerFiles,
        Kind::Stream,
    ];

    /// The name stored in the database and printed in `--json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Kind::Calibration => "calibration",
            Kind::Compensation => "compensation",
            Kind::Validation => "validation",
            Kind::Krl => "krl",
            Kind::ControllerFiles => "controller_files",
            Kind::Stream => "stream",
        }
    }

    /// The kind of a stored name.
    pub fn parse(s: &str) -> Option<Kind> {
        Kind::ALL.into_iter().find(|k| k.as_str() == s)
    }
}

/// One file and its SHA-256, as in provenance.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Digest {
    /// Role (`cell`, `station`, `reentry`, `program`…).
    pub role: String,
    /// Path as given.
    pub path: String,
    /// Lower-case hex SHA-256.
    pub sha256: String,
}

/// Residual of one reference hole (or feature) of a fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HoleResidual {
    /// Hole name.
    pub name: String,
    /// Residual, mm.
    pub residual_mm: f64,
    /// Flagged as an outlier.
    pub outlier: bool,
    /// Removed by the robust fit.
    pub removed: bool,
}

/// The figures of a record (absent where the kind has none).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Figures {
    /// Identity of the correction ΔT involved (compensation: the one written; validation,
    /// krl, stream: the one used). SHA-256 of reentry.json's ΔT, cell and creation time.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub correction_key: Option<String>,
    /// ΔT as KUKA X Y Z (mm) A B C (degrees).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub correction: Option<[f64; 6]>,
    /// |ΔT translation|, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub translation_mm: Option<f64>,
    /// ΔT rotation angle, degrees.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rotation_deg: Option<f64>,
    /// Covariance (6×6: rotation rad, then translation mm) of ΔT, or of B_T_P for a
    /// calibration.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub covariance: Option<[[f64; 6]; 6]>,
    /// Holes the robust fit removed.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub removed: Vec<String>,
    /// Largest predicted 95 % error over the work holes, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub predicted_error_95_mm: Option<f64>,
    /// Validation error mean, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation_mean_mm: Option<f64>,
    /// Validation error max, mm.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub validation_max_mm: Option<f64>,
    /// Validation: which frames (`station`, `compensated`, `uncompensated`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub frames: Option<String>,
    /// What else the stage reports (krl mode and holes, stream counters…).
    #[serde(default, skip_serializing_if = "serde_json::Value::is_null")]
    pub detail: serde_json::Value,
}

/// One recorded stage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Record {
    /// Database id (0 before it is stored).
    pub id: i64,
    /// What it records.
    pub kind: Kind,
    /// Station name (the cell file's `name`).
    pub station: String,
    /// The cell file (its file name).
    pub cell: String,
    /// SHA-256 of the cell file.
    pub cell_sha256: String,
    /// UTC time, RFC 3339 (`YYYY-MM-DDTHH:MM:SSZ`).
    pub time_utc: String,
    /// Host that ran the stage.
    pub host: String,
    /// reentry version.
    pub tool_version: String,
    /// Input files.
    pub inputs: Vec<Digest>,
    /// Output files.
    pub outputs: Vec<Digest>,
    /// Residuals per reference hole (or product feature).
    pub residuals: Vec<HoleResidual>,
    /// Its figures.
    pub figures: Figures,
}

impl Record {
    /// Unix seconds of `time_utc`.
    pub fn unix_s(&self) -> Result<i64> {
        reentry_station::station::parse_rfc3339(&self.time_utc)
            .and_then(|s| i64::try_from(s).ok())
            .ok_or_else(|| {
                HistoryError::Invalid(format!("time_utc {:?} is not RFC 3339 UTC", self.time_utc))
            })
    }

    /// Refuse what the database must not hold: a bad time, non-finite figures.
    pub fn check(&self) -> Result<()> {
        self.unix_s()?;
        let f = &self.figures;
        let scalars = [
            f.translation_mm,
            f.rotation_deg,
            f.predicted_error_95_mm,
            f.validation_mean_mm,
            f.validation_max_mm,
        ];
        let all = scalars
            .into_iter()
            .flatten()
            .chain(f.correction.into_iter().flatten())
            .chain(f.covariance.into_iter().flatten().flatten())
            .chain(self.residuals.iter().map(|r| r.residual_mm));
        for v in all {
            if !v.is_finite() {
                return Err(HistoryError::Invalid(format!(
                    "{} record of station {:?} has a non-finite figure",
                    self.kind.as_str(),
                    self.station
                )));
            }
        }
        Ok(())
    }
}

/// Which records to read.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Filter {
    /// Only this station.
    pub station: Option<String>,
    /// Only records at or after this Unix time (s).
    pub since_unix: Option<i64>,
}

/// The history database.
pub trait Registry {
    /// Store `records` in one transaction: all of them, or (on any error) none. Returns
    /// their ids.
    fn insert(&mut self, records: &[Record]) -> Result<Vec<i64>>;
    /// The records matching `filter`, oldest first.
    fn records(&mut self, filter: &Filter) -> Result<Vec<Record>>;
    /// The schema version the database is at.
    fn schema_version(&mut self) -> Result<i64>;
    /// The database for messages (no password).
    fn describe(&self) -> String;
}

/// Where the history lives.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum DbUrl {
    /// An SQLite file.
    Sqlite {
        /// The file.
        path: PathBuf,
        /// `?max_page_count=N`: cap the file at N pages (emulates a full disk).
        max_page_count: Option<u64>,
    },
    /// A PostgreSQL server (`postgres://` or `postgresql://`, libpq URL syntax).
    Postgres(String),
}

impl DbUrl {
    /// Parse `sqlite://PATH[?max_page_count=N]` or `postgres://…` / `postgresql://…`.
    pub fn parse(url: &str) -> Result<Self> {
        let bad = |reason: &str| HistoryError::Url {
            url: redact(url),
            reason: reason.into(),
        };
        if url.starts_with("postgres://") || url.starts_with("postgresql://") {
            return Ok(DbUrl::Postgres(url.to_string()));
        }
        let Some(rest) = url.strip_prefix("sqlite://") else {
            return Err(bad("expected sqlite://PATH or postgres://…"));
        };
        let (path, query) = rest.split_once('?').unwrap_or((rest, ""));
        if path.is_empty() {
            return Err(bad("sqlite:// needs a file path"));
        }
        let mut max_page_count = None;
        for pair in query.split('&').filter(|p| !p.is_empty()) {
            match pair.split_once('=') {
                Some(("max_page_count", n)) => {
                    let n: u64 = n
                        .parse()
                        .ok()
                        .filter(|n| (1..=u64::from(u32::MAX)).contains(n))
                        .ok_or_else(|| bad("max_page_count must be 1 … 4294967295"))?;
                    max_page_count = Some(n);
                }
                _ => return Err(bad(&format!("unknown SQLite option {pair:?}"))),
            }
        }
        Ok(DbUrl::Sqlite {
            path: PathBuf::from(path),
            max_page_count,
        })
    }

    /// The URL of an SQLite file.
    pub fn sqlite(path: impl Into<PathBuf>) -> Self {
        DbUrl::Sqlite {
            path: path.into(),
            max_page_count: None,
        }
    }

    /// For messages: the file, or the URL without its password.
    pub fn describe(&self) -> String {
        match self {
            DbUrl::Sqlite { path, .. } => format!("sqlite://{}", path.display()),
            DbUrl::Postgres(u) => redact(u),
        }
    }
}

/// `url` with the password of its user info replaced by `***`.
fn redact(url: &str) -> String {
    let Some((scheme, rest)) = url.split_once("://") else {
        return url.to_string();
    };
    let auth_end = rest.find(['/', '?']).unwrap_or(rest.len());
    let (auth, tail) = rest.split_at(auth_end);
    match auth.rsplit_once('@') {
        Some((user, host)) => match user.split_once(':') {
            Some((name, _)) => format!("{scheme}://{name}:***@{host}{tail}"),
            None => url.to_string(),
        },
        None => url.to_string(),
    }
}

/// Open (and create or migrate) the history at `url`. Fails when the database cannot be
/// reached or is newer than this build: callers open it before anything moves.
pub fn open(url: &DbUrl) -> Result<Box<dyn Registry>> {
    Ok(match url {
        DbUrl::Sqlite {
            path,
            max_page_count,
        } => Box::new(sqlite::SqliteRegistry::open(path, *max_page_count)?),
        DbUrl::Postgres(u) => Box::new(pg::PgRegistry::open(u)?),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_parse_and_redact() {
        assert_eq!(
            DbUrl::parse("sqlite:///tmp/h.sqlite?max_page_count=9").ok(),
            Some(DbUrl::Sqlite {
                path: "/tmp/h.sqlite".into(),
                max_page_count: Some(9)
            })
        );
        assert!(matches!(
            DbUrl::parse("postgres://u@/db?host=/run/pg"),
            Ok(DbUrl::Postgres(_))
        ));
        for bad in [
            "h.sqlite",
            "sqlite://",
            "sqlite://x?max_page_count=0",
            "sqlite://x?y=1",
        ] {
            assert!(DbUrl::parse(bad).is_err(), "{bad}");
        }
        assert_eq!(
            redact("postgres://me:secret@db.local:5432/h"),
            "postgres://me:***@db.local:5432/h"
        );
        assert_eq!(
            redact("postgres://me@/h?host=/s"),
            "postgres://me@/h?host=/s"
        );
    }

    #[test]
    fn kinds_round_trip_their_names() {
        for k in Kind::ALL {
            assert_eq!(Kind::parse(k.as_str()), Some(k));
            assert_eq!(
                serde_json::to_value(k).ok(),
                Some(serde_json::Value::String(k.as_str().into()))
            );
        }
    }
}
