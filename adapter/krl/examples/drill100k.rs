//! The 100 000-hole check: a program shaped like `reentry krl` output (main + 200
//! modules of 500 holes, each hole three LINs and the $OUT/WAIT FOR $IN drilling cycle)
//! is loaded, checked and run with instant motion on the nominal model.
//!
//! With `--generated` the program is the one `reentry krl` renders
//! (krl::render::render_drilling, points mode) for holes on a grid of the golden
//! test cell's panel.
//!
//! `cargo run --release -p reentry-krl --example drill100k [HOLES] [--generated]`

#[path = "../tests/support/drillgen.rs"]
mod drillgen;

use krl::Source;
use krl::render::{Mode, render_drilling};
use krl::sim::NominalHost;
use krl::{Interpreter, Program};
use reentry_kinematics::frames::Kuka;
use reentry_metrology::points::Hole;
use reentry_station::cell::Cell;
use std::process::ExitCode;
use std::time::Instant;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let holes: usize = args.iter().find_map(|a| a.parse().ok()).unwrap_or(100_000);
    let generated = args.iter().any(|a| a == "--generated");
    let t0 = Instant::now();
    let (sources, tool, base, out, done, entry) = if generated {
        match rendered(holes) {
            Ok(x) => x,
            Err(e) => {
                eprintln!("{e}");
                return ExitCode::FAILURE;
            }
        }
    } else {
        (
            drillgen::program(holes, 500),
            Kuka::new(250.0, 0.0, 40.0, 0.0, 0.0, 0.0),
            Some(Kuka::new(1200.0, -300.0, 900.0, 5.0, 0.0, 0.0)),
            drillgen::DRILL_OUT,
            drillgen::DRILL_DONE,
            "DRILL".to_string(),
        )
    };
    let bytes: usize = sources.iter().map(|s| s.text.len()).sum();
    let t1 = Instant::now();
    let prog = match Program::load(&sources) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::FAILURE;
        }
    };
    let t2 = Instant::now();
    let mut host = NominalHost::new();
    host.record = false;
    host.wire(out, done, 1.5);
    let mut run = Interpreter::new(&prog);
    let setup = match base {
        Some(b) => run.set_frame(&mut host, "BASE_DATA[1]", &b),
        None => Ok(()),
    }
    .and_then(|_| run.set_frame(&mut host, "TOOL_DATA[1]", &tool))
    .and_then(|_| run.run(&mut host, &entry));
    let t3 = Instant::now();
    if let Err(e) = setup {
        eprintln!("{e}");
        return ExitCode::FAILURE;
    }
    println!(
        "{}{holes} holes, {} files, {:.1} MB of KRL: generate {:.2} s, load+check {:.2} s, run {:.2} s ({} statements, {} motions, {:.0} s simulated); load+check+run {:.2} s",
        if generated { "render_drilling: " } else { "" },
        sources.len(),
        bytes as f64 / 1e6,
        (t1 - t0).as_secs_f64(),
        (t2 - t1).as_secs_f64(),
        (t3 - t2).as_secs_f64(),
        run.statements(),
        host.motion_count,
        host.time,
        (t3 - t1).as_secs_f64(),
    );
    ExitCode::SUCCESS
}

type Rendered = (Vec<Source>, Kuka, Option<Kuka>, usize, usize, String);

/// The program `reentry krl` renders for `n` holes on the golden cell's panel.
fn rendered(n: usize) -> Result<Rendered, String> {
    let mut cell = Cell::default();
    cell.controller.tool = 1;
    cell.krl.roll_reference = [0.0, 0.0, 1.0];
    cell.tool = Kuka::new(12.5, -3.0, 410.0, 0.0, -90.0, 0.0);
    let side = (n as f64).sqrt().ceil() as usize;
    let holes: Vec<Hole> = (0..n)
        .map(|k| Hole {
            name: format!("H{k}"),
            p: nalgebra::Vector3::new(
                100.0,
                -150.0 + 450.0 * (k % side) as f64 / side as f64,
                400.0 * (k / side) as f64 / side as f64,
            ),
            axis: nalgebra::Unit::new_normalize(nalgebra::Vector3::new(-1.0, 0.0, 0.0)),
            diameter: None,
            depth: None,
            line: k + 2,
        })
        .collect();
    let pb = Kuka::new(2150.0, -310.0, 640.0, 178.0, 0.4, -0.25).to_transform();
    let files = render_drilling(&cell, &holes, &pb, Mode::Points).map_err(|e| e.to_string())?;
    let sources = files
        .into_iter()
        .map(|f| Source::new(f.name, f.contents))
        .collect();
    Ok((
        sources,
        cell.tool,
        None,
        cell.krl.drill_out as usize,
        cell.krl.done_in as usize,
        cell.krl.program.clone(),
    ))
}
