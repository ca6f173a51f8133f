//! The station history end to end through the binary: the demo run twice into one out
//! folder leaves two compensations in its history.sqlite; `reentry history --json` lists
//! them with no alarm; an unreachable database stops a command before anything moves;
//! `--no-history` records nothing; `report --history` draws the station's trend from it. With `REENTRY_TEST_PG` the demo also records into
//! PostgreSQL (skipped with a message without it, required in CI).

use std::path::Path;
use std::process::{Command, Output};

type R<T = ()> = anyhow::Result<T>;

fn reentry(args: &[&str]) -> R<Output> {
    Ok(Command::new(env!("CARGO_BIN_EXE_reentry"))
        .args(args)
        .env_remove("REENTRY_DB")
        .output()?)
}

fn demo(out: &Path, extra: &[&str]) -> R<Output> {
    let out = out.display().to_string();
    let mut args = vec![
        "demo", "--seed", "1", "--eki", "rust", "--json", "--out", &out,
    ];
    args.extend_from_slice(extra);
    reentry(&args)
}

fn history_json(db: &str) -> R<serde_json::Value> {
    let o = reentry(&["history", "--db", db, "--json"])?;
    anyhow::ensure!(
        o.status.success(),
        "history: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    Ok(serde_json::from_slice(&o.stdout)?)
}

fn count(v: &serde_json::Value, kind: &str) -> usize {
    v["records"]
        .as_array()
        .map_or(0, |a| a.iter().filter(|r| r["kind"] == kind).count())
}

/// The demo twice into `db` (or its out folder): two of each stage, no alarm.
fn demo_twice(out: &Path, db: Option<&str>) -> R<serde_json::Value> {
    let extra: Vec<&str> = db.map_or_else(Vec::new, |d| vec!["--db", d]);
    for _ in 0..2 {
        let o = demo(out, &extra)?;
        anyhow::ensure!(
            o.status.success(),
            "demo: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let default = format!("sqlite://{}", out.join("history.sqlite").display());
    let v = history_json(db.unwrap_or(&default))?;
    for r in v["records"].as_array().into_iter().flatten() {
        for key in [
            "kind", "station", "cell", "time_utc", "figures", "inputs", "outputs",
        ] {
            anyhow::ensure!(!r[key].is_null(), "record without {key}: {r}");
        }
    }
    Ok(v)
}

#[test]
fn the_demo_twice_leaves_two_compensations_and_no_alarm() -> R {
    let dir = tempfile::tempdir()?;
    let v = demo_twice(dir.path(), None)?;
    assert_eq!(count(&v, "compensation"), 2, "{v}");
    assert_eq!(count(&v, "calibration"), 2);
    assert_eq!(count(&v, "validation"), 4);
    assert_eq!(count(&v, "krl"), 2);
    assert_eq!(
        v["alarms"].as_array().map(Vec::len),
        Some(0),
        "{}",
        v["alarms"]
    );
    let comp = v["records"]
        .as_array()
        .and_then(|a| a.iter().find(|r| r["kind"] == "compensation"))
        .cloned()
        .unwrap_or_default();
    let f = &comp["figures"];
    assert!(f["translation_mm"].as_f64().is_some_and(|t| t > 0.0), "{f}");
    assert_eq!(f["covariance"].as_array().map(Vec::len), Some(6));
    assert!(
        !comp["residuals"].as_array().is_some_and(Vec::is_empty),
        "{comp}"
    );
    // The krl record names the compensation it came from.
    let krl = v["records"]
        .as_array()
        .and_then(|a| a.iter().find(|r| r["kind"] == "krl"))
        .cloned()
        .unwrap_or_default();
    assert_eq!(krl["figures"]["correction_key"], f["correction_key"]);
    // The table and the SVG.
    let db = format!("sqlite://{}", dir.path().join("history.sqlite").display());
    let svg = dir.path().join("dt.svg");
    let o = reentry(&["history", "--db", &db, "--svg", &svg.display().to_string()])?;
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success() && text.contains("re-entries") && text.contains("alarms: 0"),
        "{text}"
    );
    assert!(std::fs::read_to_string(&svg)?.starts_with("<svg"));
    // The report's trend: one row per calibration, compensation and validation.
    let page = dir.path().join("trend.html");
    let o = reentry(&[
        "report",
        "--station",
        &dir.path().join("station.json").display().to_string(),
        "--history",
        "--out",
        &page.display().to_string(),
    ])?;
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let html = std::fs::read_to_string(&page)?;
    let table = html
        .split_once("<table id=\"trend\">")
        .and_then(|(_, t)| t.split_once("</table>"))
        .map(|(t, _)| t)
        .unwrap_or_default();
    let rows = table.matches("<tr><td").count();
    let expected = ["calibration", "compensation", "validation"]
        .iter()
        .map(|k| count(&v, k))
        .sum::<usize>();
    assert_eq!(rows, expected, "{table}");
    assert_eq!(table.matches(">re-entry<").count(), 2, "{table}");
    Ok(())
}

#[test]
fn the_demo_records_into_postgres() -> R {
    let Ok(base) = std::env::var("REENTRY_TEST_PG") else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but REENTRY_TEST_PG is not: the PostgreSQL tests must run in CI"
        );
        eprintln!("SKIPPED: the_demo_records_into_postgres: REENTRY_TEST_PG is not set");
        return Ok(());
    };
    let dir = tempfile::tempdir()?;
    // A station of its own in a shared database: count what this test added.
    let station = |v: &serde_json::Value| count(v, "compensation");
    let before = match reentry(&["history", "--db", &base, "--json"])? {
        o if o.status.success() => station(&serde_json::from_slice(&o.stdout)?),
        _ => 0,
    };
    let v = demo_twice(dir.path(), Some(&base))?;
    assert_eq!(station(&v), before + 2, "{v}");
    assert!(
        !dir.path().join("history.sqlite").exists(),
        "nothing recorded locally"
    );
    Ok(())
}

#[test]
fn an_unreachable_database_stops_before_anything_moves() -> R {
    let dir = tempfile::tempdir()?;
    let url = format!(
        "postgres://reentry@/none?host={}&connect_timeout=2",
        dir.path().join("no-socket-here").display()
    );
    let o = demo(dir.path(), &["--db", &url])?;
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("history") && err.lines().count() == 1, "{err}");
    assert!(!dir.path().join("station.json").exists(), "no stage ran");
    let o = demo(dir.path(), &["--db", "mysql://x"])?;
    assert_eq!(o.status.code(), Some(1));
    Ok(())
}

#[test]
fn no_history_records_nothing() -> R {
    let dir = tempfile::tempdir()?;
    let o = demo(dir.path(), &["--no-history"])?;
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(dir.path().join("station.json").exists());
    assert!(!dir.path().join("history.sqlite").exists());
    Ok(())
}

#[test]
fn history_refuses_a_missing_file_and_bad_flags() -> R {
    let dir = tempfile::tempdir()?;
    let db = format!("sqlite://{}", dir.path().join("none.sqlite").display());
    let o = reentry(&["history", "--db", &db])?;
    assert_eq!(o.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no station history"));
    assert!(
        !dir.path().join("none.sqlite").exists(),
        "not created by reading"
    );
    let o = reentry(&["history", "--db", &db, "--since", "last week"])?;
    assert_eq!(o.status.code(), Some(1));
    Ok(())
}

/// A full SQLite database (emulated with `max_page_count`: no page beyond what one demo
/// filled) when the demo records: exit 1 with a clear line, the result files written and
/// whole, nothing of the record stored. (Decision, docs/history.md: a stage's result files
/// are written as one unit before it is recorded; a failed record does not undo them.)
#[test]
fn a_full_database_fails_clearly_and_keeps_the_result_files_whole() -> R {
    let dir = tempfile::tempdir()?;
    let path = dir.path().join("h.sqlite");
    let url = format!("sqlite://{}", path.display());
    // The first demo fills the tables' first pages (its figures alone take ~3 kB of the
    // records page); the second needs new ones.
    let first = demo(&dir.path().join("first"), &["--db", &url])?;
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    // Rollback-journal mode: the file is exactly page_count pages of 4096 bytes.
    let pages = std::fs::metadata(&path)?.len() / 4096;
    let capped = format!("{url}?max_page_count={pages}");
    let out = dir.path().join("second");
    let o = demo(&out, &["--db", &capped])?;
    assert_eq!(o.status.code(), Some(1));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("full")
            && err.contains("result files are written")
            && err.lines().count() == 1,
        "{err}"
    );
    reentry_station::station::StationFile::load(&out.join("station.json"))?;
    reentry_station::station::ReentryFile::load(&out.join("reentry.json"))?;
    assert!(out.join("krl/drill.src").is_file());
    let stored = reentry_history::open(&reentry_history::DbUrl::sqlite(&path))?
        .records(&reentry_history::Filter::default())?;
    assert_eq!(
        stored.len(),
        5,
        "the first demo's five records, none of the second's"
    );
    Ok(())
}
