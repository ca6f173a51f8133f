//! RSI on the controller side, sans-IO: the KRL functions `RSI_CREATE`,
//! `RSI_SETPUBLICPAR`, `RSI_GETPUBLICPAR`, `RSI_ON`, `RSI_MOVECORR`, `RSI_OFF` and
//! `RSI_DELETE` as a state machine the host consults: which context is loaded, its
//! public parameters (e.g. `ETHERNET1.Timeout`, `POSCORR1.UpperLimX`), and whether RSI is
//! on and in which mode. The host (the mock) runs the cyclic UDP exchange while
//! [`RsiState::active`] says so and applies the corrections to the motions it executes;
//! `RSI_MOVECORR` asks the host through [`RsiState::take_movecorr`] to hold the arm under
//! correction until RSI stops.
//!
//! The types are those of RSI 3 and 4 on the KR C4/C5: every RSI function returns an
//! `INT`, compared with the global constant `RSIOK` (no `#`: RSI 2's `RSIERR` enum and
//! `ST_*` functions belong to the KR C2 and are not modelled). The failure codes are
//! global INT constants too ([`codes`], declared in the interpreter's system data list):
//! `RSIINVFILE` (a context the host did not declare), `RSIINVCONTID` (no such
//! container), `RSIALREADYON`, `RSINOTON`, `RSIINVOBJ` (a parameter never set, for GET).
//! Their numbers are the model's, not KUKA's: programs compare with the names.
//!
//! `RSI_CREATE`'s context name is matched as the controller does per generation: RSI 3
//! names the file with its extension (`"ReEntry.rsi"`), RSI 4/5 without (`"ReEntry"`, the
//! controller adds `.rsix`); the host declares the files it holds and a name matches
//! `NAME`, `NAME.rsi` (its runtime file `NAME.rsi.xml`) or `NAME.rsix`.
//! `RSI_ON(#ABSOLUTE|#RELATIVE[, #IPO_FAST|#IPO])`: the second argument (RSI 4/5)
//! selects the 4 ms or 12 ms cycle ([`RsiState::cycle_ms`]). Not modelled here: the signal
//! flow of the context (the mock reads the context file itself), RSI_RESET.

use crate::host::HostError;
use crate::value::Value;

/// Absolute or relative correction (`RSI_ON(#ABSOLUTE)`; the default is #RELATIVE).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RsiMode {
    /// `#ABSOLUTE`: corrections relative to the programmed path.
    Absolute,
    /// `#RELATIVE`: corrections add up.
    Relative,
}

/// The result codes (global `INT` constants of the RSI package, model values).
pub mod codes {
    /// Success.
    pub const RSIOK: i32 = 0;
    /// The context file is not on the controller.
    pub const RSIINVFILE: i32 = 1;
    /// No container with this id.
    pub const RSIINVCONTID: i32 = 2;
    /// RSI is already on.
    pub const RSIALREADYON: i32 = 3;
    /// RSI is not on.
    pub const RSINOTON: i32 = 4;
    /// No such object or parameter.
    pub const RSIINVOBJ: i32 = 5;
    /// Every code by name, for the system data list.
    pub const ALL: [(&str, i32); 6] = [
        ("RSIOK", RSIOK),
        ("RSIINVFILE", RSIINVFILE),
        ("RSIINVCONTID", RSIINVCONTID),
        ("RSIALREADYON", RSIALREADYON),
        ("RSINOTON", RSINOTON),
        ("RSIINVOBJ", RSIINVOBJ),
    ];
}

/// A loaded context.
#[derive(Debug, Clone, PartialEq)]
pub struct RsiContext {
    /// Container id handed to KRL.
    pub id: i32,
    /// The context file name as KRL gave it.
    pub file: String,
    /// Public parameters set so far: (object, parameter, value).
    pub params: Vec<(String, String, f64)>,
}

impl RsiContext {
    /// A public parameter (object and name compared ignoring case).
    pub fn param(&self, object: &str, name: &str) -> Option<f64> {
        self.params
            .iter()
            .rev()
            .find(|(o, p, _)| o.eq_ignore_ascii_case(object) && p.eq_ignore_ascii_case(name))
            .map(|(_, _, v)| *v)
    }
}

/// RSI state of the controller.
#[derive(Debug, Clone, Default)]
pub struct RsiState {
    files: Vec<String>,
    contexts: Vec<RsiContext>,
    active: Option<(i32, RsiMode)>,
    next_id: i32,
    movecorr: bool,
    cycle_ms: u32,
}

fn err(code: i32) -> Value {
    Value::Int(code)
}

/// Whether `RSI_CREATE`'s argument names the declared context file `file`: the file
/// itself, `NAME` for `NAME.rsix` (RSI 4/5) or `NAME.rsi` for `NAME.rsi.xml` (RSI 3).
fn names_file(arg: &str, file: &str) -> bool {
    let (a, f) = (arg.to_ascii_lowercase(), file.to_ascii_lowercase());
    a == f || f == format!("{a}.rsix") || (a.ends_with(".rsi") && f == format!("{a}.xml"))
}

impl RsiState {
    /// A controller that holds these context files (e.g. `ReEntry.rsix` or
    /// `ReEntry.rsi.xml`; compared ignoring case, see the module doc for the names
    /// `RSI_CREATE` accepts).
    pub fn new(files: &[&str]) -> Self {
        Self {
            files: files.iter().map(|s| s.to_string()).collect(),
            next_id: 1,
            ..Self::default()
        }
    }

    /// The cycle `RSI_ON` asked for: 4 (`#IPO_FAST`, and RSI 3's only cycle) or 12
    /// (`#IPO`); 0 before the first `RSI_ON`.
    pub fn cycle_ms(&self) -> u32 {
        self.cycle_ms
    }

    /// The context RSI is on with, and the mode.
    pub fn active(&self) -> Option<(&RsiContext, RsiMode)> {
        let (id, mode) = self.active?;
        self.contexts.iter().find(|c| c.id == id).map(|c| (c, mode))
    }

    /// Loaded contexts.
    pub fn contexts(&self) -> &[RsiContext] {
        &self.contexts
    }

    /// `RSI_MOVECORR` was called since the last call.
    pub fn take_movecorr(&mut self) -> bool {
        std::mem::take(&mut self.movecorr)
    }

    /// Stop RSI from the host side (e.g. the Timeout of late replies was reached).
    pub fn stop(&mut self) {
        self.active = None;
    }

    /// Run the RSI function `name` (upper-case) if it is one.
    pub fn call(&mut self, name: &str, args: &mut [Value]) -> Option<Result<Value, HostError>> {
        if !name.starts_with("RSI_") {
            return None;
        }
        Some(self.run(name, args))
    }

    fn container(&self, v: Option<&Value>) -> Option<usize> {
        let id = v?.as_i32()?;
        self.contexts.iter().position(|c| c.id == id)
    }

    fn run(&mut self, name: &str, args: &mut [Value]) -> Result<Value, HostError> {
        let text = |i: usize, args: &[Value]| {
            args.get(i).and_then(Value::text).ok_or_else(|| {
                HostError::new(format!("{name}: argument {} is not a string", i + 1))
            })
        };
        Ok(match name {
            "RSI_CREATE" => {
                let file = text(0, args)?;
                let Some(known) = self.files.iter().find(|f| names_file(&file, f)) else {
                    return Ok(err(codes::RSIINVFILE));
                };
                let file = known.clone();
                let id = self.next_id;
                self.next_id += 1;
                self.contexts.push(RsiContext {
                    id,
                    file,
                    params: vec![],
                });
                if let Some(slot) = args.get_mut(1) {
                    *slot = Value::Int(id);
                }
                err(codes::RSIOK)
            }
            "RSI_SETPUBLICPAR" | "RSI_GETPUBLICPAR" => {
                let Some(c) = self.container(args.first()) else {
                    return Ok(err(codes::RSIINVCONTID));
                };
                let (object, param) = (text(1, args)?, text(2, args)?);
                if name == "RSI_SETPUBLICPAR" {
                    let v = args.get(3).and_then(Value::as_f64).ok_or_else(|| {
                        HostError::new("RSI_SETPUBLICPAR: value is invalid (never assigned)")
                    })?;
                    self.contexts[c].params.push((object, param, v));
                } else {
                    match self.contexts[c].param(&object, &param) {
                        Some(v) => {
                            if let Some(slot) = args.get_mut(3) {
                                *slot = Value::Real(v);
                            }
                        }
                        None => return Ok(err(codes::RSIINVOBJ)),
                    }
                }
                err(codes::RSIOK)
            }
            "RSI_ON" => {
                if self.active.is_some() {
                    return Ok(err(codes::RSIALREADYON));
                }
                let Some(c) = self.contexts.last() else {
                    return Ok(err(codes::RSIINVCONTID));
                };
                let mode = match args.first() {
                    Some(Value::Enum(m)) if m.as_ref() == "ABSOLUTE" => RsiMode::Absolute,
                    _ => RsiMode::Relative,
                };
                self.cycle_ms = match args.get(1) {
                    Some(Value::Enum(m)) if m.as_ref() == "IPO" => 12,
                    _ => 4,
                };
                self.active = Some((c.id, mode));
                err(codes::RSIOK)
            }
            "RSI_MOVECORR" => {
                if self.active.is_none() {
                    return Ok(err(codes::RSINOTON));
                }
                self.movecorr = true;
                err(codes::RSIOK)
            }
            "RSI_OFF" => {
                if self.active.take().is_none() {
                    return Ok(err(codes::RSINOTON));
                }
                err(codes::RSIOK)
            }
            "RSI_DELETE" => {
                let Some(c) = self.container(args.first()) else {
                    return Ok(err(codes::RSIINVCONTID));
                };
                if self.active.is_some_and(|(id, _)| id == self.contexts[c].id) {
                    self.active = None;
                }
                self.contexts.remove(c);
                err(codes::RSIOK)
            }
            _ => return Err(HostError::new(format!("{name} is not modelled"))),
        })
    }
}
