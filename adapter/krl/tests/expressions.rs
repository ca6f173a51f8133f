//! Expression semantics against Rust's: 32-bit INT arithmetic (truncating division,
//! overflow is an error, never a wrap), INT/REAL mixing, REAL→INT rounding, comparison
//! and boolean operators with KRL's priorities; and the program types can cross threads.
#![allow(clippy::unwrap_used)]

use krl::sim::NominalHost;
use krl::{ErrorKind, Interpreter, Program, Source, Value};
use proptest::prelude::*;

fn program() -> Program {
    Program::load(&[Source::new(
        "vars.dat",
        "DEFDAT VARS PUBLIC\nDECL GLOBAL INT A, B\nDECL GLOBAL REAL X\nDECL GLOBAL INT R\nENDDAT\n",
    )])
    .unwrap()
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]

    #[test]
    fn int_arithmetic_matches_i32(a in -50_000i32..50_000, b in -50_000i32..50_000, x in -1.0e4f64..1.0e4) {
        let prog = program();
        let mut h = NominalHost::new();
        let mut it = Interpreter::new(&prog);
        it.assign(&mut h, "A", &a.to_string()).unwrap();
        it.assign(&mut h, "B", &b.to_string()).unwrap();
        it.assign(&mut h, "X", &format!("{x:?}")).unwrap();
        let e = "(A + B) * 3 - A * 2";
        prop_assert_eq!(it.eval(&mut h, e).unwrap(), Value::Int((a + b) * 3 - a * 2));
        if b != 0 {
            prop_assert_eq!(it.eval(&mut h, "A / B").unwrap(), Value::Int(a / b));
        } else {
            let err = it.eval(&mut h, "A / B").unwrap_err();
            prop_assert!(err.message.contains("division by zero"));
        }
        // A * B * B overflows 32 bits for large values: an error, not a wrapped number.
        match a.checked_mul(b).and_then(|p| p.checked_mul(b)) {
            Some(p) => prop_assert_eq!(it.eval(&mut h, "A * B * B").unwrap(), Value::Int(p)),
            None => {
                let err = it.eval(&mut h, "A * B * B").unwrap_err();
                prop_assert_eq!(err.kind, ErrorKind::Runtime);
                prop_assert!(err.message.contains("overflow"));
            }
        }
        prop_assert_eq!(it.eval(&mut h, "A + X").unwrap(), Value::Real(f64::from(a) + x));
        it.assign(&mut h, "R", "X").unwrap();
        prop_assert_eq!(it.eval(&mut h, "R").unwrap(), Value::Int(x.round() as i32));
        let cmp = it.eval(&mut h, "(A < B) EXOR (A >= B) AND NOT (X > 0)").unwrap();
        prop_assert_eq!(cmp, Value::Bool((a < b) ^ ((a >= b) && x <= 0.0)));
        prop_assert_eq!(it.eval(&mut h, "A B_AND B").unwrap(), Value::Int(a & b));
    }
}

#[test]
fn program_crosses_threads() {
    fn send_sync<T: Send + Sync>() {}
    send_sync::<Program>();
    fn send<T: Send>() {}
    send::<Interpreter<'static>>();
    send::<NominalHost>();
}
