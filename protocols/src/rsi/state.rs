//! `<Rob>` datagrams, controller → adapter: [`RobState`] (the decoded values),
//! [`RobState::decode`] / [`RobState::decode_into`] (zero-copy parse of borrowed bytes,
//! allocation-free in steady state when the state is reused), and the encoders
//! the mock controller uses: [`RobState::encode`] (every value the state holds) and
//! [`RobLayout`] (exactly the SEND list of an RSI config, in its order).
//!
//! Accepted input: root `<Rob Type=".."/TYPE="..">`, child elements in any order with any
//! whitespace or comments between them; known elements `RIst`/`RSol` (`X Y Z A B C`),
//! `AIPos`/`ASPos` (`A1..A6`), `EIPos`/`ESPos` (`E1..E6`), `Delay D`, `IPOC` (u64 text).
//! Every other element (user tags, `GearTorque`, `ProgStatus`, …) is kept in
//! [`RobState::other`] and readable by tag and attribute. Refused with a typed
//! [`DatagramError`]: over 64 KiB, not UTF-8 / not XML, wrong root, missing or non-numeric
//! IPOC, a missing, non-numeric or non-finite value in a known element, a known element
//! twice, nested elements. This module does not judge the values (limits are the
//! adapter's business).
//!
//! Tokenising: datagrams in the plain shape controllers send (no comments, references,
//! CDATA or CR; children closed by their exact end tags) go through a single-pass scanner;
//! everything else, including every malformed datagram, through quick-xml 0.42 on the
//! borrowed bytes. Both hand the same elements to the same value parsers (a differential
//! test over 20 000 mutants checks the scanner never accepts what quick-xml would not, nor
//! tokenises differently).

use crate::common::{AXIS_NAMES, Axes, Cartesian, EXT_AXIS_NAMES};
use crate::error::{DatagramError, EncodeError};
use crate::rsi::config::{ConfigElement, RsiConfig};
use crate::rsi::{Item, attrs, parse_int, parse_ipoc, read_attrs, set_once, walk};
use crate::xml::{write_escaped, write_fixed, write_u64};

/// Decimals the encoders write by default (a KR C5 sends 4).
pub const DEFAULT_ROB_DECIMALS: usize = 4;

#[derive(Debug, Clone, Copy, PartialEq)]
struct Span(u32, u32);

#[derive(Debug, Clone, Copy, PartialEq)]
struct ElemSpan {
    tag: Span,
    attrs: (u32, u32),
    text: Option<Span>,
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct AttrSpan {
    key: Span,
    value: Span,
}

/// Elements other than the known ones, in datagram order, each with its attributes (in
/// order, unescaped) and optional text (as sent, untrimmed; `None` for `<X/>`). Stored in one arena so
/// that reusing a [`RobState`] does not allocate.
#[derive(Debug, Clone, Default)]
pub struct Elements {
    text: String,
    elems: Vec<ElemSpan>,
    attrs: Vec<AttrSpan>,
}

/// One element of [`Elements`].
#[derive(Debug, Clone, Copy)]
pub struct Element<'a> {
    set: &'a Elements,
    e: ElemSpan,
}

impl<'a> Element<'a> {
    /// The element name.
    pub fn tag(&self) -> &'a str {
        self.set.slice(self.e.tag)
    }

    /// The value of attribute `name`.
    pub fn attr(&self, name: &str) -> Option<&'a str> {
        self.attrs().find(|(k, _)| *k == name).map(|(_, v)| v)
    }

    /// All attributes in order.
    pub fn attrs(&self) -> impl Iterator<Item = (&'a str, &'a str)> + 'a {
        let set = self.set;
        set.attrs[self.e.attrs.0 as usize..self.e.attrs.1 as usize]
            .iter()
            .map(move |a| (set.slice(a.key), set.slice(a.value)))
    }

    /// The text as sent (untrimmed), `None` for an empty element `<X/>`.
    pub fn text(&self) -> Option<&'a str> {
        self.e.text.map(|s| self.set.slice(s))
    }
}

impl Elements {
    fn put(&mut self, s: &str) -> Span {
        let a = self.text.len() as u32;
        self.text.push_str(s);
        Span(a, self.text.len() as u32)
    }

    fn slice(&self, s: Span) -> &str {
        &self.text[s.0 as usize..s.1 as usize]
    }

    /// Removes every element, keeping the allocations.
    pub fn clear(&mut self) {
        self.text.clear();
        self.elems.clear();
        self.attrs.clear();
    }

    /// Appends an element.
    pub fn push(&mut self, tag: &str, attrs: &[(&str, &str)], text: Option<&str>) {
        self.begin(tag);
        for (k, v) in attrs {
            self.add_attr(k, v);
        }
        if let Some(t) = text {
            self.set_text(t);
        }
    }

    fn begin(&mut self, tag: &str) {
        let tag = self.put(tag);
        let n = self.attrs.len() as u32;
        self.elems.push(ElemSpan {
            tag,
            attrs: (n, n),
            text: None,
        });
    }

    fn add_attr(&mut self, k: &str, v: &str) {
        let key = self.put(k);
        let value = self.put(v);
        self.attrs.push(AttrSpan { key, value });
        if let Some(e) = self.elems.last_mut() {
            e.attrs.1 = self.attrs.len() as u32;
        }
    }

    fn set_text(&mut self, t: &str) {
        let span = self.put(t);
        if let Some(e) = self.elems.last_mut() {
            e.text = Some(span);
        }
    }

    /// Number of elements.
    pub fn len(&self) -> usize {
        self.elems.len()
    }

    /// True when there are none.
    pub fn is_empty(&self) -> bool {
        self.elems.is_empty()
    }

    /// All elements in order.
    pub fn iter(&self) -> impl Iterator<Item = Element<'_>> {
        self.elems.iter().map(move |&e| Element { set: self, e })
    }

    /// The first element named `tag`.
    pub fn find(&self, tag: &str) -> Option<Element<'_>> {
        self.iter().find(|e| e.tag() == tag)
    }

    /// Attribute `attr` of the first element named `tag`, e.g. `value("ProgStatus", "R")`.
    pub fn value(&self, tag: &str, attr: &str) -> Option<&str> {
        self.find(tag).and_then(|e| e.attr(attr))
    }
}

impl PartialEq for Elements {
    fn eq(&self, other: &Self) -> bool {
        self.len() == other.len()
            && self
                .iter()
                .zip(other.iter())
                .all(|(a, b)| a.tag() == b.tag() && a.text() == b.text() && a.attrs().eq(b.attrs()))
    }
}

/// The values of one `<Rob>` datagram. Known elements absent from the datagram are `None`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RobState {
    /// The root's `Type`/`TYPE` attribute (empty when absent; the encoders then write
    /// `KUKA`).
    pub rob_type: String,
    /// `IPOC`: the controller's millisecond counter, to be echoed in the reply.
    pub ipoc: u64,
    /// `RIst`: actual Cartesian TCP pose in the current base.
    pub rist: Option<Cartesian>,
    /// `RSol`: commanded Cartesian TCP pose.
    pub rsol: Option<Cartesian>,
    /// `AIPos`: actual axis positions A1..A6.
    pub aipos: Option<Axes>,
    /// `ASPos`: commanded axis positions A1..A6.
    pub aspos: Option<Axes>,
    /// `EIPos`: actual external axis positions E1..E6.
    pub eipos: Option<Axes>,
    /// `ESPos`: commanded external axis positions E1..E6.
    pub espos: Option<Axes>,
    /// `Delay D`: number of late packets the controller has counted.
    pub delay: Option<u64>,
    /// Every other element, in order.
    pub other: Elements,
}

impl RobState {
    /// Parses one datagram.
    pub fn decode(bytes: &[u8]) -> Result<RobState, DatagramError> {
        let mut s = RobState::default();
        s.decode_into(bytes)?;
        Ok(s)
    }

    /// Parses one datagram into `self`, reusing its allocations (no allocation in steady
    /// state unless a value holds an XML reference). On error `self` holds partial values.
    pub fn decode_into(&mut self, bytes: &[u8]) -> Result<(), DatagramError> {
        self.rob_type.clear();
        self.rist = None;
        self.rsol = None;
        self.aipos = None;
        self.aspos = None;
        self.eipos = None;
        self.espos = None;
        self.delay = None;
        self.other.clear();
        let mut ipoc: Option<u64> = None;
        walk(bytes, "Rob", |item| {
            match item {
                Item::Root(e) => {
                    for a in attrs(&e) {
                        let (key, v) = a?;
                        if key.eq_ignore_ascii_case("type") {
                            self.rob_type.clear();
                            self.rob_type.push_str(&v);
                        }
                    }
                }
                Item::Child(c) => {
                    let name = c.start.name();
                    let tag = name.as_ref();
                    match tag {
                        "RIst" | "RSol" => {
                            let v = Cartesian::from_array(read_attrs(&c.start, &Cartesian::NAMES)?);
                            let slot = if tag == "RIst" {
                                &mut self.rist
                            } else {
                                &mut self.rsol
                            };
                            set_once(slot, v, tag)?;
                        }
                        "AIPos" | "ASPos" => {
                            let v = read_attrs(&c.start, &AXIS_NAMES)?;
                            let slot = if tag == "AIPos" {
                                &mut self.aipos
                            } else {
                                &mut self.aspos
                            };
                            set_once(slot, v, tag)?;
                        }
                        "EIPos" | "ESPos" => {
                            let v = read_attrs(&c.start, &EXT_AXIS_NAMES)?;
                            let slot = if tag == "EIPos" {
                                &mut self.eipos
                            } else {
                                &mut self.espos
                            };
                            set_once(slot, v, tag)?;
                        }
                        "Delay" => {
                            let mut d = None;
                            for a in attrs(&c.start) {
                                let (key, v) = a?;
                                if key == "D" {
                                    d = Some(parse_int::<u64>(tag, "D", &v)?);
                                }
                            }
                            let d = d.ok_or_else(|| DatagramError::MissingValue {
                                tag: tag.to_owned(),
                                attr: "D",
                            })?;
                            set_once(&mut self.delay, d, tag)?;
                        }
                        "IPOC" => {
                            let v = parse_ipoc(c.text.as_deref())?;
                            set_once(&mut ipoc, v, tag)?;
                        }
                        _ => {
                            self.other.begin(tag);
                            for a in attrs(&c.start) {
                                let (key, v) = a?;
                                self.other.add_attr(key, &v);
                            }
                            if let Some(t) = &c.text {
                                self.other.set_text(t);
                            }
                        }
                    }
                }
            }
            Ok(())
        })?;
        self.ipoc = ipoc.ok_or(DatagramError::MissingIpoc)?;
        Ok(())
    }

    /// Appends every value the state holds as one `<Rob>` datagram: known elements in the
    /// order `RIst RSol AIPos ASPos EIPos ESPos Delay`, then [`RobState::other`], then
    /// `IPOC`. Numbers get `decimals` digits after the point.
    pub fn encode(&self, out: &mut Vec<u8>, decimals: usize) -> Result<(), EncodeError> {
        let start = out.len();
        let r = self.encode_inner(out, decimals);
        if r.is_err() {
            out.truncate(start);
        }
        r
    }

    fn encode_inner(&self, out: &mut Vec<u8>, decimals: usize) -> Result<(), EncodeError> {
        self.write_open(out);
        for (tag, v) in [("RIst", &self.rist), ("RSol", &self.rsol)] {
            if let Some(v) = v {
                write_values(out, tag, &Cartesian::NAMES, &v.to_array(), decimals)?;
            }
        }
        for (tag, names, v) in [
            ("AIPos", &AXIS_NAMES, &self.aipos),
            ("ASPos", &AXIS_NAMES, &self.aspos),
            ("EIPos", &EXT_AXIS_NAMES, &self.eipos),
            ("ESPos", &EXT_AXIS_NAMES, &self.espos),
        ] {
            if let Some(v) = v {
                write_values(out, tag, names, v, decimals)?;
            }
        }
        if let Some(d) = self.delay {
            write_delay(out, d);
        }
        for e in self.other.iter() {
            write_element(out, &e);
        }
        write_ipoc_close(out, self.ipoc, b"</Rob>");
        Ok(())
    }

    fn write_open(&self, out: &mut Vec<u8>) {
        out.extend_from_slice(b"<Rob Type=\"");
        if self.rob_type.is_empty() {
            out.extend_from_slice(b"KUKA");
        } else {
            write_escaped(out, &self.rob_type);
        }
        out.extend_from_slice(b"\">");
    }
}

/// Writes `<tag N1="v1" .../>`, refusing non-finite values.
pub(crate) fn write_values(
    out: &mut Vec<u8>,
    tag: &str,
    names: &[&str],
    values: &[f64],
    decimals: usize,
) -> Result<(), EncodeError> {
    out.push(b'<');
    out.extend_from_slice(tag.as_bytes());
    for (n, v) in names.iter().zip(values) {
        if !v.is_finite() {
            return Err(EncodeError::NonFinite {
                field: format!("{tag}.{n}"),
            });
        }
        out.push(b' ');
        out.extend_from_slice(n.as_bytes());
        out.extend_from_slice(b"=\"");
        write_fixed(out, *v, decimals);
        out.push(b'"');
    }
    out.extend_from_slice(b"/>");
    Ok(())
}

fn write_delay(out: &mut Vec<u8>, d: u64) {
    out.extend_from_slice(b"<Delay D=\"");
    write_u64(out, d);
    out.extend_from_slice(b"\"/>");
}

pub(crate) fn write_ipoc_close(out: &mut Vec<u8>, ipoc: u64, close: &[u8]) {
    out.extend_from_slice(b"<IPOC>");
    write_u64(out, ipoc);
    out.extend_from_slice(b"</IPOC>");
    out.extend_from_slice(close);
}

fn write_element(out: &mut Vec<u8>, e: &Element<'_>) {
    out.push(b'<');
    out.extend_from_slice(e.tag().as_bytes());
    for (k, v) in e.attrs() {
        out.push(b' ');
        out.extend_from_slice(k.as_bytes());
        out.extend_from_slice(b"=\"");
        write_escaped(out, v);
        out.push(b'"');
    }
    match e.text() {
        None => out.extend_from_slice(b"/>"),
        Some(t) => {
            out.push(b'>');
            write_escaped(out, t);
            out.extend_from_slice(b"</");
            out.extend_from_slice(e.tag().as_bytes());
            out.push(b'>');
        }
    }
}

#[derive(Debug, Clone, PartialEq)]
enum RobItem {
    Cart(bool),
    Axes {
        set: bool,
        external: bool,
    },
    Delay,
    /// `DEF_x` we do not model: the element `x` from `other`, verbatim.
    Verbatim(String),
    /// User `Tag.Attr` elements grouped: `<Tag Attr=".." ...>` with values from `other`.
    Group {
        tag: String,
        attrs: Vec<String>,
    },
    /// User `Tag`: `<Tag>text</Tag>` with the text from `other`.
    Text(String),
}

/// The `<Rob>` layout of an RSI config's SEND list, precomputed: the encoder writes exactly
/// these elements in this order, then `IPOC`. `DEF_RIst`/`DEF_RSol`/`DEF_AIPos`/`DEF_ASPos`/
/// `DEF_EIPos`/`DEF_ESPos`/`DEF_Delay` come from the state's typed fields; another `DEF_x`
/// writes the element `x` of [`RobState::other`] verbatim; user tags `Tag.Attr` are grouped
/// into one `<Tag …/>` per tag (first-appearance order) with values from `other`; a plain
/// user `Tag` writes `<Tag>text</Tag>`.
#[derive(Debug, Clone, PartialEq)]
pub struct RobLayout {
    items: Vec<RobItem>,
    decimals: usize,
}

impl RobLayout {
    /// The layout of a SEND list.
    pub fn from_send(send: &[ConfigElement]) -> RobLayout {
        let mut items: Vec<RobItem> = Vec::new();
        for el in send {
            let item = match el.tag.as_str() {
                "DEF_RIst" => RobItem::Cart(false),
                "DEF_RSol" => RobItem::Cart(true),
                "DEF_AIPos" => RobItem::Axes {
                    set: false,
                    external: false,
                },
                "DEF_ASPos" => RobItem::Axes {
                    set: true,
                    external: false,
                },
                "DEF_EIPos" => RobItem::Axes {
                    set: false,
                    external: true,
                },
                "DEF_ESPos" => RobItem::Axes {
                    set: true,
                    external: true,
                },
                "DEF_Delay" => RobItem::Delay,
                t => {
                    if let Some(x) = t.strip_prefix("DEF_") {
                        // `DEF_Tech.C11`: the controller's element `Tech`, written whole.
                        let elem = x.split_once('.').map_or(x, |(e, _)| e);
                        RobItem::Verbatim(elem.to_owned())
                    } else {
                        match el.split_tag() {
                            (tag, Some(attr)) => {
                                let existing = items.iter_mut().find_map(|i| match i {
                                    RobItem::Group { tag: t, attrs } if t == tag => Some(attrs),
                                    _ => None,
                                });
                                if let Some(attrs) = existing {
                                    attrs.push(attr.to_owned());
                                    continue;
                                }
                                RobItem::Group {
                                    tag: tag.to_owned(),
                                    attrs: vec![attr.to_owned()],
                                }
                            }
                            (tag, None) => RobItem::Text(tag.to_owned()),
                        }
                    }
                }
            };
            if !items.contains(&item) {
                items.push(item);
            }
        }
        RobLayout {
            items,
            decimals: DEFAULT_ROB_DECIMALS,
        }
    }

    /// The layout of `config.send`.
    pub fn from_config(config: &RsiConfig) -> RobLayout {
        RobLayout::from_send(&config.send)
    }

    /// Sets the number of decimals written for the typed values.
    pub fn with_decimals(mut self, decimals: usize) -> RobLayout {
        self.decimals = decimals;
        self
    }

    /// Appends `state` as one `<Rob>` datagram in this layout. Refuses (writing nothing) a
    /// non-finite value or a value the layout needs and the state lacks.
    pub fn encode(&self, state: &RobState, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        let start = out.len();
        let r = self.encode_inner(state, out);
        if r.is_err() {
            out.truncate(start);
        }
        r
    }

    fn encode_inner(&self, state: &RobState, out: &mut Vec<u8>) -> Result<(), EncodeError> {
        state.write_open(out);
        let d = self.decimals;
        for item in &self.items {
            match item {
                RobItem::Cart(set) => {
                    let (tag, v) = if *set {
                        ("RSol", &state.rsol)
                    } else {
                        ("RIst", &state.rist)
                    };
                    let v = v.ok_or_else(|| EncodeError::Missing(tag.to_owned()))?;
                    write_values(out, tag, &Cartesian::NAMES, &v.to_array(), d)?;
                }
                RobItem::Axes { set, external } => {
                    let (tag, names, v) = match (set, external) {
                        (false, false) => ("AIPos", &AXIS_NAMES, &state.aipos),
                        (true, false) => ("ASPos", &AXIS_NAMES, &state.aspos),
                        (false, true) => ("EIPos", &EXT_AXIS_NAMES, &state.eipos),
                        (true, true) => ("ESPos", &EXT_AXIS_NAMES, &state.espos),
                    };
                    let v = v.ok_or_else(|| EncodeError::Missing(tag.to_owned()))?;
                    write_values(out, tag, names, &v, d)?;
                }
                RobItem::Delay => {
                    let v = state
                        .delay
                        .ok_or_else(|| EncodeError::Missing("Delay".to_owned()))?;
                    write_delay(out, v);
                }
                RobItem::Verbatim(tag) => {
                    let e = state
                        .other
                        .find(tag)
                        .ok_or_else(|| EncodeError::Missing(tag.clone()))?;
                    write_element(out, &e);
                }
                RobItem::Group { tag, attrs } => {
                    let e = state
                        .other
                        .find(tag)
                        .ok_or_else(|| EncodeError::Missing(tag.clone()))?;
                    out.push(b'<');
                    out.extend_from_slice(tag.as_bytes());
                    for a in attrs {
                        let v = e
                            .attr(a)
                            .ok_or_else(|| EncodeError::Missing(format!("{tag}.{a}")))?;
                        out.push(b' ');
                        out.extend_from_slice(a.as_bytes());
                        out.extend_from_slice(b"=\"");
                        write_escaped(out, v);
                        out.push(b'"');
                    }
                    out.extend_from_slice(b"/>");
                }
                RobItem::Text(tag) => {
                    let t = state
                        .other
                        .find(tag)
                        .and_then(|e| e.text())
                        .ok_or_else(|| EncodeError::Missing(tag.clone()))?;
                    out.push(b'<');
                    out.extend_from_slice(tag.as_bytes());
                    out.push(b'>');
                    write_escaped(out, t);
                    out.extend_from_slice(b"</");
                    out.extend_from_slice(tag.as_bytes());
                    out.push(b'>');
                }
            }
        }
        write_ipoc_close(out, state.ipoc, b"</Rob>");
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Reusing a state keeps its buffers: after the first datagram, decoding the same shape
    /// again neither grows nor moves the root type or the `other` arena.
    #[test]
    fn steady_state_decoding_keeps_the_buffers() {
        let datagram = include_str!("../../testdata/rsi_packets.txt")
            .lines()
            .find(|l| l.starts_with("<Rob"))
            .unwrap_or_default();
        let mut s = RobState::default();
        s.decode_into(datagram.as_bytes()).unwrap();
        assert!(!s.other.is_empty() && !s.rob_type.is_empty());
        let buffers = |s: &RobState| {
            (
                (s.rob_type.as_ptr(), s.rob_type.capacity()),
                (s.other.text.as_ptr(), s.other.text.capacity()),
                (s.other.elems.as_ptr(), s.other.elems.capacity()),
                (s.other.attrs.as_ptr(), s.other.attrs.capacity()),
            )
        };
        let before = buffers(&s);
        let first = s.clone();
        for _ in 0..100 {
            s.decode_into(datagram.as_bytes()).unwrap();
        }
        assert_eq!(buffers(&s), before);
        assert_eq!(s, first);
    }
}
