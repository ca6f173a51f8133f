//! EthernetKRL on the controller side, sans-IO: one channel configured by its EKI config
//! XML ([`protocols::eki::config::EkiConfig`]), implementing the KRL functions `EKI_Init`,
//! `EKI_Open`, `EKI_Close`, `EKI_Clear`, `EKI_CheckBuffer`, `EKI_ClearBuffer`,
//! `EKI_Get{Real,Int,Bool,String,Frame}`, `EKI_Set{Real,Int,Bool,String,Frame}` and
//! `EKI_Send`, so that a host can run the generated EKI server program. The host moves
//! bytes: it hands received messages to [`EkiChannel::receive`], sends what
//! [`EkiChannel::take_sent`] returns, reports the connection with
//! [`EkiChannel::connect`], and applies [`EkiChannel::take_flags`] to `$FLAG`.
//!
//! Semantics modelled: every RECEIVE element with a `Type` has its own FIFO buffer of
//! values (`BUFFERING Limit`, default 16; a message that would overflow one is refused);
//! a `Get` takes the oldest value (`Buff` = values left; nothing to read → `Msg_No` = 1,
//! the variable unchanged); `Set_Flag` elements set their flag when a message carries
//! them; the `ALIVE Set_Flag` flag follows the connection while the channel is open;
//! `EKI_ClearBuffer(ch, tag)` empties the buffers of `tag` and everything below it;
//! `EKI_Send(ch, root)` writes the values set under `root` as one XML element (attributes
//! and children in the SEND order of the config) and forgets them. Not modelled: several
//! channels per function call, UDP, binary/stream mode, `Set_Out`, the ALIVE ping.

use crate::host::HostError;
use crate::value::Value;
use protocols::eki::config::{EkiConfig, EkiType};
use std::collections::{HashMap, VecDeque};

/// Why a received message was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EkiError {
    /// Not well-formed XML (for this model's reader).
    #[error("received message is not XML: {0}")]
    Xml(String),
    /// An element's buffer is full (`BUFFERING Limit`).
    #[error("buffer of {0} is full")]
    Overflow(String),
    /// The channel is not open.
    #[error("channel is not open")]
    Closed,
}

/// One EthernetKRL channel.
#[derive(Debug, Clone)]
pub struct EkiChannel {
    name: String,
    config: EkiConfig,
    initialised: bool,
    open: bool,
    connected: bool,
    buffers: HashMap<String, VecDeque<String>>,
    limit: usize,
    send: Vec<(String, String)>,
    outbox: VecDeque<Vec<u8>>,
    flags: Vec<(usize, bool)>,
    counter: i32,
}

#[derive(Debug, Default)]
struct Node {
    name: String,
    attrs: Vec<(String, String)>,
    text: String,
    children: Vec<Node>,
}

impl Node {
    /// Value at a tag path below this (root) node: `Root/Child/@Attr`, `Root/Child` (text),
    /// `Root` (present: empty string).
    fn value(&self, path: &str) -> Option<String> {
        let mut parts = path.split('/');
        if parts.next()? != self.name {
            return None;
        }
        let mut node = self;
        for p in parts {
            if let Some(a) = p.strip_prefix('@') {
                return node
                    .attrs
                    .iter()
                    .find(|(k, _)| k == a)
                    .map(|(_, v)| v.clone());
            }
            node = node.children.iter().find(|c| c.name == p)?;
        }
        Some(node.text.trim().to_string())
    }
}

fn unescape(s: &str) -> Result<String, String> {
    let mut out = String::with_capacity(s.len());
    let mut rest = s;
    while let Some(i) = rest.find('&') {
        out.push_str(&rest[..i]);
        let end = rest[i..].find(';').ok_or("unterminated reference")? + i;
        let r = &rest[i + 1..end];
        let c = match r {
            "amp" => '&',
            "lt" => '<',
            "gt" => '>',
            "quot" => '"',
            "apos" => '\'',
            _ => {
                let n = if let Some(h) = r.strip_prefix("#x") {
                    u32::from_str_radix(h, 16).ok()
                } else {
                    r.strip_prefix('#').and_then(|d| d.parse().ok())
                };
                n.and_then(char::from_u32)
                    .ok_or_else(|| format!("unknown reference &{r};"))?
            }
        };
        out.push(c);
        rest = &rest[end + 1..];
    }
    out.push_str(rest);
    Ok(out)
}

fn escape(s: &str, out: &mut String) {
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            c => out.push(c),
        }
    }
}

/// A small reader for one XML element (the messages of an EKI channel): elements,
/// attributes, text, the five entities and character references; skips `<?...?>` and
/// comments.
fn parse_xml(s: &str) -> Result<Node, String> {
    let b = s.as_bytes();
    let mut i = 0;
    let mut stack: Vec<Node> = vec![];
    let mut root = None;
    while i < b.len() {
        if b[i] != b'<' {
            let j = s[i..].find('<').map_or(b.len(), |k| i + k);
            let text = unescape(&s[i..j])?;
            match stack.last_mut() {
                Some(n) => n.text.push_str(&text),
                None if text.trim().is_empty() => {}
                None => return Err("text outside the root element".into()),
            }
            i = j;
            continue;
        }
        if s[i..].starts_with("<?") {
            i += s[i..].find("?>").ok_or("unterminated <?")? + 2;
            continue;
        }
        if s[i..].starts_with("<!--") {
            i += s[i..].find("-->").ok_or("unterminated comment")? + 3;
            continue;
        }
        if s[i..].starts_with("</") {
            let j = name_end(b, i + 2);
            let name = &s[i + 2..j];
            let k = skip_ws(b, j);
            if b.get(k) != Some(&b'>') {
                return Err(format!("bad end tag </{name}"));
            }
            let node = stack.pop().ok_or("unmatched end tag")?;
            if node.name != name {
                return Err(format!("</{name}> closes <{}>", node.name));
            }
            match stack.last_mut() {
                Some(p) => p.children.push(node),
                None => root = Some(node),
            }
            i = k + 1;
            continue;
        }
        if root.is_some() {
            return Err("content after the root element".into());
        }
        let j = name_end(b, i + 1);
        let mut node = Node {
            name: s[i + 1..j].to_string(),
            ..Node::default()
        };
        if node.name.is_empty() {
            return Err("empty element name".into());
        }
        i = j;
        loop {
            i = skip_ws(b, i);
            match b.get(i) {
                Some(b'>') => {
                    stack.push(node);
                    i += 1;
                    break;
                }
                Some(b'/') if b.get(i + 1) == Some(&b'>') => {
                    match stack.last_mut() {
                        Some(p) => p.children.push(node),
                        None => root = Some(node),
                    }
                    i += 2;
                    break;
                }
                Some(_) => i = attribute(s, i, &mut node)?,
                None => return Err("document ends inside a tag".into()),
            }
        }
    }
    if !stack.is_empty() {
        return Err("document ends inside an element".into());
    }
    root.ok_or_else(|| "no root element".into())
}

/// The end of the XML name starting at `b[i]`.
fn name_end(b: &[u8], i: usize) -> usize {
    let mut j = i;
    while j < b.len() && !matches!(b[j], b' ' | b'\t' | b'\r' | b'\n' | b'/' | b'>' | b'=') {
        j += 1;
    }
    j
}

/// The first position from `i` on that is not XML white space.
fn skip_ws(b: &[u8], mut i: usize) -> usize {
    while i < b.len() && matches!(b[i], b' ' | b'\t' | b'\r' | b'\n') {
        i += 1;
    }
    i
}

/// Read the attribute `key="value"` starting at `s[i]` into `node`; the position after it.
fn attribute(s: &str, i: usize, node: &mut Node) -> Result<usize, String> {
    let b = s.as_bytes();
    let k = name_end(b, i);
    let key = s[i..k].to_string();
    let e = skip_ws(b, k);
    if b.get(e) != Some(&b'=') || key.is_empty() {
        return Err(format!("attribute `{key}` without a value"));
    }
    let q = skip_ws(b, e + 1);
    let quote = match b.get(q) {
        Some(c @ (b'"' | b'\'')) => *c as char,
        _ => return Err(format!("attribute `{key}` not quoted")),
    };
    let close = s[q + 1..].find(quote).ok_or("unterminated attribute")? + q + 1;
    node.attrs.push((key, unescape(&s[q + 1..close])?));
    Ok(close + 1)
}

fn status(buff: i32, read: i32, msg_no: i32, connected: bool, counter: i32) -> Value {
    Value::Struct(
        vec![
            Value::Int(buff),
            Value::Int(read),
            Value::Int(msg_no),
            Value::Bool(connected),
            Value::Int(counter),
        ]
        .into_boxed_slice(),
    )
}

/// The tag argument (the second) of an EKI function.
fn tag_arg(args: &[Value]) -> Result<String, HostError> {
    args.get(1)
        .map_or(Err(HostError::new("tag missing")), |v| text_arg(v, "tag"))
}

fn text_arg(v: &Value, what: &str) -> Result<String, HostError> {
    v.text()
        .ok_or_else(|| HostError::new(format!("{what} is not a string")))
}

impl EkiChannel {
    /// A channel named `name` (the config file name without `.xml`, as `EKI_Init` names it).
    pub fn new(name: &str, config: EkiConfig) -> Self {
        let limit = config.internal.buffering.map_or(16, |b| b as usize);
        Self {
            name: name.to_string(),
            config,
            initialised: false,
            open: false,
            connected: false,
            buffers: HashMap::new(),
            limit,
            send: vec![],
            outbox: VecDeque::new(),
            flags: vec![],
            counter: 0,
        }
    }

    /// The channel's name.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// `EKI_Open` was called and no `EKI_Close`/`EKI_Clear` since.
    pub fn is_open(&self) -> bool {
        self.open
    }

    /// The client connected (`true`) or left (`false`).
    pub fn connect(&mut self, up: bool) {
        self.connected = up;
        if !up {
            self.buffers.clear();
        }
        self.alive();
    }

    fn alive(&mut self) {
        if let Some(f) = self.config.internal.alive_flag {
            self.flags.push((f as usize, self.connected && self.open));
        }
    }

    /// Flag changes (`$FLAG[n] = value`) since the last call, in order.
    pub fn take_flags(&mut self) -> Vec<(usize, bool)> {
        std::mem::take(&mut self.flags)
    }

    /// The next message `EKI_Send` produced.
    pub fn take_sent(&mut self) -> Option<Vec<u8>> {
        self.outbox.pop_front()
    }

    /// A message from the client (one XML element).
    pub fn receive(&mut self, xml: &[u8]) -> Result<(), EkiError> {
        if !self.open {
            return Err(EkiError::Closed);
        }
        let text = String::from_utf8_lossy(xml);
        let root = parse_xml(&text).map_err(EkiError::Xml)?;
        let mut values = vec![];
        let mut flags = vec![];
        for el in &self.config.receive {
            if let Some(v) = root.value(&el.tag) {
                if el.ty.is_some() {
                    if self
                        .buffers
                        .get(&el.tag)
                        .is_some_and(|b| b.len() >= self.limit)
                    {
                        return Err(EkiError::Overflow(el.tag.clone()));
                    }
                    values.push((el.tag.clone(), v));
                }
                if let Some(f) = el.set_flag {
                    flags.push((f as usize, true));
                }
            }
        }
        for (t, v) in values {
            self.buffers.entry(t).or_default().push_back(v);
        }
        self.counter += 1;
        self.flags.extend(flags);
        Ok(())
    }

    fn ty_of(&self, tag: &str) -> Option<EkiType> {
        self.config
            .receive
            .iter()
            .find(|e| e.tag == tag)
            .and_then(|e| e.ty)
    }

    fn st(&self, buff: i32, read: i32, msg_no: i32) -> Value {
        status(
            buff,
            read,
            msg_no,
            self.connected && self.open,
            self.counter,
        )
    }

    /// Run the EKI function `name` (upper-case) if it is one and names this channel.
    pub fn call(&mut self, name: &str, args: &mut [Value]) -> Option<Result<Value, HostError>> {
        if !name.starts_with("EKI_") {
            return None;
        }
        let ch = args.first()?.text()?;
        if !ch.eq_ignore_ascii_case(&self.name) {
            return None;
        }
        Some(self.run(name, args))
    }

    /// Run the EKI function `name` (upper-case) on this channel.
    fn run(&mut self, name: &str, args: &mut [Value]) -> Result<Value, HostError> {
        match name {
            "EKI_INIT" => {
                self.initialised = true;
                self.buffers.clear();
                self.send.clear();
                Ok(self.st(0, 0, 0))
            }
            "EKI_OPEN" => {
                if !self.initialised {
                    return Ok(self.st(0, 0, 2));
                }
                self.open = true;
                self.alive();
                Ok(self.st(0, 0, 0))
            }
            "EKI_CLOSE" => {
                self.open = false;
                self.alive();
                Ok(self.st(0, 0, 0))
            }
            "EKI_CLEAR" => {
                self.open = false;
                self.initialised = false;
                self.buffers.clear();
                self.send.clear();
                self.alive();
                Ok(self.st(0, 0, 0))
            }
            "EKI_CHECKBUFFER" => {
                let t = tag_arg(args)?;
                let n = self.buffers.get(&t).map_or(0, VecDeque::len);
                Ok(self.st(n as i32, 0, 0))
            }
            "EKI_CLEARBUFFER" => {
                let t = tag_arg(args)?;
                let below = format!("{t}/");
                self.buffers
                    .retain(|k, _| k != &t && !k.starts_with(&below));
                Ok(self.st(0, 0, 0))
            }
            "EKI_GETREAL" | "EKI_GETINT" | "EKI_GETBOOL" | "EKI_GETSTRING" => self.get(name, args),
            "EKI_SETREAL" | "EKI_SETINT" | "EKI_SETBOOL" | "EKI_SETSTRING" => self.set(name, args),
            "EKI_SEND" => {
                let root = tag_arg(args)?;
                if !self.open || !self.connected {
                    return Ok(self.st(0, 0, 5));
                }
                let xml = if root.trim_start().starts_with('<') {
                    root
                } else {
                    self.build(&root)
                };
                self.outbox.push_back(xml.into_bytes());
                Ok(self.st(0, 0, 0))
            }
            "EKI_SETFRAME" | "EKI_GETFRAME" => {
                Err(HostError::new(format!("{name} is not modelled")))
            }
            _ => Err(HostError::new(format!(
                "{name} is not an EthernetKRL function"
            ))),
        }
    }

    /// `EKI_Get{Real,Int,Bool,String}(ch, tag, var)`: take the oldest value of `tag` into
    /// `var`.
    fn get(&mut self, name: &str, args: &mut [Value]) -> Result<Value, HostError> {
        let t = tag_arg(args)?;
        if self.ty_of(&t).is_none() {
            return Ok(self.st(0, 0, 3));
        }
        let Some(raw) = self.buffers.get_mut(&t).and_then(VecDeque::pop_front) else {
            return Ok(self.st(0, 0, 1));
        };
        let left = self.buffers.get(&t).map_or(0, VecDeque::len) as i32;
        let slot = args
            .get_mut(2)
            .ok_or_else(|| HostError::new("variable missing"))?;
        let parsed = match name {
            "EKI_GETREAL" => raw
                .trim()
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .map(Value::Real),
            "EKI_GETINT" => raw.trim().parse::<i32>().ok().map(Value::Int),
            "EKI_GETBOOL" => match raw.trim().to_ascii_uppercase().as_str() {
                "TRUE" | "1" => Some(Value::Bool(true)),
                "FALSE" | "0" => Some(Value::Bool(false)),
                _ => None,
            },
            _ => {
                let mut v = slot.clone();
                v.set_text(&raw).then_some(v)
            }
        };
        let ok = parsed.map(|v| *slot = v);
        Ok(self.st(
            left,
            i32::from(ok.is_some()),
            if ok.is_some() { 0 } else { 4 },
        ))
    }

    /// `EKI_Set{Real,Int,Bool,String}(ch, tag, value)`: remember `value` for the next
    /// `EKI_Send` of an element holding `tag`.
    fn set(&mut self, name: &str, args: &[Value]) -> Result<Value, HostError> {
        let t = tag_arg(args)?;
        if !self.config.send.iter().any(|e| e.tag == t) {
            return Ok(self.st(0, 0, 3));
        }
        let v = args.get(2).ok_or_else(|| HostError::new("value missing"))?;
        let text = match (name, v) {
            ("EKI_SETREAL", v) => v.as_f64().map(|x| format!("{x}")),
            ("EKI_SETINT", Value::Int(i)) => Some(i.to_string()),
            ("EKI_SETBOOL", Value::Bool(b)) => Some(if *b { "TRUE" } else { "FALSE" }.to_string()),
            ("EKI_SETSTRING", v) => v.text(),
            _ => None,
        }
        .ok_or_else(|| HostError::new(format!("{name}: value is invalid (never assigned)")))?;
        self.send.retain(|(k, _)| k != &t);
        self.send.push((t, text));
        Ok(self.st(0, 0, 0))
    }

    /// The XML element `root` from the values set under it, in SEND order.
    fn build(&mut self, root: &str) -> String {
        let below = format!("{root}/");
        let mut set: Vec<(String, String)> = vec![];
        for el in &self.config.send {
            if (el.tag == root || el.tag.starts_with(&below))
                && let Some((_, v)) = self.send.iter().find(|(k, _)| *k == el.tag)
            {
                set.push((
                    el.tag[below.len().min(el.tag.len())..].to_string(),
                    v.clone(),
                ));
            }
        }
        self.send
            .retain(|(k, _)| k != root && !k.starts_with(&below));
        let mut node = Node {
            name: root.rsplit('/').next().unwrap_or(root).to_string(),
            ..Node::default()
        };
        for (rel, v) in set {
            let mut n = &mut node;
            let mut parts: Vec<&str> = rel.split('/').filter(|p| !p.is_empty()).collect();
            let last = parts.pop();
            for p in parts {
                let idx = match n.children.iter().position(|c| c.name == p) {
                    Some(i) => i,
                    None => {
                        n.children.push(Node {
                            name: p.to_string(),
                            ..Node::default()
                        });
                        n.children.len() - 1
                    }
                };
                n = &mut n.children[idx];
            }
            match last {
                Some(a) if a.starts_with('@') => n.attrs.push((a[1..].to_string(), v)),
                Some(c) => n.children.push(Node {
                    name: c.to_string(),
                    text: v,
                    ..Node::default()
                }),
                None => n.text = v,
            }
        }
        let mut out = String::new();
        write_node(&node, &mut out);
        out
    }
}

fn write_node(n: &Node, out: &mut String) {
    out.push('<');
    out.push_str(&n.name);
    for (k, v) in &n.attrs {
        out.push(' ');
        out.push_str(k);
        out.push_str("=\"");
        escape(v, out);
        out.push('"');
    }
    if n.children.is_empty() && n.text.is_empty() {
        out.push_str("/>");
        return;
    }
    out.push('>');
    escape(&n.text, out);
    for c in &n.children {
        write_node(c, out);
    }
    out.push_str("</");
    out.push_str(&n.name);
    out.push('>');
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn xml_reader() {
        let n = parse_xml("<?xml version=\"1.0\"?><Cmd Id=\"4\" Op='LIN'><Pos X=\"1.5\" Y=\"-2\"/><!-- c --><Msg>a &amp; b&#33;</Msg></Cmd>").unwrap();
        assert_eq!(n.value("Cmd/@Id").as_deref(), Some("4"));
        assert_eq!(n.value("Cmd/@Op").as_deref(), Some("LIN"));
        assert_eq!(n.value("Cmd/Pos/@Y").as_deref(), Some("-2"));
        assert_eq!(n.value("Cmd/Msg").as_deref(), Some("a & b!"));
        assert_eq!(n.value("Cmd").as_deref(), Some(""));
        assert_eq!(n.value("Cmd/Axis/@A1"), None);
        for bad in [
            "<Cmd>",
            "<Cmd></Ack>",
            "<Cmd Id=4/>",
            "text",
            "<Cmd/><Cmd/>",
            "<Cmd>&bogus;</Cmd>",
        ] {
            assert!(parse_xml(bad).is_err(), "{bad}");
        }
    }
}
