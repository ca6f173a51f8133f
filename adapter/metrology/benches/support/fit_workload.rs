//! The fit's benchmark workload, shared by `benches/fit.rs` and `examples/fit_cpu.rs` so
//! that both time the same data and the same read anchors.

use nalgebra::{Point3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use reentry_kinematics::frames::Transform;
use std::hint::black_box;

/// Pairs in the workload.
pub const N: usize = 1_000_000;

/// The workload's pairs and weights.
pub struct Workload {
    /// Points in the part's frame (mm, a 3 × 3 × 0.8 m box).
    pub from: Vec<Vector3<f64>>,
    /// The same points in the tracker's frame, with 0.02 mm of uniform noise per axis.
    pub to: Vec<Vector3<f64>>,
    /// Weights in 0.5..2.
    pub weights: Vec<f64>,
}

impl Workload {
    /// [`N`] pairs at tracker scale from seed 1.
    pub fn new() -> Self {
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
        let to = from
            .iter()
            .map(|p| {
                let e = Vector3::new(rng.random(), rng.random(), rng.random()) * 0.02;
                (truth * Point3::from(*p)).coords + e
            })
            .collect();
        let weights = (0..N).map(|_| rng.random_range(0.5..2.0)).collect();
        Self { from, to, weights }
    }

    /// `baseline_read`: one bare pass over both point sets (48 MB), one scalar chain.
    pub fn baseline_read(&self) -> f64 {
        black_box(&self.from)
            .iter()
            .zip(black_box(&self.to))
            .map(|(p, q)| p.x + p.y + p.z + q.x + q.y + q.z)
            .sum()
    }

    /// `read_bound`: what the fit's two passes must read (both point sets and the weights,
    /// twice: 112 MB), written the same way as [`baseline_read`](Self::baseline_read).
    pub fn read_bound(&self) -> f64 {
        let pass = || -> f64 {
            black_box(&self.from)
                .iter()
                .zip(black_box(&self.to))
                .zip(black_box(&self.weights))
                .map(|((p, q), w)| p.x + p.y + p.z + q.x + q.y + q.z + w)
                .sum()
        };
        let s = pass();
        s + pass()
    }
}
