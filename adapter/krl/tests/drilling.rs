//! A generated-style drilling program (main + modules of 500 holes) runs on the nominal
//! model: every hole is visited at its programmed pose in BASE_DATA[1] with TOOL_DATA[1],
//! the drill cycle handshakes $OUT/$IN, and a drill that never answers stops the program
//! at the cycle's HALT.
#![allow(clippy::unwrap_used)]

#[path = "support/drillgen.rs"]
mod drillgen;

use krl::sim::NominalHost;
use krl::{ErrorKind, Interpreter, Program};
use reentry_kinematics::frames::Kuka;

const BASE: Kuka = Kuka::new(1200.0, -300.0, 900.0, 5.0, 0.0, 0.0);
const TOOL: Kuka = Kuka::new(250.0, 0.0, 40.0, 0.0, 0.0, 0.0);

#[test]
fn every_hole_is_drilled_where_programmed() {
    let holes = 1_200;
    let prog = Program::load(&drillgen::program(holes, 500)).unwrap();
    let mut h = NominalHost::new();
    h.wire(drillgen::DRILL_OUT, drillgen::DRILL_DONE, 1.5);
    let mut it = Interpreter::new(&prog);
    it.set_frame(&mut h, "BASE_DATA[1]", &BASE).unwrap();
    it.set_frame(&mut h, "TOOL_DATA[1]", &TOOL).unwrap();
    it.run(&mut h, "drill").unwrap();
    // PTP home, 3 LIN per hole, PTP home.
    assert_eq!(h.motions.len(), 3 * holes + 2);
    let base = BASE.to_transform();
    let mut worst: f64 = 0.0;
    for k in 0..holes {
        let m = &h.motions[1 + 3 * k + 1];
        assert_eq!(
            m.location.file.as_ref(),
            format!("drill_{:03}.src", k / 500 + 1)
        );
        let (x, y, z) = drillgen::hole(k);
        let want = base * Kuka::new(x, y, z, 0.0, 90.0, 0.0).to_transform();
        worst = worst.max((m.tcp_in_robot().translation.vector - want.translation.vector).norm());
    }
    assert!(worst < 1e-8, "worst hole error {worst} mm");
    // Each cycle: $OUT on, off; the drill answers after 1.5 s and drops 1.5 s after.
    let ons = h
        .output_log
        .iter()
        .filter(|(_, n, v)| *n == drillgen::DRILL_OUT && *v)
        .count();
    assert_eq!(ons, holes);
    assert!(
        (h.time - 3.0 * holes as f64 + 1.5).abs() < 1e-6,
        "{}",
        h.time
    );
}

#[test]
fn a_silent_drill_halts_at_the_hole() {
    let prog = Program::load(&drillgen::program(3, 500)).unwrap();
    let mut h = NominalHost::new();
    let mut it = Interpreter::new(&prog);
    it.set_frame(&mut h, "BASE_DATA[1]", &BASE).unwrap();
    it.set_frame(&mut h, "TOOL_DATA[1]", &TOOL).unwrap();
    let e = it.run(&mut h, "DRILL").unwrap_err();
    assert_eq!(e.kind, ErrorKind::Host);
    assert_eq!(e.to_string(), "drill_001.src:43: HALT: program halted");
    // Stopped after the 20 s timeout, the tool at the first hole.
    assert!((h.time - 20.0).abs() < 0.02, "{}", h.time);
    assert_eq!(h.motions.len(), 3);
}
