//! The EthernetKRL config file (`<ETHERNETKRL><CONFIGURATION><EXTERNAL>…<INTERNAL>…
//! </CONFIGURATION><RECEIVE><XML>…</XML></RECEIVE><SEND><XML>…</XML></SEND></ETHERNETKRL>`):
//! an owned model with [`EkiConfig::from_xml`] / [`EkiConfig::to_xml`], the generator
//! [`EkiConfig::reentry`] for the config that declares every tag of our `<Cmd>`/`<Ack>`
//! protocol, and [`EkiConfig::check`], which lists the tags our encoders can emit that a
//! given config does not declare (with the wrong type for RECEIVE).
//!
//! RECEIVE and SEND are seen from the controller: it RECEIVEs `Cmd` and SENDs `Ack`.
//! Only `<XML>` sections are modelled (not `<RAW>`). Unknown children of `EXTERNAL` and
//! `INTERNAL` are kept and written back; comments are not.

use crate::error::ConfigError;
use crate::xml::{Node, parse_tree, push_escaped, push_start, push_text_element};

/// `EXTERNAL/TYPE`: the role of the external system (us).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Role {
    /// `Client`: we connect, the controller is the server.
    Client,
    /// `Server`: the controller connects to us.
    Server,
}

/// `INTERNAL/ENVIRONMENT`: where the EKI channel lives.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Environment {
    /// `Program`: bound to the robot program (closed on reset).
    Program,
    /// `Submit`: bound to the submit interpreter.
    Submit,
    /// `System`: opened by the system.
    System,
}

/// `INTERNAL/PROTOCOL`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Protocol {
    /// TCP.
    Tcp,
    /// UDP.
    Udp,
}

/// EKI element data type (`Type=` in RECEIVE).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EkiType {
    /// `BOOL`.
    Bool,
    /// `INT`.
    Int,
    /// `REAL`.
    Real,
    /// `STRING`.
    String,
}

impl EkiType {
    /// The spelling in the file.
    pub fn as_str(self) -> &'static str {
        match self {
            EkiType::Bool => "BOOL",
            EkiType::Int => "INT",
            EkiType::Real => "REAL",
            EkiType::String => "STRING",
        }
    }

    fn parse(s: &str) -> Option<EkiType> {
        [EkiType::Bool, EkiType::Int, EkiType::Real, EkiType::String]
            .into_iter()
            .find(|t| t.as_str().eq_ignore_ascii_case(s.trim()))
    }
}

/// An element we do not model, kept as read: name, attributes, text.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct OtherElement {
    /// Element name.
    pub name: String,
    /// Attributes in order.
    pub attrs: Vec<(String, String)>,
    /// Trimmed text.
    pub text: String,
}

/// `CONFIGURATION/EXTERNAL`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct External {
    /// `IP` of the external system (only when the controller is the client).
    pub ip: Option<String>,
    /// `PORT` of the external system.
    pub port: Option<u16>,
    /// `TYPE`.
    pub role: Option<Role>,
    /// Other children.
    pub other: Vec<OtherElement>,
}

/// `CONFIGURATION/INTERNAL`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct Internal {
    /// `ENVIRONMENT`.
    pub environment: Option<Environment>,
    /// `BUFFERING Limit`: messages buffered per element.
    pub buffering: Option<u32>,
    /// `BUFFERING Mode` (`FIFO`/`LIFO`).
    pub buffering_mode: Option<String>,
    /// `BUFFSIZE Limit`: bytes per message.
    pub buffsize: Option<u32>,
    /// `ALIVE Set_Flag`: flag set while the connection is up.
    pub alive_flag: Option<u32>,
    /// `ALIVE Ping`: ping interval in seconds.
    pub alive_ping: Option<u32>,
    /// `IP` of the controller's EKI interface.
    pub ip: Option<String>,
    /// `PORT` the controller listens on.
    pub port: Option<u16>,
    /// `PROTOCOL`.
    pub protocol: Option<Protocol>,
    /// `MESSAGES Logging`.
    pub messages_logging: Option<String>,
    /// `MESSAGES Display`.
    pub messages_display: Option<String>,
    /// Other children.
    pub other: Vec<OtherElement>,
}

/// One `<ELEMENT Tag=".." Type=".." Set_Flag=".."/>` of RECEIVE or SEND.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EkiElement {
    /// Tag path: `Cmd/Pos/@X` (attribute), `Ack/Msg` (text), `Cmd` (the message itself).
    pub tag: String,
    /// `Type` (RECEIVE only).
    pub ty: Option<EkiType>,
    /// `Set_Flag`: flag set when the element arrives (RECEIVE).
    pub set_flag: Option<u32>,
    /// `Set_Out`: output set when the element arrives (RECEIVE).
    pub set_out: Option<u32>,
}

impl EkiElement {
    /// An element with a type.
    pub fn typed(tag: &str, ty: EkiType) -> Self {
        EkiElement {
            tag: tag.to_owned(),
            ty: Some(ty),
            set_flag: None,
            set_out: None,
        }
    }

    /// An untyped element (SEND).
    pub fn untyped(tag: &str) -> Self {
        EkiElement {
            tag: tag.to_owned(),
            ty: None,
            set_flag: None,
            set_out: None,
        }
    }
}

/// The whole EthernetKRL config file.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct EkiConfig {
    /// `CONFIGURATION/EXTERNAL`.
    pub external: External,
    /// `CONFIGURATION/INTERNAL`.
    pub internal: Internal,
    /// `RECEIVE/XML` elements (what the controller reads).
    pub receive: Vec<EkiElement>,
    /// `SEND/XML` elements (what the controller writes).
    pub send: Vec<EkiElement>,
}

/// The default EKI port.
pub const DEFAULT_EKI_PORT: u16 = 54600;

/// The flag our generated config sets when a whole `<Cmd>` has arrived.
pub const DEFAULT_CMD_FLAG: u32 = 1;

/// The flag our generated config keeps set while the connection is alive.
pub const DEFAULT_ALIVE_FLAG: u32 = 2;

/// Every tag a `<Cmd>` can carry, with its type (RECEIVE side of the controller).
pub const CMD_TAGS: [(&str, EkiType); 19] = [
    ("Cmd/@Id", EkiType::Int),
    ("Cmd/@Op", EkiType::String),
    ("Cmd/@Vel", EkiType::Real),
    ("Cmd/@Base", EkiType::Int),
    ("Cmd/@Tool", EkiType::Int),
    ("Cmd/Axis/@A1", EkiType::Real),
    ("Cmd/Axis/@A2", EkiType::Real),
    ("Cmd/Axis/@A3", EkiType::Real),
    ("Cmd/Axis/@A4", EkiType::Real),
    ("Cmd/Axis/@A5", EkiType::Real),
    ("Cmd/Axis/@A6", EkiType::Real),
    ("Cmd/Pos/@X", EkiType::Real),
    ("Cmd/Pos/@Y", EkiType::Real),
    ("Cmd/Pos/@Z", EkiType::Real),
    ("Cmd/Pos/@A", EkiType::Real),
    ("Cmd/Pos/@B", EkiType::Real),
    ("Cmd/Pos/@C", EkiType::Real),
    ("Cmd/Pos/@S", EkiType::Int),
    ("Cmd/Pos/@T", EkiType::Int),
];

/// Every tag an `<Ack>` can carry (SEND side of the controller).
pub const ACK_TAGS: [&str; 19] = [
    "Ack/@Id",
    "Ack/@Status",
    "Ack/@Code",
    "Ack/@Last",
    "Ack/Pos/@X",
    "Ack/Pos/@Y",
    "Ack/Pos/@Z",
    "Ack/Pos/@A",
    "Ack/Pos/@B",
    "Ack/Pos/@C",
    "Ack/Pos/@S",
    "Ack/Pos/@T",
    "Ack/Axis/@A1",
    "Ack/Axis/@A2",
    "Ack/Axis/@A3",
    "Ack/Axis/@A4",
    "Ack/Axis/@A5",
    "Ack/Axis/@A6",
    "Ack/Msg",
];

/// A tag our protocol uses that a config does not declare properly.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Undeclared {
    /// A `<Cmd>` tag missing from RECEIVE.
    Receive(&'static str),
    /// A `<Cmd>` tag declared in RECEIVE with another type.
    WrongType {
        /// The tag.
        tag: &'static str,
        /// The type it needs.
        expected: EkiType,
        /// The type declared (`None`: untyped).
        found: Option<EkiType>,
    },
    /// An `<Ack>` tag missing from SEND.
    Send(&'static str),
    /// RECEIVE has no `Cmd` element with `Set_Flag`, so the KRL program cannot wait for
    /// whole messages.
    NoCmdFlag,
}

impl std::fmt::Display for Undeclared {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Undeclared::Receive(t) => write!(f, "RECEIVE lacks {t}"),
            Undeclared::WrongType {
                tag,
                expected,
                found,
            } => write!(
                f,
                "RECEIVE declares {tag} as {}, expected {}",
                found.map_or("untyped", EkiType::as_str),
                expected.as_str()
            ),
            Undeclared::Send(t) => write!(f, "SEND lacks {t}"),
            Undeclared::NoCmdFlag => write!(f, "RECEIVE has no Cmd element with Set_Flag"),
        }
    }
}

impl EkiConfig {
    /// The config the adapter generates: the controller is the TCP server on `ip:port`
    /// (`EXTERNAL TYPE Client`), `ENVIRONMENT Program`, `BUFFERING Limit=16`, `BUFFSIZE
    /// Limit=16384`, `ALIVE Set_Flag=`[`DEFAULT_ALIVE_FLAG`]; RECEIVE declares
    /// [`CMD_TAGS`] and `Cmd Set_Flag=`[`DEFAULT_CMD_FLAG`]; SEND declares [`ACK_TAGS`].
    pub fn reentry(ip: &str, port: u16) -> EkiConfig {
        let mut receive: Vec<EkiElement> = CMD_TAGS
            .iter()
            .map(|(t, ty)| EkiElement::typed(t, *ty))
            .collect();
        receive.push(EkiElement {
            tag: "Cmd".into(),
            ty: None,
            set_flag: Some(DEFAULT_CMD_FLAG),
            set_out: None,
        });
        EkiConfig {
            external: External {
                role: Some(Role::Client),
                ..External::default()
            },
            internal: Internal {
                environment: Some(Environment::Program),
                buffering: Some(16),
                buffsize: Some(crate::eki::deframe::DEFAULT_BUFFSIZE as u32),
                alive_flag: Some(DEFAULT_ALIVE_FLAG),
                ip: Some(ip.to_owned()),
                port: Some(port),
                protocol: Some(Protocol::Tcp),
                ..Internal::default()
            },
            receive,
            send: ACK_TAGS.iter().map(|t| EkiElement::untyped(t)).collect(),
        }
    }

    /// Every problem that would stop our protocol working with this config: `<Cmd>` tags
    /// not declared in RECEIVE (or with another type), `<Ack>` tags not declared in SEND,
    /// no `Cmd` flag. Empty means the config fits.
    pub fn check(&self) -> Vec<Undeclared> {
        let mut out = Vec::new();
        for (tag, ty) in CMD_TAGS {
            match self.receive.iter().find(|e| e.tag == tag) {
                None => out.push(Undeclared::Receive(tag)),
                Some(e) if e.ty != Some(ty) => out.push(Undeclared::WrongType {
                    tag,
                    expected: ty,
                    found: e.ty,
                }),
                Some(_) => {}
            }
        }
        if !self
            .receive
            .iter()
            .any(|e| e.tag == "Cmd" && e.set_flag.is_some())
        {
            out.push(Undeclared::NoCmdFlag);
        }
        for tag in ACK_TAGS {
            if !self.send.iter().any(|e| e.tag == tag) {
                out.push(Undeclared::Send(tag));
            }
        }
        out
    }

    /// Tags of `tags` (e.g. from [`crate::eki::message::emitted_tags`]) that RECEIVE
    /// (`receive = true`) or SEND does not declare.
    pub fn undeclared<'t>(&self, tags: &'t [String], receive: bool) -> Vec<&'t str> {
        let list = if receive { &self.receive } else { &self.send };
        tags.iter()
            .filter(|t| !list.iter().any(|e| &e.tag == *t))
            .map(String::as_str)
            .collect()
    }

    /// Reads a config file's text.
    pub fn from_xml(src: &str) -> Result<EkiConfig, ConfigError> {
        let root = parse_tree(src).map_err(ConfigError::NotXml)?;
        if root.name != "ETHERNETKRL" {
            return Err(ConfigError::WrongRoot {
                expected: "ETHERNETKRL",
                found: root.name,
            });
        }
        let conf = root
            .child("CONFIGURATION")
            .ok_or(ConfigError::Missing("CONFIGURATION"))?;
        let mut cfg = EkiConfig::default();
        if let Some(ext) = conf.child("EXTERNAL") {
            for c in &ext.children {
                let t = c.trimmed_text();
                match c.name.as_str() {
                    "IP" => cfg.external.ip = Some(t.to_owned()),
                    "PORT" => cfg.external.port = Some(parse_num(t, "EXTERNAL/PORT")?),
                    "TYPE" => {
                        cfg.external.role = Some(match t {
                            "Client" => Role::Client,
                            "Server" => Role::Server,
                            _ => return Err(ConfigError::invalid("EXTERNAL/TYPE", t)),
                        })
                    }
                    _ => cfg.external.other.push(other(c)),
                }
            }
        }
        if let Some(int) = conf.child("INTERNAL") {
            let i = &mut cfg.internal;
            for c in &int.children {
                let t = c.trimmed_text();
                match c.name.as_str() {
                    "ENVIRONMENT" => {
                        i.environment = Some(match t {
                            "Program" => Environment::Program,
                            "Submit" => Environment::Submit,
                            "System" => Environment::System,
                            _ => return Err(ConfigError::invalid("INTERNAL/ENVIRONMENT", t)),
                        })
                    }
                    "BUFFERING" => {
                        i.buffering = opt_num(c, "Limit", "BUFFERING Limit")?;
                        i.buffering_mode = c.attr("Mode").map(str::to_owned);
                    }
                    "BUFFSIZE" => i.buffsize = opt_num(c, "Limit", "BUFFSIZE Limit")?,
                    "ALIVE" => {
                        i.alive_flag = opt_num(c, "Set_Flag", "ALIVE Set_Flag")?;
                        i.alive_ping = opt_num(c, "Ping", "ALIVE Ping")?;
                    }
                    "IP" => i.ip = Some(t.to_owned()),
                    "PORT" => i.port = Some(parse_num(t, "INTERNAL/PORT")?),
                    "PROTOCOL" => {
                        i.protocol = Some(match t {
                            "TCP" => Protocol::Tcp,
                            "UDP" => Protocol::Udp,
                            _ => return Err(ConfigError::invalid("INTERNAL/PROTOCOL", t)),
                        })
                    }
                    "MESSAGES" => {
                        i.messages_logging = c.attr("Logging").map(str::to_owned);
                        i.messages_display = c.attr("Display").map(str::to_owned);
                    }
                    _ => i.other.push(other(c)),
                }
            }
        }
        cfg.receive = section(&root, "RECEIVE")?;
        cfg.send = section(&root, "SEND")?;
        Ok(cfg)
    }

    /// Writes the config file's text.
    pub fn to_xml(&self) -> String {
        let mut s = String::with_capacity(4096);
        s.push_str("<ETHERNETKRL>\n  <CONFIGURATION>\n    <EXTERNAL>\n");
        write_external(&mut s, &self.external);
        s.push_str("    </EXTERNAL>\n    <INTERNAL>\n");
        write_internal(&mut s, &self.internal);
        s.push_str("    </INTERNAL>\n  </CONFIGURATION>\n");
        for (name, list) in [("RECEIVE", &self.receive), ("SEND", &self.send)] {
            write_section(&mut s, name, list);
        }
        s.push_str("</ETHERNETKRL>\n");
        s
    }
}

/// Writes one text element on a line of its own, indented inside its section.
fn push_line(s: &mut String, name: &str, v: &str) {
    s.push_str("      ");
    push_text_element(s, name, v);
    s.push('\n');
}

/// Writes an empty element with the attributes that are present, on a line of its own;
/// nothing when none is.
fn push_empty(s: &mut String, name: &str, attrs: &[(&str, Option<String>)]) {
    let present: Vec<(&str, &str)> = attrs
        .iter()
        .filter_map(|(k, v)| v.as_deref().map(|v| (*k, v)))
        .collect();
    if !present.is_empty() {
        s.push_str("      ");
        push_start(s, name, &present, true);
        s.push('\n');
    }
}

/// Writes the `<EXTERNAL>` section's elements.
fn write_external(s: &mut String, e: &External) {
    if let Some(ip) = &e.ip {
        push_line(s, "IP", ip);
    }
    if let Some(p) = e.port {
        push_line(s, "PORT", &p.to_string());
    }
    if let Some(r) = e.role {
        push_line(
            s,
            "TYPE",
            match r {
                Role::Client => "Client",
                Role::Server => "Server",
            },
        );
    }
    write_others(s, &e.other);
}

/// Writes the `<INTERNAL>` section's elements.
fn write_internal(s: &mut String, i: &Internal) {
    if let Some(env) = i.environment {
        push_line(
            s,
            "ENVIRONMENT",
            match env {
                Environment::Program => "Program",
                Environment::Submit => "Submit",
                Environment::System => "System",
            },
        );
    }
    push_empty(
        s,
        "BUFFERING",
        &[
            ("Mode", i.buffering_mode.clone()),
            ("Limit", i.buffering.map(|v| v.to_string())),
        ],
    );
    push_empty(
        s,
        "BUFFSIZE",
        &[("Limit", i.buffsize.map(|v| v.to_string()))],
    );
    push_empty(
        s,
        "ALIVE",
        &[
            ("Set_Flag", i.alive_flag.map(|v| v.to_string())),
            ("Ping", i.alive_ping.map(|v| v.to_string())),
        ],
    );
    if let Some(ip) = &i.ip {
        push_line(s, "IP", ip);
    }
    if let Some(p) = i.port {
        push_line(s, "PORT", &p.to_string());
    }
    if let Some(p) = i.protocol {
        push_line(
            s,
            "PROTOCOL",
            match p {
                Protocol::Tcp => "TCP",
                Protocol::Udp => "UDP",
            },
        );
    }
    push_empty(
        s,
        "MESSAGES",
        &[
            ("Logging", i.messages_logging.clone()),
            ("Display", i.messages_display.clone()),
        ],
    );
    write_others(s, &i.other);
}

/// Writes a `<RECEIVE>` or `<SEND>` section: its `<XML>` list of elements.
fn write_section(s: &mut String, name: &str, list: &[EkiElement]) {
    s.push_str("  <");
    s.push_str(name);
    s.push_str(">\n    <XML>\n");
    for el in list {
        let ty = el.ty.map(|t| t.as_str().to_owned());
        let flag = el.set_flag.map(|v| v.to_string());
        let out = el.set_out.map(|v| v.to_string());
        let mut attrs = vec![("Tag", el.tag.as_str())];
        for (k, v) in [("Type", &ty), ("Set_Flag", &flag), ("Set_Out", &out)] {
            if let Some(v) = v {
                attrs.push((k, v.as_str()));
            }
        }
        s.push_str("      ");
        push_start(s, "ELEMENT", &attrs, true);
        s.push('\n');
    }
    s.push_str("    </XML>\n  </");
    s.push_str(name);
    s.push_str(">\n");
}

fn parse_num<T: std::str::FromStr>(s: &str, what: &'static str) -> Result<T, ConfigError> {
    s.trim().parse().map_err(|_| ConfigError::invalid(what, s))
}

fn opt_num<T: std::str::FromStr>(
    n: &Node,
    attr: &str,
    what: &'static str,
) -> Result<Option<T>, ConfigError> {
    n.attr(attr).map(|v| parse_num(v, what)).transpose()
}

fn other(n: &Node) -> OtherElement {
    OtherElement {
        name: n.name.clone(),
        attrs: n.attrs.clone(),
        text: n.trimmed_text().to_owned(),
    }
}

fn write_others(s: &mut String, list: &[OtherElement]) {
    for o in list {
        let attrs: Vec<(&str, &str)> = o
            .attrs
            .iter()
            .map(|(k, v)| (k.as_str(), v.as_str()))
            .collect();
        s.push_str("      ");
        if o.text.is_empty() {
            push_start(s, &o.name, &attrs, true);
        } else {
            push_start(s, &o.name, &attrs, false);
            push_escaped(s, &o.text);
            s.push_str("</");
            s.push_str(&o.name);
            s.push('>');
        }
        s.push('\n');
    }
}

fn section(root: &Node, name: &'static str) -> Result<Vec<EkiElement>, ConfigError> {
    let Some(sec) = root.child(name) else {
        return Ok(Vec::new());
    };
    if sec.child("RAW").is_some() {
        return Err(ConfigError::invalid(name, "RAW (only XML is supported)"));
    }
    let Some(xml) = sec.child("XML") else {
        return Ok(Vec::new());
    };
    let mut out = Vec::new();
    for e in xml.children.iter().filter(|c| c.name == "ELEMENT") {
        let tag = e.attr("Tag").ok_or(ConfigError::Missing("ELEMENT Tag"))?;
        let ty = match e.attr("Type") {
            None => None,
            Some(t) => {
                Some(EkiType::parse(t).ok_or_else(|| ConfigError::invalid("ELEMENT Type", t))?)
            }
        };
        out.push(EkiElement {
            tag: tag.to_owned(),
            ty,
            set_flag: opt_num(e, "Set_Flag", "ELEMENT Set_Flag")?,
            set_out: opt_num(e, "Set_Out", "ELEMENT Set_Out")?,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SDK: &str = include_str!("../../testdata/eki_config.kuka_sdk.xml");

    #[test]
    fn reads_and_round_trips_the_kuka_sdk_sample() {
        let c = EkiConfig::from_xml(SDK).unwrap();
        assert_eq!(c.external.role, Some(Role::Client));
        assert_eq!(c.internal.environment, Some(Environment::Submit));
        assert_eq!(c.internal.buffering, Some(512));
        assert_eq!(c.internal.alive_flag, Some(105));
        assert_eq!(c.internal.alive_ping, Some(120));
        assert_eq!(c.internal.ip.as_deref(), Some("172.31.1.147"));
        assert_eq!(c.internal.port, Some(54600));
        assert_eq!(c.internal.protocol, Some(Protocol::Tcp));
        assert_eq!(c.internal.messages_logging.as_deref(), Some("warning"));
        assert_eq!(c.receive.len(), 4);
        assert_eq!(
            c.receive[0],
            EkiElement::typed("External/@REQTYPE", EkiType::Int)
        );
        assert_eq!(c.receive[3].set_flag, Some(110));
        assert_eq!(c.send.len(), 16);
        assert_eq!(c.send[1], EkiElement::untyped("Robot/Response"));
        assert_eq!(EkiConfig::from_xml(&c.to_xml()).unwrap(), c);
        // The SDK config is not ours: the check lists everything.
        let problems = c.check();
        assert!(problems.contains(&Undeclared::Receive("Cmd/@Id")));
        assert!(problems.contains(&Undeclared::Send("Ack/Msg")));
        assert!(problems.contains(&Undeclared::NoCmdFlag));
        assert_eq!(problems.len(), CMD_TAGS.len() + ACK_TAGS.len() + 1);
    }

    #[test]
    fn generated_config_round_trips_and_passes_the_check() {
        let c = EkiConfig::reentry("192.168.0.2", DEFAULT_EKI_PORT);
        assert_eq!(c.check(), vec![]);
        let text = c.to_xml();
        assert!(text.contains("<BUFFSIZE Limit=\"16384\" />"), "{text}");
        assert!(text.contains("<ELEMENT Tag=\"Cmd/Pos/@S\" Type=\"INT\" />"));
        assert!(text.contains("<ELEMENT Tag=\"Cmd\" Set_Flag=\"1\" />"));
        let back = EkiConfig::from_xml(&text).unwrap();
        assert_eq!(back, c);

        let mut missing = c.clone();
        missing.send.retain(|e| e.tag != "Ack/@Last");
        missing.receive[2].ty = Some(EkiType::Int);
        assert_eq!(
            missing.check(),
            vec![
                Undeclared::WrongType {
                    tag: "Cmd/@Vel",
                    expected: EkiType::Real,
                    found: Some(EkiType::Int)
                },
                Undeclared::Send("Ack/@Last")
            ]
        );
    }

    #[test]
    fn refuses_bad_files() {
        assert!(matches!(
            EkiConfig::from_xml("<ROOT/>"),
            Err(ConfigError::WrongRoot { .. })
        ));
        assert_eq!(
            EkiConfig::from_xml("<ETHERNETKRL/>"),
            Err(ConfigError::Missing("CONFIGURATION"))
        );
        assert!(matches!(
            EkiConfig::from_xml(&SDK.replace("<PORT>54600", "<PORT>x")),
            Err(ConfigError::Invalid {
                what: "INTERNAL/PORT",
                ..
            })
        ));
        assert!(matches!(
            EkiConfig::from_xml(&SDK.replace("Type=\"INT\"", "Type=\"LONG\"")),
            Err(ConfigError::Invalid {
                what: "ELEMENT Type",
                ..
            })
        ));
        assert!(matches!(
            EkiConfig::from_xml("<ETHERNETKRL>"),
            Err(ConfigError::NotXml(_))
        ));
    }
}
