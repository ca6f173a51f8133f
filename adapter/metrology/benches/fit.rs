//! Benchmark: the weighted rigid fit over 10⁶ point pairs at tracker scale
//! (`cargo bench -p reentry-metrology --bench fit`). Target: ≥ 50 M pairs/s on one core.
//! The fit is one accumulation pass (weighted sums, cross-covariance, scatter), a 3×3
//! SVD, a residual pass and, above `LOO_MAX` pairs, the plain χ² residual test.
//! `baseline_read` times one bare pass over both point sets (48 MB). `read_bound` times what
//! the fit must read, written the same way: two passes over both point sets and the
//! weights (112 MB), so on a memory-bound machine it is the fit's floor.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use reentry_metrology::geometry::fit::{FitOptions, rigid_fit};
use std::hint::black_box;
use std::time::Duration;

#[path = "support/fit_workload.rs"]
mod fit_workload;
use fit_workload::{N, Workload};

fn bench(c: &mut Criterion) {
    let w = Workload::new();
    let (from, to, weights) = (&w.from, &w.to, &w.weights);
    let opts = FitOptions::default();
    let mut g = c.benchmark_group("rigid_fit");
    g.throughput(Throughput::Elements(N as u64));
    g.sample_size(20);
    g.measurement_time(Duration::from_secs(5));
    g.bench_function("weighted_1e6_pairs", |b| {
        b.iter(|| {
            let fit = rigid_fit(black_box(from), black_box(to), Some(weights), &opts);
            black_box(fit.map(|f| f.rms_mm))
        })
    });
    g.bench_function("unweighted_1e6_pairs", |b| {
        b.iter(|| {
            let fit = rigid_fit(black_box(from), black_box(to), None, &opts);
            black_box(fit.map(|f| f.rms_mm))
        })
    });
    // Floor: one bare read of both point sets (the fit needs two).
    g.bench_function("baseline_read_1e6_pairs", |b| {
        b.iter(|| black_box(w.baseline_read()))
    });
    // The fit's own read bound: what its two passes must read.
    g.bench_function("read_bound_1e6_pairs", |b| {
        b.iter(|| black_box(w.read_bound()))
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
