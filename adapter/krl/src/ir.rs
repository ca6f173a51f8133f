//! The checked program the interpreter runs: names resolved to storage slots, types
//! checked, conversions made explicit. Built by [`crate::check`], run by [`crate::interp`].
//!
//! This module holds data only.

use crate::ast::{Approx, BinOp, Mode, MotionKind, RelFrame, UnOp};
use crate::types::Type;
use crate::value::Value;
use std::sync::Arc;

/// Variables the interpreter computes or forwards to the host instead of storing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Dyn {
    /// `$IN[n]` (read from the host).
    In,
    /// `$OUT[n]` (stored; writes forwarded to the host).
    Out,
    /// `$POS_ACT` (from the host's flange pose, in `$BASE`/`$TOOL`).
    PosAct,
    /// `$AXIS_ACT` (from the host).
    AxisAct,
    /// `$TIMER[n]` in ms.
    Timer,
    /// `$TIMER_STOP[n]`.
    TimerStop,
    /// `$TIMER_FLAG[n]` (`$TIMER[n] >= 0`).
    TimerFlag,
    /// `$FLAG[n]` (kept by the host: EthernetKRL sets flags when messages arrive).
    Flag,
}

/// Where a variable lives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Root {
    /// Slot in the current routine's frame.
    Local(usize),
    /// Slot in the global store.
    Global(usize),
    /// Computed by the interpreter.
    Dyn(Dyn),
    /// A `SIGNAL` over bits `from..=to` (1-based) of `$IN`/`$OUT`, read and written as an
    /// INT (the first bit least significant).
    Signal(Dyn, usize, usize),
}

/// One step from a variable to a part of it.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Step {
    /// Component index.
    Field(usize),
    /// 1-based indices and the array's dimensions.
    Index(Vec<Expr>, Vec<usize>),
    /// A partial index `NAME[i,]`: the leading indices select a row of the last
    /// dimension (dimensions of the whole array).
    Row(Vec<Expr>, Vec<usize>),
}

/// An assignable place.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Place {
    pub root: Root,
    pub steps: Vec<Step>,
    /// Name for messages (e.g. `$OUT[]`).
    pub name: Arc<str>,
}

/// Built-in functions run by the interpreter itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Builtin {
    Abs,
    Sqrt,
    Sin,
    Cos,
    Tan,
    Asin,
    Acos,
    Atan2,
    InvPos,
    StrLen,
    StrClear,
    StrCopy,
    StrAdd,
    StrComp,
    StrFind,
    Inverse,
    Forward,
    VarState,
    SWrite,
    SRead,
    Pulse,
    SetCdParams,
    CWrite,
    SetKrlMsg,
    StrDeclLen,
    StrToInt,
    StrToReal,
    StrToBool,
    ClearKrlMsg,
    ExistsKrlMsg,
}

/// An argument.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Arg {
    /// Passed by value.
    In(Expr),
    /// Passed by reference (copied in, copied back after the call).
    Out(Place),
    /// Omitted (`f(a,,b)`): the parameter stays invalid in the routine.
    Omitted,
}

/// A checked expression.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Expr {
    Const(Value),
    Load(Box<Place>),
    Field(Box<Expr>, usize),
    Unary(UnOp, Box<Expr>),
    Bin(BinOp, Box<Expr>, Box<Expr>),
    ToReal(Box<Expr>),
    ToInt(Box<Expr>),
    /// Structure conversion: component i of the result is component `map[i]` of the value.
    Convert(Box<Expr>, Arc<[Option<usize>]>),
    /// A fresh structure with the listed components set.
    Aggregate(Box<Value>, Vec<(usize, Expr)>),
    /// A string literal stored into a CHAR array of the given length.
    Chars(Arc<str>, usize),
    Call(usize, Vec<Arg>),
    Builtin(Builtin, Vec<Arg>),
    External(Arc<str>, Vec<Arg>),
}

/// BAS package commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Bas {
    InitMov,
    VelPtp,
    AccPtp,
    VelCp,
    AccCp,
    Tool,
    Base,
    Frames,
    PtpDat,
    CpDat,
    PtpParams,
    CpParams,
}

/// A checked statement.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Stmt {
    pub line: u32,
    pub s: S,
}

/// Statement kinds.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum S {
    Assign(Place, Expr),
    /// Aggregate assignment: only the components the aggregate lists change.
    Merge(Place, Expr),
    Eval(Expr),
    Bas(Bas, Option<Expr>),
    /// Statements run in order (the segments of a spline block).
    Block(Vec<Stmt>),
    If(Expr, Vec<Stmt>, Vec<Stmt>),
    Switch(Expr, Vec<(Vec<Value>, Vec<Stmt>)>, Vec<Stmt>),
    For(Place, Expr, Expr, i32, Vec<Stmt>),
    Loop(Vec<Stmt>),
    While(Expr, Vec<Stmt>),
    Repeat(Vec<Stmt>, Expr),
    Exit,
    WaitFor(Expr),
    WaitSec(Expr),
    Halt,
    Return(Option<Expr>),
    /// A motion.
    Motion(Box<Motion>),
    /// `BRAKE`: motions are instant here, so there is nothing to brake.
    Brake,
    /// A jump label (index of the label in the routine).
    Label(usize),
    /// `GOTO` the label with this index.
    Goto(usize),
    /// `TRIGGER`: the action, run at the start (`false`) or end (`true`) of the next motion.
    Trigger(bool, Box<Stmt>),
    /// `ON_ERROR_PROCEED`.
    OnErrorProceed,
    /// `RESUME`.
    Resume,
    /// A statement that names a system variable this interpreter does not model
    /// (accepted with a warning when loading): running it stops the program.
    Unknown(String),
    InterruptDecl(Expr, Expr, usize, Vec<Arg>),
    InterruptCtl(String, Option<Expr>),
    Nop,
}

/// A checked motion.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Motion {
    /// The word as written (`PTP`, `CIRC`, `LIN_REL`, `SPL`, ...).
    pub word: &'static str,
    pub kind: MotionKind,
    pub target: Expr,
    /// The target is Cartesian.
    pub cart: bool,
    /// CIRC auxiliary point (Cartesian).
    pub aux: Option<Expr>,
    /// CIRC angle in degrees.
    pub ca: Option<Expr>,
    pub rel: Option<RelFrame>,
    pub approx: Approx,
    /// `WITH` assignments (place, value, aggregate merge).
    pub with: Vec<(Place, Expr, bool)>,
}

/// A checked routine.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Routine {
    pub name: String,
    pub file: Arc<str>,
    pub line: u32,
    pub end_line: u32,
    pub params: Vec<(Mode, Type)>,
    pub ret: Option<Type>,
    /// Fresh values of the frame's slots (parameters first).
    pub locals: Vec<Value>,
    pub body: Vec<Stmt>,
}
