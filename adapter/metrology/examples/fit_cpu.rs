//! CPU time of the `fit` bench's work, for a machine shared with other jobs (Linux only):
//! `cargo run --release -p reentry-metrology --example fit_cpu -- [batches] [what]`.
//!
//! Same data as `benches/fit.rs` (10⁶ pairs). For `fit` (the weighted fit), `baseline_read`
//! and `read_bound` it prints the minimum and median over `batches` (default 15) of the
//! wall time and of the process's CPU time per call (the sum of its threads' run time in
//! `/proc/self/task/*/schedstat`). While other jobs hold the cores, wall time includes
//! the time this process waited for a core, CPU time does not; with `RAYON_NUM_THREADS=1`
//! the CPU time is the one-core cost. Each batch is several calls, so that the scheduler
//! tick that updates schedstat is small against a batch.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reentry_kinematics::frames::Transform;
use reentry_metrology::geometry::fit::{FitOptions, rigid_fit};
use std::hint::black_box;
use std::time::Instant;

const N: usize = 1_000_000;

/// Run time of all threads of this process, ns.
fn cpu_ns() -> u64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0;
    };
    tasks
        .filter_map(|e| e.ok())
        .filter_map(|e| std::fs::read_to_string(e.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<u64>().ok())
        .sum()
}

/// Minimum and median of wall and CPU time per call of `f`, ms.
fn measure(name: &str, batches: usize, calls: usize, mut f: impl FnMut() -> f64) {
    for _ in 0..calls {
        black_box(f());
    }
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    for _ in 0..batches {
        let (c0, t0) = (cpu_ns(), Instant::now());
        for _ in 0..calls {
            black_box(f());
        }
        wall.push(t0.elapsed().as_secs_f64() * 1e3 / calls as f64);
        cpu.push((cpu_ns() - c0) as f64 / 1e6 / calls as f64);
    }
    wall.sort_by(f64::total_cmp);
    cpu.sort_by(f64::total_cmp);
    let m = batches / 2;
    println!(
        "{name:14} wall min {:7.3} median {:7.3} ms | cpu min {:7.3} median {:7.3} ms",
        wall[0], wall[m], cpu[0], cpu[m]
    );
}

fn main() {
    let mut args = std::env::args().skip(1);
    let batches: usize = args
        .next()
        .and_then(|s| s.parse().ok())
        .unwrap_or(15)
        .max(1);
    let what = args.next().unwrap_or_else(|| "all".into());
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let truth = Transform::from_parts(
        Vector3::new(8000.0, -4000.0, 1200.0).into(),
        UnitQuaternion::from_scaled_axis(Vector3::new(0.3, -0.2, 1.1)),
    );
    let from: Vec<Vector3<f64>> = (0..N)
        .map(|_| {
            Vector3::new(
                rng.random_range(0.0..3000.0),
                rng.random_range(-1500.0..1500.0),
                rng.random_range(0.0..800.0),
            )
        })
        .collect();
    let to: Vec<Vector3<f64>> = from
        .iter()
        .map(|p| {
            let e = Vector3::new(rng.random(), rng.random(), rng.random()) * 0.02;
            (truth * Point3::from(*p)).coords + e
        })
        .collect();
    let weights: Vec<f64> = (0..N).map(|_| rng.random_range(0.5..2.0)).collect();
    let opts = FitOptions::default();
    if what == "all" || what == "fit" {
        measure("fit", batches, 8, || {
            let fit = rigid_fit(black_box(&from), black_box(&to), Some(&weights), &opts);
            fit.map_or(f64::NAN, |f| f.rms_mm)
        });
    }
    if what == "all" || what == "read" {
        measure("baseline_read", batches, 40, || {
            black_box(&from)
                .iter()
                .zip(black_box(&to))
                .map(|(p, q)| p.x + p.y + p.z + q.x + q.y + q.z)
                .sum()
        });
        measure("read_bound", batches, 20, || {
            let pass = || -> f64 {
                black_box(&from)
                    .iter()
                    .zip(black_box(&to))
                    .zip(black_box(&weights))
                    .map(|((p, q), w)| p.x + p.y + p.z + q.x + q.y + q.z + w)
                    .sum()
            };
            let s = pass();
            s + pass()
        });
    }
}
