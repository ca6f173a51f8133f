//! Weighted least-squares rigid fit `to ≈ R·from + t` (Kabsch/Umeyama with the reflection
//! guard), its refusals, outlier tests, robust removal, covariance and the predicted error
//! at any point (target registration error). Also [`rigid_fit_paper`], the paper's plain
//! variant, kept only so that studies can compare the two.
//!
//! # Model
//! Pair i is `to_i = R·from_i + t + e_i` with `e_i` Gaussian, isotropic, of sd `σ/√w_i` per
//! coordinate: `w_i` are relative weights (all 1 when none are given) and σ is the sd at unit
//! weight. With weights 1/σ_i² (σ_i in mm) pass `sigma_mm = Some(1.0)`; otherwise σ is given
//! or estimated as √(Σ w_i r_i² / (3n − 6)).
//!
//! # Method
//! One pass accumulates the weighted sums of both point sets, their cross products and the
//! from-points' scatter on coordinates shifted by the first pair (so tracker coordinates of
//! 10⁴ mm cost no precision). The rotation is R = V·diag(1, 1, sign det(V·Uᵀ))·Uᵀ from the
//! SVD H = U·S·Vᵀ of the centred cross-covariance H = Σ w (from − c_from)(to − c_to)ᵀ, so R is
//! a proper rotation even for coplanar or mirrored input; t = c_to − R·c_from. A second
//! pass computes the residuals.
//!
//! # Covariance
//! Perturbations are written as `to = c + exp([δθ]×)·(R·from + t − c) + δc`, δθ a small
//! rotation vector in TO axes (rad), c the fitted weighted centroid [`RigidFit::centroid`],
//! δc its displacement (mm). About the centroid the two are uncorrelated:
//! cov δθ = σ²·(R·(tr P·I − P)·Rᵀ)⁻¹ with P = Σ w (from − c_from)(from − c_from)ᵀ, and
//! cov δc = σ²/Σw·I. [`RigidFit::covariance`] re-expresses this about the TO origin:
//! rotation first (rad, TO axes, `R_true = exp([δθ]×)·R`), then the error of the
//! translation vector `t` itself (mm). [`RigidFit::covariance_about`] gives it about any
//! point.
//!
//! # Refusals
//! Fewer than 3 pairs; lengths that differ; NaN/∞ coordinates; weights that are not finite
//! and positive; a median pairwise-distance ratio outside
//! [1/[`FitOptions::max_distance_ratio`], `max_distance_ratio`] (different units: mm vs m vs
//! inch); geometry whose predicted rotation sd about its weakest axis exceeds
//! [`FitOptions::max_rotation_sd_deg`] (collinear or nearly collinear points — decided by
//! the uncertainty, with σ no smaller than [`FitOptions::min_sigma_mm`], not by a raw
//! singular-value threshold); and, with `robust`, more outliers than
//! [`FitOptions::max_outlier_fraction`]. Name matching is [`crate::points`]'s job.
//!
//! # Outliers
//! Every pair is tested. Up to [`LOO_MAX`] pairs the test is leave-one-out (externally
//! studentised): the fit without pair i predicts pair i, and the prediction error e is
//! compared with its covariance σ²/w_i·I + TRE_(−i): eᵀV⁻¹e against χ²(3) when σ is known,
//! or eᵀV⁻¹e/3 against F(3, 3(n−1)−6) with σ estimated without pair i, each at the
//! Bonferroni level α/n. Leave-one-out is used because with a handful of holes one gross
//! outlier both inflates the estimated σ and drags the fit towards itself, hiding itself
//! (masking) in the ordinary residuals; the fit without it does neither. Each leave-one-out
//! fit is a downdate of the accumulated sums plus a 3×3 SVD, so the test costs O(n).
//! Above [`LOO_MAX`] pairs one point cannot move the fit and the plain residual test
//! w_i·r_i²/σ² against χ²(3) at α/n is used. With `robust`, the worst pair is removed and
//! the fit repeated until no pair fails (above [`LOO_MAX`]: all failing pairs at once); the
//! removed pairs are listed in [`RigidFit::removed`] and keep their residual against the
//! final fit.

use super::{FitError, skew, stats};
use crate::frames::{Transform, transform_from_parts};
use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector3};
use rayon::prelude::*;

/// Up to this many pairs the outlier test is leave-one-out; above it, the plain residual test.
pub const LOO_MAX: usize = 5000;

/// A chunk of FROM and TO points.
type Pts<'a> = (&'a [Vector3<f64>], &'a [Vector3<f64>]);
/// A chunk of residuals and test flags to fill.
type Outs<'a> = (&'a mut [f64], &'a mut [bool]);

/// Pairs per chunk of the two passes over all pairs. Each chunk has its own partial sums,
/// added in chunk order, so a result does not depend on how many threads ran the chunks.
const CHUNK: usize = 1 << 14;

/// From this many pairs the two passes run on rayon's pool (both cores); below it the
/// calling thread does them. A pass over this many pairs takes about a millisecond, the
/// pool's wake-up tens of microseconds; smaller fits (the workflow's handful of holes)
/// stay on the caller.
pub const PARALLEL_MIN: usize = 1 << 16;

/// Options of [`rigid_fit`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitOptions {
    /// Known sd at unit weight, mm per coordinate (with weights 1/σ_i², pass 1.0). `None`:
    /// estimate it from the residuals.
    pub sigma_mm: Option<f64>,
    /// Remove gross outliers (leave-one-out, worst first) and report them.
    pub robust: bool,
    /// Family-wise false-alarm probability of the outlier test over all pairs.
    pub outlier_alpha: f64,
    /// The robust fit refuses to remove more than this fraction of the pairs.
    pub max_outlier_fraction: f64,
    /// Floor for an estimated σ (mm): the instrument's best case. Used in the degeneracy
    /// test and the reported covariance, and instead of the estimate when 3n − 6 = 0.
    pub min_sigma_mm: f64,
    /// Refuse when the rotation about the weakest axis has a predicted sd above this (deg).
    pub max_rotation_sd_deg: f64,
    /// Refuse when the median ratio of pairwise distances (TO over FROM) is further from 1
    /// than this factor.
    pub max_distance_ratio: f64,
}

impl Default for FitOptions {
    fn default() -> Self {
        Self {
            sigma_mm: None,
            robust: false,
            outlier_alpha: 0.01,
            max_outlier_fraction: 1.0 / 3.0,
            min_sigma_mm: 0.005,
            max_rotation_sd_deg: 0.05,
            max_distance_ratio: 1.1,
        }
    }
}

/// The result of [`rigid_fit`].
#[derive(Debug, Clone, PartialEq)]
pub struct RigidFit {
    /// The transform mapping FROM coordinates into TO coordinates.
    pub transform: Transform,
    /// |R·from_i + t − to_i| per pair, mm (removed pairs included, against the final fit).
    pub residuals: Vec<f64>,
    /// Per pair: removed by the robust fit, or failing the outlier test.
    pub outlier: Vec<bool>,
    /// Indices of the pairs the robust fit removed, in removal order.
    pub removed: Vec<usize>,
    /// Number of pairs the final fit uses.
    pub n_used: usize,
    /// RMS of the residuals of the pairs used, mm (unweighted).
    pub rms_mm: f64,
    /// Largest residual among the pairs used, mm.
    pub max_residual_mm: f64,
    /// The σ at unit weight the covariance uses, mm: given, or the estimate floored at
    /// [`FitOptions::min_sigma_mm`].
    pub sigma_mm: f64,
    /// The raw estimate √(Σ w r²/(3n − 6)) over the pairs used, mm (`None` when 3n − 6 = 0).
    pub sigma_estimate_mm: Option<f64>,
    /// Whether σ was estimated (not given).
    pub sigma_estimated: bool,
    /// Degrees of freedom of the residuals, 3n − 6.
    pub dof: usize,
    /// 6×6 covariance: rotation (rad, small rotation in TO axes, R_true = exp([δθ]×)·R),
    /// then the translation vector t (mm).
    pub covariance: Matrix6<f64>,
    /// The fitted weighted centroid of the pairs used, in TO coordinates.
    pub centroid: Vector3<f64>,
    /// Covariance of the rotation vector δθ (rad², TO axes).
    pub rotation_covariance: Matrix3<f64>,
    /// Covariance of the centroid's position, σ²/Σw·I (mm²).
    pub centroid_covariance: Matrix3<f64>,
    /// Predicted rotation sd about the weakest axis, degrees.
    pub weak_rotation_sd_deg: f64,
}

impl RigidFit {
    /// The 6×6 covariance (rotation rad, then the error of point `o`'s image, mm) with the
    /// translation taken at point `o` of the TO frame. `covariance_about(&t)` is
    /// [`RigidFit::covariance`]; `covariance_about(&centroid)` is block diagonal.
    pub fn covariance_about(&self, o: &Vector3<f64>) -> Matrix6<f64> {
        let mut j = Matrix6::identity();
        j.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(-skew(&(o - self.centroid))));
        let mut c = Matrix6::zeros();
        c.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(&self.rotation_covariance);
        c.fixed_view_mut::<3, 3>(3, 3)
            .copy_from(&self.centroid_covariance);
        j * c * j.transpose()
    }

    /// Covariance (mm²) of the mapped position `transform · x` of a point `x` given in FROM
    /// coordinates (e.g. a nominal hole): the target registration error.
    pub fn position_covariance(&self, x: &Vector3<f64>) -> Matrix3<f64> {
        let b = skew(&(self.transform * nalgebra::Point3::from(*x) - self.centroid).coords);
        b * self.rotation_covariance * b.transpose() + self.centroid_covariance
    }

    /// RMS 3D error (mm) expected at FROM point `x`: √trace of [`Self::position_covariance`].
    pub fn predicted_error_sd(&self, x: &Vector3<f64>) -> f64 {
        self.position_covariance(x).trace().max(0.0).sqrt()
    }

    /// Radius (mm) of the sphere about the mapped point that holds the true point with 95 %
    /// probability ([`radius_95`] of [`Self::position_covariance`]).
    pub fn predicted_error_95(&self, x: &Vector3<f64>) -> f64 {
        radius_95(&self.position_covariance(x))
    }
}

/// Radius r with P(|e| ≤ r) = 0.95 for e ~ N(0, cov) in 3D. |e|² = Σ λ_k z_k² is matched
/// by mean and variance to g·χ²(h) (Welch–Satterthwaite: g = Σλ²/Σλ, h = (Σλ)²/Σλ²), so r
/// is exact for an isotropic covariance (r = σ·√7.815) and for one or two equal nonzero
/// eigenvalues, and within about 2 % otherwise.
pub fn radius_95(cov: &Matrix3<f64>) -> f64 {
    let l = SymmetricEigen::new(*cov).eigenvalues.map(|v| v.max(0.0));
    let s1 = l.sum();
    let s2 = l.norm_squared();
    if s1 <= 0.0 || !s1.is_finite() {
        return if s1.is_finite() { 0.0 } else { f64::INFINITY };
    }
    let g = s2 / s1;
    let h = s1 * s1 / s2;
    (g * stats::chi2_quantile(h, 0.95)).sqrt()
}

/// Weighted sums over pairs on coordinates shifted by a reference pair.
#[derive(Debug, Clone, Copy, Default)]
struct Moments {
    w: f64,
    sp: [f64; 3],
    sq: [f64; 3],
    /// Σ w p qᵀ, row-major.
    spq: [f64; 9],
    /// Σ w p pᵀ: xx, xy, xz, yy, yz, zz.
    spp: [f64; 6],
    /// Σ w |q|².
    sqq: f64,
}

/// Smallest weight seen by [`Problem::new`] (NaN is caught by the sums instead).
#[derive(Debug, Clone, Copy)]
struct MinWeight(f64);

impl Moments {
    #[inline(always)]
    fn add(&mut self, p: [f64; 3], q: [f64; 3], w: f64) {
        let wp = [w * p[0], w * p[1], w * p[2]];
        self.w += w;
        for k in 0..3 {
            self.sp[k] += wp[k];
            self.sq[k] += w * q[k];
            self.spq[3 * k] += wp[k] * q[0];
            self.spq[3 * k + 1] += wp[k] * q[1];
            self.spq[3 * k + 2] += wp[k] * q[2];
        }
        self.spp[0] += wp[0] * p[0];
        self.spp[1] += wp[0] * p[1];
        self.spp[2] += wp[0] * p[2];
        self.spp[3] += wp[1] * p[1];
        self.spp[4] += wp[1] * p[2];
        self.spp[5] += wp[2] * p[2];
        self.sqq += w * (q[0] * q[0] + q[1] * q[1] + q[2] * q[2]);
    }

    /// Add the sums of another chunk.
    fn merge(&mut self, o: &Self) {
        self.w += o.w;
        self.sqq += o.sqq;
        let pairs = self.sp.iter_mut().zip(&o.sp);
        let pairs = pairs.chain(self.sq.iter_mut().zip(&o.sq));
        let pairs = pairs.chain(self.spq.iter_mut().zip(&o.spq));
        for (a, b) in pairs.chain(self.spp.iter_mut().zip(&o.spp)) {
            *a += b;
        }
    }

    fn is_finite(&self) -> bool {
        self.w.is_finite()
            && self.sqq.is_finite()
            && self
                .sp
                .iter()
                .chain(&self.sq)
                .chain(&self.spq)
                .chain(&self.spp)
                .all(|v| v.is_finite())
    }
}

/// Pairs in flight in the hot loops of the accumulation pass. Every running sum is kept
/// once per lane, lane `l` taking pairs `l`, `l + LANES`, … of a block, so the work of one
/// pair is the same scalar arithmetic in every lane and the compiler packs the lanes into
/// SIMD registers (two f64 to an SSE2 register) with no shuffles between them. The lanes
/// are added in lane order at the end of each chunk.
const LANES: usize = 2;

/// One value per lane.
type Lane = [f64; LANES];

/// `LANES` consecutive values from `a`.
#[inline(always)]
fn lane(a: &[f64]) -> Lane {
    let mut v = [0.0; LANES];
    v.copy_from_slice(&a[..LANES]);
    v
}

/// Pairs per block of the accumulation pass: the block's shifted coordinates, weights
/// and weighted FROM coordinates, coordinate by coordinate, take 10 KB and stay in L1
/// for the three loops over them.
const BLOCK: usize = 128;

/// One block of pairs shifted by the reference pair, coordinate by coordinate ("structure
/// of arrays"): `p[k][i]` is coordinate k of pair i, `wp[k][i] = w[i]·p[k][i]`. Past the
/// block's pairs every entry is 0, so the loops always run over the whole block and the
/// padding adds exactly 0 to every sum.
struct Soa {
    p: [[f64; BLOCK]; 3],
    q: [[f64; BLOCK]; 3],
    w: [f64; BLOCK],
    wp: [[f64; BLOCK]; 3],
}

impl Soa {
    fn new() -> Self {
        Self {
            p: [[0.0; BLOCK]; 3],
            q: [[0.0; BLOCK]; 3],
            w: [0.0; BLOCK],
            wp: [[0.0; BLOCK]; 3],
        }
    }

    /// Load up to [`BLOCK`] pairs `f`, `t` (weights `w`, else 1) shifted by (p0, q0): one
    /// plain loop per pair, which the compiler vectorises two pairs at a time.
    #[inline(always)]
    fn fill(
        &mut self,
        f: &[Vector3<f64>],
        t: &[Vector3<f64>],
        w: Option<&[f64]>,
        p0: &Vector3<f64>,
        q0: &Vector3<f64>,
    ) {
        let n = f.len().min(t.len()).min(BLOCK);
        let (f, t) = (&f[..n], &t[..n]);
        match w {
            None => {
                self.w[..n].fill(1.0);
                for i in 0..n {
                    for k in 0..3 {
                        let p = f[i][k] - p0[k];
                        self.p[k][i] = p;
                        self.q[k][i] = t[i][k] - q0[k];
                        self.wp[k][i] = p;
                    }
                }
            }
            Some(w) => {
                let w = &w[..n];
                for i in 0..n {
                    self.w[i] = w[i];
                    for k in 0..3 {
                        let p = f[i][k] - p0[k];
                        self.p[k][i] = p;
                        self.q[k][i] = t[i][k] - q0[k];
                        self.wp[k][i] = w[i] * p;
                    }
                }
            }
        }
        if n < BLOCK {
            let rows = self.p.iter_mut().chain(&mut self.q).chain(&mut self.wp);
            for v in rows.chain(std::iter::once(&mut self.w)) {
                v[n..].fill(0.0);
            }
        }
    }
}

/// The sums of [`Moments`] per lane, for the hot loops of the accumulation pass.
#[derive(Debug, Clone, Copy, Default)]
struct Acc {
    w: Lane,
    sp: [Lane; 3],
    sq: [Lane; 3],
    /// Σ w p qᵀ, row-major.
    spq: [Lane; 9],
    /// Σ w p pᵀ: xx, xy, xz, yy, yz, zz.
    spp: [Lane; 6],
    sqq: Lane,
}

impl Acc {
    /// Add one block: three loops over it, each with fewer running sums than the SIMD
    /// registers hold (all 23 at once would not fit and would go through memory). The
    /// sums are copied into locals so that they stay in registers, and each loop is a
    /// function of its own: inlined together, the compiler pairs the wrong values into
    /// its SIMD registers and shuffles them.
    #[inline(always)]
    fn add_block(&mut self, b: &Soa) {
        self.add_sums(b);
        self.add_cross(b);
        self.add_scatter(b);
    }

    /// Σ w, Σ w p, Σ w q, Σ w |q|² of one block.
    #[inline(never)]
    fn add_sums(&mut self, b: &Soa) {
        let (mut sw, mut sp, mut sq, mut sqq) = (self.w, self.sp, self.sq, self.sqq);
        for i in (0..BLOCK).step_by(LANES) {
            let w = lane(&b.w[i..]);
            let mut qq = [0.0; LANES];
            for k in 0..3 {
                let (wp, q) = (lane(&b.wp[k][i..]), lane(&b.q[k][i..]));
                for l in 0..LANES {
                    sp[k][l] += wp[l];
                    let wq = w[l] * q[l];
                    sq[k][l] += wq;
                    qq[l] += wq * q[l];
                }
            }
            for l in 0..LANES {
                sw[l] += w[l];
                sqq[l] += qq[l];
            }
        }
        (self.w, self.sp, self.sq, self.sqq) = (sw, sp, sq, sqq);
    }

    /// Σ w p qᵀ of one block.
    #[inline(never)]
    fn add_cross(&mut self, b: &Soa) {
        let mut spq = self.spq;
        for i in (0..BLOCK).step_by(LANES) {
            let q = [lane(&b.q[0][i..]), lane(&b.q[1][i..]), lane(&b.q[2][i..])];
            for k in 0..3 {
                let wp = lane(&b.wp[k][i..]);
                for j in 0..3 {
                    for l in 0..LANES {
                        spq[3 * k + j][l] += wp[l] * q[j][l];
                    }
                }
            }
        }
        self.spq = spq;
    }

    /// Σ w p pᵀ of one block.
    #[inline(never)]
    fn add_scatter(&mut self, b: &Soa) {
        let mut spp = self.spp;
        for i in (0..BLOCK).step_by(LANES) {
            let p = [lane(&b.p[0][i..]), lane(&b.p[1][i..]), lane(&b.p[2][i..])];
            let wp = [
                lane(&b.wp[0][i..]),
                lane(&b.wp[1][i..]),
                lane(&b.wp[2][i..]),
            ];
            for l in 0..LANES {
                spp[0][l] += wp[0][l] * p[0][l];
                spp[1][l] += wp[0][l] * p[1][l];
                spp[2][l] += wp[0][l] * p[2][l];
                spp[3][l] += wp[1][l] * p[1][l];
                spp[4][l] += wp[1][l] * p[2][l];
                spp[5][l] += wp[2][l] * p[2][l];
            }
        }
        self.spp = spp;
    }

    /// The lanes added in lane order.
    fn moments(&self) -> Moments {
        let s = |v: &Lane| v.iter().fold(0.0, |a, b| a + b);
        Moments {
            w: s(&self.w),
            sp: self.sp.each_ref().map(s),
            sq: self.sq.each_ref().map(s),
            spq: self.spq.each_ref().map(s),
            spp: self.spp.each_ref().map(s),
            sqq: s(&self.sqq),
        }
    }

    /// The sums of one chunk of pairs shifted by (p0, q0), and its smallest weight: the
    /// accumulation pass over the chunk, block by block.
    fn of_chunk(
        from: &[Vector3<f64>],
        to: &[Vector3<f64>],
        weights: Option<&[f64]>,
        p0: Vector3<f64>,
        q0: Vector3<f64>,
    ) -> (Moments, f64) {
        let mut a = Self::default();
        let mut soa = Soa::new();
        // `<` rather than `f64::min`: cheaper, and NaN shows in the sums.
        let lt = |w: f64, m: f64| if w < m { w } else { m };
        let mut m: Lane = [f64::INFINITY; LANES];
        let mut wmin = if weights.is_some() {
            f64::INFINITY
        } else {
            1.0
        };
        for (i, (fb, tb)) in from.chunks(BLOCK).zip(to.chunks(BLOCK)).enumerate() {
            let wb = weights.map(|w| &w[i * BLOCK..i * BLOCK + fb.len()]);
            soa.fill(fb, tb, wb, &p0, &q0);
            a.add_block(&soa);
            if let Some(wb) = wb {
                let wc = wb.chunks_exact(LANES);
                wmin = wc.remainder().iter().fold(wmin, |m, &w| lt(w, m));
                for w in wc {
                    for l in 0..LANES {
                        m[l] = lt(w[l], m[l]);
                    }
                }
            }
        }
        let wmin = m.iter().fold(wmin, |a, &w| lt(w, a));
        (a.moments(), wmin)
    }

    /// The sums over all pairs: per chunk (in parallel from [`PARALLEL_MIN`] pairs), then
    /// added in chunk order.
    fn of_all(
        from: &[Vector3<f64>],
        to: &[Vector3<f64>],
        weights: Option<&[f64]>,
        p0: Vector3<f64>,
        q0: Vector3<f64>,
    ) -> (Moments, f64) {
        let part = |(i, (f, t)): (usize, Pts<'_>)| {
            let w = weights.map(|w| &w[i * CHUNK..i * CHUNK + f.len()]);
            Self::of_chunk(f, t, w, p0, q0)
        };
        let parts: Vec<(Moments, f64)> = if from.len() >= PARALLEL_MIN {
            from.par_chunks(CHUNK)
                .zip(to.par_chunks(CHUNK))
                .enumerate()
                .map(part)
                .collect()
        } else {
            from.chunks(CHUNK)
                .zip(to.chunks(CHUNK))
                .enumerate()
                .map(part)
                .collect()
        };
        let mut acc = Moments::default();
        let mut wmin = f64::INFINITY;
        for (a, w) in &parts {
            acc.merge(a);
            wmin = if *w < wmin { *w } else { wmin };
        }
        (acc, wmin)
    }
}

/// The shifted problem: reference pair and accumulated sums.
#[derive(Debug, Clone, Copy)]
struct Problem {
    p0: Vector3<f64>,
    q0: Vector3<f64>,
    m: Moments,
    wmin: MinWeight,
}

impl Problem {
    fn arr(v: Vector3<f64>) -> [f64; 3] {
        [v.x, v.y, v.z]
    }

    fn new(
        from: &[Vector3<f64>],
        to: &[Vector3<f64>],
        weights: Option<&[f64]>,
        active: Option<&[bool]>,
    ) -> Self {
        let first = active.map_or(0, |a| a.iter().position(|&x| x).unwrap_or(0));
        let (p0, q0) = (from[first], to[first]);
        let mut m = Moments::default();
        let mut wmin = 1.0f64;
        match active {
            None => {
                (m, wmin) = Acc::of_all(from, to, weights, p0, q0);
            }
            Some(act) => {
                for (i, (p, q)) in from.iter().zip(to).enumerate() {
                    if act[i] {
                        let w = weights.map_or(1.0, |ws| ws[i]);
                        m.add(Self::arr(p - p0), Self::arr(q - q0), w);
                    }
                }
            }
        }
        Self {
            p0,
            q0,
            m,
            wmin: MinWeight(wmin),
        }
    }

    /// The same problem without pair (p, q, w).
    fn without(&self, p: &Vector3<f64>, q: &Vector3<f64>, w: f64) -> Self {
        let mut s = *self;
        s.m.add(Self::arr(p - s.p0), Self::arr(q - s.q0), -w);
        s
    }

    fn solve(&self) -> Result<Solution, FitError> {
        let m = &self.m;
        if m.w.is_nan() || m.w <= 0.0 {
            return Err(FitError::Degenerate {
                reason: "the weights sum to zero".into(),
            });
        }
        let sp = Vector3::from(m.sp);
        let sq = Vector3::from(m.sq);
        let cp = sp / m.w;
        let cq = sq / m.w;
        let spq = Matrix3::from_row_slice(&m.spq);
        let h = spq - sp * cq.transpose();
        let s = &m.spp;
        let spp = Matrix3::new(s[0], s[1], s[2], s[1], s[3], s[4], s[2], s[4], s[5]);
        let p_scatter = spp - sp * cp.transpose();
        let sqq_c = m.sqq - sq.dot(&cq);
        let r = kabsch_rotation(&h)?;
        let t = (self.q0 + cq) - r * (self.p0 + cp);
        let rss = (sqq_c + p_scatter.trace() - 2.0 * (r * h).trace()).max(0.0);
        let rss_noise = 8.0 * f64::EPSILON * (sqq_c.abs() + p_scatter.trace().abs());
        Ok(Solution {
            r,
            t,
            centroid: self.q0 + cq,
            p_scatter,
            w: m.w,
            rss,
            rss_noise,
        })
    }
}

/// A solved (sub)problem.
#[derive(Debug, Clone, Copy)]
struct Solution {
    r: Matrix3<f64>,
    t: Vector3<f64>,
    /// Weighted centroid of the TO points (= R·c_from + t).
    centroid: Vector3<f64>,
    /// Σ w (from − c)(from − c)ᵀ.
    p_scatter: Matrix3<f64>,
    w: f64,
    /// Weighted residual sum of squares from the sums (for leave-one-out).
    rss: f64,
    /// Rounding level of `rss`.
    rss_noise: f64,
}

impl Solution {
    /// Σ w ([a]×ᵀ[a]×) over the rotated, centred from-points: the rotation block of the
    /// normal matrix in TO axes.
    fn rotation_normal(&self) -> Matrix3<f64> {
        let mp = Matrix3::identity() * self.p_scatter.trace() - self.p_scatter;
        self.r * mp * self.r.transpose()
    }

    /// (min eigenvalue, its axis) of [`Self::rotation_normal`].
    fn weakest_axis(&self) -> (f64, Vector3<f64>) {
        let e = SymmetricEigen::new(self.rotation_normal());
        let k = e.eigenvalues.imin();
        (e.eigenvalues[k], e.eigenvectors.column(k).into_owned())
    }

    fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.r * p + self.t
    }
}

/// R = V·diag(1, 1, sign det(V·Uᵀ))·Uᵀ maximising tr(R·H), H = U·S·Vᵀ.
fn kabsch_rotation(h: &Matrix3<f64>) -> Result<Matrix3<f64>, FitError> {
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(FitError::Degenerate {
            reason: "the SVD of the cross-covariance failed".into(),
        });
    };
    let v = v_t.transpose();
    let d = (v * u.transpose()).determinant();
    let mut diag = Vector3::repeat(1.0);
    if d < 0.0 {
        diag[svd.singular_values.imin()] = -1.0;
    }
    Ok(v * Matrix3::from_diagonal(&diag) * u.transpose())
}

/// Check lengths, finiteness and weights; return the accumulated problem.
fn check_inputs(
    from: &[Vector3<f64>],
    to: &[Vector3<f64>],
    weights: Option<&[f64]>,
) -> Result<Problem, FitError> {
    if from.len() != to.len() {
        return Err(FitError::LengthMismatch {
            a: from.len(),
            b: to.len(),
        });
    }
    if let Some(w) = weights
        && w.len() != from.len()
    {
        return Err(FitError::LengthMismatch {
            a: from.len(),
            b: w.len(),
        });
    }
    if from.len() < 3 {
        return Err(FitError::TooFewPairs {
            n: from.len(),
            min: 3,
        });
    }
    let finite = |v: &Vector3<f64>| v.iter().all(|c| c.is_finite());
    if !(finite(&from[0]) && finite(&to[0])) {
        return Err(FitError::NonFinite { index: 0 });
    }
    let pr = Problem::new(from, to, weights, None);
    // Bad weights and coordinates show in the sums (NaN, ∞) or the smallest weight; only
    // then is the input scanned for the culprit.
    let wmin = pr.wmin.0;
    if let Some(w) = weights
        && (wmin.is_nan() || wmin <= 0.0 || !pr.m.is_finite())
        && let Some(index) = w.iter().position(|v| !(v.is_finite() && *v > 0.0))
    {
        return Err(FitError::BadWeight {
            index,
            value: w[index],
        });
    }
    if !pr.m.is_finite() {
        let index = from
            .iter()
            .zip(to)
            .position(|(p, q)| !(finite(p) && finite(q)));
        return Err(match index {
            Some(index) => FitError::NonFinite { index },
            None => FitError::Degenerate {
                reason: "coordinates so large that their sums overflow".into(),
            },
        });
    }
    Ok(pr)
}

/// Median ratio of pairwise distances (TO over FROM) over up to 48 evenly spread points.
fn distance_ratio(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> Option<f64> {
    const K: usize = 48;
    let n = from.len();
    let idx: Vec<usize> = if n <= K {
        (0..n).collect()
    } else {
        (0..K).map(|k| k * (n - 1) / (K - 1)).collect()
    };
    let mut ratios = Vec::with_capacity(idx.len() * idx.len() / 2);
    for (a, &i) in idx.iter().enumerate() {
        for &j in &idx[a + 1..] {
            let df = (from[i] - from[j]).norm();
            let dt = (to[i] - to[j]).norm();
            if df > 0.0 {
                ratios.push(dt / df);
            } else if dt > 0.0 {
                ratios.push(f64::INFINITY);
            }
        }
    }
    if ratios.is_empty() {
        return None;
    }
    let mid = ratios.len() / 2;
    let (_, m, _) = ratios.select_nth_unstable_by(mid, f64::total_cmp);
    Some(*m)
}

/// The weighted fit of `to ≈ R·from + t`; see the module docs for the model, the
/// refusals and the outlier handling. `weights` are relative (σ at unit weight is
/// `opts.sigma_mm` or estimated).
pub fn rigid_fit(
    from: &[Vector3<f64>],
    to: &[Vector3<f64>],
    weights: Option<&[f64]>,
    opts: &FitOptions,
) -> Result<RigidFit, FitError> {
    let full = check_inputs(from, to, weights)?;
    check_sigma_and_units(from, to, opts)?;
    let n = from.len();
    let active = vec![true; n];
    let removed = Vec::new();
    let pr = full;
    let sol = pr.solve()?;
    // Early refusal of collinear input, with the instrument's best-case σ (an estimate
    // inflated by outliers must not refuse what the robust fit would repair).
    check_degenerate(&sol, opts.sigma_mm.unwrap_or(opts.min_sigma_mm), opts)?;
    let mut set = ActiveSet {
        active,
        removed,
        pr,
        sol,
    };
    let tested = if opts.robust {
        set.remove_outliers(from, to, weights, opts)?
    } else {
        None
    };
    set.finish(from, to, weights, opts, tested)
}

/// Refuses a σ that is not finite and positive, coincident points, and a distance
/// ratio outside the options' limit (the two sets in different units).
fn check_sigma_and_units(
    from: &[Vector3<f64>],
    to: &[Vector3<f64>],
    opts: &FitOptions,
) -> Result<(), FitError> {
    if let Some(s) = opts.sigma_mm
        && !(s.is_finite() && s > 0.0)
    {
        return Err(FitError::Inconsistent {
            reason: format!("sigma must be finite and > 0, got {s}"),
        });
    }
    match distance_ratio(from, to) {
        None => {
            return Err(FitError::Degenerate {
                reason: "all points coincide".into(),
            });
        }
        Some(ratio) => {
            let lim = opts.max_distance_ratio.max(1.0);
            if !(ratio <= lim && ratio >= 1.0 / lim) {
                return Err(FitError::UnitsMismatch { ratio });
            }
        }
    }
    Ok(())
}

/// The pairs a fit uses: which are active, which were removed as outliers (in order),
/// the problem on the active ones and its solution.
struct ActiveSet {
    active: Vec<bool>,
    removed: Vec<usize>,
    pr: Problem,
    sol: Solution,
}

impl ActiveSet {
    /// The robust rounds: removes the worst pairs and solves again until none is
    /// flagged; refuses more outliers than the options allow. Returns the test of the
    /// final pairs when a round ended the search (what [`finish`](Self::finish) would
    /// compute again: the leave-one-out test solves once per pair).
    fn remove_outliers(
        &mut self,
        from: &[Vector3<f64>],
        to: &[Vector3<f64>],
        weights: Option<&[f64]>,
        opts: &FitOptions,
    ) -> Result<Option<Tested>, FitError> {
        let n = from.len();
        let max_remove = ((n as f64) * opts.max_outlier_fraction).floor() as usize;
        let Self {
            active,
            removed,
            pr,
            sol,
        } = self;
        for _ in 0..n {
            let n_act = n - removed.len();
            let t = test_pairs(from, to, weights, active, pr, sol, opts);
            let worst: Vec<usize> = if n_act > LOO_MAX {
                (0..n).filter(|&i| t.flagged[i]).collect()
            } else {
                t.worst.into_iter().collect()
            };
            if worst.is_empty() {
                return Ok(Some(t));
            }
            if removed.len() + worst.len() > max_remove || n_act - worst.len() < 3 {
                return Err(FitError::TooManyOutliers {
                    removed: removed.len() + worst.len(),
                    n,
                    max: max_remove,
                });
            }
            for &i in &worst {
                active[i] = false;
                removed.push(i);
            }
            *pr = Problem::new(from, to, weights, Some(active.as_slice()));
            *sol = pr.solve()?;
        }
        Ok(None)
    }

    /// The fit on the final pairs: residuals, outlier flags, σ, the weak-rotation check
    /// and the covariances; `tested`: their test, when the robust rounds ran it.
    fn finish(
        self,
        from: &[Vector3<f64>],
        to: &[Vector3<f64>],
        weights: Option<&[f64]>,
        opts: &FitOptions,
        tested: Option<Tested>,
    ) -> Result<RigidFit, FitError> {
        let Self {
            active,
            removed,
            pr,
            sol,
        } = self;
        let n = from.len();
        let Tested { res, flagged, .. } = match tested {
            Some(t) => t,
            None => test_pairs(from, to, weights, &active, &pr, &sol, opts),
        };
        let n_used = n - removed.len();
        let (sigma, sigma_estimate) = sigma_for(n_used, res.ss_w, opts);
        let weak = check_degenerate(&sol, sigma, opts)?;
        let outlier: Vec<bool> = flagged.iter().zip(&active).map(|(f, a)| !a || *f).collect();
        let (ss, max_r, residuals) = (res.ss, res.max, res.r);
        let rot_cov = match sol.rotation_normal().try_inverse() {
            Some(inv) => inv * (sigma * sigma),
            None => {
                return Err(FitError::Degenerate {
                    reason: "the rotation is undetermined".into(),
                });
            }
        };
        let transform = transform_from_parts(&sol.r, &sol.t);
        let mut fit = RigidFit {
            transform,
            residuals,
            outlier,
            removed,
            n_used,
            rms_mm: (ss / n_used as f64).sqrt(),
            max_residual_mm: max_r,
            sigma_mm: sigma,
            sigma_estimate_mm: sigma_estimate,
            sigma_estimated: opts.sigma_mm.is_none(),
            dof: 3 * n_used - 6,
            covariance: Matrix6::zeros(),
            centroid: sol.centroid,
            rotation_covariance: rot_cov,
            centroid_covariance: Matrix3::identity() * (sigma * sigma / sol.w),
            weak_rotation_sd_deg: weak,
        };
        fit.covariance = fit.covariance_about(&sol.t);
        Ok(fit)
    }
}

/// Residual distances of all pairs against a solution, with Σ w r², Σ r² and the largest
/// residual over the active pairs: one pass (shifted coordinates).
#[derive(Debug, Clone)]
struct Residuals {
    r: Vec<f64>,
    ss_w: f64,
    ss: f64,
    max: f64,
    /// Per pair: w·r²·k > 1 (the plain χ² test with k = 1/(σ²·χ²_crit)), when k was given.
    flags: Option<Vec<bool>>,
}

/// The squared residual |R·p + t − q|² of a pair under a solution, written out in scalars
/// so the hot loop stays in registers. On unshifted coordinates: at tracker scale (10⁴ mm)
/// its rounding is about 10⁻¹² mm, and shifting would cost six subtractions per pair.
#[derive(Debug, Clone, Copy)]
struct Residual {
    t: Vector3<f64>,
    m: [[f64; 3]; 3],
}

impl Residual {
    fn new(sol: &Solution) -> Self {
        let r = sol.r;
        Self {
            t: sol.t,
            m: std::array::from_fn(|i| std::array::from_fn(|j| r[(i, j)])),
        }
    }

    #[inline(always)]
    fn sq(&self, p: &Vector3<f64>, q: &Vector3<f64>) -> f64 {
        let (m, t) = (&self.m, &self.t);
        let dx = m[0][0] * p.x + m[0][1] * p.y + m[0][2] * p.z + t.x - q.x;
        let dy = m[1][0] * p.x + m[1][1] * p.y + m[1][2] * p.z + t.y - q.y;
        let dz = m[2][0] * p.x + m[2][1] * p.y + m[2][2] * p.z + t.z - q.z;
        dx * dx + dy * dy + dz * dz
    }
}

/// Partial sums of the residual pass over one chunk, in four lanes: Σ r², Σ w r², max r².
#[derive(Debug, Clone, Copy, Default)]
struct Lanes {
    s: [f64; 4],
    sw: [f64; 4],
    mx: [f64; 4],
}

/// One chunk of the residual pass over active pairs: residuals into `r`, test flags
/// (w·r²·k > 1) into `flags` when testing with `outlier_k` = k. Groups of four pairs: their squared residuals,
/// sums, square roots and flags are computed together, so the data are read once and the
/// lanes stay independent.
fn residual_chunk(
    one: &Residual,
    from: &[Vector3<f64>],
    to: &[Vector3<f64>],
    weights: Option<&[f64]>,
    r: &mut [f64],
    flags: &mut [bool],
    outlier_k: Option<f64>,
) -> Lanes {
    let mut l = Lanes::default();
    let (fc, tc, mut rc) = (
        from.chunks_exact(4),
        to.chunks_exact(4),
        r.chunks_exact_mut(4),
    );
    let rest = fc.remainder().iter().zip(tc.remainder());
    let mut fl = flags.chunks_exact_mut(4);
    let quad = |pc: &[Vector3<f64>], qc: &[Vector3<f64>]| {
        [
            one.sq(&pc[0], &qc[0]),
            one.sq(&pc[1], &qc[1]),
            one.sq(&pc[2], &qc[2]),
            one.sq(&pc[3], &qc[3]),
        ]
    };
    let w_all: &[f64] = weights.unwrap_or(&[]);
    let mut wc = w_all.chunks_exact(4);
    for (pc, qc) in fc.zip(tc) {
        let d2 = quad(pc, qc);
        let w = match wc.next() {
            Some(w) => [w[0], w[1], w[2], w[3]],
            None => [1.0; 4],
        };
        for i in 0..4 {
            l.s[i] += d2[i];
            l.sw[i] += w[i] * d2[i];
            // Residuals are finite here: a plain compare is enough.
            l.mx[i] = if d2[i] > l.mx[i] { d2[i] } else { l.mx[i] };
        }
        if let Some(ro) = rc.next() {
            for i in 0..4 {
                ro[i] = d2[i].sqrt();
            }
        }
        if let Some(k) = outlier_k
            && let Some(fo) = fl.next()
        {
            for i in 0..4 {
                fo[i] = w[i] * d2[i] * k > 1.0;
            }
        }
    }
    let tail = r.len() - r.len() % 4;
    let wrest = wc.remainder();
    for (j, (p, q)) in rest.enumerate() {
        let v = one.sq(p, q);
        let w = wrest.get(j).copied().unwrap_or(1.0);
        l.s[0] += v;
        l.sw[0] += w * v;
        l.mx[0] = if v > l.mx[0] { v } else { l.mx[0] };
        r[tail + j] = v.sqrt();
        if let Some(k) = outlier_k {
            flags[tail + j] = w * v * k > 1.0;
        }
    }
    l
}

fn residuals_of(
    from: &[Vector3<f64>],
    to: &[Vector3<f64>],
    weights: Option<&[f64]>,
    active: &[bool],
    all_active: bool,
    sol: &Solution,
    test_k: Option<f64>,
) -> Residuals {
    let n = from.len();
    let k = test_k.unwrap_or(0.0);
    let test = test_k.is_some();
    let one = Residual::new(sol);
    let mut flags = vec![false; if test { n } else { 0 }];
    let mut r: Vec<f64> = vec![0.0; n];
    let (mut ss_w, mut ss, mut max) = (0.0, 0.0, 0.0f64);
    if all_active {
        // Per chunk (in parallel from PARALLEL_MIN pairs), partial sums added in chunk
        // order: the same result on any number of threads.
        let job = |(i, ((f, t), (rc, fc))): (usize, (Pts<'_>, Outs<'_>))| {
            let w = weights.map(|w| &w[i * CHUNK..i * CHUNK + f.len()]);
            residual_chunk(&one, f, t, w, rc, fc, test_k)
        };
        // Without the test the flag chunks are empty slices.
        let parts: Vec<Lanes> = if n >= PARALLEL_MIN {
            let fl: Vec<&mut [bool]> = if test {
                flags.par_chunks_mut(CHUNK).collect()
            } else {
                (0..n.div_ceil(CHUNK))
                    .map(|_| <&mut [bool]>::default())
                    .collect()
            };
            from.par_chunks(CHUNK)
                .zip(to.par_chunks(CHUNK))
                .zip(r.par_chunks_mut(CHUNK).zip(fl))
                .enumerate()
                .rev()
                .map(job)
                .collect()
        } else {
            let fl: Vec<&mut [bool]> = if test {
                flags.chunks_mut(CHUNK).collect()
            } else {
                (0..n.div_ceil(CHUNK))
                    .map(|_| <&mut [bool]>::default())
                    .collect()
            };
            from.chunks(CHUNK)
                .zip(to.chunks(CHUNK))
                .zip(r.chunks_mut(CHUNK).zip(fl))
                .enumerate()
                .rev()
                .map(job)
                .collect()
        };
        // The chunks ran last first (see above); their sums are added first to last.
        let mut mx = 0.0f64;
        for l in parts.iter().rev() {
            ss += l.s.iter().sum::<f64>();
            ss_w += l.sw.iter().sum::<f64>();
            mx = l.mx.iter().fold(mx, |a, b| a.max(*b));
        }
        max = mx;
    } else {
        for (i, (p, q)) in from.iter().zip(to).enumerate() {
            let d2 = one.sq(p, q);
            let w = weights.map_or(1.0, |w| w[i]);
            if active[i] {
                ss += d2;
                ss_w += w * d2;
                max = max.max(d2);
                if let Some(f) = flags.get_mut(i) {
                    *f = w * d2 * k > 1.0;
                }
            }
            r[i] = d2.sqrt();
        }
    }
    Residuals {
        r,
        ss_w,
        ss,
        max: max.sqrt(),
        flags: test_k.map(|_| flags),
    }
}

/// Residuals and outlier test of the active pairs under `sol`.
struct Tested {
    res: Residuals,
    /// Active pairs that fail the test.
    flagged: Vec<bool>,
    /// The worst failing pair (leave-one-out range only).
    worst: Option<usize>,
}

/// Residuals and the outlier test in as few passes as possible: above [`LOO_MAX`] the
/// plain test's threshold is known before the residual pass (σ given, or estimated from
/// the accumulated sums) and is applied in it; otherwise leave-one-out.
fn test_pairs(
    from: &[Vector3<f64>],
    to: &[Vector3<f64>],
    weights: Option<&[f64]>,
    active: &[bool],
    pr: &Problem,
    sol: &Solution,
    opts: &FitOptions,
) -> Tested {
    let n = from.len();
    let n_act = active.iter().filter(|&&a| a).count();
    let all_active = n_act == n;
    if n_act > LOO_MAX {
        let chi = stats::chi2_quantile(3.0, 1.0 - opts.outlier_alpha / n_act as f64);
        let dof = (3 * n_act - 6) as f64;
        let s2 = match opts.sigma_mm {
            Some(s) => Some(s * s),
            // The sums' RSS is reliable unless the data are (nearly) exact.
            None => (sol.rss > 1e3 * sol.rss_noise).then(|| sol.rss / dof),
        };
        let mut res = residuals_of(
            from,
            to,
            weights,
            active,
            all_active,
            sol,
            s2.map(|s2| 1.0 / (s2 * chi)),
        );
        let flagged = match res.flags.take() {
            Some(f) => f,
            None => {
                let s2 = res.ss_w / dof;
                (0..n)
                    .map(|i| {
                        active[i]
                            && s2 > 0.0
                            && weights.map_or(1.0, |w| w[i]) * res.r[i] * res.r[i] > s2 * chi
                    })
                    .collect()
            }
        };
        return Tested {
            res,
            flagged,
            worst: None,
        };
    }
    let res = residuals_of(from, to, weights, active, all_active, sol, None);
    let exceed = outlier_exceedance(from, to, weights, active, pr, &res, opts);
    let flagged: Vec<bool> = exceed
        .iter()
        .zip(active)
        .map(|(e, a)| *a && *e > 1.0)
        .collect();
    let worst = (0..n)
        .filter(|&i| active[i])
        .max_by(|&a, &b| exceed[a].total_cmp(&exceed[b]))
        .filter(|&k| exceed[k] > 1.0);
    Tested {
        res,
        flagged,
        worst,
    }
}

/// (σ used, raw estimate) for `n_act` active pairs with weighted residual sum `ss_w`.
fn sigma_for(n_act: usize, ss_w: f64, opts: &FitOptions) -> (f64, Option<f64>) {
    let dof = (3 * n_act).saturating_sub(6);
    let est = (dof > 0).then(|| (ss_w / dof as f64).sqrt());
    match opts.sigma_mm {
        Some(s) => (s, est),
        None => (est.unwrap_or(0.0).max(opts.min_sigma_mm), est),
    }
}

/// Refuse when the rotation about the weakest axis is too uncertain; else its sd (deg).
fn check_degenerate(sol: &Solution, sigma: f64, opts: &FitOptions) -> Result<f64, FitError> {
    let (mu, axis) = sol.weakest_axis();
    let sd_deg = if mu > 0.0 {
        (sigma / mu.sqrt()).to_degrees()
    } else {
        f64::INFINITY
    };
    if sd_deg > opts.max_rotation_sd_deg {
        let spread = (mu.max(0.0) / sol.w).sqrt();
        return Err(FitError::Degenerate {
            reason: format!(
                "the points are (nearly) collinear: rotation about axis [{:.3}, {:.3}, {:.3}] is determined only to ±{:.3}° (limit {}°, σ {} mm, rms spread about that axis {:.3} mm)",
                axis.x,
                axis.y,
                axis.z,
                sd_deg,
                opts.max_rotation_sd_deg,
                fmt_g(sigma),
                spread
            ),
        });
    }
    Ok(sd_deg)
}

/// A short rendering of a small positive number.
fn fmt_g(v: f64) -> String {
    if v >= 0.01 {
        format!("{v:.3}")
    } else {
        format!("{v:.2e}")
    }
}

/// Per pair: test statistic over its critical value (> 1 fails); 0 for inactive pairs or
/// pairs that cannot be tested. `res` are the residuals under `sol`.
fn outlier_exceedance(
    from: &[Vector3<f64>],
    to: &[Vector3<f64>],
    weights: Option<&[f64]>,
    active: &[bool],
    pr: &Problem,
    res: &Residuals,
    opts: &FitOptions,
) -> Vec<f64> {
    let n = from.len();
    let n_act = active.iter().filter(|&&a| a).count();
    let mut out = vec![0.0; n];
    let p_level = 1.0 - opts.outlier_alpha / n_act.max(1) as f64;
    let w_of = |i: usize| weights.map_or(1.0, |w| w[i]);
    let chi = stats::chi2_quantile(3.0, p_level);
    if !(4..=LOO_MAX).contains(&n_act) {
        // Plain residual test (a single pair cannot move a large fit; with 3 pairs and an
        // estimated σ nothing is testable).
        let sigma = match opts.sigma_mm {
            Some(s) => s,
            None if n_act >= 4 => sigma_for(n_act, res.ss_w, opts).1.unwrap_or(0.0),
            None => return out,
        };
        if sigma <= 0.0 {
            return out;
        }
        let k = 1.0 / (sigma * sigma * chi);
        match weights {
            None => {
                for ((o, r), a) in out.iter_mut().zip(&res.r).zip(active) {
                    *o = if *a { r * r * k } else { 0.0 };
                }
            }
            Some(ws) => {
                for (((o, r), a), w) in out.iter_mut().zip(&res.r).zip(active).zip(ws) {
                    *o = if *a { w * r * r * k } else { 0.0 };
                }
            }
        }
        return out;
    }
    let nu = 3 * (n_act - 1) - 6;
    let fcrit = stats::f_quantile(3.0, nu as f64, p_level);
    for i in 0..n {
        if !active[i] {
            continue;
        }
        let wi = w_of(i);
        let sub = pr.without(&from[i], &to[i], wi);
        let Ok(s) = sub.solve() else { continue };
        let Some(ninv) = s.rotation_normal().try_inverse() else {
            continue;
        };
        let e = to[i] - s.apply(&from[i]);
        let b = skew(&(s.apply(&from[i]) - s.centroid));
        // V/σ²: the pair's own noise plus the prediction's (TRE of the fit without it).
        let v = Matrix3::identity() * (1.0 / wi + 1.0 / s.w) + b * ninv * b.transpose();
        let Some(vinv) = v.try_inverse() else {
            continue;
        };
        let q = (e.transpose() * vinv * e)[0];
        out[i] = match opts.sigma_mm {
            Some(sig) => q / (sig * sig) / chi,
            None => {
                let s2 = (s.rss / nu as f64).max(s.rss_noise);
                if s2 > 0.0 { q / s2 / 3.0 / fcrit } else { 0.0 }
            }
        };
    }
    out
}

/// The paper's plain fit (eq. 6–21): unweighted centroids, R = V·Uᵀ from the SVD of the
/// cross-covariance, no reflection guard, no outlier handling, no uncertainty. Kept for
/// comparison studies only; `rotation` may be a reflection (det −1).
#[derive(Debug, Clone, PartialEq)]
pub struct PaperFit {
    /// R = V·Uᵀ (possibly improper).
    pub rotation: Matrix3<f64>,
    /// t = c_to − R·c_from.
    pub translation: Vector3<f64>,
    /// |R·from_i + t − to_i| per pair, mm.
    pub residuals: Vec<f64>,
    /// RMS residual, mm.
    pub rms_mm: f64,
}

impl PaperFit {
    /// Whether `rotation` is a proper rotation (det > 0).
    pub fn is_proper(&self) -> bool {
        self.rotation.determinant() > 0.0
    }
}

/// The paper's method verbatim (see [`PaperFit`]). Refuses only what it cannot compute:
/// fewer than 3 pairs, different lengths, non-finite values.
pub fn rigid_fit_paper(from: &[Vector3<f64>], to: &[Vector3<f64>]) -> Result<PaperFit, FitError> {
    let pr = check_inputs(from, to, None)?;
    let m = &pr.m;
    let sp = Vector3::from(m.sp);
    let cq = Vector3::from(m.sq) / m.w;
    let cp = sp / m.w;
    let h = Matrix3::from_row_slice(&m.spq) - sp * cq.transpose();
    let svd = h.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(FitError::Degenerate {
            reason: "the SVD of the cross-covariance failed".into(),
        });
    };
    let rotation = v_t.transpose() * u.transpose();
    let translation = (pr.q0 + cq) - rotation * (pr.p0 + cp);
    let residuals: Vec<f64> = from
        .iter()
        .zip(to)
        .map(|(p, q)| (rotation * p + translation - q).norm())
        .collect();
    let rms_mm = (residuals.iter().map(|r| r * r).sum::<f64>() / residuals.len() as f64).sqrt();
    Ok(PaperFit {
        rotation,
        translation,
        residuals,
        rms_mm,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::horn::rigid_fit_horn;
    use nalgebra::{Cholesky, Point3, UnitQuaternion};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    fn rng(seed: u64) -> ChaCha8Rng {
        ChaCha8Rng::seed_from_u64(seed)
    }

    fn random_transform(r: &mut ChaCha8Rng, angle: f64, offset: f64) -> Transform {
        let axis = Vector3::<f64>::new(r.random(), r.random(), r.random()) - Vector3::repeat(0.5);
        let rot = UnitQuaternion::from_scaled_axis(axis.normalize() * angle);
        let t = Vector3::new(r.random(), r.random(), r.random()) * offset;
        Transform::from_parts(t.into(), rot)
    }

    fn cloud(r: &mut ChaCha8Rng, n: usize, spread: f64, centre: Vector3<f64>) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|_| {
                centre
                    + Vector3::<f64>::new(r.random(), r.random(), r.random())
                        .map(|v| (v - 0.5) * spread)
            })
            .collect()
    }

    fn apply(t: &Transform, p: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
        p.iter().map(|v| (t * Point3::from(*v)).coords).collect()
    }

    fn max_point_error(a: &Transform, b: &Transform, pts: &[Vector3<f64>]) -> f64 {
        pts.iter()
            .map(|p| (a * Point3::from(*p) - b * Point3::from(*p)).norm())
            .fold(0.0, f64::max)
    }

    fn noisy(r: &mut ChaCha8Rng, p: &[Vector3<f64>], sigma: f64) -> Vec<Vector3<f64>> {
        let nd = Normal::new(0.0, sigma).unwrap();
        p.iter()
            .map(|v| v + Vector3::new(nd.sample(r), nd.sample(r), nd.sample(r)))
            .collect()
    }

    /// A large weighted problem above [`PARALLEL_MIN`], not a whole number of chunks.
    fn large_problem(seed: u64) -> (Vec<Vector3<f64>>, Vec<Vector3<f64>>, Vec<f64>) {
        let mut r = rng(seed);
        let n = PARALLEL_MIN + 3 * CHUNK + 7;
        let truth = random_transform(&mut r, 1.1, 9000.0);
        let from = cloud(&mut r, n, 3000.0, Vector3::new(1500.0, 0.0, 400.0));
        let w: Vec<f64> = (0..n).map(|_| r.random_range(0.5..2.0)).collect();
        // The model's noise: sd σ/√w per coordinate, σ = 0.02 mm.
        let nd = Normal::new(0.0, 0.02).unwrap();
        let to = apply(&truth, &from)
            .iter()
            .zip(&w)
            .map(|(q, w)| {
                q + Vector3::new(nd.sample(&mut r), nd.sample(&mut r), nd.sample(&mut r)) / w.sqrt()
            })
            .collect();
        (from, to, w)
    }

    fn on_threads(threads: usize, f: impl FnOnce() -> RigidFit + Send) -> RigidFit {
        rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap()
            .install(f)
    }

    /// The fit computed the plain way (centroids first, then the centred cross-covariance,
    /// then every residual, one pair at a time, no shifting or chunking): the method before
    /// the chunked passes.
    fn plain_fit(from: &[Vector3<f64>], to: &[Vector3<f64>], w: &[f64]) -> (Transform, Vec<f64>) {
        let sw: f64 = w.iter().sum();
        let cp = from
            .iter()
            .zip(w)
            .map(|(p, w)| p * *w)
            .sum::<Vector3<f64>>()
            / sw;
        let cq = to.iter().zip(w).map(|(q, w)| q * *w).sum::<Vector3<f64>>() / sw;
        let h = from
            .iter()
            .zip(to)
            .zip(w)
            .map(|((p, q), w)| (p - cp) * (q - cq).transpose() * *w)
            .sum::<Matrix3<f64>>();
        let r = kabsch_rotation(&h).unwrap();
        let t = cq - r * cp;
        let res = from
            .iter()
            .zip(to)
            .map(|(p, q)| (r * p + t - q).norm())
            .collect();
        (transform_from_parts(&r, &t), res)
    }

    #[test]
    fn serial_parallel_and_plain_fits_agree() {
        let (from, to, w) = large_problem(21);
        for robust in [false, true] {
            let opts = FitOptions {
                robust,
                ..FitOptions::default()
            };
            let serial = on_threads(1, || rigid_fit(&from, &to, Some(&w), &opts).unwrap());
            let parallel = on_threads(2, || rigid_fit(&from, &to, Some(&w), &opts).unwrap());
            // Partial sums per chunk, added in chunk order: identical on any thread count.
            assert_eq!(serial, parallel);
            let (plain_t, plain_r) = plain_fit(&from, &to, &w);
            let d = max_point_error(&serial.transform, &plain_t, &from);
            assert!(d < 1e-9, "transform differs from the plain fit by {d:e} mm");
            let dr = serial
                .residuals
                .iter()
                .zip(&plain_r)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f64::max);
            assert!(dr < 1e-9, "residuals differ by {dr:e} mm");
            assert!(serial.removed.is_empty());
        }
    }

    #[test]
    fn chunked_passes_equal_one_pass_over_all_pairs() {
        let (from, to, w) = large_problem(22);
        let (p0, q0) = (from[0], to[0]);
        // The whole input as one chunk is the single pass the fit made before chunking.
        let (one, wmin_one) = Acc::of_chunk(&from, &to, Some(&w), p0, q0);
        let (all, wmin_all) = Acc::of_all(&from, &to, Some(&w), p0, q0);
        assert_eq!(wmin_one, wmin_all);
        let (a, b) = (one, all);
        let pairs = [(a.w, b.w), (a.sqq, b.sqq)]
            .into_iter()
            .chain(a.sp.iter().copied().zip(b.sp.iter().copied()))
            .chain(a.spq.iter().copied().zip(b.spq.iter().copied()))
            .chain(a.spp.iter().copied().zip(b.spp.iter().copied()));
        for (x, y) in pairs {
            // Summation order only: a few ulps of the largest term.
            assert!((x - y).abs() <= 1e-12 * x.abs().max(1.0), "{x} vs {y}");
        }
        let pr = check_inputs(&from, &to, Some(&w)).unwrap();
        let sol = pr.solve().unwrap();
        let active = vec![true; from.len()];
        // A fair share of the pairs flagged: w·r²·k > 1 with E[w·r²] = 3σ².
        let k = 1.0 / (3.0 * 0.02 * 0.02);
        let res = residuals_of(&from, &to, Some(&w), &active, true, &sol, Some(k));
        let mut r1 = vec![0.0; from.len()];
        let mut f1 = vec![false; from.len()];
        let one = Residual::new(&sol);
        let l = residual_chunk(&one, &from, &to, Some(&w), &mut r1, &mut f1, Some(k));
        assert_eq!(res.r, r1);
        assert_eq!(res.flags.as_deref(), Some(&f1[..]));
        let flagged = f1.iter().filter(|&&f| f).count();
        assert!(
            flagged > from.len() / 10 && flagged < from.len() / 2,
            "{flagged}"
        );
        let ss: f64 = l.s.iter().sum();
        assert!((res.ss - ss).abs() < 1e-12 * ss);
        // The serial path over the same pairs (no chunking at all) gives the same residuals.
        let some_inactive: Vec<bool> = (0..from.len()).map(|i| i != 5).collect();
        let res2 = residuals_of(&from, &to, Some(&w), &some_inactive, false, &sol, Some(k));
        assert_eq!(res.r, res2.r);
    }

    #[test]
    fn blocked_sums_equal_pair_by_pair_sums_at_every_length() {
        // Partial blocks and odd lengths: the padding of a block must add exactly 0.
        let (from, to, w) = large_problem(23);
        for n in [
            1,
            2,
            3,
            BLOCK - 1,
            BLOCK,
            BLOCK + 1,
            3 * BLOCK + 5,
            CHUNK + 3,
        ] {
            let (f, t, w) = (&from[..n], &to[..n], &w[..n]);
            let (p0, q0) = (f[0], t[0]);
            let mut one = Moments::default();
            for ((p, q), w) in f.iter().zip(t).zip(w) {
                one.add(Problem::arr(p - p0), Problem::arr(q - q0), *w);
            }
            let wmin_one = w.iter().copied().fold(f64::INFINITY, f64::min);
            for (weights, m1, wm1) in [
                (Some(w), one, wmin_one),
                (
                    None,
                    {
                        let mut m = Moments::default();
                        for (p, q) in f.iter().zip(t) {
                            m.add(Problem::arr(p - p0), Problem::arr(q - q0), 1.0);
                        }
                        m
                    },
                    1.0,
                ),
            ] {
                let (m, wmin) = Acc::of_chunk(f, t, weights, p0, q0);
                assert_eq!(wmin, wm1, "n = {n}");
                let pairs = [(m.w, m1.w), (m.sqq, m1.sqq)]
                    .into_iter()
                    .chain(m.sp.iter().copied().zip(m1.sp.iter().copied()))
                    .chain(m.sq.iter().copied().zip(m1.sq.iter().copied()))
                    .chain(m.spq.iter().copied().zip(m1.spq.iter().copied()))
                    .chain(m.spp.iter().copied().zip(m1.spp.iter().copied()));
                for (x, y) in pairs {
                    // Summation order only; the scale is the largest sum of its kind.
                    let scale = (n as f64) * 1e7;
                    assert!((x - y).abs() <= 1e-13 * scale, "n = {n}: {x} vs {y}");
                }
            }
        }
    }

    /// Six reference holes on a wing-panel-sized part, base coordinates (mm).
    fn holes() -> Vec<Vector3<f64>> {
        vec![
            Vector3::new(1800.0, -900.0, 400.0),
            Vector3::new(2600.0, -850.0, 430.0),
            Vector3::new(3300.0, -700.0, 480.0),
            Vector3::new(1850.0, 800.0, 420.0),
            Vector3::new(2650.0, 900.0, 450.0),
            Vector3::new(3350.0, 750.0, 500.0),
        ]
    }

    #[test]
    fn exact_on_noise_free_data_at_tracker_scale() {
        let mut r = rng(1);
        for trial in 0..20 {
            let truth = random_transform(&mut r, 3.0, 2e4);
            let n = 3 + trial % 10;
            let from = cloud(&mut r, n, 3000.0, Vector3::new(9000.0, -12000.0, 4000.0));
            let to = apply(&truth, &from);
            let w: Vec<f64> = (0..n).map(|_| r.random_range(0.2..5.0)).collect();
            let fit = rigid_fit(&from, &to, Some(&w), &FitOptions::default()).unwrap();
            assert!(
                fit.max_residual_mm <= 1e-9,
                "trial {trial}: {}",
                fit.max_residual_mm
            );
            assert!(max_point_error(&fit.transform, &truth, &from) <= 1e-9);
            assert!(fit.outlier.iter().all(|o| !o));
            assert!(fit.removed.is_empty());
        }
    }

    #[test]
    fn coplanar_and_mirrored_input_give_a_proper_rotation() {
        let mut r = rng(2);
        // Coplanar (all holes in one plane): exact and proper.
        let mut from = cloud(&mut r, 8, 2000.0, Vector3::new(2000.0, 0.0, 0.0));
        for p in &mut from {
            p.z = 450.0;
        }
        let truth = random_transform(&mut r, 0.5, 100.0);
        let to = apply(&truth, &from);
        let fit = rigid_fit(&from, &to, None, &FitOptions::default()).unwrap();
        assert!(fit.max_residual_mm <= 1e-9, "{}", fit.max_residual_mm);
        let rm = fit.transform.rotation.to_rotation_matrix();
        assert!((rm.matrix().determinant() - 1.0).abs() < 1e-12);

        // Mirrored: the best proper rotation, which Horn's method also finds; the paper's
        // R = V·Uᵀ returns the reflection.
        let from = cloud(&mut r, 7, 1500.0, Vector3::zeros());
        let to: Vec<_> = from.iter().map(|p| Vector3::new(p.x, p.y, -p.z)).collect();
        let opts = FitOptions {
            sigma_mm: Some(1.0),
            ..FitOptions::default()
        };
        let fit = rigid_fit(&from, &to, None, &opts).unwrap();
        let horn = rigid_fit_horn(&from, &to, None).unwrap();
        assert!(max_point_error(&fit.transform, &horn, &from) < 1e-9);
        let paper = rigid_fit_paper(&from, &to).unwrap();
        assert!(!paper.is_proper());
        assert!(paper.rms_mm < 1e-9, "the reflection fits exactly");
        assert!(fit.rms_mm > 1.0, "no rotation fits a mirror image");
    }

    #[test]
    fn equals_horn_on_noisy_weighted_data() {
        let mut r = rng(3);
        for _ in 0..20 {
            let truth = random_transform(&mut r, 1.0, 5000.0);
            let from = cloud(&mut r, 9, 2000.0, Vector3::new(5000.0, 3000.0, 1000.0));
            let to = noisy(&mut r, &apply(&truth, &from), 0.5);
            let w: Vec<f64> = (0..9).map(|_| r.random_range(0.1..3.0)).collect();
            let fit = rigid_fit(&from, &to, Some(&w), &FitOptions::default()).unwrap();
            let horn = rigid_fit_horn(&from, &to, Some(&w)).unwrap();
            assert!(max_point_error(&fit.transform, &horn, &from) < 1e-9);
        }
    }

    #[test]
    fn paper_variant_matches_on_ordinary_data() {
        let mut r = rng(4);
        let truth = random_transform(&mut r, 0.2, 50.0);
        let from = holes();
        let to = noisy(&mut r, &apply(&truth, &from), 0.02);
        let fit = rigid_fit(&from, &to, None, &FitOptions::default()).unwrap();
        let paper = rigid_fit_paper(&from, &to).unwrap();
        assert!(paper.is_proper());
        let rm = fit.transform.rotation.to_rotation_matrix();
        assert!((rm.matrix() - paper.rotation).abs().max() < 1e-12);
        assert!((fit.rms_mm - paper.rms_mm).abs() < 1e-9);
    }

    #[test]
    fn refusals() {
        let o = FitOptions::default();
        let from = holes();
        let to = from.clone();
        let e = rigid_fit(&from[..2], &to[..2], None, &o).unwrap_err();
        assert_eq!(e, FitError::TooFewPairs { n: 2, min: 3 });
        assert!(matches!(
            rigid_fit(&from, &to[..5], None, &o),
            Err(FitError::LengthMismatch { a: 6, b: 5 })
        ));
        for bad in [f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut t = to.clone();
            t[3].y = bad;
            assert_eq!(
                rigid_fit(&from, &t, None, &o).unwrap_err(),
                FitError::NonFinite { index: 3 }
            );
            let mut f = from.clone();
            f[0].x = bad;
            assert_eq!(
                rigid_fit(&f, &to, None, &o).unwrap_err(),
                FitError::NonFinite { index: 0 }
            );
        }
        for bad in [0.0, -1.0, f64::NAN] {
            let w = [1.0, 1.0, bad, 1.0, 1.0, 1.0];
            assert!(matches!(
                rigid_fit(&from, &to, Some(&w), &o),
                Err(FitError::BadWeight { index: 2, .. })
            ));
        }
        // Units: TO in metres, or in inches.
        for (scale, hint) in [(1e-3, "mm vs m"), (1.0 / 25.4, "mm vs inch")] {
            let t: Vec<_> = to.iter().map(|p| p * scale).collect();
            let e = rigid_fit(&from, &t, None, &o).unwrap_err();
            assert!(matches!(e, FitError::UnitsMismatch { .. }), "{e}");
            assert!(e.to_string().contains(hint), "{e}");
        }
        // All points identical.
        let same = vec![Vector3::new(1.0, 2.0, 3.0); 4];
        assert!(matches!(
            rigid_fit(&same, &same, None, &o),
            Err(FitError::Degenerate { .. })
        ));
    }

    #[test]
    fn collinear_refused_by_rotation_uncertainty() {
        let mut r = rng(5);
        let truth = random_transform(&mut r, 0.1, 10.0);
        let line = |off: f64| -> Vec<Vector3<f64>> {
            (0..6)
                .map(|i| {
                    let s = i as f64 * 300.0;
                    Vector3::new(
                        1000.0 + s,
                        200.0 + 0.5 * s,
                        400.0 + if i == 2 { off } else { 0.0 },
                    )
                })
                .collect()
        };
        let sigma = 0.02;
        let opts = FitOptions {
            sigma_mm: Some(sigma),
            ..FitOptions::default()
        };
        // Exactly collinear, and 0.5 mm off the line over 1.5 m: the rotation about the line
        // would be known only to ~σ/(0.5 mm·√(5/6)) ≈ 2.5°.
        for off in [0.0, 0.5] {
            let from = line(off);
            let to = noisy(&mut r, &apply(&truth, &from), sigma);
            let e = rigid_fit(&from, &to, None, &opts).unwrap_err();
            let FitError::Degenerate { reason } = &e else {
                panic!("{e}")
            };
            assert!(reason.contains("collinear"), "{reason}");
        }
        // 100 mm off the line: rotation about it known to ~0.01°, accepted.
        let from = line(100.0);
        let to = noisy(&mut r, &apply(&truth, &from), sigma);
        let fit = rigid_fit(&from, &to, None, &opts).unwrap();
        assert!(fit.weak_rotation_sd_deg < 0.05 && fit.weak_rotation_sd_deg > 0.001);
        // Without a σ the floor decides for noise-free collinear data as well.
        let from = line(0.0);
        let to = apply(&truth, &from);
        assert!(matches!(
            rigid_fit(&from, &to, None, &FitOptions::default()),
            Err(FitError::Degenerate { .. })
        ));
    }

    fn robust_case(seed: u64, sigma_known: bool) {
        let sigma = 0.02;
        let mut r = rng(seed);
        let truth = random_transform(&mut r, 0.003, 4.0);
        let from = holes();
        let mut to = noisy(&mut r, &apply(&truth, &from), sigma);
        let bad = (seed % 6) as usize;
        let dir = Vector3::<f64>::new(r.random(), r.random(), r.random()) - Vector3::repeat(0.5);
        to[bad] += dir.normalize() * 2.0;
        let opts = FitOptions {
            sigma_mm: sigma_known.then_some(sigma),
            ..FitOptions::default()
        };
        let plain = rigid_fit(&from, &to, None, &opts).unwrap();
        assert!(plain.outlier[bad], "seed {seed}: {:?}", plain.residuals);
        if !sigma_known {
            // Leave-one-out flags only the bad hole even though it drags the fit.
            let flagged: Vec<usize> = (0..6).filter(|&i| plain.outlier[i]).collect();
            assert_eq!(flagged, vec![bad], "seed {seed}");
        }
        let fit = rigid_fit(
            &from,
            &to,
            None,
            &FitOptions {
                robust: true,
                ..opts
            },
        )
        .unwrap();
        assert_eq!(fit.removed, vec![bad], "seed {seed}");
        let flagged: Vec<usize> = (0..6).filter(|&i| fit.outlier[i]).collect();
        assert_eq!(flagged, vec![bad]);
        assert_eq!(fit.n_used, 5);
        assert!(fit.residuals[bad] > 1.5);
        // The cleaned fit is as good as the noise allows (5 sd at the holes).
        for p in &from {
            let err = (fit.transform * Point3::from(*p) - truth * Point3::from(*p)).norm();
            assert!(err < 5.0 * sigma, "seed {seed}: {err}");
        }
        assert!(plain.rms_mm > 10.0 * fit.rms_mm);
    }

    #[test]
    fn one_of_six_holes_2mm_off_is_flagged_and_removed() {
        for seed in 0..12 {
            robust_case(seed, seed % 2 == 0);
        }
    }

    #[test]
    fn clean_data_raises_few_false_alarms() {
        // α = 1 % per fit: over 200 clean fits expect ~2 flagged fits; allow 8.
        let mut alarms = 0;
        let mut r = rng(6);
        for k in 0..200 {
            let truth = random_transform(&mut r, 0.003, 4.0);
            let to = noisy(&mut r, &apply(&truth, &holes()), 0.02);
            let opts = FitOptions {
                sigma_mm: (k % 2 == 0).then_some(0.02),
                ..FitOptions::default()
            };
            let fit = rigid_fit(&holes(), &to, None, &opts).unwrap();
            alarms += usize::from(fit.outlier.iter().any(|&o| o));
        }
        assert!(alarms <= 8, "{alarms} false alarms");
        assert!(
            alarms >= 1 || cfg!(miri),
            "a test that never fires is suspicious"
        );
    }

    #[test]
    fn too_many_outliers_refused() {
        let mut r = rng(7);
        let from = holes();
        let mut to = noisy(&mut r, &from, 0.02);
        to[0] += Vector3::new(5.0, 0.0, 0.0);
        to[2] += Vector3::new(0.0, -7.0, 3.0);
        to[4] += Vector3::new(0.0, 4.0, 9.0);
        let opts = FitOptions {
            sigma_mm: Some(0.02),
            robust: true,
            ..FitOptions::default()
        };
        let e = rigid_fit(&from, &to, None, &opts).unwrap_err();
        assert!(
            matches!(e, FitError::TooManyOutliers { n: 6, max: 2, .. }),
            "{e}"
        );
    }

    #[test]
    fn large_fit_uses_residual_test_and_robust_removal() {
        let mut r = rng(8);
        let n = LOO_MAX + 1000;
        let truth = random_transform(&mut r, 0.01, 5.0);
        let from = cloud(&mut r, n, 2000.0, Vector3::new(2000.0, 0.0, 500.0));
        let mut to = noisy(&mut r, &apply(&truth, &from), 0.02);
        for k in [10, 2000, 5999] {
            to[k] += Vector3::new(0.0, 0.0, 1.0);
        }
        let opts = FitOptions {
            robust: true,
            ..FitOptions::default()
        };
        let fit = rigid_fit(&from, &to, None, &opts).unwrap();
        let mut removed = fit.removed.clone();
        removed.sort_unstable();
        assert_eq!(removed, vec![10, 2000, 5999]);
        // σ̂ from 3·(n − 3) − 6 residual dof has relative sd 1/√(2·dof) (≈ 0.53 % here):
        // within 5 of those.
        let dof = (3 * (n - 3) - 6) as f64;
        let tol = 5.0 * 0.02 / (2.0 * dof).sqrt();
        assert!(
            (fit.sigma_mm - 0.02).abs() < tol,
            "σ̂ {} ± {tol}",
            fit.sigma_mm
        );
    }

    #[test]
    fn radius_95_is_exact_for_isotropic_and_close_otherwise() {
        let s = 0.3;
        let r = radius_95(&(Matrix3::identity() * s * s));
        assert!((r - s * 7.814_727_903_251_178f64.sqrt()).abs() < 1e-9);
        // One dominant axis: r = 1.96 σ.
        let r = radius_95(&Matrix3::from_diagonal(&Vector3::new(4.0, 0.0, 0.0)));
        assert!((r - 2.0 * 1.959_963_984_540_054).abs() < 1e-8);
        // Anisotropic: empirical coverage.
        let cov = Matrix3::from_diagonal(&Vector3::new(1.0, 0.09, 0.01));
        let r95 = radius_95(&cov);
        let mut g = rng(9);
        let nd = Normal::new(0.0, 1.0).unwrap();
        let n = 20_000;
        let inside = (0..n)
            .filter(|_| {
                let e = Vector3::new(
                    nd.sample(&mut g),
                    0.3 * nd.sample(&mut g),
                    0.1 * nd.sample(&mut g),
                );
                e.norm() <= r95
            })
            .count();
        let frac = inside as f64 / n as f64;
        // Binomial sd √(0.95·0.05/n) = 0.0015: the band is 3.9 of those (the radius's
        // true coverage for this covariance is 0.9502 by 10⁶ independent draws).
        assert!((frac - 0.95).abs() < 0.006, "{frac}");
    }

    /// Monte-Carlo: the predicted 6×6 covariance against the empirical one over 4000 fits
    /// of the paper's six holes with known σ. The sampling error of a variance over N
    /// trials is √(2/N) = 2.2 % and of a whitened covariance term 1/√N = 1.6 %, so 10 % is
    /// ≥ 4.5 of those and a real modelling error of 10 % is not hidden.
    #[test]
    fn monte_carlo_covariance_matches_prediction() {
        let sigma = 0.05;
        let trials = 4000;
        let mut r = rng(10);
        let truth = random_transform(&mut r, 0.003, 4.0);
        let from = holes();
        let exact = apply(&truth, &from);
        let opts = FitOptions {
            sigma_mm: Some(sigma),
            ..FitOptions::default()
        };
        let pred = rigid_fit(&from, &exact, None, &opts).unwrap();
        let target = Vector3::new(500.0, 1500.0, 900.0); // far from the holes' centroid
        let target_cov = pred.position_covariance(&target);
        let r95 = pred.predicted_error_95(&target);
        let mut emp = Matrix6::zeros();
        let (mut sq_err, mut inside) = (0.0, 0usize);
        for _ in 0..trials {
            let to = noisy(&mut r, &exact, sigma);
            let fit = rigid_fit(&from, &to, None, &opts).unwrap();
            let drot = (fit.transform.rotation * truth.rotation.inverse()).scaled_axis();
            let dt = fit.transform.translation.vector - truth.translation.vector;
            let d = nalgebra::Vector6::new(drot.x, drot.y, drot.z, dt.x, dt.y, dt.z);
            emp += d * d.transpose();
            let e = (fit.transform * Point3::from(target) - truth * Point3::from(target)).norm();
            sq_err += e * e;
            inside += usize::from(e <= r95);
        }
        emp /= trials as f64;
        let l = Cholesky::new(pred.covariance).unwrap().l();
        let linv = l.try_inverse().unwrap();
        let white = linv * emp * linv.transpose();
        let dev = (white - Matrix6::identity()).abs().max();
        assert!(dev < 0.1, "whitened empirical covariance:\n{white}");
        let ratio = sq_err / trials as f64 / target_cov.trace();
        assert!((ratio - 1.0).abs() < 0.1, "TRE ratio {ratio}");
        let cover = inside as f64 / trials as f64;
        // Binomial sd √(0.95·0.05/4000) = 0.0034: 3.5 of those.
        assert!((cover - 0.95).abs() < 0.012, "95 % radius covers {cover}");
        // The predicted sd is small but not zero for six holes: sanity of scale.
        assert!(pred.predicted_error_sd(&target) > sigma / 3.0);
    }
}
