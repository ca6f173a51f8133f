//! The golden cell of the KRL tests: 5 holes, 2 per module. `render.rs` writes the golden
//! files from it; the tests that run its generated programs load the same cell.
#![allow(clippy::field_reassign_with_default)]

use reentry_kinematics::frames::{Kuka, Transform};
use reentry_metrology::points::{Hole, parse_holes};
use reentry_station::cell::Cell;

/// The golden cell, its 5 holes (read from a holes CSV, as `reentry krl` reads them) and
/// B_T_P.
pub fn cell() -> anyhow::Result<(Cell, Vec<Hole>, Transform)> {
    let mut cell = Cell::default();
    cell.name = "golden".into();
    cell.krl.holes_per_module = 2;
    cell.krl.approach_mm = 40.0;
    cell.krl.roll_reference = [0.0, 0.0, 1.0];
    cell.controller.base = 3;
    cell.controller.tool = 2;
    cell.tool = Kuka::new(12.5, -3.0, 410.0, 0.0, -90.0, 0.0);
    let csv = "name,x,y,z,i,j,k\n\
               H-001,100,0,0,-1,0,0\n\
               H-002,100,150,20,-0.9848077530,0,0.1736481777\n\
               H-003,90,300,50,-0.8660254038,0.5,0\n\
               ref 4,120,-150,-30,-1,0,0\n\
               H_005,100,0,400,-0.7071067812,0,-0.7071067812\n";
    let holes = parse_holes(csv, "golden_holes.csv")?;
    let pb = Kuka::new(2150.0, -310.0, 640.0, 178.0, 0.4, -0.25).to_transform();
    Ok((cell, holes, pb))
}
