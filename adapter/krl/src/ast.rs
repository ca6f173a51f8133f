//! Syntax tree of a KRL file, as the parser builds it (names upper-cased, not resolved).
//!
//! This module holds data only; the checker ([`crate::check`]) resolves names and types.

/// A type as written in a declaration: a name (`INT`, `E6POS`, a STRUC or ENUM name).
#[derive(Debug, Clone, PartialEq)]
pub struct TypeName {
    /// Upper-cased type name.
    pub name: String,
    /// Line of the name.
    pub line: u32,
}

/// One declared name: `NAME`, `NAME[3]`, `NAME[2,3]`, `NAME[]` (a parameter of any
/// length), optionally with an initial value.
#[derive(Debug, Clone, PartialEq)]
pub struct DeclItem {
    /// Upper-cased name.
    pub name: String,
    /// Array dimensions (`None`: not an array; `Some(0)` in the list: any length).
    pub dims: Option<Vec<usize>>,
    /// Initial value.
    pub init: Option<Expr>,
    /// Line.
    pub line: u32,
}

/// A signal declaration: `SIGNAL NAME $IN[3]` (one bit, a BOOL) or
/// `SIGNAL NAME $OUT[1] TO $OUT[8]` (the bits as an INT, the first bit least significant).
#[derive(Debug, Clone, PartialEq)]
pub struct SignalDecl {
    /// Upper-cased name.
    pub name: String,
    /// Declared `GLOBAL`.
    pub global: bool,
    /// `$IN` or `$OUT`.
    pub io: String,
    /// First bit (1-based).
    pub from: i64,
    /// Last bit (`from` for one bit).
    pub to: i64,
    /// Line.
    pub line: u32,
}

/// A variable declaration line: `[DECL] [GLOBAL] [CONST] TYPE item, item`.
#[derive(Debug, Clone, PartialEq)]
pub struct Decl {
    /// Declared `GLOBAL`.
    pub global: bool,
    /// Declared `CONST`.
    pub constant: bool,
    /// The type.
    pub ty: TypeName,
    /// The names.
    pub items: Vec<DeclItem>,
    /// Line.
    pub line: u32,
}

/// A user type: `STRUC name type a, b, type c` or `ENUM name a, b`.
#[derive(Debug, Clone, PartialEq)]
pub enum TypeDecl {
    /// A structure type with its components (type, name, dims).
    Struc {
        /// Type name.
        name: String,
        /// Components.
        fields: Vec<(TypeName, String, Option<Vec<usize>>)>,
        /// Line.
        line: u32,
    },
    /// An enumeration type with its values.
    Enum {
        /// Type name.
        name: String,
        /// Values (without `#`).
        values: Vec<String>,
        /// Line.
        line: u32,
    },
}

/// Parameter passing mode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// By value.
    In,
    /// By reference (KRL's default).
    Out,
}

/// A formal parameter `name[]:IN`.
#[derive(Debug, Clone, PartialEq)]
pub struct Param {
    /// Upper-cased name.
    pub name: String,
    /// Written with `[]`.
    pub array: bool,
    /// Mode.
    pub mode: Mode,
    /// Line.
    pub line: u32,
}

/// A routine: `DEF` or `DEFFCT`.
#[derive(Debug, Clone, PartialEq)]
pub struct Routine {
    /// Upper-cased name.
    pub name: String,
    /// Declared `GLOBAL`.
    pub global: bool,
    /// Return type (`DEFFCT`), with array dimensions (`DEFFCT CHAR[32] NAME()`).
    pub ret: Option<(TypeName, Option<Vec<usize>>)>,
    /// Parameters.
    pub params: Vec<Param>,
    /// Declarations of the declaration section.
    pub decls: Vec<Decl>,
    /// User types declared in the routine.
    pub types: Vec<TypeDecl>,
    /// Signal declarations of the routine.
    pub signals: Vec<SignalDecl>,
    /// Statements.
    pub body: Vec<Stmt>,
    /// Line of `DEF`.
    pub line: u32,
    /// Line of `END`/`ENDFCT`.
    pub end_line: u32,
}

/// The data list of a `.dat` file.
#[derive(Debug, Clone, PartialEq)]
pub struct DataList {
    /// Upper-cased name.
    pub name: String,
    /// Declared `PUBLIC`.
    pub public: bool,
    /// Declarations.
    pub decls: Vec<Decl>,
    /// User types.
    pub types: Vec<TypeDecl>,
    /// Signal declarations.
    pub signals: Vec<SignalDecl>,
    /// `NAME[i] = value` initialisations (controller-written data lists use them).
    pub inits: Vec<(Expr, Expr, u32)>,
    /// External routine declarations (`EXT`/`EXTFCT`), name and line.
    pub exts: Vec<(String, u32)>,
    /// Line of `DEFDAT`.
    pub line: u32,
}

/// A parsed file.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct File {
    /// Routines (a `.src`).
    pub routines: Vec<Routine>,
    /// The data list (a `.dat`).
    pub data: Option<DataList>,
    /// External routine declarations (`EXT name(...)`) with their line.
    pub exts: Vec<(String, u32)>,
}

/// Approximate positioning flag of a motion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Approx {
    /// Exact stop.
    None,
    /// `C_PTP`.
    CPtp,
    /// `C_DIS`.
    CDis,
    /// `C_VEL`.
    CVel,
    /// `C_ORI`.
    COri,
    /// `C_SPL` (spline motions).
    CSpl,
}

/// Kind of motion statement.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum MotionKind {
    /// Joint-interpolated (`PTP`, `SPTP`).
    Ptp,
    /// Straight line (`LIN`, `SLIN`); also the Cartesian path motions whose end point
    /// the host is given (`CIRC`, `SCIRC`, `SPL`).
    Lin,
}

/// Coordinate system of a relative motion (`PTP_REL`/`LIN_REL ... #BASE|#TOOL`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RelFrame {
    /// Offsets along the axes of `$BASE` (the default).
    Base,
    /// Offsets in the tool frame.
    Tool,
}

/// A motion statement as written.
#[derive(Debug, Clone, PartialEq)]
pub struct MotionStmt {
    /// The word (`PTP`, `LIN`, `CIRC`, `PTP_REL`, `LIN_REL`, `SPTP`, `SLIN`, `SCIRC`, `SPL`).
    pub word: String,
    /// Interpolation the host is asked for.
    pub kind: MotionKind,
    /// Target (end point).
    pub target: Expr,
    /// `CIRC`/`SCIRC` auxiliary point.
    pub aux: Option<Box<Expr>>,
    /// `CA` circular angle in degrees.
    pub ca: Option<Box<Expr>>,
    /// Relative motion and its coordinate system.
    pub rel: Option<RelFrame>,
    /// Approximation flag.
    pub approx: Approx,
    /// `WITH $VEL = ..., ...`: system variables valid for this motion only.
    pub with: Vec<(Expr, Expr)>,
}

/// A `TRIGGER WHEN DISTANCE=d DELAY=t DO action` (or `PATH=`) statement.
#[derive(Debug, Clone, PartialEq)]
pub struct TriggerStmt {
    /// `DISTANCE` (0 start, 1 end of the next motion) or `PATH` (mm before the end).
    pub path: bool,
    /// The DISTANCE or PATH value.
    pub at: Expr,
    /// DELAY in ms.
    pub delay: Expr,
    /// The action (an assignment or a call).
    pub action: Box<Stmt>,
}

/// A statement with its line.
#[derive(Debug, Clone, PartialEq)]
pub struct Stmt {
    /// What the statement does.
    pub kind: StmtKind,
    /// Line.
    pub line: u32,
}

/// What a statement does.
///
/// The expressions of the rarer, larger statements are boxed so that a statement stays
/// 72 bytes (it was 248: a program of 400 000 motions kept 100 MB of statements).
#[derive(Debug, Clone, PartialEq)]
pub enum StmtKind {
    /// `target = value`.
    Assign(Box<Expr>, Box<Expr>),
    /// `name(args)` as a statement.
    Call(String, Vec<Expr>),
    /// `IF c THEN ... ELSE ... ENDIF`.
    If(Box<Expr>, Vec<Stmt>, Vec<Stmt>),
    /// `SWITCH e CASE ... DEFAULT ... ENDSWITCH`.
    Switch(
        Box<Expr>,
        Vec<(Vec<Expr>, Vec<Stmt>, u32)>,
        Option<Vec<Stmt>>,
    ),
    /// `FOR v = a TO b [STEP s] ... ENDFOR`.
    For(String, Box<Expr>, Box<Expr>, Option<Box<Expr>>, Vec<Stmt>),
    /// `LOOP ... ENDLOOP`.
    Loop(Vec<Stmt>),
    /// `WHILE c ... ENDWHILE`.
    While(Box<Expr>, Vec<Stmt>),
    /// `REPEAT ... UNTIL c`.
    Repeat(Vec<Stmt>, Box<Expr>),
    /// `EXIT`.
    Exit,
    /// `WAIT FOR c`.
    WaitFor(Expr),
    /// `WAIT SEC t`.
    WaitSec(Expr),
    /// `HALT`.
    Halt,
    /// `CONTINUE` (stops the advance run from stopping; no effect here).
    Continue,
    /// `RETURN [e]`.
    Return(Option<Expr>),
    /// A motion statement.
    Motion(Box<MotionStmt>),
    /// `SPLINE [WITH ...] ... ENDSPLINE` (or `PTP_SPLINE`): the segments, the
    /// block's `WITH` assignments, approximation.
    Spline(Vec<Stmt>, Vec<(Expr, Expr)>, Approx),
    /// `BRAKE [F]`.
    Brake,
    /// `NAME:` jump label.
    Label(String),
    /// `GOTO NAME`.
    Goto(String),
    /// `TRIGGER WHEN ...`.
    Trigger(Box<TriggerStmt>),
    /// `ON_ERROR_PROCEED`: the next statement's run-time error does not stop the program.
    OnErrorProceed,
    /// `CONFIRM n`: acknowledge a message.
    Confirm(Expr),
    /// `RESUME`: end the interrupt routine and the routines down to the declaring level.
    Resume,
    /// `INTERRUPT DECL n WHEN c DO call` (global or not).
    InterruptDecl(Box<Expr>, Box<Expr>, String, Vec<Expr>),
    /// `INTERRUPT ON|OFF|ENABLE|DISABLE [n]`.
    InterruptCtl(String, Option<Box<Expr>>),
}

/// Unary operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum UnOp {
    /// `-`.
    Neg,
    /// `+`.
    Plus,
    /// `NOT`.
    Not,
    /// `B_NOT`.
    BNot,
}

/// Binary operators.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinOp {
    /// `+`.
    Add,
    /// `-`.
    Sub,
    /// `*`.
    Mul,
    /// `/`.
    Div,
    /// `AND`.
    And,
    /// `OR`.
    Or,
    /// `EXOR`.
    Exor,
    /// `B_AND`.
    BAnd,
    /// `B_OR`.
    BOr,
    /// `B_EXOR`.
    BExor,
    /// `==`.
    Eq,
    /// `<>`.
    Ne,
    /// `<`.
    Lt,
    /// `<=`.
    Le,
    /// `>`.
    Gt,
    /// `>=`.
    Ge,
    /// The geometric operator `:` (frame composition).
    Geo,
}

/// An expression with its line.
#[derive(Debug, Clone, PartialEq)]
pub struct Expr {
    /// The expression.
    pub kind: ExprKind,
    /// Line.
    pub line: u32,
}

/// An expression.
#[derive(Debug, Clone, PartialEq)]
pub enum ExprKind {
    /// Integer literal.
    Int(i64),
    /// Real literal.
    Real(f64),
    /// `TRUE`/`FALSE`.
    Bool(bool),
    /// String literal.
    Str(String),
    /// `#NAME`.
    Enum(String),
    /// A name.
    Name(String),
    /// `e[i, j]` (empty list: `e[]`, the whole CHAR array).
    Index(Box<Expr>, Vec<Expr>),
    /// `e.FIELD`.
    Field(Box<Expr>, String),
    /// `name(args)`.
    Call(String, Vec<Expr>),
    /// Unary operation.
    Unary(UnOp, Box<Expr>),
    /// Binary operation.
    Binary(BinOp, Box<Expr>, Box<Expr>),
    /// Aggregate `{[TYPE:] NAME value, ...}`.
    Aggregate(Option<String>, Vec<(String, Expr)>),
    /// An omitted argument `f(a,,b)` or the omitted last index of `NAME[1,]`.
    Omitted,
}
