//! The files the controller needs so that the adapter can talk to it
//! (`reentry controller-files`):
//!
//! - `ReEntry.xml`: the EthernetKRL config (written by `protocols::eki::config`, declaring
//!   every tag of our `<Cmd>`/`<Ack>` protocol; the EKI channel is named after the file);
//! - `reentry_eki.src`/`.dat`: the KRL command server (template
//!   `controller/eki_server.src`): waits for a whole `<Cmd>`, reads the fields its `Op`
//!   needs, checks ranges and the `Id` against the last completed one, executes, answers
//!   one `<Ack>`, remembers the last completed state-changing `Id` for `LAST`;
//! - `ReEntryRsi.xml`: the RSI Ethernet config (written by `protocols::rsi::config`; the
//!   same model gives the adapter its `<Rob>`/`<Sen>` layouts, see [`rsi_config`]);
//! - the RSI context ([`super::rsi_context`], per `controller.rsi`): RSI 3 `ReEntry.rsi`,
//!   `ReEntry.rsi.xml`, `ReEntry.rsi.diagram`; RSI 4/5 `ReEntry.rsix`. Its Ethernet object
//!   reads `ReEntryRsi.xml` and stops after `controller.rsi_timeout` late replies; POSCORR
//!   and AXISCORR are linked to the RKorr and AK channels of that config's RECEIVE list,
//!   STOP to `Stop`; the correction limits and monitors carry the cell's `[rsi]` limits.
//! - `reentry_rsi.src`/`.dat`: runs the drilling program with RSI on: `DECL INT RET`,
//!   `RET = RSI_CREATE(context, CONT_ID, TRUE)` (`"ReEntry.rsi"` for RSI 3, `"ReEntry"`
//!   for RSI 4/5), `RET <> RSIOK` halts, `RSI_ON(#ABSOLUTE)` (RSI 3) or
//!   `RSI_ON(#ABSOLUTE, #IPO_FAST | #IPO)` (RSI 4/5, from `controller.rsi_cycle_ms`), calls
//!   the program (its motions are corrected; no `RSI_MOVECORR`, which is for sensor-guided
//!   motion without a programmed path), `RSI_OFF`, `RSI_DELETE`.
//!
//! Tag names, `Op` names, codes and flags are taken from the protocols crate when the
//! template is filled, so the server cannot drift from the adapter; the context's links are
//! computed from the RSI config's RECEIVE list, so the context cannot drift from the
//! stream.

use super::drill::DataDat;
use super::names::{check_ident, printable};
use super::rsi_context::{self, ObjKind, RsiContext};
use super::{KrlError, KrlFile, render, setting};
use askama::Template;
use protocols::eki::config::{
    ACK_TAGS, CMD_TAGS, DEFAULT_ALIVE_FLAG, DEFAULT_CMD_FLAG, EkiConfig, EkiType,
};
use protocols::eki::message::{MAX_BASE, MAX_TOOL, Op, Status, code};
use protocols::rsi::config::RsiConfig;
use reentry_metrology::error::{Error, Result};
use reentry_station::cell::{Cell, RsiGeneration};
use std::net::SocketAddr;

/// EKI channel name = name of the EthernetKRL config file without `.xml`.
pub const EKI_CHANNEL: &str = "ReEntry";
/// File name of the RSI Ethernet config (the context's `ETHERNET1` object reads it).
pub const RSI_CONFIG_FILE: &str = "ReEntryRsi.xml";
/// Name of the RSI context the RSI program creates (files: [`super::rsi_context`]).
pub const RSI_CONTEXT: &str = super::rsi_context::CONTEXT_NAME;
/// Name of the EKI server program.
pub const EKI_PROGRAM: &str = "reentry_eki";
/// Name of the RSI program.
pub const RSI_PROGRAM: &str = "reentry_rsi";

fn parse_addr(field: &str, s: &str) -> Result<SocketAddr, KrlError> {
    s.parse::<SocketAddr>().map_err(|_| {
        setting(
            field,
            format!("`{}` is not an ip:port address", printable(s)),
        )
    })
}

/// The EthernetKRL config for the cell: the controller serves on `controller.eki`.
pub fn eki_config(cell: &Cell) -> Result<EkiConfig, KrlError> {
    let a = parse_addr("controller.eki", &cell.controller.eki)?;
    let mut c = EkiConfig::reentry(&a.ip().to_string(), a.port());
    c.internal.buffsize = Some(
        u32::try_from(cell.controller.eki_buffer)
            .map_err(|_| setting("controller.eki_buffer", "too large"))?,
    );
    Ok(c)
}

/// The RSI Ethernet config the adapter and the controller share: the cell's
/// `controller.rsi_config` file when it names one, else
/// [`RsiConfig::adapter_default`] for the adapter at `adapter_ip` (default: the host of
/// `controller.rsi_listen`, refused when that is unspecified such as `0.0.0.0`) and the
/// port of `controller.rsi_listen`.
pub fn rsi_config(cell: &Cell, adapter_ip: Option<&str>) -> Result<RsiConfig> {
    if let Some(p) = &cell.controller.rsi_config {
        let path = cell.resolve(p);
        let text = reentry_station::fsutil::read_text(&path)?;
        return RsiConfig::from_xml(&text).map_err(|e| {
            Error::input(
                reentry_metrology::error::Location::file(&path),
                e.to_string(),
            )
        });
    }
    let listen = parse_addr("controller.rsi_listen", &cell.controller.rsi_listen)?;
    let ip = match adapter_ip {
        Some(ip) => ip.parse::<std::net::IpAddr>().map_err(|_| {
            setting(
                "adapter ip",
                format!("`{}` is not an IP address", printable(ip)),
            )
        })?,
        None if listen.ip().is_unspecified() => {
            return Err(setting(
                "controller.rsi_listen",
                format!(
                    "listens on {listen}: the controller needs the adapter's own address (give it explicitly)"
                ),
            )
            .into());
        }
        None => listen.ip(),
    };
    Ok(RsiConfig::adapter_default(&ip.to_string(), listen.port()))
}

/// One `EKI_Get…` of the server: presence flag index, tag, function, target variable.
struct GetField {
    idx: usize,
    tag: &'static str,
    getter: &'static str,
    target: String,
}

/// One `EKI_Set…` of an Ack group.
struct SetField {
    tag: &'static str,
    setter: &'static str,
    source: String,
}

/// `OP_NO` of every `Op` (its position in `Op::NAMES`, from 1).
struct OpNos {
    ptp_axis: usize,
    ptp: usize,
    lin: usize,
    get_pose: usize,
    set_base: usize,
    set_tool: usize,
    last: usize,
    ping: usize,
}

/// The `Ack Code` values.
struct Codes {
    ok: u32,
    malformed: u32,
    unknown_op: u32,
    out_of_range: u32,
    unreachable: u32,
    stale_id: u32,
}

/// Presence-flag indices the server tests.
struct Has {
    vel: usize,
    base: usize,
    tool: usize,
    s: usize,
    t: usize,
    axis: Vec<usize>,
    pos: Vec<usize>,
}

#[derive(Template)]
#[template(path = "controller/eki_server.src", escape = "none")]
struct EkiServerSrc<'a> {
    name: &'a str,
    comments: &'a [String],
    ch: &'a str,
    cmd_flag: u32,
    alive_flag: u32,
    tool: u32,
    ops: &'a [(&'static str, usize)],
    no: &'a OpNos,
    code: &'a Codes,
    has: &'a Has,
    id_idx: usize,
    op_idx: usize,
    gets: &'a [GetField],
    head: &'a [SetField],
    last: &'a SetField,
    pos: &'a [SetField],
    axis: &'a [SetField],
    msg_tag: &'a str,
    status_tag: &'a str,
    done: &'a str,
    error: &'a str,
    max_base: u8,
    max_tool: u8,
}

#[derive(Template)]
#[template(path = "controller/eki_server.dat", escape = "none")]
struct EkiServerDat<'a> {
    name: &'a str,
    comments: &'a [String],
    n_fields: usize,
}

#[derive(Template)]
#[template(path = "controller/rsi.src", escape = "none")]
struct RsiSrc<'a> {
    name: &'a str,
    comments: &'a [String],
    generation: &'a str,
    create: &'a str,
    on_args: &'a str,
    program: &'a str,
    tool: u32,
    timeout: u32,
}

fn op_no(name: &str) -> Result<usize, KrlError> {
    Op::NAMES
        .iter()
        .position(|n| *n == name)
        .map(|i| i + 1)
        .ok_or_else(|| setting("protocols", format!("Op `{name}` is not in Op::NAMES")))
}

fn drift(tag: &str) -> KrlError {
    setting(
        "protocols",
        format!("the EKI server template does not know the tag `{tag}`"),
    )
}

/// KRL target of a `<Cmd>` tag, and the getter for its type.
fn cmd_target(tag: &str, ty: EkiType) -> Result<(String, &'static str), KrlError> {
    let getter = match ty {
        EkiType::Int => "EKI_GetInt",
        EkiType::Real => "EKI_GetReal",
        EkiType::String => "EKI_GetString",
        EkiType::Bool => "EKI_GetBool",
    };
    let target = match tag {
        "Cmd/@Id" => "CMD_ID".to_string(),
        "Cmd/@Op" => "OP_TXT[]".to_string(),
        "Cmd/@Vel" => "VEL".to_string(),
        "Cmd/@Base" => "BASE_NO".to_string(),
        "Cmd/@Tool" => "TOOL_NO".to_string(),
        "Cmd/Pos/@S" => "S_NO".to_string(),
        "Cmd/Pos/@T" => "T_NO".to_string(),
        t => match (t.strip_prefix("Cmd/Axis/@"), t.strip_prefix("Cmd/Pos/@")) {
            (Some(a), _) if protocols::AXIS_NAMES.contains(&a) => format!("TGT_AXIS.{a}"),
            (_, Some(c)) if protocols::Cartesian::NAMES.contains(&c) => format!("TGT_FRAME.{c}"),
            _ => return Err(drift(tag)),
        },
    };
    Ok((target, getter))
}

/// The EKI server's tables, from the protocol's own: its `<Cmd>` getters and the
/// presence flags it tests, its `<Ack>` setters, the `Op` numbers and the codes.
struct EkiServer {
    cmd: CmdFields,
    ack: AckFields,
    ops: Vec<(&'static str, usize)>,
    no: OpNos,
    codes: Codes,
}

/// The `<Cmd>` side of the server: one getter per tag, and the flag indices it tests.
struct CmdFields {
    gets: Vec<GetField>,
    id_idx: usize,
    op_idx: usize,
    has: Has,
}

/// The `<Ack>` side of the server: its setters by group, and the tags it writes itself.
struct AckFields {
    head: Vec<SetField>,
    last: SetField,
    pos: Vec<SetField>,
    axis: Vec<SetField>,
    msg_tag: &'static str,
    status_tag: &'static str,
}

impl CmdFields {
    /// A getter for every tag of `CMD_TAGS`; refuses a table that lacks a field read.
    fn from_protocol() -> Result<Self, KrlError> {
        let mut gets = Vec::new();
        let (mut id_idx, mut op_idx) = (0, 0);
        let mut has = Has {
            vel: 0,
            base: 0,
            tool: 0,
            s: 0,
            t: 0,
            axis: Vec::new(),
            pos: Vec::new(),
        };
        for (i, (tag, ty)) in CMD_TAGS.iter().enumerate() {
            let idx = i + 1;
            let (target, getter) = cmd_target(tag, *ty)?;
            match *tag {
                "Cmd/@Id" => id_idx = idx,
                "Cmd/@Op" => op_idx = idx,
                "Cmd/@Vel" => has.vel = idx,
                "Cmd/@Base" => has.base = idx,
                "Cmd/@Tool" => has.tool = idx,
                "Cmd/Pos/@S" => has.s = idx,
                "Cmd/Pos/@T" => has.t = idx,
                t if t.starts_with("Cmd/Axis/") => has.axis.push(idx),
                _ => has.pos.push(idx),
            }
            gets.push(GetField {
                idx,
                tag,
                getter,
                target,
            });
        }
        if [id_idx, op_idx, has.vel, has.base, has.tool, has.s, has.t].contains(&0)
            || has.axis.len() != 6
            || has.pos.len() != 6
        {
            return Err(setting(
                "protocols",
                "CMD_TAGS lacks a field the server reads",
            ));
        }
        Ok(Self {
            gets,
            id_idx,
            op_idx,
            has,
        })
    }
}

impl AckFields {
    /// A setter for every tag of `ACK_TAGS`; refuses a table that lacks a tag written.
    fn from_protocol() -> Result<Self, KrlError> {
        let mut head = Vec::new();
        let mut last = None;
        let mut pos = Vec::new();
        let mut axis = Vec::new();
        let mut msg_tag = None;
        let mut status_tag = None;
        for tag in ACK_TAGS {
            let f = |setter: &'static str, source: String| SetField {
                tag,
                setter,
                source,
            };
            match tag {
                "Ack/@Id" => head.push(f("EKI_SetInt", "CMD_ID".into())),
                "Ack/@Status" => status_tag = Some(tag),
                "Ack/@Code" => head.push(f("EKI_SetInt", "CODE".into())),
                "Ack/@Last" => last = Some(f("EKI_SetInt", "LAST_ID".into())),
                "Ack/Msg" => msg_tag = Some(tag),
                t => match (t.strip_prefix("Ack/Pos/@"), t.strip_prefix("Ack/Axis/@")) {
                    (Some(c @ ("S" | "T")), _) => pos.push(f("EKI_SetInt", format!("ACT_POS.{c}"))),
                    (Some(c), _) if protocols::Cartesian::NAMES.contains(&c) => {
                        pos.push(f("EKI_SetReal", format!("ACT_POS.{c}")))
                    }
                    (_, Some(a)) if protocols::AXIS_NAMES.contains(&a) => {
                        axis.push(f("EKI_SetReal", format!("ACT_AX.{a}")))
                    }
                    _ => return Err(drift(tag)),
                },
            }
        }
        let (Some(last), Some(msg_tag), Some(status_tag)) = (last, msg_tag, status_tag) else {
            return Err(setting(
                "protocols",
                "ACK_TAGS lacks Ack/@Last, Ack/@Status or Ack/Msg",
            ));
        };
        Ok(Self {
            head,
            last,
            pos,
            axis,
            msg_tag,
            status_tag,
        })
    }
}

impl EkiServer {
    /// The tables of the protocols crate, checked against what the template knows.
    fn from_protocol() -> Result<Self, KrlError> {
        let cmd = CmdFields::from_protocol()?;
        let ack = AckFields::from_protocol()?;
        let ops: Vec<(&'static str, usize)> = Op::NAMES
            .iter()
            .enumerate()
            .map(|(i, n)| (*n, i + 1))
            .collect();
        let no = OpNos {
            ptp_axis: op_no("PTP_AXIS")?,
            ptp: op_no("PTP")?,
            lin: op_no("LIN")?,
            get_pose: op_no("GET_POSE")?,
            set_base: op_no("SET_BASE")?,
            set_tool: op_no("SET_TOOL")?,
            last: op_no("LAST")?,
            ping: op_no("PING")?,
        };
        let codes = Codes {
            ok: code::OK,
            malformed: code::MALFORMED,
            unknown_op: code::UNKNOWN_OP,
            out_of_range: code::OUT_OF_RANGE,
            unreachable: code::UNREACHABLE,
            stale_id: code::STALE_ID,
        };
        Ok(Self {
            cmd,
            ack,
            ops,
            no,
            codes,
        })
    }

    /// The `.src` template filled with these tables.
    fn src<'a>(&'a self, comments: &'a [String], tool: u32) -> EkiServerSrc<'a> {
        EkiServerSrc {
            name: EKI_PROGRAM,
            comments,
            ch: EKI_CHANNEL,
            cmd_flag: DEFAULT_CMD_FLAG,
            alive_flag: DEFAULT_ALIVE_FLAG,
            tool,
            ops: &self.ops,
            no: &self.no,
            code: &self.codes,
            has: &self.cmd.has,
            id_idx: self.cmd.id_idx,
            op_idx: self.cmd.op_idx,
            gets: &self.cmd.gets,
            head: &self.ack.head,
            last: &self.ack.last,
            pos: &self.ack.pos,
            axis: &self.ack.axis,
            msg_tag: self.ack.msg_tag,
            status_tag: self.ack.status_tag,
            done: Status::Done.as_str(),
            error: Status::Error.as_str(),
            max_base: MAX_BASE,
            max_tool: MAX_TOOL,
        }
    }
}

/// The EKI server's header comments.
fn eki_comments(version: &str, station: &str, port: u16) -> Vec<String> {
    vec![
        format!("reentry {version}: EKI command server for station {station}"),
        format!(
            "EKI channel {EKI_CHANNEL} (C:\\KRC\\ROBOTER\\Config\\User\\Common\\EthernetKRL\\{EKI_CHANNEL}.xml), TCP server on port {port}"
        ),
        format!(
            "$FLAG[{DEFAULT_CMD_FLAG}]: a whole Cmd arrived; $FLAG[{DEFAULT_ALIVE_FLAG}]: a client is connected"
        ),
        "one Cmd at a time: read, check, execute, answer one Ack with the same Id".into(),
        "LAST_ID: Id of the last completed state-changing command (0 at start)".into(),
    ]
}

/// The RSI program's header comments.
fn rsi_comments(version: &str, program: &str, g: RsiGeneration) -> Vec<String> {
    let ids = |k: ObjKind| k.object_id(g);
    vec![
        format!("reentry {version}: runs {program} with the live re-entry correction (RSI)"),
        format!(
            "context {} (RSI {}): {} (config {RSI_CONFIG_FILE}), {} (RKorr), {} (AK), {}, {}, {}",
            rsi_context::runtime_file(g),
            g.as_str(),
            ids(ObjKind::Ethernet),
            ids(ObjKind::PosCorr),
            ids(ObjKind::AxisCorr),
            ids(ObjKind::PosCorrMon),
            ids(ObjKind::AxisCorrMon),
            ids(ObjKind::Stop)
        ),
        format!(
            "{program} must hold the calibrated product frame (reentry krl without --correction): RSI adds the correction"
        ),
        "per-cycle step limits are applied by the adapter (cell [rsi] max_step_mm/max_step_deg)"
            .into(),
    ]
}

/// The formatting rules on every file, and ASCII in the XML and RSI files.
fn check_output(files: &[KrlFile]) -> Result<(), KrlError> {
    // The formatting rules; the KRL loader (names, types, calls: the RSI program calls
    // the drilling program, which lives in its own files) runs where the files are written.
    super::lint::check_files(files).map_err(|e| KrlError::Invalid {
        file: e.file.clone(),
        reason: e.to_string(),
    })?;
    for f in files {
        if (f.name.ends_with(".xml") || f.name.contains(".rsi")) && !f.contents.is_ascii() {
            return Err(KrlError::Invalid {
                file: f.name.clone(),
                reason: "not ASCII".into(),
            });
        }
    }
    Ok(())
}

/// Render the controller files for `cell` (the RSI address as in [`rsi_config`]).
pub fn render_controller_files(cell: &Cell, adapter_ip: Option<&str>) -> Result<Vec<KrlFile>> {
    let eki = eki_config(cell)?;
    let problems = eki.check();
    if let Some(p) = problems.first() {
        return Err(setting("EthernetKRL config", p.to_string()).into());
    }
    let rsi = rsi_config(cell, adapter_ip)?;
    let program = cell.krl.program.as_str();
    check_ident("krl.program", program)?;
    let tool = u32::from(cell.controller.tool);
    if tool == 0 || tool > u32::from(MAX_TOOL) {
        return Err(setting(
            "controller.tool",
            format!("{tool} is not in 1..={MAX_TOOL}"),
        )
        .into());
    }
    let version = env!("CARGO_PKG_VERSION");
    let station = printable(&cell.name);

    // The EKI server, from the protocol's own tables.
    let server = EkiServer::from_protocol()?;
    let port = eki
        .internal
        .port
        .unwrap_or(protocols::eki::config::DEFAULT_EKI_PORT);
    let eki_comments = eki_comments(version, &station, port);
    let g = cell.controller.rsi;
    let context = RsiContext::for_cell(cell, &rsi, RSI_CONFIG_FILE)?;
    let rsi_comments = rsi_comments(version, program, g);
    let on_args = match (g.uses_rsix(), cell.controller.rsi_cycle_ms) {
        (false, _) => "#ABSOLUTE",
        (true, 12) => "#ABSOLUTE, #IPO",
        (true, _) => "#ABSOLUTE, #IPO_FAST",
    };
    let create = rsi_context::create_argument(g);
    let mut files = vec![
        KrlFile {
            name: format!("{EKI_CHANNEL}.xml"),
            contents: crlf_xml(&eki.to_xml()),
        },
        render(
            &format!("{EKI_PROGRAM}.src"),
            &server.src(&eki_comments, tool),
        )?,
        render(
            &format!("{EKI_PROGRAM}.dat"),
            &EkiServerDat {
                name: EKI_PROGRAM,
                comments: &eki_comments[..1],
                n_fields: server.cmd.gets.len(),
            },
        )?,
        KrlFile {
            name: RSI_CONFIG_FILE.into(),
            contents: crlf_xml(&rsi.to_xml()),
        },
        render(
            &format!("{RSI_PROGRAM}.src"),
            &RsiSrc {
                name: RSI_PROGRAM,
                comments: &rsi_comments,
                generation: g.as_str(),
                create: &create,
                on_args,
                program,
                tool,
                timeout: cell.controller.rsi_timeout,
            },
        )?,
        render(
            &format!("{RSI_PROGRAM}.dat"),
            &DataDat {
                name: RSI_PROGRAM,
                comments: &rsi_comments[..1],
                home: None,
                frames: &[],
            },
        )?,
    ];
    files.extend(context_files(&context));
    check_output(&files)?;
    Ok(files)
}

/// The context's files for its generation (CRLF, as every controller file).
fn context_files(c: &RsiContext) -> Vec<KrlFile> {
    let g = c.generation;
    let file = |ext: &str, text: String| KrlFile {
        name: format!("{RSI_CONTEXT}.{ext}"),
        contents: crlf_xml(&text),
    };
    if g.uses_rsix() {
        vec![file("rsix", c.to_runtime_xml())]
    } else {
        vec![
            file("rsi", c.to_rsi_model()),
            file("rsi.xml", c.to_runtime_xml()),
            file("rsi.diagram", c.to_rsi_diagram()),
        ]
    }
}

/// XML with CRLF line endings (the controller is a Windows system).
fn crlf_xml(s: &str) -> String {
    let mut out = String::with_capacity(s.len() + s.len() / 20);
    for line in s.trim_end_matches('\n').split('\n') {
        out.push_str(line.trim_end_matches('\r'));
        out.push_str("\r\n");
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn unknown_tags_are_drift() {
        assert!(cmd_target("Cmd/@Speed", EkiType::Real).is_err());
        assert!(cmd_target("Cmd/Pos/@Q", EkiType::Real).is_err());
        assert_eq!(
            cmd_target("Cmd/Axis/@A3", EkiType::Real).ok(),
            Some(("TGT_AXIS.A3".to_string(), "EKI_GetReal"))
        );
    }

    #[test]
    fn rsi_address_must_be_specific() {
        let cell = Cell::default();
        assert!(rsi_config(&cell, None).is_err());
        let c = rsi_config(&cell, Some("192.168.1.20"));
        assert!(c.is_ok_and(|c| c.ip_number == "192.168.1.20" && c.port == 49152));
        assert!(rsi_config(&cell, Some("not-an-ip")).is_err());
    }
}
