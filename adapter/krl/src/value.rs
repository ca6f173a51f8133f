//! Run-time values of KRL variables.
//!
//! A value mirrors its type's shape: structures hold one value per component, arrays
//! one per element (flattened, row-major). A variable that was never assigned holds
//! [`Value::Unset`] (the controller's "invalid value"); reading it in an operation is a
//! run-time error. This module converts values to and from frames and text; it does no
//! type checking.

use crate::types::{Type, TypeTable};
use reentry_kinematics::frames::Kuka;
use std::sync::Arc;

/// A KRL value.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// Never assigned ("invalid" on the controller).
    Unset,
    /// `INT`.
    Int(i32),
    /// `REAL`.
    Real(f64),
    /// `BOOL`.
    Bool(bool),
    /// `CHAR`.
    Char(u8),
    /// An enumeration value (upper-case name without `#`).
    Enum(Arc<str>),
    /// A string literal passed to a routine (`CHAR[]` parameter of a host function).
    Str(Arc<str>),
    /// Components of a structure, in declaration order.
    Struct(Box<[Value]>),
    /// Elements of an array, flattened row-major.
    Array(Box<[Value]>),
}

impl Value {
    /// The value a fresh variable of `ty` holds: every scalar unset, structures and arrays
    /// with their shape.
    pub fn fresh(ty: &Type, types: &TypeTable) -> Value {
        match ty {
            Type::Struct(i) => Value::Struct(
                types.structs[*i]
                    .fields
                    .iter()
                    .map(|(_, t)| Value::fresh(t, types))
                    .collect(),
            ),
            Type::Array(e, d) => {
                let n = Type::array_len(d);
                let one = Value::fresh(e, types);
                Value::Array(vec![one; n].into_boxed_slice())
            }
            _ => Value::Unset,
        }
    }

    /// Wholly invalid: unset, or a structure/array with every part unset.
    pub fn is_unset(&self) -> bool {
        match self {
            Value::Unset => true,
            Value::Struct(x) | Value::Array(x) => x.iter().all(Value::is_unset),
            _ => false,
        }
    }

    /// The text of a CHAR array (up to the first unset or NUL element) or of a string.
    pub fn text(&self) -> Option<String> {
        match self {
            Value::Str(s) => Some(s.to_string()),
            Value::Array(a) => {
                let mut s = String::new();
                for v in a.iter() {
                    match v {
                        Value::Char(0) | Value::Unset => break,
                        Value::Char(c) => s.push(*c as char),
                        _ => return None,
                    }
                }
                Some(s)
            }
            _ => None,
        }
    }

    /// Store `text` into this CHAR array: its characters, the rest of the array unset.
    /// Returns false when the array is too short or not a CHAR array.
    pub fn set_text(&mut self, text: &str) -> bool {
        match self {
            Value::Array(a) if a.len() >= text.len() => {
                for (i, slot) in a.iter_mut().enumerate() {
                    *slot = match text.as_bytes().get(i) {
                        Some(c) => Value::Char(*c),
                        None => Value::Unset,
                    };
                }
                true
            }
            _ => false,
        }
    }

    /// A number as f64 (INT or REAL).
    pub fn as_f64(&self) -> Option<f64> {
        match self {
            Value::Int(i) => Some(f64::from(*i)),
            Value::Real(r) => Some(*r),
            _ => None,
        }
    }

    /// An INT.
    pub fn as_i32(&self) -> Option<i32> {
        match self {
            Value::Int(i) => Some(*i),
            _ => None,
        }
    }

    /// A BOOL.
    pub fn as_bool(&self) -> Option<bool> {
        match self {
            Value::Bool(b) => Some(*b),
            _ => None,
        }
    }

    /// Component `i` of a structure.
    pub fn field(&self, i: usize) -> Option<&Value> {
        match self {
            Value::Struct(f) => f.get(i),
            _ => None,
        }
    }

    /// X Y Z A B C of a FRAME/POS/E6POS value (the first six components); `None` if one
    /// is unset or this is not a structure.
    pub fn kuka(&self) -> Option<Kuka> {
        let f = match self {
            Value::Struct(f) if f.len() >= 6 => f,
            _ => return None,
        };
        let mut v = [0.0; 6];
        for (k, slot) in v.iter_mut().enumerate() {
            *slot = f[k].as_f64()?;
        }
        Some(Kuka::new(v[0], v[1], v[2], v[3], v[4], v[5]))
    }

    /// A FRAME value of a pose.
    pub fn frame(k: &Kuka) -> Value {
        Value::Struct(k.to_array().map(Value::Real).to_vec().into_boxed_slice())
    }
}
