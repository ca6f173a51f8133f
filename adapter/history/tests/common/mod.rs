//! Shared by the history tests: synthetic records and the PostgreSQL test server.
#![allow(dead_code)]

use reentry_history::{Digest, Figures, HoleResidual, Kind, Record};

/// RFC 3339 of `unix` seconds.
pub fn at(unix: u64) -> String {
    reentry_station::station::rfc3339(unix)
}

/// A record of `kind` at `station`, time `unix`, with `holes` residuals.
pub fn record(kind: Kind, station: &str, unix: u64, holes: usize) -> Record {
    Record {
        id: 0,
        kind,
        station: station.into(),
        cell: "cell.toml".into(),
        cell_sha256: "ab".repeat(32),
        time_utc: at(unix),
        host: "test-host".into(),
        tool_version: "0.1.0".into(),
        inputs: vec![Digest {
            role: "cell".into(),
            path: "cell.toml".into(),
            sha256: "ab".repeat(32),
        }],
        outputs: vec![Digest {
            role: "reentry".into(),
            path: "reentry.json".into(),
            sha256: "cd".repeat(32),
        }],
        residuals: (0..holes)
            .map(|i| HoleResidual {
                name: format!("R{i}"),
                residual_mm: 0.01 * i as f64,
                outlier: i == 1,
                removed: i == 1,
            })
            .collect(),
        figures: Figures::default(),
    }
}

/// A compensation with ΔT `dt` (X Y Z mm, A B C °) and translation σ `sigma_mm`.
pub fn compensation(station: &str, unix: u64, key: &str, dt: [f64; 6], sigma_mm: f64) -> Record {
    let mut r = record(Kind::Compensation, station, unix, 4);
    let mut cov = [[0.0; 6]; 6];
    for (i, row) in cov.iter_mut().enumerate() {
        row[i] = if i < 3 {
            (1e-5_f64).powi(2)
        } else {
            sigma_mm * sigma_mm
        };
    }
    r.figures = Figures {
        correction_key: Some(key.into()),
        correction: Some(dt),
        translation_mm: Some((dt[0] * dt[0] + dt[1] * dt[1] + dt[2] * dt[2]).sqrt()),
        rotation_deg: Some(dt[3].abs()),
        covariance: Some(cov),
        removed: vec!["R1".into()],
        predicted_error_95_mm: Some(0.05),
        ..Figures::default()
    };
    r
}

/// The PostgreSQL test server's URL (`REENTRY_TEST_PG`), or `None` with a visible skip
/// message. With `CI` set a missing server fails the test instead.
pub fn pg_url(test: &str) -> Option<String> {
    match std::env::var("REENTRY_TEST_PG") {
        Ok(u) if !u.is_empty() => Some(u),
        _ => {
            assert!(
                std::env::var_os("CI").is_none(),
                "{test}: CI is set but REENTRY_TEST_PG is not: the PostgreSQL tests must run in CI (.ci/run starts the server)"
            );
            eprintln!("SKIPPED: {test}: REENTRY_TEST_PG is not set (no PostgreSQL test server)");
            None
        }
    }
}

/// A fresh, empty database on the test server: its URL.
pub fn fresh_pg(base: &str, name: &str) -> String {
    let db = format!("reentry_{}_{}", name, std::process::id());
    let mut c =
        postgres::Client::connect(base, postgres::NoTls).expect("connect to the test server");
    c.batch_execute(&format!("DROP DATABASE IF EXISTS {db}"))
        .expect("drop old test database");
    c.batch_execute(&format!("CREATE DATABASE {db}"))
        .expect("create test database");
    with_dbname(base, &db)
}

/// `url` naming database `db` instead.
pub fn with_dbname(url: &str, db: &str) -> String {
    let (scheme, rest) = url.split_once("://").expect("a URL");
    let q = rest.find('?').unwrap_or(rest.len());
    let (before, query) = rest.split_at(q);
    let auth = before.split_once('/').map_or(before, |(a, _)| a);
    format!("{scheme}://{auth}/{db}{query}")
}
