//! The adapter's EKI link (reentry_station::eki) against the generated KRL EKI server
//! program, run by the mock's KRL endpoint (`MockOptions::eki_endpoint = Krl`) behind its
//! TCP socket: calibration and compensation measure what they measure against the
//! hand-written Rust server, and a connection dropped with its Ack lost is recovered by
//! `LAST` without a motion lost or executed twice.

use anyhow::{Context, Result};
use reentry_fixtures::mock::{EkiEndpoint, EkiStats, MockController, MockHandle, MockOptions};
use reentry_fixtures::panel;
use reentry_fixtures::truth::SimConfig;
use reentry_station::cell::Cell;
use reentry_station::workflow::Silent;
use reentry_station::workflow::journal::{Journal, Record};
use reentry_station::workflow::run::{
    Devices, Instruments, Plausibility, StageOptions, measurements_path, run_calibrate,
    run_compensate,
};
use std::path::{Path, PathBuf};

fn cell_for(mock: &MockHandle) -> Result<(Cell, PathBuf)> {
    let mut cell = panel::builtin_cell()?;
    let file = cell.dir.join("cell.toml");
    mock.point_cell(&mut cell);
    Ok((cell, file))
}

fn records(station: &Path, stage: &str) -> Result<Vec<Record>> {
    let path = measurements_path(station, stage);
    let text = std::fs::read_to_string(&path)?;
    let first = text.lines().next().context("empty journal")?;
    let v: serde_json::Value = serde_json::from_str(first)?;
    let run = v["run"].as_str().context("no run")?.to_string();
    Ok(Journal::open(&path, &run)?.records().to_vec())
}

struct Run {
    calibrate: Vec<Record>,
    scan: Vec<Record>,
    stats: EkiStats,
    link: reentry_station::eki::LinkStats,
    fault: Option<String>,
}

/// Calibrate (2 validation poses), re-enter, compensate against a fresh mock with fixed
/// seeds, with `endpoint` serving EKI and an optional EKI drop.
async fn workflow(endpoint: EkiEndpoint, drop_after: Option<(u32, bool)>) -> Result<Run> {
    let dir = tempfile::tempdir()?;
    let mo = MockOptions {
        noise_seed: Some(99),
        eki_endpoint: endpoint,
        ..MockOptions::default()
    };
    let mock = MockController::start(&panel::builtin_cell()?, &SimConfig::with_seed(4), mo).await?;
    let (cell, file) = cell_for(&mock)?;
    if let Some((after, lose_ack)) = drop_after {
        mock.faults().drop_eki_after(after, lose_ack);
    }
    let opts = StageOptions {
        cell_file: file,
        fresh: false,
    };
    let station = dir.path().join("station.json");
    let reentry = dir.path().join("reentry.json");
    let mut dev = Devices::connect(&cell, Instruments::BOTH).await?;
    run_calibrate(&cell, &opts, &station, 2, 5, &mut dev, &Silent).await?;
    mock.reenter(11);
    run_compensate(
        &cell,
        &opts,
        &station,
        &reentry,
        Plausibility::Enforce,
        &mut dev,
        &Silent,
    )
    .await?;
    let link = dev.link.stats();
    drop(dev);
    let run = Run {
        calibrate: records(&station, "calibrate")?,
        scan: records(&reentry, "compensate")?,
        stats: mock.eki_stats(),
        link,
        fault: mock.fault(),
    };
    mock.shutdown().await;
    Ok(run)
}

/// The same measurements: same names and stages, readings and reported poses equal to
/// far below the noise (the two servers compute the same joints in a different order of
/// floating-point operations; the Acks carry 6 decimals, KRL's REAL text 3 to 6).
fn assert_same(a: &[Record], b: &[Record], what: &str) {
    assert_eq!(a.len(), b.len(), "{what}: record count");
    for (x, y) in a.iter().zip(b) {
        assert_eq!((&x.stage, &x.name), (&y.stage, &y.name), "{what}");
        let d =
            x.p.iter()
                .zip(&y.p)
                .map(|(u, v)| (u - v).abs())
                .fold(0.0, f64::max);
        // Tracker noise is ≥ 10 µm: 1 µm is "the arm stood at the same place".
        assert!(d < 1e-3, "{what} {}: readings differ by {d} mm", x.name);
        match (&x.pose, &y.pose) {
            (Some(p), Some(q)) => {
                let d = p
                    .to_array()
                    .iter()
                    .zip(q.to_array())
                    .map(|(u, v)| (u - v).abs())
                    .fold(0.0, f64::max);
                assert!(d < 1e-3, "{what} {}: reported poses differ by {d}", x.name);
            }
            (None, None) => {}
            _ => panic!("{what} {}: pose on one side only", x.name),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_krl_server_serves_calibration_and_compensation_like_the_rust_one() -> Result<()> {
    let rust = workflow(EkiEndpoint::Rust, None).await?;
    let krl = workflow(EkiEndpoint::Krl, None).await?;
    assert_eq!(krl.fault, None, "the KRL server kept running");
    assert!(krl.calibrate.len() > 20 && krl.scan.len() >= 6);
    assert_same(&rust.calibrate, &krl.calibrate, "calibrate");
    assert_same(&rust.scan, &krl.scan, "compensate");
    // Every motion once (the KRL server also executes its `PTP $AXIS_ACT` at start).
    assert_eq!(krl.stats.motions, rust.stats.motions + 1);
    assert_eq!((krl.link.reconnects, krl.stats.stale), (0, 0));
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_ack_is_recovered_by_last_from_the_krl_server() -> Result<()> {
    let clean = workflow(EkiEndpoint::Krl, None).await?;
    // The 8th message is the 5th stop of the A1 sweep: executed, its Ack lost.
    let dropped = workflow(EkiEndpoint::Krl, Some((8, true))).await?;
    assert_eq!(dropped.fault, None);
    assert_eq!(dropped.stats.dropped, 1);
    assert_eq!(dropped.link.reconnects, 1, "{:?}", dropped.link);
    assert_eq!(
        (dropped.link.recovered_by_last, dropped.link.resent),
        (1, 0),
        "LAST told the adapter the motion was done"
    );
    assert_eq!(dropped.stats.stale, 0, "nothing sent twice");
    assert_eq!(
        dropped.stats.motions, clean.stats.motions,
        "every motion once"
    );
    assert_same(&clean.calibrate, &dropped.calibrate, "calibrate");
    assert_same(&clean.scan, &dropped.scan, "compensate");
    Ok(())
}

/// A GET_POSE is a query on both endpoints: asked with another tool (0, the flange) it
/// reports that tool's pose, and the controller's active `$TOOL` stays as it was — the
/// next PTP_AXIS, whose Ack reports the pose with the active Base/Tool, reports the same
/// TCP as the one before the query. (The KRL server used to keep the query's frames.)
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn get_pose_with_another_tool_changes_nothing_on_either_endpoint() -> Result<()> {
    use reentry_station::eki::{Command, EkiLink, LinkOptions};
    for endpoint in [EkiEndpoint::Rust, EkiEndpoint::Krl] {
        let mo = MockOptions {
            eki_endpoint: endpoint,
            ..MockOptions::default()
        };
        let mock =
            MockController::start(&panel::builtin_cell()?, &SimConfig::with_seed(4), mo).await?;
        let (cell, _) = cell_for(&mock)?;
        let mut link = EkiLink::connect(&cell.controller.eki, LinkOptions::of_cell(&cell)).await?;
        let home = cell.calibration.home;
        let before = link.ptp_axis(&home).await?.pos.context("no Pos")?;
        let flange = link.command(Command::GetPose { tool: 0 }).await?;
        let flange = flange.pos.context("no Pos")?;
        let after = link.ptp_axis(&home).await?.pos.context("no Pos")?;
        let tcp = link
            .command(Command::GetPose {
                tool: cell.controller.tool,
            })
            .await?
            .pos
            .context("no Pos")?;
        let apart = |a: &reentry_kinematics::frames::Kuka, b: &reentry_kinematics::frames::Kuka| {
            (a.to_transform().translation.vector - b.to_transform().translation.vector).norm()
        };
        // The tool is 400 mm long: the flange query does report another pose ...
        assert!(apart(&before, &flange) > 100.0, "{endpoint:?}: {flange:?}");
        assert!(apart(&before, &tcp) < 1e-3, "{endpoint:?}: {tcp:?}");
        // ... and the command after it reports with the tool active before.
        assert!(
            apart(&before, &after) < 1e-3,
            "{endpoint:?}: {before:?} then {after:?}"
        );
        drop(link);
        mock.shutdown().await;
    }
    Ok(())
}
