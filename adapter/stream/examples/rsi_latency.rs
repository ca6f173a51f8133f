//! RSI latency benchmark on loopback: a fake controller sends `<Rob>` datagrams (the
//! adapter's default RSI config, or `--config FILE`) and waits for each reply. Several
//! servers answer in the same run:
//!
//! - `echo`: a bare UDP echo on a dedicated thread (the floor),
//! - `thread`: [`reentry_stream::run_thread`] with [`Wait::Block`] — the streamer on a
//!   dedicated thread with a blocking socket (what `reentry stream` uses by default),
//! - `tokio`: [`reentry_stream::run_tokio`] on a current-thread tokio runtime,
//! - `echo-spin` and `thread-spin`: the echo and the streamer busy-polling
//!   ([`Wait::Spin`], `reentry stream --busy-poll`), compared with each other.
//!
//! Reported per server: its own handling (datagram received → reply sent, measured inside
//! the server), for streamers also the compute share (received → reply written, no
//! `send`), and the sender's round trip (before `send` → after `recv`), p50 / p99 / p99.9 /
//! max, and the replies later than one RSI cycle (4 ms); then each streamer against the
//! issue's targets (handling p99.9 ≤ 50 µs, round trip ≤ 1.3× its echo, no late reply).
//!
//! ```text
//! cargo run --release -p reentry-stream --example rsi_latency -- [--cycles N] [--rounds R]
//!     [--period-us P] [--spin-us S] [--pin SENDER,SERVER | --pin none] [--concurrent]
//!     [--config RSI.xml] [--json]
//! ```
//! - `--cycles` per server (default 100 000). By default the servers take turns, in
//!   `--rounds` (default 10) interleaved rounds so machine load hits them alike;
//!   `--concurrent` runs one sender thread per server, all at once (needs `--spin-us 0`),
//!   each in its own slot of the period so that no two servers' datagrams coincide.
//! - `--period-us 0` (default) sends the next datagram as soon as the reply is in; `4000`
//!   paces each sender like a controller (100 000 cycles then take 400 s).
//! - `--spin-us` (default 10 000): the spin servers' window after each datagram; 0 leaves
//!   them out.
//! - `--pin` (default `0,1`): senders on one CPU, servers on another, so that every
//!   datagram crosses cores as it would from a NIC, the same way for every server.

use anyhow::{Context, bail};
use protocols::Cartesian;
use protocols::rsi::config::RsiConfig;
use protocols::rsi::reply::SenLayout;
use protocols::rsi::state::{RobLayout, RobState};
use reentry_kinematics::frames::{Kuka, Transform};
use reentry_kinematics::robot::RobotModel;
use reentry_stream::latency::{Histogram, Summary};
use reentry_stream::{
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
    concurrent: bool,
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
        concurrent: false,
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
            "--concurrent" => o.concurrent = true,
            "--json" => o.json = true,
            other => bail!("unknown argument {other}"),
        }
    }
    if o.rounds == 0 || o.cycles < o.rounds {
        bail!("need --cycles ≥ --rounds ≥ 1");
    }
    if o.concurrent && !o.spin.is_zero() {
        bail!("--concurrent needs --spin-us 0: spinning servers at once would share one CPU");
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
    /// A sender on the bound `sock` (its address is the server's controller) to `server`.
    fn new(name: &'static str, sock: UdpSocket, server: SocketAddr) -> anyhow::Result<Self> {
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

    /// `n` cycles, one every `period` (back to back when zero), with the controller's
    /// TCP creeping along y (0.2 mm per cycle, 50 mm/s).
    fn drive(
        &mut self,
        n: u64,
        (period, start): (Duration, Instant),
        layout: &RobLayout,
        sen: Option<&SenLayout>,
    ) -> anyhow::Result<()> {
        let mut state = controller_state();
        let (mut out, mut buf) = (Vec::with_capacity(2048), vec![0u8; 65536]);
        let pose = state.rist.unwrap_or_default();
        if let Some(wait) = start.checked_duration_since(Instant::now()) {
            std::thread::sleep(wait);
        }
        let mut next = start.max(Instant::now());
        for _ in 0..n {
            let y = ((self.ipoc / 4) % 5000) as f64 * 0.2;
            let p = Cartesian { y, ..pose };
            state.rist = Some(p);
            state.rsol = Some(p);
            self.cycle(layout, &mut state, &mut out, &mut buf, sen)?;
            if !period.is_zero() {
                next += period;
                let now = Instant::now();
                if next > now {
                    std::thread::sleep(next - now);
                }
            }
        }
        Ok(())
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

    /// After a stop request: sends datagrams (1 ms apart, at most 1000) until the
    /// streamer answers with a Stop; whether one came.
    fn send_until_stop(
        &mut self,
        layout: &RobLayout,
        sen: &SenLayout,
        state: &mut RobState,
        out: &mut Vec<u8>,
        buf: &mut [u8],
    ) -> anyhow::Result<bool> {
        for _ in 0..1000 {
            self.ipoc += 4;
            state.ipoc = self.ipoc;
            out.clear();
            layout.encode(state, out)?;
            self.sock.send_to(out, self.server)?;
            let (n, _) = self.sock.recv_from(buf)?;
            if sen.decode(buf.get(..n).context("reply length")?)?.stop == Some(true) {
                return Ok(true);
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(false)
    }
}

/// What the fake controller reports: the home pose, all values present.
fn controller_state() -> RobState {
    let pose = Cartesian::from_array([1825.0, 0.0, 2000.0, 0.0, 90.0, 0.0]);
    RobState {
        rob_type: "KUKA".into(),
        rist: Some(pose),
        rsol: Some(pose),
        aipos: Some([0.0, -90.0, 90.0, 0.0, 90.0, 0.0]),
        aspos: Some([0.0, -90.0, 90.0, 0.0, 90.0, 0.0]),
        eipos: Some([0.0; 6]),
        espos: Some([0.0; 6]),
        delay: Some(0),
        ..RobState::default()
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

/// A streamer that answers only `controller` (the benchmark's sender: no lock-on wait).
fn streamer(config: &RsiConfig, controller: SocketAddr) -> anyhow::Result<Streamer> {
    let settings = Settings {
        limits: Limits::default(),
        mode: None,
        cycle_ms: 4,
        // The servers idle while the others take their round.
        link_timeout: Duration::from_secs(600),
        controller: Some(controller),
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
    /// The streamer's own share of `handling` (none for an echo).
    compute: Option<Summary>,
    round_trip: Summary,
    late_at_4ms: u64,
}

/// A server under test and what it returns when it stops.
enum Running {
    Echo(Arc<AtomicBool>, std::thread::JoinHandle<Histogram>),
    Stream(
        Arc<Control>,
        std::thread::JoinHandle<anyhow::Result<reentry_stream::Report>>,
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
    controller: SocketAddr,
) -> anyhow::Result<(SocketAddr, Running)> {
    let sock = UdpSocket::bind("127.0.0.1:0")?;
    let addr = sock.local_addr()?;
    let ctl = Control::new();
    let s = streamer(config, controller)?;
    let c = ctl.clone();
    let h = std::thread::spawn(move || {
        pin(cpu)?;
        Ok(run_thread(&sock, s, &c, None, wait)?)
    });
    Ok((addr, Running::Stream(ctl, h)))
}

fn stream_tokio(
    config: &RsiConfig,
    cpu: Option<usize>,
    controller: SocketAddr,
) -> anyhow::Result<(SocketAddr, Running)> {
    let std_sock = UdpSocket::bind("127.0.0.1:0")?;
    std_sock.set_nonblocking(true)?;
    let addr = std_sock.local_addr()?;
    let ctl = Control::new();
    let s = streamer(config, controller)?;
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

/// One run: every server driven as `o` says, stopped, and its row (an error when a
/// streamer missed a datagram, answered one malformed or did not stop).
fn measure(o: &Opts) -> anyhow::Result<(Vec<Row>, u64, Duration)> {
    let sen = SenLayout::from_config(&o.config);
    let layout = RobLayout::from_config(&o.config);

    let (sender_cpu, server_cpu) = (o.pin.map(|p| p.0), o.pin.map(|p| p.1));
    pin(sender_cpu)?;
    let mut servers = start_servers(o, server_cpu)?;
    let mut state = controller_state();
    let mut out = Vec::with_capacity(2048);
    let mut buf = vec![0u8; 65536];
    let started = Instant::now();
    if o.concurrent {
        drive_concurrent(o, &mut servers, &layout, &sen, sender_cpu)?;
    } else {
        drive_rounds(o, &mut servers, &layout, &sen)?;
    }
    let elapsed = started.elapsed();
    let total = if o.concurrent {
        o.cycles
    } else {
        o.cycles / o.rounds * o.rounds
    };

    let mut rows = Vec::new();
    for srv in servers {
        let mut s = srv.sender;
        let (handling, compute) = match srv.running {
            Running::Echo(stop, h) => {
                stop.store(true, Ordering::Relaxed);
                let hist = h
                    .join()
                    .map_err(|_| anyhow::anyhow!("{}: thread panicked", srv.name))?;
                (hist.summary(), None)
            }
            Running::Stream(ctl, h) => {
                // A streamer notices the request between datagrams and needs one more
                // to carry its Stop: send until a Stop comes back.
                ctl.stop("benchmark done");
                if !s.send_until_stop(&layout, &sen, &mut state, &mut out, &mut buf)? {
                    bail!("{}: no Stop after the stop request", srv.name);
                }
                let r = h
                    .join()
                    .map_err(|_| anyhow::anyhow!("{}: thread panicked", srv.name))??;
                if r.answered < total || r.malformed > 0 || r.end.is_none() {
                    bail!("{}: the streamer misbehaved: {r:?}", srv.name);
                }
                (r.handling, Some(r.compute))
            }
        };
        rows.push(Row {
            server: srv.name,
            baseline: srv.baseline,
            handling,
            compute,
            round_trip: s.rtt.summary(),
            late_at_4ms: s.late,
        });
    }
    Ok((rows, total, elapsed))
}

fn main() -> anyhow::Result<()> {
    let o = parse()?;
    let (rows, total, elapsed) = measure(&o)?;
    if o.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    print_table(&o, &rows, total, elapsed);
    print_verdicts(&rows);
    Ok(())
}

/// What one server of a run is.
#[derive(Clone, Copy)]
enum Kind {
    Echo(Wait),
    Thread(Wait),
    Tokio,
}

/// Starts the servers of this run (the spin ones only with a spin window), each with
/// the sender that drives it. Each sender's socket is bound first and named as its
/// streamer's controller address, as `rsi.controller` names the real controller: the
/// streamer answers it from the first datagram instead of waiting to lock on.
fn start_servers(o: &Opts, server_cpu: Option<usize>) -> anyhow::Result<Vec<Server>> {
    let mut plan: Vec<(&'static str, &'static str, Kind)> = vec![
        ("echo", "echo", Kind::Echo(Wait::Block)),
        ("thread", "echo", Kind::Thread(Wait::Block)),
        ("tokio", "echo", Kind::Tokio),
    ];
    if !o.spin.is_zero() {
        let w = Wait::Spin(o.spin);
        plan.push(("echo-spin", "echo-spin", Kind::Echo(w)));
        plan.push(("thread-spin", "echo-spin", Kind::Thread(w)));
    }
    let mut servers = Vec::new();
    for (name, baseline, kind) in plan {
        let sock = UdpSocket::bind("127.0.0.1:0")?;
        let me = sock.local_addr()?;
        let (addr, running) = match kind {
            Kind::Echo(w) => echo(w, server_cpu)?,
            Kind::Thread(w) => stream_thread(&o.config, w, server_cpu, me)?,
            Kind::Tokio => stream_tokio(&o.config, server_cpu, me)?,
        };
        servers.push(Server {
            name,
            baseline,
            running,
            sender: Sender::new(name, sock, addr)?,
        });
    }
    Ok(servers)
}

/// Drives every server at once: one paced controller per server (each on the sender
/// CPU).
fn drive_concurrent(
    o: &Opts,
    servers: &mut [Server],
    layout: &RobLayout,
    sen: &SenLayout,
    sender_cpu: Option<usize>,
) -> anyhow::Result<()> {
    std::thread::scope(|scope| -> anyhow::Result<()> {
        let mut jobs = Vec::new();
        // Each controller in its own slot of the cycle, as separate controllers would
        // be: datagrams of different servers never arrive together.
        let slot = o.period / u32::try_from(servers.len()).unwrap_or(1).max(1);
        let t0 = Instant::now() + Duration::from_millis(20);
        for (i, srv) in servers.iter_mut().enumerate() {
            let check = matches!(srv.running, Running::Stream(..)).then(|| sen.clone());
            let (layout, s) = (layout.clone(), &mut srv.sender);
            let n = o.cycles;
            let timing = (o.period, t0 + slot * u32::try_from(i).unwrap_or(0));
            jobs.push(scope.spawn(move || -> anyhow::Result<()> {
                pin(sender_cpu)?;
                s.drive(n, timing, &layout, check.as_ref())
            }));
        }
        for j in jobs {
            j.join()
                .map_err(|_| anyhow::anyhow!("a sender panicked"))??;
        }
        Ok(())
    })
}

/// Drives the servers in turns, `o.rounds` interleaved rounds of `cycles / rounds` each.
fn drive_rounds(
    o: &Opts,
    servers: &mut [Server],
    layout: &RobLayout,
    sen: &SenLayout,
) -> anyhow::Result<()> {
    let per_round = o.cycles / o.rounds;
    for _round in 0..o.rounds {
        for srv in &mut *servers {
            let check = matches!(srv.running, Running::Stream(..)).then_some(sen);
            srv.sender
                .drive(per_round, (o.period, Instant::now()), layout, check)?;
            if srv.name.ends_with("-spin") {
                // Let it fall back to sleeping before the next server's turn: two
                // threads spinning on the servers' CPU would share it by time slices.
                std::thread::sleep(o.spin + Duration::from_millis(2));
            }
        }
    }
    Ok(())
}

/// Prints the run's header, each server's handling and round trip, and the streamers'
/// compute share.
fn print_table(o: &Opts, rows: &[Row], total: u64, elapsed: Duration) {
    println!(
        "RSI latency on loopback: {total} cycles per server {}, period {} µs, spin {} µs, {}, {:.1} s",
        if o.concurrent {
            "(servers at once, one sender each)".to_string()
        } else {
            format!("in {} rounds", o.rounds)
        },
        o.period.as_micros(),
        o.spin.as_micros(),
        o.pin.map_or("not pinned".to_string(), |(a, b)| format!(
            "senders on CPU {a}, servers on CPU {b}"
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
    for r in rows {
        println!(
            "{:<11} {:>34} | {:>34} | {:>8}",
            r.server,
            quantiles(&r.handling),
            quantiles(&r.round_trip),
            r.late_at_4ms
        );
    }
    for r in rows {
        if let Some(c) = &r.compute {
            println!(
                "{:<11} compute (to reply written) µs {}",
                r.server,
                quantiles(c)
            );
        }
    }
}

/// `p50 / p99 / p99.9 / max` of a summary, in µs.
fn quantiles(s: &Summary) -> String {
    format!(
        "{:.1} / {:.1} / {:.1} / {:.0}",
        s.p50_us, s.p99_us, s.p999_us, s.max_us
    )
}

/// Prints the issue's targets, per streamer, against the echo waiting the same way.
fn print_verdicts(rows: &[Row]) {
    for r in rows.iter().filter(|r| r.server != r.baseline) {
        let Some(b) = rows.iter().find(|b| b.server == r.baseline) else {
            continue;
        };
        let ratio = |a: f64, b: f64| a / b.max(1e-9);
        let (r50, r999) = (
            ratio(r.round_trip.p50_us, b.round_trip.p50_us),
            ratio(r.round_trip.p999_us, b.round_trip.p999_us),
        );
        let verdict = |ok: bool| if ok { "met" } else { "MISSED" };
        println!(
            "{}: handling p99.9 {:.1} µs (≤ 50: {}); round trip / {} {:.2} at p50, {:.2} at p99, {:.2} at p99.9 (≤ 1.3: {}); late {} vs {} for the echo (0: {})",
            r.server,
            r.handling.p999_us,
            verdict(r.handling.p999_us <= 50.0),
            b.server,
            r50,
            ratio(r.round_trip.p99_us, b.round_trip.p99_us),
            r999,
            verdict(r50 <= 1.3 && r999 <= 1.3),
            r.late_at_4ms,
            b.late_at_4ms,
            verdict(r.late_at_4ms == 0)
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A short run on loopback, unpinned and without the spin servers: every server
    /// answers every datagram (`measure` refuses a streamer that missed one, answered
    /// one malformed or did not stop), so the benchmark cannot silently stop working.
    #[test]
    fn every_server_answers_every_datagram_of_a_short_run() -> anyhow::Result<()> {
        let o = Opts {
            cycles: 300,
            rounds: 3,
            period: Duration::ZERO,
            config: RsiConfig::adapter_default("127.0.0.1", 0),
            spin: Duration::ZERO,
            pin: None,
            concurrent: false,
            json: false,
        };
        let (rows, total, _) = measure(&o)?;
        let names: Vec<&str> = rows.iter().map(|r| r.server).collect();
        assert_eq!(names, ["echo", "thread", "tokio"]);
        assert_eq!(total, 300);
        for r in &rows {
            // The sender times every reply it got: one per cycle (the streamers' Stop
            // exchange after the run is not timed).
            assert_eq!(r.round_trip.count, total, "{}", r.server);
        }
        Ok(())
    }
}
