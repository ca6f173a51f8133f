//! The executor: runs a checked [`Program`] statement by statement against a [`Host`].
//!
//! Semantics kept from the controller: value semantics for every assignment; an unset
//! ("invalid") value stops the program when it is read; INT arithmetic is 32-bit and
//! checked, INT/INT divides with truncation, REAL→INT rounds; aggregates assign only the
//! components they list; a motion to a partial aggregate takes the missing components
//! from the current position; `BAS(#TOOL,n)`/`BAS(#BASE,n)` set `$TOOL = TOOL_DATA[n]`,
//! `$BASE = BASE_DATA[n]` (0 = `$NULLFRAME`); OUT parameters are copied in and copied
//! back when the routine returns. Interrupts fire on a rising edge of their condition,
//! checked after every statement while they are ON.
//!
//! Motions run as their end points: `CIRC`/`SCIRC`/`SPL` hand the host the end point
//! (with CA: the start point turned about the circle's centre), `PTP_REL`/`LIN_REL` the
//! absolute target, `WITH` values hold for that motion only. TRIGGER actions run at the
//! start or end point of the next motion; `GOTO` leaves blocks up to the one holding its
//! label; `RESUME` unwinds to the interrupt's declaring routine; `ON_ERROR_PROCEED` lets
//! the next statement's error pass; `PULSE` ends on the host clock.
//!
//! Not modelled: the advance run (every statement runs after the motion before it has
//! finished, as with `$ADVANCE = 0`), approximate positioning (targets are reached
//! exactly; the flag is passed to the host), the arc and spline paths between end
//! points, TRIGGER DELAY, `$ERR`, `$ROBROOT`/`$WORLD` offsets (the robot base
//! is the world), `#TCP` interpolation (external TCP), REAL as 32-bit float (values are
//! f64; the difference is below 0.2 µm at 2 m).

use crate::ast::{BinOp, RelFrame, UnOp};
use crate::check::{IO_COUNT, Program, TIMER_COUNT};
use crate::error::{Error, ErrorKind, Location, Result};
use crate::host::{Axes, Host, Motion, MotionSettings, Target};
use crate::ir::{self, Arg, Bas, Builtin, Dyn, Expr, Root, S, Step};
use crate::value::Value;
use reentry_kinematics::frames::{Kuka, Transform};
use std::sync::Arc;

/// Limits that stop a runaway program.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunOptions {
    /// A `WAIT FOR` that stays false for this much host time (seconds) stops the program.
    pub wait_limit_s: f64,
    /// A `WAIT FOR` that stays false for this many [`Host::idle`] calls stops the program
    /// (guards against a host clock that never advances).
    pub wait_limit_idles: u64,
    /// Stop after this many statements (an endless loop in a test).
    pub max_statements: u64,
    /// Deepest routine nesting.
    pub max_depth: usize,
    /// Run a submit program (`.sub`): each `LOOP` of the started routine's own body
    /// ends after this many cycles (`None`: loops run until `EXIT`, as on the
    /// controller, where a submit interpreter cycles until it is stopped).
    pub submit_cycles: Option<u64>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            wait_limit_s: 3600.0,
            wait_limit_idles: 10_000_000,
            max_statements: u64::MAX,
            max_depth: 64,
            submit_cycles: None,
        }
    }
}

enum Fault {
    Msg(ErrorKind, String),
    Located(Error),
    /// `RESUME`: unwinding to the routine level (depth) the interrupt was declared at.
    Resume(usize),
}

type R<T> = std::result::Result<T, Fault>;

fn rt<T>(m: impl Into<String>) -> R<T> {
    Err(Fault::Msg(ErrorKind::Runtime, m.into()))
}

enum Flow {
    Next,
    Exit,
    Return(Option<Value>),
    /// `GOTO` the label with this index (searched in the enclosing blocks).
    Goto(usize),
}

/// The counter values of a `FOR` loop: from, to (inclusive) and step.
#[derive(Clone, Copy)]
struct CounterRange {
    from: i32,
    to: i32,
    step: i32,
}

struct Frame {
    locals: Vec<Value>,
    file: Arc<str>,
}

#[derive(Debug, Clone, Copy)]
struct Timer {
    base_ms: f64,
    since: f64,
    stopped: bool,
}

struct Interrupt<'p> {
    number: i32,
    cond: &'p Expr,
    routine: usize,
    args: &'p [Arg],
    on: bool,
    last: bool,
    location: Location,
    /// Depth of the routine that declared it (where `RESUME` continues).
    level: usize,
}

/// A running (or ready) program: the program's variables and the controller state the
/// interpreter keeps (`$OUT`, timers, interrupts).
pub struct Interpreter<'p> {
    prog: &'p Program,
    globals: Vec<Value>,
    outputs: Vec<bool>,
    timers: [Timer; TIMER_COUNT],
    interrupts: Vec<Interrupt<'p>>,
    in_interrupt: bool,
    opts: RunOptions,
    statements: u64,
    motions: u64,
    depth: usize,
    /// Declaring level of the interrupt whose routine runs.
    resume_level: Option<usize>,
    /// TRIGGER actions waiting for the next motion (at its end: `true`).
    triggers: Vec<(bool, &'p ir::Stmt)>,
    /// `ON_ERROR_PROCEED` was executed: the next statement's error does not stop.
    proceed: bool,
    suppressed: Vec<Error>,
    /// `PULSE`s running: output index, state after the pulse, host time it ends.
    pulses: Vec<(usize, bool, f64)>,
    /// Text `CWRITE` wrote: channel handle and text.
    written: Vec<(i32, String)>,
    /// Messages `SET_KRLMSG` issued and not cleared.
    messages: Vec<KrlMessage>,
    next_message: i32,
}

/// A message a program issued with `SET_KRLMSG` (the controller's message window).
#[derive(Debug, Clone, PartialEq)]
pub struct KrlMessage {
    /// The handle `SET_KRLMSG` returned.
    pub handle: i32,
    /// `NOTIFY`, `STATE`, `QUIT` or `WAITING`.
    pub kind: String,
    /// `MODUL` and `NR` of the message.
    pub module: String,
    /// Message number.
    pub number: i32,
    /// `MSG_TXT` with `%1`..`%3` replaced by the parameters.
    pub text: String,
}

fn truth(v: &Value, what: &str) -> R<bool> {
    match v {
        Value::Bool(b) => Ok(*b),
        Value::Unset => rt(format!("{what} is invalid (never assigned)")),
        _ => rt(format!("{what} is not BOOL")),
    }
}

fn num(v: &Value) -> R<f64> {
    match v {
        Value::Int(i) => Ok(f64::from(*i)),
        Value::Real(r) => Ok(*r),
        Value::Char(c) => Ok(f64::from(*c)),
        Value::Unset => rt("value is invalid (never assigned)"),
        _ => rt("not a number"),
    }
}

fn int(v: &Value) -> R<i32> {
    match v {
        Value::Int(i) => Ok(*i),
        Value::Char(c) => Ok(i32::from(*c)),
        Value::Unset => rt("value is invalid (never assigned)"),
        _ => rt("not an INT"),
    }
}

fn to_kuka(v: &Value, what: &str) -> R<Kuka> {
    match v.kuka() {
        Some(k) => Ok(k),
        None => rt(format!("{what} has an invalid component (never assigned)")),
    }
}

/// A1..A6 (all set) and E1..E6 (unset: 0) of an AXIS/E6AXIS value.
fn axes_of(v: &Value, what: &str) -> R<Axes> {
    let mut a = Axes::default();
    for k in 0..6 {
        a.a[k] = match v.field(k).and_then(Value::as_f64) {
            Some(x) => x,
            None => return rt(format!("{what}: A{} is invalid (never assigned)", k + 1)),
        };
        a.e[k] = v.field(6 + k).and_then(Value::as_f64).unwrap_or(0.0);
    }
    Ok(a)
}

/// BAS: set every axis of the axis percentage array in `g[slot]` to `x` % (rounded).
fn bas_set_axis(g: &mut [Value], slot: usize, x: f64) -> R<()> {
    let xi = x.round();
    if !(0.0..=100.0).contains(&xi) {
        return rt(format!("BAS: {x} % outside 0..100"));
    }
    if let Value::Array(a) = &mut g[slot] {
        a.iter_mut().for_each(|e| *e = Value::Int(xi as i32));
    }
    Ok(())
}

/// BAS: set component `i` of the structure in `g[slot]` to `x`.
fn bas_set_field(g: &mut [Value], slot: usize, i: usize, x: Value) {
    if let Value::Struct(fs) = &mut g[slot] {
        fs[i] = x;
    }
}

/// BAS: read component `i` (named `what` in messages) of the structure in `g[slot]`.
fn bas_read(g: &[Value], slot: usize, i: usize, what: &str) -> R<f64> {
    match g[slot].field(i) {
        Some(v) => num(v).map_err(|_| {
            Fault::Msg(
                ErrorKind::Runtime,
                format!("BAS: {what} is invalid (never assigned)"),
            )
        }),
        None => rt(format!("BAS: {what} missing")),
    }
}

/// ABS, SQRT, the trigonometric built-ins (degrees) and INV_POS on their argument values.
fn math_builtin(b: Builtin, vals: &[Value]) -> R<Value> {
    let real = |v: &Value| num(v);
    let domain = |x: f64, what: &str| -> R<f64> {
        if x.is_finite() {
            Ok(x)
        } else {
            rt(format!("{what}: argument out of range"))
        }
    };
    Ok(match b {
        Builtin::Abs => match &vals[0] {
            Value::Int(i) => Value::Int(
                i.checked_abs()
                    .ok_or_else(|| Fault::Msg(ErrorKind::Runtime, "INT overflow".into()))?,
            ),
            v => Value::Real(real(v)?.abs()),
        },
        Builtin::Sqrt => Value::Real(domain(real(&vals[0])?.sqrt(), "SQRT")?),
        Builtin::Sin => Value::Real(real(&vals[0])?.to_radians().sin()),
        Builtin::Cos => Value::Real(real(&vals[0])?.to_radians().cos()),
        Builtin::Tan => Value::Real(domain(real(&vals[0])?.to_radians().tan(), "TAN")?),
        Builtin::Asin => Value::Real(domain(real(&vals[0])?.asin(), "ASIN")?.to_degrees()),
        Builtin::Acos => Value::Real(domain(real(&vals[0])?.acos(), "ACOS")?.to_degrees()),
        Builtin::Atan2 => Value::Real(real(&vals[0])?.atan2(real(&vals[1])?).to_degrees()),
        Builtin::InvPos => {
            let k = to_kuka(&vals[0], "INV_POS argument")?;
            let inv = Kuka::from_transform(&k.to_transform().inverse());
            let mut v = vals[0].clone();
            if let Value::Struct(fs) = &mut v {
                for (slot, x) in fs.iter_mut().zip(inv.to_array()) {
                    *slot = Value::Real(x);
                }
            }
            v
        }
        _ => return rt("internal error: built-in dispatch"),
    })
}

/// The text of a string argument (a CHAR array), or a runtime error.
fn text(v: &Value) -> R<String> {
    v.text()
        .ok_or_else(|| Fault::Msg(ErrorKind::Runtime, "not a string".into()))
}

/// The capacity of a string argument (its CHAR array's length; 0 for anything else).
fn cap(v: &Value) -> usize {
    match v {
        Value::Array(a) => a.len(),
        _ => 0,
    }
}

/// The string built-ins other than StrFind on their argument values (OUT ones are
/// written back by the caller).
fn string_builtin(b: Builtin, vals: &mut [Value]) -> R<Value> {
    Ok(match b {
        Builtin::StrLen => Value::Int(text(&vals[0])?.len() as i32),
        Builtin::StrClear => {
            let ok = vals[0].set_text("");
            Value::Bool(ok)
        }
        Builtin::StrCopy => {
            let s = text(&vals[1])?;
            let ok = s.len() <= cap(&vals[0]) && vals[0].set_text(&s);
            Value::Bool(ok)
        }
        Builtin::StrAdd => {
            let mut s = text(&vals[0])?;
            s.push_str(&text(&vals[1])?);
            if s.len() <= cap(&vals[0]) && vals[0].set_text(&s) {
                Value::Int(s.len() as i32)
            } else {
                Value::Int(0)
            }
        }
        Builtin::StrComp => {
            let a = text(&vals[0])?;
            let c = text(&vals[1])?;
            let case_sensitive = match &vals[2] {
                Value::Enum(e) => e.as_ref() == "CASE_SENS",
                _ => return rt("StrComp: case mode is invalid (never assigned)"),
            };
            Value::Bool(if case_sensitive {
                a == c
            } else {
                a.eq_ignore_ascii_case(&c)
            })
        }
        // The declared length (a string literal: its length).
        Builtin::StrDeclLen => Value::Int(match &vals[0] {
            Value::Array(a) => a.len() as i32,
            v => text(v)?.len() as i32,
        }),
        Builtin::StrToInt | Builtin::StrToReal | Builtin::StrToBool => {
            // Converted, or FALSE with the variable left as it was.
            let t = text(&vals[0])?;
            let t = t.trim();
            let v = match b {
                Builtin::StrToInt => t.parse::<i32>().ok().map(Value::Int),
                Builtin::StrToReal => t
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .map(Value::Real),
                _ => match t.to_ascii_uppercase().as_str() {
                    "TRUE" => Some(Value::Bool(true)),
                    "FALSE" => Some(Value::Bool(false)),
                    _ => None,
                },
            };
            match v {
                Some(v) => {
                    vals[1] = v;
                    Value::Bool(true)
                }
                None => Value::Bool(false),
            }
        }
        _ => return rt("internal error: built-in dispatch"),
    })
}

fn opt_u8(v: Option<&Value>) -> Option<u8> {
    match v {
        Some(Value::Int(i)) => u8::try_from(*i).ok(),
        _ => None,
    }
}

/// A place a value is stored into: its root, the element offsets within it, and the
/// name its errors give.
#[derive(Clone, Copy)]
struct Slot<'a> {
    root: Root,
    offs: &'a [usize],
    name: &'a str,
}

/// How a value is stored: replacing the place, or merged into it field by field (an
/// aggregate that names only some fields).
#[derive(Clone, Copy, PartialEq, Eq)]
enum Store {
    Replace,
    Merge,
}

impl<'a> Slot<'a> {
    /// The element `offs` of the place `p`.
    fn of(p: &'a ir::Place, offs: &'a [usize]) -> Self {
        Self {
            root: p.root,
            offs,
            name: &p.name,
        }
    }
}

impl Store {
    /// `Merge` for a merging statement, else `Replace`.
    fn merging(merge: bool) -> Self {
        if merge { Self::Merge } else { Self::Replace }
    }
}
impl<'p> Interpreter<'p> {
    /// A fresh state: every variable at its declared initial value, outputs off, timers
    /// stopped at 0.
    pub fn new(prog: &'p Program) -> Self {
        Self::with_options(prog, RunOptions::default())
    }

    /// A fresh state with limits.
    pub fn with_options(prog: &'p Program, opts: RunOptions) -> Self {
        Self {
            prog,
            globals: prog.init.clone(),
            outputs: vec![false; IO_COUNT],
            timers: [Timer {
                base_ms: 0.0,
                since: 0.0,
                stopped: true,
            }; TIMER_COUNT],
            interrupts: vec![],
            in_interrupt: false,
            opts,
            statements: 0,
            motions: 0,
            depth: 0,
            resume_level: None,
            triggers: vec![],
            proceed: false,
            suppressed: vec![],
            pulses: vec![],
            written: vec![],
            messages: vec![],
            next_message: 1,
        }
    }

    /// Run the global routine `name` (a module's main `DEF`, or a `GLOBAL DEF` without
    /// parameters) to its end.
    pub fn run(&mut self, host: &mut dyn Host, name: &str) -> Result<()> {
        let prog = self.prog;
        let Some(r) = prog.routine_named(name) else {
            let f: Arc<str> = Arc::from("<run>");
            return Err(Error::new(
                ErrorKind::Check,
                &f,
                0,
                format!(
                    "no global routine `{}` (have: {})",
                    name.to_ascii_uppercase(),
                    prog.entry_points().join(", ")
                ),
            ));
        };
        let routine = &prog.routines[r];
        if !routine.params.is_empty() {
            return Err(Error::new(
                ErrorKind::Check,
                &routine.file,
                routine.line,
                format!(
                    "`{}` takes parameters; only a routine without parameters can be started",
                    routine.name
                ),
            ));
        }
        let mut dummy = Frame {
            locals: vec![],
            file: routine.file.clone(),
        };
        match self.call(host, &mut dummy, r, &[]) {
            Ok(_) => Ok(()),
            Err(e) => Err(into_error(e, &routine.file, routine.line)),
        }
    }

    /// Errors `ON_ERROR_PROCEED` let pass, in order.
    pub fn suppressed_errors(&self) -> &[Error] {
        &self.suppressed
    }

    /// The messages issued with `SET_KRLMSG` and not cleared (a `NOTIFY` message is
    /// kept as well: the simulated controller has no operator to dismiss it).
    pub fn messages(&self) -> &[KrlMessage] {
        &self.messages
    }

    /// What `CWRITE` wrote: channel handle and text, in order.
    pub fn written(&self) -> &[(i32, String)] {
        &self.written
    }

    /// Evaluate an expression in the global scope (e.g. `$POS_ACT`, `BASE_DATA[1]`,
    /// `$OUT[3]`, a global data-list variable).
    pub fn eval(&mut self, host: &mut dyn Host, expr: &str) -> Result<Value> {
        let (e, _) = self.prog.compile_expr(expr)?;
        let mut f = Frame {
            locals: vec![],
            file: Arc::from("<query>"),
        };
        self.eval_expr(host, &mut f, &e)
            .map_err(|e| into_error(e, &Arc::from("<query>"), 1))
    }

    /// Assign `value` (KRL text, e.g. `{X 10, Y 0, Z 5, A 0, B 0, C 0}`) to `target`
    /// (e.g. `BASE_DATA[1]`) in the global scope, with the program's type rules.
    pub fn assign(&mut self, host: &mut dyn Host, target: &str, value: &str) -> Result<()> {
        let st = self.prog.compile_assign(target, value)?;
        let mut f = Frame {
            locals: vec![],
            file: Arc::from("<host>"),
        };
        let (S::Assign(p, e) | S::Merge(p, e)) = &st.s else {
            return Err(Error::new(
                ErrorKind::Check,
                &f.file,
                1,
                "not an assignment",
            ));
        };
        let res = (|| {
            let v = self.eval_expr(host, &mut f, e)?;
            let offs = self.offsets(host, &mut f, &p.steps)?;
            self.write(
                host,
                &mut f,
                Slot::of(p, &offs),
                v,
                Store::merging(matches!(st.s, S::Merge(..))),
            )
        })();
        res.map_err(|e| into_error(e, &Arc::from("<host>"), 1))
    }

    /// Set a FRAME-typed variable (e.g. `BASE_DATA[3]`, `TOOL_DATA[1]`, `$BASE`) to a pose.
    pub fn set_frame(&mut self, host: &mut dyn Host, target: &str, k: &Kuka) -> Result<()> {
        let v = format!(
            "{{FRAME: X {:?},Y {:?},Z {:?},A {:?},B {:?},C {:?}}}",
            k.x, k.y, k.z, k.a, k.b, k.c
        );
        self.assign(host, target, &v)
    }

    /// The state of `$OUT[n]` (1-based; false outside 1..=4096).
    pub fn output(&self, n: usize) -> bool {
        n >= 1 && self.outputs.get(n - 1).copied().unwrap_or(false)
    }

    /// Statements executed so far.
    pub fn statements(&self) -> u64 {
        self.statements
    }

    /// Motions executed so far.
    pub fn motions(&self) -> u64 {
        self.motions
    }

    fn global_frame(&self, slot: usize, what: &str) -> R<Transform> {
        Ok(to_kuka(&self.globals[slot], what)?.to_transform())
    }

    fn call(
        &mut self,
        host: &mut dyn Host,
        caller: &mut Frame,
        r: usize,
        args: &[Arg],
    ) -> R<Option<Value>> {
        let prog = self.prog;
        let routine = &prog.routines[r];
        if self.depth >= self.opts.max_depth {
            return rt(format!(
                "calls nested deeper than {} (endless recursion?)",
                self.opts.max_depth
            ));
        }
        let mut frame = Frame {
            locals: routine.locals.clone(),
            file: routine.file.clone(),
        };
        let mut outs: Vec<(Root, Vec<usize>, usize)> = vec![];
        for (k, a) in args.iter().enumerate() {
            match a {
                Arg::In(e) => frame.locals[k] = self.eval_expr(host, caller, e)?,
                Arg::Out(p) => {
                    let offs = self.offsets(host, caller, &p.steps)?;
                    frame.locals[k] = self.read_raw(host, caller, p.root, &offs, &p.name)?;
                    outs.push((p.root, offs, k));
                }
                // The parameter stays invalid; nothing is copied back.
                Arg::Omitted => {}
            }
        }
        self.depth += 1;
        let res = self.block(host, &mut frame, &routine.body);
        self.depth -= 1;
        let ret = match res? {
            Flow::Return(v) => v,
            Flow::Next | Flow::Exit => None,
            Flow::Goto(_) => return rt("GOTO to a label outside the routine"),
        };
        if routine.ret.is_some() && ret.is_none() {
            return Err(Fault::Located(Error::new(
                ErrorKind::Runtime,
                &routine.file,
                routine.end_line,
                format!("function `{}` ended without RETURN", routine.name),
            )));
        }
        for (root, offs, k) in outs {
            let v = std::mem::replace(&mut frame.locals[k], Value::Unset);
            self.write(
                host,
                caller,
                Slot {
                    root,
                    offs: &offs,
                    name: "OUT parameter",
                },
                v,
                Store::Replace,
            )?;
        }
        Ok(ret)
    }

    fn block(&mut self, host: &mut dyn Host, f: &mut Frame, stmts: &'p [ir::Stmt]) -> R<Flow> {
        let mut i = 0;
        while i < stmts.len() {
            let s = &stmts[i];
            i += 1;
            let proceed = std::mem::take(&mut self.proceed);
            let mut res = self
                .stmt(host, f, s)
                .map_err(|e| locate(e, &f.file, s.line));
            if !self.interrupts.is_empty()
                && !self.in_interrupt
                && res.is_ok()
                && let Err(e) = self.poll_interrupts(host)
            {
                res = Err(locate(e, &f.file, s.line));
            }
            match res {
                Ok(Flow::Next) => {}
                Ok(Flow::Goto(k)) => match stmts.iter().position(|x| x.s == S::Label(k)) {
                    Some(j) => i = j + 1,
                    None => return Ok(Flow::Goto(k)),
                },
                Ok(flow) => return Ok(flow),
                // RESUME continues after the statement of the declaring routine that
                // was running when the interrupt came.
                Err(Fault::Resume(level)) if level == self.depth => {}
                Err(Fault::Located(e))
                    if proceed && matches!(e.kind, ErrorKind::Runtime | ErrorKind::Host) =>
                {
                    self.suppressed.push(e);
                }
                Err(e) => return Err(e),
            }
        }
        Ok(Flow::Next)
    }

    fn stmt(&mut self, host: &mut dyn Host, f: &mut Frame, st: &'p ir::Stmt) -> R<Flow> {
        self.statements += 1;
        if self.statements > self.opts.max_statements {
            return rt(format!(
                "more than {} statements executed (endless loop?)",
                self.opts.max_statements
            ));
        }
        if !self.pulses.is_empty() {
            self.end_pulses(host);
        }
        match &st.s {
            S::Assign(p, e) | S::Merge(p, e) => {
                let v = self.eval_expr(host, f, e)?;
                let offs = self.offsets(host, f, &p.steps)?;
                self.write(
                    host,
                    f,
                    Slot::of(p, &offs),
                    v,
                    Store::merging(matches!(st.s, S::Merge(..))),
                )?;
            }
            S::Eval(e) => {
                self.eval_expr(host, f, e)?;
            }
            S::Bas(cmd, v) => {
                let v = match v {
                    Some(e) => Some(num(&self.eval_expr(host, f, e)?)?),
                    None => None,
                };
                self.bas(*cmd, v)?;
            }
            S::If(c, t, e) => {
                let c = truth(&self.eval_expr(host, f, c)?, "IF condition")?;
                return self.block(host, f, if c { t } else { e });
            }
            S::Switch(e, cases, default) => return self.switch_stmt(host, f, e, cases, default),
            S::For(p, a, b, step, body) => {
                let a = int(&self.eval_expr(host, f, a)?)?;
                let b = int(&self.eval_expr(host, f, b)?)?;
                let range = CounterRange {
                    from: a,
                    to: b,
                    step: *step,
                };
                return self.for_loop(host, f, p, range, body);
            }
            S::Loop(body) => return self.loop_stmt(host, f, body),
            S::While(c, body) => return self.while_stmt(host, f, c, body),
            S::Repeat(body, c) => return self.repeat_stmt(host, f, body, c),
            S::Exit => return Ok(Flow::Exit),
            S::WaitFor(c) => self.wait_for(host, f, c)?,
            S::WaitSec(e) => {
                let t = num(&self.eval_expr(host, f, e)?)?;
                if t < 0.0 || !t.is_finite() {
                    return rt(format!("WAIT SEC {t}: time must not be negative"));
                }
                host.wait_sec(t)
                    .map_err(|e| Fault::Msg(ErrorKind::Host, e.message))?;
            }
            S::Halt => {
                let at = Location {
                    file: f.file.clone(),
                    line: st.line,
                };
                host.halt(&at)
                    .map_err(|e| Fault::Msg(ErrorKind::Host, format!("HALT: {}", e.message)))?;
            }
            S::Return(e) => {
                let v = match e {
                    Some(e) => Some(self.eval_expr(host, f, e)?),
                    None => None,
                };
                return Ok(Flow::Return(v));
            }
            S::Motion(m) => {
                let loc = Location {
                    file: f.file.clone(),
                    line: st.line,
                };
                self.motion_stmt(host, f, m, loc)?;
            }
            S::Block(body) => return self.block(host, f, body),
            S::InterruptDecl(n, c, r, args) => {
                let number = int(&self.eval_expr(host, f, n)?)?;
                let location = Location {
                    file: f.file.clone(),
                    line: st.line,
                };
                self.declare_interrupt(number, c, *r, args, location)?;
            }
            S::InterruptCtl(what, n) => self.interrupt_ctl(host, f, what, n.as_ref())?,
            _ => return self.stmt_control(st),
        }
        Ok(Flow::Next)
    }

    /// `SWITCH`: run the body of the first `CASE` listing the value, else the `DEFAULT`.
    fn switch_stmt(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        e: &Expr,
        cases: &'p [(Vec<Value>, Vec<ir::Stmt>)],
        default: &'p [ir::Stmt],
    ) -> R<Flow> {
        let v = self.eval_expr(host, f, e)?;
        if v == Value::Unset {
            return rt("SWITCH value is invalid (never assigned)");
        }
        let body = cases
            .iter()
            .find(|(vs, _)| vs.contains(&v))
            .map(|(_, b)| b.as_slice())
            .unwrap_or(default);
        self.block(host, f, body)
    }

    /// `FOR`: run `body` for each counter value of `range`, the counter read back after
    /// each pass (the body may change it).
    fn for_loop(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        p: &ir::Place,
        range: CounterRange,
        body: &'p [ir::Stmt],
    ) -> R<Flow> {
        let (a, b) = (range.from, range.to);
        let mut i = i64::from(a);
        let step = i64::from(range.step);
        while (step > 0 && i <= i64::from(b)) || (step < 0 && i >= i64::from(b)) {
            let offs = self.offsets(host, f, &p.steps)?;
            self.write(
                host,
                f,
                Slot::of(p, &offs),
                Value::Int(i as i32),
                Store::Replace,
            )?;
            match self.block(host, f, body)? {
                Flow::Next => {}
                Flow::Exit => return Ok(Flow::Next),
                r => return Ok(r),
            }
            let offs = self.offsets(host, f, &p.steps)?;
            i = i64::from(int(&self.read_raw(host, f, p.root, &offs, &p.name)?)?) + step;
        }
        // The counter holds the first value that failed the test, as on the controller.
        if let Ok(v) = i32::try_from(i) {
            let offs = self.offsets(host, f, &p.steps)?;
            self.write(host, f, Slot::of(p, &offs), Value::Int(v), Store::Replace)?;
        }
        Ok(Flow::Next)
    }

    /// `LOOP`: run `body` until `EXIT` (or the submit cycle count).
    fn loop_stmt(&mut self, host: &mut dyn Host, f: &mut Frame, body: &'p [ir::Stmt]) -> R<Flow> {
        // A submit program's cycle loop (the started routine's own LOOP) is
        // bounded when a cycle count is set.
        let limit = self.opts.submit_cycles.filter(|_| self.depth == 1);
        let mut cycles = 0u64;
        loop {
            if limit.is_some_and(|n| cycles >= n) {
                return Ok(Flow::Next);
            }
            cycles += 1;
            match self.block(host, f, body)? {
                Flow::Next => {}
                Flow::Exit => return Ok(Flow::Next),
                r => return Ok(r),
            }
        }
    }

    /// `WHILE`: run `body` while `c` holds.
    fn while_stmt(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        c: &Expr,
        body: &'p [ir::Stmt],
    ) -> R<Flow> {
        while truth(&self.eval_expr(host, f, c)?, "WHILE condition")? {
            match self.block(host, f, body)? {
                Flow::Next => {}
                Flow::Exit => return Ok(Flow::Next),
                r => return Ok(r),
            }
        }
        Ok(Flow::Next)
    }

    /// `REPEAT`: run `body` until `c` holds after it.
    fn repeat_stmt(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        body: &'p [ir::Stmt],
        c: &Expr,
    ) -> R<Flow> {
        loop {
            match self.block(host, f, body)? {
                Flow::Next => {}
                Flow::Exit => return Ok(Flow::Next),
                r => return Ok(r),
            }
            if truth(&self.eval_expr(host, f, c)?, "UNTIL condition")? {
                break;
            }
        }
        Ok(Flow::Next)
    }

    /// `WAIT FOR`: idle the host until `c` holds, polling interrupts, within the wait limits.
    fn wait_for(&mut self, host: &mut dyn Host, f: &mut Frame, c: &Expr) -> R<()> {
        let start = host.now();
        let mut idles = 0u64;
        while !truth(&self.eval_expr(host, f, c)?, "WAIT FOR condition")? {
            if !self.interrupts.is_empty() && !self.in_interrupt {
                self.poll_interrupts(host)?;
            }
            let waited = host.now() - start;
            if waited > self.opts.wait_limit_s || idles >= self.opts.wait_limit_idles {
                return rt(format!(
                    "WAIT FOR still false after {waited:.3} s ({idles} idle steps)"
                ));
            }
            host.idle()
                .map_err(|e| Fault::Msg(ErrorKind::Host, e.message))?;
            idles += 1;
        }
        Ok(())
    }

    /// `INTERRUPT DECL`: (re)declare interrupt `number` (off) at the current routine level.
    fn declare_interrupt(
        &mut self,
        number: i32,
        cond: &'p Expr,
        routine: usize,
        args: &'p [Arg],
        location: Location,
    ) -> R<()> {
        if !(1..=128).contains(&number) {
            return rt(format!("interrupt number {number} outside 1..128"));
        }
        self.interrupts.retain(|i| i.number != number);
        self.interrupts.push(Interrupt {
            number,
            cond,
            routine,
            args,
            on: false,
            last: false,
            location,
            level: self.depth,
        });
        Ok(())
    }

    /// `INTERRUPT ON|OFF|ENABLE|DISABLE [n]`: switch interrupt `n` (or all); switching one
    /// on samples its condition, so only a later rising edge fires it.
    fn interrupt_ctl(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        what: &str,
        n: Option<&Expr>,
    ) -> R<()> {
        let n = match n {
            Some(e) => Some(int(&self.eval_expr(host, f, e)?)?),
            None => None,
        };
        let on = matches!(what, "ON" | "ENABLE");
        let mut found = false;
        for k in 0..self.interrupts.len() {
            if n.is_some_and(|n| self.interrupts[k].number != n) {
                continue;
            }
            found = true;
            if on && !self.interrupts[k].on {
                let cond = self.interrupts[k].cond;
                let mut g = Frame {
                    locals: vec![],
                    file: f.file.clone(),
                };
                self.interrupts[k].last =
                    truth(&self.eval_expr(host, &mut g, cond)?, "interrupt condition")?;
            }
            self.interrupts[k].on = on;
        }
        if let (false, Some(n)) = (found, n) {
            return rt(format!(
                "INTERRUPT {what} {n}: interrupt {n} is not declared"
            ));
        }
        Ok(())
    }

    /// Jumps, BRAKE, RESUME, TRIGGER, ON_ERROR_PROCEED and statements that only stop.
    fn stmt_control(&mut self, st: &'p ir::Stmt) -> R<Flow> {
        match &st.s {
            S::Nop | S::Label(_) => {}
            S::Goto(k) => return Ok(Flow::Goto(*k)),
            S::Brake => {
                // Motions are instant here: nothing moves while an interrupt routine
                // runs, so there is nothing to brake.
                if !self.in_interrupt {
                    return rt("BRAKE is only allowed in an interrupt routine");
                }
            }
            S::Resume => {
                let Some(level) = self.resume_level else {
                    return rt("RESUME is only allowed in an interrupt routine");
                };
                return Err(Fault::Resume(level));
            }
            S::Trigger(end, action) => self.triggers.push((*end, action)),
            S::OnErrorProceed => self.proceed = true,
            S::Unknown(m) => return rt(format!("{m}: the run stops here")),
            _ => return rt("internal error: statement dispatch"),
        }
        Ok(Flow::Next)
    }

    /// End the `PULSE`s whose time is up.
    fn end_pulses(&mut self, host: &mut dyn Host) {
        let now = host.now();
        let mut k = 0;
        while k < self.pulses.len() {
            let (i, after, end) = self.pulses[k];
            if now >= end {
                self.outputs[i] = after;
                host.output(i + 1, after);
                self.pulses.swap_remove(k);
            } else {
                k += 1;
            }
        }
    }

    /// Run the TRIGGER actions of one end of a motion (global scope).
    fn fire(&mut self, host: &mut dyn Host, triggers: &[(bool, &'p ir::Stmt)], end: bool) -> R<()> {
        for (at_end, st) in triggers {
            if *at_end == end {
                let mut g = Frame {
                    locals: vec![],
                    file: Arc::from("<trigger>"),
                };
                self.stmt(host, &mut g, st)?;
            }
        }
        Ok(())
    }

    /// A motion statement: `WITH` values for this motion only, relative and circular
    /// targets resolved to their end point, TRIGGER actions at its start and end.
    fn motion_stmt(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        m: &'p ir::Motion,
        loc: Location,
    ) -> R<()> {
        let mut saved = vec![];
        for (p, e, merge) in &m.with {
            let v = self.eval_expr(host, f, e)?;
            let offs = self.offsets(host, f, &p.steps)?;
            let old = self.read_raw(host, f, p.root, &offs, &p.name)?;
            self.write(host, f, Slot::of(p, &offs), v, Store::merging(*merge))?;
            saved.push((p, offs, old));
        }
        let res = self.motion_resolved(host, f, m, loc);
        for (p, offs, old) in saved.into_iter().rev() {
            self.write(host, f, Slot::of(p, &offs), old, Store::Replace)?;
        }
        res
    }

    fn motion_resolved(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        m: &'p ir::Motion,
        loc: Location,
    ) -> R<()> {
        let mut v = self.eval_expr(host, f, &m.target)?;
        if let Some(rel) = m.rel {
            v = self.relative_target(host, &v, m.cart, rel)?;
        }
        let aux = match &m.aux {
            Some(a) => {
                let av = self.eval_expr(host, f, a)?;
                Some(self.cart_filled(host, &av)?)
            }
            None => None,
        };
        if let Some(aux) = aux {
            let ca = match &m.ca {
                Some(e) => Some(num(&self.eval_expr(host, f, e)?)?),
                None => None,
            };
            v = self.circ_end(host, aux, v, ca, m.word)?;
        }
        let triggers = std::mem::take(&mut self.triggers);
        self.fire(host, &triggers, false)?;
        self.motion(host, m, v, aux, loc)?;
        self.fire(host, &triggers, true)
    }

    /// A Cartesian value with unset X..C taken from `$POS_ACT`.
    fn cart_filled(&mut self, host: &mut dyn Host, v: &Value) -> R<Kuka> {
        let now = self.pos_act(host)?;
        let mut p = [0.0; 6];
        for (k, slot) in p.iter_mut().enumerate() {
            *slot = v.field(k).and_then(Value::as_f64).unwrap_or(now[k]);
        }
        Ok(Kuka::new(p[0], p[1], p[2], p[3], p[4], p[5]))
    }

    /// `PTP_REL`/`LIN_REL`: the absolute target. Axis offsets add to the current axes;
    /// Cartesian ones move the TCP along `$BASE`'s axes and turn it about them at the
    /// TCP (`#BASE`), or compose in the tool frame (`#TOOL`). Unset components are 0.
    fn relative_target(
        &mut self,
        host: &mut dyn Host,
        v: &Value,
        cart: bool,
        rel: RelFrame,
    ) -> R<Value> {
        let d = |k: usize| v.field(k).and_then(Value::as_f64).unwrap_or(0.0);
        if !cart {
            let a = host
                .axes()
                .map_err(|e| Fault::Msg(ErrorKind::Host, e.message))?;
            let vals: Vec<Value> = (0..12)
                .map(|k| {
                    let now = if k < 6 { a.a[k] } else { a.e[k - 6] };
                    Value::Real(now + d(k))
                })
                .collect();
            return Ok(Value::Struct(vals.into_boxed_slice()));
        }
        let now = self.pos_act(host)?;
        let cur = Kuka::new(now[0], now[1], now[2], now[3], now[4], now[5]).to_transform();
        let off = Kuka::new(d(0), d(1), d(2), d(3), d(4), d(5)).to_transform();
        let t = match rel {
            RelFrame::Tool => cur * off,
            RelFrame::Base => Transform::from_parts(
                nalgebra::Translation3::from(cur.translation.vector + off.translation.vector),
                off.rotation * cur.rotation,
            ),
        };
        let k = Kuka::from_transform(&t);
        let mut out = v.clone();
        if let Value::Struct(fs) = &mut out {
            for (slot, x) in fs.iter_mut().zip(k.to_array()) {
                *slot = Value::Real(x);
            }
            // Status and Turn of the start stay; external axes add.
            for (k, slot) in fs.iter_mut().enumerate().skip(8) {
                *slot = Value::Real(now[k] + d(k));
            }
        }
        Ok(out)
    }

    /// `CIRC aux, target [, CA angle]`: the end point of the arc through the current
    /// TCP, `aux` and `target`. Without CA it is the target; with CA the start point
    /// turned by the angle about the circle's centre (positive: towards aux), with the
    /// target's orientation.
    fn circ_end(
        &mut self,
        host: &mut dyn Host,
        aux: Kuka,
        v: Value,
        ca: Option<f64>,
        word: &str,
    ) -> R<Value> {
        use nalgebra::{Rotation3, Unit, Vector3};
        let now = self.pos_act(host)?;
        let tgt = self.cart_filled(host, &v)?;
        let p1 = Vector3::new(now[0], now[1], now[2]);
        let a = Vector3::new(aux.x, aux.y, aux.z) - p1;
        let b = Vector3::new(tgt.x, tgt.y, tgt.z) - p1;
        let n = a.cross(&b);
        if a.norm() < 1e-3
            || b.norm() < 1e-3
            || (b - a).norm() < 1e-3
            || n.norm() < 1e-6 * a.norm() * b.norm()
        {
            return rt(format!(
                "{word}: start, auxiliary and target points do not define a circle (two coincide or all lie on one line)"
            ));
        }
        let Some(ca) = ca else { return Ok(v) };
        let centre = p1
            + (b.cross(&n) * a.norm_squared() + n.cross(&a) * b.norm_squared())
                / (2.0 * n.norm_squared());
        let rot = Rotation3::from_axis_angle(&Unit::new_normalize(n), ca.to_radians());
        let end = centre + rot * (p1 - centre);
        let mut out = v;
        if let Value::Struct(fs) = &mut out {
            let xyzabc = [end.x, end.y, end.z, tgt.a, tgt.b, tgt.c];
            for (slot, x) in fs.iter_mut().zip(xyzabc) {
                *slot = Value::Real(x);
            }
        }
        Ok(out)
    }

    fn poll_interrupts(&mut self, host: &mut dyn Host) -> R<()> {
        for k in 0..self.interrupts.len() {
            if !self.interrupts[k].on {
                continue;
            }
            let (cond, r, args, loc) = {
                let i = &self.interrupts[k];
                (i.cond, i.routine, i.args, i.location.clone())
            };
            let mut g = Frame {
                locals: vec![],
                file: loc.file.clone(),
            };
            let now = truth(
                &self
                    .eval_expr(host, &mut g, cond)
                    .map_err(|e| locate(e, &loc.file, loc.line))?,
                "interrupt condition",
            )?;
            let fire = now && !self.interrupts[k].last;
            self.interrupts[k].last = now;
            if fire {
                self.in_interrupt = true;
                let prev = self.resume_level.replace(self.interrupts[k].level);
                let res = self.call(host, &mut g, r, args);
                self.in_interrupt = false;
                self.resume_level = prev;
                res.map_err(|e| locate(e, &loc.file, loc.line))?;
            }
        }
        Ok(())
    }

    fn motion(
        &mut self,
        host: &mut dyn Host,
        m: &ir::Motion,
        v: Value,
        aux: Option<Kuka>,
        location: Location,
    ) -> R<()> {
        let (kind, cart, approx) = (m.kind, m.cart, m.approx);
        let s = self.prog.sys;
        let Value::Struct(fields) = v else {
            return rt("motion target is not a structure");
        };
        if self.globals[s.ipo_mode] == Value::Enum(Arc::from("TCP")) {
            return rt("$IPO_MODE #TCP (external TCP) is not supported by this interpreter");
        }
        let base = self.global_frame(s.base, "$BASE")?;
        let tool = self.global_frame(s.tool, "$TOOL")?;
        let settings = self.settings(base, tool)?;
        let mut current: Option<Axes> = None;
        let mut axes_now = |host: &mut dyn Host| -> R<Axes> {
            if let Some(a) = current {
                return Ok(a);
            }
            let a = host
                .axes()
                .map_err(|e| Fault::Msg(ErrorKind::Host, e.message))?;
            current = Some(a);
            Ok(a)
        };
        let target = if cart {
            let mut p = [0.0; 6];
            let mut missing = false;
            for (k, slot) in p.iter_mut().enumerate() {
                match fields[k].as_f64() {
                    Some(x) => *slot = x,
                    None => missing = true,
                }
            }
            if missing {
                let now = self.pos_act(host)?;
                for (k, slot) in p.iter_mut().enumerate() {
                    *slot = fields[k].as_f64().unwrap_or(now[k]);
                }
            }
            let mut ext = [0.0; 6];
            let have_ext = fields.len() >= 14;
            for (k, slot) in ext.iter_mut().enumerate() {
                *slot = match fields.get(8 + k).and_then(Value::as_f64) {
                    Some(x) if have_ext => x,
                    _ => axes_now(host)?.e[k],
                };
            }
            let tcp = Kuka::new(p[0], p[1], p[2], p[3], p[4], p[5]);
            if !tcp.is_finite() {
                return rt("motion target is not finite");
            }
            Target::Cartesian {
                tcp_in_base: tcp,
                flange: base * tcp.to_transform() * tool.inverse(),
                status: opt_u8(fields.get(6)),
                turn: opt_u8(fields.get(7)),
                ext,
            }
        } else {
            let mut ax = Axes::default();
            for k in 0..6 {
                ax.a[k] = match fields[k].as_f64() {
                    Some(x) => x,
                    None => axes_now(host)?.a[k],
                };
                ax.e[k] = match fields.get(6 + k).and_then(Value::as_f64) {
                    Some(x) => x,
                    None => axes_now(host)?.e[k],
                };
            }
            if ax.a.iter().chain(&ax.e).any(|x| !x.is_finite()) {
                return rt("motion target is not finite");
            }
            Target::Axes(ax)
        };
        self.motions += 1;
        let word = m.word;
        let m = Motion {
            kind,
            word,
            aux,
            target,
            approx,
            settings,
            location,
        };
        host.motion(&m)
            .map_err(|e| Fault::Msg(ErrorKind::Host, format!("{word} refused: {}", e.message)))
    }

    fn settings(&self, base: Transform, tool: Transform) -> R<MotionSettings> {
        let s = self.prog.sys;
        let field = |slot: usize, i: usize| {
            self.globals[slot]
                .field(i)
                .and_then(Value::as_f64)
                .unwrap_or(f64::NAN)
        };
        let mut vel_axis = [0.0; 6];
        if let Value::Array(a) = &self.globals[s.vel_axis] {
            for (k, v) in vel_axis.iter_mut().enumerate() {
                *v = a.get(k).and_then(Value::as_f64).unwrap_or(f64::NAN);
            }
        }
        Ok(MotionSettings {
            base,
            tool,
            vel_cp: field(s.vel, 0),
            vel_axis,
            apo_cdis: field(s.apo, 2),
            apo_cptp: field(s.apo, 1),
        })
    }

    /// `$POS_ACT` as X Y Z A B C S T E1..E6.
    fn pos_act(&mut self, host: &mut dyn Host) -> R<[f64; 14]> {
        let s = self.prog.sys;
        let base = self.global_frame(s.base, "$BASE")?;
        let tool = self.global_frame(s.tool, "$TOOL")?;
        let fl = host
            .flange()
            .map_err(|e| Fault::Msg(ErrorKind::Host, e.message))?;
        let ax = host
            .axes()
            .map_err(|e| Fault::Msg(ErrorKind::Host, e.message))?;
        let k = Kuka::from_transform(&(base.inverse() * fl.pose * tool));
        let mut out = [0.0; 14];
        out[..6].copy_from_slice(&k.to_array());
        out[6] = f64::from(fl.status);
        out[7] = f64::from(fl.turn);
        out[8..].copy_from_slice(&ax.e);
        Ok(out)
    }

    /// `BAS(cmd, v)`: set the motion parameters, tool and base as KUKA's BAS.SRC does.
    fn bas(&mut self, cmd: Bas, v: Option<f64>) -> R<()> {
        let s = self.prog.sys;
        let val = v.unwrap_or(0.0);
        match cmd {
            Bas::InitMov => {
                bas_set_axis(&mut self.globals, s.vel_axis, 100.0)?;
                bas_set_axis(&mut self.globals, s.acc_axis, 100.0)?;
                bas_set_field(&mut self.globals, s.vel, 0, Value::Real(2.0));
                bas_set_field(&mut self.globals, s.vel, 1, Value::Real(200.0));
                bas_set_field(&mut self.globals, s.vel, 2, Value::Real(200.0));
                bas_set_field(&mut self.globals, s.acc, 0, Value::Real(2.3));
                bas_set_field(&mut self.globals, s.acc, 1, Value::Real(100.0));
                bas_set_field(&mut self.globals, s.acc, 2, Value::Real(100.0));
            }
            Bas::VelPtp => bas_set_axis(&mut self.globals, s.vel_axis, val)?,
            Bas::AccPtp => bas_set_axis(&mut self.globals, s.acc_axis, val)?,
            Bas::VelCp => bas_set_field(&mut self.globals, s.vel, 0, Value::Real(val)),
            Bas::AccCp => bas_set_field(&mut self.globals, s.acc, 0, Value::Real(val)),
            Bas::Tool | Bas::Base => {
                let n = val.round();
                let tool = cmd == Bas::Tool;
                self.select_frame(tool, n)?;
            }
            Bas::Frames => {
                let t = bas_read(&self.globals, s.fdat_act, 0, "FDAT_ACT.TOOL_NO")?;
                let b = bas_read(&self.globals, s.fdat_act, 1, "FDAT_ACT.BASE_NO")?;
                self.select_frame(true, t)?;
                self.select_frame(false, b)?;
                if let Some(ipo) = self.globals[s.fdat_act].field(2).cloned()
                    && ipo != Value::Unset
                {
                    self.globals[s.ipo_mode] = ipo;
                }
            }
            Bas::PtpDat | Bas::PtpParams => self.bas_ptp_dat(cmd, val)?,
            Bas::CpDat | Bas::CpParams => self.bas_cp_dat(cmd, val)?,
        }
        Ok(())
    }

    /// VEL (`None` when the structure has none or it was never assigned), ACC and
    /// APO_DIST of the motion data `act` (a `PDAT` or `LDAT` global, `ty` its type),
    /// read by name: a controller's `$config.dat` defines PDAT/LDAT for its KSS version
    /// (KSS 8.x PDAT and LDAT have no VEL: the velocity is BAS's argument).
    fn motion_dat(&self, ty: &str, act: usize, name: &str) -> R<(Option<f64>, f64, f64)> {
        let field = |f: &str| self.prog.types.struct_field(ty, f);
        let read = |i: Option<usize>, f: &str| {
            bas_read(
                &self.globals,
                act,
                i.unwrap_or(usize::MAX),
                &format!("{name}.{f}"),
            )
        };
        let vel = match field("VEL") {
            Some(i) if self.globals[act].field(i) != Some(&Value::Unset) => {
                Some(read(Some(i), "VEL")?)
            }
            _ => None,
        };
        let acc = read(field("ACC"), "ACC")?;
        let apo = read(field("APO_DIST"), "APO_DIST")?;
        Ok((vel, acc, apo))
    }

    /// `BAS(#PTP_DAT)`/`BAS(#PTP_PARAMS, v)`: PTP velocity (100 % without one),
    /// acceleration and approximation from `PDAT_ACT` (`v` % of the velocity for
    /// `#PTP_PARAMS`).
    fn bas_ptp_dat(&mut self, cmd: Bas, val: f64) -> R<()> {
        let s = self.prog.sys;
        let (vel, acc, apo) = self.motion_dat("PDAT", s.pdat_act, "PDAT_ACT")?;
        let scale = if cmd == Bas::PtpParams {
            val / 100.0
        } else {
            1.0
        };
        bas_set_axis(&mut self.globals, s.vel_axis, vel.unwrap_or(100.0) * scale)?;
        bas_set_axis(&mut self.globals, s.acc_axis, acc)?;
        bas_set_field(&mut self.globals, s.apo, 1, Value::Real(apo));
        Ok(())
    }

    /// `BAS(#CP_DAT)`/`BAS(#CP_PARAMS, v)`: path velocity, acceleration and approximation
    /// from `LDAT_ACT` (velocity `v` for `#CP_PARAMS`).
    fn bas_cp_dat(&mut self, cmd: Bas, val: f64) -> R<()> {
        let s = self.prog.sys;
        let (vel, acc, apo) = self.motion_dat("LDAT", s.ldat_act, "LDAT_ACT")?;
        let v = if cmd == Bas::CpParams { Some(val) } else { vel };
        if let Some(v) = v {
            bas_set_field(&mut self.globals, s.vel, 0, Value::Real(v));
        }
        bas_set_field(&mut self.globals, s.acc, 0, Value::Real(2.3 * acc / 100.0));
        bas_set_field(&mut self.globals, s.apo, 2, Value::Real(apo));
        Ok(())
    }

    fn select_frame(&mut self, tool: bool, n: f64) -> R<()> {
        let s = self.prog.sys;
        let (data, target, act, what) = if tool {
            (s.tool_data, s.tool, s.act_tool, "TOOL_DATA")
        } else {
            (s.base_data, s.base, s.act_base, "BASE_DATA")
        };
        let len = match &self.globals[data] {
            Value::Array(a) => a.len(),
            _ => 0,
        };
        if n < 0.0 || n > len as f64 || n.fract() != 0.0 {
            return rt(format!("BAS: {what}[{n}] out of range 0..{len}"));
        }
        let frame = if n == 0.0 {
            Value::frame(&Kuka::default())
        } else {
            match &self.globals[data] {
                Value::Array(a) => a[n as usize - 1].clone(),
                _ => return rt(format!("{what} is not an array")),
            }
        };
        if frame.kuka().is_none() {
            return rt(format!(
                "{what}[{n}] has an invalid component (never assigned)"
            ));
        }
        self.globals[target] = frame;
        self.globals[act] = Value::Int(n as i32);
        Ok(())
    }

    /// Offsets of the steps (component indices and flat array indices), bounds checked.
    fn offsets(&mut self, host: &mut dyn Host, f: &mut Frame, steps: &[Step]) -> R<Vec<usize>> {
        let mut out = Vec::with_capacity(steps.len());
        for st in steps {
            match st {
                Step::Field(i) => out.push(*i),
                Step::Row(es, dims) => {
                    let mut ix = vec![];
                    for e in es {
                        ix.push(i64::from(int(&self.eval_expr(host, f, e)?)?));
                    }
                    ix.push(1);
                    let Some(start) = crate::check::flat_index(&ix, dims) else {
                        let shown: Vec<String> =
                            ix[..es.len()].iter().map(i64::to_string).collect();
                        return rt(format!("partial index [{},] out of range", shown.join(",")));
                    };
                    out.push(start);
                    out.push(ROW_MARK | dims[dims.len() - 1]);
                }
                Step::Index(es, dims) => {
                    let mut ix = [0i64; 3];
                    for (k, e) in es.iter().enumerate() {
                        ix[k] = i64::from(int(&self.eval_expr(host, f, e)?)?);
                    }
                    let ix = &ix[..es.len()];
                    if dims.contains(&0) {
                        // Parameter array of any length: checked against the value.
                        if ix[0] < 1 {
                            return rt(format!("index {} out of range", ix[0]));
                        }
                        out.push(ix[0] as usize - 1);
                    } else {
                        match crate::check::flat_index(ix, dims) {
                            Some(i) => out.push(i),
                            None => {
                                let shown: Vec<String> = ix.iter().map(i64::to_string).collect();
                                let ds: Vec<String> = dims.iter().map(usize::to_string).collect();
                                return rt(format!(
                                    "index [{}] out of range (array size [{}])",
                                    shown.join(","),
                                    ds.join(",")
                                ));
                            }
                        }
                    }
                }
            }
        }
        Ok(out)
    }

    fn root_mut<'a>(&'a mut self, f: &'a mut Frame, root: Root) -> R<&'a mut Value> {
        match root {
            Root::Local(i) => Ok(&mut f.locals[i]),
            Root::Global(i) => Ok(&mut self.globals[i]),
            // The checker routes dynamic variables through read_dyn and the Dyn arm of write.
            Root::Dyn(_) | Root::Signal(..) => {
                rt("internal error: dynamic system variable used as storage")
            }
        }
    }

    /// Read a place without the invalid-value check.
    fn read_raw(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        root: Root,
        offs: &[usize],
        name: &str,
    ) -> R<Value> {
        if let Root::Dyn(d) = root {
            return self.read_dyn(host, d, offs, name);
        }
        if let Root::Signal(d, a, b) = root {
            let mut n = 0i64;
            for bit in a..=b {
                let on = match d {
                    Dyn::In => host.input(bit),
                    _ => self.outputs[bit - 1],
                };
                n |= i64::from(on) << (bit - a);
            }
            // 32 bits: the highest is the sign, as KRL's INT holds them.
            return Ok(Value::Int(n as u32 as i32));
        }
        let (offs, row) = split_row(offs);
        let mut v: &Value = self.root_mut(f, root)?;
        for &o in offs {
            v = match v {
                Value::Struct(x) | Value::Array(x) => match x.get(o) {
                    Some(v) => v,
                    None => {
                        return rt(format!(
                            "index {} out of range of `{name}` (size {})",
                            o + 1,
                            x.len()
                        ));
                    }
                },
                _ => return rt(format!("`{name}` is not a structure or array")),
            };
        }
        if let Some((start, len)) = row {
            let Value::Array(x) = v else {
                return rt(format!("`{name}` is not an array"));
            };
            return match x.get(start..start + len) {
                Some(r) => Ok(Value::Array(r.to_vec().into_boxed_slice())),
                None => rt(format!("row of `{name}` out of range")),
            };
        }
        Ok(v.clone())
    }

    fn read_dyn(&mut self, host: &mut dyn Host, d: Dyn, offs: &[usize], name: &str) -> R<Value> {
        let whole = match d {
            Dyn::PosAct => {
                let p = self.pos_act(host)?;
                let mut f: Vec<Value> = p[..6].iter().map(|x| Value::Real(*x)).collect();
                f.push(Value::Int(p[6] as i32));
                f.push(Value::Int(p[7] as i32));
                f.extend(p[8..].iter().map(|x| Value::Real(*x)));
                Value::Struct(f.into_boxed_slice())
            }
            Dyn::AxisAct => {
                let a = host
                    .axes()
                    .map_err(|e| Fault::Msg(ErrorKind::Host, e.message))?;
                Value::Struct(a.a.iter().chain(&a.e).map(|x| Value::Real(*x)).collect())
            }
            _ => {
                let Some(&i) = offs.first() else {
                    return rt(format!("`{name}` must be read element by element"));
                };
                let n = i + 1;
                return Ok(match d {
                    Dyn::In => Value::Bool(host.input(n)),
                    Dyn::Out => Value::Bool(self.outputs[i]),
                    Dyn::Timer => Value::Int(self.timer_ms(host, i).round() as i32),
                    Dyn::TimerStop => Value::Bool(self.timers[i].stopped),
                    Dyn::TimerFlag => Value::Bool(self.timer_ms(host, i) >= 0.0),
                    Dyn::Flag => Value::Bool(host.flag(n)),
                    Dyn::PosAct | Dyn::AxisAct => Value::Unset,
                });
            }
        };
        let mut v = &whole;
        for &o in offs {
            v = match v.field(o) {
                Some(x) => x,
                None => return rt(format!("bad component of `{name}`")),
            };
        }
        Ok(v.clone())
    }

    fn timer_ms(&mut self, host: &mut dyn Host, i: usize) -> f64 {
        let t = self.timers[i];
        if t.stopped {
            t.base_ms
        } else {
            t.base_ms + (host.now() - t.since) * 1000.0
        }
    }

    /// Store `v` into the place `slot` (a variable, a system variable or a SIGNAL), as
    /// `how` says.
    fn write(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        slot: Slot<'_>,
        v: Value,
        how: Store,
    ) -> R<()> {
        let Slot { root, offs, name } = slot;
        let merge = how == Store::Merge;
        if let Root::Dyn(d) = root {
            let Some(&i) = offs.first() else {
                return rt(format!("`{name}` must be written element by element"));
            };
            match d {
                Dyn::Out => {
                    let b = truth(&v, "value")?;
                    self.outputs[i] = b;
                    host.output(i + 1, b);
                }
                Dyn::Timer => {
                    let ms = f64::from(int(&v)?);
                    self.timers[i].base_ms = ms;
                    self.timers[i].since = host.now();
                }
                Dyn::Flag => {
                    let b = truth(&v, "value")?;
                    host.set_flag(i + 1, b);
                }
                Dyn::TimerStop => {
                    let stop = truth(&v, "value")?;
                    let now_ms = self.timer_ms(host, i);
                    let t = &mut self.timers[i];
                    if stop != t.stopped {
                        t.base_ms = now_ms;
                        t.since = host.now();
                        t.stopped = stop;
                    }
                }
                Dyn::TimerFlag => {
                    // Accepted and recomputed from $TIMER at the next read.
                    truth(&v, "value")?;
                }
                _ => return rt(format!("`{name}` is write-protected")),
            }
            return Ok(());
        }
        if let Root::Signal(d, a, b) = root {
            if d != Dyn::Out {
                return rt(format!("`{name}` is an input SIGNAL"));
            }
            let n = int(&v)?;
            for bit in a..=b {
                let on = (n >> (bit - a)) & 1 == 1;
                self.outputs[bit - 1] = on;
                host.output(bit, on);
            }
            return Ok(());
        }
        let (offs, row) = split_row(offs);
        let mut slot = self.root_mut(f, root)?;
        for &o in offs {
            slot = match slot {
                Value::Struct(x) | Value::Array(x) => {
                    let len = x.len();
                    match x.get_mut(o) {
                        Some(s) => s,
                        None => {
                            return rt(format!(
                                "index {} out of range of `{name}` (size {len})",
                                o + 1
                            ));
                        }
                    }
                }
                _ => return rt(format!("`{name}` is not a structure or array")),
            };
        }
        if let Some((start, len)) = row {
            let (Value::Array(dst), Value::Array(src)) = (slot, v) else {
                return rt(format!("`{name}`: a row takes an array"));
            };
            match dst.get_mut(start..start + len) {
                Some(d) if d.len() == src.len() => d.clone_from_slice(&src),
                _ => return rt(format!("row of `{name}` out of range")),
            }
            return Ok(());
        }
        if merge {
            crate::check::merge(slot, v);
        } else {
            *slot = v;
        }
        Ok(())
    }

    fn eval_expr(&mut self, host: &mut dyn Host, f: &mut Frame, e: &Expr) -> R<Value> {
        Ok(match e {
            Expr::Const(v) => v.clone(),
            Expr::Load(p) => {
                let offs = self.offsets(host, f, &p.steps)?;
                let v = self.read_raw(host, f, p.root, &offs, &p.name)?;
                if v == Value::Unset {
                    return rt(format!("value of `{}` is invalid (never assigned)", p.name));
                }
                v
            }
            Expr::Field(x, i) => {
                let v = self.eval_expr(host, f, x)?;
                match v {
                    Value::Struct(mut fs) => {
                        let v = std::mem::replace(&mut fs[*i], Value::Unset);
                        if v == Value::Unset {
                            return rt("component is invalid (never assigned)");
                        }
                        v
                    }
                    _ => return rt("not a structure"),
                }
            }
            Expr::Unary(op, x) => {
                let v = self.eval_expr(host, f, x)?;
                match (op, v) {
                    (UnOp::Neg, Value::Int(i)) => Value::Int(
                        i.checked_neg()
                            .ok_or_else(|| Fault::Msg(ErrorKind::Runtime, "INT overflow".into()))?,
                    ),
                    (UnOp::Neg, Value::Real(r)) => Value::Real(-r),
                    (UnOp::Plus, v @ (Value::Int(_) | Value::Real(_))) => v,
                    (UnOp::Not, Value::Bool(b)) => Value::Bool(!b),
                    (UnOp::BNot, v) => Value::Int(!int(&v)?),
                    (_, Value::Unset) => return rt("value is invalid (never assigned)"),
                    _ => return rt("bad operand"),
                }
            }
            Expr::Bin(op, l, r) => {
                // Short-circuit is not KRL: both sides are evaluated.
                let a = self.eval_expr(host, f, l)?;
                let b = self.eval_expr(host, f, r)?;
                binary(*op, a, b)?
            }
            Expr::ToReal(x) => Value::Real(num(&self.eval_expr(host, f, x)?)?),
            Expr::ToInt(x) => {
                let r = num(&self.eval_expr(host, f, x)?)?.round();
                if !(f64::from(i32::MIN)..=f64::from(i32::MAX)).contains(&r) {
                    return rt(format!("{r} does not fit an INT"));
                }
                Value::Int(r as i32)
            }
            Expr::Convert(x, map) => {
                let Value::Struct(src) = self.eval_expr(host, f, x)? else {
                    return rt("not a structure");
                };
                Value::Struct(
                    map.iter()
                        .map(|m| m.map_or(Value::Unset, |i| src[i].clone()))
                        .collect(),
                )
            }
            Expr::Aggregate(t, fields) => {
                let mut v = (**t).clone();
                for (i, fe) in fields {
                    let x = self.eval_expr(host, f, fe)?;
                    if let Value::Struct(fs) = &mut v {
                        crate::check::merge(&mut fs[*i], x);
                    }
                }
                v
            }
            Expr::Chars(s, n) => {
                let mut v = Value::Array(vec![Value::Unset; *n].into_boxed_slice());
                v.set_text(s);
                v
            }
            Expr::Call(r, args) => match self.call(host, f, *r, args)? {
                Some(v) => v,
                None => Value::Unset,
            },
            Expr::Builtin(b, args) => self.builtin(host, f, *b, args)?,
            Expr::External(name, args) => self.external(host, f, name, args)?,
        })
    }

    /// Call the host's external function `name` and write its OUT arguments back.
    fn external(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        name: &str,
        args: &[Arg],
    ) -> R<Value> {
        let (mut vals, outs) = self.eval_args(host, f, args)?;
        let res = match host.call(name, &mut vals) {
            None => {
                return Err(Fault::Msg(
                    ErrorKind::Host,
                    format!("`{name}` is not available on this controller"),
                ));
            }
            Some(Err(e)) => {
                return Err(Fault::Msg(
                    ErrorKind::Host,
                    format!("{name}: {}", e.message),
                ));
            }
            Some(Ok(v)) => v,
        };
        self.write_back(host, f, &mut vals, outs)?;
        Ok(res)
    }

    fn builtin(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        b: Builtin,
        args: &[Arg],
    ) -> R<Value> {
        match b {
            Builtin::VarState => return self.varstate(host, f, args),
            Builtin::Pulse => return self.pulse(host, f, args),
            _ => {}
        }
        let (mut vals, outs) = self.eval_args(host, f, args)?;
        let result = match b {
            Builtin::Abs
            | Builtin::Sqrt
            | Builtin::Sin
            | Builtin::Cos
            | Builtin::Tan
            | Builtin::Asin
            | Builtin::Acos
            | Builtin::Atan2
            | Builtin::InvPos => math_builtin(b, &vals)?,
            Builtin::StrLen
            | Builtin::StrClear
            | Builtin::StrCopy
            | Builtin::StrAdd
            | Builtin::StrComp
            | Builtin::StrDeclLen
            | Builtin::StrToInt
            | Builtin::StrToReal
            | Builtin::StrToBool => string_builtin(b, &mut vals)?,
            Builtin::StrFind
            | Builtin::SetCdParams
            | Builtin::SWrite
            | Builtin::CWrite
            | Builtin::SRead => self.text_builtin(b, &mut vals)?,
            Builtin::SetKrlMsg => self.set_krlmsg(&vals)?,
            Builtin::ClearKrlMsg => {
                let h = int(&vals[0])?;
                let before = self.messages.len();
                self.messages.retain(|m| m.handle != h);
                Value::Bool(self.messages.len() < before)
            }
            Builtin::ExistsKrlMsg => {
                let h = int(&vals[0])?;
                Value::Bool(self.messages.iter().any(|m| m.handle == h))
            }
            Builtin::VarState | Builtin::Pulse => return rt("internal error: built-in dispatch"),
            Builtin::Inverse => self.inverse_builtin(host, &mut vals)?,
            Builtin::Forward => self.forward_builtin(host, &mut vals)?,
        };
        self.write_back(host, f, &mut vals, outs)?;
        Ok(result)
    }

    /// `INVERSE(pos, start, status)`: the axes reaching `pos` in `$BASE`/`$TOOL` from
    /// `start` (status 0), or `start` (status -1) when the host finds none.
    fn inverse_builtin(&mut self, host: &mut dyn Host, vals: &mut [Value]) -> R<Value> {
        let k = to_kuka(&vals[0], "INVERSE target")?;
        let start = axes_of(&vals[1], "INVERSE start axes")?;
        let s = self.prog.sys;
        let base = self.global_frame(s.base, "$BASE")?;
        let tool = self.global_frame(s.tool, "$TOOL")?;
        let flange = base * k.to_transform() * tool.inverse();
        Ok(
            match host.inverse(
                &flange,
                opt_u8(vals[0].field(6)),
                opt_u8(vals[0].field(7)),
                &start,
            ) {
                Ok(a) => {
                    vals[2] = Value::Int(0);
                    Value::Struct(a.a.iter().chain(&a.e).map(|x| Value::Real(*x)).collect())
                }
                Err(_) => {
                    vals[2] = Value::Int(-1);
                    Value::Struct(
                        start
                            .a
                            .iter()
                            .chain(&start.e)
                            .map(|x| Value::Real(*x))
                            .collect(),
                    )
                }
            },
        )
    }

    /// `FORWARD(axes, status)`: the position of `axes` in `$BASE`/`$TOOL` (status 0), or
    /// `$NULLFRAME` (status -1) when the host refuses the axes.
    fn forward_builtin(&mut self, host: &mut dyn Host, vals: &mut [Value]) -> R<Value> {
        let ax = axes_of(&vals[0], "FORWARD axes")?;
        let s = self.prog.sys;
        let base = self.global_frame(s.base, "$BASE")?;
        let tool = self.global_frame(s.tool, "$TOOL")?;
        Ok(match host.forward(&ax) {
            Ok(fl) => {
                vals[1] = Value::Int(0);
                let k = Kuka::from_transform(&(base.inverse() * fl.pose * tool));
                let mut f: Vec<Value> = k.to_array().iter().map(|x| Value::Real(*x)).collect();
                f.push(Value::Int(i32::from(fl.status)));
                f.push(Value::Int(i32::from(fl.turn)));
                f.extend(ax.e.iter().map(|x| Value::Real(*x)));
                Value::Struct(f.into_boxed_slice())
            }
            Err(_) => {
                vals[1] = Value::Int(-1);
                Value::frame(&Kuka::default())
            }
        })
    }

    /// StrFind, SET_CD_PARAMS and the formatted I/O built-ins on their argument values
    /// (OUT ones are written back by the caller).
    fn text_builtin(&mut self, b: Builtin, vals: &mut Vec<Value>) -> R<Value> {
        Ok(match b {
            Builtin::StrFind => {
                let start = int(&vals[0])?;
                let hay = text(&vals[1])?;
                let key = text(&vals[2])?;
                let case_sensitive =
                    matches!(&vals[3], Value::Enum(e) if e.as_ref() == "CASE_SENS");
                let (hay, key) = if case_sensitive {
                    (hay, key)
                } else {
                    (hay.to_ascii_uppercase(), key.to_ascii_uppercase())
                };
                let from = usize::try_from(start.max(1) - 1).unwrap_or(0);
                let pos = hay
                    .get(from..)
                    .and_then(|h| h.find(&key))
                    .filter(|_| !key.is_empty());
                Value::Int(pos.map_or(0, |p| (p + from + 1) as i32))
            }
            Builtin::SetCdParams => {
                let level = int(&vals[0])?;
                if !(0..=2).contains(&level) {
                    return rt(format!("SET_CD_PARAMS({level}): the level is 0, 1 or 2"));
                }
                // Collision detection is not simulated: the level is checked only.
                Value::Bool(true)
            }
            Builtin::SWrite | Builtin::CWrite => {
                let fmt = text(&vals[3])?;
                let out = format_values(&fmt, &vals[4..])?;
                let hits = (vals.len() - 4) as i32;
                if b == Builtin::CWrite {
                    self.written.push((int(&vals[0])?, out.clone()));
                    vals[1] = state(&vals[1], "CMD_OK", hits, out.len());
                } else {
                    let offset = usize::try_from(vals[2].as_i32().unwrap_or(0).max(0)).unwrap_or(0);
                    let old: Vec<char> = vals[0].text().unwrap_or_default().chars().collect();
                    let mut s: String = old.iter().take(offset).collect();
                    while s.chars().count() < offset {
                        s.push(' ');
                    }
                    s.push_str(&out);
                    if s.len() <= cap(&vals[0]) && vals[0].set_text(&s) {
                        vals[1] = state(&vals[1], "CMD_OK", hits, out.len());
                        vals[2] = Value::Int(s.len() as i32);
                    } else {
                        vals[1] = state(&vals[1], "CMD_ABORT", 0, 0);
                    }
                }
                Value::Bool(true)
            }
            Builtin::SRead => {
                let kinds = vals.pop().and_then(|k| k.text()).unwrap_or_default();
                let fmt = text(&vals[3])?;
                let src = text(&vals[0])?;
                let offset = usize::try_from(vals[2].as_i32().unwrap_or(0).max(0)).unwrap_or(0);
                let targets: Vec<Value> = kinds
                    .bytes()
                    .zip(&vals[4..])
                    .map(|(k, v)| match k {
                        b'I' => Value::Int(0),
                        b'R' => Value::Real(0.0),
                        b'B' => Value::Bool(false),
                        b'C' => Value::Char(b' '),
                        _ => v.clone(),
                    })
                    .collect();
                let (read, used) = scan_values(&fmt, src.get(offset..).unwrap_or(""), &targets);
                let hits = read.len();
                for (k, v) in read.into_iter().enumerate() {
                    vals[4 + k] = v;
                }
                let ok = if hits == vals.len() - 4 {
                    "CMD_OK"
                } else {
                    "FMT_ERR"
                };
                vals[1] = state(&vals[1], ok, hits as i32, used);
                vals[2] = Value::Int((offset + used) as i32);
                Value::Bool(true)
            }
            _ => return rt("internal error: built-in dispatch"),
        })
    }

    /// `SET_KRLMSG(type, msg, par[], opt)`: the message with `%1`..`%3` replaced by the
    /// parameters' values (`#EMPTY` ones by nothing); returns its handle.
    fn set_krlmsg(&mut self, vals: &[Value]) -> R<Value> {
        let kind = match &vals[0] {
            Value::Enum(e) => e.to_string(),
            _ => return rt("SET_KRLMSG: the message type is invalid (never assigned)"),
        };
        let part = |i: usize| vals[1].field(i).cloned().unwrap_or(Value::Unset);
        let module = part(0).text().unwrap_or_default();
        let number = part(1).as_i32().unwrap_or(0);
        let mut text = part(2).text().unwrap_or_default();
        if let Value::Array(pars) = &vals[2] {
            for (k, p) in pars.iter().enumerate().take(3) {
                let shown = match p.field(0) {
                    Some(Value::Enum(t)) if t.as_ref() == "EMPTY" => String::new(),
                    _ => [1, 2, 3, 4]
                        .iter()
                        .find_map(|&i| match p.field(i) {
                            Some(Value::Unset) | None => None,
                            Some(v) if i == 1 => v.text().filter(|t| !t.is_empty()),
                            Some(Value::Int(n)) => Some(n.to_string()),
                            Some(Value::Real(r)) => Some(r.to_string()),
                            Some(Value::Bool(b)) => Some(if *b { "TRUE" } else { "FALSE" }.into()),
                            Some(_) => None,
                        })
                        .unwrap_or_default(),
                };
                text = text.replace(&format!("%{}", k + 1), &shown);
            }
        }
        let handle = self.next_message;
        self.next_message = self.next_message.saturating_add(1);
        self.messages.push(KrlMessage {
            handle,
            kind,
            module,
            number,
            text,
        });
        Ok(Value::Int(handle))
    }

    /// `VARSTATE`: `#DECLARED` while the variable is wholly invalid, else `#INITIALIZED`.
    fn varstate(&mut self, host: &mut dyn Host, f: &mut Frame, args: &[Arg]) -> R<Value> {
        let Some(Arg::Out(p)) = args.first() else {
            return rt("internal error: VARSTATE argument");
        };
        let offs = self.offsets(host, f, &p.steps)?;
        let v = self.read_raw(host, f, p.root, &offs, &p.name)?;
        Ok(Value::Enum(Arc::from(if v.is_unset() {
            "DECLARED"
        } else {
            "INITIALIZED"
        })))
    }

    /// `PULSE(output, state, seconds)`: the output takes `state` now and its previous
    /// state once the host clock has run `seconds` further.
    fn pulse(&mut self, host: &mut dyn Host, f: &mut Frame, args: &[Arg]) -> R<Value> {
        let [Arg::Out(p), Arg::In(st), Arg::In(tm)] = args else {
            return rt("internal error: PULSE arguments");
        };
        let offs = self.offsets(host, f, &p.steps)?;
        let Some(&i) = offs.first() else {
            return rt("PULSE needs one output");
        };
        let state = truth(&self.eval_expr(host, f, st)?, "PULSE state")?;
        let secs = num(&self.eval_expr(host, f, tm)?)?;
        if !(0.012..=3.0e6).contains(&secs) {
            return rt(format!("PULSE time {secs} s outside 0.012 s .. 3e6 s"));
        }
        let before = self.outputs[i];
        self.pulses.retain(|(k, _, _)| *k != i);
        self.outputs[i] = state;
        host.output(i + 1, state);
        self.pulses.push((i, before, host.now() + secs));
        Ok(Value::Bool(true))
    }

    /// The argument values of a built-in or external function, OUT ones read from their
    /// place, and where each OUT one goes back ([`Self::write_back`]).
    fn eval_args(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        args: &[Arg],
    ) -> R<(Vec<Value>, Vec<OutArg>)> {
        let mut vals = Vec::with_capacity(args.len());
        let mut outs = vec![];
        for (k, a) in args.iter().enumerate() {
            match a {
                Arg::In(e) => vals.push(self.eval_expr(host, f, e)?),
                Arg::Out(p) => {
                    let offs = self.offsets(host, f, &p.steps)?;
                    vals.push(self.read_raw(host, f, p.root, &offs, &p.name)?);
                    outs.push((p.root, offs, k, p.name.clone()));
                }
                Arg::Omitted => vals.push(Value::Unset),
            }
        }
        Ok((vals, outs))
    }

    /// Write the OUT arguments of [`Self::eval_args`] back to their places.
    fn write_back(
        &mut self,
        host: &mut dyn Host,
        f: &mut Frame,
        vals: &mut [Value],
        outs: Vec<OutArg>,
    ) -> R<()> {
        for (root, offs, k, pname) in outs {
            let v = std::mem::replace(&mut vals[k], Value::Unset);
            self.write(
                host,
                f,
                Slot {
                    root,
                    offs: &offs,
                    name: &pname,
                },
                v,
                Store::Replace,
            )?;
        }
        Ok(())
    }
}

/// An OUT argument of a built-in or external function: its place (root and offsets), its
/// index in the argument values and its name for messages.
type OutArg = (Root, Vec<usize>, usize, Arc<str>);

/// A STATE_T value with RET1, HITS and LENGTH set.
fn state(old: &Value, ret: &str, hits: i32, len: usize) -> Value {
    let mut v = old.clone();
    if let Value::Struct(fs) = &mut v
        && fs.len() >= 3
    {
        fs[0] = Value::Enum(Arc::from(ret));
        fs[1] = Value::Int(hits);
        fs[2] = Value::Int(len as i32);
    }
    v
}

/// One `%` field of an SWRITE/SREAD/CWRITE format: flags, width, precision, letter.
struct Field {
    left: bool,
    zero: bool,
    plus: bool,
    width: usize,
    prec: Option<usize>,
    conv: u8,
}

/// Split a format into literal text and fields (`%[-+0][width][.prec](d|i|x|f|e|s|c)`,
/// `%%` a percent sign).
fn parse_format(fmt: &str) -> Result<Vec<Result<Field, String>>, String> {
    let b = fmt.as_bytes();
    let mut out = vec![];
    let mut lit = String::new();
    let mut i = 0;
    while i < b.len() {
        if b[i] != b'%' {
            lit.push(b[i] as char);
            i += 1;
            continue;
        }
        i += 1;
        if b.get(i) == Some(&b'%') {
            lit.push('%');
            i += 1;
            continue;
        }
        if !lit.is_empty() {
            out.push(Err(std::mem::take(&mut lit)));
        }
        let mut fl = Field {
            left: false,
            zero: false,
            plus: false,
            width: 0,
            prec: None,
            conv: 0,
        };
        while let Some(c @ (b'-' | b'+' | b'0' | b' ' | b'#')) = b.get(i) {
            match c {
                b'-' => fl.left = true,
                b'+' => fl.plus = true,
                b'0' => fl.zero = true,
                _ => {}
            }
            i += 1;
        }
        while let Some(d) = b.get(i).filter(|d| d.is_ascii_digit()) {
            fl.width = fl
                .width
                .saturating_mul(10)
                .saturating_add(usize::from(d - b'0'));
            i += 1;
        }
        if b.get(i) == Some(&b'.') {
            i += 1;
            let mut p = 0usize;
            while let Some(d) = b.get(i).filter(|d| d.is_ascii_digit()) {
                p = p.saturating_mul(10).saturating_add(usize::from(d - b'0'));
                i += 1;
            }
            fl.prec = Some(p);
        }
        if fl.width > MAX_FIELD || fl.prec.is_some_and(|p| p > MAX_FIELD) {
            return Err(format!("a field wider than {MAX_FIELD} characters"));
        }
        match b.get(i) {
            Some(c @ (b'd' | b'i' | b'x' | b'X' | b'f' | b'e' | b'E' | b's' | b'c' | b'r')) => {
                fl.conv = *c;
                i += 1;
            }
            other => {
                return Err(format!(
                    "`%{}` is not a field (d, i, x, f, e, s, c, r)",
                    other.map_or(String::new(), |c| (*c as char).to_string())
                ));
            }
        }
        out.push(Ok(fl));
    }
    if !lit.is_empty() {
        out.push(Err(lit));
    }
    Ok(out)
}

/// Widest field and longest precision of a format (KRL strings are far shorter).
const MAX_FIELD: usize = 255;

/// Number of value fields of a format (checked when loading).
pub(crate) fn format_slots(fmt: &str) -> Result<usize, String> {
    Ok(parse_format(fmt)?.iter().filter(|p| p.is_ok()).count())
}

fn pad(s: String, fl: &Field) -> String {
    if s.len() >= fl.width {
        return s;
    }
    let fill = fl.width - s.len();
    if fl.left {
        format!("{s}{}", " ".repeat(fill))
    } else if fl.zero && fl.conv != b's' && fl.conv != b'c' {
        let (sign, digits) = match s.strip_prefix('-') {
            Some(d) => ("-", d.to_string()),
            None => ("", s.clone()),
        };
        format!("{sign}{}{digits}", "0".repeat(fill))
    } else {
        format!("{}{s}", " ".repeat(fill))
    }
}

/// Format `vals` with `fmt` (SWRITE/CWRITE).
fn format_values(fmt: &str, vals: &[Value]) -> R<String> {
    let parts = parse_format(fmt).map_err(|m| Fault::Msg(ErrorKind::Runtime, m))?;
    let mut out = String::new();
    let mut k = 0;
    for p in parts {
        let fl = match p {
            Err(lit) => {
                out.push_str(&lit);
                continue;
            }
            Ok(fl) => fl,
        };
        let Some(v) = vals.get(k) else {
            return rt("format has more fields than values");
        };
        k += 1;
        let s = match (fl.conv, v) {
            (_, Value::Unset) => {
                return rt(format!(
                    "value {k} of the format is invalid (never assigned)"
                ));
            }
            (b'd' | b'i', v) => {
                let n = num(v)?.round() as i64;
                if fl.plus && n >= 0 {
                    format!("+{n}")
                } else {
                    n.to_string()
                }
            }
            (b'x' | b'X', v) => format!("{:X}", num(v)?.round() as i64 as u32),
            (b'f' | b'e' | b'E' | b'r', v) => {
                let x = num(v)?;
                let p = fl.prec.unwrap_or(6);
                let t = if fl.conv == b'f' || fl.conv == b'r' {
                    format!("{x:.p$}")
                } else {
                    format!("{x:.p$e}")
                };
                if fl.plus && x >= 0.0 {
                    format!("+{t}")
                } else {
                    t
                }
            }
            (b'c', Value::Char(c)) => (*c as char).to_string(),
            (b's' | b'c', Value::Bool(b)) => if *b { "TRUE" } else { "FALSE" }.to_string(),
            (b's' | b'c', v) => match v.text() {
                Some(t) => t,
                None => return rt(format!("value {k} of the format is not text")),
            },
            _ => return rt(format!("value {k} does not fit its format field")),
        };
        out.push_str(&pad(s, &fl));
    }
    Ok(out)
}

/// Read values from `text` with `fmt` (SREAD) into the kinds of `targets`; returns the
/// values read (stops at the first that does not match) and the characters used.
fn scan_values(fmt: &str, text: &str, targets: &[Value]) -> (Vec<Value>, usize) {
    let Ok(parts) = parse_format(fmt) else {
        return (vec![], 0);
    };
    let b = text.as_bytes();
    let mut i = 0;
    let mut out = vec![];
    for p in parts {
        match p {
            Err(lit) => {
                for c in lit.bytes() {
                    if c == b' ' {
                        while b.get(i) == Some(&b' ') {
                            i += 1;
                        }
                    } else if b.get(i) == Some(&c) {
                        i += 1;
                    } else {
                        return (out, i);
                    }
                }
            }
            Ok(fl) => {
                while b.get(i) == Some(&b' ') {
                    i += 1;
                }
                let start = i;
                let limit = if fl.width > 0 {
                    (start + fl.width).min(b.len())
                } else {
                    b.len()
                };
                let ok = |c: u8, first: bool| match fl.conv {
                    b'd' | b'i' => c.is_ascii_digit() || (first && (c == b'-' || c == b'+')),
                    b'x' | b'X' => c.is_ascii_hexdigit(),
                    b'f' | b'e' | b'E' | b'r' => {
                        c.is_ascii_digit()
                            || matches!(c, b'.' | b'e' | b'E')
                            || (matches!(c, b'-' | b'+'))
                    }
                    b'c' => first,
                    _ => c != b' ',
                };
                while i < limit && ok(b[i], i == start) {
                    i += 1;
                }
                // Latin-1 text above 127 is two bytes here: never cut a character.
                while i < b.len() && !text.is_char_boundary(i) {
                    i += 1;
                }
                let Some(s) = text.get(start..i) else {
                    return (out, start);
                };
                let target = targets.get(out.len());
                let v = match (fl.conv, target) {
                    (b'd' | b'i', Some(Value::Real(_))) | (b'f' | b'e' | b'E' | b'r', _) => {
                        s.parse::<f64>().ok().map(|x| match target {
                            Some(Value::Int(_)) => Value::Int(x.round() as i32),
                            _ => Value::Real(x),
                        })
                    }
                    (b'd' | b'i', _) => s.parse::<i32>().ok().map(Value::Int),
                    (b'x' | b'X', _) => i64::from_str_radix(s, 16)
                        .ok()
                        .map(|x| Value::Int(x as i32)),
                    (b'c', Some(Value::Char(_))) => s.bytes().next().map(Value::Char),
                    (_, Some(Value::Bool(_))) => match s.to_ascii_uppercase().as_str() {
                        "TRUE" | "1" => Some(Value::Bool(true)),
                        "FALSE" | "0" => Some(Value::Bool(false)),
                        _ => None,
                    },
                    (_, Some(t)) => {
                        let mut v = t.clone();
                        v.set_text(s).then_some(v)
                    }
                    (_, None) => None,
                };
                match v {
                    Some(v) if !s.is_empty() => out.push(v),
                    _ => return (out, start),
                }
            }
        }
    }
    (out, i)
}

/// Marks a row offset (`NAME[i,]`): the offset before it is the row's first element,
/// the low bits the row's length.
const ROW_MARK: usize = 1 << (usize::BITS - 1);

/// Offsets without a trailing row, and the row (first element, length).
fn split_row(offs: &[usize]) -> (&[usize], Option<(usize, usize)>) {
    match offs {
        [rest @ .., start, len] if len & ROW_MARK != 0 => (rest, Some((*start, len & !ROW_MARK))),
        _ => (offs, None),
    }
}

fn into_error(e: Fault, file: &Arc<str>, line: u32) -> Error {
    match e {
        Fault::Msg(k, m) => Error::new(k, file, line, m),
        Fault::Located(e) => e,
        Fault::Resume(_) => Error::new(
            ErrorKind::Runtime,
            file,
            line,
            "RESUME found no routine of its interrupt's level to continue in",
        ),
    }
}

fn locate(e: Fault, file: &Arc<str>, line: u32) -> Fault {
    match e {
        Fault::Msg(k, m) => Fault::Located(Error::new(k, file, line, m)),
        l => l,
    }
}

fn binary(op: BinOp, a: Value, b: Value) -> R<Value> {
    use Value::{Bool, Int, Real};
    if a == Value::Unset || b == Value::Unset {
        return rt("value is invalid (never assigned)");
    }
    let ovf = || Fault::Msg(ErrorKind::Runtime, "INT overflow".into());
    Ok(match op {
        BinOp::Add | BinOp::Sub | BinOp::Mul | BinOp::Div => match (&a, &b) {
            (Int(x), Int(y)) => Int(match op {
                BinOp::Add => x.checked_add(*y).ok_or_else(ovf)?,
                BinOp::Sub => x.checked_sub(*y).ok_or_else(ovf)?,
                BinOp::Mul => x.checked_mul(*y).ok_or_else(ovf)?,
                _ => {
                    if *y == 0 {
                        return rt("division by zero");
                    }
                    x.checked_div(*y).ok_or_else(ovf)?
                }
            }),
            _ => {
                let (x, y) = (num(&a)?, num(&b)?);
                Real(match op {
                    BinOp::Add => x + y,
                    BinOp::Sub => x - y,
                    BinOp::Mul => x * y,
                    _ => {
                        if y == 0.0 {
                            return rt("division by zero");
                        }
                        x / y
                    }
                })
            }
        },
        BinOp::And => Bool(truth(&a, "operand")? & truth(&b, "operand")?),
        BinOp::Or => Bool(truth(&a, "operand")? | truth(&b, "operand")?),
        BinOp::Exor => Bool(truth(&a, "operand")? ^ truth(&b, "operand")?),
        BinOp::BAnd => Int(int(&a)? & int(&b)?),
        BinOp::BOr => Int(int(&a)? | int(&b)?),
        BinOp::BExor => Int(int(&a)? ^ int(&b)?),
        BinOp::Eq | BinOp::Ne => {
            let eq = match (&a, &b) {
                (Int(_) | Real(_), Int(_) | Real(_)) => num(&a)? == num(&b)?,
                _ => a == b,
            };
            Bool(eq == (op == BinOp::Eq))
        }
        BinOp::Lt | BinOp::Le | BinOp::Gt | BinOp::Ge => {
            let (x, y) = (num(&a)?, num(&b)?);
            Bool(match op {
                BinOp::Lt => x < y,
                BinOp::Le => x <= y,
                BinOp::Gt => x > y,
                _ => x >= y,
            })
        }
        BinOp::Geo => {
            let l = to_kuka(&a, "left operand of `:`")?;
            let r = to_kuka(&b, "right operand of `:`")?;
            let c = Kuka::from_transform(&(l.to_transform() * r.to_transform()));
            let mut v = b;
            if let Value::Struct(fs) = &mut v {
                for (slot, x) in fs.iter_mut().zip(c.to_array()) {
                    *slot = Value::Real(x);
                }
            }
            v
        }
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_write_and_read_back() {
        let vals = [
            Value::Int(-7),
            Value::Real(2.5),
            Value::Str(Arc::from("ab")),
        ];
        let s = format_values("%04d|%-6.2f|%3s%%", &vals)
            .ok()
            .unwrap_or_default();
        assert_eq!(s, "-007|2.50  | ab%");
        let (read, used) = scan_values("%d|%f", "-007|2.50", &[Value::Int(0), Value::Real(0.0)]);
        assert_eq!(read, vec![Value::Int(-7), Value::Real(2.5)]);
        assert_eq!(used, 9);
        assert!(format_slots("%q").is_err());
        assert!(format_slots("%99999999999999999999d").is_err());
        assert_eq!(format_slots("%%x %d %s").ok(), Some(2));
    }

    #[test]
    fn reading_latin1_text_never_cuts_a_character() {
        // 'é' (Latin-1 0xE9) is two bytes in the Rust string.
        for fmt in ["%c%c", "%1s%s", "%2c", "%d"] {
            let targets = [
                Value::Char(b' '),
                Value::Array(vec![Value::Unset; 4].into()),
            ];
            let _ = scan_values(fmt, "\u{e9}\u{e9}x", &targets);
        }
    }
}
