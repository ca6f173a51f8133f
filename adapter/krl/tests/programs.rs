//! Whole programs: the reference excerpts in docs/reference/krl parse (and the
//! RoboDK one runs once its over-long name is fixed), Cartesian motions land where
//! `$BASE`/`$TOOL` say, host functions with OUT parameters, the host-side API.
#![allow(clippy::unwrap_used)]

use krl::sim::NominalHost;
use krl::{ErrorKind, Interpreter, Program, Source, Value};
use reentry_kinematics::frames::{Kuka, Transform};
use std::path::PathBuf;

fn reference(name: &str) -> String {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../docs/reference/krl")
        .join(name);
    let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
    // Line 1 is a provenance comment added to the excerpt (see its README).
    text.split_once('\n')
        .map(|(_, rest)| rest.to_string())
        .unwrap_or_default()
}

const REFS: [&str; 3] = [
    "robodk_KUKA_KRC4_DAT_MAIN_1.excerpt.src",
    "robodk_KUKA_KRC4_DAT_MAIN_1.excerpt.dat",
    "kuka_kss86_ros_krlptp.excerpt.dat",
];

#[test]
fn reference_excerpts_parse() {
    for name in REFS {
        let text = reference(name);
        let f = krl::parser::parse(&name.into(), &text).unwrap_or_else(|e| panic!("{e}"));
        assert!(!f.routines.is_empty() || f.data.is_some(), "{name}");
    }
}

#[test]
fn reference_data_lists_load_and_robodk_long_name_is_refused() {
    let (src, dat, ros) = (reference(REFS[0]), reference(REFS[1]), reference(REFS[2]));
    let p = Program::load(&[Source::new("ROS_KRLPTP.dat", ros)]).unwrap();
    let mut h = NominalHost::new();
    let mut it = Interpreter::new(&p);
    // Not GLOBAL, so not visible outside its module: the checker says so.
    let e = it.eval(&mut h, "MOVESQUEUED").unwrap_err();
    assert_eq!(e.kind, ErrorKind::Check);
    // The known defect of the RoboDK excerpt: a 42-character routine name (declared on
    // its line 102, 101 once the provenance line is stripped).
    let e = Program::load(&[
        Source::new("MAIN_1.src", src.clone()),
        Source::new("MAIN_1.dat", dat.clone()),
    ])
    .unwrap_err();
    assert_eq!(e.kind, ErrorKind::Check, "{e}");
    assert_eq!(e.location.line, 101, "{e}");
    assert!(e.message.contains("at most 24"), "{e}");
}

#[test]
fn robodk_program_runs_with_short_name() {
    let (src, dat) = (reference(REFS[0]), reference(REFS[1]));
    let src = src.replace("PROG1_withaverylongnameandspecialcharacters", "PROG1_SHORT");
    let prog = Program::load(&[
        Source::new("MAIN_1.src", src),
        Source::new("MAIN_1.dat", dat),
        Source::new(
            "PICK_PART_111.src",
            "DEF PICK_PART_111()\n$FLAG[7] = TRUE\nEND\n",
        ),
    ])
    .unwrap();
    let mut h = NominalHost::new();
    // RoboDK wrote it for another arm (XP4 has A2 = 46.7°): lift the KR 500's limits.
    for l in &mut h.model.limits {
        l.min_deg = -360.0;
        l.max_deg = 360.0;
    }
    h.set_input(1, true);
    let mut it = Interpreter::new(&prog);
    it.run(&mut h, "main_1").unwrap();
    assert!(it.output(5));
    assert_eq!(it.eval(&mut h, "$FLAG[7]").unwrap(), Value::Bool(true));
    // PTP $AXIS_ACT, XP1, XP2 (axes), LIN XP3, PTP XP4, LIN XP5.
    assert_eq!(h.motions.len(), 6);
    assert_eq!(h.motions[1].joints, [0.0; 6]);
    // The last motion is Cartesian: TCP = $BASE · XP5 with the $TOOL of the program.
    let base = Kuka::new(719.013, -664.003, 0.0, 0.0, 0.0, 0.0).to_transform();
    let xp5 = Kuka::new(187.786, 125.499, 139.112, -179.997, 0.180, 179.996).to_transform();
    let m = h.motions.last().unwrap();
    assert_close(&m.tcp_in_robot(), &(base * xp5), 1e-8);
    assert_eq!(h.time, 1.25);
}

fn assert_close(a: &Transform, b: &Transform, tol: f64) {
    let d = (a.to_homogeneous() - b.to_homogeneous()).abs().max();
    assert!(d < tol, "differ by {d}: {a:?} vs {b:?}");
}

#[test]
fn cartesian_targets_are_tcp_poses_in_base_with_tool() {
    let src = "DEF CART()\r\n  BAS(#TOOL, 3)\r\n  BAS(#BASE, 4)\r\n  PTP XHOME\r\n  LIN P1 C_DIS\r\n  LIN P1:P2\r\n  PTP P3\r\nEND\r\n";
    let dat = "DEFDAT CART PUBLIC\r\nDECL E6POS P1={X 300.0,Y -200.0,Z 600.0,A 10.0,B 80.0,C -5.0}\r\nDECL FRAME P2={X 0.0,Y 0.0,Z 50.0,A 0.0,B 0.0,C 0.0}\r\nDECL GLOBAL E6POS P3={X 250.0,Y 0.0,Z 500.0,A 0.0,B 90.0,C 0.0}\r\nENDDAT\r\n";
    let prog =
        Program::load(&[Source::new("cart.src", src), Source::new("cart.dat", dat)]).unwrap();
    let mut h = NominalHost::new();
    let mut it = Interpreter::new(&prog);
    let tool = Kuka::new(150.0, 10.0, 320.0, 0.0, -30.0, 0.0);
    let base = Kuka::new(1200.0, 300.0, 800.0, 15.0, 0.0, 0.0);
    it.set_frame(&mut h, "TOOL_DATA[3]", &tool).unwrap();
    it.set_frame(&mut h, "BASE_DATA[4]", &base).unwrap();
    let (bt, tt) = (base.to_transform(), tool.to_transform());
    let p1 = Kuka::new(300.0, -200.0, 600.0, 10.0, 80.0, -5.0).to_transform();
    let p3 = Kuka::new(250.0, 0.0, 500.0, 0.0, 90.0, 0.0).to_transform();
    // Give P3 the S/T of a configuration other than the first one IK lists.
    let sols = h.model.ik(&(bt * p3 * tt.inverse()));
    assert!(sols.len() >= 2, "{sols:?}");
    let (s, t) = (sols[1].status, sols[1].turn);
    it.assign(&mut h, "P3", &format!("{{S {s}, T {t}}}"))
        .unwrap();
    it.run(&mut h, "CART").unwrap();
    assert_eq!(h.motions.len(), 4);
    assert_close(&h.motions[1].tcp_in_robot(), &(bt * p1), 1e-8);
    assert_close(&h.motions[1].flange, &(bt * p1 * tt.inverse()), 1e-8);
    // LIN P1:P2 is P2 given in P1's frame: 50 mm along P1's Z axis.
    let p2 = p1 * Kuka::new(0.0, 0.0, 50.0, 0.0, 0.0, 0.0).to_transform();
    assert_close(&h.motions[2].tcp_in_robot(), &(bt * p2), 1e-8);
    // PTP with S and T goes to exactly that configuration.
    assert_close(&h.motions[3].tcp_in_robot(), &(bt * p3), 1e-8);
    assert_eq!(h.model.status_turn(&h.motions[3].joints), (s, t));
    assert_eq!(h.motions[3].joints, sols[1].joints);
    // $POS_ACT reads back the target in the current base and tool.
    let x = it.eval(&mut h, "$POS_ACT").unwrap().kuka().unwrap();
    assert_close(&x.to_transform(), &p3, 1e-8);
}

#[test]
fn host_functions_get_out_parameters() {
    let src = "DEF EKI()\n  DECL EKI_STATUS RET\n  DECL REAL X\n  DECL CHAR OP[16]\n  RET = EKI_Init(\"AdapterCfg\")\n  RET = EKI_GetReal(\"AdapterCfg\", \"Cmd/Pos/@X\", X)\n  RET = EKI_GetString(\"AdapterCfg\", \"Cmd/@Op\", OP[])\n  IF StrComp(OP[], \"LIN\", #NOT_CASE_SENS) AND (RET.Buff == 3) THEN\n    $OUT[1] = X == 12.5\n  ENDIF\nEND\n";
    let prog = Program::load(&[Source::new("eki.src", src)]).unwrap();
    let status = |buff: i32| {
        Value::Struct(
            vec![
                Value::Int(buff),
                Value::Int(1),
                Value::Int(0),
                Value::Bool(true),
                Value::Int(0),
            ]
            .into_boxed_slice(),
        )
    };
    let mut h = NominalHost::new();
    h.provide(
        "EKI_Init",
        Box::new(move |args| {
            assert_eq!(args[0].text().as_deref(), Some("AdapterCfg"));
            Ok(status(0))
        }),
    );
    h.provide(
        "EKI_GetReal",
        Box::new(move |args| {
            assert_eq!(args[1].text().as_deref(), Some("Cmd/Pos/@X"));
            args[2] = Value::Real(12.5);
            Ok(status(4))
        }),
    );
    h.provide(
        "EKI_GetString",
        Box::new(move |args| {
            assert!(args[2].set_text("lin"));
            Ok(status(3))
        }),
    );
    let mut it = Interpreter::new(&prog);
    it.run(&mut h, "EKI").unwrap();
    assert!(it.output(1));
    // A host without EKI refuses at the call, naming file and line.
    let mut bare = NominalHost::new();
    let e = Interpreter::new(&prog).run(&mut bare, "EKI").unwrap_err();
    assert_eq!((e.kind, e.location.line), (ErrorKind::Host, 5), "{e}");
    assert_eq!(
        e.to_string(),
        "eki.src:5: `EKI_INIT` is not available on this controller"
    );
}

#[test]
fn eki_signatures_are_checked() {
    let src = "DEF EKI2()\n  DECL EKI_STATUS RET\n  DECL INT X\n  RET = EKI_GetReal(\"Cfg\", \"Cmd/@X\", X)\nEND\n";
    let e = Program::load(&[Source::new("eki2.src", src)]).unwrap_err();
    assert_eq!((e.kind, e.location.line), (ErrorKind::Check, 4));
    assert!(e.message.contains("OUT REAL"), "{e}");
}

#[test]
fn host_api_assign_eval_and_errors() {
    let prog = Program::load(&[Source::new(
        "api.dat",
        "DEFDAT API PUBLIC\nDECL GLOBAL INT N = 3\nDECL GLOBAL FRAME F\nENDDAT\n",
    )])
    .unwrap();
    let mut h = NominalHost::new();
    let mut it = Interpreter::new(&prog);
    assert_eq!(it.eval(&mut h, "N * 2").unwrap(), Value::Int(6));
    it.assign(&mut h, "F", "{X 1.5}").unwrap();
    assert_eq!(it.eval(&mut h, "F.X").unwrap(), Value::Real(1.5));
    // F.Y was never assigned: reading it is the controller's "invalid value".
    let e = it.eval(&mut h, "F.Y").unwrap_err();
    assert_eq!(e.kind, ErrorKind::Runtime);
    assert!(e.message.contains("invalid"), "{e}");
    assert_eq!(
        it.assign(&mut h, "N", "TRUE").unwrap_err().kind,
        ErrorKind::Check
    );
    assert_eq!(
        it.assign(&mut h, "$NULLFRAME", "{X 1.0}").unwrap_err().kind,
        ErrorKind::Check
    );
    let e = it.eval(&mut h, "BASE_DATA[33]").unwrap_err();
    assert!(e.message.contains("out of range"), "{e}");
    // $AXIS_ACT comes from the host.
    assert_eq!(it.eval(&mut h, "$AXIS_ACT.A2").unwrap(), Value::Real(-90.0));
}

#[test]
fn case_crlf_and_folds() {
    let src = "&ACCESS RVP\r\n&REL 3\r\ndef Folds( )\r\n;FOLD INI;%{PE}\r\n  decl int Counter\r\n;ENDFOLD (INI)\r\n  counter = 1 ; comment\r\n  IF COUNTER == 1 then\r\n    $out[2] = true\r\n  endif\r\nEnd\r\n";
    let prog = Program::load(&[Source::new("FOLDS.SRC", src)]).unwrap();
    let mut h = NominalHost::new();
    let mut it = Interpreter::new(&prog);
    it.run(&mut h, "folds").unwrap();
    assert!(it.output(2));
    assert_eq!(h.output_log, vec![(0.0, 2, true)]);
}
