//! `reentry stream`'s core against the mock controller's RSI client over real loopback UDP:
//! a drilling path run with RSI on lands the TCP on the true holes within the
//! compensation's predicted accuracy; with 5 % datagram loss in both directions no
//! correction passes the limits (the mock enforces them and would stop RSI); a killed
//! adapter makes the mock stop RSI at its Timeout; a silent controller is detected within
//! the link timeout.
//!
//! Every wait is bounded (tokio timeouts) and event-driven (the mock's RSI status watch):
//! no sleeps.

use anyhow::{Context, Result, bail};
use nalgebra::Point3;
use protocols::rsi::config::RsiConfig;
use reentry_fixtures::mock::{
    MockController, MockHandle, MockOptions, RsiLimits, RsiSettings, RsiStatus, RsiStop,
};
use reentry_fixtures::panel;
use reentry_fixtures::truth::SimConfig;
use reentry_kinematics::frames::{Kuka, Transform};
use reentry_kinematics::robot::RobotModel;
use reentry_metrology::geometry::stats::{chi2_quantile, f_quantile};
use reentry_metrology::points::read_holes;
use reentry_station::cell::Cell;
use reentry_station::workflow::Silent;
use reentry_station::workflow::run::{
    Devices, Instruments, Plausibility, StageOptions, run_calibrate, run_compensate,
};
use reentry_stream::correction::korr_for;
use reentry_stream::{
    Control, EndReason, Mode, Report, Settings, Streamer, Target, bind, run_blocking, run_tokio,
};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::watch;
use tokio::time::timeout;

/// Longest any wait in these tests may take before it counts as a failure.
const BOUND: Duration = Duration::from_secs(20);

/// The built-in cell pointed at a running mock; correction steps 5× the defaults so that
/// the ramps are short (the mock's own step limits are 1 mm / 0.1°).
fn cell_for(mock: &MockHandle) -> Result<(Cell, PathBuf)> {
    let mut cell = panel::builtin_cell()?;
    let file = cell.dir.join("cell.toml");
    mock.point_cell(&mut cell);
    cell.rsi.max_step_mm = 0.1;
    cell.rsi.max_step_deg = 0.005;
    // A loaded 2-core test machine may stall a thread for tens of ms.
    cell.rsi.link_timeout_ms = 1000;
    Ok((cell, file))
}

/// An arm without kinematic errors and without repeatability noise: the TCP lands exactly
/// where the controller's nominal model puts it, so every error left at a hole is the
/// compensation's (scanner noise through the fit) — the one the prediction is about.
fn exact_arm(seed: u64) -> SimConfig {
    SimConfig {
        link_translation_sigma_mm: 0.0,
        link_rotation_sigma_deg: 0.0,
        joint_offset_sigma_deg: 0.0,
        target_mean_error_mm: None,
        repeatability_sigma_mm: 0.0,
        ..SimConfig::with_seed(seed)
    }
}

/// A streamer for the mock in the robot base (the EKI link commands in `$NULLFRAME`).
fn streamer(cell: &Cell, config: &RsiConfig, delta: Transform) -> Result<Streamer> {
    let settings = Settings::try_from(cell)?;
    Ok(Streamer::new(
        config,
        settings,
        Target::new(delta, Transform::identity()),
    )?)
}

/// Serves on a dedicated thread (as the CLI does); returns the address and the handle.
fn serve_thread(
    s: Streamer,
    control: &Arc<Control>,
) -> Result<(
    SocketAddr,
    std::thread::JoinHandle<reentry_stream::Result<Report>>,
)> {
    let sock = bind("127.0.0.1:0")?;
    let addr = sock.local_addr()?;
    let c = control.clone();
    let deadline = Some(Instant::now() + 3 * BOUND);
    Ok((
        addr,
        std::thread::spawn(move || run_blocking(&sock, s, &c, deadline)),
    ))
}

async fn join(h: std::thread::JoinHandle<reentry_stream::Result<Report>>) -> Result<Report> {
    let r = timeout(BOUND, tokio::task::spawn_blocking(move || h.join()))
        .await
        .context("the stream did not end")??
        .map_err(|_| anyhow::anyhow!("server thread panicked"))??;
    Ok(r)
}

async fn wait_status(
    rx: &mut watch::Receiver<RsiStatus>,
    what: &str,
    f: impl FnMut(&RsiStatus) -> bool,
) -> Result<RsiStatus> {
    let s = timeout(BOUND, rx.wait_for(f))
        .await
        .with_context(|| format!("timed out waiting for {what}"))?
        .with_context(|| format!("mock gone while waiting for {what}"))?;
    Ok(s.clone())
}

fn rsi_settings(cell: &Cell, adapter: SocketAddr, config: &RsiConfig) -> RsiSettings {
    RsiSettings::from_cell(cell, adapter, config.clone())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn drilling_path_with_rsi_lands_on_the_true_holes() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let mock = MockController::start(
        &panel::builtin_cell()?,
        &exact_arm(5),
        MockOptions::default(),
    )
    .await?;
    let (cell, file) = cell_for(&mock)?;
    let o = StageOptions {
        cell_file: file,
        fresh: true,
    };
    let station = dir.path().join("station.json");
    let reentry = dir.path().join("reentry.json");
    let mut dev = Devices::connect(&cell, Instruments::BOTH).await?;
    run_calibrate(&cell, &o, &station, 0, 1, &mut dev, &Silent).await?;
    mock.reenter(23);
    let comp = run_compensate(
        &cell,
        &o,
        &station,
        &reentry,
        Plausibility::Enforce,
        &mut dev,
        &Silent,
    )
    .await?;
    let b_t_p = reentry_station::station::StationFile::load(&station)?.product_in_base(&station)?;
    let delta = comp.correction;

    // The path: a few work holes across the panel, each visited at its nominal pose
    // (the unchanged program), the arm at rest while RSI corrects.
    let holes = read_holes(&cell.resolve(&cell.compensation.work_holes))?;
    let path: Vec<_> = holes.iter().step_by(holes.len() / 5).take(5).collect();
    let robot = RobotModel::kr500_r2830();
    let tool = cell.tool.to_transform();
    let roll = reentry_station::workflow::targets::roll_reference(&cell)?;
    let mut q = cell.calibration.home;
    let mut joints = Vec::new();
    for h in &path {
        let x = b_t_p * reentry_station::workflow::targets::hole_pose(h, &roll)?;
        q = robot
            .ik_nearest(&(x * tool.inverse()), &q)
            .with_context(|| format!("hole {}", h.name))?
            .joints;
        joints.push((x, q));
    }
    dev.link.ptp_axis(&joints[0].1).await?;

    let config = RsiConfig::adapter_default("127.0.0.1", 0);
    let control = Control::new();
    let (addr, server) = serve_thread(streamer(&cell, &config, delta)?, &control)?;
    let mut rx = mock.rsi_watch();
    mock.start_rsi(rsi_settings(&cell, addr, &config)).await?;

    // 99.9 % bound of a hole's 3D error from the fit: σ is estimated with `dof` degrees
    // of freedom, so |e|²/σ_e² ~ 3·F(3, dof); the prediction is the 95 % radius.
    let k = (3.0 * f_quantile(3.0, comp.fit.dof as f64, 0.999) / chi2_quantile(3.0, 0.95)).sqrt();
    let product_now = mock.truth().product_in_current_base();
    for (h, (x, q)) in path.iter().zip(&joints) {
        dev.link.ptp_axis(q).await?;
        // Wait until the correction in force is ΔT·x at this pose (the ramp converged;
        // RSol travels with 4 decimals, the reply with 6).
        let want = korr_for(&delta, x);
        let st = wait_status(&mut rx, "the correction to converge", |s| {
            s.running
                && s.correction
                    .rkorr
                    .iter()
                    .zip(&want)
                    .all(|(a, b)| (a - b).abs() < 1e-4)
        })
        .await?;
        assert_eq!(st.correction.ak, [0.0; 6], "Cartesian mode sends AK = 0");
        let tcp = mock.true_tcp_in_base();
        // The stream's contract: the TCP is at ΔT·x.
        let exact = (delta * x).translation.vector;
        let off = (tcp.translation.vector - exact).norm();
        assert!(off < 1e-3, "hole {}: TCP {off:.6} mm from ΔT·x", h.name);
        // The true hole, and what the compensation predicted.
        let truth = (product_now * Point3::from(h.p)).coords;
        let err = (tcp.translation.vector - truth).norm();
        let uncorrected = (x.translation.vector - truth).norm();
        let nominal = (b_t_p * Point3::from(h.p)).coords;
        let r95 = comp.fit.predicted_error_95(&nominal);
        eprintln!(
            "hole {:<8} error {err:.4} mm (predicted 95 % {r95:.4}, worst hole {:.4}; uncorrected {uncorrected:.3} mm)",
            h.name, comp.file.predicted_max_error_95_mm
        );
        assert!(
            err <= k * r95,
            "hole {}: {err:.4} mm beyond the 99.9 % bound {:.4} mm",
            h.name,
            k * r95
        );
        assert!(uncorrected > 1.0, "the re-entry moved the holes");
    }

    control.stop("path done");
    let report = join(server).await?;
    let why = timeout(BOUND, mock.wait_rsi_stopped()).await?;
    assert_eq!(why, Some(RsiStop::StopRequested));
    assert!(report.stop_sent && report.stop_heeded, "{report:?}");
    assert_eq!(report.mode, Mode::Cartesian);
    assert_eq!((report.malformed, report.foreign, report.stale), (0, 0, 0));
    assert!(report.max_step_mm <= cell.rsi.max_step_mm + 1e-12);
    assert!(report.max_step_deg <= cell.rsi.max_step_deg + 1e-12);
    // At least the cycles the first ramp needs at the step limits.
    let first = korr_for(&delta, &joints[0].0);
    let t = first[..3].iter().map(|v| v * v).sum::<f64>().sqrt();
    let r = first[3..].iter().map(|v| v * v).sum::<f64>().sqrt();
    let ramp = (t / cell.rsi.max_step_mm)
        .max(r / cell.rsi.max_step_deg)
        .floor() as u64;
    assert!(report.received >= ramp, "{} < {ramp}", report.received);
    eprintln!(
        "stream: {} cycles, handling p50 {:.1} µs p99.9 {:.1} µs, {} late, controller Delay {:?}",
        report.received,
        report.handling.p50_us,
        report.handling.p999_us,
        report.late_replies,
        report.controller_delay
    );
    drop(dev);
    mock.shutdown().await;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn with_five_percent_loss_no_correction_passes_the_limits() -> Result<()> {
    // The mock refuses (and stops RSI on) any correction beyond the cell's limits, in size
    // or change per cycle. Its check is per value; the wire's 6 decimals add 1e-6.
    let base = panel::builtin_cell()?;
    let wire = 1e-6;
    let limits = RsiLimits {
        max_translation_mm: base.rsi.max_translation_mm + wire,
        max_rotation_deg: base.rsi.max_rotation_deg + wire,
        max_axis_deg: base.rsi.max_axis_deg,
        max_step_mm: 0.1 + wire,
        max_step_deg: 0.005 + wire,
        max_axis_step_deg: 1e-9,
    };
    let mock = MockController::start(
        &base,
        &exact_arm(9),
        MockOptions {
            rsi_limits: limits,
            ..MockOptions::default()
        },
    )
    .await?;
    let (cell, _) = cell_for(&mock)?;
    mock.reenter(4);
    let mut dev = Devices::connect(&cell, Instruments::NONE).await?;
    let config = RsiConfig::adapter_default("127.0.0.1", 0);
    let control = Control::new();
    let (addr, server) = serve_thread(streamer(&cell, &config, mock.correction())?, &control)?;
    let mut rx = mock.rsi_watch();
    mock.faults().rsi_loss(0.05);
    mock.start_rsi(rsi_settings(&cell, addr, &config)).await?;

    // Ramp in, move the arm twice (the target jumps with the pose), hand over a new ΔT.
    let home = cell.calibration.home;
    wait_status(&mut rx, "150 cycles", |s| s.cycles >= 150).await?;
    dev.link
        .ptp_axis(&[20.0, -80.0, 100.0, 10.0, 60.0, -30.0])
        .await?;
    wait_status(&mut rx, "300 cycles", |s| s.cycles >= 300).await?;
    control.set_target(Target::new(
        Kuka::new(-3.0, 4.0, 1.5, 0.1, -0.05, 0.12).to_transform(),
        Transform::identity(),
    ));
    dev.link.ptp_axis(&home).await?;
    let st = wait_status(&mut rx, "600 cycles", |s| s.cycles >= 600 || !s.running).await?;
    assert!(st.running, "RSI stopped: {:?}", st.stopped);
    assert!(
        st.lost_sent > 0 && st.lost_replies > 0,
        "the loss knob worked: {st:?}"
    );

    mock.faults().clear();
    control.stop("test done");
    let report = join(server).await?;
    let why = timeout(BOUND, mock.wait_rsi_stopped()).await?;
    assert_eq!(why, Some(RsiStop::StopRequested), "{report:?}");
    assert!(
        report.ipoc_gaps > 0 && report.replies_missed > 0,
        "{report:?}"
    );
    assert!(report.max_translation_mm <= cell.rsi.max_translation_mm);
    assert!(report.max_rotation_deg <= cell.rsi.max_rotation_deg);
    eprintln!(
        "5 % loss: {} cycles, {} lost datagrams, {} lost replies, {} IPOC gaps seen, {} replies missed by Delay",
        st.cycles, st.lost_sent, st.lost_replies, report.ipoc_gaps, report.replies_missed
    );
    drop(dev);
    mock.shutdown().await;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_killed_adapter_makes_the_mock_stop_at_its_timeout() -> Result<()> {
    let mock = MockController::start(
        &panel::builtin_cell()?,
        &exact_arm(2),
        MockOptions::default(),
    )
    .await?;
    let (cell, _) = cell_for(&mock)?;
    mock.reenter(8);
    let config = RsiConfig::adapter_default("127.0.0.1", 0);
    let s = streamer(&cell, &config, mock.correction())?;
    let sock = tokio::net::UdpSocket::bind("127.0.0.1:0").await?;
    let addr = sock.local_addr()?;
    let control = Control::new();
    let task = tokio::spawn(async move { run_tokio(&sock, s, &control, None).await });
    let mut rx = mock.rsi_watch();
    mock.start_rsi(rsi_settings(&cell, addr, &config)).await?;
    let before = wait_status(&mut rx, "60 replies", |s| s.replies >= 60).await?;
    assert!(before.correction.rkorr.iter().any(|v| *v != 0.0));
    task.abort();
    let killed = Instant::now();
    let why = timeout(BOUND, mock.wait_rsi_stopped())
        .await?
        .context("no session")?;
    let took = killed.elapsed();
    let timeout_n = u64::from(cell.controller.rsi_timeout);
    // The mock's Timeout counts late cycles in succession (as KUKA's); `late` is the
    // session's total.
    let RsiStop::Timeout { late } = why else {
        bail!("RSI ended by {why:?}");
    };
    assert!(late >= timeout_n, "{late}");
    let st = mock.rsi_status();
    // The last good correction stays in force (HOLDON), nothing jumps.
    assert_eq!(st.correction.rkorr.len(), 6);
    assert!(st.correction.rkorr.iter().any(|v| *v != 0.0));
    // It took Timeout cycles of 4 ms in a row (one reply may have been in flight), give
    // or take the scheduling of a loaded machine.
    let min = Duration::from_millis(4 * timeout_n.saturating_sub(2));
    assert!(took >= min, "stopped after {took:?}, expected ≥ {min:?}");
    assert!(mock.fault().is_some(), "an RSI timeout latches a fault");
    mock.shutdown().await;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_controller_ends_the_stream_within_the_link_timeout() -> Result<()> {
    let mock = MockController::start(
        &panel::builtin_cell()?,
        &exact_arm(2),
        MockOptions::default(),
    )
    .await?;
    let (mut cell, _) = cell_for(&mock)?;
    cell.rsi.link_timeout_ms = 100;
    let config = RsiConfig::adapter_default("127.0.0.1", 0);
    let control = Control::new();
    let (addr, server) = serve_thread(streamer(&cell, &config, Transform::identity())?, &control)?;
    let mut rx = mock.rsi_watch();
    mock.start_rsi(rsi_settings(&cell, addr, &config)).await?;
    wait_status(&mut rx, "20 replies", |s| s.replies >= 20).await?;
    let t = Instant::now();
    mock.stop_rsi().await;
    let report = join(server).await?;
    let took = t.elapsed();
    let Some(EndReason::LinkLost { silent_ms }) = report.end else {
        bail!("ended by {:?}", report.end);
    };
    assert!(silent_ms >= 100, "{silent_ms}");
    // Detected one poll (5 ms) after the timeout, plus scheduling.
    assert!(took < Duration::from_millis(100 + 400), "{took:?}");
    assert!(report.converged, "zero ΔT: nothing to ramp");
    mock.shutdown().await;
    Ok(())
}

/// The ROS-Industrial RSI config (RECEIVE: `AK.A1..A6` only), docs/reference/README.md.
fn ros_config() -> Result<RsiConfig> {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/reference/protocols/rsi_ethernet_config.kuka_experimental.xml"
    );
    let text = std::fs::read_to_string(p).map_err(|e| anyhow::anyhow!("{p}: {e}"))?;
    Ok(RsiConfig::from_xml(&text)?)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn axis_mode_with_the_ros_industrial_config_moves_the_tcp_to_delta_x() -> Result<()> {
    let mock = MockController::start(
        &panel::builtin_cell()?,
        &exact_arm(6),
        MockOptions::default(),
    )
    .await?;
    let (cell, _) = cell_for(&mock)?;
    mock.reenter(12);
    let delta = mock.correction();
    let config = ros_config()?;
    let control = Control::new();
    let (addr, server) = serve_thread(streamer(&cell, &config, delta)?, &control)?;
    let mut rx = mock.rsi_watch();
    let programmed = mock.true_tcp_in_base();
    mock.start_rsi(rsi_settings(&cell, addr, &config)).await?;
    let want = (delta * programmed).translation.vector;
    // Converged when the TCP stops moving toward ΔT·x: poll the truth each cycle.
    let mut last = f64::INFINITY;
    let mut ok = false;
    for _ in 0..2000 {
        timeout(BOUND, rx.changed())
            .await
            .context("no RSI cycle")??;
        let st = rx.borrow_and_update().clone();
        if !st.running {
            bail!("RSI stopped: {:?}", st.stopped);
        }
        let off = (mock.true_tcp_in_base().translation.vector - want).norm();
        if off < 1e-3 {
            ok = true;
            break;
        }
        assert!(
            off <= last + 1e-6 || last.is_infinite(),
            "the TCP moved away from ΔT·x"
        );
        last = off;
    }
    assert!(ok, "the TCP did not reach ΔT·x ({last:.4} mm away)");
    let st = mock.rsi_status();
    assert_eq!(
        st.correction.rkorr, [0.0; 6],
        "the ROS-I layout has no RKorr"
    );
    assert!(
        st.correction.ak.iter().any(|a| a.abs() > 1e-3),
        "{:?}",
        st.correction
    );
    control.stop("test done");
    let report = join(server).await?;
    assert_eq!(report.mode, Mode::Axis);
    // The ROS-I layout has no Stop: the adapter falls silent and the mock times out.
    assert!(!report.stop_sent);
    let why = timeout(BOUND, mock.wait_rsi_stopped()).await?;
    assert!(matches!(why, Some(RsiStop::Timeout { .. })), "{why:?}");
    mock.shutdown().await;
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_correction_beyond_the_limits_is_never_sent_the_stream_stops() -> Result<()> {
    let mock = MockController::start(
        &panel::builtin_cell()?,
        &exact_arm(6),
        MockOptions::default(),
    )
    .await?;
    let (cell, _) = cell_for(&mock)?;
    let config = RsiConfig::adapter_default("127.0.0.1", 0);
    let control = Control::new();
    // 2° of rotation about the TCP (no translation there): the cell allows 1°.
    let p = nalgebra::Translation3::from(mock.true_tcp_in_base().translation.vector);
    let delta = Transform::from_parts(p, Default::default())
        * Kuka::new(0.0, 0.0, 0.0, 2.0, 0.0, 0.0).to_transform()
        * Transform::from_parts(p.inverse(), Default::default());
    let (addr, server) = serve_thread(streamer(&cell, &config, delta)?, &control)?;
    mock.start_rsi(rsi_settings(&cell, addr, &config)).await?;
    let report = join(server).await?;
    let why = timeout(BOUND, mock.wait_rsi_stopped()).await?;
    assert_eq!(why, Some(RsiStop::StopRequested));
    let Some(EndReason::Limit { breach }) = &report.end else {
        bail!("ended by {:?}", report.end);
    };
    assert_eq!(breach.field, "RKorr.A");
    assert!(report.stop_sent && report.stop_heeded);
    assert_eq!(
        mock.rsi_status().correction.rkorr,
        [0.0; 6],
        "nothing was applied"
    );
    mock.shutdown().await;
    Ok(())
}
