//! `reentry stream --cell FILE --correction reentry.json [--rsi-config FILE] [--listen ADDR]
//! [--frame product|robot] [--mode cartesian|axis] [--duration S] [--busy-poll MS]
//! [--cpu N] [--json]`: live
//! correction over RSI. Answers every `<Rob>` datagram of the controller with a `<Sen>`
//! reply carrying the re-entry correction (ΔT from reentry.json), ramped in and
//! rate-limited by the cell's `[rsi]` limits, until Ctrl-C, SIGTERM or SIGHUP (a `Stop`
//! reply, exit 0), the
//! end of `--duration` (the same), the controller falling silent for `rsi.link_timeout_ms`
//! (exit 1), or a correction that would pass a limit (a `Stop`/`EStr` reply, exit 1). On
//! exit the counters (late replies, the controller's `Delay`, IPOC gaps, foreign and
//! malformed datagrams, handling and compute latency) are printed, or written as JSON with
//! `--json`.
//!
//! The server is a dedicated thread (in the benchmark it answered at least as fast as a
//! tokio task, docs/stream.md), sleeping in `recv` or, with `--busy-poll`, spinning
//! while the controller streams; `--cpu` pins it. The RSI config (the layout of both
//! directions) is `--rsi-config`, else the cell's `controller.rsi_config`, else the one
//! `controller-files` generates. `--frame product` (default) is for the nominal program
//! running under the calibrated product base (BASE_DATA = B_T_P, the `krl` mode `base`
//! program without re-running its set-base program); `--frame robot` for a program in
//! `$NULLFRAME`. This module parses and prints; the logic is `reentry_stream`.

use anyhow::Context;
use protocols::rsi::config::RsiConfig;
use reentry_kinematics::frames::Transform;
use reentry_station::cell::Cell;
use reentry_station::station::{Accept, ReentryFile, unix_now};
use reentry_stream::{Control, EndReason, Mode, Report, Settings, Streamer, Target, Wait, bind};
use serde::Serialize;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// The frame the controller's RSI poses are in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Frame {
    /// The calibrated product base B_T_P (the nominal program's BASE_DATA).
    Product,
    /// The robot base (`$BASE = $NULLFRAME`).
    Robot,
}

/// The correction to send.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ModeArg {
    /// Cartesian `RKorr`.
    Cartesian,
    /// Axis `AK` through the nominal model's IK.
    Axis,
}

/// Arguments of `stream`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The cell file (TOML).
    #[arg(long)]
    pub cell: PathBuf,
    /// reentry.json of the compensation to stream.
    #[arg(long)]
    pub correction: PathBuf,
    /// RSI Ethernet config XML (default: the cell's, else the generated one).
    #[arg(long)]
    pub rsi_config: Option<PathBuf>,
    /// UDP address to listen on (default: the cell's `controller.rsi_listen`).
    #[arg(long)]
    pub listen: Option<String>,
    /// The frame the program's poses (RIst/RSol) are in.
    #[arg(long, value_enum, default_value = "product")]
    pub frame: Frame,
    /// Correction to send (default: RKorr if the config receives it, else AK).
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    /// Stop after this many seconds (sending `Stop`); at most one day (86 400 s).
    #[arg(long)]
    pub duration: Option<f64>,
    /// Busy-poll the socket while the controller is streaming (spin up to this many ms
    /// after each datagram, then sleep until the next). Takes the kernel's wake-up off
    /// every cycle at the price of one core kept busy; 0 (default) sleeps in `recv`.
    #[arg(long, value_name = "MS", default_value_t = 0.0)]
    pub busy_poll: f64,
    /// Pin the RSI thread to this CPU (0-based), ideally one isolated from other work
    /// (`isolcpus`); combine with `chrt -f 80` for real-time priority.
    #[arg(long, value_name = "N")]
    pub cpu: Option<usize>,
    /// Stream a compensation that `compensate --force` wrote past its plausibility
    /// check (reentry.json `forced`); refused without this flag.
    #[arg(long)]
    pub accept_forced: bool,
    /// Stream a compensation older than the cell's `compensation.max_age_h`.
    #[arg(long)]
    pub accept_stale: bool,
    /// Print the report as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Station history (`--db`, `--no-history`; default history.sqlite next to
    /// reentry.json).
    #[command(flatten)]
    pub history: crate::history_hook::HistoryArgs,
}

#[derive(Debug, Serialize)]
struct Out {
    listen: String,
    rsi_config: String,
    frame: Frame,
    #[serde(flatten)]
    report: Report,
}

/// Run `stream`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    let json = a.json;
    let mut history = crate::history_hook::History::open(&a.history, &a.correction, &a.cell)?;
    let (cell_path, correction) = (a.cell.clone(), a.correction.clone());
    let out = serve(a, |addr| {
        eprintln!("reentry stream: listening for RSI on {addr} (Ctrl-C stops)")
    })?;
    if matches!(out.report.end, Some(EndReason::Requested { .. })) {
        history.record(|h| {
            let rf = ReentryFile::load(&correction)?;
            let inputs = [
                ("cell", cell_path.as_path()),
                ("correction", correction.as_path()),
            ];
            let detail = serde_json::to_value(&out).unwrap_or_default();
            let kind = reentry_history::Kind::Stream;
            Ok(vec![h.generated(kind, &inputs, &[], Some(&rf), detail)?])
        })?;
    }
    if json {
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        print(&out);
    }
    Ok(match &out.report.end {
        Some(EndReason::Requested { .. }) => ExitCode::SUCCESS,
        Some(e) => {
            eprintln!("error: stream ended: {e}");
            ExitCode::from(1)
        }
        None => ExitCode::from(1),
    })
}

/// Sets the stream up from the arguments, calls `bound` with the listening address, and
/// serves until the stream ends.
fn serve(a: Args, bound: impl FnOnce(SocketAddr)) -> anyhow::Result<Out> {
    let cell = Cell::load(&a.cell)?;
    let rf = ReentryFile::load(&a.correction)?;
    let accept = Accept::new(cell.compensation.max_age_h, a.accept_forced, a.accept_stale);
    rf.check_usable(&a.correction, &cell.name, unix_now(), &accept)?;
    let delta = rf.correction(&a.correction)?;
    let base = match a.frame {
        Frame::Robot => Transform::identity(),
        // product_in_base = ΔT·B_T_P.
        Frame::Product => delta.inverse() * rf.product_in_base(&a.correction)?,
    };
    let listen = a
        .listen
        .unwrap_or_else(|| cell.controller.rsi_listen.clone());
    let config_path = a
        .rsi_config
        .clone()
        .or_else(|| cell.controller.rsi_config.as_ref().map(|p| cell.resolve(p)));
    let (config, config_name) = match &config_path {
        Some(p) => {
            let text = reentry_station::fsutil::read_text(p)?;
            let c = RsiConfig::from_xml(&text).with_context(|| format!("{}", p.display()))?;
            c.check_streamable().with_context(|| {
                format!("{}: the stream cannot run this RSI config", p.display())
            })?;
            (c, p.display().to_string())
        }
        None => {
            let (ip, port) = match listen.parse::<SocketAddr>() {
                Ok(s) => (s.ip().to_string(), s.port()),
                Err(_) => ("0.0.0.0".to_string(), protocols::rsi::config::DEFAULT_PORT),
            };
            (
                RsiConfig::adapter_default(&ip, port),
                "generated (controller-files default)".to_string(),
            )
        }
    };
    let mut settings = Settings::try_from(&cell)?;
    settings.mode = a.mode.map(|m| match m {
        ModeArg::Cartesian => Mode::Cartesian,
        ModeArg::Axis => Mode::Axis,
    });
    let streamer = Streamer::new(&config, settings, Target::new(delta, base))?;
    let deadline = match a.duration {
        None => None,
        Some(s) => Some(deadline_after(s)?),
    };
    let wait = match a.busy_poll {
        0.0 => Wait::Block,
        ms if ms.is_finite() && ms > 0.0 && ms <= 1000.0 => {
            Wait::Spin(Duration::from_secs_f64(ms / 1000.0))
        }
        ms => anyhow::bail!("--busy-poll must be between 0 and 1000 ms, got {ms}"),
    };
    let cpu = a.cpu;
    let socket = bind(&listen)?;
    let local = socket.local_addr().context("RSI socket address")?;
    bound(local);
    let control = Control::new();
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .context("starting the signal handler")?;
    let ctl = control.clone();
    let report = rt.block_on(async move {
        // The server is a dedicated OS thread (tokio's blocking pool); this task only
        // waits for a signal to stop.
        let stop = stop_signal()?;
        let c = ctl.clone();
        let mut server = tokio::task::spawn_blocking(move || {
            if let Some(n) = cpu {
                reentry_stream::pin_to_cpu(n)?;
            }
            reentry_stream::run_thread(&socket, streamer, &c, deadline, wait)
        });
        anyhow::Ok(tokio::select! {
            r = &mut server => r,
            why = stop => {
                ctl.stop(why);
                server.await
            }
        })
    })?;
    let report = report.context("the RSI server thread failed")??;
    Ok(Out {
        listen: local.to_string(),
        rsi_config: config_name,
        frame: a.frame,
        report,
    })
}

/// The longest `--duration`: one day.
const MAX_DURATION_S: f64 = 86_400.0;

/// The instant `s` seconds from now; refused unless 0 ≤ s ≤ [`MAX_DURATION_S`].
fn deadline_after(s: f64) -> anyhow::Result<Instant> {
    let d = (0.0..=MAX_DURATION_S)
        .contains(&s)
        .then(|| Duration::try_from_secs_f64(s).ok())
        .flatten()
        .ok_or_else(|| {
            anyhow::anyhow!(
                "--duration must be a number of seconds in [0, {MAX_DURATION_S}] (one day), got {}",
                protocols::rsi::Short(s)
            )
        })?;
    Instant::now()
        .checked_add(d)
        .context("--duration: the clock cannot represent the end")
}

/// Resolves with the name of the first stop signal: Ctrl-C (SIGINT), SIGTERM (what
/// systemd, docker and `timeout` send) or SIGHUP (the terminal closed). Each one ends the
/// stream the same way: `Stop` sent, report printed, exit 0.
fn stop_signal() -> anyhow::Result<impl std::future::Future<Output = &'static str>> {
    #[cfg(unix)]
    {
        use tokio::signal::unix::{SignalKind, signal};
        let mut term = signal(SignalKind::terminate()).context("installing the SIGTERM handler")?;
        let mut hup = signal(SignalKind::hangup()).context("installing the SIGHUP handler")?;
        Ok(async move {
            tokio::select! {
                _ = tokio::signal::ctrl_c() => "Ctrl-C",
                _ = term.recv() => "SIGTERM",
                _ = hup.recv() => "SIGHUP",
            }
        })
    }
    #[cfg(not(unix))]
    {
        Ok(async move {
            let _ = tokio::signal::ctrl_c().await;
            "Ctrl-C"
        })
    }
}

fn print(o: &Out) {
    let r = &o.report;
    let end = r
        .end
        .as_ref()
        .map_or_else(|| "running".to_string(), ToString::to_string);
    println!("listen              {}", o.listen);
    println!("rsi config          {}", o.rsi_config);
    println!("mode / frame        {:?} / {:?}", r.mode, o.frame);
    println!(
        "controller          {}",
        r.controller.as_deref().unwrap_or("none seen")
    );
    println!(
        "ended               {end}{}",
        if r.stop_sent { " (Stop sent)" } else { "" }
    );
    println!(
        "datagrams           {} received, {} answered, {} foreign, {} malformed, {} stale, {} before lock-on",
        r.received, r.answered, r.foreign, r.malformed, r.stale, r.before_lock
    );
    if r.ipoc_jumps > 0 {
        println!(
            "IPOC jumps          {} ignored (last: {})",
            r.ipoc_jumps,
            r.last_ipoc_jump.as_deref().unwrap_or("-")
        );
    }
    println!(
        "link                {} IPOC gaps ({} cycles), {} late replies, {} replies missed, controller Delay {} (+{})",
        r.ipoc_gaps,
        r.missed_cycles,
        r.late_replies,
        r.replies_missed,
        r.controller_delay
            .map_or_else(|| "-".into(), |d| d.to_string()),
        r.controller_delay_increase
    );
    for (label, h) in [
        ("handling (to sent)", &r.handling),
        ("compute (to written)", &r.compute),
    ] {
        println!(
            "{label:<20}p50 {:.1} µs, p99 {:.1} µs, p99.9 {:.1} µs, max {:.1} µs",
            h.p50_us, h.p99_us, h.p999_us, h.max_us
        );
    }
    let k = r.correction;
    println!(
        "correction          X {:.4} Y {:.4} Z {:.4} A {:.5} B {:.5} C {:.5}{}",
        k[0],
        k[1],
        k[2],
        k[3],
        k[4],
        k[5],
        if r.converged {
            " (converged)"
        } else {
            " (ramping)"
        }
    );
    if r.mode == Mode::Axis {
        let a = r.axis_correction;
        println!(
            "axis correction     A1 {:.5} A2 {:.5} A3 {:.5} A4 {:.5} A5 {:.5} A6 {:.5}",
            a[0], a[1], a[2], a[3], a[4], a[5]
        );
    }
    println!(
        "largest step        {:.4} mm, {:.5}° (limits {} mm, {}°)",
        r.max_step_mm, r.max_step_deg, r.limits.max_step_mm, r.limits.max_step_deg
    );
    if let Some(e) = &r.last_error {
        println!("last bad datagram   {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocols::rsi::reply::SenLayout;
    use protocols::rsi::state::{RobLayout, RobState};
    use reentry_kinematics::frames::{FrameJson, Kuka};
    use reentry_station::station::Provenance;
    use std::net::UdpSocket;

    fn reentry_file(dir: &std::path::Path) -> PathBuf {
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
        rf.save(&p).unwrap();
        p
    }

    fn args(cell: PathBuf, correction: PathBuf) -> Args {
        Args {
            cell,
            correction,
            rsi_config: None,
            listen: Some("127.0.0.1:0".into()),
            frame: Frame::Product,
            mode: None,
            duration: Some(0.4),
            busy_poll: 0.0,
            cpu: None,
            accept_forced: false,
            accept_stale: false,
            json: true,
            history: Default::default(),
        }
    }

    #[test]
    fn streams_to_a_controller_until_the_duration_ends() {
        streams_until_the_duration_ends(0.0);
    }

    #[test]
    fn streams_the_same_when_busy_polling() {
        // 10 ms of spinning after each datagram: the controller below sends every ~1 ms,
        // so the server spins throughout, and falls back to sleeping at the end.
        streams_until_the_duration_ends(10.0);
    }

    #[test]
    fn parses_the_command_line() {
        use crate::commands::{Cli, Command};
        use clap::Parser;
        let cli = Cli::try_parse_from([
            "reentry",
            "stream",
            "--cell",
            "c.toml",
            "--correction",
            "r.json",
            "--busy-poll",
            "8",
            "--cpu",
            "1",
            "--mode",
            "axis",
        ])
        .unwrap();
        let Command::Stream(a) = cli.command else {
            panic!("not stream")
        };
        assert_eq!(
            (a.busy_poll, a.cpu, a.mode),
            (8.0, Some(1), Some(ModeArg::Axis))
        );
        assert_eq!(a.frame, Frame::Product);
        let e = Cli::try_parse_from([
            "reentry",
            "stream",
            "--cell",
            "c",
            "--correction",
            "r",
            "--cpu",
            "-1",
        ]);
        assert_eq!(e.unwrap_err().exit_code(), 2);
    }

    #[test]
    fn a_bad_busy_poll_is_refused_before_listening_and_a_bad_cpu_before_streaming() {
        let dir = tempfile::tempdir().unwrap();
        let cell = dir.path().join("cell.toml");
        std::fs::write(&cell, "name = \"t\"\n").unwrap();
        let correction = reentry_file(dir.path());
        for ms in [-1.0, f64::NAN, 5000.0] {
            let mut a = args(cell.clone(), correction.clone());
            a.busy_poll = ms;
            let e = serve(a, |_| panic!("listened")).unwrap_err().to_string();
            assert!(e.contains("--busy-poll"), "{e}");
        }
        let mut a = args(cell, correction);
        a.cpu = Some(100_000);
        a.duration = Some(0.0);
        let e = format!("{:#}", serve(a, |_| {}).unwrap_err());
        assert!(e.contains("CPU 100000"), "{e}");
    }

    fn streams_until_the_duration_ends(busy_poll: f64) {
        let dir = tempfile::tempdir().unwrap();
        let cell = dir.path().join("cell.toml");
        // The controller below waits for each reply: name it (any port of 127.0.0.1), so
        // the stream answers its first datagram instead of waiting to lock on.
        std::fs::write(
            &cell,
            "name = \"t\"\n[controller]\nrsi_controller = \"127.0.0.1\"\n[rsi]\nlink_timeout_ms = 2000\n",
        )
        .unwrap();
        let mut args = args(cell, reentry_file(dir.path()));
        args.busy_poll = busy_poll;
        let (tx, rx) = std::sync::mpsc::channel();
        let ctrl = std::thread::spawn(move || {
            let server: SocketAddr = rx.recv().unwrap();
            let sock = UdpSocket::bind("127.0.0.1:0").unwrap();
            sock.set_read_timeout(Some(Duration::from_millis(500)))
                .unwrap();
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
            let (mut buf, mut out) = (vec![0u8; 4096], Vec::new());
            for i in 0..2000u64 {
                st.ipoc = 4 * (i + 1);
                out.clear();
                rob.encode(&st, &mut out).unwrap();
                sock.send_to(&out, server).unwrap();
                let Ok((n, _)) = sock.recv_from(&mut buf) else {
                    break;
                };
                let r = sen.decode(&buf[..n]).unwrap();
                assert_eq!(r.ipoc, st.ipoc);
                if r.stop == Some(true) {
                    return i + 1;
                }
                std::thread::sleep(Duration::from_millis(1));
            }
            0
        });
        let out = serve(args, |a| tx.send(a).unwrap()).unwrap();
        let replies = ctrl.join().unwrap();
        assert!(replies > 10, "{replies}");
        let r = &out.report;
        assert!(r.stop_sent);
        assert_eq!(r.answered, replies);
        assert!(matches!(r.end, Some(EndReason::Requested { .. })));
        assert_eq!(r.mode, Mode::Cartesian);
        assert!(r.max_step_mm > 0.0 && r.max_step_mm <= r.limits.max_step_mm + 1e-12);
        // The target is ΔT expressed in the product base, at the pose the controller sent.
        let delta = Kuka::new(2.0, -1.0, 0.5, 0.02, 0.01, -0.03).to_transform();
        let b_t_p = Kuka::new(2200.0, -400.0, 500.0, 90.0, 0.0, 0.0).to_transform();
        let x = Kuka::new(300.0, 200.0, 100.0, 0.0, 90.0, 0.0).to_transform();
        let want = reentry_stream::correction::korr_for(&(b_t_p.inverse() * delta * b_t_p), &x);
        for (g, w) in r.target.iter().zip(&want) {
            assert!((g - w).abs() < 1e-6, "{:?} vs {want:?}", r.target);
        }
        let v = serde_json::to_value(&out).unwrap();
        assert_eq!(v["frame"], "product");
        assert_eq!(v["end"]["kind"], "requested");
        assert!(v["handling"]["p999_us"].as_f64().is_some());
        assert_eq!(v["compute"]["count"], v["handling"]["count"]);
        assert!(r.compute.p50_us <= r.handling.p50_us, "{:?}", r.compute);
    }

    #[test]
    fn a_correction_for_another_cell_or_a_forced_one_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let cell = dir.path().join("cell.toml");
        let correction = reentry_file(dir.path());
        std::fs::write(&cell, "name = \"other\"\n").unwrap();
        let e = format!(
            "{:#}",
            serve(args(cell.clone(), correction.clone()), |_| panic!(
                "listened"
            ))
            .unwrap_err()
        );
        assert!(
            e.contains("computed for cell `t`") && e.contains("cell `other`"),
            "{e}"
        );
        std::fs::write(&cell, "name = \"t\"\n").unwrap();
        let mut rf = ReentryFile::load(&correction).unwrap();
        rf.forced = true;
        rf.save(&correction).unwrap();
        let e = format!(
            "{:#}",
            serve(args(cell.clone(), correction.clone()), |_| panic!(
                "listened"
            ))
            .unwrap_err()
        );
        assert!(e.contains("--accept-forced"), "{e}");
        let mut a = args(cell, correction);
        a.accept_forced = true;
        a.duration = Some(0.0);
        let out = serve(a, |_| {}).unwrap();
        assert!(
            matches!(out.report.end, Some(EndReason::Requested { .. })),
            "{:?}",
            out.report.end
        );
    }

    #[test]
    fn a_missing_correction_file_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let cell = dir.path().join("cell.toml");
        std::fs::write(&cell, "name = \"t\"\n").unwrap();
        let mut args = args(cell, dir.path().join("nope.json"));
        args.frame = Frame::Robot;
        args.duration = Some(0.0);
        let e = serve(args, |_| {}).unwrap_err().to_string();
        assert!(e.contains("nope.json"), "{e}");
    }
}
