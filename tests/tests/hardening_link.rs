//! Issue 13, the live link and the cell's limits: one test per item (items 3, 6, 9, 14–18),
//! each failing on main as of the issue and passing after the fix. They run the CLI
//! (exit code, the one-line message, no output written) or the library over loopback UDP
//! and TCP (port 0, bounded waits, peers instead of sleeps).
//!
//! The CLI tests run the `reentry` binary of this target directory: `cargo test
//! --workspace` builds it; alone, build it first (`cargo build -p reentry`).

use anyhow::{Context, Result, bail};
use protocols::rsi::config::RsiConfig;
use protocols::rsi::reply::SenLayout;
use protocols::rsi::state::{RobLayout, RobState};
use reentry_fixtures::mock::{MockController, MockOptions, RsiSettings};
use reentry_fixtures::panel;
use reentry_kinematics::frames::{FrameJson, Kuka, Transform};
use reentry_station::cell::{Cell, DeviceSection};
use reentry_station::eki::{Command as EkiCommand, EkiLink, LinkOptions};
use reentry_station::measure::Instrument;
use reentry_station::station::{Provenance, ReentryFile};
use reentry_stream::{Control, Report, Settings, Streamer, Target, bind, run_blocking};
use std::io::{BufRead, BufReader, Read};
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Longest any wait here may take before it counts as a failure.
const BOUND: Duration = Duration::from_secs(20);

/// The `reentry` binary next to this test's target directory.
fn reentry_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let dir = exe
        .parent()
        .and_then(Path::parent)
        .expect("target directory");
    let bin = dir.join(format!("reentry{}", std::env::consts::EXE_SUFFIX));
    assert!(
        bin.exists(),
        "{} missing: build the CLI first (cargo build -p reentry)",
        bin.display()
    );
    bin
}

fn reentry(args: &[&str]) -> Result<Output> {
    Ok(Command::new(reentry_bin()).args(args).output()?)
}

fn stderr_line(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).trim().to_string()
}

/// A cell file `name = "t"` plus `extra` in a fresh directory.
fn cell_file(dir: &Path, extra: &str) -> Result<PathBuf> {
    let p = dir.join("cell.toml");
    std::fs::write(&p, format!("name = \"t\"\n{extra}"))?;
    Ok(p)
}

/// A usable reentry.json for cell `t`: a small ΔT under a product base.
fn reentry_file(dir: &Path) -> Result<PathBuf> {
    let delta = Kuka::new(2.0, -1.0, 0.5, 0.02, 0.01, -0.03).to_transform();
    let b_t_p = Kuka::new(2200.0, -400.0, 500.0, 90.0, 0.0, 0.0).to_transform();
    let rf = ReentryFile {
        cell: "t".into(),
        method: reentry_station::cell::CompensationMethod::Cad,
        correction: FrameJson::from_transform(&delta),
        product_in_base: FrameJson::from_transform(&(delta * b_t_p)),
        covariance: [[0.0; 6]; 6],
        residuals: Vec::new(),
        rms_mm: 0.0,
        max_residual_mm: 0.0,
        sigma_mm: 0.02,
        removed: Vec::new(),
        predicted_max_error_95_mm: 0.05,
        prediction: Default::default(),
        rehearsal_change_sigma_mm: None,
        forced: false,
        validation: None,
        provenance: Provenance {
            tool_version: "test".into(),
            created_utc: reentry_station::station::utc_now_rfc3339(),
            inputs: Vec::new(),
        },
    };
    let p = dir.join("reentry.json");
    rf.save(&p)?;
    Ok(p)
}

/// Asserts a refusal: exit code 1, one line on stderr holding every `needle`.
fn assert_refused(o: &Output, needles: &[&str]) {
    let e = stderr_line(o);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert_eq!(e.lines().count(), 1, "one line: {e}");
    for n in needles {
        assert!(e.contains(n), "`{n}` not in: {e}");
    }
}

#[test]
fn item03_absurd_cell_limits_are_refused_and_the_ranges_printed() -> Result<()> {
    let dir = tempfile::tempdir()?;
    for (extra, key) in [
        ("[rsi]\nmax_step_mm = 1e9\n", "rsi.max_step_mm"),
        (
            "[rsi]\nmax_translation_mm = 1e9\n",
            "rsi.max_translation_mm",
        ),
        ("[rsi]\nmax_rotation_deg = 6\n", "rsi.max_rotation_deg"),
        ("[krl]\nvel_ptp_pct = 0.5\n", "krl.vel_ptp_pct"),
        ("[krl]\nvel_ptp_pct = 101\n", "krl.vel_ptp_pct"),
        (
            "[controller]\nrsi_cycle_ms = 5\n",
            "controller.rsi_cycle_ms",
        ),
        ("[controller]\neki_buffer = 0\n", "controller.eki_buffer"),
        (
            "[controller]\ncommand_timeout_s = 90000\n",
            "controller.command_timeout_s",
        ),
        (
            "[calibration]\nhome = [0, -90, 90, 0, 200, 0]\n",
            "calibration.home",
        ),
    ] {
        let cell = cell_file(dir.path(), extra)?;
        let o = reentry(&["cell-check", "--cell", cell.to_str().context("path")?])?;
        assert_refused(&o, &["cell.toml", key]);
        assert!(o.stdout.is_empty(), "{extra}: nothing printed on stdout");
    }
    let cell = cell_file(dir.path(), "")?;
    let o = reentry(&["cell-check", "--cell", cell.to_str().context("path")?])?;
    assert_eq!(o.status.code(), Some(0), "{}", stderr_line(&o));
    let out = String::from_utf8_lossy(&o.stdout);
    for want in [
        "rsi.max_step_mm",
        "(0, 1] mm per cycle",
        "(0, 50] mm",
        "[1, 100] %",
        "4 (#IPO_FAST) or 12 (#IPO)",
    ] {
        assert!(out.contains(want), "`{want}` not in the ranges:\n{out}");
    }
    Ok(())
}

#[test]
fn item03_controller_files_refuses_what_stream_would_refuse() -> Result<()> {
    let dir = tempfile::tempdir()?;
    let no_stop = RsiConfig::adapter_default("192.168.1.20", 49152);
    let mut c = no_stop.clone();
    c.receive.retain(|e| e.tag != "Stop");
    std::fs::write(dir.path().join("no_stop.xml"), c.to_xml())?;
    let mut c = no_stop.clone();
    c.port = 0;
    std::fs::write(dir.path().join("port0.xml"), c.to_xml())?;
    let mut c = no_stop;
    c.receive
        .retain(|e| !e.tag.starts_with("RKorr") && !e.tag.starts_with("AK"));
    std::fs::write(dir.path().join("no_korr.xml"), c.to_xml())?;
    let out = dir.path().join("out");
    let out_s = out.to_str().context("path")?;
    for (extra, needles) in [
        (
            "[controller]\nrsi_config = \"no_stop.xml\"\n",
            &["no_stop.xml", "Stop"][..],
        ),
        (
            "[controller]\nrsi_config = \"port0.xml\"\n",
            &["port0.xml", "PORT"][..],
        ),
        (
            "[controller]\nrsi_config = \"no_korr.xml\"\n",
            &["no_korr.xml", "RKorr"][..],
        ),
        (
            "[controller]\nrsi_listen = \"192.168.1.20:0\"\n",
            &["PORT"][..],
        ),
        (
            "[controller]\nrsi_listen = \"192.168.1.20:49152\"\neki_buffer = 0\n",
            &["controller.eki_buffer"][..],
        ),
    ] {
        let cell = cell_file(dir.path(), extra)?;
        let o = reentry(&[
            "controller-files",
            "--cell",
            cell.to_str().context("path")?,
            "--out",
            out_s,
        ])?;
        assert_refused(&o, needles);
        assert!(!out.exists(), "{extra}: nothing written");
    }
    // The stream refuses the same config file.
    let cell = cell_file(dir.path(), "[controller]\nrsi_config = \"no_stop.xml\"\n")?;
    let correction = reentry_file(dir.path())?;
    let o = reentry(&[
        "stream",
        "--cell",
        cell.to_str().context("path")?,
        "--correction",
        correction.to_str().context("path")?,
        "--listen",
        "127.0.0.1:0",
        "--duration",
        "0",
    ])?;
    assert_eq!(o.status.code(), Some(1), "{}", stderr_line(&o));
    assert!(stderr_line(&o).contains("Stop"), "{}", stderr_line(&o));
    Ok(())
}

#[tokio::test]
async fn item06_an_absurd_tracker_reading_is_refused_naming_the_point() -> Result<()> {
    // A tracker bridge that answers hello, then one reading of x = 1e308.
    let l = tokio::net::TcpListener::bind("127.0.0.1:0").await?;
    let addr = l.local_addr()?;
    let device = tokio::spawn(async move {
        use tokio::io::{AsyncBufReadExt, AsyncWriteExt};
        let (s, _) = l.accept().await?;
        let (r, mut w) = s.into_split();
        let mut lines = tokio::io::BufReader::new(r).lines();
        let mut n = 0;
        while let Some(line) = lines.next_line().await? {
            let v: serde_json::Value = serde_json::from_str(&line)?;
            let id = v["id"].as_u64().unwrap_or(0);
            n += 1;
            let reply = if n == 1 {
                format!(r#"{{"id":{id},"ok":true,"device":"tracker","model":"t"}}"#)
            } else {
                format!(r#"{{"id":{id},"ok":true,"x":1e308,"y":0.5,"z":0}}"#)
            };
            w.write_all(format!("{reply}\n").as_bytes()).await?;
        }
        anyhow::Ok(n)
    });
    let section = DeviceSection {
        source: format!("tcp://{addr}"),
        ..DeviceSection::default()
    };
    let mut tracker = Instrument::open(&section, "tracker", Path::new(".")).await?;
    let e = tracker
        .measure_retrying("A2_02", 3)
        .await
        .expect_err("an absurd reading must be refused")
        .to_string();
    assert!(
        e.contains("`A2_02`") && e.contains("1.000e308") && e.contains("range"),
        "{e}"
    );
    assert!(e.len() < 300, "short: {e}");
    drop(tracker);
    let requests = tokio::time::timeout(BOUND, device).await???;
    assert_eq!(requests, 2, "hello and one measure: refused, not retried");
    Ok(())
}

#[test]
fn item09_huge_durations_are_refused_without_a_panic() -> Result<()> {
    let dir = tempfile::tempdir()?;
    for (extra, key) in [
        (
            "[compensation]\nmax_age_h = 1e300\n",
            "compensation.max_age_h",
        ),
        (
            "[controller]\ncommand_timeout_s = 1e300\n",
            "controller.command_timeout_s",
        ),
    ] {
        let cell = cell_file(dir.path(), extra)?;
        for args in [
            vec!["cell-check", "--cell", cell.to_str().context("path")?],
            vec![
                "stream",
                "--cell",
                cell.to_str().context("path")?,
                "--correction",
                "r.json",
            ],
        ] {
            let o = reentry(&args)?;
            assert_refused(&o, &[key, "1.000e300"]);
        }
    }
    let cell = cell_file(dir.path(), "")?;
    let correction = reentry_file(dir.path())?;
    for d in ["1e300", "NaN", "86401"] {
        let o = reentry(&[
            "stream",
            "--cell",
            cell.to_str().context("path")?,
            "--correction",
            correction.to_str().context("path")?,
            "--listen",
            "127.0.0.1:0",
            "--duration",
            d,
        ])?;
        assert_refused(&o, &["--duration"]);
    }
    Ok(())
}

/// A controller on loopback for the CLI stream: sends a `<Rob>` every ~2 ms to `server`
/// and reads the replies, until a `Stop` reply (returned: its IPOC and the IPOC sent) or
/// `BOUND`. Calls `after(n)` once `n` replies came.
/// Returns the Stop's IPOC, the IPOC of the reply before it, the last IPOC sent and the
/// number of replies. Under load the stream may lag a few datagrams behind (the
/// controller sends the next one after 20 ms without a reply, as a real one sends every
/// cycle), so the Stop answers one of the datagrams sent, not necessarily the last.
fn controller(server: SocketAddr, mut after: impl FnMut(u64)) -> Result<(u64, u64, u64, u64)> {
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    sock.set_read_timeout(Some(Duration::from_millis(20)))?;
    let config = RsiConfig::adapter_default("127.0.0.1", 0);
    let (rob, sen) = (
        RobLayout::from_config(&config),
        SenLayout::from_config(&config),
    );
    let pose = protocols::Cartesian::from_array([300.0, 200.0, 100.0, 0.0, 90.0, 0.0]);
    let mut st = RobState {
        rist: Some(pose),
        rsol: Some(pose),
        aipos: Some([0.0; 6]),
        aspos: Some([0.0; 6]),
        delay: Some(0),
        ..RobState::default()
    };
    let (mut buf, mut out, mut replies, mut before) = (vec![0u8; 4096], Vec::new(), 0u64, 0u64);
    let t0 = Instant::now();
    while t0.elapsed() < BOUND {
        st.ipoc += 4;
        out.clear();
        rob.encode(&st, &mut out)?;
        sock.send_to(&out, server)?;
        if let Ok((n, _)) = sock.recv_from(&mut buf) {
            let r = sen.decode(&buf[..n])?;
            replies += 1;
            after(replies);
            if r.stop == Some(true) {
                return Ok((r.ipoc, before, st.ipoc, replies));
            }
            before = r.ipoc;
        }
    }
    bail!("no Stop within {BOUND:?} ({replies} replies)")
}

/// Runs `stream`, sends it `sig` (`-TERM`, `-HUP`) after 20 replies; the stream must
/// send `Stop`, print its report and exit 0, naming `name` as the reason.
fn signal_ends_the_stream(sig: &str, name: &str) -> Result<()> {
    let dir = tempfile::tempdir()?;
    let cell = cell_file(dir.path(), "[rsi]\nlink_timeout_ms = 2000\n")?;
    let correction = reentry_file(dir.path())?;
    let mut child = Command::new(reentry_bin())
        .args([
            "stream",
            "--cell",
            cell.to_str().context("path")?,
            "--correction",
            correction.to_str().context("path")?,
            "--listen",
            "127.0.0.1:0",
            "--json",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()?;
    let mut err = BufReader::new(child.stderr.take().context("stderr")?);
    let mut first = String::new();
    while !first.contains("listening for RSI on") {
        first.clear();
        if err.read_line(&mut first)? == 0 {
            bail!("stream exited before listening");
        }
    }
    let server: SocketAddr = first
        .trim()
        .rsplit(' ')
        .find_map(|w| w.parse().ok())
        .with_context(|| format!("no address in `{first}`"))?;
    let pid = child.id().to_string();
    let mut sent = false;
    let (stop_ipoc, before, last_sent, replies) = controller(server, |n| {
        if n == 20 && !sent {
            sent = true;
            let _ = Command::new("kill").args([sig, &pid]).status();
        }
    })?;
    // The Stop echoes the IPOC of a datagram the controller sent, newer than the one
    // answered before it (never a stale or invented IPOC).
    assert!(
        stop_ipoc % 4 == 0 && before < stop_ipoc && stop_ipoc <= last_sent,
        "the Stop echoes the IPOC it answers: {stop_ipoc} after {before}, last sent {last_sent}"
    );
    assert!(replies > 20);
    let t0 = Instant::now();
    let status = loop {
        if let Some(s) = child.try_wait()? {
            break s;
        }
        if t0.elapsed() > BOUND {
            child.kill()?;
            bail!("stream did not exit after {sig}");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let mut stdout = String::new();
    child
        .stdout
        .take()
        .context("stdout")?
        .read_to_string(&mut stdout)?;
    let mut rest = String::new();
    err.read_to_string(&mut rest)?;
    assert_eq!(status.code(), Some(0), "{sig}: {rest}");
    let v: serde_json::Value = serde_json::from_str(&stdout).context("the JSON report")?;
    assert_eq!(v["stop_sent"], true);
    assert_eq!(v["end"]["kind"], "requested");
    assert_eq!(v["end"]["why"], name);
    Ok(())
}

#[test]
fn item14_sigterm_and_sighup_end_the_stream_like_ctrl_c() -> Result<()> {
    signal_ends_the_stream("-TERM", "SIGTERM")?;
    signal_ends_the_stream("-HUP", "SIGHUP")
}

/// The stream's server on loopback, streaming for the cell `t` without a configured
/// controller address.
fn serve(
    settings: Settings,
) -> Result<(
    SocketAddr,
    std::thread::JoinHandle<reentry_stream::Result<Report>>,
    std::sync::Arc<Control>,
)> {
    let config = RsiConfig::adapter_default("127.0.0.1", 0);
    let delta = Kuka::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0).to_transform();
    let s = Streamer::new(&config, settings, Target::new(delta, Transform::identity()))?;
    let sock = bind("127.0.0.1:0")?;
    let addr = sock.local_addr()?;
    let control = Control::new();
    let c = control.clone();
    let deadline = Some(Instant::now() + BOUND);
    let h = std::thread::spawn(move || run_blocking(&sock, s, &c, deadline));
    Ok((addr, h, control))
}

fn settings_without_controller() -> Result<Settings> {
    let mut cell = Cell::default();
    cell.rsi.link_timeout_ms = 2000;
    Ok(Settings::try_from(&cell)?)
}

/// Sends `ipocs` from `sock` to `server`, each waiting up to 200 ms for its reply; returns
/// the IPOCs of the replies.
fn exchange(sock: &UdpSocket, server: SocketAddr, ipocs: &[u64]) -> Result<Vec<u64>> {
    let config = RsiConfig::adapter_default("127.0.0.1", 0);
    let (rob, sen) = (
        RobLayout::from_config(&config),
        SenLayout::from_config(&config),
    );
    sock.set_read_timeout(Some(Duration::from_millis(200)))?;
    let pose = protocols::Cartesian::from_array([1500.0, 0.0, 2000.0, 0.0, 90.0, 0.0]);
    let mut got = Vec::new();
    let (mut buf, mut out) = (vec![0u8; 4096], Vec::new());
    for &ipoc in ipocs {
        let st = RobState {
            ipoc,
            rist: Some(pose),
            rsol: Some(pose),
            aipos: Some([0.0, -90.0, 90.0, 0.0, 90.0, 0.0]),
            aspos: Some([0.0, -90.0, 90.0, 0.0, 90.0, 0.0]),
            delay: Some(0),
            ..RobState::default()
        };
        out.clear();
        rob.encode(&st, &mut out)?;
        sock.send_to(&out, server)?;
        if let Ok((n, _)) = sock.recv_from(&mut buf) {
            got.push(sen.decode(&buf[..n])?.ipoc);
        }
    }
    Ok(got)
}

#[test]
fn item15_a_stray_sender_does_not_take_the_link() -> Result<()> {
    let (server, h, control) = serve(settings_without_controller()?)?;
    let stray = UdpSocket::bind("127.0.0.1:0")?;
    let ctrl = UdpSocket::bind("127.0.0.1:0")?;
    let stray_replies = exchange(&stray, server, &[999_000])?;
    let ipocs: Vec<u64> = (1..=300).map(|k| 4 * k).collect();
    let replies = exchange(&ctrl, server, &ipocs)?;
    let later = exchange(&stray, server, &[999_004])?;
    control.stop("test done");
    let _ = exchange(&ctrl, server, &[1204])?;
    let report = h.join().map_err(|_| anyhow::anyhow!("server panicked"))??;
    assert!(
        stray_replies.is_empty() && later.is_empty(),
        "the stray got replies"
    );
    let lock = u64::from(reentry_stream::session::LOCK_ON_DATAGRAMS);
    assert_eq!(replies.len() as u64, 300 - (lock - 1), "{report:?}");
    assert_eq!(replies.first().copied(), Some(4 * lock), "echoed IPOC");
    assert_eq!(report.controller, Some(ctrl.local_addr()?.to_string()));
    // `controller-files` suggests naming the controller in the cell.
    let dir = tempfile::tempdir()?;
    let cell = cell_file(
        dir.path(),
        "[controller]\neki = \"192.168.1.5:54600\"\nrsi_listen = \"192.168.1.20:49152\"\n",
    )?;
    let out = dir.path().join("out");
    let o = reentry(&[
        "controller-files",
        "--cell",
        cell.to_str().context("path")?,
        "--out",
        out.to_str().context("path")?,
    ])?;
    assert_eq!(o.status.code(), Some(0), "{}", stderr_line(&o));
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(text.contains("rsi_controller = \"192.168.1.5\""), "{text}");
    Ok(())
}

#[test]
fn item16_a_far_future_ipoc_does_not_silence_the_link() -> Result<()> {
    let mut settings = settings_without_controller()?;
    let ctrl = UdpSocket::bind("127.0.0.1:0")?;
    settings.controller = Some(ctrl.local_addr()?);
    let (server, h, control) = serve(settings)?;
    let first: Vec<u64> = (1..=50).map(|k| 4 * k).collect();
    let then: Vec<u64> = (51..=100).map(|k| 4 * k).collect();
    assert_eq!(exchange(&ctrl, server, &first)?, first);
    assert!(exchange(&ctrl, server, &[u64::MAX / 2])?.is_empty());
    assert_eq!(
        exchange(&ctrl, server, &then)?,
        then,
        "answered after the jump"
    );
    control.stop("test done");
    let _ = exchange(&ctrl, server, &[404])?;
    let report = h.join().map_err(|_| anyhow::anyhow!("server panicked"))??;
    assert_eq!((report.ipoc_jumps, report.stale), (1, 0));
    let jump = report.last_ipoc_jump.unwrap_or_default();
    assert_eq!(jump, format!("IPOC {} after 200", u64::MAX / 2));
    Ok(())
}

#[test]
fn item17_malformed_rob_datagrams_are_refused_with_short_messages() -> Result<()> {
    let mut settings = settings_without_controller()?;
    settings.controller = Some("127.0.0.1:6008".parse()?);
    let config = RsiConfig::adapter_default("127.0.0.1", 0);
    let delta = Kuka::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0).to_transform();
    let mut s = Streamer::new(&config, settings, Target::new(delta, Transform::identity()))?;
    let from: SocketAddr = "127.0.0.1:6008".parse()?;
    let now = Instant::now();
    let mut out = Vec::new();
    let dup = br#"<Rob Type="KUKA"><RIst X="500" X="9999" Y="0" Z="0" A="0" B="90" C="0"/><IPOC>4</IPOC></Rob>"#;
    assert_eq!(
        s.handle(from, dup, now, &mut out),
        reentry_stream::Action::Ignore
    );
    let huge =
        br#"<Rob Type="KUKA"><RIst X="1e308" Y="0" Z="0" A="0" B="90" C="0"/><IPOC>8</IPOC></Rob>"#;
    assert_eq!(
        s.handle(from, huge, now, &mut out),
        reentry_stream::Action::Ignore
    );
    assert!(out.is_empty(), "nothing answered");
    let r = s.report();
    assert_eq!((r.malformed, r.answered), (2, 0));
    let e = r.last_error.unwrap_or_default();
    assert!(e.contains("1.000e308") && e.len() < 100, "{e}");
    let ok =
        br#"<Rob Type="KUKA"><RIst X="500" Y="0" Z="0" A="0" B="90" C="0"/><IPOC>12</IPOC></Rob>"#;
    assert_eq!(
        s.handle(from, ok, now, &mut out),
        reentry_stream::Action::Reply
    );
    let reply = SenLayout::from_config(&config).decode(&out)?;
    assert_eq!(reply.ipoc, 12);
    Ok(())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn item18_after_a_stream_session_the_mock_reports_one_arm_for_every_tool() -> Result<()> {
    let mut cell = panel::builtin_cell()?;
    let mock = MockController::start(&cell, &Default::default(), MockOptions::default()).await?;
    mock.point_cell(&mut cell);
    cell.rsi.max_step_mm = 0.1;
    cell.rsi.max_step_deg = 0.005;
    cell.rsi.link_timeout_ms = 1000;
    let config = RsiConfig::adapter_default("127.0.0.1", 0);
    // A rotation about the TCP: RKorr's A, B, C change the arm's axes.
    let p = nalgebra::Translation3::from(mock.true_tcp_in_base().translation.vector);
    let delta = Transform::from_parts(p, Default::default())
        * Kuka::new(0.0, 0.0, 0.0, 0.05, -0.03, 0.04).to_transform()
        * Transform::from_parts(p.inverse(), Default::default());
    let settings = Settings::try_from(&cell)?;
    let s = Streamer::new(&config, settings, Target::new(delta, Transform::identity()))?;
    let sock = bind("127.0.0.1:0")?;
    let addr = sock.local_addr()?;
    let control = Control::new();
    let c = control.clone();
    let deadline = Some(Instant::now() + BOUND);
    let server = std::thread::spawn(move || run_blocking(&sock, s, &c, deadline));
    mock.start_rsi(RsiSettings::from_cell(&cell, addr, config))
        .await?;
    let mut rx = mock.rsi_watch();
    tokio::time::timeout(
        BOUND,
        rx.wait_for(|st| st.correction.rkorr[3..].iter().any(|v| v.abs() > 0.01)),
    )
    .await
    .context("the correction did not ramp in")??;
    control.stop("Ctrl-C");
    tokio::time::timeout(BOUND, mock.wait_rsi_stopped()).await?;
    let report = tokio::task::spawn_blocking(move || server.join())
        .await?
        .map_err(|_| anyhow::anyhow!("server panicked"))??;
    assert!(report.stop_sent);
    let mut link = EkiLink::connect(&cell.controller.eki, LinkOptions::of_cell(&cell)).await?;
    let flange = link.command(EkiCommand::GetPose { tool: 0 }).await?;
    let tcp = link.command(EkiCommand::GetPose { tool: 1 }).await?;
    let (Some(a), Some(b)) = (flange.axis, tcp.axis) else {
        bail!("GET_POSE without axes");
    };
    let moved = a
        .iter()
        .zip(&b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    // The Ack carries 6 decimals.
    assert!(moved < 2e-6, "the two GET_POSEs differ by {moved}°");
    mock.shutdown().await;
    Ok(())
}

#[tokio::test]
async fn item18_the_mock_tracker_answers_a_non_utf8_line() -> Result<()> {
    use tokio::io::{AsyncBufReadExt, AsyncWriteExt};
    let cell = panel::builtin_cell()?;
    let mock = MockController::start(&cell, &Default::default(), MockOptions::default()).await?;
    let s = tokio::net::TcpStream::connect(mock.tracker_addr()).await?;
    let (r, mut w) = s.into_split();
    let mut lines = tokio::io::BufReader::new(r).lines();
    w.write_all(b"{\"id\":1,\"op\":\"hel\xff\xfelo\"}\n")
        .await?;
    let line = tokio::time::timeout(BOUND, lines.next_line())
        .await??
        .context("connection dropped")?;
    let v: serde_json::Value = serde_json::from_str(&line)?;
    assert_eq!(v["ok"], false, "{line}");
    assert!(
        v["error"].as_str().unwrap_or_default().contains("UTF-8"),
        "{line}"
    );
    w.write_all(b"{\"id\":2,\"op\":\"hello\"}\n").await?;
    let line = tokio::time::timeout(BOUND, lines.next_line())
        .await??
        .context("connection dropped")?;
    let v: serde_json::Value = serde_json::from_str(&line)?;
    assert_eq!(
        (v["id"].as_u64(), v["ok"].as_bool()),
        (Some(2), Some(true)),
        "{line}"
    );
    mock.shutdown().await;
    Ok(())
}
