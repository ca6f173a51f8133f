//! KRL parser: tokens of one file into an [`crate::ast::File`].
//!
//! Grammar covered: `DEF`/`END`, `GLOBAL DEF`, `DEFFCT`/`ENDFCT` (array return types),
//! `DEFDAT`/`ENDDAT` (`PUBLIC`), declarations with or without `DECL` (`GLOBAL`, `CONST`),
//! `SIGNAL`, `STRUC`, `ENUM`, `EXT`/`EXTFCT`, assignments, calls (omitted arguments
//! `f(a,,b)`), `IF`, `SWITCH`, `FOR`, `LOOP`, `WHILE`, `REPEAT`, `EXIT`, `GOTO` and labels,
//! `WAIT FOR`, `WAIT SEC`, `HALT`, `CONTINUE`, `RETURN`, `PTP`/`LIN`/`CIRC` (`CA`),
//! `PTP_REL`/`LIN_REL` (`#BASE`/`#TOOL`), `SPTP`/`SLIN`/`SCIRC`/`SPL`, `SPLINE`/
//! `PTP_SPLINE ... ENDSPLINE`, `WITH`, `C_PTP`/`C_DIS`/`C_VEL`/`C_ORI`/`C_SPL`, `BRAKE`,
//! `TRIGGER WHEN DISTANCE|PATH`, `ON_ERROR_PROCEED`, `CONFIRM`, `RESUME`,
//! `INTERRUPT DECL/ON/OFF`, partial indices `NAME[i,]`, and expressions
//! with KRL's operator priorities (from highest): the geometric operator `:`;
//! `NOT`/`B_NOT`/unary `-`; `*` `/`; `+` `-`; `AND`/`B_AND`; `EXOR`/`B_EXOR`; `OR`/`B_OR`;
//! comparisons. Comparisons bind *weakest*, as on the controller, so
//! `A > 1 AND B < 2` means `A > (1 AND B) < 2` and is refused by the checker: write
//! `(A > 1) AND (B < 2)`.
//!
//! It resolves no names and checks no types (see [`crate::check`]). Statements it knows
//! but this interpreter does not run (`ANIN`, `ANOUT`, `CIRC_REL`, `IMPORT`) are refused
//! with a message saying so.

use crate::ast::*;
use crate::error::{Error, ErrorKind, Result};
use crate::lexer::{Tok, Token, lex};
use std::sync::Arc;

/// Words that cannot be used as names.
pub const KEYWORDS: &[&str] = &[
    "AND",
    "ANIN",
    "ANOUT",
    "BRAKE",
    "B_AND",
    "B_EXOR",
    "B_NOT",
    "B_OR",
    "CASE",
    "CIRC",
    "CIRC_REL",
    "CONST",
    "CONTINUE",
    "C_DIS",
    "C_ORI",
    "C_PTP",
    "C_SPL",
    "C_VEL",
    "DECL",
    "DEF",
    "DEFAULT",
    "DEFDAT",
    "DEFFCT",
    "DELAY",
    "DO",
    "ELSE",
    "END",
    "ENDDAT",
    "ENDFCT",
    "ENDFOR",
    "ENDIF",
    "ENDLOOP",
    "ENDSPLINE",
    "ENDSWITCH",
    "ENDWHILE",
    "ENUM",
    "EXIT",
    "EXOR",
    "EXT",
    "EXTFCT",
    "FALSE",
    "FOR",
    "GLOBAL",
    "GOTO",
    "HALT",
    "IF",
    "IMPORT",
    "INTERRUPT",
    "LIN",
    "LIN_REL",
    "LOOP",
    "NOT",
    "OR",
    "PRIO",
    "PTP",
    "PTP_REL",
    "PTP_SPLINE",
    "PUBLIC",
    "REPEAT",
    "RESUME",
    "RETURN",
    "SCIRC",
    "SIGNAL",
    "SLIN",
    "SPL",
    "SPLINE",
    "SPTP",
    "STEP",
    "STRUC",
    "SWITCH",
    "THEN",
    "TO",
    "TRIGGER",
    "TRUE",
    "UNTIL",
    "WAIT",
    "WHEN",
    "WHILE",
    "WITH",
];

/// Is `s` (upper-case) a reserved word?
///
/// Most identifiers of a generated program are longer than any keyword (`XA_H000001`,
/// `DRILL_CYCLE`) or differ in the first byte, so the length and first byte are looked at
/// before any string comparison (a binary search of the list compared strings for every
/// identifier: ≈ 7 % of loading the 100 000-hole set, `docs/performance.md`).
pub fn is_keyword(s: &str) -> bool {
    let b = s.as_bytes();
    if !(2..=10).contains(&b.len()) || !b[0].is_ascii_uppercase() {
        return false;
    }
    // First letters of the keywords: no keyword starts with J, K, M, Q, V, X, Y or Z.
    if matches!(b[0], b'J' | b'K' | b'M' | b'Q' | b'V' | b'X' | b'Y' | b'Z') {
        return false;
    }
    KEYWORDS.binary_search(&s).is_ok()
}

const UNSUPPORTED: &[&str] = &["ANIN", "ANOUT", "CIRC_REL", "IMPORT"];

/// Words that close a block (or start its next part): out of place where a statement starts.
const BLOCK_ENDS: &[&str] = &[
    "END",
    "ENDFCT",
    "ENDIF",
    "ENDFOR",
    "ENDLOOP",
    "ENDWHILE",
    "ENDSWITCH",
    "UNTIL",
    "ELSE",
    "CASE",
    "DEFAULT",
    "ENDDAT",
];

struct Parser<'a> {
    toks: &'a [Token],
    pos: usize,
    file: &'a Arc<str>,
}

/// Parse the text of one `.src` or `.dat` file.
pub fn parse(file: &Arc<str>, text: &str) -> Result<File> {
    let toks = lex(file, text)?;
    let mut p = Parser {
        toks: &toks,
        pos: 0,
        file,
    };
    p.file_()
}

/// Parse a single expression (for a host's queries, e.g. `$POS_ACT.X`).
pub fn parse_expr(file: &Arc<str>, text: &str) -> Result<Expr> {
    let toks = lex(file, text)?;
    let mut p = Parser {
        toks: &toks,
        pos: 0,
        file,
    };
    p.skip_newlines();
    let e = p.expr()?;
    p.skip_newlines();
    if !matches!(p.peek(), Tok::Eof) {
        return Err(p.unexpected("end of the expression"));
    }
    Ok(e)
}

impl<'a> Parser<'a> {
    fn peek(&self) -> &'a Tok {
        &self.toks[self.pos.min(self.toks.len() - 1)].tok
    }
    fn peek_at(&self, k: usize) -> &'a Tok {
        &self.toks[(self.pos + k).min(self.toks.len() - 1)].tok
    }
    fn line(&self) -> u32 {
        self.toks[self.pos.min(self.toks.len() - 1)].line
    }
    /// The current token (borrowed from the token list, not copied) and advance.
    fn bump(&mut self) -> &'a Tok {
        let t = self.peek();
        if self.pos < self.toks.len() - 1 {
            self.pos += 1;
        }
        t
    }
    fn err(&self, msg: impl Into<String>) -> Error {
        Error::new(ErrorKind::Syntax, self.file, self.line(), msg)
    }
    fn unexpected(&self, wanted: &str) -> Error {
        self.err(format!("expected {wanted}, found {}", self.peek()))
    }
    fn is_kw(&self, kw: &str) -> bool {
        matches!(self.peek(), Tok::Ident(s) if s == kw)
    }
    fn is_kw_at(&self, k: usize, kw: &str) -> bool {
        matches!(self.peek_at(k), Tok::Ident(s) if s == kw)
    }
    fn eat_kw(&mut self, kw: &str) -> bool {
        if self.is_kw(kw) {
            self.bump();
            true
        } else {
            false
        }
    }
    fn expect_kw(&mut self, kw: &str) -> Result<()> {
        if self.eat_kw(kw) {
            Ok(())
        } else {
            Err(self.unexpected(&format!("`{kw}`")))
        }
    }
    fn is_punct(&self, p: &str) -> bool {
        matches!(self.peek(), Tok::Punct(q) if *q == p)
    }
    fn eat_punct(&mut self, p: &str) -> bool {
        if self.is_punct(p) {
            self.bump();
            true
        } else {
            false
        }
    }
    fn expect_punct(&mut self, p: &str) -> Result<()> {
        if self.eat_punct(p) {
            Ok(())
        } else {
            Err(self.unexpected(&format!("`{p}`")))
        }
    }
    fn skip_newlines(&mut self) {
        while matches!(self.peek(), Tok::Newline) {
            self.bump();
        }
    }
    fn end_of_line(&mut self) -> Result<()> {
        match self.peek() {
            Tok::Newline => {
                self.skip_newlines();
                Ok(())
            }
            Tok::Eof => Ok(()),
            _ => Err(self.unexpected("end of line")),
        }
    }
    fn ident(&mut self, what: &str) -> Result<String> {
        match self.peek() {
            Tok::Ident(s) if !is_keyword(s) => {
                let s = s.clone();
                self.bump();
                Ok(s)
            }
            _ => Err(self.unexpected(what)),
        }
    }

    fn file_(&mut self) -> Result<File> {
        let mut f = File::default();
        self.skip_newlines();
        loop {
            match self.peek() {
                Tok::Eof => break,
                Tok::Ident(s) if s == "DEFDAT" => {
                    if f.data.is_some() {
                        return Err(self.err("a file holds one DEFDAT"));
                    }
                    if !f.routines.is_empty() {
                        return Err(self.err("DEFDAT in a file with routines"));
                    }
                    f.data = Some(self.datalist()?);
                }
                Tok::Ident(s) if s == "DEF" || s == "DEFFCT" || s == "GLOBAL" => {
                    if f.data.is_some() {
                        return Err(self.err("routine in a data list file"));
                    }
                    let r = self.routine()?;
                    f.routines.push(r);
                }
                Tok::Ident(s) if s == "EXT" || s == "EXTFCT" => {
                    let e = self.ext()?;
                    f.exts.push(e);
                }
                _ => return Err(self.unexpected("DEF, DEFFCT or DEFDAT")),
            }
        }
        Ok(f)
    }

    fn datalist(&mut self) -> Result<DataList> {
        let line = self.line();
        self.expect_kw("DEFDAT")?;
        let name = self.ident("a data list name")?;
        let public = self.eat_kw("PUBLIC");
        self.end_of_line()?;
        let mut d = DataList {
            name,
            public,
            decls: vec![],
            types: vec![],
            signals: vec![],
            inits: vec![],
            exts: vec![],
            line,
        };
        loop {
            match self.peek() {
                Tok::Eof => return Err(self.err("ENDDAT missing")),
                Tok::Ident(s) if s == "ENDDAT" => {
                    self.bump();
                    self.end_of_line()?;
                    break;
                }
                _ => {}
            }
            if self.is_kw("EXT") || self.is_kw("EXTFCT") {
                d.exts.push(self.ext()?);
            } else if let Some(sg) = self.signal()? {
                d.signals.push(sg);
            } else if let Some(t) = self.type_decl()? {
                d.types.push(t);
            } else if self.looks_like_decl() {
                d.decls.push(self.decl()?);
            } else {
                let line = self.line();
                let target = self.postfix()?;
                self.expect_punct("=")?;
                let value = self.expr()?;
                self.end_of_line()?;
                d.inits.push((target, value, line));
            }
        }
        Ok(d)
    }

    fn ext(&mut self) -> Result<(String, u32)> {
        let line = self.line();
        let fct = self.is_kw("EXTFCT");
        self.bump();
        if fct {
            self.ident("a return type")?;
        }
        let name = self.ident("a routine name")?;
        // The parameter list of an EXT declaration: `(TYPE :IN, TYPE[] :OUT)`.
        self.expect_punct("(")?;
        let mut depth = 1;
        while depth > 0 {
            match self.bump() {
                Tok::Punct("(") => depth += 1,
                Tok::Punct(")") => depth -= 1,
                Tok::Newline | Tok::Eof => return Err(self.err("`)` missing in EXT")),
                _ => {}
            }
        }
        self.end_of_line()?;
        Ok((name, line))
    }

    /// `[GLOBAL] SIGNAL NAME $IN[n] [TO $IN[m]]` (or `$OUT`), `SIGNAL NAME $ANOUT[n]` (an
    /// analog output channel, as every `$config.dat` names `CHANNEL_1..32`), or nothing.
    fn signal(&mut self) -> Result<Option<SignalDecl>> {
        let k = usize::from(self.is_kw("GLOBAL"));
        if !self.is_kw_at(k, "SIGNAL") {
            return Ok(None);
        }
        let line = self.line();
        let global = k == 1;
        self.pos += k + 1;
        let name = self.ident("a signal name")?;
        let (io, from) = self.signal_bit()?;
        let to = if io == "$ANOUT" {
            if self.is_kw("TO") {
                return Err(self.err(format!(
                    "SIGNAL `{name}`: an analog SIGNAL names one $ANOUT channel (no TO)"
                )));
            }
            from
        } else if self.eat_kw("TO") {
            let (io2, to) = self.signal_bit()?;
            if io2 != io {
                return Err(self.err(format!("SIGNAL `{name}` mixes {io} and {io2}")));
            }
            to
        } else {
            from
        };
        if to < from || to - from >= 32 {
            return Err(self.err(format!(
                "SIGNAL `{name}`: {io}[{from}] TO {io}[{to}] is not 1..32 ascending bits"
            )));
        }
        self.end_of_line()?;
        Ok(Some(SignalDecl {
            name,
            global,
            io,
            from,
            to,
            line,
        }))
    }

    /// `$IN[n]`, `$OUT[n]` or `$ANOUT[n]` of a SIGNAL declaration.
    fn signal_bit(&mut self) -> Result<(String, i64)> {
        let io = match self.peek() {
            Tok::Ident(s) if s == "$IN" || s == "$OUT" || s == "$ANOUT" => s.clone(),
            _ => return Err(self.unexpected("$IN[n], $OUT[n] or $ANOUT[n]")),
        };
        self.bump();
        self.expect_punct("[")?;
        let n = match self.bump() {
            Tok::Int(n) if *n >= 1 => *n,
            _ => {
                self.pos -= 1;
                return Err(self.unexpected("a signal number"));
            }
        };
        self.expect_punct("]")?;
        Ok((io, n))
    }

    /// `STRUC` or `ENUM` (optionally `GLOBAL`), or nothing.
    fn type_decl(&mut self) -> Result<Option<TypeDecl>> {
        let k = usize::from(self.is_kw("GLOBAL"));
        let line = self.line();
        if self.is_kw_at(k, "STRUC") {
            self.pos += k + 1;
            let name = self.ident("a STRUC name")?;
            let mut fields = vec![];
            let mut ty = self.type_name()?;
            loop {
                let fname = self.ident("a component name")?;
                let dims = self.dims()?;
                fields.push((ty.clone(), fname, dims));
                if !self.eat_punct(",") {
                    break;
                }
                if matches!(self.peek(), Tok::Ident(_)) && matches!(self.peek_at(1), Tok::Ident(_))
                {
                    ty = self.type_name()?;
                }
            }
            self.end_of_line()?;
            return Ok(Some(TypeDecl::Struc { name, fields, line }));
        }
        if self.is_kw_at(k, "ENUM") {
            self.pos += k + 1;
            let name = self.ident("an ENUM name")?;
            let mut values = vec![self.ident("an enum value")?];
            while self.eat_punct(",") {
                values.push(self.ident("an enum value")?);
            }
            self.end_of_line()?;
            return Ok(Some(TypeDecl::Enum { name, values, line }));
        }
        Ok(None)
    }

    fn type_name(&mut self) -> Result<TypeName> {
        let line = self.line();
        let name = self.ident("a type name")?;
        Ok(TypeName { name, line })
    }

    fn looks_like_decl(&self) -> bool {
        if self.is_kw("DECL") {
            return true;
        }
        let mut k = 0;
        while self.is_kw_at(k, "GLOBAL") || self.is_kw_at(k, "CONST") {
            k += 1;
        }
        matches!((self.peek_at(k), self.peek_at(k + 1)),
            (Tok::Ident(a), Tok::Ident(b)) if !is_keyword(a) && !is_keyword(b))
    }

    fn dims(&mut self) -> Result<Option<Vec<usize>>> {
        if !self.eat_punct("[") {
            return Ok(None);
        }
        let mut dims = vec![];
        if self.eat_punct("]") {
            return Ok(Some(vec![0]));
        }
        loop {
            match self.bump() {
                Tok::Int(n) if *n > 0 => dims.push(*n as usize),
                _ => {
                    self.pos -= 1;
                    return Err(self.unexpected("a positive array size"));
                }
            }
            if self.eat_punct("]") {
                break;
            }
            self.expect_punct(",")?;
        }
        if dims.len() > 3 {
            return Err(self.err("arrays have at most 3 dimensions"));
        }
        Ok(Some(dims))
    }

    fn decl(&mut self) -> Result<Decl> {
        let line = self.line();
        self.eat_kw("DECL");
        let mut global = false;
        let mut constant = false;
        loop {
            if self.eat_kw("GLOBAL") {
                global = true;
            } else if self.eat_kw("CONST") {
                constant = true;
            } else {
                break;
            }
        }
        let ty = self.type_name()?;
        let mut items = vec![];
        loop {
            let line = self.line();
            let name = self.ident("a variable name")?;
            let dims = self.dims()?;
            let init = if self.eat_punct("=") {
                Some(self.expr()?)
            } else {
                None
            };
            items.push(DeclItem {
                name,
                dims,
                init,
                line,
            });
            if !self.eat_punct(",") {
                break;
            }
        }
        self.end_of_line()?;
        Ok(Decl {
            global,
            constant,
            ty,
            items,
            line,
        })
    }

    fn routine(&mut self) -> Result<Routine> {
        let line = self.line();
        let global = self.eat_kw("GLOBAL");
        let fct = if self.eat_kw("DEF") {
            false
        } else if self.eat_kw("DEFFCT") {
            true
        } else {
            return Err(self.unexpected("DEF or DEFFCT"));
        };
        let ret = if fct {
            let t = self.type_name()?;
            Some((t, self.dims()?))
        } else {
            None
        };
        let name = self.ident("a routine name")?;
        self.expect_punct("(")?;
        let mut params = vec![];
        if !self.eat_punct(")") {
            loop {
                let line = self.line();
                let pname = self.ident("a parameter name")?;
                let array = if self.eat_punct("[") {
                    self.expect_punct("]")?;
                    true
                } else {
                    false
                };
                let mode = if self.eat_punct(":") {
                    if self.eat_kw("IN") {
                        Mode::In
                    } else if self.eat_kw("OUT") {
                        Mode::Out
                    } else {
                        return Err(self.unexpected("IN or OUT"));
                    }
                } else {
                    Mode::Out
                };
                params.push(Param {
                    name: pname,
                    array,
                    mode,
                    line,
                });
                if self.eat_punct(")") {
                    break;
                }
                self.expect_punct(",")?;
            }
        }
        self.end_of_line()?;
        let mut decls = vec![];
        let mut types = vec![];
        let mut signals = vec![];
        loop {
            if self.is_kw("EXT") || self.is_kw("EXTFCT") {
                self.ext()?;
            } else if let Some(sg) = self.signal()? {
                signals.push(sg);
            } else if let Some(t) = self.type_decl()? {
                types.push(t);
            } else if self.looks_like_decl() && !self.is_interrupt_decl() {
                decls.push(self.decl()?);
            } else {
                break;
            }
        }
        let end = if fct { "ENDFCT" } else { "END" };
        let body = self.block(&[end])?;
        let end_line = self.line();
        if !self.eat_kw(end) {
            return Err(self.err(format!("{end} missing for {name}")));
        }
        self.end_of_line()?;
        Ok(Routine {
            name,
            global,
            ret,
            params,
            decls,
            types,
            signals,
            body,
            line,
            end_line,
        })
    }

    fn is_interrupt_decl(&self) -> bool {
        (self.is_kw("GLOBAL") && self.is_kw_at(1, "INTERRUPT")) || self.is_kw("INTERRUPT")
    }

    /// Statements up to (not including) a line starting with one of `ends`.
    fn block(&mut self, ends: &[&str]) -> Result<Vec<Stmt>> {
        let mut out = vec![];
        loop {
            self.skip_newlines();
            match self.peek() {
                Tok::Eof => {
                    return Err(self.err(format!("{} missing", ends.join(" or "))));
                }
                Tok::Ident(s) if ends.contains(&s.as_str()) => return Ok(out),
                _ => {}
            }
            out.push(self.stmt(ends)?);
        }
    }

    /// One statement (and its line end); `ends` are the words that close the enclosing block.
    fn stmt(&mut self, ends: &[&str]) -> Result<Stmt> {
        let line = self.line();
        let kw: &'a str = match self.peek() {
            Tok::Ident(s) => s.as_str(),
            _ => "",
        };
        let kind = if let Some(k) = self.stmt_extended(kw)? {
            k
        } else {
            match kw {
                "IF" => self.if_stmt()?,
                "SWITCH" => self.switch_stmt(line)?,
                "FOR" => self.for_stmt()?,
                "LOOP" => {
                    self.bump();
                    self.end_of_line()?;
                    let body = self.block(&["ENDLOOP"])?;
                    self.expect_kw("ENDLOOP")?;
                    StmtKind::Loop(body)
                }
                "WHILE" => {
                    self.bump();
                    let c = self.expr()?;
                    self.end_of_line()?;
                    let body = self.block(&["ENDWHILE"])?;
                    self.expect_kw("ENDWHILE")?;
                    StmtKind::While(Box::new(c), body)
                }
                "REPEAT" => {
                    self.bump();
                    self.end_of_line()?;
                    let body = self.block(&["UNTIL"])?;
                    self.expect_kw("UNTIL")?;
                    let c = self.expr()?;
                    StmtKind::Repeat(body, Box::new(c))
                }
                "EXIT" => {
                    self.bump();
                    StmtKind::Exit
                }
                "HALT" => {
                    self.bump();
                    StmtKind::Halt
                }
                "CONTINUE" => {
                    self.bump();
                    StmtKind::Continue
                }
                "RETURN" => {
                    self.bump();
                    if matches!(self.peek(), Tok::Newline | Tok::Eof) {
                        StmtKind::Return(None)
                    } else {
                        StmtKind::Return(Some(self.expr()?))
                    }
                }
                "WAIT" => {
                    self.bump();
                    if self.eat_kw("FOR") {
                        StmtKind::WaitFor(self.expr()?)
                    } else if self.eat_kw("SEC") {
                        StmtKind::WaitSec(self.expr()?)
                    } else {
                        return Err(self.unexpected("FOR or SEC after WAIT"));
                    }
                }
                "GLOBAL" | "INTERRUPT" => self.interrupt_stmt()?,
                k if UNSUPPORTED.contains(&k) => {
                    return Err(self.err(format!("`{k}` is not supported by this KRL interpreter")));
                }
                k if BLOCK_ENDS.contains(&k) || is_keyword(k) => {
                    return Err(self.misplaced_keyword(k, ends));
                }
                _ => self.assign_or_call()?,
            }
        };
        self.end_of_line()?;
        Ok(Stmt { kind, line })
    }

    /// `IF c THEN ... [ELSE ...] ENDIF`.
    fn if_stmt(&mut self) -> Result<StmtKind> {
        self.bump();
        let c = self.expr()?;
        self.expect_kw("THEN")?;
        self.end_of_line()?;
        let t = self.block(&["ELSE", "ENDIF"])?;
        let e = if self.eat_kw("ELSE") {
            self.end_of_line()?;
            self.block(&["ENDIF"])?
        } else {
            vec![]
        };
        self.expect_kw("ENDIF")?;
        Ok(StmtKind::If(Box::new(c), t, e))
    }

    /// `SWITCH e` with its `CASE`s and `DEFAULT` up to `ENDSWITCH`; `line`: the `SWITCH`'s.
    fn switch_stmt(&mut self, line: u32) -> Result<StmtKind> {
        self.bump();
        let e = self.expr()?;
        self.end_of_line()?;
        let mut cases = vec![];
        let mut default = None;
        loop {
            self.skip_newlines();
            let cline = self.line();
            if self.eat_kw("CASE") {
                if default.is_some() {
                    return Err(self.err("CASE after DEFAULT"));
                }
                let mut vals = vec![self.expr()?];
                while self.eat_punct(",") {
                    vals.push(self.expr()?);
                }
                self.end_of_line()?;
                let b = self.block(&["CASE", "DEFAULT", "ENDSWITCH"])?;
                cases.push((vals, b, cline));
            } else if self.eat_kw("DEFAULT") {
                if default.is_some() {
                    return Err(self.err("second DEFAULT"));
                }
                self.end_of_line()?;
                default = Some(self.block(&["CASE", "DEFAULT", "ENDSWITCH"])?);
            } else if self.eat_kw("ENDSWITCH") {
                break;
            } else {
                return Err(self.unexpected("CASE, DEFAULT or ENDSWITCH"));
            }
        }
        if cases.is_empty() {
            return Err(Error::new(
                ErrorKind::Syntax,
                self.file,
                line,
                "SWITCH without CASE",
            ));
        }
        Ok(StmtKind::Switch(Box::new(e), cases, default))
    }

    /// `FOR v = a TO b [STEP s] ... ENDFOR`.
    fn for_stmt(&mut self) -> Result<StmtKind> {
        self.bump();
        let v = self.ident("a counter variable")?;
        self.expect_punct("=")?;
        let a = self.expr()?;
        self.expect_kw("TO")?;
        let b = self.expr()?;
        let s = if self.eat_kw("STEP") {
            Some(self.expr()?)
        } else {
            None
        };
        self.end_of_line()?;
        let body = self.block(&["ENDFOR"])?;
        self.expect_kw("ENDFOR")?;
        Ok(StmtKind::For(
            v,
            Box::new(a),
            Box::new(b),
            s.map(Box::new),
            body,
        ))
    }

    /// `[GLOBAL] INTERRUPT DECL n WHEN c DO f(...)` or `INTERRUPT ON|OFF|ENABLE|DISABLE [n]`.
    fn interrupt_stmt(&mut self) -> Result<StmtKind> {
        self.eat_kw("GLOBAL");
        self.expect_kw("INTERRUPT")?;
        if self.eat_kw("DECL") {
            let n = self.expr()?;
            self.expect_kw("WHEN")?;
            let c = self.expr()?;
            self.expect_kw("DO")?;
            let name = self.ident("a routine name")?;
            self.expect_punct("(")?;
            let args = self.args()?;
            Ok(StmtKind::InterruptDecl(
                Box::new(n),
                Box::new(c),
                name,
                args,
            ))
        } else {
            let what = match self.peek() {
                Tok::Ident(s) if matches!(s.as_str(), "ON" | "OFF" | "ENABLE" | "DISABLE") => {
                    s.clone()
                }
                _ => return Err(self.unexpected("DECL, ON, OFF, ENABLE or DISABLE")),
            };
            self.bump();
            let n = if matches!(self.peek(), Tok::Newline | Tok::Eof) {
                None
            } else {
                Some(self.expr()?)
            };
            Ok(StmtKind::InterruptCtl(what, n.map(Box::new)))
        }
    }

    /// The error for a keyword `k` where a statement should start: a block end that closes
    /// nothing open, a late declaration, or a word out of place.
    fn misplaced_keyword(&self, k: &str, ends: &[&str]) -> Error {
        if BLOCK_ENDS.contains(&k) {
            let want = ends
                .iter()
                .rev()
                .find(|e| e.starts_with("END") || **e == "UNTIL")
                .unwrap_or(&"a statement");
            return self.err(format!("{want} missing before `{k}`"));
        }
        if matches!(k, "DECL" | "STRUC" | "ENUM") || self.looks_like_decl() {
            return self.err("declaration after the first statement");
        }
        self.err(format!(
            "unexpected `{k}`{}",
            if ends.is_empty() {
                String::new()
            } else {
                format!(" (expected a statement or {})", ends.join("/"))
            }
        ))
    }

    /// An assignment `target = value` or a call `name(args)`.
    fn assign_or_call(&mut self) -> Result<StmtKind> {
        // `ELSEIF mode == 2 THEN` would read as a declaration of `MODE`.
        if matches!(self.peek(), Tok::Ident(s) if s == "ELSEIF" || s == "ELSIF") {
            return Err(self.err("`ELSEIF` is not KRL: write ELSE with an IF ... ENDIF inside it"));
        }
        if self.looks_like_decl() {
            return Err(self.err("declaration after the first statement"));
        }
        let target = self.postfix()?;
        if self.eat_punct("=") {
            let v = self.expr()?;
            Ok(StmtKind::Assign(Box::new(target), Box::new(v)))
        } else if let ExprKind::Call(n, a) = target.kind {
            Ok(StmtKind::Call(n, a))
        } else {
            Err(self.unexpected("`=` or a call"))
        }
    }

    /// Motions, spline blocks, jumps, triggers and error handling statements; `None`:
    /// not one of them.
    fn stmt_extended(&mut self, kw: &str) -> Result<Option<StmtKind>> {
        Ok(Some(match kw {
            "PTP" | "LIN" | "SPTP" | "SLIN" | "CIRC" | "SCIRC" | "SPL" | "PTP_REL" | "LIN_REL" => {
                self.bump();
                StmtKind::Motion(Box::new(self.motion(kw)?))
            }
            "SPLINE" | "PTP_SPLINE" => {
                self.bump();
                let with = self.with_list()?;
                self.end_of_line()?;
                let body = self.block(&["ENDSPLINE"])?;
                self.expect_kw("ENDSPLINE")?;
                let approx = self.approx()?;
                StmtKind::Spline(body, with, approx)
            }
            "BRAKE" => {
                self.bump();
                // `BRAKE F`: the fast (path-maintaining emergency) brake.
                if matches!(self.peek(), Tok::Ident(s) if s == "F") {
                    self.bump();
                }
                StmtKind::Brake
            }
            "GOTO" => {
                self.bump();
                StmtKind::Goto(self.ident("a label after GOTO")?)
            }
            "RESUME" => {
                self.bump();
                StmtKind::Resume
            }
            "TRIGGER" => {
                self.bump();
                StmtKind::Trigger(Box::new(self.trigger()?))
            }
            "ON_ERROR_PROCEED" if !matches!(self.peek_at(1), Tok::Punct(_)) => {
                self.bump();
                StmtKind::OnErrorProceed
            }
            "CONFIRM" if !matches!(self.peek_at(1), Tok::Punct("=" | "[" | "." | "(")) => {
                self.bump();
                StmtKind::Confirm(self.expr()?)
            }
            k if !k.is_empty()
                && !is_keyword(k)
                && matches!(self.peek_at(1), Tok::Punct(":"))
                && matches!(self.peek_at(2), Tok::Newline | Tok::Eof) =>
            {
                let name = kw.to_string();
                self.pos += 2;
                StmtKind::Label(name)
            }
            _ => return Ok(None),
        }))
    }

    /// A call's arguments after `(`; an empty one (`f(a,,b)`, `f(,b)`) is
    /// [`ExprKind::Omitted`].
    fn args(&mut self) -> Result<Vec<Expr>> {
        let mut args = vec![];
        if self.eat_punct(")") {
            return Ok(args);
        }
        loop {
            if self.is_punct(",") || self.is_punct(")") {
                args.push(Expr {
                    kind: ExprKind::Omitted,
                    line: self.line(),
                });
            } else {
                args.push(self.expr()?);
            }
            if self.eat_punct(")") {
                return Ok(args);
            }
            self.expect_punct(",")?;
        }
    }

    /// The rest of a motion statement after its word.
    fn motion(&mut self, word: &str) -> Result<MotionStmt> {
        let kind = if word.contains("PTP") {
            MotionKind::Ptp
        } else {
            MotionKind::Lin
        };
        let circ = word.ends_with("CIRC");
        let aux = if circ {
            let a = self.expr()?;
            self.expect_punct(",")?;
            Some(Box::new(a))
        } else {
            None
        };
        let target = self.expr()?;
        let ca = if circ && self.eat_punct(",") {
            if !self.eat_kw("CA") {
                return Err(self.unexpected("CA after the CIRC target"));
            }
            Some(Box::new(self.expr()?))
        } else {
            None
        };
        let rel = if word.ends_with("_REL") {
            Some(match self.peek() {
                Tok::Enum(e) if e == "TOOL" => {
                    self.bump();
                    RelFrame::Tool
                }
                Tok::Enum(e) if e == "BASE" => {
                    self.bump();
                    RelFrame::Base
                }
                _ => RelFrame::Base,
            })
        } else {
            None
        };
        let mut approx = self.approx()?;
        let with = self.with_list()?;
        if approx == Approx::None {
            approx = self.approx()?;
        }
        Ok(MotionStmt {
            word: word.to_string(),
            kind,
            target,
            aux,
            ca,
            rel,
            approx,
            with,
        })
    }

    /// An approximation flag, if one follows.
    fn approx(&mut self) -> Result<Approx> {
        let a = match self.peek() {
            Tok::Ident(s) => match s.as_str() {
                "C_PTP" => Approx::CPtp,
                "C_DIS" => Approx::CDis,
                "C_VEL" => Approx::CVel,
                "C_ORI" => Approx::COri,
                "C_SPL" => Approx::CSpl,
                "WITH" => return Ok(Approx::None),
                _ => {
                    return Err(
                        self.unexpected("C_PTP, C_DIS, C_VEL, C_ORI, C_SPL, WITH or end of line")
                    );
                }
            },
            _ => return Ok(Approx::None),
        };
        self.bump();
        Ok(a)
    }

    /// `WITH place = value, ...` (nothing when no `WITH` follows).
    fn with_list(&mut self) -> Result<Vec<(Expr, Expr)>> {
        let mut out = vec![];
        if !self.eat_kw("WITH") {
            return Ok(out);
        }
        loop {
            let target = self.postfix()?;
            self.expect_punct("=")?;
            out.push((target, self.expr()?));
            if !self.eat_punct(",") {
                return Ok(out);
            }
        }
    }

    /// `TRIGGER` after its word: `WHEN DISTANCE=d DELAY=t DO action [PRIO=p]` or
    /// `WHEN PATH=p [ONSTART] DELAY=t DO action [PRIO=p]`.
    fn trigger(&mut self) -> Result<TriggerStmt> {
        self.expect_kw("WHEN")?;
        let path = match self.peek() {
            Tok::Ident(s) if s == "DISTANCE" => false,
            Tok::Ident(s) if s == "PATH" => true,
            _ => return Err(self.unexpected("DISTANCE or PATH after TRIGGER WHEN")),
        };
        self.bump();
        self.expect_punct("=")?;
        let at = self.expr()?;
        if matches!(self.peek(), Tok::Ident(s) if s == "ONSTART") {
            self.bump();
        }
        let delay = if self.eat_kw("DELAY") {
            self.expect_punct("=")?;
            self.expr()?
        } else {
            Expr {
                kind: ExprKind::Int(0),
                line: self.line(),
            }
        };
        self.expect_kw("DO")?;
        let line = self.line();
        let target = self.postfix()?;
        let kind = if self.eat_punct("=") {
            StmtKind::Assign(Box::new(target), Box::new(self.expr()?))
        } else if let ExprKind::Call(n, a) = target.kind {
            StmtKind::Call(n, a)
        } else {
            return Err(self.unexpected("an assignment or a call after DO"));
        };
        if self.eat_kw("PRIO") {
            self.expect_punct("=")?;
            self.expr()?;
        }
        Ok(TriggerStmt {
            path,
            at,
            delay,
            action: Box::new(Stmt { kind, line }),
        })
    }

    /// Expression, lowest priority first.
    ///
    /// Precedence climbing over the binary levels (comparisons, `OR`, `EXOR`, `AND`, `+ -`,
    /// `* /`; all left-associative), each operand a [`Parser::unary`]: the same trees and
    /// the same tokens consumed in the same order as one function per level, without
    /// descending through every level for each operand.
    fn expr(&mut self) -> Result<Expr> {
        self.binary(1)
    }

    /// Operands joined by binary operators of priority `min` or higher.
    fn binary(&mut self, min: u8) -> Result<Expr> {
        let mut l = self.unary()?;
        while let Some((op, prec)) = binop(self.peek()) {
            if prec < min {
                break;
            }
            let line = self.line();
            self.bump();
            let r = self.binary(prec + 1)?;
            l = bin(op, l, r, line);
        }
        Ok(l)
    }

    fn unary(&mut self) -> Result<Expr> {
        let line = self.line();
        let op = match self.peek() {
            Tok::Punct("-") => UnOp::Neg,
            Tok::Punct("+") => UnOp::Plus,
            Tok::Ident(s) if s == "NOT" => UnOp::Not,
            Tok::Ident(s) if s == "B_NOT" => UnOp::BNot,
            _ => return self.geo(),
        };
        self.bump();
        let e = self.unary()?;
        // A negative REAL literal (`-444.100`, half the numbers of a data list) is the
        // literal itself: the same value and type as negating it, one node instead of two.
        // Not an INT: `-2147483648` stays refused (2147483648 does not fit an INT).
        if let (UnOp::Neg, ExprKind::Real(r)) = (op, &e.kind) {
            return Ok(Expr {
                kind: ExprKind::Real(-r),
                line,
            });
        }
        Ok(Expr {
            kind: ExprKind::Unary(op, Box::new(e)),
            line,
        })
    }

    fn geo(&mut self) -> Result<Expr> {
        let mut l = self.postfix()?;
        while self.is_punct(":") {
            let line = self.line();
            self.bump();
            let r = self.postfix()?;
            l = bin(BinOp::Geo, l, r, line);
        }
        Ok(l)
    }

    fn postfix(&mut self) -> Result<Expr> {
        let mut e = self.primary()?;
        loop {
            let line = self.line();
            if self.eat_punct("[") {
                let mut idx = vec![];
                if !self.eat_punct("]") {
                    loop {
                        idx.push(self.expr()?);
                        if self.eat_punct("]") {
                            break;
                        }
                        self.expect_punct(",")?;
                        // `NAME[1,]`: the row (a partial index).
                        if self.is_punct("]") {
                            idx.push(Expr {
                                kind: ExprKind::Omitted,
                                line,
                            });
                            self.bump();
                            break;
                        }
                    }
                }
                e = Expr {
                    kind: ExprKind::Index(Box::new(e), idx),
                    line,
                };
            } else if self.eat_punct(".") {
                let f = match self.bump() {
                    Tok::Ident(s) => s.clone(),
                    _ => {
                        self.pos -= 1;
                        return Err(self.unexpected("a component name after `.`"));
                    }
                };
                e = Expr {
                    kind: ExprKind::Field(Box::new(e), f),
                    line,
                };
            } else {
                return Ok(e);
            }
        }
    }

    fn primary(&mut self) -> Result<Expr> {
        let line = self.line();
        let kind = match self.peek() {
            Tok::Int(i) => {
                self.bump();
                ExprKind::Int(*i)
            }
            Tok::Real(r) => {
                self.bump();
                ExprKind::Real(*r)
            }
            Tok::Str(s) => {
                self.bump();
                ExprKind::Str(s.clone())
            }
            Tok::Enum(s) => {
                self.bump();
                ExprKind::Enum(s.clone())
            }
            Tok::Punct("(") => {
                self.bump();
                let e = self.expr()?;
                self.expect_punct(")")?;
                return Ok(e);
            }
            Tok::Punct("{") => {
                self.bump();
                return self.aggregate(line);
            }
            Tok::Ident(s) if s == "TRUE" || s == "FALSE" => {
                self.bump();
                ExprKind::Bool(s == "TRUE")
            }
            Tok::Ident(s) if !is_keyword(s) => {
                self.bump();
                if self.eat_punct("(") {
                    ExprKind::Call(s.clone(), self.args()?)
                } else {
                    ExprKind::Name(s.clone())
                }
            }
            _ => return Err(self.unexpected("an expression")),
        };
        Ok(Expr { kind, line })
    }

    fn aggregate(&mut self, line: u32) -> Result<Expr> {
        let ty =
            if matches!(self.peek(), Tok::Ident(_)) && matches!(self.peek_at(1), Tok::Punct(":")) {
                let t = self.ident("a type name")?;
                self.bump();
                Some(t)
            } else {
                None
            };
        let mut items = vec![];
        loop {
            let name = match self.bump() {
                Tok::Ident(s) => s.clone(),
                _ => {
                    self.pos -= 1;
                    return Err(self.unexpected("a component name"));
                }
            };
            if self.eat_punct("[") {
                self.expect_punct("]")?;
            }
            let v = self.expr()?;
            items.push((name, v));
            if self.eat_punct("}") {
                break;
            }
            self.expect_punct(",")?;
        }
        Ok(Expr {
            kind: ExprKind::Aggregate(ty, items),
            line,
        })
    }
}

/// The binary operator `t` is and its priority (1: comparisons, weakest; 6: `*` `/`).
/// The geometric operator `:` binds tighter than unary operators: [`Parser::geo`].
fn binop(t: &Tok) -> Option<(BinOp, u8)> {
    Some(match t {
        Tok::Punct(p) => match *p {
            "==" => (BinOp::Eq, 1),
            "<>" => (BinOp::Ne, 1),
            "<" => (BinOp::Lt, 1),
            "<=" => (BinOp::Le, 1),
            ">" => (BinOp::Gt, 1),
            ">=" => (BinOp::Ge, 1),
            "+" => (BinOp::Add, 5),
            "-" => (BinOp::Sub, 5),
            "*" => (BinOp::Mul, 6),
            "/" => (BinOp::Div, 6),
            _ => return None,
        },
        Tok::Ident(s) => match s.as_str() {
            "OR" => (BinOp::Or, 2),
            "B_OR" => (BinOp::BOr, 2),
            "EXOR" => (BinOp::Exor, 3),
            "B_EXOR" => (BinOp::BExor, 3),
            "AND" => (BinOp::And, 4),
            "B_AND" => (BinOp::BAnd, 4),
            _ => return None,
        },
        _ => return None,
    })
}

fn bin(op: BinOp, l: Expr, r: Expr, line: u32) -> Expr {
    Expr {
        kind: ExprKind::Binary(op, Box::new(l), Box::new(r)),
        line,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p(s: &str) -> Result<File> {
        parse(&Arc::from("t.src"), s)
    }

    #[test]
    fn keywords_sorted() {
        let mut k = KEYWORDS.to_vec();
        k.sort_unstable();
        assert_eq!(k, KEYWORDS);
    }

    #[test]
    fn keyword_shortcuts_agree_with_the_list() {
        for k in KEYWORDS {
            assert!(is_keyword(k), "{k}");
            assert!(!is_keyword(&format!("{k}X")), "{k}X");
        }
        for n in [
            "",
            "A",
            "X",
            "XA_H000001",
            "DRILL_CYCLE",
            "$OUT",
            "_A",
            "ZZ",
            "KK",
        ] {
            assert!(!is_keyword(n), "{n}");
        }
    }

    #[test]
    fn routine_with_blocks() {
        let f = p("DEF main( )\nDECL INT i\nFOR i = 1 TO 3 STEP 1\nIF (i > 1) AND (i < 3) THEN\n$OUT[i] = TRUE\nELSE\nWAIT SEC 0.1\nENDIF\nENDFOR\nEND\n").unwrap();
        assert_eq!(f.routines.len(), 1);
        let r = &f.routines[0];
        assert_eq!(r.decls.len(), 1);
        assert!(matches!(r.body[0].kind, StmtKind::For(..)));
    }

    #[test]
    fn precedence_is_krl() {
        let e = parse_expr(&Arc::from("e"), "A > 1 AND B").unwrap();
        // Comparison binds weakest: A > (1 AND B).
        match e.kind {
            ExprKind::Binary(BinOp::Gt, _, r) => {
                assert!(matches!(r.kind, ExprKind::Binary(BinOp::And, ..)))
            }
            k => panic!("{k:?}"),
        }
        let e = parse_expr(&Arc::from("e"), "1 + 2 * 3").unwrap();
        assert!(matches!(e.kind, ExprKind::Binary(BinOp::Add, ..)));
        let e = parse_expr(&Arc::from("e"), "BASE_DATA[1]:{X 1}").unwrap();
        assert!(matches!(e.kind, ExprKind::Binary(BinOp::Geo, ..)));
    }

    #[test]
    fn errors_name_line() {
        let e = p("DEF main()\n$OUT[1] = \nEND").unwrap_err();
        assert_eq!(
            e.to_string(),
            "t.src:2: syntax error: expected an expression, found end of line"
        );
        let e = p("DEF main()\nIF TRUE THEN\nEND").unwrap_err();
        assert_eq!(e.location.line, 3);
        let e = p("DEF main()\nIMPORT INT X IS /R1/A..B\nEND").unwrap_err();
        assert!(e.message.contains("not supported"), "{e}");
        let e = p("DEF main()\nX = 1\nDECL INT Y\nEND").unwrap_err();
        assert!(e.message.contains("declaration after"), "{e}");
    }
}
