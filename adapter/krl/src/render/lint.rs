//! The controller's formatting rules for the files reentry generates, checked on every
//! file before it is written (by the renderers; the tests run it on broken variants).
//! What a controller's loader checks — names, declarations, types, scopes, calls — is the
//! KRL loader's (`crate::Program`, strict), which `reentry krl` and `controller-files`
//! run on every generated file as well; this lint does not parse KRL.
//!
//! Checked, per `.src`/`.dat`/`.sub`: printable ASCII, CRLF line endings and a final CRLF;
//! the `&ACCESS`/`&REL`/`&PARAM`/`&COMMENT` header (first, in this order of appearance);
//! the first routine (`DEF`/`DEFFCT`) or the data list (`DEFDAT`) named as the file;
//! balanced `;FOLD`/`;ENDFOLD`; numbers without exponent, decimals always exactly three,
//! no `-0.000`. Per file set: module names that are KRL identifiers, unique ignoring case.

use super::KrlFile;
use super::names::ident_problem;
use super::num::is_fixed3;
use std::collections::HashMap;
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

fn is_ident_byte(b: u8) -> bool {
    b.is_ascii_alphanumeric() || b == b'_'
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

/// The numbers of a code line (no comment): no exponent, exactly three decimals, no
/// `-0.000`. Strings are skipped; a digit run that continues an identifier is part of it.
fn numbers(code: &str) -> Result<(), String> {
    let b = code.as_bytes();
    let mut i = 0;
    while i < b.len() {
        let c = b[i];
        if c == b'"' {
            let end = code[i + 1..]
                .find('"')
                .ok_or_else(|| "unterminated string".to_string())?;
            i += end + 2;
        } else if is_ident_byte(c) && !c.is_ascii_digit() || c == b'$' || c == b'#' {
            i += 1;
            while i < b.len() && is_ident_byte(b[i]) {
                i += 1;
            }
        } else if c.is_ascii_digit() || (c == b'.' && b.get(i + 1).is_some_and(u8::is_ascii_digit))
        {
            let start = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'.') {
                i += 1;
            }
            let n = &code[start..i];
            if n.bytes().any(|x| x == b'E' || x == b'e') {
                return Err(format!("number `{n}` has an exponent"));
            }
            if n.contains('.') && !is_fixed3(n) {
                return Err(format!("number `{n}` does not have exactly three decimals"));
            }
            if !n.contains('.') && !n.bytes().all(|x| x.is_ascii_digit()) {
                return Err(format!("malformed number `{n}`"));
            }
            if n.contains('.')
                && n.bytes().all(|x| x == b'0' || x == b'.')
                && code[..start].trim_end().ends_with('-')
            {
                return Err("`-0.000` (negative zero)".into());
            }
        } else {
            i += 1;
        }
    }
    Ok(())
}

/// The name the first `DEF`/`DEFFCT`/`DEFDAT` of a code line declares, if it is one.
fn module_keyword(code: &str) -> Option<(&'static str, &str)> {
    let mut words = code.split_whitespace();
    let mut w = words.next()?;
    if w.eq_ignore_ascii_case("GLOBAL") {
        w = words.next()?;
    }
    let kw = ["DEF", "DEFFCT", "DEFDAT"]
        .into_iter()
        .find(|k| w.eq_ignore_ascii_case(k))?;
    let mut name = words.next()?;
    if kw == "DEFFCT" {
        name = words.next()?; // the return type comes first
    }
    Some((kw, name.split('(').next().unwrap_or(name)))
}

/// Check one module file named `stem`.`ext`.
fn check_file(f: &KrlFile, stem: &str, ext: &str) -> Result<(), CheckError> {
    let lines = crlf_lines(f)?;
    let start = header(f, &lines)?;
    let err = |line: usize, reason: String| CheckError {
        file: f.name.clone(),
        line,
        reason,
    };
    let mut named = false;
    let mut folds = 0usize;
    for (n, l) in lines.iter().enumerate().skip(start) {
        let ln = n + 1;
        let (code, comment) = split_comment(l);
        if let Some(c) = comment
            && code.trim().is_empty()
        {
            let word = c
                .trim_start_matches(';')
                .split([' ', '('])
                .next()
                .unwrap_or("");
            if word.eq_ignore_ascii_case("FOLD") {
                folds += 1;
            } else if word.eq_ignore_ascii_case("ENDFOLD") {
                folds = folds
                    .checked_sub(1)
                    .ok_or_else(|| err(ln, "`;ENDFOLD` without `;FOLD`".into()))?;
            }
        }
        numbers(code).map_err(|e| err(ln, e))?;
        if !named && !code.trim().is_empty() {
            let want = if ext == "dat" { "DEFDAT" } else { "DEF" };
            match module_keyword(code) {
                Some((kw, name))
                    if name.eq_ignore_ascii_case(stem)
                        && (kw == want || (want == "DEF" && kw == "DEFFCT")) => {}
                _ => {
                    let what = match ext {
                        "dat" => format!("expected `DEFDAT {stem}` (named as the file)"),
                        _ => format!(
                            "the first routine must be `DEF {stem} ( )` (named as the file)"
                        ),
                    };
                    return Err(err(ln, what));
                }
            }
            named = true;
        }
    }
    if folds > 0 {
        return Err(err(lines.len(), format!("{folds} `;FOLD` not closed")));
    }
    if !named {
        return Err(err(lines.len(), format!("no module `{stem}` in the file")));
    }
    Ok(())
}

/// Check a set of generated files: every `.src`/`.dat`/`.sub` on its own, and the module
/// names of the set; other files are ignored. The first problem in file order.
pub fn check_files(files: &[KrlFile]) -> Result<(), CheckError> {
    let mut stems: HashMap<String, &str> = HashMap::new();
    for f in files {
        let Some((stem, ext)) = f.name.rsplit_once('.') else {
            continue;
        };
        let ext = ext.to_ascii_lowercase();
        if !matches!(ext.as_str(), "src" | "dat" | "sub") {
            continue;
        }
        if let Some(p) = ident_problem(stem) {
            return Err(CheckError {
                file: f.name.clone(),
                line: 0,
                reason: format!("module name `{stem}` {p}"),
            });
        }
        let key = format!("{}.{ext}", stem.to_ascii_uppercase());
        if let Some(other) = stems.insert(key, &f.name) {
            return Err(CheckError {
                file: f.name.clone(),
                line: 0,
                reason: format!("same module name as {other} (KRL ignores case)"),
            });
        }
        check_file(f, stem, &ext)?;
    }
    Ok(())
}
