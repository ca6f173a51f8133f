//! Loading and checking: parses every file of a program, resolves names (routine locals,
//! the module's data list, `GLOBAL` names of `PUBLIC` data lists, global routines,
//! system variables, built-in and host functions), checks types, and produces the
//! [`Program`] the interpreter runs.
//!
//! Errors are the controller's load-time errors, with file and line: an undeclared
//! name, a type mismatch, a name over 24 characters, a duplicate declaration, a write to
//! a write-protected variable, a DEF not named like its file. Errors that depend on
//! values (index out of range, invalid value) are found when running.
//!
//! Scoping: a module is a `.src` and/or `.dat` file pair with the same stem. Its routines
//! see their locals, the module's data list, then global names. The first `DEF` of a
//! `.src` (named like the file) and every `GLOBAL DEF`/`GLOBAL DEFFCT` are callable from
//! every module; other routines only within their file. Data-list variables are visible
//! in their module; those declared `GLOBAL` (in a `PUBLIC` data list) everywhere.
//! `STRUC`/`ENUM` types are program-wide.

use crate::ast::{self, BinOp, ExprKind, Mode, StmtKind, TypeDecl, UnOp};
use crate::error::{Error, ErrorKind, Result};
use crate::ir::{self, Arg, Bas, Builtin, Dyn, Place, Root, S, Step};
use crate::parser::{is_keyword, parse};
use crate::types::{self, Type, TypeTable};
use crate::value::Value;
use std::cell::RefCell;
use std::collections::{HashMap, HashSet};
use std::path::Path;
use std::sync::Arc;

/// Longest KRL name.
pub const MAX_NAME: usize = 24;

/// One KRL file given to the loader.
#[derive(Debug, Clone, PartialEq)]
pub struct Source {
    /// File name (used in messages and for the module name: `drill.src` is module
    /// `DRILL`); must end in `.src` or `.dat` (any case).
    pub name: String,
    /// Contents.
    pub text: String,
}

impl Source {
    /// A source from a name and its text.
    pub fn new(name: impl Into<String>, text: impl Into<String>) -> Self {
        Self {
            name: name.into(),
            text: text.into(),
        }
    }
}

/// The signature of a host-provided function (EKI, RSI, or one the host adds).
#[derive(Debug, Clone, PartialEq)]
pub struct Signature {
    /// Name (any case).
    pub name: String,
    /// Parameters: mode and type name (`INT`, `REAL`, `BOOL`, `FRAME`, a structure or
    /// enumeration name, or `CHAR[]` for a string or CHAR array of any length).
    pub params: Vec<(Mode, String)>,
    /// How many leading parameters must be given (the rest are optional).
    pub required: usize,
    /// Return type name (`None`: a procedure).
    pub ret: Option<String>,
}

impl Signature {
    /// A signature; `params` as (mode, type name).
    pub fn new(name: &str, params: &[(Mode, &str)], required: usize, ret: Option<&str>) -> Self {
        Self {
            name: name.into(),
            params: params.iter().map(|(m, t)| (*m, t.to_string())).collect(),
            required,
            ret: ret.map(str::to_string),
        }
    }
}

/// The EthernetKRL and RSI functions a host may provide (KUKA's signatures: EKI
/// functions return `EKI_STATUS`; RSI 3/4 functions return `INT`, compared with the
/// global constant `RSIOK`).
pub fn kuka_externals() -> Vec<Signature> {
    use Mode::{In, Out};
    let s = "CHAR[]";
    let st = Some("EKI_STATUS");
    let mut v = vec![];
    for n in ["EKI_INIT", "EKI_OPEN", "EKI_CLOSE", "EKI_CLEAR"] {
        v.push(Signature::new(n, &[(In, s)], 1, st));
    }
    v.push(Signature::new("EKI_SEND", &[(In, s), (In, s)], 2, st));
    v.push(Signature::new(
        "EKI_CHECKBUFFER",
        &[(In, s), (In, s)],
        2,
        st,
    ));
    for (n, t) in [
        ("REAL", "REAL"),
        ("INT", "INT"),
        ("BOOL", "BOOL"),
        ("STRING", s),
        ("FRAME", "FRAME"),
    ] {
        v.push(Signature::new(
            &format!("EKI_SET{n}"),
            &[(In, s), (In, s), (In, t)],
            3,
            st,
        ));
        v.push(Signature::new(
            &format!("EKI_GET{n}"),
            &[(In, s), (In, s), (Out, t)],
            3,
            st,
        ));
    }
    v.push(Signature::new(
        "RSI_CREATE",
        &[(In, s), (Out, "INT"), (In, "BOOL")],
        2,
        Some("INT"),
    ));
    v.push(Signature::new(
        "RSI_ON",
        &[(In, "RSIMODE"), (In, "RSIIPO")],
        0,
        Some("INT"),
    ));
    v.push(Signature::new("RSI_MOVECORR", &[], 0, Some("INT")));
    v.push(Signature::new("RSI_OFF", &[], 0, Some("INT")));
    v.push(Signature::new("RSI_DELETE", &[(In, "INT")], 1, Some("INT")));
    v.push(Signature::new(
        "RSI_SETPUBLICPAR",
        &[(In, "INT"), (In, s), (In, s), (In, "REAL")],
        4,
        Some("INT"),
    ));
    v.push(Signature::new(
        "RSI_GETPUBLICPAR",
        &[(In, "INT"), (In, s), (In, s), (Out, "REAL")],
        4,
        Some("INT"),
    ));
    v.push(Signature::new(
        "EKI_CLEARBUFFER",
        &[(In, s), (In, s)],
        2,
        st,
    ));
    v
}

/// A parameter type of a host function.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum PType {
    Of(Type),
    AnyChars,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) struct ExtSig {
    pub params: Vec<(Mode, PType)>,
    pub required: usize,
    pub ret: Option<Type>,
}

/// A global variable.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct GlobalVar {
    pub name: String,
    pub ty: Type,
    pub writable: bool,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Sym {
    Global(usize),
    Dyn(Dyn),
    Routine(usize),
    /// `SIGNAL` over `$IN`/`$OUT` bits `from..=to`.
    Signal(Dyn, usize, usize),
    /// `SIGNAL NAME $ANOUT[n]`: the REAL `$ANOUT[n]` (n 1-based).
    Analog(usize),
}

/// How [`Program::load_with_options`] treats what the interpreter does not model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct LoadOptions {
    /// A system name (`$SOMETHING`) the interpreter does not model is an error (`true`)
    /// or a warning (`false`, the default): the statement naming it is kept and stops
    /// the program with `file:line` if it runs.
    pub strict: bool,
}

/// Message prefix of the check error (or warning) for an unmodelled system name.
const UNKNOWN_SYS: &str = "system variable";

#[derive(Debug, Clone, Default)]
pub(crate) struct ModuleScope {
    pub name: String,
    pub names: HashMap<String, Sym>,
}

/// Slots of the system variables the interpreter uses directly.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub(crate) struct SysSlots {
    pub base: usize,
    pub tool: usize,
    pub vel: usize,
    pub acc: usize,
    pub apo: usize,
    pub vel_axis: usize,
    pub acc_axis: usize,
    pub act_tool: usize,
    pub act_base: usize,
    pub base_data: usize,
    pub tool_data: usize,
    pub pdat_act: usize,
    pub ldat_act: usize,
    pub fdat_act: usize,
    pub ipo_mode: usize,
    pub advance: usize,
}

/// A loaded and checked KRL program, ready to run with [`crate::Interpreter`].
#[derive(Debug, Clone)]
pub struct Program {
    pub(crate) types: TypeTable,
    pub(crate) globals: Vec<GlobalVar>,
    pub(crate) init: Vec<Value>,
    pub(crate) routines: Vec<ir::Routine>,
    pub(crate) modules: Vec<ModuleScope>,
    pub(crate) global_names: HashMap<String, Sym>,
    pub(crate) externals: HashMap<String, ExtSig>,
    pub(crate) sys: SysSlots,
    pub(crate) warnings: Vec<Error>,
}

const SYSTEM_DAT: &str = include_str!("system.dat");

/// System routines the controller provides (a program's own module of the same name
/// replaces one).
const SYSTEM_SRC: &[(&str, &str)] = &[(
    "ir_stopm.src",
    "DEF IR_STOPM ( )\n; stop-message interrupt routine ($STOPMESS): the program halts\nHALT\nEND\n",
)];

const DYN_VARS: &[(&str, Dyn)] = &[
    ("$IN", Dyn::In),
    ("$OUT", Dyn::Out),
    ("$POS_ACT", Dyn::PosAct),
    ("$AXIS_ACT", Dyn::AxisAct),
    // Measured = commanded on the simulated arm (no servo lag is modelled).
    ("$POS_ACT_MES", Dyn::PosAct),
    ("$AXIS_ACT_MEAS", Dyn::AxisAct),
    ("$TIMER", Dyn::Timer),
    ("$TIMER_STOP", Dyn::TimerStop),
    ("$TIMER_FLAG", Dyn::TimerFlag),
    ("$FLAG", Dyn::Flag),
];

/// Number of `$IN`/`$OUT` signals.
pub const IO_COUNT: usize = 4096;
/// Number of `$FLAG`s.
pub const FLAG_COUNT: usize = 1024;
/// Number of `$TIMER`s.
pub const TIMER_COUNT: usize = 32;

pub(crate) fn dyn_type(d: Dyn) -> Type {
    match d {
        Dyn::In | Dyn::Out => Type::Array(Box::new(Type::Bool), vec![IO_COUNT]),
        Dyn::Flag => Type::Array(Box::new(Type::Bool), vec![FLAG_COUNT]),
        Dyn::PosAct => Type::Struct(types::E6POS),
        Dyn::AxisAct => Type::Struct(types::E6AXIS),
        Dyn::Timer => Type::Array(Box::new(Type::Int), vec![TIMER_COUNT]),
        Dyn::TimerStop | Dyn::TimerFlag => Type::Array(Box::new(Type::Bool), vec![TIMER_COUNT]),
    }
}

/// `$TIMER_FLAG` is writable (RoboDK writes `$TIMER_FLAG[1]=FALSE`), but the controller
/// recomputes it from `$TIMER` (TRUE once the timer is ≥ 0), so a write has no lasting
/// effect.
fn dyn_writable(d: Dyn) -> bool {
    matches!(
        d,
        Dyn::Out | Dyn::Timer | Dyn::TimerStop | Dyn::TimerFlag | Dyn::Flag
    )
}

const BUILTINS: &[(&str, Builtin)] = &[
    ("ABS", Builtin::Abs),
    ("SQRT", Builtin::Sqrt),
    ("SIN", Builtin::Sin),
    ("COS", Builtin::Cos),
    ("TAN", Builtin::Tan),
    ("ASIN", Builtin::Asin),
    ("ACOS", Builtin::Acos),
    ("ATAN2", Builtin::Atan2),
    ("INV_POS", Builtin::InvPos),
    ("STRLEN", Builtin::StrLen),
    ("STRCLEAR", Builtin::StrClear),
    ("STRCOPY", Builtin::StrCopy),
    ("STRADD", Builtin::StrAdd),
    ("STRCOMP", Builtin::StrComp),
    ("STRFIND", Builtin::StrFind),
    ("INVERSE", Builtin::Inverse),
    ("FORWARD", Builtin::Forward),
    ("VARSTATE", Builtin::VarState),
    ("SWRITE", Builtin::SWrite),
    ("SREAD", Builtin::SRead),
    ("PULSE", Builtin::Pulse),
    ("SET_CD_PARAMS", Builtin::SetCdParams),
    ("CWRITE", Builtin::CWrite),
    ("SET_KRLMSG", Builtin::SetKrlMsg),
    ("STRDECLLEN", Builtin::StrDeclLen),
    ("STRTOINT", Builtin::StrToInt),
    ("STRTOREAL", Builtin::StrToReal),
    ("STRTOBOOL", Builtin::StrToBool),
    ("CLEAR_KRLMSG", Builtin::ClearKrlMsg),
    ("EXISTS_KRLMSG", Builtin::ExistsKrlMsg),
];

/// The words of motion statements.
const MOTION_WORDS: &[&str] = &[
    "PTP", "LIN", "CIRC", "PTP_REL", "LIN_REL", "SPTP", "SLIN", "SCIRC", "SPL",
];

const BAS_COMMANDS: &[(&str, Bas)] = &[
    ("INITMOV", Bas::InitMov),
    ("VEL_PTP", Bas::VelPtp),
    ("ACC_PTP", Bas::AccPtp),
    ("VEL_CP", Bas::VelCp),
    ("ACC_CP", Bas::AccCp),
    ("TOOL", Bas::Tool),
    ("BASE", Bas::Base),
    ("FRAMES", Bas::Frames),
    ("PTP_DAT", Bas::PtpDat),
    ("CP_DAT", Bas::CpDat),
    ("PTP_PARAMS", Bas::PtpParams),
    ("CP_PARAMS", Bas::CpParams),
];

struct Parsed {
    file: Arc<str>,
    module: usize,
    ast: ast::File,
}

struct Local {
    slot: usize,
    ty: Type,
}

struct Ctx {
    module: usize,
    file: Arc<str>,
    locals: HashMap<String, Local>,
    signals: HashMap<String, Sym>,
    loops: usize,
    ret: Option<Type>,
    /// Labels of the blocks being checked, innermost last (name, index).
    labels: Vec<Vec<(String, usize)>>,
    label_count: usize,
    /// Every label of the routine so far (labels are unique in a routine).
    label_names: HashSet<String>,
}

impl Program {
    /// Load and check a program from files on disk (`.src`/`.dat`), with the KUKA
    /// EKI/RSI functions declared ([`kuka_externals`]).
    pub fn load_files<P: AsRef<Path>>(paths: &[P]) -> Result<Program> {
        Self::load_files_with(paths, LoadOptions::default())
    }

    /// [`Program::load_files`] with options.
    pub fn load_files_with<P: AsRef<Path>>(paths: &[P], opts: LoadOptions) -> Result<Program> {
        let mut sources = Vec::with_capacity(paths.len());
        for p in paths {
            let p = p.as_ref();
            let name = p.display().to_string();
            let text = std::fs::read(p).map_err(|e| {
                Error::new(ErrorKind::Io, &Arc::from(name.as_str()), 0, e.to_string())
            })?;
            // KRL files are ASCII/Latin-1; keep bytes above 127 as Latin-1 characters. A
            // UTF-8 byte order mark is not text.
            let text = text.strip_prefix(b"\xef\xbb\xbf").unwrap_or(&text);
            // ASCII (every generated file) is the same text as UTF-8: no per-character copy.
            let text: String = if text.is_ascii() {
                String::from_utf8_lossy(text).into_owned()
            } else {
                text.iter().map(|b| *b as char).collect()
            };
            sources.push(Source { name, text });
        }
        Self::load_with_options(&sources, &kuka_externals(), opts)
    }

    /// Load and check a program from sources in memory, with the KUKA EKI/RSI functions
    /// declared ([`kuka_externals`]).
    pub fn load(sources: &[Source]) -> Result<Program> {
        Self::load_with(sources, &kuka_externals())
    }

    /// Load and check with the given host functions declared.
    pub fn load_with(sources: &[Source], externals: &[Signature]) -> Result<Program> {
        Self::load_with_options(sources, externals, LoadOptions::default())
    }

    /// Load and check with host functions and options.
    pub fn load_with_options(
        sources: &[Source],
        externals: &[Signature],
        opts: LoadOptions,
    ) -> Result<Program> {
        let texts: Vec<(&str, &str)> = sources
            .iter()
            .map(|s| (s.name.as_str(), s.text.as_str()))
            .collect();
        Self::load_texts(&texts, externals, opts)
    }

    /// [`Program::load_with_options`] with borrowed sources: `(file name, text)` pairs
    /// (a caller holding the texts need not copy them into [`Source`]s). The files are
    /// parsed in parallel (rayon's pool), then checked in the order given: the error is
    /// the first one of that order, as when parsing one after the other.
    pub fn load_texts(
        sources: &[(&str, &str)],
        externals: &[Signature],
        opts: LoadOptions,
    ) -> Result<Program> {
        Ok(Self::build_texts(sources, externals, opts, true)?.finish())
    }

    /// Check `sources` as [`Program::load_texts`] loads them (the same errors, the same
    /// warnings, returned) without keeping the checked routines: each routine's
    /// executable form is dropped once it is checked, so checking a 100 000-hole program
    /// set does not hold every statement twice (syntax tree and executable form).
    pub fn check_texts(
        sources: &[(&str, &str)],
        externals: &[Signature],
        opts: LoadOptions,
    ) -> Result<Vec<Error>> {
        Ok(Self::build_texts(sources, externals, opts, false)?.warnings)
    }

    fn build_texts(
        sources: &[(&str, &str)],
        externals: &[Signature],
        opts: LoadOptions,
        keep_bodies: bool,
    ) -> Result<Builder> {
        let mut b = Builder::new();
        b.keep_bodies = keep_bodies;
        b.strict = opts.strict;
        b.externals(externals)?;
        let mut parsed = b.system_files(sources)?;
        for (s, (_, file, ast)) in sources.iter().zip(parse_parallel(sources)) {
            let base = Path::new(s.0)
                .file_name()
                .map(|f| f.to_string_lossy().to_string())
                .unwrap_or_default();
            let (stem, ext) = match base.rsplit_once('.') {
                Some((a, e)) => (a.to_ascii_uppercase(), e.to_ascii_lowercase()),
                None => (base.to_ascii_uppercase(), String::new()),
            };
            let ast = ast?;
            check_file_kind(&file, &ext, &ast)?;
            let module = b.module(&stem);
            parsed.push(Parsed { file, module, ast });
        }
        b.build(&parsed)?;
        Ok(b)
    }

    /// The names of the routines callable from outside their module (main routines of
    /// the `.src` files and `GLOBAL` routines), upper-case.
    pub fn entry_points(&self) -> Vec<String> {
        let mut v: Vec<String> = self
            .global_names
            .iter()
            .filter(|(_, s)| matches!(s, Sym::Routine(_)))
            .map(|(n, _)| n.clone())
            .collect();
        v.sort();
        v
    }

    /// The main routine of a `.src` file (its first routine, whatever its name: the one
    /// the controller runs when the file is selected), upper-case. `file` is the source
    /// name as loaded, compared ignoring case.
    pub fn main_routine(&self, file: &str) -> Option<String> {
        self.routines
            .iter()
            .find(|r| r.file.eq_ignore_ascii_case(file))
            .map(|r| r.name.clone())
    }

    /// What loaded with a warning (system names the interpreter does not model), each
    /// with its `file:line`; empty with [`LoadOptions::strict`].
    pub fn warnings(&self) -> &[Error] {
        &self.warnings
    }

    pub(crate) fn routine_named(&self, name: &str) -> Option<usize> {
        match self.global_names.get(&name.to_ascii_uppercase()) {
            Some(Sym::Routine(r)) => Some(*r),
            _ => None,
        }
    }

    /// Check an expression typed by a host (e.g. `$POS_ACT.X`) in the global scope.
    pub(crate) fn compile_expr(&self, text: &str) -> Result<(ir::Expr, Type)> {
        let file: Arc<str> = Arc::from("<query>");
        let e = crate::parser::parse_expr(&file, text)?;
        let c = self.checker();
        let mut ctx = c.ctx(0, file, None, false);
        c.expr(&mut ctx, &e, None)
    }

    /// Check one assignment typed by a host (e.g. `BASE_DATA[1] = {X 10}`) in the global scope.
    pub(crate) fn compile_assign(&self, target: &str, value: &str) -> Result<ir::Stmt> {
        let file: Arc<str> = Arc::from("<host>");
        let t = crate::parser::parse_expr(&file, target)?;
        let v = crate::parser::parse_expr(&file, value)?;
        let c = self.checker();
        let mut ctx = c.ctx(0, file, None, false);
        let s = c.assign(&mut ctx, &t, &v, 1)?;
        Ok(ir::Stmt { line: 1, s })
    }

    fn checker(&self) -> Checker<'_> {
        Checker {
            types: &self.types,
            globals: &self.globals,
            modules: &self.modules,
            global_names: &self.global_names,
            externals: &self.externals,
            ext_names: None,
            strict: true,
            warnings: RefCell::new(vec![]),
            sigs: self
                .routines
                .iter()
                .map(|r| RoutineSig {
                    name: r.name.clone(),
                    params: r.params.clone(),
                    ret: r.ret.clone(),
                })
                .collect(),
        }
    }
}

impl Builder {
    /// The built-in files: `$system.dat`, then each built-in `.src` the program does not
    /// bring a file of the same name for.
    fn system_files(&mut self, sources: &[(&str, &str)]) -> Result<Vec<Parsed>> {
        let sys_file: Arc<str> = Arc::from("$system.dat");
        let sys_ast = parse(&sys_file, SYSTEM_DAT)?;
        let mut parsed = vec![Parsed {
            file: sys_file,
            module: self.module("$SYSTEM"),
            ast: sys_ast,
        }];
        let user_modules: Vec<String> = sources
            .iter()
            .filter_map(|(name, _)| {
                Path::new(name)
                    .file_stem()
                    .map(|f| f.to_string_lossy().to_ascii_uppercase())
            })
            .collect();
        for (name, text) in SYSTEM_SRC {
            let stem = name.trim_end_matches(".src").to_ascii_uppercase();
            if user_modules.contains(&stem) {
                continue;
            }
            let file: Arc<str> = Arc::from(format!("$system/{name}").as_str());
            let ast = parse(&file, text)?;
            parsed.push(Parsed {
                file,
                module: self.module(&stem),
                ast,
            });
        }
        Ok(parsed)
    }
}

/// Parse the program's files on rayon's pool, returned in the order given (index, file
/// name, syntax tree or error).
fn parse_parallel(sources: &[(&str, &str)]) -> Vec<(usize, Arc<str>, Result<ast::File>)> {
    use rayon::prelude::*;
    // Parsing needs nothing but the file's text; largest files first, so that the
    // two cores finish together.
    let mut order: Vec<usize> = (0..sources.len()).collect();
    order.sort_by_key(|&i| std::cmp::Reverse(sources[i].1.len()));
    let mut asts: Vec<(usize, Arc<str>, Result<ast::File>)> = order
        .par_iter()
        .map(|&i| {
            let (name, text) = sources[i];
            let file: Arc<str> = Arc::from(name);
            let ast = parse(&file, text);
            (i, file, ast)
        })
        .collect();
    asts.sort_unstable_by_key(|(i, ..)| *i);
    asts
}

/// Refuse a file whose extension (lower-case) does not fit its contents.
fn check_file_kind(file: &Arc<str>, ext: &str, ast: &ast::File) -> Result<()> {
    match ext {
        "src" if ast.data.is_some() => Err(Error::new(
            ErrorKind::Check,
            file,
            1,
            "a .src file holds DEF routines, not DEFDAT",
        )),
        "sub" if ast.data.is_some() => Err(Error::new(
            ErrorKind::Check,
            file,
            1,
            "a .sub (submit) file holds DEF routines, not DEFDAT",
        )),
        "dat" if !ast.routines.is_empty() => Err(Error::new(
            ErrorKind::Check,
            file,
            1,
            "a .dat file holds a DEFDAT, not routines",
        )),
        "src" | "dat" | "sub" => Ok(()),
        _ => Err(Error::new(
            ErrorKind::Check,
            file,
            1,
            "KRL files end in .src, .sub or .dat",
        )),
    }
}

struct RoutineSig {
    name: String,
    params: Vec<(Mode, Type)>,
    ret: Option<Type>,
}

struct Builder {
    types: TypeTable,
    globals: Vec<GlobalVar>,
    init: Vec<Value>,
    routines: Vec<Option<ir::Routine>>,
    sigs: Vec<RoutineSig>,
    modules: Vec<ModuleScope>,
    global_names: HashMap<String, Sym>,
    externals: HashMap<String, ExtSig>,
    strict: bool,
    warnings: Vec<Error>,
    /// Types the interpreter predefines (a `.dat` such as `$config.dat` may declare one
    /// of them once, as on the controller where it is defined there).
    system_types: HashSet<String>,
    redeclared: HashSet<String>,
    /// Global names the built-in `$system.dat` declares: a program's system data list
    /// (`$config.dat` declares e.g. `XHOME`) may declare one of them once, and its
    /// declaration is the one that counts.
    system_globals: HashSet<String>,
    /// Routine names declared `EXT`/`EXTFCT`.
    ext_names: HashSet<String>,
    /// Keep the checked routines (`false`: [`Program::check_texts`], check only).
    keep_bodies: bool,
}

fn check_name(file: &Arc<str>, line: u32, name: &str) -> Result<()> {
    if name.len() > MAX_NAME {
        return Err(Error::new(
            ErrorKind::Check,
            file,
            line,
            format!(
                "name `{name}` is {} characters long; KRL names have at most {MAX_NAME}",
                name.len()
            ),
        ));
    }
    Ok(())
}

fn cerr(file: &Arc<str>, line: u32, m: impl Into<String>) -> Error {
    Error::new(ErrorKind::Check, file, line, m)
}

impl Builder {
    fn new() -> Self {
        let mut global_names = HashMap::new();
        for (n, d) in DYN_VARS {
            global_names.insert(n.to_string(), Sym::Dyn(*d));
        }
        let types = TypeTable::system();
        let system_types = types.names().map(str::to_string).collect();
        Self {
            types,
            globals: vec![],
            init: vec![],
            routines: vec![],
            sigs: vec![],
            modules: vec![],
            global_names,
            externals: HashMap::new(),
            strict: false,
            warnings: vec![],
            system_types,
            redeclared: HashSet::new(),
            system_globals: HashSet::new(),
            ext_names: HashSet::new(),
            keep_bodies: true,
        }
    }

    fn module(&mut self, name: &str) -> usize {
        if let Some(i) = self.modules.iter().position(|m| m.name == name) {
            return i;
        }
        self.modules.push(ModuleScope {
            name: name.into(),
            names: HashMap::new(),
        });
        self.modules.len() - 1
    }

    fn externals(&mut self, sigs: &[Signature]) -> Result<()> {
        let file: Arc<str> = Arc::from("<host functions>");
        for s in sigs {
            let ty = |n: &str| -> Result<PType> {
                if n.eq_ignore_ascii_case("CHAR[]") {
                    return Ok(PType::AnyChars);
                }
                self.types
                    .named(&n.to_ascii_uppercase())
                    .cloned()
                    .map(PType::Of)
                    .ok_or_else(|| cerr(&file, 0, format!("{}: unknown type {n}", s.name)))
            };
            let mut params = vec![];
            for (m, t) in &s.params {
                params.push((*m, ty(t)?));
            }
            let ret = match &s.ret {
                None => None,
                Some(n) => match ty(n)? {
                    PType::Of(t) => Some(t),
                    PType::AnyChars => {
                        return Err(cerr(&file, 0, "a function cannot return CHAR[]"));
                    }
                },
            };
            self.externals.insert(
                s.name.to_ascii_uppercase(),
                ExtSig {
                    params,
                    required: s.required,
                    ret,
                },
            );
        }
        Ok(())
    }

    fn finish(self) -> Program {
        let sys = |n: &str| match self.global_names.get(n) {
            Some(Sym::Global(i)) => *i,
            _ => usize::MAX,
        };
        let slots = SysSlots {
            base: sys("$BASE"),
            tool: sys("$TOOL"),
            vel: sys("$VEL"),
            acc: sys("$ACC"),
            apo: sys("$APO"),
            vel_axis: sys("$VEL_AXIS"),
            acc_axis: sys("$ACC_AXIS"),
            act_tool: sys("$ACT_TOOL"),
            act_base: sys("$ACT_BASE"),
            base_data: sys("BASE_DATA"),
            tool_data: sys("TOOL_DATA"),
            pdat_act: sys("PDAT_ACT"),
            ldat_act: sys("LDAT_ACT"),
            fdat_act: sys("FDAT_ACT"),
            ipo_mode: sys("$IPO_MODE"),
            advance: sys("$ADVANCE"),
        };
        let mut init = self.init;
        let null = Value::frame(&reentry_kinematics::frames::Kuka::default());
        for slot in [slots.base_data, slots.tool_data] {
            if let Some(Value::Array(a)) = init.get_mut(slot) {
                a.iter_mut().for_each(|v| *v = null.clone());
            }
        }
        // Software limit switches: the nominal KR 500 R2830's joint ranges (a host may
        // assign others).
        let model = reentry_kinematics::robot::RobotModel::kr500_r2830();
        for (name, max) in [("$SOFTN_END", false), ("$SOFTP_END", true)] {
            if let Some(Sym::Global(g)) = self.global_names.get(name)
                && let Some(Value::Array(a)) = init.get_mut(*g)
            {
                for (k, v) in a.iter_mut().enumerate() {
                    *v = Value::Real(match model.limits.get(k) {
                        Some(l) if max => l.max_deg,
                        Some(l) => l.min_deg,
                        None if max => 1e9,
                        None => -1e9,
                    });
                }
            }
        }
        for slot in [slots.vel_axis, slots.acc_axis] {
            if let Some(Value::Array(a)) = init.get_mut(slot) {
                a.iter_mut().for_each(|v| *v = Value::Int(100));
            }
        }
        Program {
            types: self.types,
            globals: self.globals,
            init,
            routines: self.routines.into_iter().flatten().collect(),
            modules: self.modules,
            global_names: self.global_names,
            externals: self.externals,
            sys: slots,
            warnings: self.warnings,
        }
    }

    fn resolve_type(
        &self,
        file: &Arc<str>,
        t: &ast::TypeName,
        dims: &Option<Vec<usize>>,
    ) -> Result<Type> {
        check_name(file, t.line, &t.name)?;
        let base = self
            .types
            .named(&t.name)
            .cloned()
            .ok_or_else(|| cerr(file, t.line, format!("unknown type `{}`", t.name)))?;
        Ok(match dims {
            None => base,
            Some(d) => Type::Array(Box::new(base), d.clone()),
        })
    }

    fn add_type(&mut self, file: &Arc<str>, t: &TypeDecl) -> Result<()> {
        match t {
            TypeDecl::Struc { name, fields, line } => {
                check_name(file, *line, name)?;
                let existing = self.types.named(name).cloned();
                if existing.is_some() && !self.may_redeclare(name) {
                    return Err(cerr(file, *line, format!("type `{name}` declared twice")));
                }
                let mut fs: Vec<(String, Type)> = vec![];
                for (ty, f, dims) in fields {
                    check_name(file, *line, f)?;
                    if fs.iter().any(|(n, _)| n == f) {
                        return Err(cerr(
                            file,
                            *line,
                            format!("component `{f}` declared twice in `{name}`"),
                        ));
                    }
                    fs.push((f.clone(), self.resolve_type(file, ty, dims)?));
                }
                match existing {
                    None => {
                        self.types.add_struct(name, fs);
                    }
                    // The system's own definition (the one the interpreter runs with)
                    // stays when the declaration agrees with it.
                    Some(Type::Struct(k)) if self.types.structs[k].fields == fs => {}
                    // The motion data a system data list defines for its KSS version
                    // (KSS 8.x PDAT/LDAT have no VEL, LDAT has CB): the controller's
                    // definition is the one programs use; BAS reads it by name.
                    Some(Type::Struct(k))
                        if matches!(name.as_str(), "PDAT" | "LDAT") && is_system_list(file) =>
                    {
                        self.types.structs[k].fields = fs;
                    }
                    Some(_) => {
                        return Err(cerr(
                            file,
                            *line,
                            format!(
                                "type `{name}` differs from the one this interpreter predefines"
                            ),
                        ));
                    }
                }
            }
            TypeDecl::Enum { name, values, line } => {
                check_name(file, *line, name)?;
                let existing = self.types.named(name).cloned();
                if existing.is_some() && !self.may_redeclare(name) {
                    return Err(cerr(file, *line, format!("type `{name}` declared twice")));
                }
                for v in values {
                    check_name(file, *line, v)?;
                }
                let vs: Vec<&str> = values.iter().map(String::as_str).collect();
                match existing {
                    None => {
                        self.types.add_enum(name, &vs, false);
                    }
                    // A system enumeration declared in a data list (e.g. `$config.dat`):
                    // the declared values join the predefined ones.
                    Some(Type::Enum(k)) => {
                        let ed = &mut self.types.enums[k];
                        for v in values {
                            if !ed.values.contains(v) {
                                ed.values.push(v.clone());
                            }
                        }
                    }
                    Some(_) => {
                        return Err(cerr(
                            file,
                            *line,
                            format!("type `{name}` is predefined as a structure, not an ENUM"),
                        ));
                    }
                }
            }
        }
        Ok(())
    }

    /// A predefined type may be declared once more by the program (the controller
    /// defines it in `$config.dat`, which real backups carry).
    fn may_redeclare(&mut self, name: &str) -> bool {
        self.system_types.contains(name) && self.redeclared.insert(name.to_string())
    }

    fn declare(
        &mut self,
        file: &Arc<str>,
        module: usize,
        global: bool,
        name: &str,
        line: u32,
        sym: Sym,
    ) -> Result<()> {
        check_name(file, line, name)?;
        if is_keyword(name) {
            return Err(cerr(file, line, format!("`{name}` is a reserved word")));
        }
        // A module's own name may hide a global one (as on the controller, where a data
        // list may redeclare e.g. XHOME of $config.dat); within one scope names are unique.
        let taken = if global {
            self.global_names.contains_key(name)
        } else {
            self.modules[module].names.contains_key(name)
        };
        if global && file.as_ref() == "$system.dat" {
            self.system_globals.insert(name.to_string());
        } else if taken && global && self.system_globals.remove(name) {
            self.global_names.insert(name.to_string(), sym);
            return Ok(());
        }
        if taken {
            return Err(cerr(file, line, format!("`{name}` declared twice")));
        }
        if global {
            self.global_names.insert(name.to_string(), sym);
        } else {
            self.modules[module].names.insert(name.to_string(), sym);
        }
        Ok(())
    }

    fn build(&mut self, parsed: &[Parsed]) -> Result<()> {
        // 1. Types.
        self.add_types(parsed)?;
        // 2. Data lists.
        for p in parsed {
            if let Some(d) = &p.ast.data {
                self.data_list(p, d)?;
            }
        }
        // 3. Routine signatures.
        for p in parsed {
            self.signatures(p)?;
        }
        self.routines = (0..self.sigs.len()).map(|_| None).collect();
        // 4. Bodies.
        self.bodies(parsed)
    }

    /// Step 1 of [`Builder::build`]: the types of every data list and routine.
    fn add_types(&mut self, parsed: &[Parsed]) -> Result<()> {
        for p in parsed {
            if let Some(d) = &p.ast.data {
                for t in &d.types {
                    self.add_type(&p.file, t)?;
                }
            }
            for r in &p.ast.routines {
                for t in &r.types {
                    self.add_type(&p.file, t)?;
                }
            }
        }
        Ok(())
    }

    /// Step 2 of [`Builder::build`]: one data list's name, signals, variables and
    /// initialisations.
    fn data_list(&mut self, p: &Parsed, d: &ast::DataList) -> Result<()> {
        check_name(&p.file, d.line, &d.name)?;
        if d.name != self.modules[p.module].name && is_module_ident(&self.modules[p.module].name) {
            return Err(cerr(
                &p.file,
                d.line,
                format!(
                    "DEFDAT `{}` is not named like its file (`{}`)",
                    d.name, self.modules[p.module].name
                ),
            ));
        }
        // A system data list (`$CONFIG`, `$MACHINE`, ...) declares global names.
        let system_list = d.name.starts_with('$');
        for sg in &d.signals {
            if sg.global && !d.public && !system_list {
                return Err(cerr(
                    &p.file,
                    sg.line,
                    "GLOBAL SIGNAL needs a PUBLIC data list (DEFDAT name PUBLIC)",
                ));
            }
            let sym = signal_sym(&p.file, sg)?;
            self.declare(
                &p.file,
                p.module,
                sg.global || system_list,
                &sg.name,
                sg.line,
                sym,
            )?;
        }
        for decl in &d.decls {
            if decl.global && !d.public && !system_list {
                return Err(cerr(
                    &p.file,
                    decl.line,
                    "GLOBAL data needs a PUBLIC data list (DEFDAT name PUBLIC)",
                ));
            }
            self.data_decl(p, decl, decl.global || system_list)?;
        }
        for (target, value, line) in &d.inits {
            self.data_init(p, target, value, *line)?;
        }
        Ok(())
    }

    /// One declaration of a data list: a global slot and initial value per item.
    fn data_decl(&mut self, p: &Parsed, decl: &ast::Decl, global: bool) -> Result<()> {
        let ty0 = self.resolve_type(&p.file, &decl.ty, &None)?;
        for it in &decl.items {
            let ty = match &it.dims {
                None => ty0.clone(),
                Some(d) if d.contains(&0) => {
                    return Err(cerr(&p.file, it.line, "a data list array needs a size"));
                }
                Some(d) => Type::Array(Box::new(ty0.clone()), d.clone()),
            };
            let slot = self.globals.len();
            self.declare(
                &p.file,
                p.module,
                global,
                &it.name,
                it.line,
                Sym::Global(slot),
            )?;
            let mut v = Value::fresh(&ty, &self.types);
            if let Some(init) = &it.init {
                let c = self.checker();
                let mut ctx = c.ctx(p.module, p.file.clone(), None, false);
                let e = c.expr_to(&mut ctx, init, &ty, it.line)?;
                let iv = const_eval(&e).ok_or_else(|| {
                    cerr(
                        &p.file,
                        it.line,
                        format!("initial value of `{}` is not a constant", it.name),
                    )
                })?;
                merge(&mut v, iv);
            } else if decl.constant && it.dims.is_none() {
                // A CONST array may be filled element by element below.
                return Err(cerr(
                    &p.file,
                    it.line,
                    format!("CONST `{}` needs a value", it.name),
                ));
            }
            self.globals.push(GlobalVar {
                name: it.name.clone(),
                ty,
                writable: !decl.constant,
            });
            self.init.push(v);
        }
        Ok(())
    }

    /// One initialisation of a data list (`target = value`, after the declarations).
    fn data_init(
        &mut self,
        p: &Parsed,
        target: &ast::Expr,
        value: &ast::Expr,
        line: u32,
    ) -> Result<()> {
        let c = self.checker();
        let mut ctx = c.ctx(p.module, p.file.clone(), None, false);
        // An initialisation, not a write: CONST arrays are filled this way.
        let (place, ty) = c.place(&mut ctx, target, false)?;
        let e = c.expr_to(&mut ctx, value, &ty, line)?;
        let v =
            const_eval(&e).ok_or_else(|| cerr(&p.file, line, "initial value is not a constant"))?;
        let Root::Global(slot) = place.root else {
            return Err(cerr(
                &p.file,
                line,
                "only data list variables can be initialised here",
            ));
        };
        let InitPath { idx, row } = init_path(&p.file, line, &place.steps)?;
        let mut slotv = &mut self.init[slot];
        for i in idx {
            slotv = match slotv {
                Value::Struct(f) | Value::Array(f) => &mut f[i],
                _ => return Err(cerr(&p.file, line, "not a structure or array")),
            };
        }
        if let Some((start, len)) = row {
            let (Value::Array(dst), Value::Array(src)) = (slotv, &v) else {
                return Err(cerr(&p.file, line, "a row takes a CHAR string"));
            };
            let Some(d) = dst.get_mut(start..start + len) else {
                return Err(cerr(&p.file, line, "index out of range"));
            };
            for (dv, sv) in d.iter_mut().zip(src.iter()) {
                merge(dv, sv.clone());
            }
            return Ok(());
        }
        merge(slotv, v);
        Ok(())
    }

    /// Step 3 of [`Builder::build`]: the signatures of a file's routines and its `EXT`
    /// names.
    fn signatures(&mut self, p: &Parsed) -> Result<()> {
        for (k, r) in p.ast.routines.iter().enumerate() {
            self.routine_sig(p, k, r)?;
        }
        for (name, line) in p
            .ast
            .exts
            .iter()
            .chain(p.ast.data.iter().flat_map(|d| d.exts.iter()))
        {
            check_name(&p.file, *line, name)?;
            self.ext_names.insert(name.clone());
        }
        Ok(())
    }

    /// Declare the `k`-th routine of a file and record its signature.
    fn routine_sig(&mut self, p: &Parsed, k: usize, r: &ast::Routine) -> Result<()> {
        let id = self.sigs.len();
        let modname = self.modules[p.module].name.clone();
        // The first routine is the module's main routine, callable from other
        // modules; controllers run it whatever its name (ROS-I's `ros_rsi.src`
        // holds `DEF RSI_AxisCorr`).
        let _ = is_module_ident(&modname);
        let global = r.global || k == 0;
        self.declare(&p.file, p.module, global, &r.name, r.line, Sym::Routine(id))?;
        let mut params = vec![];
        for prm in &r.params {
            check_name(&p.file, prm.line, &prm.name)?;
            let decl = r
                .decls
                .iter()
                .find_map(|d| d.items.iter().find(|i| i.name == prm.name).map(|i| (d, i)));
            let Some((d, item)) = decl else {
                return Err(cerr(
                    &p.file,
                    prm.line,
                    format!("parameter `{}` has no declaration", prm.name),
                ));
            };
            let ty = self.resolve_type(&p.file, &d.ty, &item.dims)?;
            if prm.array != matches!(ty, Type::Array(..)) {
                return Err(cerr(
                    &p.file,
                    prm.line,
                    format!(
                        "parameter `{}`: `[]` and its declaration disagree",
                        prm.name
                    ),
                ));
            }
            params.push((prm.mode, ty));
        }
        let ret = match &r.ret {
            None => None,
            Some((t, dims)) => {
                if dims.as_ref().is_some_and(|d| d.contains(&0)) {
                    return Err(cerr(&p.file, t.line, "a DEFFCT array type needs a size"));
                }
                Some(self.resolve_type(&p.file, t, dims)?)
            }
        };
        self.sigs.push(RoutineSig {
            name: r.name.clone(),
            params,
            ret,
        });
        Ok(())
    }

    /// Step 4 of [`Builder::build`]: each routine's body on its own (rayon's pool),
    /// against the names and signatures above; the first error and the warnings in the
    /// order of the files.
    fn bodies(&mut self, parsed: &[Parsed]) -> Result<()> {
        use rayon::prelude::*;
        let jobs: Vec<(&Parsed, &ast::Routine)> = parsed
            .iter()
            .flat_map(|p| p.ast.routines.iter().map(move |r| (p, r)))
            .collect();
        let this = &*self;
        let done: Vec<Result<(Option<ir::Routine>, Vec<Error>)>> = jobs
            .par_iter()
            .enumerate()
            .map(|(id, (p, r))| {
                let c = this.checker();
                let ir = c.routine(p.module, &p.file, r, &c.sigs[id])?;
                Ok((this.keep_bodies.then_some(ir), c.warnings.take()))
            })
            .collect();
        for (id, d) in done.into_iter().enumerate() {
            let (ir, w) = d?;
            self.routines[id] = ir;
            self.warnings.extend(w);
        }
        Ok(())
    }

    fn checker(&self) -> Checker<'_> {
        Checker {
            types: &self.types,
            globals: &self.globals,
            modules: &self.modules,
            global_names: &self.global_names,
            externals: &self.externals,
            ext_names: Some(&self.ext_names),
            strict: self.strict,
            warnings: RefCell::new(vec![]),
            sigs: self
                .sigs
                .iter()
                .map(|s| RoutineSig {
                    name: s.name.clone(),
                    params: s.params.clone(),
                    ret: s.ret.clone(),
                })
                .collect(),
        }
    }
}

/// A system data list's file (`$config.dat`, ...): its name starts with `$`.
fn is_system_list(file: &str) -> bool {
    let base = file.rsplit(['/', '\\']).next().unwrap_or(file);
    base.starts_with('$') && base != "$system.dat"
}

/// Number of `$ANOUT` channels (the system data list's `$ANOUT[32]`).
const ANOUT_COUNT: usize = 32;

/// The symbol of a `SIGNAL` declaration.
fn signal_sym(file: &Arc<str>, sg: &ast::SignalDecl) -> Result<Sym> {
    check_name(file, sg.line, &sg.name)?;
    if sg.io == "$ANOUT" {
        if sg.from as usize > ANOUT_COUNT {
            return Err(cerr(
                file,
                sg.line,
                format!(
                    "SIGNAL `{}`: $ANOUT[{}] beyond {ANOUT_COUNT}",
                    sg.name, sg.from
                ),
            ));
        }
        return Ok(Sym::Analog(sg.from as usize));
    }
    let d = if sg.io == "$IN" { Dyn::In } else { Dyn::Out };
    let (from, to) = (sg.from as usize, sg.to as usize);
    if to > IO_COUNT {
        return Err(cerr(
            file,
            sg.line,
            format!("SIGNAL `{}`: {}[{to}] beyond {IO_COUNT}", sg.name, sg.io),
        ));
    }
    Ok(Sym::Signal(d, from, to))
}

fn is_module_ident(s: &str) -> bool {
    !s.is_empty()
        && s.len() <= MAX_NAME
        && !s.as_bytes()[0].is_ascii_digit()
        && s.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'$')
}

/// Where a data list initialisation writes in its variable's value.
struct InitPath {
    /// Element indices, outermost first.
    idx: Vec<usize>,
    /// For `NAME[i,]="text"`: the row (first element, length).
    row: Option<(usize, usize)>,
}

/// The constant path of a data list initialisation's target.
fn init_path(file: &Arc<str>, line: u32, steps: &[Step]) -> Result<InitPath> {
    let mut idx = vec![];
    // `NAME[i,]="text"`: a row of a CHAR array (first element, length), as
    // `$config.dat` names its tools and bases (`TOOL_NAME[1,]="Tool_1"`).
    let mut row = None;
    for st in steps {
        match st {
            Step::Field(i) => idx.push(*i),
            Step::Row(es, dims) => {
                let mut ix: Vec<i64> = es
                    .iter()
                    .map(|e| const_eval(e).and_then(|v| v.as_i32()).map(i64::from))
                    .collect::<Option<_>>()
                    .ok_or_else(|| cerr(file, line, "index is not a constant"))?;
                ix.push(1);
                let start =
                    flat_index(&ix, dims).ok_or_else(|| cerr(file, line, "index out of range"))?;
                row = Some((start, dims[dims.len() - 1]));
            }
            Step::Index(es, dims) => {
                let ix: Option<Vec<i64>> = es
                    .iter()
                    .map(|e| const_eval(e).and_then(|v| v.as_i32()).map(i64::from))
                    .collect();
                let ix = ix.ok_or_else(|| cerr(file, line, "index is not a constant"))?;
                idx.push(
                    flat_index(&ix, dims).ok_or_else(|| cerr(file, line, "index out of range"))?,
                );
            }
        }
    }
    Ok(InitPath { idx, row })
}

/// 0-based flat index of 1-based indices, or None when out of range.
pub(crate) fn flat_index(ix: &[i64], dims: &[usize]) -> Option<usize> {
    let mut flat = 0usize;
    for (i, d) in ix.iter().zip(dims) {
        if *i < 1 || *i as u64 > *d as u64 {
            return None;
        }
        flat = flat * d + (*i as usize - 1);
    }
    Some(flat)
}

/// Merge `src` into `dst`: unset parts of `src` leave `dst` unchanged (aggregate
/// assignment semantics).
pub(crate) fn merge(dst: &mut Value, src: Value) {
    match (dst, src) {
        (_, Value::Unset) => {}
        (Value::Struct(d), Value::Struct(s)) if d.len() == s.len() => {
            for (dv, sv) in d.iter_mut().zip(s.into_vec()) {
                merge(dv, sv);
            }
        }
        (d, s) => *d = s,
    }
}

/// Value of a constant expression (literals, aggregates of literals, negation).
fn const_eval(e: &ir::Expr) -> Option<Value> {
    use ir::Expr as E;
    Some(match e {
        E::Const(v) => v.clone(),
        E::ToReal(x) => Value::Real(const_eval(x)?.as_f64()?),
        E::ToInt(x) => Value::Int(const_eval(x)?.as_f64()?.round() as i32),
        E::Unary(UnOp::Neg, x) => match const_eval(x)? {
            Value::Int(i) => Value::Int(i.checked_neg()?),
            Value::Real(r) => Value::Real(-r),
            _ => return None,
        },
        E::Unary(UnOp::Plus, x) => const_eval(x)?,
        E::Aggregate(t, fields) => {
            let mut v = (**t).clone();
            if let Value::Struct(f) = &mut v {
                for (i, fe) in fields {
                    merge(&mut f[*i], const_eval(fe)?);
                }
            }
            v
        }
        E::Convert(x, map) => {
            let Value::Struct(src) = const_eval(x)? else {
                return None;
            };
            Value::Struct(
                map.iter()
                    .map(|m| m.map_or(Value::Unset, |i| src[i].clone()))
                    .collect(),
            )
        }
        E::Chars(s, n) => {
            let mut v = Value::Array(vec![Value::Unset; *n].into_boxed_slice());
            v.set_text(s);
            v
        }
        _ => return None,
    })
}

struct Checker<'a> {
    types: &'a TypeTable,
    globals: &'a [GlobalVar],
    modules: &'a [ModuleScope],
    global_names: &'a HashMap<String, Sym>,
    externals: &'a HashMap<String, ExtSig>,
    /// Names declared `EXT` in the loaded files (for the message when none defines one).
    ext_names: Option<&'a HashSet<String>>,
    sigs: Vec<RoutineSig>,
    strict: bool,
    warnings: RefCell<Vec<Error>>,
}

enum Name {
    Var(Root, Type, bool),
    Routine(usize),
    Signal(Dyn, usize, usize),
    /// An analog SIGNAL: `$ANOUT[n]`.
    Analog(usize),
}

impl<'a> Checker<'a> {
    fn ctx(&self, module: usize, file: Arc<str>, ret: Option<Type>, _in_fct: bool) -> Ctx {
        Ctx {
            module,
            file,
            locals: HashMap::new(),
            signals: HashMap::new(),
            loops: 0,
            ret,
            labels: vec![],
            label_count: 0,
            label_names: HashSet::new(),
        }
    }

    fn show(&self, t: &Type) -> String {
        self.types.display(t)
    }

    fn lookup(&self, ctx: &Ctx, name: &str) -> Option<Name> {
        if let Some(l) = ctx.locals.get(name) {
            return Some(Name::Var(Root::Local(l.slot), l.ty.clone(), true));
        }
        match ctx.signals.get(name) {
            Some(&Sym::Signal(d, a, b)) => return Some(Name::Signal(d, a, b)),
            Some(&Sym::Analog(n)) => return Some(Name::Analog(n)),
            _ => {}
        }
        let sym = self
            .modules
            .get(ctx.module)
            .and_then(|m| m.names.get(name))
            .or_else(|| self.global_names.get(name))?;
        Some(match sym {
            Sym::Global(g) => Name::Var(
                Root::Global(*g),
                self.globals[*g].ty.clone(),
                self.globals[*g].writable,
            ),
            Sym::Dyn(d) => Name::Var(Root::Dyn(*d), dyn_type(*d), dyn_writable(*d)),
            Sym::Routine(r) => Name::Routine(*r),
            Sym::Signal(d, a, b) => Name::Signal(*d, *a, *b),
            Sym::Analog(n) => Name::Analog(*n),
        })
    }

    fn routine(
        &self,
        module: usize,
        file: &Arc<str>,
        r: &ast::Routine,
        sig: &RoutineSig,
    ) -> Result<ir::Routine> {
        let mut ctx = self.ctx(module, file.clone(), sig.ret.clone(), r.ret.is_some());
        let mut locals = vec![];
        for (prm, (_, ty)) in r.params.iter().zip(&sig.params) {
            ctx.locals.insert(
                prm.name.clone(),
                Local {
                    slot: locals.len(),
                    ty: ty.clone(),
                },
            );
            locals.push(Value::fresh(ty, self.types));
        }
        for sg in &r.signals {
            if sg.global {
                return Err(cerr(
                    file,
                    sg.line,
                    "GLOBAL declarations belong in a PUBLIC data list",
                ));
            }
            let sym = signal_sym(file, sg)?;
            if ctx.signals.insert(sg.name.clone(), sym).is_some() {
                return Err(cerr(file, sg.line, format!("`{}` declared twice", sg.name)));
            }
        }
        self.declare_locals(&mut ctx, r, &mut locals)?;
        let body = self.block(&mut ctx, &r.body)?;
        Ok(ir::Routine {
            name: r.name.clone(),
            file: file.clone(),
            line: r.line,
            end_line: r.end_line,
            params: sig.params.clone(),
            ret: sig.ret.clone(),
            locals,
            body,
        })
    }

    /// Declare a routine's local variables (not its parameters) with their initial
    /// values, after the parameters' slots.
    fn declare_locals(
        &self,
        ctx: &mut Ctx,
        r: &ast::Routine,
        locals: &mut Vec<Value>,
    ) -> Result<()> {
        let file = &ctx.file.clone();
        for d in &r.decls {
            if d.global {
                return Err(cerr(
                    file,
                    d.line,
                    "GLOBAL declarations belong in a PUBLIC data list",
                ));
            }
            for it in &d.items {
                if r.params.iter().any(|p| p.name == it.name) {
                    continue;
                }
                check_name(file, it.line, &it.name)?;
                if is_keyword(&it.name) {
                    return Err(cerr(
                        file,
                        it.line,
                        format!("`{}` is a reserved word", it.name),
                    ));
                }
                if ctx.locals.contains_key(&it.name) {
                    return Err(cerr(file, it.line, format!("`{}` declared twice", it.name)));
                }
                if it.dims.as_ref().is_some_and(|d| d.contains(&0)) {
                    return Err(cerr(
                        file,
                        it.line,
                        format!("array `{}` needs a size", it.name),
                    ));
                }
                let base =
                    self.types.named(&d.ty.name).cloned().ok_or_else(|| {
                        cerr(file, d.line, format!("unknown type `{}`", d.ty.name))
                    })?;
                check_name(file, d.line, &d.ty.name)?;
                let ty = match &it.dims {
                    None => base,
                    Some(dims) => Type::Array(Box::new(base), dims.clone()),
                };
                let mut v = Value::fresh(&ty, self.types);
                if let Some(init) = &it.init {
                    let e = self.expr_to(ctx, init, &ty, it.line)?;
                    let iv = const_eval(&e).ok_or_else(|| {
                        cerr(
                            file,
                            it.line,
                            format!("initial value of `{}` is not a constant", it.name),
                        )
                    })?;
                    merge(&mut v, iv);
                }
                ctx.locals.insert(
                    it.name.clone(),
                    Local {
                        slot: locals.len(),
                        ty,
                    },
                );
                locals.push(v);
            }
        }
        Ok(())
    }

    /// A block: its labels are visible to `GOTO`s in it and in the blocks it holds (a
    /// jump may leave blocks, never enter one). A statement naming a system variable
    /// this interpreter does not model is kept as [`S::Unknown`] with a warning, unless
    /// the load is strict.
    fn block(&self, ctx: &mut Ctx, b: &[ast::Stmt]) -> Result<Vec<ir::Stmt>> {
        let mut labels = vec![];
        for s in b {
            if let StmtKind::Label(n) = &s.kind {
                check_name(&ctx.file, s.line, n)?;
                if !ctx.label_names.insert(n.clone()) {
                    return Err(cerr(
                        &ctx.file,
                        s.line,
                        format!("label `{n}` declared twice"),
                    ));
                }
                labels.push((n.clone(), ctx.label_count));
                ctx.label_count += 1;
            }
        }
        ctx.labels.push(labels);
        let out = self.block_stmts(ctx, b);
        ctx.labels.pop();
        out
    }

    fn block_stmts(&self, ctx: &mut Ctx, b: &[ast::Stmt]) -> Result<Vec<ir::Stmt>> {
        let mut out = Vec::with_capacity(b.len());
        for s in b {
            let st = match self.stmt(ctx, s) {
                Err(e) if !self.strict && e.message.starts_with(UNKNOWN_SYS) => {
                    let msg = e.message.clone();
                    self.warnings.borrow_mut().push(e);
                    S::Unknown(msg)
                }
                r => r?,
            };
            out.push(ir::Stmt {
                line: s.line,
                s: st,
            });
        }
        Ok(out)
    }

    /// The error for a `$NAME` this interpreter does not model.
    fn unknown_sys(&self, file: &Arc<str>, line: u32, name: &str) -> Error {
        cerr(
            file,
            line,
            format!("{UNKNOWN_SYS} `{name}` is not modelled by this interpreter"),
        )
    }

    fn cond(&self, ctx: &mut Ctx, e: &ast::Expr, what: &str) -> Result<ir::Expr> {
        let (x, t) = self.expr(ctx, e, None)?;
        if t != Type::Bool {
            return Err(cerr(
                &ctx.file,
                e.line,
                format!(
                    "{what} must be BOOL, not {} (KRL compares last: write (A > 1) AND (B < 2))",
                    self.show(&t)
                ),
            ));
        }
        Ok(x)
    }

    fn stmt(&self, ctx: &mut Ctx, s: &ast::Stmt) -> Result<S> {
        let file = ctx.file.clone();
        let line = s.line;
        Ok(match &s.kind {
            StmtKind::Assign(t, v) => self.assign(ctx, t, v, line)?,
            StmtKind::Call(name, args) => {
                check_name(&file, line, name)?;
                if name == "BAS" && self.lookup(ctx, name).is_none() {
                    return self.bas(ctx, args, line);
                }
                let (e, _) = self.call(ctx, name, args, line, false)?;
                S::Eval(e)
            }
            StmtKind::If(c, t, e) => {
                let c = self.cond(ctx, c, "an IF condition")?;
                S::If(c, self.block(ctx, t)?, self.block(ctx, e)?)
            }
            StmtKind::Switch(e, cases, default) => {
                self.switch(ctx, e, cases, default.as_deref(), line)?
            }
            StmtKind::For(v, a, b, step, body) => {
                let place = self.for_counter(ctx, v, line)?;
                let a = self.expr_to(ctx, a, &Type::Int, line)?;
                let b = self.expr_to(ctx, b, &Type::Int, line)?;
                let step = self.for_step(ctx, step.as_deref(), line)?;
                S::For(place, a, b, step, self.loop_body(ctx, body)?)
            }
            StmtKind::Loop(body) => S::Loop(self.loop_body(ctx, body)?),
            StmtKind::While(c, body) => {
                let c = self.cond(ctx, c, "a WHILE condition")?;
                S::While(c, self.loop_body(ctx, body)?)
            }
            StmtKind::Repeat(body, c) => {
                let b = self.loop_body(ctx, body);
                let c = self.cond(ctx, c, "an UNTIL condition")?;
                S::Repeat(b?, c)
            }
            StmtKind::Exit => {
                if ctx.loops == 0 {
                    return Err(cerr(&file, line, "EXIT outside a loop"));
                }
                S::Exit
            }
            StmtKind::WaitFor(c) => S::WaitFor(self.cond(ctx, c, "a WAIT FOR condition")?),
            StmtKind::WaitSec(e) => S::WaitSec(self.expr_to(ctx, e, &Type::Real, line)?),
            StmtKind::Halt => S::Halt,
            StmtKind::Continue => S::Nop,
            StmtKind::Return(e) => match (e, ctx.ret.clone()) {
                (None, None) => S::Return(None),
                (Some(e), Some(t)) => S::Return(Some(self.expr_to(ctx, e, &t, line)?)),
                (None, Some(_)) => {
                    return Err(cerr(&file, line, "RETURN in a DEFFCT needs a value"));
                }
                (Some(_), None) => {
                    return Err(cerr(&file, line, "RETURN with a value outside a DEFFCT"));
                }
            },
            StmtKind::InterruptDecl(n, c, name, args) => {
                self.interrupt_decl(ctx, n, c, name, args, line)?
            }
            StmtKind::InterruptCtl(what, n) => {
                let n = match n {
                    None => None,
                    Some(e) => Some(self.expr_to(ctx, e, &Type::Int, line)?),
                };
                S::InterruptCtl(what.clone(), n)
            }
            StmtKind::Motion(m) => S::Motion(Box::new(self.motion(ctx, m, line)?)),
            _ => self.stmt_more(ctx, s)?,
        })
    }

    /// The body of a loop (`EXIT` may leave it).
    fn loop_body(&self, ctx: &mut Ctx, body: &[ast::Stmt]) -> Result<Vec<ir::Stmt>> {
        ctx.loops += 1;
        let b = self.block(ctx, body);
        ctx.loops -= 1;
        b
    }

    /// `SWITCH e CASE ... DEFAULT ... ENDSWITCH`: constant, distinct CASE values of the
    /// selector's type.
    fn switch(
        &self,
        ctx: &mut Ctx,
        e: &ast::Expr,
        cases: &[(Vec<ast::Expr>, Vec<ast::Stmt>, u32)],
        default: Option<&[ast::Stmt]>,
        line: u32,
    ) -> Result<S> {
        let file = ctx.file.clone();
        let (x, t) = self.expr(ctx, e, None)?;
        if !matches!(t, Type::Int | Type::Char | Type::Enum(_)) {
            return Err(cerr(
                &file,
                line,
                format!("SWITCH needs INT, CHAR or an ENUM, not {}", self.show(&t)),
            ));
        }
        let mut out = vec![];
        let mut seen: Vec<Value> = vec![];
        for (vals, body, cline) in cases {
            let mut vs = vec![];
            for v in vals {
                let ce = self.expr_to(ctx, v, &t, *cline)?;
                let cv = const_eval(&ce)
                    .ok_or_else(|| cerr(&file, *cline, "a CASE value must be a constant"))?;
                if seen.contains(&cv) {
                    return Err(cerr(&file, *cline, "CASE value given twice"));
                }
                seen.push(cv.clone());
                vs.push(cv);
            }
            out.push((vs, self.block(ctx, body)?));
        }
        let d = match default {
            Some(b) => self.block(ctx, b)?,
            None => vec![],
        };
        Ok(S::Switch(x, out, d))
    }

    /// The counter of a `FOR`: a writable INT variable.
    fn for_counter(&self, ctx: &mut Ctx, v: &str, line: u32) -> Result<Place> {
        let file = ctx.file.clone();
        check_name(&file, line, v)?;
        let name_expr = ast::Expr {
            kind: ExprKind::Name(v.to_string()),
            line,
        };
        let (place, ty) = self.place(ctx, &name_expr, true)?;
        if ty != Type::Int {
            return Err(cerr(
                &file,
                line,
                format!("FOR counter `{v}` must be INT, not {}", self.show(&ty)),
            ));
        }
        Ok(place)
    }

    /// The `STEP` of a `FOR`: an INT constant other than 0 (1 when not given).
    fn for_step(&self, ctx: &mut Ctx, step: Option<&ast::Expr>, line: u32) -> Result<i32> {
        let file = ctx.file.clone();
        Ok(match step {
            None => 1,
            Some(e) => {
                let ce = self.expr_to(ctx, e, &Type::Int, line)?;
                match const_eval(&ce) {
                    Some(Value::Int(0)) => {
                        return Err(cerr(&file, line, "STEP must not be 0"));
                    }
                    Some(Value::Int(i)) => i,
                    _ => return Err(cerr(&file, line, "STEP must be an INT constant")),
                }
            }
        })
    }

    /// `INTERRUPT DECL n WHEN c DO call`: the condition and the call are checked in the
    /// global scope; the call is to a KRL routine.
    fn interrupt_decl(
        &self,
        ctx: &mut Ctx,
        n: &ast::Expr,
        c: &ast::Expr,
        name: &str,
        args: &[ast::Expr],
        line: u32,
    ) -> Result<S> {
        let n = self.expr_to(ctx, n, &Type::Int, line)?;
        let saved = std::mem::take(&mut ctx.locals);
        let c = self.cond(ctx, c, "an interrupt condition");
        let call = self.call(ctx, name, args, line, false);
        ctx.locals = saved;
        let c = c?;
        let (call, _) = call?;
        let ir::Expr::Call(r, args) = call else {
            return Err(cerr(
                &ctx.file,
                line,
                format!("interrupt routine `{name}` must be a KRL routine"),
            ));
        };
        Ok(S::InterruptDecl(n, c, r, args))
    }

    /// Statements beyond the basic ones: spline blocks, jumps, triggers, error handling.
    fn stmt_more(&self, ctx: &mut Ctx, s: &ast::Stmt) -> Result<S> {
        let file = ctx.file.clone();
        let line = s.line;
        Ok(match &s.kind {
            StmtKind::Spline(body, with, approx) => {
                let _ = approx;
                // The block's segments run as their end points; `WITH` of the block
                // applies to each segment.
                let mut out = vec![];
                for seg in body {
                    let ok = match &seg.kind {
                        StmtKind::Motion(m) => {
                            matches!(m.word.as_str(), "SPL" | "SLIN" | "SCIRC" | "SPTP")
                        }
                        StmtKind::Trigger(_) => true,
                        _ => false,
                    };
                    if !ok {
                        return Err(cerr(
                            &file,
                            seg.line,
                            "a spline block holds SPL, SLIN, SCIRC (or SPTP) segments and TRIGGERs",
                        ));
                    }
                    let mut st = self.stmt(ctx, seg)?;
                    if let S::Motion(m) = &mut st {
                        let mut w = self.with_list(ctx, with, line)?;
                        w.append(&mut m.with);
                        m.with = w;
                    }
                    out.push(ir::Stmt {
                        line: seg.line,
                        s: st,
                    });
                }
                S::Block(out)
            }
            StmtKind::Brake => S::Brake,
            StmtKind::Label(n) => {
                let k = ctx
                    .labels
                    .last()
                    .and_then(|l| l.iter().find(|(m, _)| m == n))
                    .map(|(_, k)| *k)
                    .ok_or_else(|| cerr(&file, line, format!("label `{n}` out of place")))?;
                S::Label(k)
            }
            StmtKind::Goto(n) => {
                check_name(&file, line, n)?;
                let k = ctx
                    .labels
                    .iter()
                    .flatten()
                    .find(|(m, _)| m == n)
                    .map(|(_, k)| *k)
                    .ok_or_else(|| {
                        cerr(
                            &file,
                            line,
                            format!(
                                "GOTO `{n}`: no such label in this block or a block around it \
                                 (a jump cannot enter a block or another routine)"
                            ),
                        )
                    })?;
                S::Goto(k)
            }
            StmtKind::Trigger(t) => self.trigger(ctx, t, line)?,
            StmtKind::OnErrorProceed => S::OnErrorProceed,
            StmtKind::Confirm(e) => {
                // No acknowledgeable messages exist in the model: the number is checked.
                S::Eval(self.expr_to(ctx, e, &Type::Int, line)?)
            }
            StmtKind::Resume => S::Resume,
            _ => return Err(cerr(&file, line, "statement not checked")),
        })
    }

    /// `TRIGGER WHEN DISTANCE|PATH = ... DO action`.
    fn trigger(&self, ctx: &mut Ctx, t: &ast::TriggerStmt, line: u32) -> Result<S> {
        let file = ctx.file.clone();
        let at = self.expr_to(ctx, &t.at, &Type::Real, line)?;
        let at = const_eval(&at).and_then(|v| v.as_f64());
        let end = match (t.path, at) {
            (false, Some(0.0)) => false,
            (false, Some(1.0)) => true,
            (false, _) => {
                return Err(cerr(&file, line, "TRIGGER DISTANCE must be 0 or 1"));
            }
            // PATH = mm from the end point (negative: before it).
            (true, Some(p)) => p >= 0.0,
            (true, None) => {
                return Err(cerr(&file, line, "TRIGGER PATH must be a constant"));
            }
        };
        self.expr_to(ctx, &t.delay, &Type::Real, line)?;
        // The action runs when the motion reaches the point, in the global scope
        // (this interpreter refuses locals there, as in interrupt conditions).
        let saved = std::mem::take(&mut ctx.locals);
        let action = self.stmt(ctx, &t.action);
        ctx.locals = saved;
        let action = action?;
        if !matches!(action, S::Assign(..) | S::Merge(..) | S::Eval(_)) {
            return Err(cerr(
                &file,
                line,
                "a TRIGGER action is an assignment or a call",
            ));
        }
        Ok(S::Trigger(end, Box::new(ir::Stmt { line, s: action })))
    }

    fn with_list(
        &self,
        ctx: &mut Ctx,
        with: &[(ast::Expr, ast::Expr)],
        line: u32,
    ) -> Result<Vec<(Place, ir::Expr, bool)>> {
        let mut out = vec![];
        for (t, v) in with {
            let (p, ty) = self.place(ctx, t, true)?;
            if !p.name.starts_with('$') {
                return Err(cerr(
                    &ctx.file,
                    line,
                    format!("WITH sets system variables, not `{}`", p.name),
                ));
            }
            let agg = matches!(v.kind, ExprKind::Aggregate(..));
            out.push((p, self.expr_to(ctx, v, &ty, line)?, agg));
        }
        Ok(out)
    }

    /// A motion statement: the target's type decides Cartesian or axis motion; an
    /// untyped aggregate is an E6AXIS when it names only axes, else an E6POS.
    fn motion(&self, ctx: &mut Ctx, m: &ast::MotionStmt, line: u32) -> Result<ir::Motion> {
        let file = ctx.file.clone();
        let (x, t) = self.motion_target(ctx, &m.target)?;
        let cart = TypeTable::is_cartesian(&t);
        if !cart && !TypeTable::is_axis(&t) {
            return Err(cerr(
                &file,
                line,
                format!(
                    "motion target must be FRAME, POS, E6POS, AXIS or E6AXIS, not {}",
                    self.show(&t)
                ),
            ));
        }
        if m.kind == ast::MotionKind::Lin && !cart {
            return Err(cerr(
                &file,
                line,
                format!(
                    "{} needs a Cartesian target (FRAME, POS, E6POS), not {}",
                    m.word,
                    self.show(&t)
                ),
            ));
        }
        let aux = match &m.aux {
            None => None,
            Some(a) => {
                let (ax, at) = self.motion_target(ctx, a)?;
                if !TypeTable::is_cartesian(&at) {
                    return Err(cerr(
                        &file,
                        line,
                        format!("the {} auxiliary point must be Cartesian", m.word),
                    ));
                }
                Some(ax)
            }
        };
        let ca = match &m.ca {
            None => None,
            Some(e) => Some(self.expr_to(ctx, e, &Type::Real, line)?),
        };
        let with = self.with_list(ctx, &m.with, line)?;
        let word = MOTION_WORDS
            .iter()
            .find(|w| **w == m.word)
            .copied()
            .unwrap_or("PTP");
        Ok(ir::Motion {
            word,
            kind: m.kind,
            target: x,
            cart,
            aux,
            ca,
            rel: m.rel,
            approx: m.approx,
            with,
        })
    }

    fn motion_target(&self, ctx: &mut Ctx, target: &ast::Expr) -> Result<(ir::Expr, Type)> {
        Ok(match &target.kind {
            ExprKind::Aggregate(None, items) => {
                let axis = items
                    .iter()
                    .all(|(n, _)| self.types.structs[types::E6AXIS].field(n).is_some());
                let st = if axis { types::E6AXIS } else { types::E6POS };
                let x = self.aggregate(ctx, items, st, target.line)?;
                (x, Type::Struct(st))
            }
            _ => self.expr(ctx, target, None)?,
        })
    }

    fn bas(&self, ctx: &mut Ctx, args: &[ast::Expr], line: u32) -> Result<S> {
        let file = &ctx.file;
        let cmd = match args.first().map(|a| &a.kind) {
            Some(ExprKind::Enum(c)) => c.clone(),
            _ => {
                return Err(cerr(
                    file,
                    line,
                    "BAS needs a command (#INITMOV, #TOOL, ...) as its first argument",
                ));
            }
        };
        let Some((_, bas)) = BAS_COMMANDS.iter().find(|(n, _)| *n == cmd) else {
            return Err(cerr(
                file,
                line,
                format!("BAS command #{cmd} is not supported by this interpreter"),
            ));
        };
        if args.len() > 2 {
            return Err(cerr(
                file,
                line,
                "BAS takes a command and at most one value",
            ));
        }
        let v = match args.get(1) {
            None => None,
            Some(e) => Some(self.expr_to(ctx, e, &Type::Real, line)?),
        };
        let needs = matches!(
            bas,
            Bas::VelPtp
                | Bas::AccPtp
                | Bas::VelCp
                | Bas::AccCp
                | Bas::Tool
                | Bas::Base
                | Bas::PtpParams
                | Bas::CpParams
        );
        if needs && v.is_none() {
            return Err(cerr(
                &ctx.file,
                line,
                format!("BAS(#{cmd}, value) needs a value"),
            ));
        }
        Ok(S::Bas(*bas, v))
    }

    fn assign(&self, ctx: &mut Ctx, t: &ast::Expr, v: &ast::Expr, line: u32) -> Result<S> {
        let (place, ty) = self.place(ctx, t, true)?;
        if let Type::Array(elem, _) = &ty
            && **elem != Type::Char
        {
            return Err(cerr(
                &ctx.file,
                line,
                format!(
                    "`{}` is an array: arrays are assigned element by element (only a CHAR array takes a string)",
                    place.name
                ),
            ));
        }
        let agg = matches!(v.kind, ExprKind::Aggregate(..));
        let x = self.expr_to(ctx, v, &ty, line)?;
        Ok(if agg {
            S::Merge(place, x)
        } else {
            S::Assign(place, x)
        })
    }

    /// An assignable place and its type.
    fn place(&self, ctx: &mut Ctx, e: &ast::Expr, write: bool) -> Result<(Place, Type)> {
        let file = ctx.file.clone();
        match &e.kind {
            ExprKind::Name(n) => self.name_place(ctx, n, e.line, write),
            ExprKind::Index(b, idx) if idx.last().is_some_and(|i| i.kind == ExprKind::Omitted) => {
                self.row_place(ctx, e, b, idx, write)
            }
            ExprKind::Index(b, idx) => self.index_place(ctx, e, b, idx, write),
            ExprKind::Field(b, f) => {
                let (mut p, ty) = self.place_inner(ctx, b, write)?;
                if matches!(p.root, Root::Dyn(_)) && write {
                    return Err(cerr(
                        &file,
                        e.line,
                        format!("`{}` is write-protected", p.name),
                    ));
                }
                let Type::Struct(s) = ty else {
                    return Err(cerr(
                        &file,
                        e.line,
                        format!("`{}` is {}, not a structure", p.name, self.show(&ty)),
                    ));
                };
                let sd = &self.types.structs[s];
                let Some(i) = sd.field(f) else {
                    return Err(cerr(
                        &file,
                        e.line,
                        format!("{} has no component `{f}`", sd.name),
                    ));
                };
                p.steps.push(Step::Field(i));
                Ok((p, sd.fields[i].1.clone()))
            }
            _ => Err(cerr(&file, e.line, "not a variable")),
        }
    }

    /// The place a name stands for: a variable (a system variable is written element by
    /// element), or a SIGNAL.
    fn name_place(&self, ctx: &Ctx, n: &str, line: u32, write: bool) -> Result<(Place, Type)> {
        let file = ctx.file.clone();
        check_name(&file, line, n)?;
        match self.lookup(ctx, n) {
            Some(Name::Var(root, ty, writable)) => {
                if write && !writable {
                    return Err(cerr(&file, line, format!("`{n}` is write-protected")));
                }
                if write && matches!(root, Root::Dyn(_)) {
                    return Err(cerr(
                        &file,
                        line,
                        format!("`{n}` can only be written element by element"),
                    ));
                }
                Ok((
                    Place {
                        root,
                        steps: vec![],
                        name: Arc::from(n),
                    },
                    ty,
                ))
            }
            Some(Name::Routine(_)) => Err(cerr(
                &file,
                line,
                format!("`{n}` is a routine, not a variable"),
            )),
            Some(Name::Signal(d, a, b)) => self.signal_place((&file, line), n, (d, a, b), write),
            Some(Name::Analog(ch)) => self.analog_place(ctx, &file, line, n, ch),
            None if n.starts_with('$') => Err(self.unknown_sys(&file, line, n)),
            None => Err(cerr(&file, line, format!("`{n}` is not declared"))),
        }
    }

    /// The place of the array `b` that `e` indexes, with its element type and dimensions.
    fn array_base(
        &self,
        ctx: &mut Ctx,
        e: &ast::Expr,
        b: &ast::Expr,
        write: bool,
    ) -> Result<(Place, Box<Type>, Vec<usize>)> {
        let (p, ty) = self.place_inner(ctx, b, write)?;
        let Type::Array(elem, dims) = ty else {
            return Err(cerr(
                &ctx.file,
                e.line,
                format!("`{}` is not an array", p.name),
            ));
        };
        Ok((p, elem, dims))
    }

    /// `NAME[i, ...]`: an element (all indices given) or `NAME[]`, the whole array.
    fn index_place(
        &self,
        ctx: &mut Ctx,
        e: &ast::Expr,
        b: &ast::Expr,
        idx: &[ast::Expr],
        write: bool,
    ) -> Result<(Place, Type)> {
        let file = ctx.file.clone();
        let (mut p, elem, dims) = self.array_base(ctx, e, b, write)?;
        if idx.is_empty() {
            // `NAME[]`: the whole array (a string, or an array argument such
            // as SET_KRLMSG's parameters; `assign` refuses assigning one).
            return Ok((p, Type::Array(elem, dims)));
        }
        if idx.len() != dims.len() {
            return Err(cerr(
                &file,
                e.line,
                format!(
                    "`{}` has {} dimension(s), {} index(es) given",
                    p.name,
                    dims.len(),
                    idx.len()
                ),
            ));
        }
        let mut xs = vec![];
        for i in idx {
            xs.push(self.expr_to(ctx, i, &Type::Int, e.line)?);
        }
        if matches!(p.root, Root::Dyn(_)) {
            if !p.steps.is_empty() {
                return Err(cerr(&file, e.line, "unsupported access"));
            }
        } else if dims.contains(&0) {
            // Array parameter of any length: the length is known only when running.
        }
        p.steps.push(Step::Index(xs, dims));
        Ok((p, *elem))
    }

    /// The place of an analog SIGNAL: the REAL `$ANOUT[ch]` of the system data list.
    fn analog_place(
        &self,
        ctx: &Ctx,
        file: &Arc<str>,
        line: u32,
        n: &str,
        ch: usize,
    ) -> Result<(Place, Type)> {
        let Some(Name::Var(root, Type::Array(elem, dims), _)) = self.lookup(ctx, "$ANOUT") else {
            return Err(cerr(
                file,
                line,
                format!("SIGNAL `{n}`: $ANOUT is not declared"),
            ));
        };
        let idx = ir::Expr::Const(Value::Int(ch as i32));
        Ok((
            Place {
                root,
                steps: vec![Step::Index(vec![idx], dims)],
                name: Arc::from(n),
            },
            *elem,
        ))
    }

    /// The place of a SIGNAL `n` over bits `a..=b` of `d` (its declaration, `(d, a, b)`):
    /// one bit is that `$IN[n]`/`$OUT[n]` (BOOL); a range is an INT over its bits.
    fn signal_place(
        &self,
        (file, line): (&Arc<str>, u32),
        n: &str,
        (d, a, b): (Dyn, usize, usize),
        write: bool,
    ) -> Result<(Place, Type)> {
        if write && d == Dyn::In {
            return Err(cerr(
                file,
                line,
                format!("`{n}` is an input SIGNAL (write-protected)"),
            ));
        }
        let name: Arc<str> = Arc::from(n);
        if a == b {
            let idx = ir::Expr::Const(Value::Int(a as i32));
            return Ok((
                Place {
                    root: Root::Dyn(d),
                    steps: vec![Step::Index(vec![idx], vec![IO_COUNT])],
                    name,
                },
                Type::Bool,
            ));
        }
        Ok((
            Place {
                root: Root::Signal(d, a, b),
                steps: vec![],
                name,
            },
            Type::Int,
        ))
    }

    /// `NAME[i,]` (`NAME[i,j,]`): a row of the last dimension, a 1-dimensional array.
    fn row_place(
        &self,
        ctx: &mut Ctx,
        e: &ast::Expr,
        b: &ast::Expr,
        idx: &[ast::Expr],
        write: bool,
    ) -> Result<(Place, Type)> {
        let file = ctx.file.clone();
        let (mut p, elem, dims) = self.array_base(ctx, e, b, write)?;
        let given = &idx[..idx.len() - 1];
        if matches!(p.root, Root::Dyn(_)) || dims.len() < 2 || given.len() != dims.len() - 1 {
            return Err(cerr(
                &file,
                e.line,
                format!(
                    "partial index of `{}`: give all indices but the last of a {}-dimensional array",
                    p.name,
                    dims.len()
                ),
            ));
        }
        let mut xs = vec![];
        for i in given {
            if i.kind == ExprKind::Omitted {
                return Err(cerr(&file, e.line, "only the last index may be left out"));
            }
            xs.push(self.expr_to(ctx, i, &Type::Int, e.line)?);
        }
        let last = dims[dims.len() - 1];
        p.steps.push(Step::Row(xs, dims));
        Ok((p, Type::Array(elem, vec![last])))
    }

    fn place_inner(&self, ctx: &mut Ctx, e: &ast::Expr, write: bool) -> Result<(Place, Type)> {
        match &e.kind {
            ExprKind::Name(n) => {
                check_name(&ctx.file, e.line, n)?;
                match self.lookup(ctx, n) {
                    Some(Name::Var(root, ty, writable)) => {
                        if write && !writable {
                            return Err(cerr(
                                &ctx.file,
                                e.line,
                                format!("`{n}` is write-protected"),
                            ));
                        }
                        Ok((
                            Place {
                                root,
                                steps: vec![],
                                name: Arc::from(n.as_str()),
                            },
                            ty,
                        ))
                    }
                    Some(Name::Routine(_)) => Err(cerr(
                        &ctx.file,
                        e.line,
                        format!("`{n}` is a routine, not a variable"),
                    )),
                    Some(Name::Signal(..) | Name::Analog(_)) => Err(cerr(
                        &ctx.file,
                        e.line,
                        format!("`{n}` is a SIGNAL, not an array or structure"),
                    )),
                    None if n.starts_with('$') => Err(self.unknown_sys(&ctx.file, e.line, n)),
                    None => Err(cerr(&ctx.file, e.line, format!("`{n}` is not declared"))),
                }
            }
            _ => self.place(ctx, e, write),
        }
    }

    /// Check `e` and convert it to `ty` (assignment rules).
    fn expr_to(&self, ctx: &mut Ctx, e: &ast::Expr, ty: &Type, line: u32) -> Result<ir::Expr> {
        if let (ExprKind::Aggregate(None, items), Type::Struct(s)) = (&e.kind, ty) {
            return self.aggregate(ctx, items, *s, e.line);
        }
        let (x, from) = self.expr(ctx, e, Some(ty))?;
        self.convert(&ctx.file, line, x, &from, ty)
    }

    fn convert(
        &self,
        file: &Arc<str>,
        line: u32,
        x: ir::Expr,
        from: &Type,
        to: &Type,
    ) -> Result<ir::Expr> {
        use ir::Expr as E;
        if from == to {
            return Ok(x);
        }
        let mismatch = || {
            cerr(
                file,
                line,
                format!(
                    "type mismatch: {} cannot be assigned to {}",
                    self.show(from),
                    self.show(to)
                ),
            )
        };
        Ok(match (from, to) {
            (Type::Int, Type::Real) => E::ToReal(Box::new(x)),
            (Type::Real, Type::Int) => E::ToInt(Box::new(x)),
            (Type::Str(n), Type::Array(e, d)) if **e == Type::Char && d.len() == 1 => {
                let E::Const(Value::Str(s)) = x else {
                    return Err(mismatch());
                };
                if d[0] == 0 {
                    return Ok(E::Const(Value::Str(s)));
                }
                if *n > d[0] {
                    return Err(cerr(
                        file,
                        line,
                        format!("string of {n} characters does not fit {}", self.show(to)),
                    ));
                }
                E::Chars(s, d[0])
            }
            (Type::Str(1), Type::Char) => {
                let E::Const(Value::Str(s)) = x else {
                    return Err(mismatch());
                };
                E::Const(Value::Char(s.as_bytes()[0]))
            }
            (Type::EnumLit(n), Type::Enum(e)) => {
                let ed = &self.types.enums[*e];
                if !ed.open && !ed.values.contains(n) {
                    return Err(cerr(
                        file,
                        line,
                        format!("#{n} is not a value of {}", ed.name),
                    ));
                }
                x
            }
            (Type::Struct(a), Type::Struct(b)) => {
                let fam = |s: usize| match s {
                    types::FRAME | types::POS | types::E6POS => 1,
                    types::AXIS | types::E6AXIS => 2,
                    _ => 0,
                };
                if fam(*a) == 0 || fam(*a) != fam(*b) {
                    return Err(mismatch());
                }
                let src = &self.types.structs[*a];
                let map: Vec<Option<usize>> = self.types.structs[*b]
                    .fields
                    .iter()
                    .map(|(n, _)| src.field(n))
                    .collect();
                E::Convert(Box::new(x), map.into())
            }
            (Type::Array(e1, d1), Type::Array(e2, d2))
                if e1 == e2 && d2.len() == 1 && d2[0] == 0 && d1.len() == 1 =>
            {
                x
            }
            _ => return Err(mismatch()),
        })
    }

    fn aggregate(
        &self,
        ctx: &mut Ctx,
        items: &[(String, ast::Expr)],
        s: usize,
        line: u32,
    ) -> Result<ir::Expr> {
        let sd = &self.types.structs[s];
        let mut fields: Vec<(usize, ir::Expr)> = vec![];
        for (n, v) in items {
            let Some(i) = sd.field(n) else {
                return Err(cerr(
                    &ctx.file,
                    v.line,
                    format!("{} has no component `{n}`", sd.name),
                ));
            };
            if fields.iter().any(|(j, _)| *j == i) {
                return Err(cerr(
                    &ctx.file,
                    v.line,
                    format!("component `{n}` given twice"),
                ));
            }
            let ft = sd.fields[i].1.clone();
            fields.push((i, self.expr_to(ctx, v, &ft, v.line)?));
        }
        let _ = line;
        Ok(ir::Expr::Aggregate(
            Box::new(Value::fresh(&Type::Struct(s), self.types)),
            fields,
        ))
    }

    /// Check an expression; `want` is the type the context expects (used for aggregates).
    fn expr(&self, ctx: &mut Ctx, e: &ast::Expr, want: Option<&Type>) -> Result<(ir::Expr, Type)> {
        use ir::Expr as E;
        let file = ctx.file.clone();
        let line = e.line;
        Ok(match &e.kind {
            ExprKind::Int(i) => {
                let v = i32::try_from(*i)
                    .map_err(|_| cerr(&file, line, format!("{i} does not fit an INT")))?;
                (E::Const(Value::Int(v)), Type::Int)
            }
            ExprKind::Real(r) => (E::Const(Value::Real(*r)), Type::Real),
            ExprKind::Bool(b) => (E::Const(Value::Bool(*b)), Type::Bool),
            ExprKind::Str(s) => (
                E::Const(Value::Str(Arc::from(s.as_str()))),
                Type::Str(s.len()),
            ),
            ExprKind::Enum(n) => (
                E::Const(Value::Enum(Arc::from(n.as_str()))),
                Type::EnumLit(n.clone()),
            ),
            ExprKind::Aggregate(ty, items) => {
                self.aggregate_expr(ctx, ty.as_deref(), items, want, line)?
            }
            ExprKind::Name(_) | ExprKind::Index(..) | ExprKind::Field(..) => self.load(ctx, e)?,
            ExprKind::Call(name, args) => self.call(ctx, name, args, line, true)?,
            ExprKind::Unary(op, x) => self.unary(ctx, *op, x, line)?,
            ExprKind::Omitted => {
                return Err(cerr(&file, line, "an argument or index is missing here"));
            }
            ExprKind::Binary(op, l, r) => self.binary(ctx, *op, l, r, line)?,
        })
    }

    /// An aggregate `{TYPE: ...}`, or `{...}` where the context gives a structure type.
    fn aggregate_expr(
        &self,
        ctx: &mut Ctx,
        ty: Option<&str>,
        items: &[(String, ast::Expr)],
        want: Option<&Type>,
        line: u32,
    ) -> Result<(ir::Expr, Type)> {
        let s = match (ty, want) {
            (Some(n), _) => match self.types.named(n) {
                Some(Type::Struct(s)) => *s,
                _ => {
                    return Err(cerr(
                        &ctx.file,
                        line,
                        format!("`{n}` is not a structure type"),
                    ));
                }
            },
            (None, Some(Type::Struct(s))) => *s,
            (None, _) => {
                return Err(cerr(
                    &ctx.file,
                    line,
                    "the type of this aggregate is not known here; write {TYPE: ...}",
                ));
            }
        };
        Ok((self.aggregate(ctx, items, s, line)?, Type::Struct(s)))
    }

    /// The value of a name, element or component (a place read), or a component of a
    /// function result (not a place).
    fn load(&self, ctx: &mut Ctx, e: &ast::Expr) -> Result<(ir::Expr, Type)> {
        use ir::Expr as E;
        let line = e.line;
        if let ExprKind::Field(b, f) = &e.kind
            && matches!(b.kind, ExprKind::Call(..))
        {
            let (x, t) = self.expr(ctx, b, None)?;
            let Type::Struct(s) = t else {
                return Err(cerr(
                    &ctx.file,
                    line,
                    format!("{} is not a structure", self.show(&t)),
                ));
            };
            let sd = &self.types.structs[s];
            let i = sd.field(f).ok_or_else(|| {
                cerr(
                    &ctx.file,
                    line,
                    format!("{} has no component `{f}`", sd.name),
                )
            })?;
            return Ok((E::Field(Box::new(x), i), sd.fields[i].1.clone()));
        }
        let (p, t) = self.place(ctx, e, false)?;
        Ok((E::Load(Box::new(p)), t))
    }

    /// A unary operation and its type.
    fn unary(&self, ctx: &mut Ctx, op: UnOp, x: &ast::Expr, line: u32) -> Result<(ir::Expr, Type)> {
        let (x, t) = self.expr(ctx, x, None)?;
        let ok = match op {
            UnOp::Neg | UnOp::Plus => t.is_numeric(),
            UnOp::Not => t == Type::Bool,
            UnOp::BNot => matches!(t, Type::Int | Type::Char),
        };
        if !ok {
            return Err(cerr(
                &ctx.file,
                line,
                format!("operator {op:?} cannot be applied to {}", self.show(&t)),
            ));
        }
        let t = if op == UnOp::BNot { Type::Int } else { t };
        Ok((ir::Expr::Unary(op, Box::new(x)), t))
    }

    /// A binary operation: both operands, then the result type of the operator.
    fn binary(
        &self,
        ctx: &mut Ctx,
        op: BinOp,
        l: &ast::Expr,
        r: &ast::Expr,
        line: u32,
    ) -> Result<(ir::Expr, Type)> {
        // The operands of `:` are frames: an untyped aggregate there is a FRAME.
        let frame = Type::Struct(types::FRAME);
        let hint = (op == BinOp::Geo).then_some(&frame);
        let (lx, lt) = self.expr(ctx, l, hint)?;
        let (rx, rt) = self.expr(ctx, r, hint)?;
        let Some(t) = self.binary_type(op, &lt, &rt) else {
            return Err(cerr(
                &ctx.file,
                line,
                format!(
                    "type mismatch: {} {} {}",
                    self.show(&lt),
                    op_text(op),
                    self.show(&rt)
                ),
            ));
        };
        Ok((ir::Expr::Bin(op, Box::new(lx), Box::new(rx)), t))
    }

    /// The result type of `lt op rt`, or None when the operator does not apply.
    fn binary_type(&self, op: BinOp, lt: &Type, rt: &Type) -> Option<Type> {
        let num = lt.is_numeric() && rt.is_numeric();
        match op {
            BinOp::Add | BinOp::Sub | BinOp::Mul | BinOp::Div => num.then(|| {
                if *lt == Type::Int && *rt == Type::Int {
                    Type::Int
                } else {
                    Type::Real
                }
            }),
            BinOp::And | BinOp::Or | BinOp::Exor => {
                (*lt == Type::Bool && *rt == Type::Bool).then_some(Type::Bool)
            }
            BinOp::BAnd | BinOp::BOr | BinOp::BExor => {
                let ib = |t: &Type| matches!(t, Type::Int | Type::Char);
                (ib(lt) && ib(rt)).then_some(Type::Int)
            }
            BinOp::Eq | BinOp::Ne => {
                let ok = num
                    || (lt == rt && matches!(lt, Type::Bool | Type::Char | Type::Enum(_)))
                    || self.enum_cmp(lt, rt)
                    || self.enum_cmp(rt, lt);
                ok.then_some(Type::Bool)
            }
            BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge => {
                (num || (*lt == Type::Char && *rt == Type::Char)).then_some(Type::Bool)
            }
            BinOp::Geo => {
                (TypeTable::is_cartesian(lt) && TypeTable::is_cartesian(rt)).then(|| rt.clone())
            }
        }
    }

    fn enum_cmp(&self, a: &Type, b: &Type) -> bool {
        match (a, b) {
            (Type::Enum(e), Type::EnumLit(n)) => {
                let ed = &self.types.enums[*e];
                ed.open || ed.values.contains(n)
            }
            (Type::EnumLit(_), Type::EnumLit(_)) => true,
            _ => false,
        }
    }

    /// A call; `value`: the result is used.
    fn call(
        &self,
        ctx: &mut Ctx,
        name: &str,
        args: &[ast::Expr],
        line: u32,
        value: bool,
    ) -> Result<(ir::Expr, Type)> {
        let file = ctx.file.clone();
        check_name(&file, line, name)?;
        match self.lookup(ctx, name) {
            Some(Name::Routine(r)) => return self.routine_call(ctx, r, name, args, line, value),
            Some(Name::Var(..) | Name::Signal(..) | Name::Analog(_)) => {
                return Err(cerr(
                    &file,
                    line,
                    format!("`{name}` is a variable, not a routine"),
                ));
            }
            None => {}
        }
        if let Some((_, b)) = BUILTINS.iter().find(|(n, _)| *n == name) {
            return self.builtin(ctx, *b, name, args, line);
        }
        if let Some(sig) = self.externals.get(name) {
            return self.external_call(ctx, sig, name, args, line, value);
        }
        if self.ext_names.is_some_and(|x| x.contains(name)) {
            return Err(cerr(
                &file,
                line,
                format!("routine `{name}` is declared EXT, but no loaded file defines it"),
            ));
        }
        Err(cerr(
            &file,
            line,
            format!("routine `{name}` is not declared"),
        ))
    }

    /// A call of KRL routine `r`: a DEFFCT where a value is used, a DEF where not, every
    /// parameter given (or explicitly omitted).
    fn routine_call(
        &self,
        ctx: &mut Ctx,
        r: usize,
        name: &str,
        args: &[ast::Expr],
        line: u32,
        value: bool,
    ) -> Result<(ir::Expr, Type)> {
        let file = ctx.file.clone();
        let sig = &self.sigs[r];
        if value && sig.ret.is_none() {
            return Err(cerr(
                &file,
                line,
                format!("`{name}` is a DEF routine and returns no value"),
            ));
        }
        if !value && sig.ret.is_some() {
            return Err(cerr(
                &file,
                line,
                format!("`{name}` is a function (DEFFCT); use its value"),
            ));
        }
        if args.len() != sig.params.len() {
            return Err(cerr(
                &file,
                line,
                format!(
                    "`{name}` takes {} argument(s), {} given",
                    sig.params.len(),
                    args.len()
                ),
            ));
        }
        let params: Vec<(Mode, PType)> = sig
            .params
            .iter()
            .map(|(m, t)| (*m, PType::Of(t.clone())))
            .collect();
        let a = self.args(ctx, name, &params, args, line)?;
        let ret = sig.ret.clone().unwrap_or(Type::Bool);
        Ok((ir::Expr::Call(r, a), ret))
    }

    /// A call of a host function: none omitted, between its required and its full
    /// number of arguments.
    fn external_call(
        &self,
        ctx: &mut Ctx,
        sig: &ExtSig,
        name: &str,
        args: &[ast::Expr],
        line: u32,
        value: bool,
    ) -> Result<(ir::Expr, Type)> {
        let file = ctx.file.clone();
        if value && sig.ret.is_none() {
            return Err(cerr(&file, line, format!("`{name}` returns no value")));
        }
        if let Some(k) = args.iter().position(|a| a.kind == ExprKind::Omitted) {
            return Err(cerr(
                &file,
                line,
                format!(
                    "argument {} of `{name}` cannot be left out (only KRL routines take omitted arguments)",
                    k + 1
                ),
            ));
        }
        if args.len() < sig.required || args.len() > sig.params.len() {
            return Err(cerr(
                &file,
                line,
                format!(
                    "`{name}` takes {}..{} argument(s), {} given",
                    sig.required,
                    sig.params.len(),
                    args.len()
                ),
            ));
        }
        let a = self.args(ctx, name, &sig.params[..args.len()], args, line)?;
        let ret = sig.ret.clone().unwrap_or(Type::Bool);
        Ok((ir::Expr::External(Arc::from(name), a), ret))
    }

    fn args(
        &self,
        ctx: &mut Ctx,
        name: &str,
        params: &[(Mode, PType)],
        args: &[ast::Expr],
        line: u32,
    ) -> Result<Vec<Arg>> {
        let file = ctx.file.clone();
        let mut out = vec![];
        for (k, ((mode, pt), a)) in params.iter().zip(args).enumerate() {
            if a.kind == ExprKind::Omitted {
                out.push(Arg::Omitted);
                continue;
            }
            match (mode, pt) {
                (Mode::In, PType::Of(t)) => out.push(Arg::In(self.expr_to(ctx, a, t, line)?)),
                (Mode::In, PType::AnyChars) => {
                    let (x, t) = self.expr(ctx, a, None)?;
                    let ok = matches!(&t, Type::Str(_))
                        || matches!(&t, Type::Array(e, d) if **e == Type::Char && d.len() == 1);
                    if !ok {
                        return Err(cerr(
                            &file,
                            line,
                            format!(
                                "argument {} of `{name}` must be a string or CHAR array, not {}",
                                k + 1,
                                self.show(&t)
                            ),
                        ));
                    }
                    out.push(Arg::In(x));
                }
                (Mode::Out, pt) => {
                    if !matches!(
                        a.kind,
                        ExprKind::Name(_) | ExprKind::Index(..) | ExprKind::Field(..)
                    ) {
                        return Err(cerr(
                            &file,
                            line,
                            format!(
                                "argument {} of `{name}` is OUT and must be a variable",
                                k + 1
                            ),
                        ));
                    }
                    let (p, t) = self.place(ctx, a, true)?;
                    let ok = match pt {
                        PType::AnyChars => {
                            matches!(&t, Type::Array(e, d) if **e == Type::Char && d.len() == 1)
                        }
                        PType::Of(Type::Array(e, d)) if d.contains(&0) => {
                            matches!(&t, Type::Array(e2, d2) if e2 == e && d2.len() == d.len())
                        }
                        PType::Of(pt) => *pt == t,
                    };
                    if !ok {
                        let want = match pt {
                            PType::AnyChars => "CHAR[]".to_string(),
                            PType::Of(t) => self.show(t),
                        };
                        return Err(cerr(
                            &file,
                            line,
                            format!(
                                "type mismatch: argument {} of `{name}` is OUT {want}, given {}",
                                k + 1,
                                self.show(&t)
                            ),
                        ));
                    }
                    out.push(Arg::Out(p));
                }
            }
        }
        Ok(out)
    }

    fn builtin(
        &self,
        ctx: &mut Ctx,
        b: Builtin,
        name: &str,
        args: &[ast::Expr],
        line: u32,
    ) -> Result<(ir::Expr, Type)> {
        let file = ctx.file.clone();
        if let Some(k) = args.iter().position(|a| a.kind == ExprKind::Omitted) {
            return Err(cerr(
                &file,
                line,
                format!(
                    "argument {} of `{name}` cannot be left out (only KRL routines take omitted arguments)",
                    k + 1
                ),
            ));
        }
        let Some((params, ret)) = self.builtin_sig(b) else {
            return match b {
                Builtin::VarState => self.varstate(ctx, args, line),
                Builtin::SWrite | Builtin::SRead | Builtin::CWrite => {
                    self.formatted(ctx, b, name, args, line)
                }
                Builtin::Pulse => self.pulse(ctx, args, line),
                Builtin::Abs => self.abs(ctx, args, line),
                Builtin::InvPos => self.inv_pos(ctx, args, line),
                // INVERSE, FORWARD: the rest of `builtin_sig`'s None.
                _ => self.inverse_forward(ctx, b, name, args, line),
            };
        };
        if args.len() != params.len() {
            return Err(cerr(
                &file,
                line,
                format!(
                    "`{name}` takes {} argument(s), {} given",
                    params.len(),
                    args.len()
                ),
            ));
        }
        let a = self.args(ctx, name, &params, args, line)?;
        Ok((ir::Expr::Builtin(b, a), ret))
    }

    /// The parameters and result type of a built-in with a fixed signature; None for
    /// those checked by their own rules (VARSTATE, SWRITE, SREAD, CWRITE, PULSE, ABS,
    /// INV_POS, INVERSE, FORWARD).
    fn builtin_sig(&self, b: Builtin) -> Option<(Vec<(Mode, PType)>, Type)> {
        use Mode::{In, Out};
        let chars = PType::AnyChars;
        let real = PType::Of(Type::Real);
        let named = |n: &str| PType::Of(self.types.named(n).cloned().unwrap_or(Type::Bool));
        Some(match b {
            Builtin::VarState
            | Builtin::SWrite
            | Builtin::SRead
            | Builtin::CWrite
            | Builtin::Pulse
            | Builtin::Abs
            | Builtin::InvPos
            | Builtin::Inverse
            | Builtin::Forward => return None,
            Builtin::SetCdParams => (vec![(In, PType::Of(Type::Int))], Type::Bool),
            Builtin::SetKrlMsg => {
                let par = self
                    .types
                    .named("KRLMSGPAR_T")
                    .cloned()
                    .unwrap_or(Type::Int);
                (
                    vec![
                        (In, named("EKRLMSGTYPE")),
                        (In, named("KRLMSG_T")),
                        (Out, PType::Of(Type::Array(Box::new(par), vec![0]))),
                        (In, named("KRLMSGOPT_T")),
                    ],
                    Type::Int,
                )
            }
            Builtin::StrDeclLen => (vec![(In, PType::AnyChars)], Type::Int),
            Builtin::StrToInt => (
                vec![(In, PType::AnyChars), (Out, PType::Of(Type::Int))],
                Type::Bool,
            ),
            Builtin::StrToReal => (
                vec![(In, PType::AnyChars), (Out, PType::Of(Type::Real))],
                Type::Bool,
            ),
            Builtin::StrToBool => (
                vec![(In, PType::AnyChars), (Out, PType::Of(Type::Bool))],
                Type::Bool,
            ),
            Builtin::ClearKrlMsg | Builtin::ExistsKrlMsg => {
                (vec![(In, PType::Of(Type::Int))], Type::Bool)
            }
            Builtin::StrFind => (
                vec![
                    (In, PType::Of(Type::Int)),
                    (In, chars.clone()),
                    (In, chars),
                    (In, named("CASE_SENS_T")),
                ],
                Type::Int,
            ),
            Builtin::Sqrt
            | Builtin::Sin
            | Builtin::Cos
            | Builtin::Tan
            | Builtin::Asin
            | Builtin::Acos => (vec![(In, real)], Type::Real),
            Builtin::Atan2 => (vec![(In, real.clone()), (In, real)], Type::Real),
            Builtin::StrLen => (vec![(In, chars)], Type::Int),
            Builtin::StrClear => (vec![(Out, chars)], Type::Bool),
            Builtin::StrCopy => (vec![(Out, chars.clone()), (In, chars)], Type::Bool),
            Builtin::StrAdd => (vec![(Out, chars.clone()), (In, chars)], Type::Int),
            Builtin::StrComp => (
                vec![(In, chars.clone()), (In, chars), (In, named("CASE_SENS_T"))],
                Type::Bool,
            ),
        })
    }

    /// `ABS(x)`: a number, of the argument's type.
    fn abs(&self, ctx: &mut Ctx, args: &[ast::Expr], line: u32) -> Result<(ir::Expr, Type)> {
        let file = ctx.file.clone();
        if args.len() != 1 {
            return Err(cerr(&file, line, "ABS takes 1 argument"));
        }
        let (x, t) = self.expr(ctx, &args[0], None)?;
        if !t.is_numeric() {
            return Err(cerr(&file, line, format!("ABS of {}", self.show(&t))));
        }
        Ok((ir::Expr::Builtin(Builtin::Abs, vec![Arg::In(x)]), t))
    }

    /// `INV_POS(p)`: a Cartesian position, of the argument's type.
    fn inv_pos(&self, ctx: &mut Ctx, args: &[ast::Expr], line: u32) -> Result<(ir::Expr, Type)> {
        let file = ctx.file.clone();
        if args.len() != 1 {
            return Err(cerr(&file, line, "INV_POS takes 1 argument"));
        }
        let (x, t) = self.expr(ctx, &args[0], None)?;
        if !TypeTable::is_cartesian(&t) {
            return Err(cerr(&file, line, format!("INV_POS of {}", self.show(&t))));
        }
        Ok((ir::Expr::Builtin(Builtin::InvPos, vec![Arg::In(x)]), t))
    }

    /// `INVERSE(target, axes, status)` (an E6AXIS) and `FORWARD(axes, status)` (an E6POS).
    fn inverse_forward(
        &self,
        ctx: &mut Ctx,
        b: Builtin,
        name: &str,
        args: &[ast::Expr],
        line: u32,
    ) -> Result<(ir::Expr, Type)> {
        let file = ctx.file.clone();
        let n = if b == Builtin::Inverse { 3 } else { 2 };
        if args.len() != n {
            return Err(cerr(&file, line, format!("`{name}` takes {n} arguments")));
        }
        let mut a = vec![];
        let mut k = 0;
        if b == Builtin::Inverse {
            let (x, t) = self.expr(ctx, &args[0], None)?;
            if !TypeTable::is_cartesian(&t) {
                return Err(cerr(
                    &file,
                    line,
                    format!(
                        "INVERSE needs a FRAME, POS or E6POS target, not {}",
                        self.show(&t)
                    ),
                ));
            }
            a.push(Arg::In(x));
            k = 1;
        }
        let (x, t) = self.expr(ctx, &args[k], None)?;
        if !TypeTable::is_axis(&t) {
            return Err(cerr(
                &file,
                line,
                format!("`{name}` needs AXIS or E6AXIS axes, not {}", self.show(&t)),
            ));
        }
        a.push(Arg::In(x));
        let out = self.args(
            ctx,
            name,
            &[(Mode::Out, PType::Of(Type::Int))],
            &args[k + 1..],
            line,
        )?;
        a.extend(out);
        let ret = if b == Builtin::Inverse {
            types::E6AXIS
        } else {
            types::E6POS
        };
        Ok((ir::Expr::Builtin(b, a), Type::Struct(ret)))
    }
}

impl Checker<'_> {
    /// `PULSE(output, state, seconds)`.
    fn pulse(&self, ctx: &mut Ctx, args: &[ast::Expr], line: u32) -> Result<(ir::Expr, Type)> {
        let file = ctx.file.clone();
        if args.len() != 3 {
            return Err(cerr(
                &file,
                line,
                "PULSE takes 3 arguments (signal, state, time)",
            ));
        }
        let (p, t) = self.place(ctx, &args[0], true)?;
        if t != Type::Bool || !matches!(p.root, Root::Dyn(Dyn::Out)) {
            return Err(cerr(
                &file,
                line,
                "PULSE needs an output: $OUT[n] or a one-bit output SIGNAL",
            ));
        }
        let st = self.expr_to(ctx, &args[1], &Type::Bool, line)?;
        let tm = self.expr_to(ctx, &args[2], &Type::Real, line)?;
        Ok((
            ir::Expr::Builtin(Builtin::Pulse, vec![Arg::Out(p), Arg::In(st), Arg::In(tm)]),
            Type::Bool,
        ))
    }

    /// `VARSTATE("name")`: the name is resolved here, in the caller's scope; a name that
    /// is not declared is `#UNKNOWN`.
    fn varstate(&self, ctx: &mut Ctx, args: &[ast::Expr], line: u32) -> Result<(ir::Expr, Type)> {
        let file = ctx.file.clone();
        let ty = self
            .types
            .named("VAR_STATE")
            .cloned()
            .ok_or_else(|| cerr(&file, line, "VAR_STATE type missing"))?;
        let [a] = args else {
            return Err(cerr(&file, line, "VARSTATE takes 1 argument (a name)"));
        };
        let ExprKind::Str(text) = &a.kind else {
            return Err(cerr(
                &file,
                line,
                "VARSTATE needs the variable's name as a string literal here",
            ));
        };
        let e = match crate::parser::parse_expr(&file, text) {
            Ok(e) => e,
            Err(_) => {
                return Err(cerr(
                    &file,
                    line,
                    format!("VARSTATE: `{text}` is not a variable name"),
                ));
            }
        };
        Ok(match self.place(ctx, &e, false) {
            Ok((p, _)) => (ir::Expr::Builtin(Builtin::VarState, vec![Arg::Out(p)]), ty),
            Err(_) => (ir::Expr::Const(Value::Enum(Arc::from("UNKNOWN"))), ty),
        })
    }

    /// `SWRITE(str[], state, offset, format, values...)`, `SREAD(str[], state, offset,
    /// format, variables...)`, `CWRITE(handle, state, mode, format, values...)`.
    fn formatted(
        &self,
        ctx: &mut Ctx,
        b: Builtin,
        name: &str,
        args: &[ast::Expr],
        line: u32,
    ) -> Result<(ir::Expr, Type)> {
        let file = ctx.file.clone();
        if args.len() < 4 {
            return Err(cerr(
                &file,
                line,
                format!("`{name}` takes at least 4 arguments, {} given", args.len()),
            ));
        }
        let fixed = self.formatted_fixed(b);
        let mut out = self.args(ctx, name, &fixed, &args[..4], line)?;
        // SREAD's targets by kind (I INT, R REAL, B BOOL, C CHAR, A CHAR array), handed
        // to the interpreter as a last argument: an invalid target has no type of its own.
        let mut kinds = String::new();
        for (k, a) in args[4..].iter().enumerate() {
            if b == Builtin::SRead {
                let (p, t) = self.place(ctx, a, true)?;
                kinds.push(match t {
                    Type::Int => 'I',
                    Type::Real => 'R',
                    Type::Bool => 'B',
                    Type::Char => 'C',
                    _ => 'A',
                });
                if !self.formattable(&t) {
                    return Err(cerr(
                        &file,
                        line,
                        format!(
                            "argument {} of `{name}` is {}: not INT, REAL, BOOL, CHAR or a CHAR array",
                            k + 5,
                            self.show(&t)
                        ),
                    ));
                }
                out.push(Arg::Out(p));
            } else {
                let (x, t) = self.expr(ctx, a, None)?;
                if !self.formattable(&t) && !matches!(t, Type::Str(_)) {
                    return Err(cerr(
                        &file,
                        line,
                        format!(
                            "argument {} of `{name}` is {}: not INT, REAL, BOOL, CHAR or a CHAR array",
                            k + 5,
                            self.show(&t)
                        ),
                    ));
                }
                out.push(Arg::In(x));
            }
        }
        if b == Builtin::SRead {
            out.push(Arg::In(ir::Expr::Const(Value::Str(Arc::from(
                kinds.as_str(),
            )))));
        }
        format_fields(&file, b, name, args, line)?;
        Ok((ir::Expr::Builtin(b, out), Type::Bool))
    }

    /// The four fixed parameters of SWRITE, SREAD and CWRITE.
    fn formatted_fixed(&self, b: Builtin) -> Vec<(Mode, PType)> {
        use Mode::{In, Out};
        let named = |n: &str| PType::Of(self.types.named(n).cloned().unwrap_or(Type::Bool));
        match b {
            Builtin::SWrite => vec![
                (Out, PType::AnyChars),
                (Out, named("STATE_T")),
                (Out, PType::Of(Type::Int)),
                (In, PType::AnyChars),
            ],
            Builtin::SRead => vec![
                (In, PType::AnyChars),
                (Out, named("STATE_T")),
                (Out, PType::Of(Type::Int)),
                (In, PType::AnyChars),
            ],
            _ => vec![
                (In, PType::Of(Type::Int)),
                (Out, named("STATE_T")),
                (In, named("MODUS_T")),
                (In, PType::AnyChars),
            ],
        }
    }

    fn formattable(&self, t: &Type) -> bool {
        matches!(t, Type::Int | Type::Real | Type::Bool | Type::Char)
            || matches!(t, Type::Array(e, d) if **e == Type::Char && d.len() == 1)
    }
}

/// SWRITE and SREAD with a literal format: its fields match the values given.
fn format_fields(
    file: &Arc<str>,
    b: Builtin,
    name: &str,
    args: &[ast::Expr],
    line: u32,
) -> Result<()> {
    if let (
        Builtin::SWrite | Builtin::SRead,
        Some(ast::Expr {
            kind: ExprKind::Str(f),
            ..
        }),
    ) = (b, args.get(3))
    {
        let n = crate::interp::format_slots(f)
            .map_err(|m| cerr(file, line, format!("`{name}` format: {m}")))?;
        if n != args.len() - 4 {
            return Err(cerr(
                file,
                line,
                format!(
                    "`{name}`: the format has {n} field(s), {} value(s) given",
                    args.len() - 4
                ),
            ));
        }
    }
    Ok(())
}

fn op_text(op: BinOp) -> &'static str {
    match op {
        BinOp::Add => "+",
        BinOp::Sub => "-",
        BinOp::Mul => "*",
        BinOp::Div => "/",
        BinOp::And => "AND",
        BinOp::Or => "OR",
        BinOp::Exor => "EXOR",
        BinOp::BAnd => "B_AND",
        BinOp::BOr => "B_OR",
        BinOp::BExor => "B_EXOR",
        BinOp::Eq => "==",
        BinOp::Ne => "<>",
        BinOp::Lt => "<",
        BinOp::Le => "<=",
        BinOp::Gt => ">",
        BinOp::Ge => ">=",
        BinOp::Geo => ":",
    }
}
