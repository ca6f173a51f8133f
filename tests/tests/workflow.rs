//! The station workflow against the mock controller over real loopback sockets:
//! calibrate → re-entry → compensate → validate, the EKI link surviving a drop in the
//! middle of a sweep, and a tracker beam break retried and then reported (and resumed).

use anyhow::{Context, Result};
use nalgebra::{Matrix6, Vector3, Vector6};
use reentry_fixtures::demo::{Sequence, station_sequence};
use reentry_fixtures::mock::{EkiEndpoint, Faults, MockController, MockHandle, MockOptions};
use reentry_fixtures::panel;
use reentry_fixtures::truth::SimConfig;
use reentry_kinematics::frames::Kuka;
use reentry_metrology::geometry::stats::f_quantile;
use reentry_station::cell::{Cell, CompensationMethod};
use reentry_station::measure::MeasureError;
use reentry_station::workflow::journal::Journal;
use reentry_station::workflow::run::{
    Devices, Frames, Instruments, Plausibility, StageOptions, TOOL_TOLERANCE_MM, ToolAction,
    ValidateRun, journal_path, measurements_path, run_calibrate, run_compensate, run_validate,
};
use reentry_station::workflow::{Progress, Silent, WorkflowError};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

/// The built-in cell pointed at a running mock.
fn cell_for(mock: &MockHandle) -> Result<(Cell, PathBuf)> {
    let mut cell = panel::builtin_cell()?;
    let file = cell.dir.join("cell.toml");
    mock.point_cell(&mut cell);
    Ok((cell, file))
}

fn opts(file: &Path, fresh: bool) -> StageOptions {
    StageOptions {
        cell_file: file.to_path_buf(),
        fresh,
    }
}

/// An arm without kinematic errors (repeatability and instrument noise stay): the only
/// cell in which the correction the compensation should find is exactly defined — with
/// kinematic errors, ΔT also absorbs the arm's local error at the reference holes, which
/// is what makes the compensated holes accurate but is no rigid truth.
fn ideal_arm(seed: u64) -> SimConfig {
    SimConfig {
        link_translation_sigma_mm: 0.0,
        link_rotation_sigma_deg: 0.0,
        joint_offset_sigma_deg: 0.0,
        target_mean_error_mm: None,
        ..SimConfig::with_seed(seed)
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn whole_workflow_recovers_the_correction_within_its_uncertainty() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let mut cell = panel::builtin_cell()?;
    let file = cell.dir.join("cell.toml");
    let station = dir.path().join("station.json");
    let reentry = dir.path().join("reentry.json");
    let seq = Sequence {
        cell_path: &file,
        station_path: &station,
        reentry_path: &reentry,
        poses: 10,
        validation_seed: 5,
        reentry_seed: 11,
    };
    let run = station_sequence(
        &mut cell,
        &ideal_arm(3),
        MockOptions::default(),
        &seq,
        &Silent,
    )
    .await?;
    assert!(station.exists());
    assert!(
        !journal_path(&station, "calibrate").exists(),
        "journal retired"
    );
    assert!(
        measurements_path(&station, "calibrate").exists(),
        "raw data kept"
    );
    let initial = run.station.validation.context("validation")?;
    assert_eq!(initial.errors_mm.len(), 10);
    let (before, c, after) = (run.uncompensated, run.compensation, run.compensated);

    // The truth the compensation must find, given the station as calibrated: the product
    // in the current base, relative to the calibrated B_T_P.
    let b_t_p = s_product_in_base(&station)?;
    let needed = run.truth.product_in_current_base() * b_t_p.inverse();
    let est = c.correction;
    let dr = (needed.rotation * est.rotation.inverse()).scaled_axis();
    let dt = needed.translation.vector - est.translation.vector;
    let delta = Vector6::new(dr.x, dr.y, dr.z, dt.x, dt.y, dt.z);
    let cov: Matrix6<f64> = c.fit.covariance;
    let m2 = delta.dot(&(cov.try_inverse().context("covariance is singular")? * delta));
    // σ is estimated from the residuals (3n − 6 degrees of freedom), so m²/6 ~ F(6, 3n − 6).
    let bound = 6.0 * f_quantile(6.0, c.fit.dof as f64, 0.999);
    eprintln!(
        "ΔT error: rotation {:.2e} rad, translation {:.4} mm; σ {:.4} mm; Mahalanobis² {m2:.2} (bound {bound:.2})",
        dr.norm(),
        dt.norm(),
        c.fit.sigma_mm
    );
    assert!(
        m2 < bound,
        "ΔT off the truth by {m2:.2} (Mahalanobis²), 99.9 % bound {bound:.2}: {delta:?}"
    );
    // The re-entry was real and the compensation removed it.
    assert!(before.error_mm.mean > 1.0, "{:?}", before.error_mm);
    assert!(after.error_mm.max < 0.2, "{:?}", after.error_mm);
    let file = reentry_station::station::ReentryFile::load(&reentry)?;
    assert_eq!(file.validation.map(|v| v.errors_mm), Some(after.errors_mm));
    assert!(file.removed.is_empty(), "{:?}", file.removed);
    // The controller had the cell's tool: checked, never written.
    let tool = run.tool.context("tool not checked")?;
    assert_eq!(tool.action, ToolAction::Verified);
    assert!(tool.difference_mm < 1e-4, "{tool:?}");
    assert_eq!(run.eki.tool_writes, 0);
    Ok(())
}

/// Every Cartesian target is planned in the home pose's arm configuration, the one a
/// drilling program keeps after `PTP XHOME`: over validation seeds 101–110 every reading
/// at a validation pose and at a reference-hole scan was taken at joints with the home's
/// Status (the mock logs the programmed joints of each reading), and station.json records
/// it. The same poses solved nearest to home without the restriction are not all in it
/// (the seeds do exercise the two wrist branches).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_validation_pose_and_scan_is_in_the_home_configuration() -> Result<()> {
    use reentry_station::workflow::Arm;
    let dir = tempfile::tempdir()?;
    let mock = MockController::start(
        &panel::builtin_cell()?,
        &SimConfig::with_seed(1),
        MockOptions::default(),
    )
    .await?;
    let (cell, file) = cell_for(&mock)?;
    let arm = Arm::of_cell(&cell)?;
    let home = arm.status();
    let station = dir.path().join("station.json");
    let o = opts(&file, false);
    let mut dev = Devices::connect(&cell, Instruments::BOTH).await?;
    let s = run_calibrate(&cell, &o, &station, 50, 101, &mut dev, &Silent).await?;
    assert_eq!(s.validation.context("validation")?.arm_status, Some(home));
    for seed in 102..=110 {
        let v = run_validate(
            &cell,
            &o,
            &station,
            &ValidateRun {
                frames: &Frames::Station,
                label: &format!("seed{seed}"),
                poses: 50,
                seed,
            },
            &mut dev,
            &Silent,
        )
        .await?;
        assert_eq!(v.arm_status, Some(home));
    }
    let (mut poses, mut scans, mut tcps, mut other_nearest) = (0, 0, 0, 0);
    for (name, q) in mock.readings() {
        let (status, _) = arm.robot.status_turn(&q);
        assert_eq!(status, home, "{name} read at {q:?}, Status {status}");
        if name.starts_with('V') {
            poses += 1;
            let nearest = arm.robot.ik_nearest(&arm.robot.fk(&q), &arm.home)?;
            other_nearest += usize::from(nearest.status != home);
        } else if name.starts_with("TCP_") {
            // Method `tracked`: the tracker reads the TCP at each rehearsal scan pose.
            tcps += 1;
        } else if !name.starts_with('A') {
            scans += 1;
        }
    }
    assert_eq!((poses, scans, tcps), (500, 6, 6));
    eprintln!("{other_nearest} of {poses} poses solved nearest to home leave Status {home}");
    assert!(other_nearest > 0);
    // A home pose in another configuration (wrist flipped) no longer matches the
    // station's validation: refused before anything moves.
    let mut flipped = cell.clone();
    flipped.calibration.home[4] = -90.0;
    let before = mock.eki_stats().motions;
    let e = run_validate(
        &flipped,
        &o,
        &station,
        &ValidateRun {
            frames: &Frames::Station,
            label: "flipped",
            poses: 50,
            seed: 101,
        },
        &mut dev,
        &Silent,
    )
    .await
    .expect_err("another configuration")
    .to_string();
    assert!(
        e.contains("validated in arm configuration Status 2") && e.contains("has Status 6"),
        "{e}"
    );
    assert_eq!(mock.eki_stats().motions, before);
    drop(dev);
    mock.shutdown().await;
    Ok(())
}

fn s_product_in_base(station: &Path) -> Result<reentry_kinematics::frames::Transform> {
    let s = reentry_station::station::StationFile::load(station)?;
    Ok(s.product_in_base(station)?)
}

/// Calibrate (2 validation poses) against a fresh mock with a fixed noise seed, with an
/// optional EKI drop after `drop_after` messages; returns the journalled measurements and
/// the mock's EKI counters.
async fn calibrate_with_drop(
    drop_after: Option<(u32, bool)>,
) -> Result<(
    Vec<reentry_station::workflow::journal::Record>,
    reentry_fixtures::mock::EkiStats,
    reentry_station::eki::LinkStats,
)> {
    let dir = tempfile::tempdir()?;
    let mo = MockOptions {
        noise_seed: Some(99),
        ..MockOptions::default()
    };
    let mock = MockController::start(&panel::builtin_cell()?, &SimConfig::with_seed(4), mo).await?;
    let (mut cell, file) = cell_for(&mock)?;
    // Tracker only (no scanner, no rehearsal): the CAD method.
    cell.compensation.method = CompensationMethod::Cad;
    if let Some((after, lose_ack)) = drop_after {
        mock.faults().drop_eki_after(after, lose_ack);
    }
    let station = dir.path().join("station.json");
    let mut dev = Devices::connect(&cell, Instruments::TRACKER).await?;
    run_calibrate(
        &cell,
        &opts(&file, false),
        &station,
        2,
        5,
        &mut dev,
        &Silent,
    )
    .await?;
    let records = Journal::open(
        &measurements_path(&station, "calibrate"),
        &journal_run(&station)?,
    )?
    .records()
    .to_vec();
    let link = dev.link.stats();
    drop(dev);
    let stats = mock.eki_stats();
    mock.shutdown().await;
    Ok((records, stats, link))
}

/// The run name in a journal's header line.
fn journal_run(station: &Path) -> Result<String> {
    let text = std::fs::read_to_string(measurements_path(station, "calibrate"))?;
    let first = text.lines().next().context("empty journal")?;
    let v: serde_json::Value = serde_json::from_str(first)?;
    Ok(v["run"].as_str().context("no run")?.to_string())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_eki_drop_in_a_sweep_loses_and_repeats_nothing() -> Result<()> {
    let (clean, clean_stats, clean_link) = calibrate_with_drop(None).await?;
    assert_eq!(clean_link.reconnects, 0);
    // Messages: LAST, GET_POSE (the tool check), PTP_AXIS home, then the A1 sweep: the
    // 8th message is the 5th A1 stop. Once with the command lost, once with its Ack lost.
    for lose_ack in [false, true] {
        let (got, stats, link) = calibrate_with_drop(Some((8, lose_ack))).await?;
        assert_eq!(link.reconnects, 1, "lose_ack {lose_ack}: {link:?}");
        assert_eq!(stats.dropped, 1);
        assert_eq!(stats.stale, 0, "nothing sent twice");
        assert_eq!(
            stats.motions, clean_stats.motions,
            "every motion exactly once"
        );
        if lose_ack {
            assert_eq!((link.recovered_by_last, link.resent), (1, 0));
        } else {
            assert_eq!((link.recovered_by_last, link.resent), (0, 1));
        }
        // Same noise seed, same motions in the same order: the arm arrived at every stop
        // exactly as often, so every reading is bit-identical to the run without a drop.
        assert_eq!(got, clean, "lose_ack {lose_ack}");
    }
    Ok(())
}

/// Records the steps and breaks the beam (3 failures: more than the retries) right
/// after the measurement named `at`.
struct BreakAfter {
    faults: Faults,
    at: &'static str,
    steps: Mutex<Vec<(String, bool)>>,
}

impl Progress for BreakAfter {
    fn begin(&self, _: &str, _: usize) {}
    fn step(&self, name: &str, resumed: bool) {
        self.steps
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push((name.to_string(), resumed));
        if name == self.at {
            self.faults.break_beam(3);
        }
    }
    fn end(&self) {}
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_beam_break_is_retried_then_reported_and_the_run_resumes() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let mock = MockController::start(
        &panel::builtin_cell()?,
        &SimConfig::with_seed(5),
        MockOptions::default(),
    )
    .await?;
    let (mut cell, file) = cell_for(&mock)?;
    assert_eq!(cell.tracker.retries, 3);
    // Tracker only (no scanner, no rehearsal): the CAD method.
    cell.compensation.method = CompensationMethod::Cad;
    let mut dev = Devices::connect(&cell, Instruments::TRACKER).await?;

    // Two breaks: the third attempt succeeds and the journal records the failures.
    let station = dir.path().join("station.json");
    mock.faults().break_beam(2);
    let m0 = mock.eki_stats().motions;
    run_calibrate(
        &cell,
        &opts(&file, false),
        &station,
        0,
        5,
        &mut dev,
        &Silent,
    )
    .await?;
    let full_run_motions = mock.eki_stats().motions - m0;
    let text = std::fs::read_to_string(measurements_path(&station, "calibrate"))?;
    let first: serde_json::Value = serde_json::from_str(text.lines().nth(1).context("no record")?)?;
    assert_eq!(first["name"], "A1_00");
    assert_eq!(first["failures"], 2);

    // Three breaks after the sixth A1 stop: reported, with what was measured kept.
    let station2 = dir.path().join("again.json");
    let progress = BreakAfter {
        faults: mock.faults(),
        at: "A1_05",
        steps: Mutex::new(vec![]),
    };
    let e = run_calibrate(
        &cell,
        &opts(&file, false),
        &station2,
        0,
        5,
        &mut dev,
        &progress,
    )
    .await
    .err()
    .context("a run with three beam breaks in a row succeeded")?;
    assert!(
        matches!(e, WorkflowError::Measure(MeasureError::Failed { .. })),
        "{e}"
    );
    assert!(e.to_string().contains("beam break"), "{e}");
    assert!(e.to_string().contains("A1_06"), "{e}");
    assert!(!station2.exists(), "no result written");
    let journal = journal_path(&station2, "calibrate");
    let kept = std::fs::read_to_string(&journal)?;
    assert_eq!(
        kept.lines().count(),
        1 + 6,
        "header and the six stops measured"
    );

    // The beam is back: the run resumes from the journal, skipping the six stops (no
    // motion, no measurement), and completes with the same readings.
    let progress = BreakAfter {
        faults: mock.faults(),
        at: "never",
        steps: Mutex::new(vec![]),
    };
    let m1 = mock.eki_stats().motions;
    let s = run_calibrate(
        &cell,
        &opts(&file, false),
        &station2,
        0,
        5,
        &mut dev,
        &progress,
    )
    .await?;
    assert_eq!(mock.eki_stats().motions - m1, full_run_motions - 6);
    let steps = progress.steps.into_inner().unwrap_or_default();
    let resumed: Vec<&str> = steps
        .iter()
        .filter(|(_, r)| *r)
        .map(|(n, _)| n.as_str())
        .collect();
    assert_eq!(
        resumed,
        ["A1_00", "A1_01", "A1_02", "A1_03", "A1_04", "A1_05"]
    );
    let done = std::fs::read_to_string(measurements_path(&station2, "calibrate"))?;
    assert!(
        done.starts_with(&kept),
        "the resumed journal continues the kept one"
    );
    assert_eq!(s.product_residuals.len(), 10);
    drop(dev);
    mock.shutdown().await;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_implausible_correction_is_refused_unless_forced() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let mock = MockController::start(
        &panel::builtin_cell()?,
        &SimConfig::with_seed(6),
        MockOptions::default(),
    )
    .await?;
    let (mut cell, file) = cell_for(&mock)?;
    let station = dir.path().join("station.json");
    let reentry = dir.path().join("reentry.json");
    let mut dev = Devices::connect(&cell, Instruments::BOTH).await?;
    run_calibrate(
        &cell,
        &opts(&file, false),
        &station,
        0,
        5,
        &mut dev,
        &Silent,
    )
    .await?;
    mock.reenter(1);
    let moved = mock.correction().translation.vector.norm();
    assert!(moved >= 1.0, "the re-entry model moves ≥ 1 mm, got {moved}");
    cell.compensation.max_translation_mm = 0.5;
    let e = run_compensate(
        &cell,
        &opts(&file, false),
        &station,
        &reentry,
        Plausibility::Enforce,
        &mut dev,
        &Silent,
    )
    .await
    .err()
    .context("a 1–5 mm correction passed a 0.5 mm limit")?;
    assert!(matches!(e, WorkflowError::Implausible { .. }), "{e}");
    assert!(!reentry.exists(), "nothing written");
    // Scans two hours old are not resumed: the platform may have moved since.
    let journal = journal_path(&reentry, "compensate");
    let set_age = |secs: u64| -> Result<()> {
        let f = std::fs::File::options().append(true).open(&journal)?;
        f.set_modified(std::time::SystemTime::now() - std::time::Duration::from_secs(secs))?;
        Ok(())
    };
    set_age(7200)?;
    let e = run_compensate(
        &cell,
        &opts(&file, false),
        &station,
        &reentry,
        Plausibility::Override,
        &mut dev,
        &Silent,
    )
    .await
    .err()
    .context("stale scans were resumed")?;
    assert!(e.to_string().contains("may have moved"), "{e}");
    set_age(0)?;
    // Forced: the scans come from the journal (no motion but the home move), the file
    // says it was forced.
    let m0 = mock.eki_stats().motions;
    let c = run_compensate(
        &cell,
        &opts(&file, false),
        &station,
        &reentry,
        Plausibility::Override,
        &mut dev,
        &Silent,
    )
    .await?;
    assert_eq!(
        mock.eki_stats().motions - m0,
        2,
        "home, and home again at the end"
    );
    assert!(c.file.forced);
    assert!(reentry_station::station::ReentryFile::load(&reentry)?.forced);
    drop(dev);
    mock.shutdown().await;
    Ok(())
}

/// The controller's TOOL_DATA[1] is the cell's tool moved 0.4 mm along the flange's Y and
/// turned 0.05° (a tool taught elsewhere, or a cell file out of date).
fn taught_elsewhere(cell: &Cell) -> Kuka {
    Kuka {
        y: cell.tool.y + 0.4,
        a: cell.tool.a + 0.05,
        ..cell.tool
    }
}

/// A controller whose tool differs: refused before any motion unless the cell allows the
/// write; allowed, the tool is written once per run, read back and reported, and a later
/// stage (or run) only checks it. Both EKI endpoints: the Rust server and the generated
/// KRL server in the interpreter (whose GET_POSE and SET_TOOL the check goes through).
async fn tool_check(endpoint: EkiEndpoint) -> Result<()> {
    let dir = tempfile::tempdir()?;
    let builtin = panel::builtin_cell()?;
    let taught = taught_elsewhere(&builtin);
    let mo = MockOptions {
        taught_tool: Some(taught),
        eki_endpoint: endpoint,
        ..MockOptions::default()
    };
    let mock = MockController::start(&builtin, &SimConfig::with_seed(7), mo).await?;
    let (mut cell, file) = cell_for(&mock)?;
    assert!(!cell.controller.set_tool, "the default must not write");
    // Tracker only (no scanner, no rehearsal): the CAD method.
    cell.compensation.method = CompensationMethod::Cad;
    let station = dir.path().join("station.json");
    let mut dev = Devices::connect(&cell, Instruments::TRACKER).await?;
    // (The KRL server's own start-up motion, `PTP $AXIS_ACT`, is over once the link's
    // first LAST has been answered.)
    let m0 = mock.eki_stats().motions;
    let e = run_calibrate(
        &cell,
        &opts(&file, false),
        &station,
        2,
        5,
        &mut dev,
        &Silent,
    )
    .await
    .err()
    .context("calibrated with the wrong tool on the controller")?;
    let msg = e.to_string();
    assert!(matches!(e, WorkflowError::Config(_)), "{msg}");
    assert!(
        msg.contains("TOOL_DATA[1]") && msg.contains("set_tool"),
        "{msg}"
    );
    assert!(msg.contains("0.400 mm"), "{msg}");
    assert_eq!(mock.eki_stats().motions, m0, "refused before moving");
    assert_eq!(mock.eki_stats().tool_writes, 0, "{endpoint:?}");
    assert!(!station.exists());
    assert!(
        !journal_path(&station, "calibrate").exists(),
        "no journal left"
    );
    assert!(dev.tool_report().is_none());

    // Allowed (same connection: the KRL server serves one client at a time).
    cell.controller.set_tool = true;
    run_calibrate(
        &cell,
        &opts(&file, false),
        &station,
        2,
        5,
        &mut dev,
        &Silent,
    )
    .await?;
    let report = dev.tool_report().context("tool not checked")?.clone();
    assert_eq!(report.action, ToolAction::Written);
    assert_eq!(report.tool, 1);
    // What the controller had: read back through GET_POSE with the nominal model.
    let had = taught.to_transform().translation.vector;
    let got = report.controller.to_transform().translation.vector;
    assert!((had - got).norm() < TOOL_TOLERANCE_MM / 10.0, "{report:?}");
    assert!((report.difference_mm - 0.4).abs() < 0.01, "{report:?}");
    assert!((report.difference_deg - 0.05).abs() < 1e-3, "{report:?}");
    assert!(report.summary().contains("written"), "{}", report.summary());
    assert_eq!(mock.eki_stats().tool_writes, 1);
    if endpoint == EkiEndpoint::Rust {
        let now = mock.controller().tools[1];
        let want = cell.tool.to_transform();
        assert!((now.translation.vector - want.translation.vector).norm() < 1e-6);
    }
    // The next stage checks again, finds the cell's tool and writes nothing; the run's
    // report keeps the write.
    let arm = reentry_station::workflow::Arm::of_cell(&cell)?;
    let again = dev.ensure_tool(&cell, &arm).await?;
    assert_eq!(again.action, ToolAction::Verified, "{again:?}");
    assert!(again.difference_mm < 1e-3, "{again:?}");
    run_validate(
        &cell,
        &opts(&file, false),
        &station,
        &ValidateRun {
            frames: &Frames::Station,
            label: "again",
            poses: 2,
            seed: 5,
        },
        &mut dev,
        &Silent,
    )
    .await?;
    assert_eq!(mock.eki_stats().tool_writes, 1, "written once");
    let report = dev.tool_report().context("tool not checked")?;
    assert_eq!(report.action, ToolAction::Written, "{report:?}");
    drop(dev);
    mock.shutdown().await;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_different_tool_on_the_controller_is_refused_or_written_once() -> Result<()> {
    tool_check(EkiEndpoint::Rust).await
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_krl_server_reports_and_takes_the_tool() -> Result<()> {
    tool_check(EkiEndpoint::Krl).await
}

/// A controller whose kinematic model is not the adapter's nominal one (an "absolutely
/// accurate" robot with identified dimensions, here up to 0.8 mm off the data sheet) has
/// its tool checked all the same: the two GET_POSEs (tool 0 and `controller.tool`) compare
/// flange and TCP in the controller's own model. A tool taught elsewhere is refused, then
/// written (with `controller.set_tool`) and verified. Read back against the nominal model
/// of the reported axes instead, the flange alone would be off by the models' difference.
async fn tool_check_other_model(endpoint: EkiEndpoint) -> Result<()> {
    use reentry_kinematics::robot::{Geometry, RobotModel};
    use reentry_station::workflow::Arm;
    let builtin = panel::builtin_cell()?;
    let model = RobotModel {
        geometry: Geometry {
            upper_arm: Geometry::KR500_R2830.upper_arm + 0.8,
            forearm: Geometry::KR500_R2830.forearm - 0.5,
            a2_height: Geometry::KR500_R2830.a2_height + 0.3,
            ..Geometry::KR500_R2830
        },
        ..RobotModel::kr500_r2830()
    };
    let mo = MockOptions {
        taught_tool: Some(taught_elsewhere(&builtin)),
        controller_model: Some(model),
        eki_endpoint: endpoint,
        ..MockOptions::default()
    };
    let mock = MockController::start(&builtin, &SimConfig::with_seed(7), mo).await?;
    let (mut cell, _) = cell_for(&mock)?;
    let arm = Arm::of_cell(&cell)?;
    let q = mock.joints();
    let models_apart = (arm.robot.fk(&q).inverse() * model.fk(&q))
        .translation
        .vector
        .norm();
    assert!(models_apart > 0.5, "{models_apart} mm");
    let mut dev = Devices::connect(&cell, Instruments::NONE).await?;
    let e = dev
        .ensure_tool(&cell, &arm)
        .await
        .err()
        .context("accepted")?;
    assert!(e.to_string().contains("0.400 mm"), "{e}");
    cell.controller.set_tool = true;
    let written = dev.ensure_tool(&cell, &arm).await?;
    assert_eq!(written.action, ToolAction::Written, "{written:?}");
    assert!((written.difference_mm - 0.4).abs() < 0.01, "{written:?}");
    assert!((written.difference_deg - 0.05).abs() < 1e-3, "{written:?}");
    let again = dev.ensure_tool(&cell, &arm).await?;
    assert_eq!(again.action, ToolAction::Verified, "{again:?}");
    assert!(again.difference_mm < 1e-3, "{again:?}");
    assert!(again.difference_deg < 1e-4, "{again:?}");
    assert_eq!(mock.eki_stats().tool_writes, 1);
    drop(dev);
    mock.shutdown().await;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_tool_check_holds_for_a_controller_with_another_model() -> Result<()> {
    tool_check_other_model(EkiEndpoint::Rust).await?;
    tool_check_other_model(EkiEndpoint::Krl).await
}

/// The paper profile with every error that makes the re-entry correction not a rigid
/// truth turned off: the arm's pose-dependent errors (kinematics, gravity, backlash,
/// thermal growth) — which ΔT partly absorbs — and the reflector/drill-TCP offset, which
/// the tracker cannot tell from the TCP. What stays is what separates the methods: the
/// scanner's hand-eye error (0.18 mm + 0.03° per axis), its noise and per-hole biases,
/// the reference holes' position against CAD, the features' tolerance, the hole adapter,
/// the repeatability and the tracker's noise.
fn rigid_paper(seed: u64) -> SimConfig {
    SimConfig {
        link_translation_sigma_mm: 0.0,
        link_rotation_sigma_deg: 0.0,
        joint_offset_sigma_deg: 0.0,
        target_mean_error_mm: None,
        payload_kg: 0.0,
        joint_compliance_urad_per_knm: [0.0; 6],
        backlash_deg: [0.0; 6],
        thermal_arm_sigma_k: 0.0,
        thermal_part_sigma_k: 0.0,
        reflector_offset_sigma_mm: 0.0,
        ..SimConfig::paper(seed)
    }
}

/// One demo sequence (10 validation poses) on `rigid_paper(8)` with the given method.
async fn sequence_with(
    method: CompensationMethod,
    dir: &Path,
) -> Result<(reentry_fixtures::demo::SequenceRun, PathBuf)> {
    let mut cell = panel::builtin_cell()?;
    cell.compensation.method = method;
    let file = cell.dir.join("cell.toml");
    let station = dir.join(format!("{method}.station.json"));
    let reentry = dir.join(format!("{method}.reentry.json"));
    let seq = Sequence {
        cell_path: &file,
        station_path: &station,
        reentry_path: &reentry,
        poses: 10,
        validation_seed: 5,
        reentry_seed: 11,
    };
    let run = station_sequence(
        &mut cell,
        &rigid_paper(8),
        MockOptions::default(),
        &seq,
        &Silent,
    )
    .await?;
    Ok((run, station))
}

/// The error of the product frame a compensation gives in the current base, at every work
/// hole: ‖ΔT·B_T_P·P_j − where hole j must be now‖ (the truth), mm — the drilling error
/// but for the arm's own error at the hole. (mean, max).
fn frame_error_at_work_holes(
    run: &reentry_fixtures::demo::SequenceRun,
    station: &Path,
) -> Result<(f64, f64)> {
    let cell = panel::builtin_cell()?;
    let holes =
        reentry_metrology::points::read_holes(&cell.resolve(&cell.compensation.work_holes))?;
    let frame = run.compensation.correction * s_product_in_base(station)?;
    let e: Vec<f64> = holes
        .iter()
        .map(|h| {
            ((frame * nalgebra::Point3::from(h.p)).coords - run.truth.hole_in_current_base(&h.p))
                .norm()
        })
        .collect();
    let mean = e.iter().sum::<f64>() / e.len() as f64;
    Ok((mean, e.iter().copied().fold(0.0, f64::max)))
}

/// The workflow's default method over the mock: calibrate measures the reference holes
/// through a hole adapter and the TCP at each rehearsal scan, records `tracked` with the
/// hand-eye offset in station.json, and compensate (the station's method) recovers the
/// true ΔT within its uncertainty — the fit's covariance (σ from the residuals) plus the
/// hand-eye offset's standard error (from the scatter of its per-scan estimates) — and
/// gives a better product frame than the CAD fit on the same seed.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tracked_is_the_default_and_beats_the_cad_fit() -> Result<()> {
    let dir = tempfile::tempdir()?;
    assert_eq!(
        panel::builtin_cell()?.compensation.method,
        CompensationMethod::Tracked
    );
    let (tracked, station_t) = sequence_with(CompensationMethod::Tracked, dir.path()).await?;
    let (cad, station_c) = sequence_with(CompensationMethod::Cad, dir.path()).await?;

    // station.json records the method and what it needs; reentry.json the method used.
    let st = reentry_station::station::StationFile::load(&station_t)?;
    assert_eq!(st.method, CompensationMethod::Tracked);
    let t = st.tracked.as_ref().context("no tracked section")?;
    let names: Vec<&str> = t.holes.iter().map(|h| h.name.as_str()).collect();
    assert_eq!(names, ["R1", "R2", "R3", "R4", "R5", "R6"]);
    assert!(
        t.holes
            .iter()
            .all(|h| h.source == reentry_station::station::HoleSource::HoleAdapter)
    );
    assert_eq!(t.hand_eye.scans, 6);
    assert_eq!(
        tracked.compensation.file.method,
        CompensationMethod::Tracked
    );
    assert_eq!(
        reentry_station::station::StationFile::load(&station_c)?.method,
        CompensationMethod::Cad
    );
    assert_eq!(cad.compensation.file.method, CompensationMethod::Cad);
    // Every hole-adapter and TCP reading is journalled.
    let journal = std::fs::read_to_string(measurements_path(&station_t, "calibrate"))?;
    let stage = |s: &str| journal.matches(&format!("\"stage\":\"{s}\"")).count();
    assert_eq!((stage("holes"), stage("rehearsal_tcp")), (6, 6));

    // The hand-eye offset against the truth: the scanner frame's error H seen at the
    // stand-off, H⁻¹·x − x with x the hole at the stand-off on the tool's X axis.
    let n = t.hand_eye.scans as f64;
    let se = t.hand_eye.rms_mm / (3.0 * (n - 1.0)).sqrt();
    let x = nalgebra::Point3::new(
        panel::builtin_cell()?.compensation.scan_standoff_mm,
        0.0,
        0.0,
    );
    let he_true = (tracked.truth.hand_eye().inverse() * x).coords - x.coords;
    let he = Vector3::from(t.hand_eye.offset_mm);
    // χ²(3) 99.9 % = 16.27.
    assert!(
        (he - he_true).norm() < 16.27f64.sqrt() * se,
        "hand-eye {he:?} against {he_true:?} (se {se:.4} mm)"
    );
    assert!(he_true.norm() > 10.0 * se, "the hand-eye error is real");

    // ΔT against the truth the tracked fit estimates: the current base relative to the
    // calibrated one, inv(M_T_B')·M̂_T_B.
    let c = &tracked.compensation;
    let m_t_b_hat = st.base_in_tracker(&station_t)?;
    let truth_dt = tracked.truth.current_base_in_tracker().inverse() * m_t_b_hat;
    let est = c.correction;
    let dr = (truth_dt.rotation * est.rotation.inverse()).scaled_axis();
    let dt = truth_dt.translation.vector - est.translation.vector;
    let delta = Vector6::new(dr.x, dr.y, dr.z, dt.x, dt.y, dt.z);
    let mut cov: Matrix6<f64> = c.fit.covariance;
    for i in 3..6 {
        cov[(i, i)] += se * se;
    }
    let m2 = delta.dot(&(cov.try_inverse().context("covariance is singular")? * delta));
    let bound = 6.0 * f_quantile(6.0, c.fit.dof as f64, 0.999);
    eprintln!(
        "tracked ΔT error: rotation {:.2e} rad, translation {:.4} mm; σ {:.4} mm; hand-eye se {se:.4} mm; Mahalanobis² {m2:.2} (bound {bound:.2})",
        dr.norm(),
        dt.norm(),
        c.fit.sigma_mm
    );
    assert!(m2 < bound, "ΔT off the truth: {delta:?}");

    // Better than the CAD fit of the same cell and seed: the product frame at the work
    // holes, and the eq. 23 validation.
    let (tm, tx) = frame_error_at_work_holes(&tracked, &station_t)?;
    let (cm, cx) = frame_error_at_work_holes(&cad, &station_c)?;
    eprintln!(
        "product frame error at the work holes: tracked mean {tm:.4} max {tx:.4} mm, cad mean {cm:.4} max {cx:.4} mm; eq. 23 mean tracked {:.4} cad {:.4}",
        tracked.compensated.error_mm.mean, cad.compensated.error_mm.mean
    );
    assert!(tx < cm, "tracked max {tx} mm, cad mean {cm} mm");
    assert!(
        tracked.compensated.error_mm.mean < cad.compensated.error_mm.mean,
        "{:?} {:?}",
        tracked.compensated.error_mm,
        cad.compensated.error_mm
    );
    // The third method runs over the workflow too: the rehearsal readings to the readings
    // now; it removes the re-entry (the uncompensated error is mm).
    let (diff, station_d) = sequence_with(CompensationMethod::Differential, dir.path()).await?;
    let sd = reentry_station::station::StationFile::load(&station_d)?;
    assert_eq!(sd.method, CompensationMethod::Differential);
    assert!(sd.tracked.is_none());
    assert_eq!(
        diff.compensation.file.method,
        CompensationMethod::Differential
    );
    assert!(
        diff.compensated.error_mm.max < diff.uncompensated.error_mm.mean / 4.0,
        "{:?} {:?}",
        diff.compensated.error_mm,
        diff.uncompensated.error_mm
    );
    Ok(())
}

/// Method `tracked`'s readings are journalled like the others: a beam break (three in a
/// row, more than the retries) at the tracker's TCP reading of the fourth rehearsal scan
/// stops the calibration; the next run resumes every reading taken (the rehearsal's first
/// three scan poses are neither visited nor measured again) and completes the hole-adapter
/// stage.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_interrupted_tracked_calibration_resumes() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let mock = MockController::start(
        &panel::builtin_cell()?,
        &SimConfig::paper(9),
        MockOptions::default(),
    )
    .await?;
    let (cell, file) = cell_for(&mock)?;
    assert_eq!(cell.compensation.method, CompensationMethod::Tracked);
    let mut dev = Devices::connect(&cell, Instruments::BOTH).await?;
    let station = dir.path().join("station.json");
    let progress = BreakAfter {
        faults: mock.faults(),
        at: "R3",
        steps: Mutex::new(vec![]),
    };
    let e = run_calibrate(
        &cell,
        &opts(&file, false),
        &station,
        2,
        5,
        &mut dev,
        &progress,
    )
    .await
    .err()
    .context("a run with three beam breaks in a row succeeded")?;
    assert!(e.to_string().contains("TCP_R4"), "{e}");
    assert!(!station.exists(), "no result written");
    let kept = std::fs::read_to_string(journal_path(&station, "calibrate"))?;
    assert_eq!(kept.matches("\"stage\":\"rehearsal_tcp\"").count(), 3);
    assert_eq!(kept.matches("\"stage\":\"rehearsal\"").count(), 3);

    let progress = BreakAfter {
        faults: mock.faults(),
        at: "never",
        steps: Mutex::new(vec![]),
    };
    let m0 = mock.eki_stats().motions;
    let s = run_calibrate(
        &cell,
        &opts(&file, false),
        &station,
        2,
        5,
        &mut dev,
        &progress,
    )
    .await?;
    // Resumed: no sweep stop, validation pose or first three scan poses visited again —
    // only home before and after each of the four plans that move (the A1 sweep, the A2
    // sweep, the validation, the rehearsal) and R4–R6.
    let steps = progress.steps.into_inner().unwrap_or_default();
    let fresh: Vec<&str> = steps
        .iter()
        .filter(|(_, r)| !*r)
        .map(|(n, _)| n.as_str())
        .collect();
    assert_eq!(
        fresh,
        ["R4", "R5", "R6", "R1", "R2", "R3", "R4", "R5", "R6"],
        "the rehearsal from R4, then every hole adapter"
    );
    assert_eq!(mock.eki_stats().motions - m0, 2 * 4 + 3, "{steps:?}");
    assert_eq!(s.method, CompensationMethod::Tracked);
    let t = s.tracked.context("tracked")?;
    assert_eq!((t.holes.len(), t.hand_eye.scans), (6, 6));
    // The resumed readings are the journalled ones.
    let r1 = kept
        .lines()
        .find(|l| l.contains("\"stage\":\"rehearsal\"") && l.contains("\"name\":\"R1\""))
        .context("R1")?;
    let r1: serde_json::Value = serde_json::from_str(r1)?;
    let pose: Kuka = serde_json::from_value(r1["pose"].clone())?;
    let p: [f64; 3] = serde_json::from_value(r1["p"].clone())?;
    let q = pose.to_transform() * nalgebra::Point3::from(p);
    let stored = s.rehearsal.context("rehearsal")?.scans[0].q;
    assert_eq!(stored, [q.x, q.y, q.z]);
    drop(dev);
    mock.shutdown().await;
    Ok(())
}
