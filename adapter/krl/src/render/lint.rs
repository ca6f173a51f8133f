//! A structural checker for KRL modules (`.src`/`.dat` pairs), written from the rules of
//! the KRL grammar that a controller enforces when a file is loaded, plus this project's
//! output rules. Used on every generated file (by the renderers and by the tests; the mock
//! controller may use it to refuse a program the way a controller would).
//!
//! Checked: printable ASCII, CRLF line endings and a final CRLF; the `&ACCESS`/`&REL`/
//! `&PARAM`/`&COMMENT` header (first, in this order of appearance); `DEF`/`END`,
//! `DEFFCT`/`ENDFCT`, `DEFDAT`/`ENDDAT` with the first routine and the data list named as
//! the file; balanced `;FOLD`/`;ENDFOLD` within each routine; balanced and nested control
//! blocks; identifiers (≤ 24 of `[A-Za-z0-9_]`, no leading digit, no keyword), unique
//! ignoring case per scope; declarations before statements and without initial values in
//! a `.src`; only declarations in a `.dat`; the fields of `FRAME`, `POS`, `E6POS`, `AXIS`,
//! `E6AXIS` aggregates; numbers without exponent, decimals always exactly three, no
//! `-0.000`; every variable, point and routine a `.src` uses declared (in the routine, its
//! `.dat`, or as a routine of the file set) or a known system name.
//!
//! Not checked: types of expressions, semantics of motions, reachability. The system
//! names accepted are the ones the generators of this crate use; extend [`SYSTEM_VARS`] /
//! [`GLOBAL_NAMES`] when a template uses a new one.

use super::KrlFile;
use super::names::ident_problem;
use super::num::is_fixed3;
use rayon::prelude::*;
use std::collections::{HashMap, HashSet};
use std::fmt;

/// A broken rule: file, 1-based line, reason.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CheckError {
    /// File name.
    pub file: String,
    /// 1-based line (0: the file as a whole).
    pub line: usize,
    /// The rule and what broke it.
    pub reason: String,
}

impl fmt::Display for CheckError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}:{}: {}", self.file, self.line, self.reason)
    }
}

impl std::error::Error for CheckError {}

/// System variables (`$NAME`) generated files may use.
pub const SYSTEM_VARS: &[&str] = &[
    "$ACC",
    "$ACC_AXIS",
    "$ACT_BASE",
    "$ACT_TOOL",
    "$ADVANCE",
    "$APO",
    "$AXIS_ACT",
    "$BASE",
    "$FLAG",
    "$IN",
    "$IPO_MODE",
    "$LOAD",
    "$NULLFRAME",
    "$ORI_TYPE",
    "$OUT",
    "$POS_ACT",
    "$SOFTN_END",
    "$SOFTP_END",
    "$STOPMESS",
    "$TIMER",
    "$TIMER_FLAG",
    "$TIMER_STOP",
    "$TOOL",
    "$VEL",
    "$VEL_AXIS",
    "$VEL_MA",
];

/// Global routines, functions, variables and types (from `$config.dat`, BAS, EthernetKRL
/// and the RSI package) generated files may use.
pub const GLOBAL_NAMES: &[&str] = &[
    "BAS",
    "IR_STOPM",
    "BASE_DATA",
    "TOOL_DATA",
    "LOAD_DATA",
    "EKI_STATUS",
    "EKI_INIT",
    "EKI_OPEN",
    "EKI_CLOSE",
    "EKI_CLEAR",
    "EKI_SEND",
    "EKI_GETINT",
    "EKI_GETREAL",
    "EKI_GETSTRING",
    "EKI_GETBOOL",
    "EKI_SETINT",
    "EKI_SETREAL",
    "EKI_SETSTRING",
    "EKI_SETBOOL",
    "EKI_SETFRAME",
    "EKI_CHECKBUFFER",
    "EKI_CLEARBUFFER",
    "EKI_LOCK",
    "EKI_UNLOCK",
    "RSI_CREATE",
    "RSI_ON",
    "RSI_OFF",
    "RSI_MOVECORR",
    "RSI_DELETE",
    "RSI_SETPUBLICPAR",
    "RSI_GETPUBLICPAR",
    "RSIOK",
    "RSI_CHECKID",
    "STRCLEAR",
    "STRCOPY",
    "STRLEN",
    "STRCOMP",
    "STRADD",
    "INVERSE",
    "FORWARD",
    "SQRT",
    "ABS",
    "SIN",
    "COS",
    "TAN",
    "ATAN2",
];

/// Types a declaration may name (structure types with checked aggregates, simple types,
/// and known structure types of system packages).
const TYPES: &[&str] = &[
    "INT",
    "REAL",
    "BOOL",
    "CHAR",
    "FRAME",
    "POS",
    "E6POS",
    "AXIS",
    "E6AXIS",
    "EKI_STATUS",
];

/// Words of statements that are neither variables nor routines.
const STATEMENT_WORDS: &[&str] = &[
    "AND",
    "OR",
    "NOT",
    "EXOR",
    "B_AND",
    "B_OR",
    "B_NOT",
    "B_EXOR",
    "TRUE",
    "FALSE",
    "IF",
    "THEN",
    "ELSE",
    "ENDIF",
    "WHILE",
    "ENDWHILE",
    "LOOP",
    "ENDLOOP",
    "FOR",
    "TO",
    "STEP",
    "ENDFOR",
    "REPEAT",
    "UNTIL",
    "SWITCH",
    "CASE",
    "DEFAULT",
    "ENDSWITCH",
    "WAIT",
    "SEC",
    "HALT",
    "EXIT",
    "RETURN",
    "CONTINUE",
    "PTP",
    "LIN",
    "CIRC",
    "PTP_REL",
    "LIN_REL",
    "C_DIS",
    "C_PTP",
    "C_ORI",
    "C_VEL",
    "GLOBAL",
    "INTERRUPT",
    "DECL",
    "WHEN",
    "DO",
    "ON",
    "OFF",
    "PRIO",
    "BRAKE",
    "GOTO",
    "TRIGGER",
    "DISTANCE",
    "DELAY",
    "PATH",
];

#[derive(Debug, Clone, Copy, PartialEq)]
enum Tok<'a> {
    Ident(&'a str),
    Sys(&'a str),
    Enum(&'a str),
    Num(&'a str),
    Str,
    P(u8),
}

fn is_ident_start(b: u8) -> bool {
    b.is_ascii_alphabetic() || b == b'_'
}

fn is_ident_byte(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b == b'_'
}

/// Split a code line (no comment) into tokens. Errors on an unterminated string or a
/// malformed number.
fn lex<'a>(line: &'a str, out: &mut Vec<Tok<'a>>) -> Result<(), String> {
    out.clear();
    let b = line.as_bytes();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == b' ' {
            i += 1;
        } else if is_ident_start(c) || ((c == b'$' || c == b'#') && i + 1 < b.len()) {
            let start = i;
            i += 1;
            while i < b.len() && is_ident_byte(b[i]) {
                i += 1;
            }
            let s = &line[start..i];
            out.push(match c {
                b'$' => Tok::Sys(s),
                b'#' => Tok::Enum(s),
                _ => Tok::Ident(s),
            });
        } else if c.is_ascii_digit() || (c == b'.' && i + 1 < b.len() && b[i + 1].is_ascii_digit())
        {
            let start = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'.') {
                i += 1;
            }
            let s = &line[start..i];
            if s.bytes().any(|x| x == b'E' || x == b'e') {
                return Err(format!("number `{s}` has an exponent"));
            }
            if s.contains('.') && !is_fixed3(s) {
                return Err(format!("number `{s}` does not have exactly three decimals"));
            }
            if !s.contains('.') && !s.bytes().all(|x| x.is_ascii_digit()) {
                return Err(format!("malformed number `{s}`"));
            }
            if s.bytes().all(|x| x == b'0' || x == b'.') && s.contains('.') {
                let before = line[..start].trim_end();
                if before.ends_with('-') {
                    return Err("`-0.000` (negative zero)".into());
                }
            }
            out.push(Tok::Num(s));
        } else if c == b'"' {
            let end = line[i + 1..]
                .find('"')
                .ok_or_else(|| "unterminated string".to_string())?;
            i += end + 2;
            out.push(Tok::Str);
        } else {
            out.push(Tok::P(c));
            i += 1;
        }
    }
    Ok(())
}

/// The code part of a line (before a `;` that is not inside a string) and whether the
/// line had a comment.
fn split_comment(line: &str) -> (&str, Option<&str>) {
    let mut in_str = false;
    for (i, b) in line.bytes().enumerate() {
        match b {
            b'"' => in_str = !in_str,
            b';' if !in_str => return (&line[..i], Some(&line[i..])),
            _ => {}
        }
    }
    (line, None)
}

fn upper(s: &str) -> String {
    s.to_ascii_uppercase()
}

/// An identifier in upper case, on the stack for up to 32 bytes (the checker looks up
/// every identifier of every line; allocating for each would dominate its time).
struct Up {
    buf: [u8; 32],
    len: usize,
    heap: Option<String>,
}

impl Up {
    fn new(s: &str) -> Self {
        let mut buf = [0u8; 32];
        if s.len() > buf.len() {
            return Self {
                buf,
                len: 0,
                heap: Some(upper(s)),
            };
        }
        for (d, b) in buf.iter_mut().zip(s.bytes()) {
            *d = b.to_ascii_uppercase();
        }
        Self {
            buf,
            len: s.len(),
            heap: None,
        }
    }

    fn as_str(&self) -> &str {
        match &self.heap {
            Some(h) => h,
            // Upper-casing ASCII letters keeps UTF-8 valid.
            None => std::str::from_utf8(&self.buf[..self.len]).unwrap_or(""),
        }
    }
}

/// The entry of [`TYPES`] naming `t` (any case).
fn type_of(t: &str) -> Option<&'static str> {
    TYPES.iter().copied().find(|x| x.eq_ignore_ascii_case(t))
}

fn is_word(t: &Tok<'_>, w: &str) -> bool {
    matches!(t, Tok::Ident(s) if s.eq_ignore_ascii_case(w))
}

/// The lines of a file after checking ASCII and CRLF.
fn crlf_lines(f: &KrlFile) -> Result<Vec<&str>, CheckError> {
    let err = |line: usize, reason: String| CheckError {
        file: f.name.clone(),
        line,
        reason,
    };
    let text = f.contents.as_str();
    if !text.ends_with("\r\n") {
        return Err(err(0, "file does not end with CRLF".into()));
    }
    let mut rest = &text[..text.len() - 2];
    let mut lines: Vec<&str> = Vec::with_capacity(rest.len() / 32);
    while let Some(i) = rest.find('\n') {
        let Some(l) = rest[..i].strip_suffix('\r') else {
            return Err(err(
                lines.len() + 1,
                "line holds a bare LF (line endings must be CRLF)".into(),
            ));
        };
        lines.push(l);
        rest = &rest[i + 1..];
    }
    lines.push(rest);
    for (n, l) in lines.iter().enumerate() {
        if let Some(c) = l.bytes().find(|b| !(b.is_ascii_graphic() || *b == b' ')) {
            let what = match c {
                b'\n' => "a bare LF (line endings must be CRLF)".to_string(),
                b'\r' => "a bare CR (line endings must be CRLF)".to_string(),
                c if c >= 0x80 => "a non-ASCII character".to_string(),
                c => format!("control character 0x{c:02x}"),
            };
            return Err(err(n + 1, format!("line holds {what}")));
        }
    }
    Ok(lines)
}

/// Check the header block; returns the index of the first line after it.
fn header(f: &KrlFile, lines: &[&str]) -> Result<usize, CheckError> {
    let err = |line: usize, reason: &str| CheckError {
        file: f.name.clone(),
        line,
        reason: reason.to_string(),
    };
    let mut i = 0;
    let mut seen_rel = false;
    while i < lines.len() && lines[i].starts_with('&') {
        let l = lines[i];
        let (key, rest) = l.split_once(' ').unwrap_or((l, ""));
        match key {
            "&ACCESS" if i == 0 => {
                if rest.is_empty() || !rest.bytes().all(|b| b.is_ascii_uppercase()) {
                    return Err(err(i + 1, "`&ACCESS` needs letters (e.g. RVP)"));
                }
            }
            "&REL" if i == 1 => {
                if rest.is_empty() || !rest.bytes().all(|b| b.is_ascii_digit()) {
                    return Err(err(i + 1, "`&REL` needs a number"));
                }
                seen_rel = true;
            }
            "&PARAM" if seen_rel => {
                let ok = rest.split_once(" = ").is_some_and(|(k, v)| {
                    !k.is_empty() && k.bytes().all(is_ident_byte) && !v.is_empty()
                });
                if !ok {
                    return Err(err(i + 1, "`&PARAM` must read `&PARAM KEY = value`"));
                }
            }
            "&COMMENT" if seen_rel => {}
            _ => {
                return Err(err(
                    i + 1,
                    "header lines must be `&ACCESS`, then `&REL`, then `&PARAM`/`&COMMENT`",
                ));
            }
        }
        i += 1;
    }
    if i == 0 {
        return Err(err(1, "file does not start with `&ACCESS`"));
    }
    if !seen_rel {
        return Err(err(2, "`&REL` missing after `&ACCESS`"));
    }
    if let Some(n) = lines[i..].iter().position(|l| l.starts_with('&')) {
        return Err(err(i + n + 1, "header line after the module started"));
    }
    Ok(i)
}

/// Names a scope declares, upper case, mapped to their declared type.
type Scope = super::names::FastMap<String, &'static str>;

/// A parsed declaration line: type and the declared names with their value tokens.
struct Decl<'t, 'a> {
    ty: &'static str,
    items: Vec<(&'a str, &'t [Tok<'a>])>,
}

/// Parse `[DECL] [GLOBAL] [CONST] TYPE name[dims] [= value] {, name ...}`.
fn parse_decl<'t, 'a>(toks: &'t [Tok<'a>]) -> Result<Decl<'t, 'a>, String> {
    let mut i = 0;
    while i < toks.len()
        && ["DECL", "GLOBAL", "CONST"]
            .iter()
            .any(|w| is_word(&toks[i], w))
    {
        i += 1;
    }
    let ty = match toks.get(i) {
        Some(Tok::Ident(t)) => {
            type_of(t).ok_or_else(|| format!("unknown type `{t}` in a declaration"))?
        }
        _ => return Err("declaration without a type".into()),
    };
    i += 1;
    let mut items = Vec::new();
    loop {
        let name = match toks.get(i) {
            Some(Tok::Ident(n)) => *n,
            _ => return Err("declaration without a name".into()),
        };
        i += 1;
        if toks.get(i) == Some(&Tok::P(b'[')) {
            while i < toks.len() && toks[i] != Tok::P(b']') {
                i += 1;
            }
            if i == toks.len() {
                return Err(format!("`{name}`: unclosed `[`"));
            }
            i += 1;
        }
        let mut value: &[Tok] = &[];
        if toks.get(i) == Some(&Tok::P(b'=')) {
            let start = i + 1;
            let mut depth = 0i32;
            i = start;
            while i < toks.len() {
                match toks[i] {
                    Tok::P(b'{') => depth += 1,
                    Tok::P(b'}') => depth -= 1,
                    Tok::P(b',') if depth == 0 => break,
                    _ => {}
                }
                i += 1;
            }
            value = &toks[start..i];
            if value.is_empty() {
                return Err(format!("`{name}`: `=` without a value"));
            }
        }
        items.push((name, value));
        match toks.get(i) {
            None => break,
            Some(Tok::P(b',')) => i += 1,
            Some(t) => return Err(format!("unexpected {t:?} in a declaration")),
        }
    }
    Ok(Decl { ty, items })
}

/// A single value, optionally negated.
fn scalar<'a>(v: &[Tok<'a>]) -> Option<Tok<'a>> {
    match v {
        [t] => Some(*t),
        [Tok::P(b'-'), t @ Tok::Num(_)] => Some(*t),
        _ => None,
    }
}

/// Check the value of a declaration of type `ty`.
fn check_value(ty: &str, name: &str, v: &[Tok<'_>]) -> Result<(), String> {
    let fields: Option<(&[&str], &[&[&str]])> = match ty {
        "FRAME" => Some((&["X", "Y", "Z", "A", "B", "C"], &[])),
        "POS" => Some((&["X", "Y", "Z", "A", "B", "C"], &[&["S", "T"]])),
        "E6POS" => Some((
            &["X", "Y", "Z", "A", "B", "C"],
            &[&["S", "T"], &["E1", "E2", "E3", "E4", "E5", "E6"]],
        )),
        "AXIS" => Some((&["A1", "A2", "A3", "A4", "A5", "A6"], &[])),
        "E6AXIS" => Some((
            &["A1", "A2", "A3", "A4", "A5", "A6"],
            &[&["E1", "E2", "E3", "E4", "E5", "E6"]],
        )),
        _ => None,
    };
    match fields {
        None => {
            let ok = match (ty, scalar(v)) {
                ("INT", Some(Tok::Num(n))) => !n.contains('.'),
                ("REAL", Some(Tok::Num(_))) => true,
                ("BOOL", Some(Tok::Ident(b))) => {
                    b.eq_ignore_ascii_case("TRUE") || b.eq_ignore_ascii_case("FALSE")
                }
                ("CHAR", Some(Tok::Str)) => true,
                _ => false,
            };
            if ok {
                Ok(())
            } else {
                Err(format!("`{name}`: not a valid {ty} value"))
            }
        }
        Some((required, optional)) => {
            let inner = match v {
                [Tok::P(b'{'), inner @ .., Tok::P(b'}')] => inner,
                _ => return Err(format!("`{name}`: a {ty} needs an aggregate {{...}}")),
            };
            // Optional `TYPE:` prefix.
            let inner = match inner {
                [Tok::Ident(t), Tok::P(b':'), rest @ ..] if t.eq_ignore_ascii_case(ty) => rest,
                _ => inner,
            };
            let mut got: Vec<&str> = Vec::with_capacity(16);
            for part in inner.split(|t| *t == Tok::P(b',')) {
                let (f, val) = match part {
                    [Tok::Ident(f), val @ ..] => (*f, val),
                    _ => return Err(format!("`{name}`: malformed {ty} aggregate")),
                };
                let is_int_field = f.eq_ignore_ascii_case("S") || f.eq_ignore_ascii_case("T");
                match scalar(val) {
                    Some(Tok::Num(n)) if !is_int_field || !n.contains('.') => {}
                    _ => return Err(format!("`{name}`: field {f} has no valid number")),
                }
                got.push(f);
            }
            let mut expect: Vec<&str> = required.to_vec();
            let mut rest = &got[required.len().min(got.len())..];
            for group in optional {
                if rest.len() >= group.len()
                    && rest[..group.len()]
                        .iter()
                        .zip(group.iter())
                        .all(|(a, b)| a.eq_ignore_ascii_case(b))
                {
                    expect.extend_from_slice(group);
                    rest = &rest[group.len()..];
                }
            }
            let same = got.len() == expect.len()
                && got
                    .iter()
                    .zip(&expect)
                    .all(|(a, b)| a.eq_ignore_ascii_case(b));
            if !same {
                return Err(format!(
                    "`{name}`: a {ty} aggregate must have the fields {} (got {})",
                    expect.join(" "),
                    got.join(" ")
                ));
            }
            Ok(())
        }
    }
}

fn declare(scope: &mut Scope, name: &str, ty: &'static str) -> Result<(), String> {
    if let Some(p) = ident_problem(name) {
        return Err(format!("identifier `{name}` {p}"));
    }
    if scope.insert(upper(name), ty).is_some() {
        return Err(format!("`{name}` is declared twice (KRL ignores case)"));
    }
    Ok(())
}

/// Check a data list; returns its declarations.
fn check_dat(f: &KrlFile, stem: &str) -> Result<Scope, CheckError> {
    let lines = crlf_lines(f)?;
    let start = header(f, &lines)?;
    let err = |line: usize, reason: String| CheckError {
        file: f.name.clone(),
        line,
        reason,
    };
    let mut scope = Scope::default();
    let mut toks = Vec::new();
    let mut state = 0; // 0 before DEFDAT, 1 inside, 2 after ENDDAT
    for (n, l) in lines.iter().enumerate().skip(start) {
        let (code, _) = split_comment(l);
        lex(code, &mut toks).map_err(|e| err(n + 1, e))?;
        if toks.is_empty() {
            continue;
        }
        match state {
            0 => {
                let ok = match toks.as_slice() {
                    [d, Tok::Ident(name)] | [d, Tok::Ident(name), Tok::Ident(_)] => {
                        is_word(d, "DEFDAT")
                            && (toks.len() == 2 || is_word(&toks[2], "PUBLIC"))
                            && name.eq_ignore_ascii_case(stem)
                    }
                    _ => false,
                };
                if !ok {
                    return Err(err(
                        n + 1,
                        format!("expected `DEFDAT {stem}` (named as the file)"),
                    ));
                }
                state = 1;
            }
            1 if toks.len() == 1 && is_word(&toks[0], "ENDDAT") => state = 2,
            1 => {
                let d = parse_decl(&toks)
                    .map_err(|e| err(n + 1, format!("a data list holds only declarations: {e}")))?;
                for (name, value) in &d.items {
                    declare(&mut scope, name, d.ty).map_err(|e| err(n + 1, e))?;
                    if !value.is_empty() {
                        check_value(d.ty, name, value).map_err(|e| err(n + 1, e))?;
                    }
                }
            }
            _ => return Err(err(n + 1, "code after ENDDAT".into())),
        }
    }
    if state != 2 {
        return Err(err(lines.len(), "missing DEFDAT ... ENDDAT".into()));
    }
    Ok(scope)
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Block {
    If,
    While,
    Loop,
    For,
    Repeat,
    Switch,
}

/// Check a program module against its data list and the routines of the file set.
fn check_src(
    f: &KrlFile,
    stem: &str,
    dat: &Scope,
    globals: &HashSet<String>,
) -> Result<(), CheckError> {
    let lines = crlf_lines(f)?;
    let start = header(f, &lines)?;
    let err = |line: usize, reason: String| CheckError {
        file: f.name.clone(),
        line,
        reason,
    };
    let mut locals: HashSet<String> = HashSet::new();
    let mut pending_calls: Vec<(usize, &str)> = Vec::new();
    let system: HashSet<&str> = SYSTEM_VARS.iter().copied().collect();
    let known: HashSet<&str> = GLOBAL_NAMES
        .iter()
        .chain(STATEMENT_WORDS)
        .chain(TYPES)
        .copied()
        .collect();
    let mut toks = Vec::new();
    let mut in_routine: Option<(String, bool)> = None; // (name, is function)
    let mut first_routine = true;
    let mut scope = Scope::default();
    let mut statements = false;
    let mut folds = 0usize;
    let mut blocks: Vec<Block> = Vec::new();
    let mut routines = 0;
    for (n, l) in lines.iter().enumerate().skip(start) {
        let ln = n + 1;
        let (code, comment) = split_comment(l);
        if let Some(c) = comment {
            let c = c.trim_start_matches(';');
            let word = c.split([' ', '(']).next().unwrap_or("");
            if code.trim().is_empty() && word.eq_ignore_ascii_case("FOLD") {
                if in_routine.is_none() {
                    return Err(err(ln, "`;FOLD` outside a routine".into()));
                }
                folds += 1;
            } else if code.trim().is_empty() && word.eq_ignore_ascii_case("ENDFOLD") {
                if folds == 0 {
                    return Err(err(ln, "`;ENDFOLD` without `;FOLD`".into()));
                }
                folds -= 1;
            }
        }
        lex(code, &mut toks).map_err(|e| err(ln, e))?;
        if toks.is_empty() {
            continue;
        }
        let Some((rname, is_fct)) = in_routine.clone() else {
            // Outside a routine: only DEF / DEFFCT lines.
            let t: &[Tok] = match toks.as_slice() {
                [g, rest @ ..] if is_word(g, "GLOBAL") => rest,
                all => all,
            };
            let (name, fct, params) = match t {
                [d, Tok::Ident(name), Tok::P(b'('), rest @ ..] if is_word(d, "DEF") => {
                    (*name, false, rest)
                }
                [d, Tok::Ident(ty), Tok::Ident(name), Tok::P(b'('), rest @ ..]
                    if is_word(d, "DEFFCT") && type_of(ty).is_some() =>
                {
                    (*name, true, rest)
                }
                _ => return Err(err(
                    ln,
                    "outside a routine only `DEF name ( )` or `DEFFCT type name ( )` may appear"
                        .into(),
                )),
            };
            if let Some(p) = ident_problem(name) {
                return Err(err(ln, format!("routine name `{name}` {p}")));
            }
            if first_routine && !name.eq_ignore_ascii_case(stem) {
                return Err(err(
                    ln,
                    format!("the first routine is `{name}`, but the file is `{stem}`"),
                ));
            }
            first_routine = false;
            if !locals.insert(upper(name)) {
                return Err(err(ln, format!("routine `{name}` is defined twice")));
            }
            scope.clear();
            // Parameters: `name :IN` / `name :OUT`, comma separated, then `)`.
            let Some((Tok::P(b')'), ps)) = params.split_last() else {
                return Err(err(ln, "routine header does not end with `)`".into()));
            };
            for p in ps.split(|t| *t == Tok::P(b',')).filter(|p| !p.is_empty()) {
                match p {
                    [Tok::Ident(pn)]
                    | [Tok::Ident(pn), Tok::P(b':'), Tok::Ident(_)]
                    | [
                        Tok::Ident(pn),
                        Tok::P(b'['),
                        Tok::P(b']'),
                        Tok::P(b':'),
                        Tok::Ident(_),
                    ] => {
                        declare(&mut scope, pn, "PARAM").map_err(|e| err(ln, e))?;
                    }
                    _ => return Err(err(ln, "malformed parameter list".into())),
                }
            }
            statements = false;
            folds = 0;
            blocks.clear();
            routines += 1;
            in_routine = Some((name.to_string(), fct));
            continue;
        };
        let head_up = match toks[0] {
            Tok::Ident(w) => Up::new(w),
            _ => Up::new(""),
        };
        let head = head_up.as_str();
        // End of routine.
        if toks.len() == 1 && (head == "END" || head == "ENDFCT") {
            if (head == "ENDFCT") != is_fct {
                return Err(err(ln, format!("`{head}` does not close `{rname}`")));
            }
            if folds != 0 {
                return Err(err(ln, format!("{folds} `;FOLD` not closed in `{rname}`")));
            }
            if let Some(b) = blocks.last() {
                return Err(err(ln, format!("{b:?} block not closed in `{rname}`")));
            }
            in_routine = None;
            continue;
        }
        // Declarations.
        let is_decl =
            head == "DECL" || (TYPES.contains(&head) && matches!(toks.get(1), Some(Tok::Ident(_))));
        if is_decl {
            if statements {
                return Err(err(ln, "declaration after a statement".into()));
            }
            let d = parse_decl(&toks).map_err(|e| err(ln, e))?;
            for (name, value) in &d.items {
                if !value.is_empty() {
                    return Err(err(
                        ln,
                        format!("`{name}`: a declaration in a .src cannot have a value"),
                    ));
                }
                if dat.contains_key(Up::new(name).as_str()) {
                    return Err(err(ln, format!("`{name}` is also declared in the .dat")));
                }
                let key = upper(name);
                if scope.get(&key) == Some(&"PARAM") {
                    // A parameter gets its type from a declaration in the routine.
                    scope.insert(key, d.ty);
                } else {
                    declare(&mut scope, name, d.ty).map_err(|e| err(ln, e))?;
                }
            }
            continue;
        }
        if let (false, Some((p, _))) = (statements, scope.iter().find(|(_, t)| **t == "PARAM")) {
            return Err(err(ln, format!("parameter `{p}` has no declaration")));
        }
        statements = true;
        // Blocks.
        let expect_top = |blocks: &Vec<Block>, want: Block, word: &str| {
            if blocks.last() == Some(&want) {
                Ok(())
            } else {
                Err(err(ln, format!("`{word}` without its opening block")))
            }
        };
        match head {
            "IF" => {
                if !toks.last().is_some_and(|t| is_word(t, "THEN")) {
                    return Err(err(ln, "`IF` line must end with `THEN`".into()));
                }
                blocks.push(Block::If);
            }
            "ELSE" => expect_top(&blocks, Block::If, "ELSE")?,
            "ENDIF" => {
                expect_top(&blocks, Block::If, "ENDIF")?;
                blocks.pop();
            }
            "WHILE" => blocks.push(Block::While),
            "ENDWHILE" => {
                expect_top(&blocks, Block::While, "ENDWHILE")?;
                blocks.pop();
            }
            "LOOP" => blocks.push(Block::Loop),
            "ENDLOOP" => {
                expect_top(&blocks, Block::Loop, "ENDLOOP")?;
                blocks.pop();
            }
            "FOR" => blocks.push(Block::For),
            "ENDFOR" => {
                expect_top(&blocks, Block::For, "ENDFOR")?;
                blocks.pop();
            }
            "REPEAT" => blocks.push(Block::Repeat),
            "UNTIL" => {
                expect_top(&blocks, Block::Repeat, "UNTIL")?;
                blocks.pop();
            }
            "SWITCH" => blocks.push(Block::Switch),
            "CASE" | "DEFAULT" => expect_top(&blocks, Block::Switch, head)?,
            "ENDSWITCH" => {
                expect_top(&blocks, Block::Switch, "ENDSWITCH")?;
                blocks.pop();
            }
            "DEF" | "DEFFCT" | "DEFDAT" | "ENDDAT" => {
                return Err(err(ln, format!("`{head}` inside routine `{rname}`")));
            }
            _ => {}
        }
        // Motion targets must be declared points.
        if let ("PTP" | "LIN" | "CIRC" | "PTP_REL" | "LIN_REL", Some(Tok::Ident(p))) =
            (head, toks.get(1))
        {
            let key = Up::new(p);
            let key = key.as_str();
            if !scope.contains_key(key) && !dat.contains_key(key) {
                return Err(err(
                    ln,
                    format!("point `{p}` is not declared in the routine or the .dat"),
                ));
            }
        }
        // Every name used is declared or known.
        let mut depth = 0i32;
        for (k, t) in toks.iter().enumerate() {
            match t {
                Tok::P(b'{') => depth += 1,
                Tok::P(b'}') => depth -= 1,
                Tok::Sys(s) if !system.contains(Up::new(s).as_str()) => {
                    return Err(err(ln, format!("unknown system variable `{s}`")));
                }
                Tok::Ident(s) => {
                    let prev = k.checked_sub(1).map(|j| toks[j]);
                    let next = toks.get(k + 1);
                    if prev == Some(Tok::P(b'.')) {
                        continue; // structure member
                    }
                    if depth > 0
                        && (matches!(prev, Some(Tok::P(b'{')) | Some(Tok::P(b',')))
                            || next == Some(&Tok::P(b':')))
                    {
                        continue; // aggregate field or type prefix
                    }
                    let key = Up::new(s);
                    let key = key.as_str();
                    let ok = known.contains(key)
                        || scope.contains_key(key)
                        || dat.contains_key(key)
                        || locals.contains(key)
                        || globals.contains(key);
                    if !ok {
                        let what = if next == Some(&Tok::P(b'(')) {
                            "routine"
                        } else {
                            "variable"
                        };
                        if what == "routine" {
                            // A local routine may be defined further down the file.
                            pending_calls.push((ln, s));
                        } else {
                            return Err(err(ln, format!("variable `{s}` is not declared")));
                        }
                    }
                }
                _ => {}
            }
        }
        if depth != 0 {
            return Err(err(ln, "unbalanced `{}`".into()));
        }
    }
    if let Some((r, _)) = in_routine {
        return Err(err(lines.len(), format!("routine `{r}` has no END")));
    }
    if routines == 0 {
        return Err(err(lines.len(), format!("no `DEF {stem} ( )`")));
    }
    for (ln, name) in pending_calls {
        if !locals.contains(Up::new(name).as_str()) {
            return Err(err(ln, format!("routine `{name}` is not declared")));
        }
    }
    Ok(())
}

/// Check a set of generated files: each `.src` with the `.dat` of the same name (when
/// present) and the routines of all `.src` files of the set; other files are ignored.
pub fn check_files(files: &[KrlFile]) -> Result<(), CheckError> {
    check_files_with(files, &[])
}

/// [`check_files`], where the `.src` files may also call the global routines `external`
/// (modules that live on the controller but not in the set).
pub fn check_files_with(files: &[KrlFile], external: &[&str]) -> Result<(), CheckError> {
    let mut stems: HashMap<String, &str> = HashMap::new();
    let mut globals: HashSet<String> = external.iter().map(|s| upper(s)).collect();
    // The file set's names first (in file order); the files' contents are then checked on
    // rayon's pool, and the error reported is the one the file order meets first.
    let mut name_error: Option<CheckError> = None;
    let mut dat_files: Vec<(&KrlFile, &str)> = Vec::new();
    for f in files {
        let Some((stem, ext)) = f.name.rsplit_once('.') else {
            continue;
        };
        let ext = ext.to_ascii_lowercase();
        if ext != "src" && ext != "dat" {
            continue;
        }
        if let Some(p) = ident_problem(stem) {
            name_error = Some(CheckError {
                file: f.name.clone(),
                line: 0,
                reason: format!("module name `{stem}` {p}"),
            });
            break;
        }
        let key = format!("{}.{ext}", upper(stem));
        if let Some(other) = stems.insert(key, &f.name) {
            name_error = Some(CheckError {
                file: f.name.clone(),
                line: 0,
                reason: format!("same module name as {other} (KRL ignores case)"),
            });
            break;
        }
        if ext == "dat" {
            dat_files.push((f, stem));
        } else {
            globals.insert(upper(stem));
        }
    }
    let checked: Vec<Result<Scope, CheckError>> = dat_files
        .par_iter()
        .map(|&(f, stem)| check_dat(f, stem))
        .collect();
    let mut dats: HashMap<String, Scope> = HashMap::with_capacity(checked.len());
    for (r, (_, stem)) in checked.into_iter().zip(&dat_files) {
        match r {
            Ok(scope) => {
                dats.insert(upper(stem), scope);
            }
            // Every data list checked comes before a bad name: its error comes first.
            Err(e) => return Err(e),
        }
    }
    if let Some(e) = name_error {
        return Err(e);
    }
    let empty = Scope::default();
    let results: Vec<Result<(), CheckError>> = files
        .par_iter()
        .map(|f| {
            let Some((stem, ext)) = f.name.rsplit_once('.') else {
                return Ok(());
            };
            if !ext.eq_ignore_ascii_case("src") {
                return Ok(());
            }
            let dat = dats.get(&upper(stem)).unwrap_or(&empty);
            check_src(f, stem, dat, &globals)
        })
        .collect();
    results.into_iter().collect()
}
