//! The golden cell of reentry-station's KRL tests (adapter/krl/tests/render.rs): 5 holes, 2 per
//! module, shared by the KRL tests that run its generated programs.
#![allow(clippy::field_reassign_with_default)]

use nalgebra::{Unit, Vector3};
use reentry_kinematics::frames::{Kuka, Transform};
use reentry_metrology::points::Hole;
use reentry_station::cell::Cell;

fn hole(name: &str, p: [f64; 3], axis: [f64; 3], line: usize) -> Hole {
    Hole {
        name: name.into(),
        p: Vector3::from(p),
        axis: Unit::new_normalize(Vector3::from(axis)),
        diameter: None,
        depth: None,
        line,
    }
}

/// The golden cell, its 5 holes and B_T_P.
pub fn cell() -> (Cell, Vec<Hole>, Transform) {
    let mut cell = Cell::default();
    cell.name = "golden".into();
    cell.krl.holes_per_module = 2;
    cell.krl.approach_mm = 40.0;
    cell.krl.roll_reference = [0.0, 0.0, 1.0];
    cell.controller.base = 3;
    cell.controller.tool = 2;
    cell.tool = Kuka::new(12.5, -3.0, 410.0, 0.0, -90.0, 0.0);
    let s = 0.173_648_177_7;
    let holes = vec![
        hole("H-001", [100.0, 0.0, 0.0], [-1.0, 0.0, 0.0], 2),
        hole("H-002", [100.0, 150.0, 20.0], [-0.984_807_753, 0.0, s], 3),
        hole(
            "H-003",
            [90.0, 300.0, 50.0],
            [-0.866_025_403_8, 0.5, 0.0],
            4,
        ),
        hole("ref 4", [120.0, -150.0, -30.0], [-1.0, 0.0, 0.0], 5),
        hole("H_005", [100.0, 0.0, 400.0], [-1.0, 0.0, -1.0], 6),
    ];
    let pb = Kuka::new(2150.0, -310.0, 640.0, 178.0, 0.4, -0.25).to_transform();
    (cell, holes, pb)
}
