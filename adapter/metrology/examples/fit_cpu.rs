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

use reentry_metrology::geometry::fit::{FitOptions, rigid_fit};
use std::hint::black_box;
use std::time::Instant;

#[path = "../benches/support/fit_workload.rs"]
mod fit_workload;
use fit_workload::Workload;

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
    let w = Workload::new();
    let (from, to, weights) = (&w.from, &w.to, &w.weights);
    let opts = FitOptions::default();
    if what == "all" || what == "fit" {
        measure("fit", batches, 8, || {
            let fit = rigid_fit(black_box(from), black_box(to), Some(weights), &opts);
            fit.map_or(f64::NAN, |f| f.rms_mm)
        });
    }
    if what == "all" || what == "read" {
        measure("baseline_read", batches, 40, || w.baseline_read());
        measure("read_bound", batches, 20, || w.read_bound());
    }
}
