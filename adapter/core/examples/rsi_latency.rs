//! RSI latency benchmark on loopback: a fake controller sends `<Rob>` datagrams (the
//! adapter's default RSI config, or `--config FILE`) and waits for each reply; three
//! servers answer in the same run, interleaved in rounds so that machine load hits them
//! alike:
//!
//! - `echo`: a bare UDP echo on a dedicated thread (the floor),
//! - `thread`: [`reentry_core::stream::run_blocking`] — the streamer on a dedicated thread
//!   with a blocking socket (what `reentry stream` uses),
//! - `tokio`: [`reentry_core::stream::run_tokio`] on a current-thread tokio runtime.
//!
//! Reported per server: its own handling (datagram received → reply sent, measured inside
//! the server) and the sender's round trip (before `send` → after `recv`), p50 / p99 /
//! p99.9 / max, and the replies later than one RSI cycle (4 ms).
//!
//! ```text
//! cargo run --release -p reentry-core --example rsi_latency -- [--cycles N] [--rounds R]
//!     [--period-us P] [--config RSI.xml] [--json]
//! ```
//! `--cycles` per server (default 100 000), split over `--rounds` (default 10);
//! `--period-us 0` (default) sends the next datagram as soon as the reply is in, `4000`
//! paces the sender like a controller (then 100 000 cycles take 400 s per server).

use anyhow::{Context, bail};
use protocols::Cartesian;
use protocols::rsi::config::RsiConfig;
use protocols::rsi::reply::SenLayout;
use protocols::rsi::state::{RobLayout, RobState};
use reentry_core::cell::RsiSection;
use reentry_core::frames::{Kuka, Transform};
use reentry_core::robot::RobotModel;
use reentry_core::stream::latency::{Histogram, Summary};
use reentry_core::stream::{
    Control, Limits, Settings, Streamer, Target, Wait, pin_to_cpu, run_thread, run_tokio,
};
use std::net::{SocketAddr, UdpSocket};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const LATE: Duration = Duration::from_millis(4);

struct Opts {
    cycles: u64,
    rounds: u64,
    period: Duration,
    config: RsiConfig,
    spin: Duration,
    /// CPUs for the sender and for every server thread.
    pin: Option<(usize, usize)>,
    json: bool,
}

fn parse() -> anyhow::Result<Opts> {
    let mut o = Opts {
        cycles: 100_000,
        rounds: 10,
        period: Duration::ZERO,
        config: RsiConfig::adapter_default("127.0.0.1", 0),
        spin: Duration::from_millis(10),
        pin: Some((0, 1)),
        json: false,
    };
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        let mut val = || args.next().with_context(|| format!("{a} needs a value"));
        match a.as_str() {
            "--cycles" => o.cycles = val()?.parse()?,
            "--rounds" => o.rounds = val()?.parse()?,
            "--period-us" => o.period = Duration::from_micros(val()?.parse()?),
            "--config" => {
                let p = val()?;
                let text = std::fs::read_to_string(&p).with_context(|| format!("reading {p}"))?;
                o.config = RsiConfig::from_xml(&text).with_context(|| format!("parsing {p}"))?;
            }
            "--spin-us" => o.spin = Duration::from_micros(val()?.parse()?),
            "--pin" => {
                let v = val()?;
                o.pin = match v.as_str() {
                    "none" => None,
                    _ => {
                        let (a, b) = v.split_once(',').context("--pin SENDER,SERVER or none")?;
                        Some((a.trim().parse()?, b.trim().parse()?))
                    }
                }
            }
            "--json" => o.json = true,
            other => bail!("unknown argument {other}"),
        }
    }
    if o.rounds == 0 || o.cycles < o.rounds {
        bail!("need --cycles ≥ --rounds ≥ 1");
    }
    Ok(o)
}

/// The fake controller's side of one server.
struct Sender {
    name: &'static str,
    sock: UdpSocket,
    server: SocketAddr,
    rtt: Histogram,
    late: u64,
    ipoc: u64,
}

impl Sender {
    fn new(name: &'static str, server: SocketAddr) -> anyhow::Result<Self> {
        let sock = UdpSocket::bind("127.0.0.1:0")?;
        sock.set_read_timeout(Some(Duration::from_secs(1)))?;
        Ok(Self {
            name,
            sock,
            server,
            rtt: Histogram::new(),
            late: 0,
            ipoc: 1_000_000,
        })
    }

    /// One cycle: encode, send, wait for the reply with this IPOC.
    fn cycle(
        &mut self,
        layout: &RobLayout,
        state: &mut RobState,
        out: &mut Vec<u8>,
        buf: &mut [u8],
        sen: Option<&SenLayout>,
    ) -> anyhow::Result<()> {
        self.ipoc += 4;
        state.ipoc = self.ipoc;
        out.clear();
        layout.encode(state, out)?;
        let t0 = Instant::now();
        self.sock.send_to(out, self.server)?;
        let n = loop {
            let (n, from) = self
                .sock
                .recv_from(buf)
                .with_context(|| format!("{}: no reply to IPOC {}", self.name, self.ipoc))?;
            if from == self.server {
                break n;
            }
        };
        let d = t0.elapsed();
        self.rtt.record(d);
        if d > LATE {
            self.late += 1;
        }
        let reply = buf.get(..n).context("reply length")?;
        match sen {
            // Check every streamer reply: right IPOC, a correction.
            Some(l) => {
                let r = l.decode(reply)?;
                if r.ipoc != self.ipoc {
                    bail!("{}: IPOC {} answered with {}", self.name, self.ipoc, r.ipoc);
                }
            }
            None => {
                if reply != out.as_slice() {
                    bail!("echo returned other bytes");
                }
            }
        }
        Ok(())
    }
}

fn echo_server(
    stop: Arc<AtomicBool>,
    wait: Wait,
    cpu: Option<usize>,
) -> anyhow::Result<(SocketAddr, std::thread::JoinHandle<Histogram>)> {
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    sock.set_read_timeout(Some(Duration::from_millis(5)))?;
    let addr = sock.local_addr()?;
    let spin = match wait {
        Wait::Block => Duration::ZERO,
        Wait::Spin(d) => d,
    };
    let h = std::thread::spawn(move || {
        if let Some(c) = cpu
            && let Err(e) = pin_to_cpu(c)
        {
            eprintln!("echo: {e}");
        }
        let mut hist = Histogram::new();
        let mut buf = vec![0u8; 65536];
        // The same wait as the streamer's `run_thread`: spin for `spin` after the last
        // datagram, else block.
        let mut last = None::<Instant>;
        let mut spinning = false;
        while !stop.load(Ordering::Relaxed) {
            let spin_now = last.is_some_and(|t| t.elapsed() < spin);
            if spin_now != spinning && sock.set_nonblocking(spin_now).is_ok() {
                spinning = spin_now;
            }
            match sock.recv_from(&mut buf) {
                Ok((n, from)) => {
                    let t0 = Instant::now();
                    last = Some(t0);
                    if let Some(b) = buf.get(..n)
                        && sock.send_to(b, from).is_ok()
                    {
                        hist.record(t0.elapsed());
                    }
                }
                Err(_) if spinning => std::hint::spin_loop(),
                Err(_) => {}
            }
        }
        hist
    });
    Ok((addr, h))
}

fn streamer(config: &RsiConfig) -> anyhow::Result<Streamer> {
    let settings = Settings {
        limits: Limits::from_cell(&RsiSection::default()),
        mode: None,
        cycle_ms: 4,
        // The servers idle while the others take their round.
        link_timeout: Duration::from_secs(600),
        controller: None,
        model: RobotModel::kr500_r2830(),
    };
    let delta = Kuka::new(2.4, -1.7, 0.9, 0.05, -0.03, 0.08).to_transform();
    Ok(Streamer::new(
        config,
        settings,
        Target::new(delta, Transform::identity()),
    )?)
}

#[derive(serde::Serialize)]
struct Row {
    server: &'static str,
    /// The echo this server is compared with (the same way of waiting).
    baseline: &'static str,
    handling: Summary,
    round_trip: Summary,
    late_at_4ms: u64,
}

/// A server under test and what it returns when it stops.
enum Running {
    Echo(Arc<AtomicBool>, std::thread::JoinHandle<Histogram>),
    Stream(
        Arc<Control>,
        std::thread::JoinHandle<anyhow::Result<reentry_core::stream::Report>>,
    ),
}

struct Server {
    name: &'static str,
    baseline: &'static str,
    running: Running,
    sender: Sender,
}

fn pin(cpu: Option<usize>) -> anyhow::Result<()> {
    if let Some(c) = cpu {
        pin_to_cpu(c)?;
    }
    Ok(())
}

fn stream_thread(
    config: &RsiConfig,
    wait: Wait,
    cpu: Option<usize>,
) -> anyhow::Result<(SocketAddr, Running)> {
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    let addr = sock.local_addr()?;
    let ctl = Control::new();
    let s = streamer(config)?;
    let c = ctl.clone();
    let h = std::thread::spawn(move || {
        pin(cpu)?;
        Ok(run_thread(&sock, s, &c, None, wait)?)
    });
    Ok((addr, Running::Stream(ctl, h)))
}

fn stream_tokio(config: &RsiConfig, cpu: Option<usize>) -> anyhow::Result<(SocketAddr, Running)> {
    let std_sock = UdpSocket::bind("127.0.0.1:0")?;
    std_sock.set_nonblocking(true)?;
    let addr = std_sock.local_addr()?;
    let ctl = Control::new();
    let s = streamer(config)?;
    let c = ctl.clone();
    let h = std::thread::spawn(move || -> anyhow::Result<_> {
        pin(cpu)?;
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()?;
        rt.block_on(async move {
            let sock = tokio::net::UdpSocket::from_std(std_sock)?;
            Ok(run_tokio(&sock, s, &c, None).await?)
        })
    });
    Ok((addr, Running::Stream(ctl, h)))
}

fn echo(wait: Wait, cpu: Option<usize>) -> anyhow::Result<(SocketAddr, Running)> {
    let stop = Arc::new(AtomicBool::new(false));
    let (addr, h) = echo_server(stop.clone(), wait, cpu)?;
    Ok((addr, Running::Echo(stop, h)))
}

fn main() -> anyhow::Result<()> {
    let o = parse()?;
    let sen = SenLayout::from_config(&o.config);
    let layout = RobLayout::from_config(&o.config);

    let (sender_cpu, server_cpu) = (o.pin.map(|p| p.0), o.pin.map(|p| p.1));
    pin(sender_cpu)?;
    let mut plan: Vec<(&'static str, &'static str, (SocketAddr, Running))> = vec![
        ("echo", "echo", echo(Wait::Block, server_cpu)?),
        (
            "thread",
            "echo",
            stream_thread(&o.config, Wait::Block, server_cpu)?,
        ),
        ("tokio", "echo", stream_tokio(&o.config, server_cpu)?),
    ];
    if !o.spin.is_zero() {
        let w = Wait::Spin(o.spin);
        plan.push(("echo-spin", "echo-spin", echo(w, server_cpu)?));
        plan.push((
            "thread-spin",
            "echo-spin",
            stream_thread(&o.config, w, server_cpu)?,
        ));
    }
    let mut servers = Vec::new();
    for (name, baseline, (addr, running)) in plan {
        servers.push(Server {
            name,
            baseline,
            running,
            sender: Sender::new(name, addr)?,
        });
    }
    let pose = Cartesian::from_array([1825.0, 0.0, 2000.0, 0.0, 90.0, 0.0]);
    let mut state = RobState {
        rob_type: "KUKA".into(),
        rist: Some(pose),
        rsol: Some(pose),
        aipos: Some([0.0, -90.0, 90.0, 0.0, 90.0, 0.0]),
        aspos: Some([0.0, -90.0, 90.0, 0.0, 90.0, 0.0]),
        eipos: Some([0.0; 6]),
        espos: Some([0.0; 6]),
        delay: Some(0),
        ..RobState::default()
    };
    let mut out = Vec::with_capacity(2048);
    let mut buf = vec![0u8; 65536];
    let per_round = o.cycles / o.rounds;
    let started = Instant::now();
    for _round in 0..o.rounds {
        for srv in &mut servers {
            let check = matches!(srv.running, Running::Stream(..)).then_some(&sen);
            let s = &mut srv.sender;
            let mut next = Instant::now();
            for _ in 0..per_round {
                // The controller's TCP creeps along y (0.2 mm per cycle, 50 mm/s).
                let y = ((s.ipoc / 4) % 5000) as f64 * 0.2;
                let p = Cartesian { y, ..pose };
                state.rist = Some(p);
                state.rsol = Some(p);
                s.cycle(&layout, &mut state, &mut out, &mut buf, check)?;
                if !o.period.is_zero() {
                    next += o.period;
                    let now = Instant::now();
                    if next > now {
                        std::thread::sleep(next - now);
                    }
                }
            }
        }
    }
    let elapsed = started.elapsed();

    let mut rows = Vec::new();
    for srv in servers {
        let s = srv.sender;
        let handling = match srv.running {
            Running::Echo(stop, h) => {
                stop.store(true, Ordering::Relaxed);
                h.join()
                    .map_err(|_| anyhow::anyhow!("{}: thread panicked", srv.name))?
                    .summary()
            }
            Running::Stream(ctl, h) => {
                // A streamer notices the request between datagrams and needs one more
                // to carry its Stop: send until a Stop comes back.
                ctl.stop("benchmark done");
                let mut s = s;
                let mut stopped = false;
                for _ in 0..1000 {
                    s.ipoc += 4;
                    state.ipoc = s.ipoc;
                    out.clear();
                    layout.encode(&state, &mut out)?;
                    s.sock.send_to(&out, s.server)?;
                    let (n, _) = s.sock.recv_from(&mut buf)?;
                    if sen.decode(buf.get(..n).context("reply length")?)?.stop == Some(true) {
                        stopped = true;
                        break;
                    }
                    std::thread::sleep(Duration::from_millis(1));
                }
                if !stopped {
                    bail!("{}: no Stop after the stop request", srv.name);
                }
                let r = h
                    .join()
                    .map_err(|_| anyhow::anyhow!("{}: thread panicked", srv.name))??;
                if r.answered < o.cycles || r.malformed > 0 || r.end.is_none() {
                    bail!("{}: the streamer misbehaved: {r:?}", srv.name);
                }
                rows.push(Row {
                    server: srv.name,
                    baseline: srv.baseline,
                    handling: r.handling,
                    round_trip: s.rtt.summary(),
                    late_at_4ms: s.late,
                });
                continue;
            }
        };
        rows.push(Row {
            server: srv.name,
            baseline: srv.baseline,
            handling,
            round_trip: s.rtt.summary(),
            late_at_4ms: s.late,
        });
    }
    if o.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!(
        "RSI latency on loopback: {} cycles per server in {} rounds, period {} µs, spin {} µs, {}, {:.1} s",
        per_round * o.rounds,
        o.rounds,
        o.period.as_micros(),
        o.spin.as_micros(),
        o.pin.map_or("not pinned".to_string(), |(a, b)| format!(
            "sender on CPU {a}, servers on CPU {b}"
        )),
        elapsed.as_secs_f64()
    );
    println!(
        "{:<11} {:>34} | {:>34} | {:>8}",
        "server",
        "handling µs p50 / p99 / p99.9 / max",
        "round trip µs p50 / p99 / p99.9 / max",
        "late@4ms"
    );
    let f = |s: &Summary| {
        format!(
            "{:.1} / {:.1} / {:.1} / {:.0}",
            s.p50_us, s.p99_us, s.p999_us, s.max_us
        )
    };
    for r in &rows {
        println!(
            "{:<11} {:>34} | {:>34} | {:>8}",
            r.server,
            f(&r.handling),
            f(&r.round_trip),
            r.late_at_4ms
        );
    }
    for r in rows.iter().filter(|r| r.server != r.baseline) {
        let Some(b) = rows.iter().find(|b| b.server == r.baseline) else {
            continue;
        };
        println!(
            "{}: round trip / {} = {:.2} at p50, {:.2} at p99, {:.2} at p99.9",
            r.server,
            b.server,
            r.round_trip.p50_us / b.round_trip.p50_us.max(1e-9),
            r.round_trip.p99_us / b.round_trip.p99_us.max(1e-9),
            r.round_trip.p999_us / b.round_trip.p999_us.max(1e-9)
        );
    }
    Ok(())
}
