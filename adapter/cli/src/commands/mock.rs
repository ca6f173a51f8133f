//! `reentry mock --cell FILE [--real-time [--time-scale F]] [--any-port] [--seed N]
//! [--json]`: run the simulated cell on its own (EKI server, tracker, scanner, RSI
//! client) until Ctrl-C, so that the other commands (`calibrate`, `compensate`,
//! `validate`, `stream`) can be run against it by hand.
//!
//! It binds the addresses the cell file names (`[controller] eki`, the `tcp://` sources
//! of `[tracker]` and `[scanner]`), or 127.0.0.1 with ports the OS picks (`--any-port`),
//! and prints them (one JSON object on one line with `--json`). Commands on stdin, one
//! per line, answered on stdout (JSON lines with `--json`):
//!
//! - `reenter [SEED]`: a platform re-entry (new true base); prints the true ΔT.
//! - `truth`: the true frames (M_T_B, M_T_B', M_T_P, ΔT) and the true TCP in {M}.
//! - `status`: joints, the reported pose, EKI and RSI counters, a latched fault.
//! - `rsi-on ADDR [CONFIG.xml]`: start RSI towards the adapter at ADDR (config: the
//!   file, else the cell's `controller.rsi_config`, else the adapter's default), cycle
//!   and Timeout from the cell; `rsi-off`: stop it.
//! - `ack`: acknowledge a latched fault (after an RSI error); `quit`: stop.
//!
//! `--krl-eki` serves EKI with the generated KRL EKI server program (the one
//! `reentry controller-files` writes) in the KRL interpreter instead of the Rust server.
//!
//! With `--run PROGRAM.src` it does not serve: it executes a generated drilling program
//! on the simulated cell and reports where the true TCP drilled (`mock_run`).
//!
//! This command only wires the mock of `reentry_fixtures::mock` to a terminal; what the
//! mock models is documented there.

use anyhow::{Context, bail};
use protocols::rsi::config::RsiConfig;
use reentry_fixtures::mock::{
    self, MockController, MockHandle, MockOptions, RsiSettings, RsiStatus, Timing,
};
use reentry_fixtures::truth::SimConfig;
use reentry_kinematics::frames::{FrameJson, Kuka};
use reentry_station::cell::Cell;
use serde_json::json;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use tokio::sync::mpsc;

/// Arguments of `mock`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The cell file (TOML); its `[sim]` table configures the simulation.
    #[arg(long)]
    pub cell: PathBuf,
    /// Motions take their real duration (default: they complete at once).
    #[arg(long)]
    pub real_time: bool,
    /// With `--real-time`: run motions this many times faster than real time.
    #[arg(long, default_value_t = 1.0, requires = "real_time")]
    pub time_scale: f64,
    /// Bind 127.0.0.1 on ports the OS picks instead of the cell's addresses.
    #[arg(long)]
    pub any_port: bool,
    /// Seed of the simulated truth (overrides `[sim] seed`).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Print the addresses and every answer as JSON lines.
    #[arg(long)]
    pub json: bool,
    /// Serve EKI with the generated KRL EKI server program (run in the KRL interpreter)
    /// instead of the mock's Rust server; instant motions only, of the faults only drops.
    #[arg(long, conflicts_with = "real_time")]
    pub krl_eki: bool,
    /// Instead of serving: execute this generated drilling program (with its .dat,
    /// modules and set-base program from the same directory) on the simulated cell and
    /// report per hole the true TCP against the true hole (see `mock_run`).
    #[arg(long, value_name = "PROGRAM.src")]
    pub run: Option<PathBuf>,
    /// With `--run`: the holes file (default: the cell's work holes).
    #[arg(long, requires = "run")]
    pub holes: Option<PathBuf>,
    /// With `--run`: a platform re-entry with this seed before the program runs.
    #[arg(long, requires = "run")]
    pub reenter: Option<u64>,
}

/// A command read from stdin.
#[derive(Debug, Clone, PartialEq)]
enum Line {
    Reenter(Option<u64>),
    Truth,
    Status,
    RsiOn(SocketAddr, Option<PathBuf>),
    RsiOff,
    Ack,
    Quit,
    Empty,
}

fn parse_line(s: &str) -> Result<Line, String> {
    let mut w = s.split_whitespace();
    let Some(cmd) = w.next() else {
        return Ok(Line::Empty);
    };
    let rest: Vec<&str> = w.collect();
    let none = |l: Line| {
        if rest.is_empty() {
            Ok(l)
        } else {
            Err(format!("`{cmd}` takes no argument"))
        }
    };
    match cmd {
        "reenter" => match rest.as_slice() {
            [] => Ok(Line::Reenter(None)),
            [s] => s
                .parse()
                .map(|n| Line::Reenter(Some(n)))
                .map_err(|e| format!("seed `{s}`: {e}")),
            _ => Err("usage: reenter [SEED]".into()),
        },
        "truth" => none(Line::Truth),
        "status" => none(Line::Status),
        "rsi-on" => match rest.as_slice() {
            [a] | [a, _] => {
                let addr = a.parse().map_err(|e| format!("address `{a}`: {e}"))?;
                Ok(Line::RsiOn(addr, rest.get(1).map(PathBuf::from)))
            }
            _ => Err("usage: rsi-on ADDR [CONFIG.xml]".into()),
        },
        "rsi-off" => none(Line::RsiOff),
        "ack" => none(Line::Ack),
        "quit" | "exit" => none(Line::Quit),
        other => Err(format!(
            "unknown command `{other}` (reenter [SEED] | truth | status | rsi-on ADDR [CONFIG] | rsi-off | ack | quit)"
        )),
    }
}

/// Run `mock`.
pub fn run(a: Args) -> anyhow::Result<ExitCode> {
    if a.real_time && !(a.time_scale.is_finite() && a.time_scale > 0.0) {
        bail!(
            "--time-scale must be a positive number, got {}",
            a.time_scale
        );
    }
    let cell = Cell::load(&a.cell)?;
    let mut sim = SimConfig::from_cell(&cell).context("the cell's [sim] table")?;
    if let Some(s) = a.seed {
        sim.seed = s;
    }
    if let Some(program) = &a.run {
        return super::mock_run::run(&a, &cell, &sim, program);
    }
    let mut opts = if a.any_port {
        MockOptions::default()
    } else {
        mock::options_from_cell(&cell)?
    };
    if a.real_time {
        opts.timing = Timing::Scaled(a.time_scale);
    }
    if a.krl_eki {
        opts.eki_endpoint = mock::EkiEndpoint::Krl;
    }
    let rt = tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()
        .context("starting the async runtime")?;
    let r = rt.block_on(serve(&a, &cell, &sim, opts));
    // The stdin reader thread may still be blocked in a read: do not wait for it.
    rt.shutdown_background();
    r
}

/// Serve the mock: print its addresses, then answer stdin until `quit` or Ctrl-C.
async fn serve(
    a: &Args,
    cell: &Cell,
    sim: &SimConfig,
    opts: MockOptions,
) -> anyhow::Result<ExitCode> {
    let timing = opts.timing;
    let mock = MockController::start(cell, sim, opts)
        .await
        .context("starting the mock controller")?;
    print_banner(a, cell, sim, &mock, timing);
    let mut rx = read_stdin();
    let mut console = Console {
        json: a.json,
        cell,
        sim,
        mock: &mock,
        reentries: 0,
    };
    let mut stdin_open = true;
    loop {
        let line = tokio::select! {
            c = tokio::signal::ctrl_c() => {
                c.context("waiting for Ctrl-C")?;
                break;
            }
            l = rx.recv(), if stdin_open => l,
        };
        let Some(line) = line else {
            // stdin closed (e.g. run in the background): keep serving until Ctrl-C.
            stdin_open = false;
            continue;
        };
        if !console.answer(&line).await {
            break;
        }
    }
    mock.shutdown().await;
    Ok(ExitCode::SUCCESS)
}

/// The mock's addresses, timing and seed (and, as text, the stdin commands).
fn print_banner(a: &Args, cell: &Cell, sim: &SimConfig, mock: &MockHandle, timing: Timing) {
    let timing_s = match timing {
        Timing::Instant => "instant".to_string(),
        Timing::Scaled(1.0) => "real time".to_string(),
        Timing::Scaled(f) => format!("real time ×{f}"),
    };
    if a.json {
        println!(
            "{}",
            json!({
                "eki": mock.eki_addr().to_string(),
                "tracker": format!("tcp://{}", mock.tracker_addr()),
                "scanner": format!("tcp://{}", mock.scanner_addr()),
                "timing": timing_s,
                "seed": sim.seed,
            })
        );
    } else {
        println!(
            "mock controller for `{}` (sim seed {}, motions {timing_s})",
            cell.name, sim.seed
        );
        println!("eki      {}", mock.eki_addr());
        println!("tracker  tcp://{}", mock.tracker_addr());
        println!("scanner  tcp://{}", mock.scanner_addr());
        println!(
            "stdin: reenter [SEED] | truth | status | rsi-on ADDR [CONFIG.xml] | rsi-off | ack | quit — Ctrl-C stops"
        );
    }
}

/// The lines of stdin, read on their own thread.
fn read_stdin() -> mpsc::Receiver<String> {
    let (tx, rx) = mpsc::channel::<String>(16);
    // A plain thread: tokio's stdin would keep the runtime from shutting down.
    std::thread::spawn(move || {
        let stdin = std::io::stdin();
        let mut line = String::new();
        loop {
            line.clear();
            match stdin.read_line(&mut line) {
                Ok(0) | Err(_) => return,
                Ok(_) => {
                    if tx.blocking_send(line.clone()).is_err() {
                        return;
                    }
                }
            }
        }
    });
    rx
}

/// What the commands on stdin act on, and the re-entries so far.
struct Console<'a> {
    json: bool,
    cell: &'a Cell,
    sim: &'a SimConfig,
    mock: &'a MockHandle,
    reentries: u64,
}

impl Console<'_> {
    /// Carry out one line of stdin and answer it; false on `quit`.
    async fn answer(&mut self, line: &str) -> bool {
        let (json, mock) = (self.json, self.mock);
        let cmd = match parse_line(line) {
            Ok(c) => c,
            Err(e) => {
                say(
                    json,
                    json!({"ok": false, "error": e}),
                    &format!("error: {e}"),
                );
                return true;
            }
        };
        match cmd {
            Line::Empty => {}
            Line::Quit => return false,
            Line::Reenter(seed) => self.reenter(seed),
            Line::Truth => print_truth(mock, json),
            Line::Status => print_status(mock, json),
            Line::RsiOn(addr, file) => match rsi_on(mock, self.cell, addr, file).await {
                Ok(local) => say(
                    json,
                    json!({"ok": true, "rsi_from": local.to_string(), "rsi_to": addr.to_string()}),
                    &format!("RSI on: {local} → {addr}"),
                ),
                Err(e) => say(
                    json,
                    json!({"ok": false, "error": format!("{e:#}")}),
                    &format!("error: {e:#}"),
                ),
            },
            Line::RsiOff => {
                mock.stop_rsi().await;
                print_rsi(&mock.rsi_status(), json);
            }
            Line::Ack => {
                mock.acknowledge();
                say(json, json!({"ok": true}), "fault acknowledged");
            }
        }
        true
    }

    /// A platform re-entry with `seed` (default: the sim seed plus the re-entries so
    /// far); prints the true ΔT.
    fn reenter(&mut self, seed: Option<u64>) {
        self.reentries += 1;
        let seed = seed.unwrap_or(self.sim.seed.wrapping_add(self.reentries));
        self.mock.reenter(seed);
        let dt = self.mock.correction();
        let k = Kuka::from_transform(&dt);
        say(
            self.json,
            json!({"ok": true, "reentry_seed": seed, "correction": FrameJson::from_transform(&dt)}),
            &format!(
                "re-entered (seed {seed}); true ΔT = B'_T_B: X {:.3} Y {:.3} Z {:.3} A {:.4} B {:.4} C {:.4}",
                k.x, k.y, k.z, k.a, k.b, k.c
            ),
        );
    }
}

fn say(json: bool, value: serde_json::Value, text: &str) {
    if json {
        println!("{value}");
    } else {
        println!("{text}");
    }
}

async fn rsi_on(
    mock: &MockHandle,
    cell: &Cell,
    addr: SocketAddr,
    file: Option<PathBuf>,
) -> anyhow::Result<SocketAddr> {
    let path = file.or_else(|| cell.controller.rsi_config.as_ref().map(|p| cell.resolve(p)));
    let config = match path {
        Some(p) => {
            let text = reentry_station::fsutil::read_text(&p)?;
            RsiConfig::from_xml(&text).with_context(|| format!("{}", p.display()))?
        }
        None => RsiConfig::adapter_default(&addr.ip().to_string(), addr.port()),
    };
    Ok(mock
        .start_rsi(RsiSettings::from_cell(cell, addr, config))
        .await?)
}

fn print_truth(mock: &MockHandle, json: bool) {
    let frames = [
        ("base_in_tracker", mock.base_in_tracker()),
        ("current_base_in_tracker", mock.current_base_in_tracker()),
        ("product_in_tracker", mock.product_in_tracker()),
        ("correction", mock.correction()),
    ];
    let tcp = mock.true_tcp_in_tracker();
    if json {
        let mut v = serde_json::Map::new();
        for (k, t) in &frames {
            v.insert(
                (*k).into(),
                serde_json::to_value(FrameJson::from_transform(t)).unwrap_or_default(),
            );
        }
        v.insert("tcp_in_tracker".into(), json!([tcp.x, tcp.y, tcp.z]));
        println!("{}", serde_json::Value::Object(v));
    } else {
        for (k, t) in &frames {
            let f = Kuka::from_transform(t);
            println!(
                "{k:<24} X {:.4} Y {:.4} Z {:.4} A {:.5} B {:.5} C {:.5}",
                f.x, f.y, f.z, f.a, f.b, f.c
            );
        }
        println!(
            "{:<24} {:.4} {:.4} {:.4}",
            "tcp_in_tracker", tcp.x, tcp.y, tcp.z
        );
    }
}

fn print_status(mock: &MockHandle, json: bool) {
    let q = mock.joints();
    let (pose, s, t) = mock.reported_pose();
    // No "-0.0000" in the output.
    let pose = Kuka::from_transform(&pose.to_transform());
    let pose = Kuka::new(
        pose.x + 0.0,
        pose.y + 0.0,
        pose.z + 0.0,
        pose.a + 0.0,
        pose.b + 0.0,
        pose.c + 0.0,
    );
    let e = mock.eki_stats();
    let ctl = mock.controller();
    if json {
        println!(
            "{}",
            json!({
                "joints": q,
                "reported_pose": pose, "s": s, "t": t,
                "base": ctl.base_no, "tool": ctl.tool_no,
                "last_id": mock.last_id(),
                "eki": {"connections": e.connections, "refused_connections": e.refused_connections,
                        "messages": e.messages, "motions": e.motions, "stale": e.stale, "dropped": e.dropped},
                "motion_time_s": mock.motion_time().as_secs_f64(),
                "fault": mock.fault(),
            })
        );
    } else {
        println!(
            "joints   {:.4} {:.4} {:.4} {:.4} {:.4} {:.4}",
            q[0], q[1], q[2], q[3], q[4], q[5]
        );
        println!(
            "pose     X {:.4} Y {:.4} Z {:.4} A {:.4} B {:.4} C {:.4} S {s} T {t} (base {}, tool {})",
            pose.x, pose.y, pose.z, pose.a, pose.b, pose.c, ctl.base_no, ctl.tool_no
        );
        println!(
            "eki      last Id {}, {} connections ({} refused), {} messages, {} motions, {} stale, {} dropped; {:.1} s of motion",
            mock.last_id(),
            e.connections,
            e.refused_connections,
            e.messages,
            e.motions,
            e.stale,
            e.dropped,
            mock.motion_time().as_secs_f64()
        );
        if let Some(f) = mock.fault() {
            println!("fault    {f}");
        }
    }
    print_rsi(&mock.rsi_status(), json);
}

fn print_rsi(r: &RsiStatus, json: bool) {
    let stopped = r.stopped.as_ref().map(|s| format!("{s:?}"));
    if json {
        println!(
            "{}",
            json!({"rsi": {
                "running": r.running, "cycles": r.cycles, "replies": r.replies, "late": r.late,
                "lost_sent": r.lost_sent, "lost_replies": r.lost_replies, "bad_replies": r.bad_replies,
                "stale_replies": r.stale_replies, "ipoc": r.ipoc,
                "rkorr": r.correction.rkorr, "ak": r.correction.ak, "stopped": stopped,
            }})
        );
    } else {
        println!(
            "rsi      {}, {} cycles, {} replies, {} late, correction RKorr {:?} AK {:?}{}",
            if r.running { "running" } else { "off" },
            r.cycles,
            r.replies,
            r.late,
            r.correction.rkorr,
            r.correction.ak,
            stopped
                .map(|s| format!(", stopped: {s}"))
                .unwrap_or_default()
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Debug, Parser)]
    struct T {
        #[command(flatten)]
        a: Args,
    }

    #[test]
    fn flags_parse_and_time_scale_needs_real_time() {
        let t = T::try_parse_from(["x", "--cell", "c.toml", "--real-time", "--time-scale", "4"]);
        assert!(matches!(t, Ok(T { a }) if a.real_time && a.time_scale == 4.0));
        assert!(T::try_parse_from(["x", "--cell", "c.toml", "--time-scale", "4"]).is_err());
        assert!(T::try_parse_from(["x"]).is_err());
    }

    #[test]
    fn stdin_commands_parse() {
        assert_eq!(parse_line("reenter 7\n"), Ok(Line::Reenter(Some(7))));
        assert_eq!(parse_line("reenter"), Ok(Line::Reenter(None)));
        assert_eq!(parse_line("  \n"), Ok(Line::Empty));
        assert_eq!(
            parse_line("rsi-on 127.0.0.1:49152 c.xml"),
            Ok(Line::RsiOn(
                "127.0.0.1:49152".parse().unwrap(),
                Some(PathBuf::from("c.xml"))
            ))
        );
        assert!(parse_line("rsi-on nowhere").is_err());
        assert!(parse_line("truth 1").is_err());
        assert!(parse_line("jump").is_err());
        assert_eq!(parse_line("quit"), Ok(Line::Quit));
    }
}
