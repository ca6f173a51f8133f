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
    let mut lx = Lexer {
        file,
        text,
        b,
        out: Vec::with_capacity(text.len() / 2 + 2),
        i: 0,
        line: 1,
    };
    let mut at_line_start = true;
    while lx.i < b.len() {
        let c = b[lx.i];
        match c {
            b'\n' => {
                lx.newline();
                lx.line += 1;
                lx.i += 1;
                at_line_start = true;
                continue;
            }
            b'\r' | b' ' | b'\t' | 0x0c => {
                lx.i += 1;
                continue;
            }
            b';' => {
                lx.skip_to_line_end();
                continue;
            }
            b'&' if at_line_start => {
                lx.skip_to_line_end();
                continue;
            }
            _ => {}
        }
        at_line_start = false;
        if c.is_ascii_alphabetic() || c == b'_' || c == b'$' {
            lx.ident();
        } else if c.is_ascii_digit()
            || (c == b'.' && b.get(lx.i + 1).is_some_and(u8::is_ascii_digit))
        {
            lx.number()?;
        } else if c == b'"' {
            lx.string()?;
        } else if c == b'\'' {
            lx.radix_literal()?;
        } else if c == b'#' {
            lx.enum_literal()?;
        } else {
            lx.punct()?;
        }
    }
    lx.newline();
    let line = lx.line;
    let mut out = lx.out;
    out.push(Token {
        tok: Tok::Eof,
        line,
    });
    Ok(out)
}

/// The lexer's state: the text, the position in it, the current line and the tokens so far.
struct Lexer<'a> {
    file: &'a Arc<str>,
    text: &'a str,
    b: &'a [u8],
    out: Vec<Token>,
    i: usize,
    line: u32,
}

impl Lexer<'_> {
    /// A syntax error at `line`.
    fn err(&self, line: u32, m: String) -> Error {
        Error::new(ErrorKind::Syntax, self.file, line, m)
    }

    /// Push a [`Tok::Newline`] unless the list is empty or already ends with one.
    fn newline(&mut self) {
        if !matches!(
            self.out.last(),
            Some(Token {
                tok: Tok::Newline,
                ..
            }) | None
        ) {
            self.out.push(Token {
                tok: Tok::Newline,
                line: self.line,
            });
        }
    }

    /// Skip to the line end (not past it): a comment or a header line.
    fn skip_to_line_end(&mut self) {
        let b = self.b;
        while self.i < b.len() && b[self.i] != b'\n' {
            self.i += 1;
        }
    }

    /// Lex an identifier or keyword (upper-cased).
    fn ident(&mut self) {
        let (b, text) = (self.b, self.text);
        let start = self.i;
        let mut i = self.i;
        while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_' || b[i] == b'$') {
            i += 1;
        }
        self.i = i;
        self.out.push(Token {
            tok: Tok::Ident(text[start..i].to_ascii_uppercase()),
            line: self.line,
        });
    }

    /// Lex an integer or real number (`12`, `1.5`, `.5`, `1E-3`).
    fn number(&mut self) -> Result<()> {
        let (b, text, line) = (self.b, self.text, self.line);
        let mut i = self.i;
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
        self.i = i;
        if i < b.len() && (b[i].is_ascii_alphabetic() || b[i] == b'_') {
            return Err(self.err(line, format!("malformed number `{}`", &text[start..=i])));
        }
        let s = &text[start..i];
        let tok = if real {
            Tok::Real(
                s.parse()
                    .map_err(|_| self.err(line, format!("malformed number `{s}`")))?,
            )
        } else {
            Tok::Int(
                s.parse()
                    .map_err(|_| self.err(line, format!("integer `{s}` out of range")))?,
            )
        };
        self.out.push(Token { tok, line });
        Ok(())
    }

    /// Lex a string literal (closed on its line).
    fn string(&mut self) -> Result<()> {
        let (b, text, line) = (self.b, self.text, self.line);
        let start = self.i + 1;
        let mut i = self.i + 1;
        while i < b.len() && b[i] != b'"' && b[i] != b'\n' {
            i += 1;
        }
        self.i = i;
        if i >= b.len() || b[i] != b'"' {
            return Err(self.err(line, "string not closed on its line".into()));
        }
        self.out.push(Token {
            tok: Tok::Str(text[start..i].to_string()),
            line,
        });
        self.i = i + 1;
        Ok(())
    }

    /// Lex a `'B0101'` binary or `'H1F'` hexadecimal integer.
    fn radix_literal(&mut self) -> Result<()> {
        let (b, text, line) = (self.b, self.text, self.line);
        let start = self.i + 1;
        let mut i = self.i + 1;
        while i < b.len() && b[i] != b'\'' && b[i] != b'\n' {
            i += 1;
        }
        self.i = i;
        if i >= b.len() || b[i] != b'\'' {
            return Err(self.err(line, "`'` literal not closed on its line".into()));
        }
        let s = &text[start..i];
        self.i = i + 1;
        let (radix, digits) = match s.as_bytes().first() {
            Some(b'B' | b'b') => (2, &s[1..]),
            Some(b'H' | b'h') => (16, &s[1..]),
            _ => {
                return Err(self.err(line, format!("`'{s}'` is neither 'B...' nor 'H...'")));
            }
        };
        let v = i64::from_str_radix(digits, radix)
            .map_err(|_| self.err(line, format!("malformed literal `'{s}'`")))?;
        self.out.push(Token {
            tok: Tok::Int(v),
            line,
        });
        Ok(())
    }

    /// Lex an enum literal `#NAME` (upper-cased, without `#`).
    fn enum_literal(&mut self) -> Result<()> {
        let (b, text, line) = (self.b, self.text, self.line);
        let start = self.i + 1;
        let mut i = self.i + 1;
        while i < b.len() && (b[i].is_ascii_alphanumeric() || b[i] == b'_' || b[i] == b'$') {
            i += 1;
        }
        self.i = i;
        if i == start {
            return Err(self.err(line, "`#` not followed by an enum name".into()));
        }
        self.out.push(Token {
            tok: Tok::Enum(text[start..i].to_ascii_uppercase()),
            line,
        });
        Ok(())
    }

    /// Lex punctuation or an operator (longest first), or refuse the character.
    fn punct(&mut self) -> Result<()> {
        let rest = &self.text[self.i..];
        match PUNCTS.iter().find(|p| rest.starts_with(**p)) {
            Some(p) => {
                self.out.push(Token {
                    tok: Tok::Punct(p),
                    line: self.line,
                });
                self.i += p.len();
                Ok(())
            }
            None => {
                let ch = rest.chars().next().unwrap_or('?');
                Err(self.err(self.line, format!("unexpected character {ch:?}")))
            }
        }
    }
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
