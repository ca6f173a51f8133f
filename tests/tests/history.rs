//! Station history against the mock cell over loopback: one calibration, then re-entries
//! docking near the same pins (normal), one re-entry with a large offset (injected
//! docking outlier), each compensated and recorded as `reentry compensate` records it.
//! Normal re-entries raise no alarm; the outlier raises exactly one, on its own record.
//! The same suite on SQLite (always) and on PostgreSQL (`REENTRY_TEST_PG`; skipped with a
//! message locally, required when `CI` is set).

use anyhow::Result;
use nalgebra::{Isometry3, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use reentry_fixtures::mock::{MockController, MockOptions};
use reentry_fixtures::panel;
use reentry_fixtures::truth::SimConfig;
use reentry_history::capture::Context;
use reentry_history::{AlarmKind, AlarmOptions, DbUrl, Filter, Kind, alarms};
use reentry_station::workflow::Silent;
use reentry_station::workflow::run::{
    Devices, Instruments, Plausibility, StageOptions, run_calibrate, run_compensate,
};

/// Normal dockings before the outlier (the docking test needs ≥ 6 earlier ones).
const NORMAL: usize = 8;

/// Docking near the pins: 2 mm X, 1 mm Y off the calibration pose and 0.05° about Z, with
/// a scatter of σ 0.05 mm per axis and 0.005° per angle (seeded).
fn docking(rng: &mut ChaCha8Rng, offset_mm: [f64; 3]) -> Result<Isometry3<f64>> {
    let mm = Normal::new(0.0, 0.05)?;
    let rad = Normal::new(0.0, 0.005_f64.to_radians())?;
    let t = Vector3::new(
        2.0 + offset_mm[0] + mm.sample(rng),
        1.0 + offset_mm[1] + mm.sample(rng),
        offset_mm[2] + mm.sample(rng),
    );
    let r = Vector3::new(
        rad.sample(rng),
        rad.sample(rng),
        0.05_f64.to_radians() + rad.sample(rng),
    );
    Ok(Isometry3::new(t, r))
}

/// Calibrate, re-enter NORMAL times, once 6 mm off, once more normally; record each
/// compensation into `url` under station `station`. Returns the outlier's record id.
async fn dockings(url: &DbUrl, station: &str) -> Result<i64> {
    let dir = tempfile::tempdir()?;
    let mut cell = panel::builtin_cell()?;
    cell.name = station.into();
    let file = cell.dir.join("cell.toml");
    // Opened before anything moves, as the commands do.
    let mut reg = reentry_history::open(url)?;
    let ctx = Context::of_cell(&cell, &file, "test")?;
    let mock =
        MockController::start(&cell, &SimConfig::with_seed(3), MockOptions::default()).await?;
    mock.point_cell(&mut cell);
    let mut dev = Devices::connect(&cell, Instruments::BOTH).await?;
    let opts = StageOptions {
        cell_file: file.clone(),
        fresh: true,
    };
    let station_path = dir.path().join("station.json");
    let reentry = dir.path().join("reentry.json");
    let s = run_calibrate(&cell, &opts, &station_path, 0, 5, &mut dev, &Silent).await?;
    reg.insert(&[ctx.calibration(&s, &station_path)?])?;
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    let mut outlier = 0;
    for i in 0..NORMAL + 2 {
        let offset = if i == NORMAL {
            [6.0, -3.0, 0.5]
        } else {
            [0.0; 3]
        };
        mock.set_displacement(docking(&mut rng, offset)?);
        let c = run_compensate(
            &cell,
            &opts,
            &station_path,
            &reentry,
            Plausibility::Enforce,
            &mut dev,
            &Silent,
        )
        .await?;
        let ids = reg.insert(&[ctx.compensation(&c.file, &reentry)?])?;
        if i == NORMAL {
            outlier = ids[0];
        }
        if i == NORMAL - 1 {
            // Normal re-entries raise no alarm.
            let all = reg.records(&Filter {
                station: Some(station.into()),
                since_unix: None,
            })?;
            let now = all.last().and_then(|r| r.unix_s().ok()).unwrap_or(0);
            let a = alarms(&all, &AlarmOptions::at(now));
            assert!(a.is_empty(), "normal re-entries alarmed: {a:#?}");
        }
    }
    drop(dev);
    mock.shutdown().await;
    Ok(outlier)
}

/// The suite on `url`.
async fn suite(url: &DbUrl, station: &str) -> Result<()> {
    let outlier = dockings(url, station).await?;
    let all = reentry_history::open(url)?.records(&Filter {
        station: Some(station.into()),
        since_unix: None,
    })?;
    assert_eq!(
        all.iter().filter(|r| r.kind == Kind::Compensation).count(),
        NORMAL + 2
    );
    let now = all.last().and_then(|r| r.unix_s().ok()).unwrap_or(0);
    let a = alarms(&all, &AlarmOptions::at(now));
    assert_eq!(a.len(), 1, "{a:#?}");
    eprintln!("record {}: {}", a[0].record, a[0].message);
    assert_eq!(a[0].kind, AlarmKind::DockingOutlier);
    assert_eq!(a[0].record, outlier, "{}", a[0].message);
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sqlite_history_flags_the_injected_docking_outlier_only() -> Result<()> {
    let dir = tempfile::tempdir()?;
    suite(
        &DbUrl::sqlite(dir.path().join("history.sqlite")),
        "docking-sqlite",
    )
    .await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn postgres_history_flags_the_injected_docking_outlier_only() -> Result<()> {
    let Some(url) = std::env::var("REENTRY_TEST_PG")
        .ok()
        .filter(|u| !u.is_empty())
    else {
        assert!(
            std::env::var_os("CI").is_none(),
            "CI is set but REENTRY_TEST_PG is not: the PostgreSQL tests must run in CI"
        );
        eprintln!(
            "SKIPPED: postgres_history_flags_the_injected_docking_outlier_only: REENTRY_TEST_PG is not set"
        );
        return Ok(());
    };
    // A station of its own: the shared database may hold other runs.
    let nanos = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)?
        .as_nanos();
    let station = format!("docking-pg-{}-{nanos}", std::process::id());
    suite(&DbUrl::parse(&url)?, &station).await
}
