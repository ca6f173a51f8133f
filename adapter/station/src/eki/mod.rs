//! The EKI link to the controller: the protocols crate's Cmd/Ack messages over a tokio
//! TCP stream, framed by [`codec::EkiCodec`] (the protocols deframer with its size cap).
//!
//! Guarantees:
//! - **One command in flight**, with its Id; an Ack with another Id is a protocol error.
//! - **A timeout per command** (`controller.command_timeout_s`): a command not acknowledged
//!   in time is an error (a motion may still be running, so nothing is re-sent).
//! - **Reconnect after a drop, then `LAST`**: when the connection breaks while a command
//!   is in flight, the link reconnects with exponential back-off and asks `LAST` for the
//!   last completed Id. If it is the Id in flight, the command was executed and only its
//!   Ack was lost: it is not sent again (a motion's Ack carries nothing the caller needs;
//!   a pose query, which has no effect, is simply asked again). Otherwise the command
//!   never ran and is sent again under a new Id. The KRL server executes one message at a time, so its
//!   answer to `LAST` comes after the motion in progress has finished: nothing is lost and
//!   nothing runs twice. Ids grow across connections (the first `LAST` of a session seeds
//!   them), so a stale Id can never be mistaken for a new one.
//! - **Heartbeat**: while idle the link sends `PING` every [`LinkOptions::heartbeat`]; a
//!   failed ping triggers the reconnect before the next command needs the link.
//! - **A refused command** (an `ERROR` Ack, e.g. a soft limit) is returned as
//!   [`EkiError::Refused`], never retried.
//!
//! The link runs as a task owning the socket; [`EkiLink`] is a handle sending it one
//! request at a time. This module moves bytes and keeps the session; it plans no motion.

pub mod codec;

use crate::cell::Cell;
use codec::EkiCodec;
use futures_util::{SinkExt, StreamExt};
use protocols::Cartesian;
use protocols::eki::message::{Ack, Cmd, MAX_ID, Op, Pose, Status};
use reentry_kinematics::frames::Kuka;
use std::sync::{Arc, Mutex};
use std::time::Duration;
use tokio::net::TcpStream;
use tokio::sync::{mpsc, oneshot};
use tokio::time::Instant;
use tokio_util::codec::Framed;

/// What the link asks of the controller.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// PTP to axis values A1..A6, degrees.
    PtpAxis([f64; 6]),
    /// Cartesian PTP of the TCP to a pose in the base, with Status and Turn when given.
    Ptp {
        /// Target pose (mm, degrees).
        pose: Kuka,
        /// Status and Turn of the configuration to use.
        status_turn: Option<(u8, u8)>,
    },
    /// Straight-line move of the TCP to a pose in the base.
    Lin(Kuka),
    /// The TCP pose (in the link's base, with `TOOL_DATA[tool]`; 0 = the flange) and the
    /// axis values now. A query: the controller's active tool does not change.
    GetPose {
        /// Tool number 0..16 the pose is reported with.
        tool: u8,
    },
    /// Write `TOOL_DATA[tool]` (flange → TCP).
    SetTool {
        /// Tool number 1..16.
        tool: u8,
        /// The tool frame in the flange frame.
        frame: Kuka,
    },
    /// The Id of the last completed command.
    Last,
    /// A heartbeat.
    Ping,
}

impl Command {
    /// The command moves the arm or writes controller data: `LAST` counts it, and it
    /// must never be executed twice.
    pub fn changes_state(&self) -> bool {
        matches!(
            self,
            Self::PtpAxis(_) | Self::Ptp { .. } | Self::Lin(_) | Self::SetTool { .. }
        )
    }
}

/// A `DONE` Ack.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Reply {
    /// Id of the acknowledged command.
    pub id: u64,
    /// TCP pose in the base, when the Ack carries one.
    pub pos: Option<Kuka>,
    /// Status and Turn of that pose.
    pub status_turn: Option<(u8, u8)>,
    /// Axis values, degrees, when the Ack carries them.
    pub axis: Option<[f64; 6]>,
    /// The last completed Id (answer to `LAST`).
    pub last: Option<u64>,
}

/// Why an EKI command failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EkiError {
    /// The controller refused the command (an `ERROR` Ack).
    #[error("controller {peer} refused command {id}: code {code}: {message}")]
    Refused {
        /// Controller address.
        peer: String,
        /// Command Id.
        id: u64,
        /// The controller's code.
        code: u32,
        /// The controller's message.
        message: String,
    },
    /// No Ack within the command timeout.
    #[error("controller {peer}: no Ack to command {id} within {timeout:?}")]
    Timeout {
        /// Controller address.
        peer: String,
        /// Command Id.
        id: u64,
        /// The timeout.
        timeout: Duration,
    },
    /// The controller could not be reached (after the reconnect attempts).
    #[error("controller {peer}: {reason}")]
    Unreachable {
        /// Controller address.
        peer: String,
        /// What failed last.
        reason: String,
    },
    /// The controller broke the protocol (bad bytes, an Ack to another Id, …).
    #[error("controller {peer}: protocol error: {reason}")]
    Protocol {
        /// Controller address.
        peer: String,
        /// What was wrong.
        reason: String,
    },
    /// The link task is gone.
    #[error("EKI link closed")]
    Closed,
}

impl From<EkiError> for reentry_metrology::error::Error {
    fn from(e: EkiError) -> Self {
        let peer = match &e {
            EkiError::Refused { peer, .. }
            | EkiError::Timeout { peer, .. }
            | EkiError::Unreachable { peer, .. }
            | EkiError::Protocol { peer, .. } => peer.clone(),
            EkiError::Closed => "EKI".into(),
        };
        reentry_metrology::error::Error::Peer {
            peer: format!("EKI {peer}"),
            reason: e.to_string(),
        }
    }
}

/// Settings of a link.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkOptions {
    /// Timeout of one command.
    pub command_timeout: Duration,
    /// Idle time after which a `PING` is sent.
    pub heartbeat: Duration,
    /// Connection attempts after a drop before giving up (at least one is made).
    pub reconnect_attempts: u32,
    /// First back-off delay; doubles per attempt up to `backoff_max`.
    pub backoff: Duration,
    /// Largest back-off delay.
    pub backoff_max: Duration,
    /// Largest accepted message (EKI BUFFSIZE).
    pub max_message: usize,
    /// `BASE_DATA` index of Cartesian targets (0: `$NULLFRAME`, the world frame, which
    /// the workflow takes to be the robot base: `$ROBROOT` must be the identity).
    pub base: u8,
    /// `TOOL_DATA` index of the TCP.
    pub tool: u8,
    /// PTP speed, percent.
    pub vel_pct: f64,
}

impl Default for LinkOptions {
    fn default() -> Self {
        Self {
            command_timeout: Duration::from_secs(120),
            heartbeat: Duration::from_secs(2),
            reconnect_attempts: 8,
            backoff: Duration::from_millis(20),
            backoff_max: Duration::from_secs(2),
            max_message: 16384,
            base: 0,
            tool: 1,
            vel_pct: 30.0,
        }
    }
}

impl LinkOptions {
    /// The options of a cell: its command timeout, buffer size, tool and PTP speed;
    /// targets in the robot base.
    pub fn of_cell(cell: &Cell) -> Self {
        Self {
            // The cell's range (≤ 1 day) is checked when it is read; a cell built in code
            // with an impossible value gets the longest timeout a Duration holds, not a panic.
            command_timeout: Duration::try_from_secs_f64(cell.controller.command_timeout_s)
                .unwrap_or(Duration::MAX),
            max_message: cell.controller.eki_buffer,
            tool: cell.controller.tool,
            vel_pct: cell.krl.vel_ptp_pct,
            ..Self::default()
        }
    }
}

/// Counters of a link's life (for logs and tests).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LinkStats {
    /// Commands acknowledged.
    pub commands: u64,
    /// Successful reconnects after a drop.
    pub reconnects: u64,
    /// Commands found completed by `LAST` after a drop (their Ack was lost).
    pub recovered_by_last: u64,
    /// Commands sent again because `LAST` showed they never ran.
    pub resent: u64,
    /// Heartbeats sent.
    pub pings: u64,
}

struct Request {
    command: Command,
    reply: oneshot::Sender<Result<Reply, EkiError>>,
}

/// A handle on the link task.
#[derive(Debug)]
pub struct EkiLink {
    tx: mpsc::Sender<Request>,
    stats: Arc<Mutex<LinkStats>>,
    peer: String,
    tool: u8,
}

impl EkiLink {
    /// Connect to the controller at `addr` and start the link task.
    pub async fn connect(addr: &str, opts: LinkOptions) -> Result<Self, EkiError> {
        let stats = Arc::new(Mutex::new(LinkStats::default()));
        let tool = opts.tool;
        let mut session = Session {
            addr: addr.to_string(),
            conn: None,
            next_id: 1,
            opts,
            stats: stats.clone(),
            last_io: Instant::now(),
        };
        session.connect_once().await?;
        let (tx, rx) = mpsc::channel(1);
        tokio::spawn(session.run(rx));
        Ok(Self {
            tx,
            stats,
            peer: addr.to_string(),
            tool,
        })
    }

    /// The controller's address.
    pub fn peer(&self) -> &str {
        &self.peer
    }

    /// The link's counters so far.
    pub fn stats(&self) -> LinkStats {
        *self.stats.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Send one command and wait for its Ack.
    pub async fn command(&mut self, command: Command) -> Result<Reply, EkiError> {
        let (reply, rx) = oneshot::channel();
        self.tx
            .send(Request { command, reply })
            .await
            .map_err(|_| EkiError::Closed)?;
        rx.await.map_err(|_| EkiError::Closed)?
    }

    /// PTP to axis values (degrees).
    pub async fn ptp_axis(&mut self, joints: &[f64; 6]) -> Result<Reply, EkiError> {
        self.command(Command::PtpAxis(*joints)).await
    }

    /// Cartesian PTP of the TCP to `pose` with the configuration `status`/`turn`.
    pub async fn ptp(&mut self, pose: &Kuka, status: u8, turn: u8) -> Result<Reply, EkiError> {
        self.command(Command::Ptp {
            pose: *pose,
            status_turn: Some((status, turn)),
        })
        .await
    }

    /// Write `TOOL_DATA[tool]`.
    pub async fn set_tool(&mut self, tool: u8, frame: &Kuka) -> Result<Reply, EkiError> {
        self.command(Command::SetTool {
            tool,
            frame: *frame,
        })
        .await
    }

    /// The tool number Cartesian commands use.
    pub fn tool(&self) -> u8 {
        self.tool
    }

    /// LIN of the TCP to `pose`.
    pub async fn lin(&mut self, pose: &Kuka) -> Result<Reply, EkiError> {
        self.command(Command::Lin(*pose)).await
    }

    /// The controller's TCP pose now (its model, in the base of the link's options, with
    /// the link's tool).
    pub async fn pose(&mut self) -> Result<Kuka, EkiError> {
        let r = self.command(Command::GetPose { tool: self.tool }).await?;
        r.pos.ok_or_else(|| EkiError::Protocol {
            peer: self.peer.clone(),
            reason: format!("Ack {} to GET_POSE carries no Pos", r.id),
        })
    }
}

type Conn = Framed<TcpStream, EkiCodec>;

/// The task's state.
struct Session {
    addr: String,
    conn: Option<Conn>,
    next_id: u64,
    opts: LinkOptions,
    stats: Arc<Mutex<LinkStats>>,
    last_io: Instant,
}

/// How one exchange ended.
enum Exchange {
    Ack(Reply),
    /// The connection broke (before or after the command reached the controller).
    Dropped(String),
}

impl Session {
    fn stat(&self, f: impl FnOnce(&mut LinkStats)) {
        f(&mut self.stats.lock().unwrap_or_else(|e| e.into_inner()));
    }

    fn protocol(&self, reason: impl Into<String>) -> EkiError {
        EkiError::Protocol {
            peer: self.addr.clone(),
            reason: reason.into(),
        }
    }

    async fn run(mut self, mut rx: mpsc::Receiver<Request>) {
        loop {
            let idle = self.last_io + self.opts.heartbeat;
            tokio::select! {
                req = rx.recv() => {
                    let Some(req) = req else { break };
                    let res = self.execute(req.command).await;
                    let _ = req.reply.send(res);
                }
                _ = tokio::time::sleep_until(idle) => {
                    self.heartbeat().await;
                }
            }
        }
    }

    /// One TCP connection; then `LAST` seeds the Ids (they must exceed every Id the
    /// controller has completed, also those of an earlier session).
    async fn connect_once(&mut self) -> Result<u64, EkiError> {
        let stream =
            tokio::time::timeout(self.opts.command_timeout, TcpStream::connect(&self.addr))
                .await
                .map_err(|_| EkiError::Unreachable {
                    peer: self.addr.clone(),
                    reason: "connect timed out".into(),
                })?
                .map_err(|e| EkiError::Unreachable {
                    peer: self.addr.clone(),
                    reason: format!("connect: {e}"),
                })?;
        let _ = stream.set_nodelay(true);
        self.conn = Some(Framed::new(stream, EkiCodec::new(self.opts.max_message)));
        let id = self.take_id();
        match self.exchange(id, &Command::Last).await? {
            Exchange::Ack(r) => {
                let last = r
                    .last
                    .ok_or_else(|| self.protocol("Ack to LAST carries no last Id"))?;
                self.next_id = self.next_id.max(last + 1);
                Ok(last)
            }
            Exchange::Dropped(why) => {
                self.conn = None;
                Err(EkiError::Unreachable {
                    peer: self.addr.clone(),
                    reason: format!("connection dropped at once: {why}"),
                })
            }
        }
    }

    /// Reconnect with exponential back-off; returns the controller's last completed Id.
    async fn reconnect(&mut self) -> Result<u64, EkiError> {
        self.conn = None;
        let mut delay = self.opts.backoff;
        let mut last_err = String::new();
        let attempts = self.opts.reconnect_attempts.max(1);
        for attempt in 0..attempts {
            if attempt > 0 {
                tokio::time::sleep(delay).await;
                delay = (delay * 2).min(self.opts.backoff_max);
            }
            match self.connect_once().await {
                Ok(last) => {
                    self.stat(|s| s.reconnects += 1);
                    tracing::info!(peer = %self.addr, attempt, last, "EKI link reconnected");
                    return Ok(last);
                }
                Err(e) => {
                    tracing::warn!(peer = %self.addr, attempt, error = %e, "EKI reconnect failed");
                    last_err = e.to_string();
                }
            }
        }
        Err(EkiError::Unreachable {
            peer: self.addr.clone(),
            reason: format!("gave up after {attempts} reconnect attempts: {last_err}"),
        })
    }

    fn take_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    async fn heartbeat(&mut self) {
        self.last_io = Instant::now();
        if self.conn.is_none() && self.reconnect().await.is_err() {
            return;
        }
        let id = self.take_id();
        self.stat(|s| s.pings += 1);
        match self.exchange(id, &Command::Ping).await {
            Ok(Exchange::Ack(_)) => {}
            Ok(Exchange::Dropped(why)) => {
                tracing::warn!(peer = %self.addr, %why, "EKI heartbeat lost the link");
                let _ = self.reconnect().await;
            }
            Err(e) => {
                tracing::warn!(peer = %self.addr, error = %e, "EKI heartbeat failed");
                self.conn = None;
            }
        }
    }

    /// Run one command to its Ack, across drops (see the module docs).
    async fn execute(&mut self, command: Command) -> Result<Reply, EkiError> {
        if self.conn.is_none() {
            self.reconnect().await?;
        }
        let mut id = self.take_id();
        loop {
            match self.exchange(id, &command).await? {
                Exchange::Ack(r) => {
                    self.stat(|s| s.commands += 1);
                    return Ok(r);
                }
                Exchange::Dropped(why) => {
                    tracing::warn!(peer = %self.addr, id, %why, "EKI link dropped with a command in flight");
                    let last = self.reconnect().await?;
                    if last >= id && command.changes_state() {
                        // Executed; only the Ack was lost.
                        self.stat(|s| {
                            s.recovered_by_last += 1;
                            s.commands += 1;
                        });
                        return Ok(Reply {
                            id,
                            ..Reply::default()
                        });
                    }
                    if command.changes_state() {
                        self.stat(|s| s.resent += 1);
                    }
                    // Never ran (or had no effect): send it again, under a new Id so
                    // that Ids keep growing (a later LAST stays unambiguous).
                    id = self.take_id();
                }
            }
        }
    }

    /// The protocol message of `command` under `id`.
    fn message(&self, id: u64, command: &Command) -> Result<Cmd, EkiError> {
        let id = u32::try_from(id)
            .ok()
            .filter(|v| *v <= MAX_ID)
            .ok_or_else(|| {
                self.protocol(format!("command Id {id} exceeds the protocol's range"))
            })?;
        let o = &self.opts;
        let cart = |k: &Kuka| Cartesian::from_array(k.to_array());
        let op = match command {
            Command::PtpAxis(axes) => Op::PtpAxis {
                axes: *axes,
                vel: o.vel_pct,
            },
            Command::Ptp { pose, status_turn } => Op::Ptp {
                pos: Pose {
                    cart: cart(pose),
                    s: status_turn.map(|st| st.0),
                    t: status_turn.map(|st| st.1),
                },
                vel: o.vel_pct,
                base: o.base,
                tool: o.tool,
            },
            Command::Lin(pose) => Op::Lin {
                pos: cart(pose),
                vel: o.vel_pct,
                base: o.base,
                tool: o.tool,
            },
            Command::GetPose { tool } => Op::GetPose {
                base: o.base,
                tool: *tool,
            },
            Command::SetTool { tool, frame } => Op::SetTool {
                tool: *tool,
                frame: cart(frame),
            },
            Command::Last => Op::Last,
            Command::Ping => Op::Ping,
        };
        Ok(Cmd { id, op })
    }

    /// Send `command` as `id` and read its Ack. A refused command and a protocol
    /// violation are errors (the connection is then dropped: the stream cannot be trusted);
    /// a broken connection is [`Exchange::Dropped`].
    async fn exchange(&mut self, id: u64, command: &Command) -> Result<Exchange, EkiError> {
        let timeout = self.opts.command_timeout;
        let msg = self.message(id, command)?;
        let Some(conn) = self.conn.as_mut() else {
            return Ok(Exchange::Dropped("not connected".into()));
        };
        match conn.send(msg).await {
            Ok(()) => {}
            Err(codec::CodecError::Io(e)) => {
                self.conn = None;
                return Ok(Exchange::Dropped(format!("send: {e}")));
            }
            Err(e) => return Err(self.protocol(e.to_string())),
        }
        self.last_io = Instant::now();
        let next = match tokio::time::timeout(timeout, conn.next()).await {
            Err(_) => {
                // The controller may still be executing: the stream's state is unknown.
                self.conn = None;
                return Err(EkiError::Timeout {
                    peer: self.addr.clone(),
                    id,
                    timeout,
                });
            }
            Ok(n) => n,
        };
        self.last_io = Instant::now();
        let ack = match next {
            None => {
                self.conn = None;
                return Ok(Exchange::Dropped("closed by the controller".into()));
            }
            Some(Err(codec::CodecError::Io(e))) => {
                self.conn = None;
                return Ok(Exchange::Dropped(format!("read: {e}")));
            }
            Some(Err(e)) => {
                self.conn = None;
                return Err(self.protocol(e.to_string()));
            }
            Some(Ok(a)) => a,
        };
        if u64::from(ack.id) != id {
            self.conn = None;
            return Err(self.protocol(format!("Ack {} to command {id}", ack.id)));
        }
        match ack.status {
            Status::Done => Ok(Exchange::Ack(reply(&ack))),
            Status::Error => Err(EkiError::Refused {
                peer: self.addr.clone(),
                id,
                code: ack.code,
                message: ack.msg.unwrap_or_default(),
            }),
        }
    }
}

fn reply(ack: &Ack) -> Reply {
    Reply {
        id: u64::from(ack.id),
        pos: ack.pos.map(|p| {
            let [x, y, z, a, b, c] = p.cart.to_array();
            Kuka::new(x, y, z, a, b, c)
        }),
        status_turn: ack.pos.and_then(|p| p.s.zip(p.t)),
        axis: ack.axis,
        last: ack.last.map(u64::from),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use protocols::eki::deframe::Deframer;
    use protocols::eki::message::code;
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    use tokio::net::TcpListener;

    /// What the scripted controller does with the next state-changing command.
    #[derive(Debug, Clone, Copy, PartialEq)]
    enum Fault {
        None,
        /// Close when it arrives (the command is lost).
        LoseCommand,
        /// Execute it, then close before the Ack (the Ack is lost).
        LoseAck,
        /// Refuse it.
        Refuse,
        /// Never answer.
        Silent,
    }

    #[derive(Debug)]
    struct Fake {
        last: u32,
        executed: Vec<(u32, Op)>,
        faults: Vec<Fault>,
        pings: usize,
        connections: usize,
    }

    type Shared = Arc<Mutex<Fake>>;

    fn lock(s: &Shared) -> std::sync::MutexGuard<'_, Fake> {
        s.lock().unwrap()
    }

    /// A scripted KRL server: one connection at a time, one message at a time.
    async fn controller(faults: Vec<Fault>) -> (String, Shared, mpsc::UnboundedReceiver<String>) {
        let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = l.local_addr().unwrap().to_string();
        let state = Arc::new(Mutex::new(Fake {
            last: 0,
            executed: vec![],
            faults,
            pings: 0,
            connections: 0,
        }));
        let (tx, rx) = mpsc::unbounded_channel();
        let st = state.clone();
        tokio::spawn(async move {
            while let Ok((mut s, _)) = l.accept().await {
                lock(&st).connections += 1;
                let mut d = Deframer::new();
                let mut buf = [0u8; 4096];
                'conn: loop {
                    let n = match s.read(&mut buf).await {
                        Ok(0) | Err(_) => break,
                        Ok(n) => n,
                    };
                    d.push(&buf[..n]);
                    while let Some(m) = d.next_message() {
                        let cmd = Cmd::decode(&m.unwrap()).unwrap();
                        let _ = tx.send(cmd.op.name().to_string());
                        let ack = {
                            let mut f = lock(&st);
                            match &cmd.op {
                                Op::Last => Ack {
                                    last: Some(f.last),
                                    ..Ack::done(cmd.id)
                                },
                                Op::Ping => {
                                    f.pings += 1;
                                    Ack::done(cmd.id)
                                }
                                Op::GetPose { .. } => Ack {
                                    pos: Some(Pose {
                                        cart: Cartesian::from_array([
                                            1.0, 2.0, 3.0, 0.0, 90.0, 0.0,
                                        ]),
                                        s: Some(2),
                                        t: Some(2),
                                    }),
                                    ..Ack::done(cmd.id)
                                },
                                op => {
                                    let fault = if f.faults.is_empty() {
                                        Fault::None
                                    } else {
                                        f.faults.remove(0)
                                    };
                                    if cmd.id <= f.last {
                                        Ack::error(cmd.id, code::STALE_ID, "stale")
                                    } else {
                                        match fault {
                                            Fault::LoseCommand => break 'conn,
                                            Fault::Silent => continue,
                                            Fault::Refuse => Ack::error(
                                                cmd.id,
                                                code::UNREACHABLE,
                                                "soft limit A2",
                                            ),
                                            Fault::LoseAck | Fault::None => {
                                                f.executed.push((cmd.id, op.clone()));
                                                f.last = cmd.id;
                                                if fault == Fault::LoseAck {
                                                    break 'conn;
                                                }
                                                Ack::done(cmd.id)
                                            }
                                        }
                                    }
                                }
                            }
                        };
                        if s.write_all(&ack.to_bytes().unwrap()).await.is_err() {
                            break 'conn;
                        }
                    }
                }
            }
        });
        (addr, state, rx)
    }

    fn opts() -> LinkOptions {
        LinkOptions {
            command_timeout: Duration::from_secs(5),
            heartbeat: Duration::from_secs(60),
            backoff: Duration::from_millis(1),
            ..LinkOptions::default()
        }
    }

    fn axes(state: &Shared) -> Vec<f64> {
        lock(state)
            .executed
            .iter()
            .filter_map(|(_, op)| match op {
                Op::PtpAxis { axes, .. } => Some(axes[0]),
                _ => None,
            })
            .collect()
    }

    #[tokio::test]
    async fn a_lost_ack_is_recovered_by_last_and_not_repeated() {
        let (addr, state, _rx) = controller(vec![Fault::None, Fault::LoseAck, Fault::None]).await;
        let mut link = EkiLink::connect(&addr, opts()).await.unwrap();
        for a1 in [1.0, 2.0, 3.0] {
            link.ptp_axis(&[a1, -90.0, 90.0, 0.0, 90.0, 0.0])
                .await
                .unwrap();
        }
        assert_eq!(axes(&state), vec![1.0, 2.0, 3.0]);
        let s = link.stats();
        assert_eq!((s.reconnects, s.recovered_by_last, s.resent), (1, 1, 0));
        assert_eq!(lock(&state).connections, 2);
    }

    #[tokio::test]
    async fn a_lost_command_is_sent_again_under_a_new_id() {
        let (addr, state, _rx) = controller(vec![Fault::None, Fault::LoseCommand]).await;
        let mut link = EkiLink::connect(&addr, opts()).await.unwrap();
        for a1 in [1.0, 2.0, 3.0] {
            link.ptp_axis(&[a1, -90.0, 90.0, 0.0, 90.0, 0.0])
                .await
                .unwrap();
        }
        assert_eq!(axes(&state), vec![1.0, 2.0, 3.0]);
        let ids: Vec<u32> = lock(&state).executed.iter().map(|e| e.0).collect();
        assert!(ids.windows(2).all(|w| w[0] < w[1]), "{ids:?}");
        let s = link.stats();
        assert_eq!((s.reconnects, s.recovered_by_last, s.resent), (1, 0, 1));
    }

    #[tokio::test]
    async fn a_new_session_continues_the_ids() {
        let (addr, state, _rx) = controller(vec![]).await;
        let mut link = EkiLink::connect(&addr, opts()).await.unwrap();
        link.ptp_axis(&[1.0, -90.0, 90.0, 0.0, 90.0, 0.0])
            .await
            .unwrap();
        drop(link);
        // A second adapter (e.g. after a crash) must not be refused as stale.
        let mut link = EkiLink::connect(&addr, opts()).await.unwrap();
        link.ptp_axis(&[2.0, -90.0, 90.0, 0.0, 90.0, 0.0])
            .await
            .unwrap();
        assert_eq!(axes(&state), vec![1.0, 2.0]);
    }

    #[tokio::test]
    async fn a_refused_move_is_an_error_not_a_retry() {
        let (addr, state, mut rx) = controller(vec![Fault::Refuse]).await;
        let mut link = EkiLink::connect(&addr, opts()).await.unwrap();
        let e = link
            .ptp_axis(&[0.0, -140.0, 90.0, 0.0, 90.0, 0.0])
            .await
            .unwrap_err();
        assert!(
            matches!(
                e,
                EkiError::Refused {
                    code: code::UNREACHABLE,
                    ..
                }
            ),
            "{e}"
        );
        assert!(e.to_string().contains("soft limit A2"));
        assert!(axes(&state).is_empty());
        let mut seen = vec![];
        while let Ok(op) = rx.try_recv() {
            seen.push(op);
        }
        assert_eq!(seen, vec!["LAST", "PTP_AXIS"], "sent once");
        // The link stays usable.
        link.ptp_axis(&[5.0, -90.0, 90.0, 0.0, 90.0, 0.0])
            .await
            .unwrap();
        let p = link.pose().await.unwrap();
        assert_eq!((p.x, p.b), (1.0, 90.0));
    }

    #[tokio::test]
    async fn a_silent_controller_times_out() {
        let (addr, _state, _rx) = controller(vec![Fault::Silent]).await;
        let o = LinkOptions {
            command_timeout: Duration::from_millis(100),
            ..opts()
        };
        let mut link = EkiLink::connect(&addr, o).await.unwrap();
        let e = link.ptp_axis(&[1.0, -90.0, 90.0, 0.0, 90.0, 0.0]).await;
        assert!(matches!(e, Err(EkiError::Timeout { .. })), "{e:?}");
    }

    #[tokio::test]
    async fn pings_when_idle() {
        let (addr, state, mut rx) = controller(vec![]).await;
        let o = LinkOptions {
            heartbeat: Duration::from_millis(20),
            ..opts()
        };
        let _link = EkiLink::connect(&addr, o).await.unwrap();
        assert_eq!(rx.recv().await.as_deref(), Some("LAST"));
        assert_eq!(rx.recv().await.as_deref(), Some("PING"));
        assert_eq!(rx.recv().await.as_deref(), Some("PING"));
        assert!(lock(&state).pings >= 2);
    }

    #[tokio::test]
    async fn unreachable_controller_is_reported() {
        let l = TcpListener::bind("127.0.0.1:0").await.unwrap();
        let addr = l.local_addr().unwrap().to_string();
        drop(l);
        let e = EkiLink::connect(&addr, opts()).await.unwrap_err();
        assert!(matches!(e, EkiError::Unreachable { .. }), "{e}");
    }
}
