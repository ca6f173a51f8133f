//! Benchmark: the weighted rigid fit over 10⁶ point pairs at tracker scale
//! (`cargo bench -p reentry-metrology --bench fit`). Target: ≥ 50 M pairs/s on one core.
//! The fit is one accumulation pass (weighted sums, cross-covariance, scatter), a 3×3
//! SVD, a residual pass and, above `LOO_MAX` pairs, the plain χ² residual test.
//! `baseline_read` times one bare pass over both point sets (48 MB). `read_bound` times what
//! the fit must read, written the same way: two passes over both point sets and the
//! weights (112 MB), so on a memory-bound machine it is the fit's floor.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reentry_kinematics::frames::Transform;
use reentry_metrology::geometry::fit::{FitOptions, rigid_fit};
use std::hint::black_box;
use std::time::Duration;

const N: usize = 1_000_000;

fn bench(c: &mut Criterion) {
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
    let mut g = c.benchmark_group("rigid_fit");
    g.throughput(Throughput::Elements(N as u64));
    g.sample_size(20);
    g.measurement_time(Duration::from_secs(5));
    g.bench_function("weighted_1e6_pairs", |b| {
        b.iter(|| {
            let fit = rigid_fit(black_box(&from), black_box(&to), Some(&weights), &opts);
            black_box(fit.map(|f| f.rms_mm))
        })
    });
    g.bench_function("unweighted_1e6_pairs", |b| {
        b.iter(|| {
            let fit = rigid_fit(black_box(&from), black_box(&to), None, &opts);
            black_box(fit.map(|f| f.rms_mm))
        })
    });
    // Floor: one bare read of both point sets (the fit needs two).
    g.bench_function("baseline_read_1e6_pairs", |b| {
        b.iter(|| {
            let s: f64 = black_box(&from)
                .iter()
                .zip(black_box(&to))
                .map(|(p, q)| p.x + p.y + p.z + q.x + q.y + q.z)
                .sum();
            black_box(s)
        })
    });
    // The fit's own read bound: what its two passes must read (both point sets and the
    // weights, twice: 112 MB), written the same way as `baseline_read`.
    g.bench_function("read_bound_1e6_pairs", |b| {
        b.iter(|| {
            let pass = || -> f64 {
                black_box(&from)
                    .iter()
                    .zip(black_box(&to))
                    .zip(black_box(&weights))
                    .map(|((p, q), w)| p.x + p.y + p.z + q.x + q.y + q.z + w)
                    .sum()
            };
            let s = pass();
            black_box(s + pass())
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
