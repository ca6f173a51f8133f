//! Benchmark: render a 100 000-hole drilling program in each mode and write its files
//! (`cargo bench -p reentry-krl --bench render`). Target: ≤ 0.5 s per mode.

use criterion::{Criterion, criterion_group, criterion_main};
use krl::render::{Mode, render_drilling, write_files};
use nalgebra::{Unit, Vector3};
use reentry_kinematics::frames::Kuka;
use reentry_metrology::points::Hole;
use reentry_station::cell::Cell;
use std::hint::black_box;
use std::time::Duration;

fn holes(n: usize) -> Vec<Hole> {
    (0..n)
        .map(|i| {
            let (u, v) = ((i % 400) as f64, (i / 400) as f64);
            let axis = Vector3::new(-1.0, 0.001 * u, 0.02 + 0.0001 * v);
            Hole {
                name: format!("H{i:06}"),
                p: Vector3::new(1500.0 + 0.5 * v, 4.0 * u - 800.0, 10.0 * v - 1200.0),
                axis: Unit::new_normalize(axis),
                diameter: Some(4.8),
                depth: None,
                line: i + 2,
            }
        })
        .collect()
}

fn bench(c: &mut Criterion) {
    let cell = Cell::default();
    let holes = holes(100_000);
    let pb = Kuka::new(2150.0, -310.0, 640.0, 178.0, 0.4, -0.25).to_transform();
    let Ok(dir) = tempfile::tempdir() else {
        eprintln!("no temporary directory");
        return;
    };
    let mut g = c.benchmark_group("krl_100k_holes");
    g.sample_size(10).measurement_time(Duration::from_secs(8));
    for mode in [Mode::Base, Mode::Points] {
        let out = dir.path().join(mode.to_string());
        g.bench_function(format!("render_and_write_{mode}"), |b| {
            b.iter(|| {
                let files = render_drilling(&cell, black_box(&holes), &pb, mode);
                match files {
                    Ok(files) => {
                        if let Err(e) = write_files(&out, &files) {
                            eprintln!("{e}");
                        }
                        files.len()
                    }
                    Err(e) => {
                        eprintln!("{e}");
                        0
                    }
                }
            })
        });
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
