//! The SQLite backend (rusqlite, bundled SQLite): the embedded default.
//!
//! Rollback journal with `synchronous = FULL`: a committed record survives a crash or
//! power loss, an interrupted one leaves the file as it was. Writers from several
//! processes wait for each other (`busy_timeout`). A full disk (or `max_page_count`)
//! is reported as [`HistoryError::Full`], the transaction rolled back.

use crate::rows::{Columns, RawDigest, RawRecord, RawResidual, assemble, directed};
use crate::schema::{LATEST, MIGRATIONS, MIGRATIONS_TABLE, RECORD_COLUMNS};
use crate::{Digest, Filter, HistoryError, HoleResidual, Record, Registry, Result};
use rusqlite::{Connection, ErrorCode, OptionalExtension, TransactionBehavior, params};
use std::path::Path;
use std::time::Duration;

/// How long a writer waits for another one's transaction.
const BUSY_TIMEOUT: Duration = Duration::from_secs(30);

/// An open SQLite history.
pub(crate) struct SqliteRegistry {
    conn: Connection,
    db: String,
}

impl SqliteRegistry {
    /// Open or create the file and migrate it.
    pub(crate) fn open(path: &Path, max_page_count: Option<u64>) -> Result<Self> {
        let db = format!("sqlite://{}", path.display());
        if let Some(dir) = path
            .parent()
            .filter(|d| !d.as_os_str().is_empty() && !d.is_dir())
        {
            return Err(HistoryError::Io {
                path: db,
                source: std::io::Error::new(
                    std::io::ErrorKind::NotFound,
                    format!("directory {} does not exist", dir.display()),
                ),
            });
        }
        let conn = Connection::open(path).map_err(|e| err(&db, e))?;
        let mut me = Self { conn, db };
        me.configure(max_page_count)?;
        me.migrate()?;
        Ok(me)
    }

    fn configure(&mut self, max_page_count: Option<u64>) -> Result<()> {
        let db = self.db.clone();
        self.conn
            .busy_timeout(BUSY_TIMEOUT)
            .map_err(|e| err(&db, e))?;
        self.conn
            .execute_batch("PRAGMA foreign_keys = ON; PRAGMA synchronous = FULL;")
            .map_err(|e| err(&db, e))?;
        if let Some(n) = max_page_count {
            // The pragma answers with the cap in force.
            let _: i64 = self
                .conn
                .query_row(&format!("PRAGMA max_page_count = {n}"), [], |r| r.get(0))
                .map_err(|e| err(&db, e))?;
        }
        Ok(())
    }

    fn migrate(&mut self) -> Result<()> {
        let db = self.db.clone();
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(|e| err(&db, e))?;
        tx.execute_batch(MIGRATIONS_TABLE)
            .map_err(|e| err(&db, e))?;
        let found: i64 = tx
            .query_row(
                "SELECT COALESCE(MAX(version), 0) FROM schema_migrations",
                [],
                |r| r.get(0),
            )
            .map_err(|e| err(&db, e))?;
        if found > LATEST {
            return Err(HistoryError::NewerSchema {
                db,
                found,
                known: LATEST,
            });
        }
        for m in MIGRATIONS.iter().filter(|m| m.version > found) {
            tx.execute_batch(m.sqlite).map_err(|e| err(&db, e))?;
            tx.execute(
                "INSERT INTO schema_migrations (version, name, applied_utc) VALUES (?1, ?2, ?3)",
                params![
                    m.version,
                    m.name,
                    reentry_station::station::utc_now_rfc3339()
                ],
            )
            .map_err(|e| err(&db, e))?;
        }
        tx.commit().map_err(|e| err(&db, e))
    }
}

/// The error of a driver call: a full disk or database named as such.
fn err(db: &str, e: rusqlite::Error) -> HistoryError {
    if e.sqlite_error_code() == Some(ErrorCode::DiskFull) {
        HistoryError::Full { db: db.to_string() }
    } else {
        HistoryError::Sqlite {
            db: db.to_string(),
            source: e,
        }
    }
}

fn insert_one(tx: &rusqlite::Transaction<'_>, r: &Record, c: &Columns) -> rusqlite::Result<i64> {
    tx.execute(
        "INSERT INTO records (kind, station, cell, cell_sha256, time_utc, unix_s, host, \
         tool_version, correction_key, translation_mm, rotation_deg, validation_max_mm, \
         figures, n_digests, n_residuals) \
         VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15)",
        params![
            r.kind.as_str(),
            r.station,
            r.cell,
            r.cell_sha256,
            r.time_utc,
            c.unix_s,
            r.host,
            r.tool_version,
            r.figures.correction_key,
            r.figures.translation_mm,
            r.figures.rotation_deg,
            r.figures.validation_max_mm,
            c.figures,
            c.n_digests,
            c.n_residuals,
        ],
    )?;
    let id = tx.last_insert_rowid();
    for (i, (direction, d)) in directed(r).enumerate() {
        tx.execute(
            "INSERT INTO digests (record_id, position, direction, role, path, sha256) \
             VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![id, i as i64, direction, d.role, d.path, d.sha256],
        )?;
    }
    for (i, h) in r.residuals.iter().enumerate() {
        tx.execute(
            "INSERT INTO residuals (record_id, position, hole, residual_mm, outlier, removed) \
             VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
            params![
                id,
                i as i64,
                h.name,
                h.residual_mm,
                i64::from(h.outlier),
                i64::from(h.removed)
            ],
        )?;
    }
    Ok(id)
}

const FILTER: &str = "(?1 IS NULL OR station = ?1) AND (?2 IS NULL OR unix_s >= ?2)";

impl Registry for SqliteRegistry {
    fn insert(&mut self, records: &[Record]) -> Result<Vec<i64>> {
        let cols = records
            .iter()
            .map(Columns::of)
            .collect::<Result<Vec<_>>>()?;
        let db = self.db.clone();
        let tx = self
            .conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(|e| err(&db, e))?;
        let ids = records
            .iter()
            .zip(&cols)
            .map(|(r, c)| insert_one(&tx, r, c))
            .collect::<rusqlite::Result<Vec<i64>>>()
            .map_err(|e| err(&db, e))?;
        tx.commit().map_err(|e| err(&db, e))?;
        Ok(ids)
    }

    fn records(&mut self, f: &Filter) -> Result<Vec<Record>> {
        let db = self.db.clone();
        let tx = self.conn.transaction().map_err(|e| err(&db, e))?;
        let p = params![f.station, f.since_unix];
        let raws = {
            let mut st = tx
                .prepare(&format!(
                    "SELECT {RECORD_COLUMNS} FROM records WHERE {FILTER} ORDER BY unix_s, id"
                ))
                .map_err(|e| err(&db, e))?;
            st.query_map(p, |r| {
                Ok(RawRecord {
                    id: r.get(0)?,
                    kind: r.get(1)?,
                    station: r.get(2)?,
                    cell: r.get(3)?,
                    cell_sha256: r.get(4)?,
                    time_utc: r.get(5)?,
                    host: r.get(6)?,
                    tool_version: r.get(7)?,
                    figures: r.get(8)?,
                    n_digests: r.get(9)?,
                    n_residuals: r.get(10)?,
                })
            })
            .and_then(Iterator::collect::<rusqlite::Result<Vec<_>>>)
            .map_err(|e| err(&db, e))?
        };
        let digests = {
            let mut st = tx
                .prepare(&format!(
                    "SELECT record_id, direction, role, path, sha256 FROM digests WHERE record_id \
                     IN (SELECT id FROM records WHERE {FILTER}) ORDER BY record_id, position"
                ))
                .map_err(|e| err(&db, e))?;
            st.query_map(p, |r| {
                Ok(RawDigest {
                    record_id: r.get(0)?,
                    direction: r.get(1)?,
                    digest: Digest {
                        role: r.get(2)?,
                        path: r.get(3)?,
                        sha256: r.get(4)?,
                    },
                })
            })
            .and_then(Iterator::collect::<rusqlite::Result<Vec<_>>>)
            .map_err(|e| err(&db, e))?
        };
        let residuals = {
            let mut st = tx
                .prepare(&format!(
                    "SELECT record_id, hole, residual_mm, outlier, removed FROM residuals WHERE \
                     record_id IN (SELECT id FROM records WHERE {FILTER}) \
                     ORDER BY record_id, position"
                ))
                .map_err(|e| err(&db, e))?;
            st.query_map(p, |r| {
                Ok(RawResidual {
                    record_id: r.get(0)?,
                    residual: HoleResidual {
                        name: r.get(1)?,
                        residual_mm: r.get(2)?,
                        outlier: r.get::<_, i64>(3)? != 0,
                        removed: r.get::<_, i64>(4)? != 0,
                    },
                })
            })
            .and_then(Iterator::collect::<rusqlite::Result<Vec<_>>>)
            .map_err(|e| err(&db, e))?
        };
        tx.finish().map_err(|e| err(&db, e))?;
        assemble(&db, raws, digests, residuals)
    }

    fn schema_version(&mut self) -> Result<i64> {
        let db = self.db.clone();
        self.conn
            .query_row("SELECT MAX(version) FROM schema_migrations", [], |r| {
                r.get::<_, Option<i64>>(0)
            })
            .optional()
            .map(|v| v.flatten().unwrap_or(0))
            .map_err(|e| err(&db, e))
    }

    fn describe(&self) -> String {
        self.db.clone()
    }
}
