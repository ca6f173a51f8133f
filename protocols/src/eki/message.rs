//! The `<Cmd>` and `<Ack>` messages of the EKI protocol (the contract is in the [`crate::eki`]
//! module docs): Rust types, `encode` (appends to a `Vec<u8>`) and `decode` (one framed
//! message, e.g. from [`crate::eki::deframe`]), plus [`emitted_tags`], the EKI tag paths an
//! encoded message uses (for checking them against an EthernetKRL config).
//!
//! Decoding checks structure and syntax (root, required fields per `Op`, numbers); value
//! ranges (velocity, base and tool numbers) are checked by [`Cmd::validate`], which the
//! encoder applies and the KRL server/mock answer with [`code::OUT_OF_RANGE`].

use std::io::Write as _;

use thiserror::Error;

use crate::common::{AXIS_NAMES, Axes, Cartesian};
use crate::eki::deframe::DEFAULT_BUFFSIZE;
use crate::error::EncodeError;
use crate::xml::{Node, parse_tree, write_escaped, write_fixed};

/// Decimals written for REAL values (mm, degrees, percent).
pub const EKI_DECIMALS: usize = 6;

/// Highest base number (`BASE_DATA[1..32]`).
pub const MAX_BASE: u8 = 32;
/// Highest tool number (`TOOL_DATA[1..16]`).
pub const MAX_TOOL: u8 = 16;
/// Highest `Id` (KRL `INT` is a signed 32-bit integer).
pub const MAX_ID: u32 = i32::MAX as u32;

/// `Ack Code` values.
pub mod code {
    /// Done.
    pub const OK: u32 = 0;
    /// A required field is missing or does not parse.
    pub const MALFORMED: u32 = 1;
    /// `Op` is not one of ours.
    pub const UNKNOWN_OP: u32 = 2;
    /// A value outside its range: `Id` < 1, `Vel`, `Base`, `Tool`, `S` or `T`.
    pub const OUT_OF_RANGE: u32 = 3;
    /// Target outside the workspace or software limits, or no inverse kinematics.
    pub const UNREACHABLE: u32 = 4;
    /// The motion was aborted (stop, fault, drives off).
    pub const MOTION_FAILED: u32 = 5;
    /// `Id` not greater than the last completed state-changing command: not executed.
    pub const STALE_ID: u32 = 6;
    /// The robot cannot move now (mode, enabling, program state).
    pub const NOT_READY: u32 = 7;
}

/// Why a message was refused.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
pub enum MessageError {
    /// Not well-formed XML.
    #[error("not XML: {0}")]
    NotXml(String),
    /// The root is not the expected element.
    #[error("root element is <{found}>, expected <{expected}>")]
    WrongRoot {
        /// `Cmd` or `Ack`.
        expected: &'static str,
        /// The root found.
        found: String,
    },
    /// A required field is absent (an EKI tag path such as `Cmd/Pos/@X`).
    #[error("missing {0}")]
    Missing(&'static str),
    /// A field does not parse (or is not finite).
    #[error("invalid {field}: {value:?}")]
    Invalid {
        /// EKI tag path.
        field: &'static str,
        /// Text found.
        value: String,
    },
    /// `Op` is not one of ours.
    #[error("unknown Op {0:?}")]
    UnknownOp(String),
    /// Longer than EKI's buffer.
    #[error("message of {len} bytes exceeds {limit}")]
    TooLarge {
        /// Length.
        len: usize,
        /// Limit.
        limit: usize,
    },
}

impl MessageError {
    /// The `Ack Code` a server answers this error with.
    pub fn code(&self) -> u32 {
        match self {
            MessageError::UnknownOp(_) => code::UNKNOWN_OP,
            _ => code::MALFORMED,
        }
    }
}

/// A Cartesian pose with KUKA's optional Status and Turn (`E6POS` without external axes).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Pose {
    /// X Y Z A B C.
    pub cart: Cartesian,
    /// Status `S` (0..7), selects the arm configuration.
    pub s: Option<u8>,
    /// Turn `T` (0..63), selects the axis turns.
    pub t: Option<u8>,
}

/// What a command asks for. See the module docs of [`crate::eki`] for the fields each
/// operation carries.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// `PTP_AXIS`: joint move to `axes` (degrees) at `vel` percent.
    PtpAxis {
        /// A1..A6.
        axes: Axes,
        /// Percent of the maximum axis velocity, 0 < vel ≤ 100.
        vel: f64,
    },
    /// `PTP`: joint-interpolated move to a Cartesian pose in base `base` with tool `tool`.
    Ptp {
        /// Target; `S`/`T` fix the configuration when given.
        pos: Pose,
        /// Percent of the maximum axis velocity.
        vel: f64,
        /// Base number 0..32 (0 = world).
        base: u8,
        /// Tool number 0..16 (0 = flange).
        tool: u8,
    },
    /// `LIN`: straight-line move to a Cartesian pose.
    Lin {
        /// Target.
        pos: Cartesian,
        /// Percent of the maximum Cartesian velocity (`$VEL_MA.CP`).
        vel: f64,
        /// Base number 0..32.
        base: u8,
        /// Tool number 0..16.
        tool: u8,
    },
    /// `GET_POSE`: report the actual pose in base `base` with tool `tool`, and the axes.
    GetPose {
        /// Base number 0..32.
        base: u8,
        /// Tool number 0..16.
        tool: u8,
    },
    /// `SET_BASE`: write `BASE_DATA[base]` (in world).
    SetBase {
        /// Base number 1..32.
        base: u8,
        /// The frame.
        frame: Cartesian,
    },
    /// `SET_TOOL`: write `TOOL_DATA[tool]` (in the flange frame).
    ///
    /// It overwrites a tool the controller's other programs may use, so the adapter
    /// sends it only when the cell file allows it (`controller.set_tool = true`, default
    /// `false`) and the controller's tool differs from the cell's: at most once per run.
    /// It learns the controller's tool from a `GET_POSE` at standstill (the reported TCP
    /// against the nominal flange pose of the reported axes) — no message of its own.
    SetTool {
        /// Tool number 1..16.
        tool: u8,
        /// The frame.
        frame: Cartesian,
    },
    /// `LAST`: report the Id of the last completed state-changing command.
    Last,
    /// `PING`: liveness check.
    Ping,
}

impl Op {
    /// The `Op` attribute value.
    pub fn name(&self) -> &'static str {
        match self {
            Op::PtpAxis { .. } => "PTP_AXIS",
            Op::Ptp { .. } => "PTP",
            Op::Lin { .. } => "LIN",
            Op::GetPose { .. } => "GET_POSE",
            Op::SetBase { .. } => "SET_BASE",
            Op::SetTool { .. } => "SET_TOOL",
            Op::Last => "LAST",
            Op::Ping => "PING",
        }
    }

    /// Every `Op` name.
    pub const NAMES: [&'static str; 8] = [
        "PTP_AXIS", "PTP", "LIN", "GET_POSE", "SET_BASE", "SET_TOOL", "LAST", "PING",
    ];

    /// True for commands that move the robot or change its data (`PTP_AXIS`, `PTP`, `LIN`,
    /// `SET_BASE`, `SET_TOOL`): these are counted by `LAST` and guarded by `STALE_ID`.
    pub fn changes_state(&self) -> bool {
        !matches!(self, Op::GetPose { .. } | Op::Last | Op::Ping)
    }
}

/// adapter → robot: `<Cmd Id=".." Op=".." …>…</Cmd>`.
#[derive(Debug, Clone, PartialEq)]
pub struct Cmd {
    /// Request id, 1..=[`MAX_ID`], increasing within a session; echoed in the Ack.
    pub id: u32,
    /// The operation and its fields.
    pub op: Op,
}

/// `Ack Status`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// `DONE`.
    Done,
    /// `ERROR`.
    Error,
}

impl Status {
    /// The attribute value.
    pub fn as_str(self) -> &'static str {
        match self {
            Status::Done => "DONE",
            Status::Error => "ERROR",
        }
    }
}

/// robot → adapter: `<Ack Id=".." Status=".." Code=".." [Last=".."]>[<Pos/>][<Axis/>][<Msg/>]</Ack>`.
#[derive(Debug, Clone, PartialEq)]
pub struct Ack {
    /// The Id of the command answered (0 when the command's Id could not be read).
    pub id: u32,
    /// `DONE` or `ERROR`.
    pub status: Status,
    /// One of [`code`]; 0 with `DONE`.
    pub code: u32,
    /// `LAST` only: the Id of the last completed state-changing command (0: none yet).
    pub last: Option<u32>,
    /// Actual pose after the command (motions, `GET_POSE`).
    pub pos: Option<Pose>,
    /// Actual axes after the command (motions, `GET_POSE`).
    pub axis: Option<Axes>,
    /// Human-readable detail (errors). An empty message is the same as none: it is not
    /// written and decodes as `None`.
    pub msg: Option<String>,
}

impl Ack {
    /// A `DONE` ack with nothing else.
    pub fn done(id: u32) -> Ack {
        Ack {
            id,
            status: Status::Done,
            code: code::OK,
            last: None,
            pos: None,
            axis: None,
            msg: None,
        }
    }

    /// An `ERROR` ack with a code and message.
    pub fn error(id: u32, code: u32, msg: &str) -> Ack {
        Ack {
            id,
            status: Status::Error,
            code,
            last: None,
            pos: None,
            axis: None,
            msg: Some(msg.to_owned()),
        }
    }
}

// ---------------------------------------------------------------------------------------
// Encoding

fn put_real(out: &mut Vec<u8>, name: &str, v: f64, field: &str) -> Result<(), EncodeError> {
    if !v.is_finite() {
        return Err(EncodeError::NonFinite {
            field: field.to_owned(),
        });
    }
    out.push(b' ');
    out.extend_from_slice(name.as_bytes());
    out.extend_from_slice(b"=\"");
    write_fixed(out, v, EKI_DECIMALS);
    out.push(b'"');
    Ok(())
}

fn put_int(out: &mut Vec<u8>, name: &str, v: u32) {
    let _ = write!(out, " {name}=\"{v}\"");
}

/// Writes `<Pos X=".." …/>`; `fields` are the EKI tag paths (`CMD_POS`/`ACK_POS`) an error
/// names.
fn put_cart(
    out: &mut Vec<u8>,
    fields: &[&str; 8],
    c: &Cartesian,
    st: Option<(Option<u8>, Option<u8>)>,
) -> Result<(), EncodeError> {
    out.extend_from_slice(b"<Pos");
    for ((n, v), field) in Cartesian::NAMES.iter().zip(c.to_array()).zip(fields) {
        put_real(out, n, v, field)?;
    }
    if let Some((s, t)) = st {
        if let Some(s) = s {
            put_int(out, "S", u32::from(s));
        }
        if let Some(t) = t {
            put_int(out, "T", u32::from(t));
        }
    }
    out.extend_from_slice(b"/>");
    Ok(())
}

/// Writes `<Axis A1=".." …/>`; `fields` as for [`put_cart`].
fn put_axes(out: &mut Vec<u8>, fields: &[&str; 6], a: &Axes) -> Result<(), EncodeError> {
    out.extend_from_slice(b"<Axis");
    for ((n, v), field) in AXIS_NAMES.iter().zip(a).zip(fields) {
        put_real(out, n, *v, field)?;
    }
    out.extend_from_slice(b"/>");
    Ok(())
}

fn finish(out: &mut Vec<u8>, start: usize, r: Result<(), EncodeError>) -> Result<(), EncodeError> {
    let r = r.and_then(|()| {
        let len = out.len() - start;
        if len > DEFAULT_BUFFSIZE {
            Err(EncodeError::OutOfRange {
                field: "message length".into(),
                value: len.to_string(),
            })
        } else {
            Ok(())
        }
    });
    if r.is_err() {
        out.truncate(start);
    }
    r
}

fn out_of_range(field: &str, value: impl ToString) -> EncodeError {
    EncodeError::OutOfRange {
        field: field.to_owned(),
        value: value.to_string(),
    }
}

impl Cmd {
    /// Checks value ranges: `Id` 1..=[`MAX_ID`], `Vel` in (0, 100], `Base` 0..=32 (1..=32 for
    /// `SET_BASE`), `Tool` 0..=16 (1..=16 for `SET_TOOL`), `S` 0..=7, `T` 0..=63.
    pub fn validate(&self) -> Result<(), EncodeError> {
        if self.id == 0 || self.id > MAX_ID {
            return Err(out_of_range("Cmd/@Id", self.id));
        }
        let vel_ok = |v: f64| v.is_finite() && v > 0.0 && v <= 100.0;
        let (vel, base, tool, min_base, min_tool) = match &self.op {
            Op::PtpAxis { vel, .. } => (Some(*vel), None, None, 0, 0),
            Op::Ptp {
                vel,
                base,
                tool,
                pos,
            } => {
                if pos.s.is_some_and(|s| s > 7) {
                    return Err(out_of_range("Cmd/Pos/@S", pos.s.unwrap_or(0)));
                }
                if pos.t.is_some_and(|t| t > 63) {
                    return Err(out_of_range("Cmd/Pos/@T", pos.t.unwrap_or(0)));
                }
                (Some(*vel), Some(*base), Some(*tool), 0, 0)
            }
            Op::Lin {
                vel, base, tool, ..
            } => (Some(*vel), Some(*base), Some(*tool), 0, 0),
            Op::GetPose { base, tool } => (None, Some(*base), Some(*tool), 0, 0),
            Op::SetBase { base, .. } => (None, Some(*base), None, 1, 0),
            Op::SetTool { tool, .. } => (None, None, Some(*tool), 0, 1),
            Op::Last | Op::Ping => (None, None, None, 0, 0),
        };
        if let Some(v) = vel
            && !vel_ok(v)
        {
            return Err(out_of_range("Cmd/@Vel", v));
        }
        if let Some(b) = base
            && !(min_base..=MAX_BASE).contains(&b)
        {
            return Err(out_of_range("Cmd/@Base", b));
        }
        if let Some(t) = tool
            && !(min_tool..=MAX_TOOL).contains(&t)
        {
            return Err(out_of_range("Cmd/@Tool", t));
        }
        Ok(())
    }

    /// Appends the message. Refuses (writing nothing) what [`Cmd::validate`] refuses and
    /// non-finite values.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        let start = out.len();
        let r = self.validate().and_then(|()| self.encode_inner(out));
        finish(out, start, r)
    }

    /// The encoded message as a new buffer.
    pub fn to_bytes(&self) -> Result<Vec<u8>, EncodeError> {
        let mut v = Vec::with_capacity(256);
        self.encode(&mut v)?;
        Ok(v)
    }

    fn encode_inner(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        let _ = write!(out, "<Cmd Id=\"{}\" Op=\"{}\"", self.id, self.op.name());
        let bt = |out: &mut Vec<u8>, base: Option<u8>, tool: Option<u8>| {
            if let Some(b) = base {
                put_int(out, "Base", u32::from(b));
            }
            if let Some(t) = tool {
                put_int(out, "Tool", u32::from(t));
            }
        };
        match &self.op {
            Op::PtpAxis { axes, vel } => {
                put_real(out, "Vel", *vel, "Cmd/@Vel")?;
                out.push(b'>');
                put_axes(out, &CMD_AXIS, axes)?;
            }
            Op::Ptp {
                pos,
                vel,
                base,
                tool,
            } => {
                put_real(out, "Vel", *vel, "Cmd/@Vel")?;
                bt(out, Some(*base), Some(*tool));
                out.push(b'>');
                put_cart(out, &CMD_POS, &pos.cart, Some((pos.s, pos.t)))?;
            }
            Op::Lin {
                pos,
                vel,
                base,
                tool,
            } => {
                put_real(out, "Vel", *vel, "Cmd/@Vel")?;
                bt(out, Some(*base), Some(*tool));
                out.push(b'>');
                put_cart(out, &CMD_POS, pos, None)?;
            }
            Op::GetPose { base, tool } => {
                bt(out, Some(*base), Some(*tool));
                out.push(b'>');
            }
            Op::SetBase { base, frame } => {
                bt(out, Some(*base), None);
                out.push(b'>');
                put_cart(out, &CMD_POS, frame, None)?;
            }
            Op::SetTool { tool, frame } => {
                bt(out, None, Some(*tool));
                out.push(b'>');
                put_cart(out, &CMD_POS, frame, None)?;
            }
            Op::Last | Op::Ping => out.push(b'>'),
        }
        out.extend_from_slice(b"</Cmd>");
        Ok(())
    }

    /// Parses one framed `<Cmd>` message.
    pub fn decode(bytes: &[u8]) -> Result<Cmd, MessageError> {
        let root = parse_root(bytes, "Cmd")?;
        let id = req_u32(&root, "Id", "Cmd/@Id")?;
        let op_s = root.attr("Op").ok_or(MessageError::Missing("Cmd/@Op"))?;
        let vel = || req_real(&root, "Vel", "Cmd/@Vel");
        let base = || req_u8(&root, "Base", "Cmd/@Base");
        let tool = || req_u8(&root, "Tool", "Cmd/@Tool");
        let pos = || -> Result<&Node, MessageError> {
            root.child("Pos").ok_or(MessageError::Missing("Cmd/Pos"))
        };
        let op = match crate::xml::trim_xml(op_s) {
            "PTP_AXIS" => Op::PtpAxis {
                axes: read_axes(
                    root.child("Axis")
                        .ok_or(MessageError::Missing("Cmd/Axis"))?,
                    &CMD_AXIS,
                )?,
                vel: vel()?,
            },
            "PTP" => Op::Ptp {
                pos: read_pose(pos()?, &CMD_POS)?,
                vel: vel()?,
                base: base()?,
                tool: tool()?,
            },
            "LIN" => Op::Lin {
                pos: read_cart(pos()?, &CMD_POS)?,
                vel: vel()?,
                base: base()?,
                tool: tool()?,
            },
            "GET_POSE" => Op::GetPose {
                base: base()?,
                tool: tool()?,
            },
            "SET_BASE" => Op::SetBase {
                base: base()?,
                frame: read_cart(pos()?, &CMD_POS)?,
            },
            "SET_TOOL" => Op::SetTool {
                tool: tool()?,
                frame: read_cart(pos()?, &CMD_POS)?,
            },
            "LAST" => Op::Last,
            "PING" => Op::Ping,
            other => return Err(MessageError::UnknownOp(other.to_owned())),
        };
        Ok(Cmd { id, op })
    }

    /// The `Id` of a `<Cmd>` message that may be otherwise broken, so that an error Ack can
    /// still name it.
    pub fn peek_id(bytes: &[u8]) -> Option<u32> {
        let root = parse_root(bytes, "Cmd").ok()?;
        req_u32(&root, "Id", "Cmd/@Id").ok()
    }
}

impl Ack {
    /// Appends the message. Refuses (writing nothing) non-finite values, an `Id` or `Code`
    /// above [`MAX_ID`], `S` > 7 or `T` > 63.
    pub fn encode(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        let start = out.len();
        let r = self.encode_inner(out);
        finish(out, start, r)
    }

    /// The encoded message as a new buffer.
    pub fn to_bytes(&self) -> Result<Vec<u8>, EncodeError> {
        let mut v = Vec::with_capacity(256);
        self.encode(&mut v)?;
        Ok(v)
    }

    fn encode_inner(&self, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        for (field, v) in [
            ("Ack/@Id", Some(self.id)),
            ("Ack/@Code", Some(self.code)),
            ("Ack/@Last", self.last),
        ] {
            if let Some(v) = v
                && v > MAX_ID
            {
                return Err(out_of_range(field, v));
            }
        }
        if let Some(p) = &self.pos {
            if p.s.is_some_and(|s| s > 7) {
                return Err(out_of_range("Ack/Pos/@S", p.s.unwrap_or(0)));
            }
            if p.t.is_some_and(|t| t > 63) {
                return Err(out_of_range("Ack/Pos/@T", p.t.unwrap_or(0)));
            }
        }
        let _ = write!(
            out,
            "<Ack Id=\"{}\" Status=\"{}\" Code=\"{}\"",
            self.id,
            self.status.as_str(),
            self.code
        );
        if let Some(l) = self.last {
            put_int(out, "Last", l);
        }
        out.push(b'>');
        if let Some(p) = &self.pos {
            put_cart(out, &ACK_POS, &p.cart, Some((p.s, p.t)))?;
        }
        if let Some(a) = &self.axis {
            put_axes(out, &ACK_AXIS, a)?;
        }
        if let Some(m) = self.msg.as_deref().filter(|m| !m.is_empty()) {
            out.extend_from_slice(b"<Msg>");
            write_escaped(out, m);
            out.extend_from_slice(b"</Msg>");
        }
        out.extend_from_slice(b"</Ack>");
        Ok(())
    }

    /// Parses one framed `<Ack>` message.
    pub fn decode(bytes: &[u8]) -> Result<Ack, MessageError> {
        let root = parse_root(bytes, "Ack")?;
        let id = req_u32(&root, "Id", "Ack/@Id")?;
        let status = match root.attr("Status").map(crate::xml::trim_xml) {
            Some("DONE") => Status::Done,
            Some("ERROR") => Status::Error,
            Some(other) => {
                return Err(MessageError::Invalid {
                    field: "Ack/@Status",
                    value: other.to_owned(),
                });
            }
            None => return Err(MessageError::Missing("Ack/@Status")),
        };
        let code = req_u32(&root, "Code", "Ack/@Code")?;
        let last = match root.attr("Last").map(crate::xml::trim_xml) {
            Some(s) if !s.is_empty() => Some(req_u32(&root, "Last", "Ack/@Last")?),
            _ => None,
        };
        // A KRL `EKI_Send` may emit declared elements it did not set, with empty values:
        // such an element counts as absent.
        let present = |n: &&Node| {
            n.attrs
                .iter()
                .any(|(_, v)| !crate::xml::trim_xml(v).is_empty())
        };
        let pos = root
            .child("Pos")
            .filter(present)
            .map(|n| read_pose(n, &ACK_POS))
            .transpose()?;
        let axis = root
            .child("Axis")
            .filter(present)
            .map(|n| read_axes(n, &ACK_AXIS))
            .transpose()?;
        let msg = root
            .child("Msg")
            .map(|n| n.text.clone())
            .filter(|m| !m.is_empty());
        Ok(Ack {
            id,
            status,
            code,
            last,
            pos,
            axis,
            msg,
        })
    }
}

// ---------------------------------------------------------------------------------------
// Decoding helpers (the tag paths are also the encoders' error fields)

const CMD_POS: [&str; 8] = [
    "Cmd/Pos/@X",
    "Cmd/Pos/@Y",
    "Cmd/Pos/@Z",
    "Cmd/Pos/@A",
    "Cmd/Pos/@B",
    "Cmd/Pos/@C",
    "Cmd/Pos/@S",
    "Cmd/Pos/@T",
];
const ACK_POS: [&str; 8] = [
    "Ack/Pos/@X",
    "Ack/Pos/@Y",
    "Ack/Pos/@Z",
    "Ack/Pos/@A",
    "Ack/Pos/@B",
    "Ack/Pos/@C",
    "Ack/Pos/@S",
    "Ack/Pos/@T",
];
const CMD_AXIS: [&str; 6] = [
    "Cmd/Axis/@A1",
    "Cmd/Axis/@A2",
    "Cmd/Axis/@A3",
    "Cmd/Axis/@A4",
    "Cmd/Axis/@A5",
    "Cmd/Axis/@A6",
];
const ACK_AXIS: [&str; 6] = [
    "Ack/Axis/@A1",
    "Ack/Axis/@A2",
    "Ack/Axis/@A3",
    "Ack/Axis/@A4",
    "Ack/Axis/@A5",
    "Ack/Axis/@A6",
];

fn parse_root(bytes: &[u8], expected: &'static str) -> Result<Node, MessageError> {
    if bytes.len() > DEFAULT_BUFFSIZE {
        return Err(MessageError::TooLarge {
            len: bytes.len(),
            limit: DEFAULT_BUFFSIZE,
        });
    }
    let s = std::str::from_utf8(bytes).map_err(|e| MessageError::NotXml(e.to_string()))?;
    let root = parse_tree(s).map_err(MessageError::NotXml)?;
    if root.name != expected {
        return Err(MessageError::WrongRoot {
            expected,
            found: root.name,
        });
    }
    Ok(root)
}

fn req<'n>(n: &'n Node, attr: &str, field: &'static str) -> Result<&'n str, MessageError> {
    n.attr(attr)
        .map(crate::xml::trim_xml)
        .ok_or(MessageError::Missing(field))
}

fn invalid(field: &'static str, value: &str) -> MessageError {
    MessageError::Invalid {
        field,
        value: value.to_owned(),
    }
}

fn req_u32(n: &Node, attr: &str, field: &'static str) -> Result<u32, MessageError> {
    let s = req(n, attr, field)?;
    match s.parse::<u32>() {
        Ok(v) if v <= MAX_ID => Ok(v),
        _ => Err(invalid(field, s)),
    }
}

fn req_u8(n: &Node, attr: &str, field: &'static str) -> Result<u8, MessageError> {
    let s = req(n, attr, field)?;
    s.parse::<u8>().map_err(|_| invalid(field, s))
}

fn opt_u8(n: &Node, attr: &str, field: &'static str) -> Result<Option<u8>, MessageError> {
    match n.attr(attr).map(crate::xml::trim_xml) {
        None | Some("") => Ok(None),
        Some(_) => req_u8(n, attr, field).map(Some),
    }
}

fn req_real(n: &Node, attr: &str, field: &'static str) -> Result<f64, MessageError> {
    let s = req(n, attr, field)?;
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        _ => Err(invalid(field, s)),
    }
}

fn read_cart(n: &Node, fields: &[&'static str; 8]) -> Result<Cartesian, MessageError> {
    let mut v = [0.0; 6];
    for (i, name) in Cartesian::NAMES.iter().enumerate() {
        v[i] = req_real(n, name, fields[i])?;
    }
    Ok(Cartesian::from_array(v))
}

fn read_pose(n: &Node, fields: &[&'static str; 8]) -> Result<Pose, MessageError> {
    Ok(Pose {
        cart: read_cart(n, fields)?,
        s: opt_u8(n, "S", fields[6])?,
        t: opt_u8(n, "T", fields[7])?,
    })
}

fn read_axes(n: &Node, fields: &[&'static str; 6]) -> Result<Axes, MessageError> {
    let mut v = [0.0; 6];
    for (i, name) in AXIS_NAMES.iter().enumerate() {
        v[i] = req_real(n, name, fields[i])?;
    }
    Ok(v)
}

/// The EKI tag paths an encoded message uses, in document order: `Root/@Attr` for each
/// attribute, `Root/Child/@Attr` for child attributes, and the element path (`Ack/Msg`) for
/// an element with text. These are the paths an EthernetKRL config must declare.
pub fn emitted_tags(bytes: &[u8]) -> Result<Vec<String>, MessageError> {
    let s = std::str::from_utf8(bytes).map_err(|e| MessageError::NotXml(e.to_string()))?;
    let root = parse_tree(s).map_err(MessageError::NotXml)?;
    let mut out = Vec::new();
    fn walk(n: &Node, path: &str, out: &mut Vec<String>) {
        for (k, _) in &n.attrs {
            out.push(format!("{path}/@{k}"));
        }
        if !n.text.is_empty() && (n.children.is_empty() || !crate::xml::only_whitespace(&n.text)) {
            out.push(path.to_owned());
        }
        for c in &n.children {
            walk(c, &format!("{path}/{}", c.name), out);
        }
    }
    walk(&root, &root.name, &mut out);
    Ok(out)
}
