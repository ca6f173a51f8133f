//! RSI functions through the RSI state model (krl::rsi): a program shaped like the
//! generated RSI program creates the context, sets its public parameters, switches RSI
//! on around the drilling program and off again; misuse answers the RSI 3/4 INT codes,
//! compared with the global constants (`RSIOK`, no `#`). RSI 2's RSIERR type is refused.
#![allow(clippy::unwrap_used)]

use krl::rsi::{RsiMode, RsiState, codes};
use krl::sim::NominalHost;
use krl::{ErrorKind, Interpreter, Program, Source};

const RSI: &str = r#"DEF RSIRUN ( )
DECL INT CONT_ID
DECL INT RET
DECL REAL T
BAS (#INITMOV,0 )
RET = RSI_CREATE("ReEntry", CONT_ID, TRUE)
IF RET <> RSIOK THEN
  HALT
ENDIF
RET = RSI_SETPUBLICPAR(CONT_ID, "ETHERNET1", "Timeout", 100)
RET = RSI_SETPUBLICPAR(CONT_ID, "POSCORR1", "UpperLimX", 5.0)
RET = RSI_GETPUBLICPAR(CONT_ID, "ethernet1", "TIMEOUT", T)
$OUT[1] = T == 100.0
$OUT[2] = RSI_OFF() == RSINOTON
RET = RSI_ON(#ABSOLUTE, #IPO)
IF RET <> RSIOK THEN
  HALT
ENDIF
$OUT[3] = RSI_ON(#RELATIVE) == RSIALREADYON
WORK ( )
RET = RSI_OFF()
RET = RSI_DELETE(CONT_ID)
$OUT[5] = RSI_DELETE(CONT_ID) == RSIINVCONTID
END

DEF WORK ( )
DECL INT R
PTP XHOME
R = RSI_MOVECORR()
$OUT[4] = R == RSIOK
END
"#;

#[test]
fn rsi_program_runs_through_the_state_model() {
    let prog = Program::load(&[Source::new("rsirun.src", RSI)]).unwrap();
    let mut h = NominalHost::new();
    h.rsi = RsiState::new(&["ReEntry.rsix"]);
    let mut it = Interpreter::new(&prog);
    it.run(&mut h, "RSIRUN").unwrap();
    assert_eq!(h.rsi.cycle_ms(), 12, "#IPO");
    for n in 1..=5 {
        assert!(it.output(n), "$OUT[{n}]");
    }
    assert!(h.rsi.take_movecorr());
    assert!(h.rsi.active().is_none());
    assert!(h.rsi.contexts().is_empty());
}

#[test]
fn rsi_state_while_on_and_unknown_context() {
    let mut s = RsiState::new(&["a.rsix", "b.rsi.xml"]);
    let v = |t: &str| krl::Value::Str(t.into());
    let ok = krl::Value::Int(codes::RSIOK);
    let invfile = krl::Value::Int(codes::RSIINVFILE);
    // RSI 4/5 name the context without extension, RSI 3 as `NAME.rsi`.
    for (name, want) in [
        ("A", &ok),
        ("B.RSI", &ok),
        ("A.rsi", &invfile),
        ("B", &invfile),
    ] {
        let mut args = [v(name), krl::Value::Unset, krl::Value::Bool(true)];
        assert_eq!(
            s.call("RSI_CREATE", &mut args).unwrap().unwrap(),
            *want,
            "{name}"
        );
    }
    let mut args = [v("A.RSIX"), krl::Value::Unset, krl::Value::Bool(true)];
    assert_eq!(s.call("RSI_CREATE", &mut args).unwrap().unwrap(), ok);
    let id = args[1].as_i32().unwrap();
    s.call(
        "RSI_SETPUBLICPAR",
        &mut [
            krl::Value::Int(id),
            v("ETHERNET1"),
            v("Timeout"),
            krl::Value::Int(50),
        ],
    )
    .unwrap()
    .unwrap();
    s.call("RSI_ON", &mut [krl::Value::Enum("ABSOLUTE".into())])
        .unwrap()
        .unwrap();
    let (ctx, mode) = s.active().unwrap();
    assert_eq!(
        (ctx.param("ETHERNET1", "TIMEOUT"), mode),
        (Some(50.0), RsiMode::Absolute)
    );
    s.stop();
    assert!(s.active().is_none());
    let mut args = [v("missing.rsix"), krl::Value::Unset];
    assert_eq!(s.call("RSI_CREATE", &mut args).unwrap().unwrap(), invfile);
    assert!(s.call("EKI_INIT", &mut []).is_none());
    assert_eq!(s.cycle_ms(), 4, "#IPO_FAST is the default");
}

#[test]
fn rsi2_types_are_refused() {
    let rsi2 = "DEF R2 ( )\nDECL RSIERR RET\nRET = RSI_OFF()\nEND\n";
    let e = Program::load(&[Source::new("r2.src", rsi2)]).unwrap_err();
    assert_eq!((e.kind, e.location.line), (ErrorKind::Check, 2), "{e}");
    let hash =
        "DEF R3 ( )\nDECL INT RET\nRET = RSI_OFF()\nIF RET <> #RSIOK THEN\nHALT\nENDIF\nEND\n";
    assert!(Program::load(&[Source::new("r3.src", hash)]).is_err());
}

#[test]
fn result_codes_in_the_system_data_match_the_model() {
    let mut src = String::from("DEF C ( )\n");
    for (n, v) in codes::ALL {
        src.push_str(&format!("$OUT[{}] = {n} == {v}\n", v + 1));
    }
    src.push_str("END\n");
    let prog = Program::load(&[Source::new("c.src", src.as_str())]).unwrap();
    let mut h = NominalHost::new();
    let mut it = Interpreter::new(&prog);
    it.run(&mut h, "C").unwrap();
    for (_, v) in codes::ALL {
        assert!(it.output(v as usize + 1));
    }
}

#[test]
fn without_rsi_files_the_program_halts_before_moving() {
    let prog = Program::load(&[Source::new("rsirun.src", RSI)]).unwrap();
    let mut h = NominalHost::new();
    let e = Interpreter::new(&prog).run(&mut h, "RSIRUN").unwrap_err();
    assert_eq!((e.kind, e.location.line), (ErrorKind::Host, 8), "{e}");
    assert!(h.motions.is_empty());
}
