//! The PostgreSQL backend (the sync `postgres` client, no TLS: a local socket or a
//! trusted network). Migrations run under a transaction-scoped advisory lock, so several
//! adapters opening one fresh database at once migrate it once. Each insert is one
//! transaction; concurrent writers each get their own ids (identity column).
//!
//! The sync client runs its own small tokio runtime, which must not be started or dropped
//! on a thread that is already inside one (an async caller): every call therefore runs
//! on a short-lived scoped thread of its own.

use crate::rows::{Columns, RawDigest, RawRecord, RawResidual, assemble, directed};
use crate::schema::{LATEST, MIGRATIONS, MIGRATIONS_TABLE, RECORD_COLUMNS};
use crate::{DbUrl, Digest, Filter, HistoryError, HoleResidual, Record, Registry, Result};
use postgres::{Client, Config, NoTls, Row, Transaction};
use std::str::FromStr;
use std::time::Duration;

/// Connect timeout when the URL sets none.
const CONNECT_TIMEOUT: Duration = Duration::from_secs(10);
/// Advisory lock key of the migrations ("reentry" in ASCII, truncated).
const MIGRATION_LOCK: i64 = 0x0072_6565_6e74_7279;

/// An open PostgreSQL history.
pub(crate) struct PgRegistry {
    client: Option<Client>,
    db: String,
}

/// Run `f` on a thread outside any tokio runtime.
fn off_runtime<T: Send>(f: impl FnOnce() -> T + Send) -> T {
    std::thread::scope(|s| {
        s.spawn(f)
            .join()
            .unwrap_or_else(|p| std::panic::resume_unwind(p))
    })
}

impl Drop for PgRegistry {
    fn drop(&mut self) {
        if let Some(c) = self.client.take() {
            off_runtime(move || drop(c));
        }
    }
}

impl PgRegistry {
    /// Connect and migrate.
    pub(crate) fn open(url: &str) -> Result<Self> {
        let db = DbUrl::Postgres(url.to_string()).describe();
        let mut config = Config::from_str(url).map_err(|e| HistoryError::Url {
            url: db.clone(),
            reason: e.to_string(),
        })?;
        if config.get_connect_timeout().is_none() {
            config.connect_timeout(CONNECT_TIMEOUT);
        }
        let client = off_runtime(|| config.connect(NoTls)).map_err(|e| err(&db, e))?;
        let mut me = Self {
            client: Some(client),
            db,
        };
        me.with(migrate)?;
        Ok(me)
    }

    /// Run `f` on the client, off any runtime.
    fn with<T: Send>(
        &mut self,
        f: impl FnOnce(&mut Client, &str) -> Result<T> + Send,
    ) -> Result<T> {
        let db = self.db.as_str();
        match self.client.as_mut() {
            Some(c) => off_runtime(move || f(c, db)),
            None => Err(HistoryError::Invalid(format!("{db}: connection closed"))),
        }
    }
}

fn migrate(client: &mut Client, db: &str) -> Result<()> {
    {
        let mut tx = client.transaction().map_err(|e| err(db, e))?;
        tx.execute("SELECT pg_advisory_xact_lock($1)", &[&MIGRATION_LOCK])
            .map_err(|e| err(db, e))?;
        tx.batch_execute(MIGRATIONS_TABLE).map_err(|e| err(db, e))?;
        let found: i64 = tx
            .query_one(
                "SELECT COALESCE(MAX(version), 0)::BIGINT FROM schema_migrations",
                &[],
            )
            .and_then(|r| r.try_get(0))
            .map_err(|e| err(db, e))?;
        if found > LATEST {
            return Err(HistoryError::NewerSchema {
                db: db.to_string(),
                found,
                known: LATEST,
            });
        }
        for m in MIGRATIONS.iter().filter(|m| m.version > found) {
            tx.batch_execute(m.postgres).map_err(|e| err(db, e))?;
            tx.execute(
                "INSERT INTO schema_migrations (version, name, applied_utc) VALUES ($1, $2, $3)",
                &[
                    &m.version,
                    &m.name,
                    &reentry_station::station::utc_now_rfc3339(),
                ],
            )
            .map_err(|e| err(db, e))?;
        }
        tx.commit().map_err(|e| err(db, e))
    }
}

fn err(db: &str, e: postgres::Error) -> HistoryError {
    HistoryError::Postgres {
        db: db.to_string(),
        source: e,
    }
}

fn insert_one(
    tx: &mut Transaction<'_>,
    r: &Record,
    c: &Columns,
) -> std::result::Result<i64, postgres::Error> {
    let f = &r.figures;
    let row = tx.query_one(
        "INSERT INTO records (kind, station, cell, cell_sha256, time_utc, unix_s, host, \
         tool_version, correction_key, translation_mm, rotation_deg, validation_max_mm, \
         figures, n_digests, n_residuals) \
         VALUES ($1, $2, $3, $4, $5, $6, $7, $8, $9, $10, $11, $12, $13, $14, $15) RETURNING id",
        &[
            &r.kind.as_str(),
            &r.station,
            &r.cell,
            &r.cell_sha256,
            &r.time_utc,
            &c.unix_s,
            &r.host,
            &r.tool_version,
            &f.correction_key,
            &f.translation_mm,
            &f.rotation_deg,
            &f.validation_max_mm,
            &c.figures,
            &c.n_digests,
            &c.n_residuals,
        ],
    )?;
    let id: i64 = row.try_get(0)?;
    for (i, (direction, d)) in directed(r).enumerate() {
        tx.execute(
            "INSERT INTO digests (record_id, position, direction, role, path, sha256) \
             VALUES ($1, $2, $3, $4, $5, $6)",
            &[&id, &(i as i64), &direction, &d.role, &d.path, &d.sha256],
        )?;
    }
    for (i, h) in r.residuals.iter().enumerate() {
        tx.execute(
            "INSERT INTO residuals (record_id, position, hole, residual_mm, outlier, removed) \
             VALUES ($1, $2, $3, $4, $5, $6)",
            &[
                &id,
                &(i as i64),
                &h.name,
                &h.residual_mm,
                &i64::from(h.outlier),
                &i64::from(h.removed),
            ],
        )?;
    }
    Ok(id)
}

const FILTER: &str = "($1::TEXT IS NULL OR station = $1) AND ($2::BIGINT IS NULL OR unix_s >= $2)";

fn raw_record(r: &Row) -> std::result::Result<RawRecord, postgres::Error> {
    Ok(RawRecord {
        id: r.try_get(0)?,
        kind: r.try_get(1)?,
        station: r.try_get(2)?,
        cell: r.try_get(3)?,
        cell_sha256: r.try_get(4)?,
        time_utc: r.try_get(5)?,
        host: r.try_get(6)?,
        tool_version: r.try_get(7)?,
        figures: r.try_get(8)?,
        n_digests: r.try_get(9)?,
        n_residuals: r.try_get(10)?,
    })
}

fn raw_digest(r: &Row) -> std::result::Result<RawDigest, postgres::Error> {
    Ok(RawDigest {
        record_id: r.try_get(0)?,
        direction: r.try_get(1)?,
        digest: Digest {
            role: r.try_get(2)?,
            path: r.try_get(3)?,
            sha256: r.try_get(4)?,
        },
    })
}

fn raw_residual(r: &Row) -> std::result::Result<RawResidual, postgres::Error> {
    Ok(RawResidual {
        record_id: r.try_get(0)?,
        residual: HoleResidual {
            name: r.try_get(1)?,
            residual_mm: r.try_get(2)?,
            outlier: r.try_get::<_, i64>(3)? != 0,
            removed: r.try_get::<_, i64>(4)? != 0,
        },
    })
}

impl Registry for PgRegistry {
    fn insert(&mut self, records: &[Record]) -> Result<Vec<i64>> {
        let cols = records
            .iter()
            .map(Columns::of)
            .collect::<Result<Vec<_>>>()?;
        self.with(|client, db| {
            let mut tx = client.transaction().map_err(|e| err(db, e))?;
            let mut ids = Vec::with_capacity(records.len());
            for (r, c) in records.iter().zip(&cols) {
                ids.push(insert_one(&mut tx, r, c).map_err(|e| err(db, e))?);
            }
            tx.commit().map_err(|e| err(db, e))?;
            Ok(ids)
        })
    }

    fn records(&mut self, f: &Filter) -> Result<Vec<Record>> {
        self.with(|client, db| read(client, db, f))
    }

    fn schema_version(&mut self) -> Result<i64> {
        self.with(|client, db| {
            client
                .query_one(
                    "SELECT COALESCE(MAX(version), 0)::BIGINT FROM schema_migrations",
                    &[],
                )
                .and_then(|r| r.try_get(0))
                .map_err(|e| err(db, e))
        })
    }

    fn describe(&self) -> String {
        self.db.clone()
    }
}

/// The records of `f`, from one snapshot: a concurrent insert is seen whole or not at all.
fn read(client: &mut Client, db: &str, f: &Filter) -> Result<Vec<Record>> {
    let mut tx = client
        .build_transaction()
        .isolation_level(postgres::IsolationLevel::RepeatableRead)
        .read_only(true)
        .start()
        .map_err(|e| err(db, e))?;
    let p: [&(dyn postgres::types::ToSql + Sync); 2] = [&f.station, &f.since_unix];
    let rows = tx
        .query(
            &format!("SELECT {RECORD_COLUMNS} FROM records WHERE {FILTER} ORDER BY unix_s, id"),
            &p,
        )
        .map_err(|e| err(db, e))?;
    let raws = rows
        .iter()
        .map(raw_record)
        .collect::<std::result::Result<Vec<_>, postgres::Error>>()
        .map_err(|e| err(db, e))?;
    let rows = tx
        .query(
            &format!(
                "SELECT record_id, direction, role, path, sha256 FROM digests WHERE record_id \
                 IN (SELECT id FROM records WHERE {FILTER}) ORDER BY record_id, position"
            ),
            &p,
        )
        .map_err(|e| err(db, e))?;
    let digests = rows
        .iter()
        .map(raw_digest)
        .collect::<std::result::Result<Vec<_>, postgres::Error>>()
        .map_err(|e| err(db, e))?;
    let rows = tx
        .query(
            &format!(
                "SELECT record_id, hole, residual_mm, outlier, removed FROM residuals WHERE \
                 record_id IN (SELECT id FROM records WHERE {FILTER}) ORDER BY record_id, position"
            ),
            &p,
        )
        .map_err(|e| err(db, e))?;
    let residuals = rows
        .iter()
        .map(raw_residual)
        .collect::<std::result::Result<Vec<_>, postgres::Error>>()
        .map_err(|e| err(db, e))?;
    tx.commit().map_err(|e| err(db, e))?;
    assemble(db, raws, digests, residuals)
}
