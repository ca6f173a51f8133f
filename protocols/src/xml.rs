//! Private XML helpers shared by the modules: fixed-decimal number formatting (no exponent,
//! never `-0.000`), escaping, attribute value access, and a small owned tree used for the
//! cold paths (config files, EKI messages). The hot RSI paths use quick-xml events directly
//! and do not build this tree.

use std::borrow::Cow;
use std::fmt::Write as _;
use std::io::Write as _;

use quick_xml::XmlVersion;
use quick_xml::events::attributes::Attribute;
use quick_xml::events::{BytesStart, Event};
use quick_xml::reader::Reader;

/// Powers of ten exactly representable as f64.
pub(crate) const POW10: [f64; 23] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15, 1e16,
    1e17, 1e18, 1e19, 1e20, 1e21, 1e22,
];

/// "00" to "99".
const DIGITS2: &[u8; 200] = b"0001020304050607080910111213141516171819\
2021222324252627282930313233343536373839\
4041424344454647484950515253545556575859\
6061626364656667686970717273747576777879\
8081828384858687888990919293949596979899";

/// Appends `v` with exactly `decimals` digits after the point. Never writes an exponent and
/// never a negative zero (`-0.000` becomes `0.000`). The caller guarantees `v` is finite.
///
/// Fast path (|v|·10^decimals < 9·10^15, decimals ≤ 9): the value is rounded to the nearest
/// unit of the last decimal from `v·10^decimals`; in the rare case of a value within one
/// rounding error of a tie this may differ by one unit in the last decimal from exact
/// decimal rounding. Otherwise the standard library's exact formatting is used.
pub(crate) fn write_fixed(out: &mut Vec<u8>, v: f64, decimals: usize) {
    if decimals <= 9 {
        let scaled = v * POW10[decimals];
        if scaled.abs() < 9.0e15 {
            let r = scaled.round() as i64;
            let mut u = r.unsigned_abs();
            // At most 16 digits, a point and a sign; digits are produced two at a time.
            let mut buf = [0u8; 32];
            let mut i = buf.len();
            let mut frac = decimals;
            while frac >= 2 {
                let d = (u % 100) as usize * 2;
                u /= 100;
                i -= 2;
                buf[i..i + 2].copy_from_slice(&DIGITS2[d..d + 2]);
                frac -= 2;
            }
            if frac == 1 {
                i -= 1;
                buf[i] = b'0' + (u % 10) as u8;
                u /= 10;
            }
            if decimals > 0 {
                i -= 1;
                buf[i] = b'.';
            }
            while u >= 10 {
                let d = (u % 100) as usize * 2;
                u /= 100;
                i -= 2;
                buf[i..i + 2].copy_from_slice(&DIGITS2[d..d + 2]);
            }
            // One digit left (or a leading zero pair's second half already written).
            if u > 0 || buf.get(i) == Some(&b'.') || i == buf.len() {
                i -= 1;
                buf[i] = b'0' + u as u8;
            }
            if r < 0 {
                i -= 1;
                buf[i] = b'-';
            }
            out.extend_from_slice(&buf[i..]);
            return;
        }
    }
    let start = out.len();
    // Writing into a Vec cannot fail.
    let _ = write!(out, "{v:.decimals$}");
    if out.get(start) == Some(&b'-') && out[start + 1..].iter().all(|&c| c == b'0' || c == b'.') {
        out.remove(start);
    }
}

/// Appends the decimal digits of `n`.
pub(crate) fn write_u64(out: &mut Vec<u8>, mut n: u64) {
    let mut buf = [0u8; 20];
    let mut i = buf.len();
    loop {
        i -= 1;
        buf[i] = b'0' + (n % 10) as u8;
        n /= 10;
        if n == 0 {
            break;
        }
    }
    out.extend_from_slice(&buf[i..]);
}

/// Appends the decimal digits of `n` with a leading `-` when negative.
pub(crate) fn write_i64(out: &mut Vec<u8>, n: i64) {
    if n < 0 {
        out.push(b'-');
    }
    write_u64(out, n.unsigned_abs());
}

/// Parses `[+-]digits[.digits]` exactly (Clinger's fast path: an integer mantissa below
/// 2^53 divided by an exact power of ten is correctly rounded), or `None` for anything else,
/// which the caller hands to `str::parse`.
pub(crate) fn fast_f64(s: &str) -> Option<f64> {
    let b = s.as_bytes();
    let (neg, mut i) = match b.first() {
        Some(b'-') => (true, 1),
        Some(b'+') => (false, 1),
        _ => (false, 0),
    };
    let mut m: u64 = 0;
    let mut digits = 0;
    let mut frac = 0;
    let mut dot = false;
    while i < b.len() {
        let c = b[i];
        if c.is_ascii_digit() {
            if digits >= 18 {
                return None;
            }
            m = m * 10 + u64::from(c - b'0');
            digits += 1;
            if dot {
                frac += 1;
            }
        } else if c == b'.' && !dot {
            dot = true;
        } else {
            return None;
        }
        i += 1;
    }
    if digits == 0 || m > (1u64 << 53) || frac >= POW10.len() {
        return None;
    }
    let v = m as f64 / POW10[frac];
    Some(if neg { -v } else { v })
}

/// The escape of byte `c` in an attribute value or text content, `None` when it stands as
/// it is (every escaped byte is ASCII, so splitting at them keeps UTF-8 intact).
fn escape(c: u8) -> Option<&'static str> {
    Some(match c {
        b'&' => "&amp;",
        b'<' => "&lt;",
        b'>' => "&gt;",
        b'"' => "&quot;",
        b'\'' => "&apos;",
        b'\t' => "&#9;",
        b'\n' => "&#10;",
        b'\r' => "&#13;",
        _ => return None,
    })
}

/// Appends `s` escaped for use in an attribute value or text content.
pub(crate) fn write_escaped(out: &mut Vec<u8>, s: &str) {
    let bytes = s.as_bytes();
    let mut from = 0;
    for (i, &c) in bytes.iter().enumerate() {
        if let Some(rep) = escape(c) {
            out.extend_from_slice(&bytes[from..i]);
            out.extend_from_slice(rep.as_bytes());
            from = i + 1;
        }
    }
    out.extend_from_slice(&bytes[from..]);
}

/// `write_escaped` into a String.
pub(crate) fn push_escaped(out: &mut String, s: &str) {
    let mut from = 0;
    for (i, c) in s.bytes().enumerate() {
        if let Some(rep) = escape(c) {
            out.push_str(s.get(from..i).unwrap_or(""));
            out.push_str(rep);
            from = i + 1;
        }
    }
    out.push_str(s.get(from..).unwrap_or(""));
}

pub(crate) fn is_ws(c: u8) -> bool {
    matches!(c, b' ' | b'\t' | b'\n' | b'\r')
}

/// Trims XML whitespace from both ends.
pub(crate) fn trim_xml(s: &str) -> &str {
    let b = s.as_bytes();
    let mut a = 0;
    let mut e = b.len();
    while a < e && is_ws(b[a]) {
        a += 1;
    }
    while e > a && is_ws(b[e - 1]) {
        e -= 1;
    }
    // Only ASCII bytes were skipped, so both ends are char boundaries.
    s.get(a..e).unwrap_or("")
}

/// Index of the first `needle` in `hay`, eight bytes at a time (SWAR zero-byte test; the
/// lowest flagged byte is always a true match, later flags may be borrow artefacts).
pub(crate) fn find_byte(hay: &[u8], needle: u8) -> Option<usize> {
    const LO: u64 = 0x0101_0101_0101_0101;
    const HI: u64 = 0x8080_8080_8080_8080;
    let pat = LO * u64::from(needle);
    let mut chunks = hay.chunks_exact(8);
    let mut base = 0;
    for c in &mut chunks {
        let mut w = [0u8; 8];
        w.copy_from_slice(c);
        let x = u64::from_le_bytes(w) ^ pat;
        let t = x.wrapping_sub(LO) & !x & HI;
        if t != 0 {
            return Some(base + (t.trailing_zeros() / 8) as usize);
        }
        base += 8;
    }
    chunks
        .remainder()
        .iter()
        .position(|&c| c == needle)
        .map(|p| base + p)
}

/// Bytes that end an attribute name: XML whitespace and `=`.
const KEY_STOP: [bool; 256] = {
    let mut t = [false; 256];
    t[b' ' as usize] = true;
    t[b'\t' as usize] = true;
    t[b'\n' as usize] = true;
    t[b'\r' as usize] = true;
    t[b'=' as usize] = true;
    t
};

/// Bytes inside an attribute value that refuse it (`<`) or need unescaping.
const VALUE_MARK: [bool; 256] = {
    let mut t = [false; 256];
    t[b'<' as usize] = true;
    t[b'&' as usize] = true;
    t[b'\t' as usize] = true;
    t[b'\n' as usize] = true;
    t[b'\r' as usize] = true;
    t
};

/// A fast iterator over the attributes of a start tag, given quick-xml's
/// `BytesStart::attributes_raw()`: yields `(key, raw value)`. Refuses what is not
/// `Name = "value"` / `'value'` separated by whitespace, and `<` in a value.
pub(crate) struct RawAttrs<'a> {
    s: &'a str,
    pos: usize,
    special: bool,
}

impl<'a> RawAttrs<'a> {
    pub fn new(s: &'a str) -> Self {
        RawAttrs {
            s,
            pos: 0,
            special: false,
        }
    }

    /// Whether the value last returned holds `&`, tab, CR or LF (needs unescaping).
    pub fn last_special(&self) -> bool {
        self.special
    }
}

impl<'a> Iterator for RawAttrs<'a> {
    type Item = Result<(&'a str, &'a str), &'static str>;

    fn next(&mut self) -> Option<Self::Item> {
        let b = self.s.as_bytes();
        let n = b.len();
        let mut i = self.pos;
        let had_ws = i == 0 || (i < n && is_ws(b[i]));
        while i < n && is_ws(b[i]) {
            i += 1;
        }
        // A trailing `/` of an empty element is not part of quick-xml's raw attributes,
        // but be tolerant of it.
        if i >= n || (b[i] == b'/' && i + 1 == n) {
            self.pos = n;
            return None;
        }
        self.pos = n; // on error, stop
        if !had_ws {
            return Some(Err("attributes must be separated by whitespace"));
        }
        let k0 = i;
        i += b[i..]
            .iter()
            .position(|&c| KEY_STOP[usize::from(c)])
            .unwrap_or(n - i);
        let k1 = i;
        if k0 == k1 {
            return Some(Err("attribute without a name"));
        }
        while i < n && is_ws(b[i]) {
            i += 1;
        }
        if i >= n || b[i] != b'=' {
            return Some(Err("attribute without a value"));
        }
        i += 1;
        while i < n && is_ws(b[i]) {
            i += 1;
        }
        if i >= n || (b[i] != b'"' && b[i] != b'\'') {
            return Some(Err("attribute value not quoted"));
        }
        let q = b[i];
        let v0 = i + 1;
        // One pass: the closing quote, and whether the value needs unescaping.
        let mut special = false;
        let mut j = v0;
        loop {
            // Jump to the closing quote or the next byte that matters (`<`, `&`, tab, LF, CR).
            match b
                .get(j..)
                .and_then(|r| r.iter().position(|&c| c == q || VALUE_MARK[usize::from(c)]))
            {
                None => return Some(Err("unterminated attribute value")),
                Some(k) => j += k,
            }
            match b[j] {
                c if c == q => break,
                b'<' => return Some(Err("'<' in an attribute value")),
                _ => special = true,
            }
            j += 1;
        }
        let v1 = j;
        self.special = special;
        self.pos = v1 + 1;
        // All split points are ASCII bytes, hence char boundaries.
        match (self.s.get(k0..k1), self.s.get(v0..v1)) {
            (Some(k), Some(v)) => Some(Ok((k, v))),
            _ => Some(Err("not UTF-8")),
        }
    }
}

/// The unescaped value of a raw attribute value; borrows unless it holds a reference or
/// characters that XML normalises.
pub(crate) fn unescape_attr(raw: &str) -> Result<Cow<'_, str>, String> {
    if raw
        .bytes()
        .any(|c| matches!(c, b'&' | b'\t' | b'\n' | b'\r'))
    {
        let a = Attribute {
            key: quick_xml::name::QName("a"),
            value: Cow::Borrowed(raw),
        };
        a.normalized_value(XmlVersion::Implicit1_0)
            .map(|c| Cow::Owned(c.into_owned()))
            .map_err(|e| e.to_string())
    } else {
        Ok(Cow::Borrowed(raw))
    }
}

/// Whether `s` holds nothing but XML whitespace.
pub(crate) fn only_whitespace(s: &str) -> bool {
    s.bytes().all(is_ws)
}

/// An owned element tree: name, attributes in document order, concatenated text, children.
#[derive(Debug, Clone, PartialEq, Default)]
pub(crate) struct Node {
    pub name: String,
    pub attrs: Vec<(String, String)>,
    pub text: String,
    pub children: Vec<Node>,
}

impl Node {
    /// The value of attribute `name`, exact match.
    pub fn attr(&self, name: &str) -> Option<&str> {
        self.attrs
            .iter()
            .find(|(k, _)| k == name)
            .map(|(_, v)| v.as_str())
    }

    /// The first child named `name`.
    pub fn child(&self, name: &str) -> Option<&Node> {
        self.children.iter().find(|c| c.name == name)
    }

    /// Trimmed text content.
    pub fn trimmed_text(&self) -> &str {
        trim_xml(&self.text)
    }
}

/// Whether `name` is an XML element or attribute name as our formats use them: not empty,
/// a letter, `_` or `:` (or any non-ASCII character) first, then also digits, `-` and `.`.
/// quick-xml does not check names (it reads `<\t/>` as an element named ""), and a name
/// we accept must survive our own encoder and decoder.
pub(crate) fn is_xml_name(name: &str) -> bool {
    let name = name.as_bytes();
    let start = |c: u8| c.is_ascii_alphabetic() || c == b'_' || c == b':' || c >= 0x80;
    match name.split_first() {
        Some((&first, rest)) => {
            start(first)
                && rest
                    .iter()
                    .all(|&c| start(c) || c.is_ascii_digit() || c == b'-' || c == b'.')
        }
        None => false,
    }
}

/// The error for an element whose name is not an XML name.
pub(crate) fn bad_name(name: &str) -> String {
    format!("element name {name:?} is not an XML name")
}

fn node_from_start(e: &BytesStart<'_>) -> Result<Node, String> {
    if !is_xml_name(e.name().as_ref()) {
        return Err(bad_name(e.name().as_ref()));
    }
    let mut node = Node {
        name: e.name().as_ref().to_owned(),
        ..Node::default()
    };
    for a in e.attributes() {
        let a = a.map_err(|e| e.to_string())?;
        let v = unescape_attr(&a.value)?;
        node.attrs.push((a.key.as_ref().to_owned(), v.into_owned()));
    }
    Ok(node)
}

/// Maximum element nesting accepted by [`parse_tree`] (our formats nest at most 5 deep).
const MAX_DEPTH: usize = 32;

/// Parses a whole document into its root element. Comments, processing instructions, the
/// XML declaration and a DOCTYPE are skipped; anything but whitespace outside the root is
/// an error.
pub(crate) fn parse_tree(src: &str) -> Result<Node, String> {
    let mut reader = Reader::from_str(src);
    let mut stack: Vec<Node> = Vec::new();
    let mut root: Option<Node> = None;
    loop {
        let ev = reader
            .read_event()
            .map_err(|e| format!("{e} at byte {}", reader.error_position()))?;
        match ev {
            Event::Start(e) => {
                if root.is_some() {
                    return Err("content after the root element".into());
                }
                if stack.len() >= MAX_DEPTH {
                    return Err("elements nested too deep".into());
                }
                stack.push(node_from_start(&e)?);
            }
            Event::Empty(e) => {
                if root.is_some() {
                    return Err("content after the root element".into());
                }
                let node = node_from_start(&e)?;
                match stack.last_mut() {
                    Some(parent) => parent.children.push(node),
                    None => root = Some(node),
                }
            }
            Event::End(_) => {
                let node = stack.pop().ok_or("unmatched end tag")?;
                match stack.last_mut() {
                    Some(parent) => parent.children.push(node),
                    None => root = Some(node),
                }
            }
            Event::Text(t) => match stack.last_mut() {
                Some(n) => n.text.push_str(&t.xml10_content()),
                None => {
                    if !only_whitespace(&t) {
                        return Err("text outside the root element".into());
                    }
                }
            },
            Event::CData(t) => match stack.last_mut() {
                Some(n) => n.text.push_str(&t.xml10_content()),
                None => return Err("CDATA outside the root element".into()),
            },
            Event::GeneralRef(r) => {
                let n = stack
                    .last_mut()
                    .ok_or("reference outside the root element")?;
                push_general_ref(&mut n.text, &r)?;
            }
            Event::Comment(_) | Event::Decl(_) | Event::PI(_) | Event::DocType(_) => {}
            Event::Eof => break,
        }
    }
    if !stack.is_empty() {
        return Err("document ends inside an element".into());
    }
    root.ok_or_else(|| "no root element".into())
}

/// Resolves a predefined entity or character reference and appends it.
pub(crate) fn push_general_ref(
    out: &mut String,
    r: &quick_xml::events::BytesRef<'_>,
) -> Result<(), String> {
    if r.is_char_ref() {
        match r.resolve_char_ref() {
            Ok(Some(c)) => {
                out.push(c);
                Ok(())
            }
            Ok(None) => Err(format!("bad character reference &{};", &**r)),
            Err(e) => Err(e.to_string()),
        }
    } else {
        let s = match &**r {
            "lt" => "<",
            "gt" => ">",
            "amp" => "&",
            "apos" => "'",
            "quot" => "\"",
            other => return Err(format!("unknown entity &{other};")),
        };
        out.push_str(s);
        Ok(())
    }
}

/// Writes `<name a="v" ...>` (or `/>` when `empty`) into a String, escaping values.
pub(crate) fn push_start(out: &mut String, name: &str, attrs: &[(&str, &str)], empty: bool) {
    out.push('<');
    out.push_str(name);
    for (k, v) in attrs {
        out.push(' ');
        out.push_str(k);
        out.push_str("=\"");
        push_escaped(out, v);
        out.push('"');
    }
    out.push_str(if empty { " />" } else { ">" });
}

/// Writes `<name>text</name>` into a String.
pub(crate) fn push_text_element(out: &mut String, name: &str, text: &str) {
    let _ = write!(out, "<{name}>");
    push_escaped(out, text);
    let _ = write!(out, "</{name}>");
}

#[cfg(test)]
mod tests {
    use super::*;

    fn fixed(v: f64, d: usize) -> String {
        let mut out = Vec::new();
        write_fixed(&mut out, v, d);
        String::from_utf8(out).unwrap()
    }

    #[test]
    fn fixed_decimals() {
        assert_eq!(fixed(1.0, 6), "1.000000");
        assert_eq!(fixed(-1.0, 4), "-1.0000");
        assert_eq!(fixed(-0.0, 4), "0.0000");
        assert_eq!(fixed(-0.00004, 4), "0.0000");
        assert_eq!(fixed(-0.00005001, 4), "-0.0001");
        assert_eq!(fixed(1e20, 2), "100000000000000000000.00");
        assert_eq!(fixed(1e-20, 3), "0.000");
        assert_eq!(fixed(-3.0, 0), "-3");
        for (v, d, want) in [
            (0.0, 0, "0"),
            (10.0, 0, "10"),
            (100.0, 1, "100.0"),
            (1000.5, 1, "1000.5"),
            (12.0, 2, "12.00"),
            (0.05, 1, "0.1"),
            (-7.25, 3, "-7.250"),
            (123_456_789.123_456, 6, "123456789.123456"),
        ] {
            assert_eq!(fixed(v, d), want);
        }
        assert_eq!(fixed(-0.2, 0), "0");
        assert_eq!(fixed(-0.0000001, 6), "0.000000");
    }

    #[test]
    fn fast_paths_agree_with_the_standard_library() {
        use proptest::prelude::*;
        let mut runner = proptest::test_runner::TestRunner::default();
        runner
            .run(&(-1.0e7..1.0e7f64, 0usize..=9), |(v, d)| {
                let fast = fixed(v, d);
                let std = format!("{v:.d$}");
                let (a, b): (f64, f64) = (fast.parse().unwrap(), std.parse().unwrap());
                // Equal, or one unit in the last decimal apart at a near-tie.
                prop_assert!(
                    (a - b).abs() <= 1.0 / 10f64.powi(d as i32) + 4.0 * f64::EPSILON * v.abs(),
                    "{fast} {std}"
                );
                prop_assert!(!fast.contains('e'));
                prop_assert_eq!(fast.split('.').nth(1).map_or(0, str::len), d);
                // Exact wherever the fast path applies (mantissa below 2^53).
                match fast_f64(&std) {
                    Some(p) => prop_assert_eq!(p, b),
                    None => prop_assert!(std.len() > 16),
                }
                Ok(())
            })
            .unwrap();
        assert_eq!(fast_f64("-0.5"), Some(-0.5));
        assert_eq!(fast_f64("+12."), Some(12.0));
        assert_eq!(fast_f64(".25"), Some(0.25));
        assert_eq!(fast_f64("."), None);
        assert_eq!(fast_f64("1e5"), None);
        assert_eq!(fast_f64("1.2.3"), None);
        assert_eq!(fast_f64("12345678901234567890"), None);
        assert_eq!(fast_f64("392.5202"), Some(392.5202));
        assert_eq!(fixed(194.80565, 6), "194.805650");
        assert_eq!(fixed(-1.0, 6), "-1.000000");
        assert_eq!(fixed(1e300, 2).len(), 304);
        let mut out = Vec::new();
        write_u64(&mut out, u64::MAX);
        assert_eq!(out, u64::MAX.to_string().as_bytes());
    }

    #[test]
    fn raw_attributes() {
        fn all(s: &str) -> Result<Vec<(&str, &str)>, &'static str> {
            RawAttrs::new(s).collect()
        }
        assert_eq!(
            all(" A=\"1\" B = '2'\n\tC=\"x y\""),
            Ok(vec![("A", "1"), ("B", "2"), ("C", "x y")])
        );
        assert_eq!(all(""), Ok(vec![]));
        assert_eq!(all(" A=\"1\" /"), Ok(vec![("A", "1")]));
        assert!(all(" A=1").is_err());
        assert!(all(" A").is_err());
        assert!(all(" A=\"1").is_err());
        assert!(all(" A=\"1\"B=\"2\"").is_err());
        assert!(all(" A=\"<\"").is_err());
        assert!(all(" =\"1\"").is_err());
        assert_eq!(unescape_attr("a &amp; b").unwrap(), "a & b");
        assert_eq!(unescape_attr("a\tb").unwrap(), "a b");
        assert!(unescape_attr("&bogus;").is_err());
        assert_eq!(trim_xml(" \t x y \n"), "x y");
        assert_eq!(trim_xml("  "), "");
    }

    #[test]
    fn find_byte_agrees_with_position() {
        use proptest::prelude::*;
        let mut runner = proptest::test_runner::TestRunner::default();
        runner
            .run(
                // A small alphabet around the needle so that matches, near misses
                // (needle ± 1, high bit set) and borrows all occur often.
                &(
                    proptest::collection::vec(
                        proptest::sample::select(vec![0u8, 1, 0x21, 0x22, 0x23, 0x80, 0xa2, 0xff]),
                        0..40,
                    ),
                    proptest::sample::select(vec![0u8, 0x22, 0x27, 0xff]),
                ),
                |(hay, needle)| {
                    prop_assert_eq!(
                        find_byte(&hay, needle),
                        hay.iter().position(|&c| c == needle)
                    );
                    Ok(())
                },
            )
            .unwrap();
        // Borrow artefacts above a true match must not win: 0x01 after the needle 0x00.
        assert_eq!(find_byte(&[7, 7, 0, 1, 1, 1, 1, 1, 1], 0), Some(2));
        assert_eq!(find_byte(b"abcdefgh\"ijk", b'"'), Some(8));
        assert_eq!(find_byte(b"", b'"'), None);
    }

    #[test]
    fn escaping() {
        let mut out = Vec::new();
        write_escaped(&mut out, "a<b & \"c\"\né'\t\r>");
        assert_eq!(
            out,
            "a&lt;b &amp; &quot;c&quot;&#10;é&apos;&#9;&#13;&gt;".as_bytes()
        );
        let mut s = String::new();
        push_escaped(&mut s, "a<b & \"c\"\né'\t\r>");
        assert_eq!(s.as_bytes(), out.as_slice());
    }

    #[test]
    fn tree() {
        let n = parse_tree(
            "<?xml version=\"1.0\"?><!-- c --><R a=\"1 &amp; 2\"><C>x &lt; y</C><D/></R>\n",
        )
        .unwrap();
        assert_eq!(n.name, "R");
        assert_eq!(n.attr("a"), Some("1 & 2"));
        assert_eq!(n.child("C").unwrap().text, "x < y");
        assert!(n.child("D").is_some());
        assert!(parse_tree("<R></R><S/>").is_err());
        assert!(parse_tree("<R>").is_err());
        assert!(parse_tree("junk<R/>").is_err());
        assert!(parse_tree("").is_err());
    }
}
