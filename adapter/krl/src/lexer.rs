//! KRL lexer: turns one source file into tokens with line numbers.
//!
//! Handles LF and CRLF line endings, a leading UTF-8 byte order mark, `;` comments (which include `;FOLD`/`;ENDFOLD`),
//! `&ACCESS`/`&REL`/`&PARAM`/`&COMMENT` header lines (skipped), identifiers (which may
//! start with `$`), numbers (`12`, `1.5`, `.5`, `1E-3`, `'B1010'`, `'H1F'`), strings,
//! enum literals (`#NAME`) and operators. Identifiers and keywords are upper-cased here:
//! KRL ignores case. It does not know keywords or grammar (the parser does).

use crate::error::{Error, ErrorKind, Result};
use std::sync::Arc;

/// One token.
#[derive(Debug, Clone, PartialEq)]
pub enum Tok {
    /// An identifier or keyword, upper-cased.
    Ident(String),
    /// An integer literal.
    Int(i64),
    /// A real literal.
    Real(f64),
    /// A string literal (without quotes).
    Str(String),
    /// An enum literal `#NAME` (name upper-cased, without `#`).
    Enum(String),
    /// Punctuation or operator: `( ) [ ] { } , : . = == <> < <= > >= + - * /`.
    Punct(&'static str),
    /// End of a line (statements end at line ends).
    Newline,
    /// End of the file.
    Eof,
}

impl std::fmt::Display for Tok {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Tok::Ident(s) => write!(f, "`{s}`"),
            Tok::Int(i) => write!(f, "`{i}`"),
            Tok::Real(r) => write!(f, "`{r}`"),
            Tok::Str(s) => write!(f, "\"{s}\""),
            Tok::Enum(s) => write!(f, "`#{s}`"),
            Tok::Punct(p) => write!(f, "`{p}`"),
            Tok::Newline => f.write_str("end of line"),
            Tok::Eof => f.write_str("end of file"),
        }
    }
}

/// A token and the line it starts on.
#[derive(Debug, Clone, PartialEq)]
pub struct Token {
    /// The token.
    pub tok: Tok,
    /// 1-based line.
    pub line: u32,
}

const PUNCTS: [&str; 20] = [
    "==", "<>", "<=", ">=", "(", ")", "[", "]", "{", "}", ",", ":", ".", "=", "<", ">", "+", "-",
    "*", "/",
];

/// Split `text` (the contents of `file`) into tokens. Consecutive line ends collapse into
/// one [`Tok::Newline`]; the list ends with [`Tok::Eof`].
pub fn lex(file: &Arc<str>, text: &str) -> Result<Vec<Token>> {
    // A UTF-8 byte order mark (editors on the controller's Windows write one) is not text.
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let b = text.as_bytes();
    // A data list line of aggregates has a token per 2.5-3 characters (`{X 3497.394,Y
    // -444.100,...}`): room for one per 2 up front, so the list is never copied to grow
    // (capacity not written to is not touched, so the estimate costs no memory).
    let mut out: Vec<Token> = Vec::with_capacity(text.len() / 2 + 2);
    let mut i = 0usize;
    let mut line = 1u32;
    let mut at_line_start = true;
    let err = |line: u32, m: String| Error::new(ErrorKind::Syntax, file, line, m);
    let newline = |out: &mut Vec<Token>, line: u32| {
        if !matches!(
            out.last(),
            Some(Token {
                tok: Tok::Newline,
                ..
            }) | None
        ) {
            out.push(Token {
                tok: Tok::Newline,
                line,
            });
        }
    };
    while i < b.len() {
        let c = b[i];
        match c {
            b'\n' => {
                newline(&mut out, line);
                line += 1;
                i += 1;
                at_line_start = true;
                continue;
            }
            b'\r' | b' ' | b'\t' | 0x0c => {
                i += 1;
                continue;
            }
            b';' => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            b'&' if at_line_start => {
                while i < b.len() && b[i] != b'\n' {
                    i += 1;
                }
                continue;
            }
            _ => {}
        }
        at_line_start = false;
        if c.is_ascii_alphabetic() || c == b'_' || c == b'$' {
            let start = i;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_' || b[i] == b'$') {
                i += 1;
            }
            out.push(Token {
                tok: Tok::Ident(text[start..i].to_ascii_uppercase()),
                line,
            });
        } else if c.is_ascii_digit() || (c == b'.' && b.get(i + 1).is_some_and(u8::is_ascii_digit))
        {
            let start = i;
            while i < b.len() && b[i].is_ascii_digit() {
                i += 1;
            }
            let mut real = false;
            if i < b.len()
                && b[i] == b'.'
                && b.get(i + 1)
                    .is_none_or(|d| !d.is_ascii_alphabetic() || matches!(d, b'e' | b'E'))
            {
                real = true;
                i += 1;
                while i < b.len() && b[i].is_ascii_digit() {
                    i += 1;
                }
            }
            if i < b.len() && (b[i] == b'e' || b[i] == b'E') {
                let mut j = i + 1;
                if j < b.len() && (b[j] == b'+' || b[j] == b'-') {
                    j += 1;
                }
                if j < b.len() && b[j].is_ascii_digit() {
                    real = true;
                    i = j;
                    while i < b.len() && b[i].is_ascii_digit() {
                        i += 1;
                    }
                }
            }
            if i < b.len() && (b[i].is_ascii_alphabetic() || b[i] == b'_') {
                return Err(err(
                    line,
                    format!("malformed number `{}`", &text[start..=i]),
                ));
            }
            let s = &text[start..i];
            let tok = if real {
                Tok::Real(
                    s.parse()
                        .map_err(|_| err(line, format!("malformed number `{s}`")))?,
                )
            } else {
                Tok::Int(
                    s.parse()
                        .map_err(|_| err(line, format!("integer `{s}` out of range")))?,
                )
            };
            out.push(Token { tok, line });
        } else if c == b'"' {
            let start = i + 1;
            i += 1;
            while i < b.len() && b[i] != b'"' && b[i] != b'\n' {
                i += 1;
            }
            if i >= b.len() || b[i] != b'"' {
                return Err(err(line, "string not closed on its line".into()));
            }
            out.push(Token {
                tok: Tok::Str(text[start..i].to_string()),
                line,
            });
            i += 1;
        } else if c == b'\'' {
            // 'B0101' binary or 'H1F' hexadecimal integer.
            let start = i + 1;
            i += 1;
            while i < b.len() && b[i] != b'\'' && b[i] != b'\n' {
                i += 1;
            }
            if i >= b.len() || b[i] != b'\'' {
                return Err(err(line, "`'` literal not closed on its line".into()));
            }
            let s = &text[start..i];
            i += 1;
            let (radix, digits) = match s.as_bytes().first() {
                Some(b'B' | b'b') => (2, &s[1..]),
                Some(b'H' | b'h') => (16, &s[1..]),
                _ => return Err(err(line, format!("`'{s}'` is neither 'B...' nor 'H...'"))),
            };
            let v = i64::from_str_radix(digits, radix)
                .map_err(|_| err(line, format!("malformed literal `'{s}'`")))?;
            out.push(Token {
                tok: Tok::Int(v),
                line,
            });
        } else if c == b'#' {
            let start = i + 1;
            i += 1;
            while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_' || b[i] == b'$') {
                i += 1;
            }
            if i == start {
                return Err(err(line, "`#` not followed by an enum name".into()));
            }
            out.push(Token {
                tok: Tok::Enum(text[start..i].to_ascii_uppercase()),
                line,
            });
        } else {
            let rest = &text[i..];
            match PUNCTS.iter().find(|p| rest.starts_with(**p)) {
                Some(p) => {
                    out.push(Token {
                        tok: Tok::Punct(p),
                        line,
                    });
                    i += p.len();
                }
                None => {
                    let ch = rest.chars().next().unwrap_or('?');
                    return Err(err(line, format!("unexpected character {ch:?}")));
                }
            }
        }
    }
    newline(&mut out, line);
    out.push(Token {
        tok: Tok::Eof,
        line,
    });
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn toks(s: &str) -> Vec<Tok> {
        lex(&Arc::from("t.src"), s)
            .unwrap()
            .into_iter()
            .map(|t| t.tok)
            .collect()
    }

    #[test]
    fn header_comments_crlf_and_case() {
        let t = toks(
            "&ACCESS RVP\r\n&REL 1\r\nDef Main( ) ; comment\r\n;FOLD x\r\n  $out[1]=true\r\nEND",
        );
        assert_eq!(
            t,
            vec![
                Tok::Ident("DEF".into()),
                Tok::Ident("MAIN".into()),
                Tok::Punct("("),
                Tok::Punct(")"),
                Tok::Newline,
                Tok::Ident("$OUT".into()),
                Tok::Punct("["),
                Tok::Int(1),
                Tok::Punct("]"),
                Tok::Punct("="),
                Tok::Ident("TRUE".into()),
                Tok::Newline,
                Tok::Ident("END".into()),
                Tok::Newline,
                Tok::Eof
            ]
        );
    }

    #[test]
    fn numbers_and_literals() {
        assert_eq!(
            toks("1 1.5 .5 2E3 -0.00000 'B101' 'H1F' #base \"a b\" <> >= 3.E1"),
            vec![
                Tok::Int(1),
                Tok::Real(1.5),
                Tok::Real(0.5),
                Tok::Real(2000.0),
                Tok::Punct("-"),
                Tok::Real(0.0),
                Tok::Int(5),
                Tok::Int(31),
                Tok::Enum("BASE".into()),
                Tok::Str("a b".into()),
                Tok::Punct("<>"),
                Tok::Punct(">="),
                Tok::Real(30.0),
                Tok::Newline,
                Tok::Eof
            ]
        );
    }

    #[test]
    fn line_numbers_and_errors() {
        let f: Arc<str> = Arc::from("x.src");
        let t = lex(&f, "A\n\n\nB").unwrap();
        assert_eq!(t[2].line, 4);
        let e = lex(&f, "A\nB = \"open\n").unwrap_err();
        assert_eq!(e.location.line, 2);
        assert_eq!(
            e.to_string(),
            "x.src:2: syntax error: string not closed on its line"
        );
        assert!(lex(&f, "A = 3x").is_err());
        assert!(lex(&f, "A = ?").is_err());
    }
}
