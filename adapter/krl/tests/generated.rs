//! The drilling programs `reentry krl` renders (krl::render::render_drilling, the
//! templates in templates/krl) parse, pass the checks and run on the nominal model, in
//! both modes: every hole is visited with the TCP on the hole (ΔT·B_T_P·P_p in the robot
//! base) and the tool's X axis into the material, and the drill handshake runs.
#![allow(clippy::unwrap_used)]

#[path = "support/golden.rs"]
mod golden;

use krl::render::{Mode, render_drilling};
use krl::sim::NominalHost;
use krl::{Interpreter, Program, Source};
use nalgebra::Vector3;

fn run_mode(mode: Mode) {
    let (cell, holes, pb) = golden::cell().unwrap();
    let files = render_drilling(&cell, &holes, &pb, mode).unwrap();
    let sources: Vec<Source> = files
        .iter()
        .map(|f| Source::new(f.name.clone(), f.contents.clone()))
        .collect();
    let prog = Program::load(&sources).unwrap_or_else(|e| panic!("{mode}: {e}"));
    let mut h = NominalHost::new();
    let (out, done) = (cell.krl.drill_out as usize, cell.krl.done_in as usize);
    h.wire(out, done, 2.0);
    let mut it = Interpreter::new(&prog);
    // The controller's tool data, as the program's header comment expects.
    it.set_frame(
        &mut h,
        &format!("TOOL_DATA[{}]", cell.controller.tool),
        &cell.tool,
    )
    .unwrap();
    if mode == Mode::Base {
        // After a re-entry the operator runs drill_base first: it sets BASE_DATA[n].
        it.run(&mut h, "drill_base").unwrap();
        let b = it
            .eval(&mut h, &format!("BASE_DATA[{}]", cell.controller.base))
            .unwrap()
            .kuka()
            .unwrap();
        let d = (b.to_transform().to_homogeneous() - pb.to_homogeneous())
            .abs()
            .max();
        assert!(
            d < 1e-3,
            "BASE_DATA differs from B_T_P by {d} (3 decimals in the file)"
        );
    }
    it.run(&mut h, &cell.krl.program)
        .unwrap_or_else(|e| panic!("{mode}: {e}"));
    assert_eq!(h.motions.len(), 2 + 3 * holes.len(), "{mode}");
    let tool = cell.tool.to_transform();
    for (k, ho) in holes.iter().enumerate() {
        let want = pb * nalgebra::Point3::from(ho.p);
        let at = &h.motions[1 + 3 * k + 1];
        let tcp = at.flange * tool;
        // The files carry 3 decimals (mm and degrees): the error budget of the rounding
        // is 0.0005 mm per coordinate plus 0.0005° of the base frame over ~2.2 m (0.02 mm).
        let err = (tcp.translation.vector - want.coords).norm();
        assert!(
            err < 0.03,
            "{mode} hole {}: TCP {err} mm from the hole",
            ho.name
        );
        let x = tcp.rotation * Vector3::x();
        let into = -(pb.rotation * ho.axis.into_inner());
        assert!(
            x.angle(&into).to_degrees() < 1e-3,
            "{mode} hole {}: tool X {:?} vs {:?}",
            ho.name,
            x,
            into
        );
        let approach = &h.motions[1 + 3 * k];
        let a = approach.flange * tool;
        let d = (a.translation.vector - tcp.translation.vector).norm();
        assert!(
            (d - cell.krl.approach_mm).abs() < 0.01,
            "{mode} approach distance {d}"
        );
    }
    let starts = h
        .output_log
        .iter()
        .filter(|(_, n, v)| *n == out && *v)
        .count();
    assert_eq!(starts, holes.len(), "{mode}");
    assert!(!it.output(out));
}

#[test]
fn generated_base_mode_runs() {
    run_mode(Mode::Base);
}

#[test]
fn generated_points_mode_runs() {
    run_mode(Mode::Points);
}
