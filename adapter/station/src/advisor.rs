//! The predicted error of a re-entry compensation at any hole, and the reference-hole
//! advisor: which k of the candidate holes to scan so that the predicted worst-case error
//! over the work holes is smallest. Also the coverage bookkeeping that checks a predicted
//! 95 % error against actual errors.
//!
//! This module computes; it measures, reads and prints nothing, and it never sees the
//! simulated truth.
//!
//! # Error model
//!
//! After a re-entry the correction ΔT is the rigid fit q ≈ ΔT·p through the k scanned
//! reference holes. Each scanned centre q_i is off by e_i: the arm's absolute positioning
//! error at the scan pose (~0.2 mm per axis on an uncalibrated arm, systematic per pose,
//! practically independent between poses a few hundred mm apart) plus the scanner's noise;
//! it is modelled as isotropic with sd σ per coordinate, the same for every hole (so the
//! equal-weight fit is the weighted one). A hole is then drilled at x with error
//!
//! ```text
//! d(x) = r(x) − f(x),   r(x) ~ N(0, Σ_r),   f(x) ~ N(0, TRE(x)),
//! ```
//!
//! r the arm's positioning error at the drilling pose (the part a rigid correction cannot
//! remove) and f the fit's error at x — the target registration error of the fit:
//! with c the centroid of the reference holes and P = Σ (p_i − c)(p_i − c)ᵀ,
//! `TRE(x) = [x − c]× · σ²(tr P·I − P)⁻¹ · [x − c]×ᵀ + σ²/k · I` (the same formula as
//! [`reentry_metrology::geometry::fit::RigidFit::position_covariance`]). The two are independent
//! (different poses), so the predicted covariance is `C(x) = Σ_r + TRE(x)` and the
//! predicted 95 % error is [`radius_95`]`(C(x))`. Σ_r comes from the calibration's own
//! validation (paper eq. 22): the residual vectors of a rigid fit of the validation
//! points ([`positioning_covariance`]) — the arm's error there includes its
//! repeatability and the tracker's noise, and the rigid part (which a re-entry
//! correction absorbs) is removed.
//!
//! # Advisor
//!
//! Objective of a k-subset S: `F(S) = max over work holes x of radius_95(Σ_r + TRE_S(x))`.
//! [`advise`] searches exhaustively when there are at most [`EXHAUSTIVE_MAX`] subsets;
//! otherwise it starts greedily (the two candidates farthest apart, then each time the
//! candidate that lowers F most) and then exchanges (the best single swap of a chosen and
//! an unchosen candidate, repeated until no swap lowers F). The maximum over the work
//! holes is taken over a screening set (the work holes extreme along 64 directions:
//! TRE grows quadratically away from the centroid, so the worst case lies on the hull),
//! and after every search the whole set is checked: a work hole worse than the screened
//! maximum joins the screen and the search runs again, so the reported F is exact over
//! all work holes.

use crate::plot::esc;
use nalgebra::{Matrix3, Matrix6, Point3, Vector2, Vector3};
use reentry_kinematics::frames::Transform;
use reentry_metrology::geometry::fit::{FitOptions, RigidFit, rigid_fit};
use reentry_metrology::geometry::skew;
use reentry_metrology::geometry::stats::chi2_quantile;
use std::fmt::Write as _;
use std::sync::OnceLock;

/// Above this many k-subsets [`advise`] uses greedy + exchange instead of enumerating.
pub const EXHAUSTIVE_MAX: u64 = 20_000;

/// Number of directions of the screening set.
const SCREEN_DIRECTIONS: usize = 64;

/// A request the advisor cannot answer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AdvisorError {
    /// k is below 3 or above the number of candidates.
    #[error(
        "k = {k} reference holes asked for among {candidates} candidates: need 3 ≤ k ≤ {candidates}"
    )]
    BadK {
        /// Asked k.
        k: usize,
        /// Number of candidates.
        candidates: usize,
    },
    /// No work hole to predict the error at.
    #[error("no work holes given")]
    NoWorkHoles,
    /// The model's figures are not finite and positive.
    #[error("error model: {0}")]
    BadModel(String),
    /// Every k-subset the search met is (nearly) collinear.
    #[error("the candidates are collinear: no k-subset determines the rotation")]
    Degenerate,
}

/// The error model of a compensation (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorModel {
    /// sd per coordinate of one scanned reference-hole centre, mm.
    pub reference_sigma_mm: f64,
    /// Covariance of the arm's positioning error at a work hole that no rigid correction
    /// removes, mm² (in the frame of the holes).
    pub positioning: Matrix3<f64>,
}

impl ErrorModel {
    /// Isotropic model: σ per coordinate for the reference holes and the positioning.
    pub fn isotropic(reference_sigma_mm: f64, positioning_sigma_mm: f64) -> Self {
        Self {
            reference_sigma_mm,
            positioning: Matrix3::identity() * positioning_sigma_mm.powi(2),
        }
    }

    fn check(&self) -> Result<(), AdvisorError> {
        let s = self.reference_sigma_mm;
        if !(s.is_finite() && s > 0.0) {
            return Err(AdvisorError::BadModel(format!(
                "reference sigma must be finite and > 0, got {s}"
            )));
        }
        if !self.positioning.iter().all(|v| v.is_finite()) {
            return Err(AdvisorError::BadModel(
                "positioning covariance is not finite".into(),
            ));
        }
        Ok(())
    }
}

/// The registration geometry of a set of reference holes: what [`Registration::tre`]
/// needs to evaluate the target registration error anywhere.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// Centroid of the reference holes.
    pub centroid: Vector3<f64>,
    /// Covariance of the fitted rotation vector, rad².
    pub rotation_covariance: Matrix3<f64>,
    /// Variance per coordinate of the fitted centroid, mm².
    pub centroid_variance: f64,
}

impl Registration {
    /// The equal-weight fit through `refs` with sd `sigma_mm` per coordinate; `None` when
    /// fewer than 3 holes or (nearly) collinear (the rotation is undetermined).
    pub fn new(refs: &[Vector3<f64>], sigma_mm: f64) -> Option<Self> {
        if refs.len() < 3 {
            return None;
        }
        let n = refs.len() as f64;
        let c = refs.iter().sum::<Vector3<f64>>() / n;
        let p: Matrix3<f64> = refs.iter().map(|r| (r - c) * (r - c).transpose()).sum();
        let normal = Matrix3::identity() * p.trace() - p;
        // Collinear: the normal matrix has a (near) zero eigenvalue relative to its size.
        let eig = normal.symmetric_eigen().eigenvalues;
        let (lo, hi) = (eig.min(), eig.max());
        if !(hi > 0.0 && lo > hi * 1e-9) {
            return None;
        }
        let inv = normal.try_inverse()?;
        Some(Self {
            centroid: c,
            rotation_covariance: inv * sigma_mm * sigma_mm,
            centroid_variance: sigma_mm * sigma_mm / n,
        })
    }

    /// TRE covariance (mm²) at `x`.
    pub fn tre(&self, x: &Vector3<f64>) -> Matrix3<f64> {
        let b = skew(&(x - self.centroid));
        b * self.rotation_covariance * b.transpose() + Matrix3::identity() * self.centroid_variance
    }
}

/// Grid of the χ²(h) 95 % quantile table over h ∈ [1, 3].
const CHI2_STEPS: usize = 800;

fn chi2_95_table() -> &'static [f64] {
    static TABLE: OnceLock<Vec<f64>> = OnceLock::new();
    TABLE.get_or_init(|| {
        (0..=CHI2_STEPS)
            .map(|i| chi2_quantile(1.0 + 2.0 * i as f64 / CHI2_STEPS as f64, 0.95))
            .collect()
    })
}

/// [`reentry_metrology::geometry::fit::radius_95`] without its eigen-decomposition and root finding
/// (the advisor evaluates it millions of times): for a symmetric PSD `cov`, Σλ = tr and
/// Σλ² = ‖cov‖²_F, and the χ²(h) quantile (1 ≤ h ≤ 3) is interpolated in a table of 801
/// values (relative error below 1e-6, tested).
pub fn radius_95(cov: &Matrix3<f64>) -> f64 {
    let s1 = cov.trace();
    let s2 = cov.norm_squared();
    if !(s1 > 0.0 && s2 > 0.0) {
        return if s1.is_nan() || s2.is_nan() {
            f64::NAN
        } else {
            0.0
        };
    }
    if !(s1.is_finite() && s2.is_finite()) {
        return f64::INFINITY;
    }
    let g = s2 / s1;
    let h = (s1 * s1 / s2).clamp(1.0, 3.0);
    let t = chi2_95_table();
    let f = (h - 1.0) / 2.0 * CHI2_STEPS as f64;
    let i = (f.floor() as usize).min(CHI2_STEPS - 1);
    let w = f - i as f64;
    (g * (t[i] * (1.0 - w) + t[i + 1] * w)).sqrt()
}

/// Predicted 95 % error radius (mm) at every work hole for the reference holes `refs`;
/// `None` when `refs` cannot determine a fit.
pub fn error_map(
    refs: &[Vector3<f64>],
    work: &[Vector3<f64>],
    model: &ErrorModel,
) -> Option<Vec<f64>> {
    let reg = Registration::new(refs, model.reference_sigma_mm)?;
    Some(
        work.iter()
            .map(|x| radius_95(&(model.positioning + reg.tre(x))))
            .collect(),
    )
}

/// The predicted worst case over the work holes: (largest 95 % radius, index of its work
/// hole); `None` when `refs` cannot determine a fit or `work` is empty.
pub fn worst_case(
    refs: &[Vector3<f64>],
    work: &[Vector3<f64>],
    model: &ErrorModel,
) -> Option<(f64, usize)> {
    let map = error_map(refs, work, model)?;
    map.iter()
        .enumerate()
        .max_by(|a, b| a.1.total_cmp(b.1))
        .map(|(i, v)| (*v, i))
}

/// How [`advise`] searched.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Search {
    /// Every k-subset was evaluated: the choice is optimal.
    Exhaustive,
    /// Greedy start, then best single exchanges until none improves.
    GreedyExchange,
}

/// The advisor's answer.
#[derive(Debug, Clone, PartialEq)]
pub struct Advice {
    /// Indices of the chosen candidates, ascending.
    pub chosen: Vec<usize>,
    /// Predicted worst-case 95 % error over all work holes with the chosen holes, mm.
    pub predicted_max_error_mm: f64,
    /// The work hole where that worst case is.
    pub worst_work_hole: usize,
    /// The greedy start (ascending; equal to `chosen` for an exhaustive search).
    pub greedy: Vec<usize>,
    /// Predicted worst case of the greedy start over all work holes, mm.
    pub greedy_max_error_mm: f64,
    /// Exchanges made after the greedy start.
    pub exchanges: usize,
    /// How the search went.
    pub search: Search,
}

/// Objective evaluator over a screening set of work holes.
struct Objective<'a> {
    candidates: &'a [Vector3<f64>],
    screen: Vec<Vector3<f64>>,
    model: &'a ErrorModel,
}

impl Objective<'_> {
    fn value(&self, subset: &[usize]) -> f64 {
        let refs: Vec<Vector3<f64>> = subset.iter().map(|&i| self.candidates[i]).collect();
        match Registration::new(&refs, self.model.reference_sigma_mm) {
            None => f64::INFINITY,
            Some(reg) => self
                .screen
                .iter()
                .map(|x| radius_95(&(self.model.positioning + reg.tre(x))))
                .fold(0.0, f64::max),
        }
    }
}

/// The work holes extreme along [`SCREEN_DIRECTIONS`] directions (a Fibonacci sphere),
/// without repeats.
fn screening_set(work: &[Vector3<f64>]) -> Vec<usize> {
    let c = work.iter().sum::<Vector3<f64>>() / work.len() as f64;
    let golden = std::f64::consts::PI * (3.0 - 5f64.sqrt());
    let mut out: Vec<usize> = Vec::new();
    for i in 0..SCREEN_DIRECTIONS {
        let z = 1.0 - 2.0 * (i as f64 + 0.5) / SCREEN_DIRECTIONS as f64;
        let r = (1.0 - z * z).sqrt();
        let phi = golden * i as f64;
        let d = Vector3::new(r * phi.cos(), r * phi.sin(), z);
        let best = work
            .iter()
            .enumerate()
            .max_by(|a, b| (a.1 - c).dot(&d).total_cmp(&(b.1 - c).dot(&d)))
            .map(|(j, _)| j);
        if let Some(j) = best
            && !out.contains(&j)
        {
            out.push(j);
        }
    }
    out
}

fn binomial(n: usize, k: usize) -> u64 {
    let k = k.min(n - k);
    let mut r: u128 = 1;
    for i in 0..k {
        r = r * (n - i) as u128 / (i + 1) as u128;
        if r > u64::MAX as u128 {
            return u64::MAX;
        }
    }
    r as u64
}

/// Greedy start: the two candidates farthest apart, then repeatedly the one whose
/// addition gives the smallest objective (ties: the lowest index).
fn greedy(obj: &Objective, k: usize) -> Vec<usize> {
    let c = obj.candidates;
    let mut best = (0, 1, -1.0);
    for i in 0..c.len() {
        for j in i + 1..c.len() {
            let d = (c[i] - c[j]).norm_squared();
            if d > best.2 {
                best = (i, j, d);
            }
        }
    }
    let mut chosen = vec![best.0, best.1];
    while chosen.len() < k {
        let mut pick: Option<(usize, f64)> = None;
        for j in 0..c.len() {
            if chosen.contains(&j) {
                continue;
            }
            chosen.push(j);
            let v = if chosen.len() < 3 {
                // Unreachable for k ≥ 3 after the first pair; kept total.
                0.0
            } else {
                obj.value(&chosen)
            };
            chosen.pop();
            // The third pick of a collinear pair: prefer the farthest from the line.
            let v = if v.is_infinite() {
                f64::MAX - line_distance(&c[chosen[0]], &c[chosen[1]], &c[j])
            } else {
                v
            };
            if pick.is_none_or(|(_, b)| v < b) {
                pick = Some((j, v));
            }
        }
        match pick {
            Some((j, _)) => chosen.push(j),
            None => break,
        }
    }
    chosen
}

/// Farthest-point layout: the candidate farthest from the candidates' centroid, then
/// each time the one farthest from those chosen.
fn farthest_points(c: &[Vector3<f64>], k: usize) -> Vec<usize> {
    let centre = c.iter().sum::<Vector3<f64>>() / c.len().max(1) as f64;
    let mut d: Vec<f64> = c.iter().map(|p| (p - centre).norm()).collect();
    let mut out = Vec::with_capacity(k);
    while out.len() < k.min(c.len()) {
        let Some((i, _)) = d
            .iter()
            .enumerate()
            .filter(|(i, _)| !out.contains(i))
            .max_by(|a, b| a.1.total_cmp(b.1))
        else {
            break;
        };
        out.push(i);
        for (j, dj) in d.iter_mut().enumerate() {
            let dist = (c[j] - c[i]).norm();
            if out.len() == 1 {
                *dj = dist;
            } else {
                *dj = dj.min(dist);
            }
        }
    }
    out
}

fn line_distance(a: &Vector3<f64>, b: &Vector3<f64>, x: &Vector3<f64>) -> f64 {
    let d = b - a;
    let n = d.norm();
    if n == 0.0 {
        (x - a).norm()
    } else {
        (x - a).cross(&d).norm() / n
    }
}

/// Best single exchanges from `start` until none lowers the objective; returns the set
/// and the number of exchanges.
fn exchange(obj: &Objective, start: &[usize]) -> (Vec<usize>, usize) {
    let mut cur = start.to_vec();
    let mut f = obj.value(&cur);
    let mut swaps = 0;
    loop {
        let mut best: Option<(usize, usize, f64)> = None;
        for pos in 0..cur.len() {
            let old = cur[pos];
            for j in 0..obj.candidates.len() {
                if cur.contains(&j) {
                    continue;
                }
                cur[pos] = j;
                let v = obj.value(&cur);
                if v < best.map_or(f, |b| b.2) {
                    best = Some((pos, j, v));
                }
            }
            cur[pos] = old;
        }
        match best {
            Some((pos, j, v)) if v < f * (1.0 - 1e-12) => {
                cur[pos] = j;
                f = v;
                swaps += 1;
            }
            _ => break,
        }
    }
    (cur, swaps)
}

/// Every k-subset; the best one (first in lexicographic order among equals).
fn exhaustive(obj: &Objective, k: usize) -> Vec<usize> {
    let n = obj.candidates.len();
    let mut idx: Vec<usize> = (0..k).collect();
    let mut best = (idx.clone(), obj.value(&idx));
    loop {
        // Next combination.
        let mut i = k;
        while i > 0 && idx[i - 1] == n - k + i - 1 {
            i -= 1;
        }
        if i == 0 {
            break;
        }
        idx[i - 1] += 1;
        for j in i..k {
            idx[j] = idx[j - 1] + 1;
        }
        let v = obj.value(&idx);
        if v < best.1 {
            best = (idx.clone(), v);
        }
    }
    best.0
}

/// Choose `k` of the `candidates` (positions of the candidate reference holes) that
/// minimise the predicted worst-case 95 % error over the `work` holes (see the module
/// docs). Deterministic.
pub fn advise(
    candidates: &[Vector3<f64>],
    work: &[Vector3<f64>],
    k: usize,
    model: &ErrorModel,
) -> Result<Advice, AdvisorError> {
    if k < 3 || k > candidates.len() {
        return Err(AdvisorError::BadK {
            k,
            candidates: candidates.len(),
        });
    }
    if work.is_empty() {
        return Err(AdvisorError::NoWorkHoles);
    }
    model.check()?;
    let exhaustive_search = binomial(candidates.len(), k) <= EXHAUSTIVE_MAX;
    let mut screen_idx = screening_set(work);
    let full = |s: &[usize]| {
        let refs: Vec<Vector3<f64>> = s.iter().map(|&i| candidates[i]).collect();
        worst_case(&refs, work, model)
    };
    // Cutting-plane loop: search on the screen, check on all work holes, extend.
    for _ in 0..=work.len() {
        let obj = Objective {
            candidates,
            screen: screen_idx.iter().map(|&i| work[i]).collect(),
            model,
        };
        let (start, chosen, exchanges, search) = if exhaustive_search {
            let c = exhaustive(&obj, k);
            (c.clone(), c, 0, Search::Exhaustive)
        } else {
            // Single exchanges can stall in a local optimum: run them from the greedy
            // start and from two layouts an engineer would try, keep the best.
            let g = greedy(&obj, k);
            let (mut c, mut s) = exchange(&obj, &g);
            for other in [
                paper_like(candidates, work, k),
                farthest_points(candidates, k),
            ] {
                if other.len() == k {
                    let (c2, s2) = exchange(&obj, &other);
                    if obj.value(&c2) < obj.value(&c) {
                        (c, s) = (c2, s2);
                    }
                }
            }
            (g, c, s, Search::GreedyExchange)
        };
        let screened = obj.value(&chosen);
        let Some((max, worst)) = full(&chosen) else {
            return Err(AdvisorError::Degenerate);
        };
        if max > screened * (1.0 + 1e-9) && !screen_idx.contains(&worst) {
            screen_idx.push(worst);
            continue;
        }
        let mut chosen = chosen;
        chosen.sort_unstable();
        let mut greedy_set = start;
        greedy_set.sort_unstable();
        let greedy_max = full(&greedy_set).map_or(f64::INFINITY, |g| g.0);
        return Ok(Advice {
            chosen,
            predicted_max_error_mm: max,
            worst_work_hole: worst,
            greedy: greedy_set,
            greedy_max_error_mm: greedy_max,
            exchanges,
            search,
        });
    }
    Err(AdvisorError::Degenerate)
}

/// The "paper-like" layout of k reference holes: ⌈k/2⌉ holes evenly spaced along one long
/// edge of the work area and ⌊k/2⌋ along the opposite one (the paper's 6 holes: corners
/// and edge midpoints) — for each ideal spot the nearest unused candidate. The edges are
/// those of the work holes' bounding box in their two principal directions.
pub fn paper_like(candidates: &[Vector3<f64>], work: &[Vector3<f64>], k: usize) -> Vec<usize> {
    let (c, u, v) = principal_axes(work);
    let coords: Vec<Vector2<f64>> = work
        .iter()
        .map(|x| Vector2::new((x - c).dot(&u), (x - c).dot(&v)))
        .collect();
    let (umin, umax) = min_max(coords.iter().map(|p| p.x));
    let (vmin, vmax) = min_max(coords.iter().map(|p| p.y));
    let mut spots = Vec::with_capacity(k);
    for (row, count) in [(vmin, k.div_ceil(2)), (vmax, k / 2)] {
        for i in 0..count {
            let t = if count == 1 {
                0.5
            } else {
                i as f64 / (count - 1) as f64
            };
            spots.push(c + u * (umin + t * (umax - umin)) + v * row);
        }
    }
    // Matched in the two principal directions (a curved part's corners lie off the
    // plane of the spots).
    let flat = |x: &Vector3<f64>| Vector2::new((x - c).dot(&u), (x - c).dot(&v));
    let mut out: Vec<usize> = Vec::with_capacity(k);
    for s in spots {
        let s = flat(&s);
        let best = candidates
            .iter()
            .enumerate()
            .filter(|(i, _)| !out.contains(i))
            .min_by(|a, b| (flat(a.1) - s).norm().total_cmp(&(flat(b.1) - s).norm()))
            .map(|(i, _)| i);
        if let Some(i) = best {
            out.push(i);
        }
    }
    out.sort_unstable();
    out
}

fn min_max(it: impl Iterator<Item = f64>) -> (f64, f64) {
    it.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), x| {
        (a.min(x), b.max(x))
    })
}

/// Centroid and the two principal directions (largest spread first) of a point set.
pub fn principal_axes(points: &[Vector3<f64>]) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let (c, _, [u, v, _]) = reentry_metrology::geometry::principal_axes(points);
    (c, u, v)
}

/// Covariance of the arm's positioning error that no rigid correction removes, from a
/// validation (paper eq. 22): `nominal` holes and where the tracker saw the TCP, in the
/// same frame. A rigid fit removes the rigid part; Σ = Σ r_j r_jᵀ · 3/(3n − 6) over the
/// residual vectors (unbiased for isotropic errors). Returns Σ and its degrees of
/// freedom 3n − 6; `None` with fewer than 3 points or a degenerate fit.
pub fn positioning_covariance(
    nominal: &[Vector3<f64>],
    measured: &[Vector3<f64>],
) -> Option<(Matrix3<f64>, usize)> {
    let fit = reentry_metrology::geometry::fit::rigid_fit(
        nominal,
        measured,
        None,
        &reentry_metrology::geometry::fit::FitOptions {
            // A validation spans the whole part: never refuse for geometry here.
            max_rotation_sd_deg: f64::INFINITY,
            ..Default::default()
        },
    )
    .ok()?;
    let n = nominal.len();
    let dof = 3 * n - 6;
    if dof == 0 {
        return None;
    }
    let s: Matrix3<f64> = nominal
        .iter()
        .zip(measured)
        .map(|(p, q)| {
            let r = q - (fit.transform * nalgebra::Point3::from(*p)).coords;
            r * r.transpose()
        })
        .sum();
    Some((s * (3.0 / dof as f64), dof))
}

/// How often actual errors fell within their predicted 95 % radius.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Coverage {
    /// Number of (error, radius) pairs.
    pub n: usize,
    /// How many errors were ≤ their radius.
    pub covered: usize,
}

impl Coverage {
    /// Count one actual error against its predicted radius (a NaN error counts as not
    /// covered).
    pub fn add(&mut self, error_mm: f64, radius_mm: f64) {
        self.n += 1;
        if error_mm <= radius_mm {
            self.covered += 1;
        }
    }

    /// The coverage of paired errors and radii.
    pub fn of(errors: &[f64], radii: &[f64]) -> Self {
        let mut c = Self::default();
        for (e, r) in errors.iter().zip(radii) {
            c.add(*e, *r);
        }
        c
    }

    /// Both counts added.
    pub fn merged(self, other: Self) -> Self {
        Self {
            n: self.n + other.n,
            covered: self.covered + other.covered,
        }
    }

    /// Covered fraction (NaN when empty).
    pub fn fraction(&self) -> f64 {
        self.covered as f64 / self.n as f64
    }

    /// Binomial sd of the fraction if the true coverage were `p`: √(p(1 − p)/n). Note that
    /// the errors of one trial share a fit and an arm, so they are not independent: the
    /// spread over repeated studies is larger than this.
    pub fn binomial_sd(&self, p: f64) -> f64 {
        (p * (1.0 - p) / self.n as f64).sqrt()
    }
}

/// The error map's width and height, margin and colour-bar width (px).
const MAP_W: f64 = 800.0;
const MAP_H: f64 = 520.0;
const MAP_M: f64 = 50.0;
const MAP_BAR: f64 = 90.0;

/// An SVG map of a value per work hole (e.g. the predicted 95 % error): the holes drawn
/// in their two principal directions, coloured from blue (smallest) to red (largest),
/// with `marked` holes (e.g. the chosen reference holes, as positions) as black rings and
/// a colour bar.
pub fn error_map_svg(
    title: &str,
    work: &[Vector3<f64>],
    values: &[f64],
    marked: &[(String, Vector3<f64>)],
) -> String {
    let (c, u, v) = principal_axes(work);
    let proj = |x: &Vector3<f64>| Vector2::new((x - c).dot(&u), (x - c).dot(&v));
    let pts: Vec<Vector2<f64>> = work.iter().map(proj).collect();
    let all = pts
        .iter()
        .chain(
            marked
                .iter()
                .map(|m| &m.1)
                .map(proj)
                .collect::<Vec<_>>()
                .iter(),
        )
        .copied()
        .collect::<Vec<_>>();
    let (umin, umax) = min_max(all.iter().map(|p| p.x));
    let (vmin, vmax) = min_max(all.iter().map(|p| p.y));
    let span = ((umax - umin) / (MAP_W - 2.0 * MAP_M - MAP_BAR))
        .max((vmax - vmin) / (MAP_H - 2.0 * MAP_M - 20.0));
    let scale = if span > 0.0 { 1.0 / span } else { 1.0 };
    let sx = |p: &Vector2<f64>| MAP_M + (p.x - umin) * scale;
    // SVG y grows downwards.
    let sy = |p: &Vector2<f64>| MAP_H - MAP_M - (p.y - vmin) * scale;
    let finite = values.iter().copied().filter(|v| v.is_finite());
    let (lo, hi) = min_max(finite);
    let (lo, hi) = if lo.is_finite() { (lo, hi) } else { (0.0, 1.0) };
    let colour = |val: f64| {
        let t = if hi > lo {
            ((val - lo) / (hi - lo)).clamp(0.0, 1.0)
        } else {
            0.5
        };
        heat(t)
    };
    let mut s = String::new();
    let _ = writeln!(
        s,
        r#"<svg xmlns="http://www.w3.org/2000/svg" width="{MAP_W}" height="{MAP_H}" viewBox="0 0 {MAP_W} {MAP_H}" font-family="sans-serif" font-size="12">"#
    );
    let _ = writeln!(
        s,
        r#"<rect width="{MAP_W}" height="{MAP_H}" fill="white"/>"#
    );
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="24" text-anchor="middle" font-size="15">{}</text>"#,
        MAP_W / 2.0,
        esc(title)
    );
    for (p, val) in pts.iter().zip(values) {
        let _ = writeln!(
            s,
            r#"<circle cx="{:.1}" cy="{:.1}" r="3.2" fill="{}"><title>{val:.4} mm</title></circle>"#,
            sx(p),
            sy(p),
            colour(*val)
        );
    }
    for (name, x) in marked {
        let p = proj(x);
        let _ = writeln!(
            s,
            r#"<circle cx="{:.1}" cy="{:.1}" r="7" fill="none" stroke="black" stroke-width="2"/><text x="{:.1}" y="{:.1}">{}</text>"#,
            sx(&p),
            sy(&p),
            sx(&p) + 9.0,
            sy(&p) - 6.0,
            esc(name)
        );
    }
    heat_bar(&mut s, lo, hi);
    s.push_str("</svg>\n");
    s
}

/// The colour bar right of the error map, from `lo` (bottom) to `hi` mm (top).
fn heat_bar(s: &mut String, lo: f64, hi: f64) {
    let bx = MAP_W - MAP_BAR + 20.0;
    let (top, bottom) = (MAP_M + 10.0, MAP_H - MAP_M);
    let steps = 40;
    for i in 0..steps {
        let t0 = i as f64 / steps as f64;
        let y = bottom - (bottom - top) * (t0 + 1.0 / steps as f64);
        let _ = writeln!(
            s,
            r#"<rect x="{bx:.1}" y="{y:.1}" width="16" height="{:.2}" fill="{}"/>"#,
            (bottom - top) / steps as f64 + 0.5,
            heat(t0 + 0.5 / steps as f64)
        );
    }
    let _ = writeln!(
        s,
        r#"<text x="{:.1}" y="{:.1}">{hi:.3} mm</text><text x="{:.1}" y="{:.1}">{lo:.3} mm</text>"#,
        bx - 10.0,
        top - 6.0,
        bx - 10.0,
        bottom + 16.0
    );
}

/// Blue → cyan → yellow → red.
fn heat(t: f64) -> String {
    let stops = [
        (0.0, [49.0, 54.0, 149.0]),
        (0.33, [116.0, 173.0, 209.0]),
        (0.66, [254.0, 224.0, 144.0]),
        (1.0, [215.0, 48.0, 39.0]),
    ];
    let mut rgb = stops[3].1;
    for w in stops.windows(2) {
        let ((t0, a), (t1, b)) = (w[0], w[1]);
        if t <= t1 {
            let f = if t1 > t0 { (t - t0) / (t1 - t0) } else { 0.0 };
            rgb = [0, 1, 2].map(|i| a[i] + (b[i] - a[i]) * f);
            break;
        }
    }
    format!(
        "#{:02x}{:02x}{:02x}",
        rgb[0].round() as u8,
        rgb[1].round() as u8,
        rgb[2].round() as u8
    )
}

/// Factor on the scanner's σ above which the change of the reference readings since the
/// rehearsal ([`RehearsalModel::sigma_new_mm`]) refuses a compensation. Normally
/// σ_n ≈ 0.03 mm (scanner noise and repeatability twice); a 2 mm outlier the robust fit
/// could not single out (3 or 4 holes) gives σ_n of tenths of a mm. With 3m − 6 ≥ 3
/// degrees of freedom a false refusal needs χ²(3) > 3·(4·0.025/0.033)² ≈ 27,
/// probability ≈ 5·10⁻⁶.
pub const MAX_CHANGE_FACTOR: f64 = 4.0;

/// The p prediction quantile of sorted values: the value a new draw from the same
/// distribution stays below with probability p — the order statistic of rank p·(n + 1)
/// (a new draw falls below the k-th of n with probability k/(n + 1)), linear between
/// ranks, the largest value beyond rank n.
pub fn prediction_quantile(sorted: &[f64], p: f64) -> f64 {
    let n = sorted.len();
    if n == 0 {
        return f64::NAN;
    }
    let h = p * (n + 1) as f64;
    if h >= n as f64 {
        return sorted[n - 1];
    }
    if h <= 1.0 {
        return sorted[0];
    }
    let i = h.floor() as usize;
    sorted[i - 1] + (sorted[i] - sorted[i - 1]) * (h - i as f64)
}

/// What the eq. 22 validation cannot see and the drilled hole still carries, from what the
/// adapter knows: the cell's declared budgets and the station's product best-fit. The
/// rehearsed errors e⁰ ([`RehearsalModel`]) are read by the tracker through the same
/// M̂_T_P that plans the targets, at the reflector, on the part at the calibration's
/// temperature; a drilled hole differs from that reading by
/// - the product frame's own error, when the method's ΔT does not absorb it: the TRE of
///   the product best-fit (a fit against CAD through B̂_T_P absorbs its rigid error; a
///   fit of the rehearsal readings or of tracker-measured holes does not);
/// - the reflector's offset from the drill TCP (constant per cell, unknown in sign):
///   `compensation.tcp_offset_sigma_mm` per axis;
/// - the part's expansion since the calibration: a rigid fit through the reference holes
///   absorbs it at their centroid c and leaves the strain times the distance,
///   `part_strain_sigma`·(x − c) with the strain's sd α·σ_K
///   (`compensation.part_expansion_um_per_m_k` × `compensation.part_temperature_sigma_k`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UnseenBudget {
    /// The product best-fit's 6×6 covariance (rotation rad in {M} axes, then the
    /// translation mm) and its M_T_P; `None` when the method absorbs its rigid error.
    pub product: Option<(Matrix6<f64>, Transform)>,
    /// 1-σ per axis of the reflector's offset from the drill TCP, mm.
    pub tcp_offset_sigma_mm: f64,
    /// 1-σ of the part's strain since the calibration (expansion coefficient × the sd of
    /// its temperature change), mm/mm.
    pub part_strain_sigma: f64,
}

impl UnseenBudget {
    /// The cell's declared budgets, with the product best-fit (`covariance`, M_T_P) when
    /// the method does not absorb its error.
    pub fn of_cell(cell: &crate::cell::Cell, product: Option<(Matrix6<f64>, Transform)>) -> Self {
        let c = &cell.compensation;
        Self {
            product,
            tcp_offset_sigma_mm: c.tcp_offset_sigma_mm,
            part_strain_sigma: c.part_expansion_um_per_m_k * 1e-6 * c.part_temperature_sigma_k,
        }
    }

    /// Covariance (mm², axes of B with B_T_P `b_t_p`) of what the validation does not
    /// see at `x` = B_T_P·P (B coordinates), with the reference holes' centroid `c` (B).
    pub fn covariance(
        &self,
        b_t_p: &Transform,
        x: &Vector3<f64>,
        c: &Vector3<f64>,
    ) -> Matrix3<f64> {
        self.at(b_t_p).covariance(x, c)
    }

    /// [`covariance`](Self::covariance) for the station with B_T_P `b_t_p`, its parts
    /// that do not depend on the hole computed once.
    pub fn at(&self, b_t_p: &Transform) -> UnseenAt {
        UnseenAt {
            tcp_offset_var: self.tcp_offset_sigma_mm.powi(2),
            part_strain_var: self.part_strain_sigma.powi(2),
            product: self
                .product
                .as_ref()
                .map(|(c6, m_t_p)| ProductInBase::new(c6, m_t_p, b_t_p)),
        }
    }
}

/// [`UnseenBudget::covariance`] of one station ([`UnseenBudget::at`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnseenAt {
    tcp_offset_var: f64,
    part_strain_var: f64,
    product: Option<ProductInBase>,
}

impl UnseenAt {
    /// The covariance (mm², B axes) at `x` (B) with the reference holes' centroid `c`.
    pub fn covariance(&self, x: &Vector3<f64>, c: &Vector3<f64>) -> Matrix3<f64> {
        let mut cov = Matrix3::identity() * self.tcp_offset_var;
        let d = x - c;
        cov += d * d.transpose() * self.part_strain_var;
        if let Some(product) = &self.product {
            cov += product.at(x);
        }
        cov
    }
}

/// [`product_position_covariance`] of one B_T_P with the rotation into B applied to the
/// fit's covariance once: with J = [−[R_MP·P]× | I] and R = R_BM,
/// R·J·C·Jᵀ·Rᵀ = S·A·Sᵀ − S·B − (S·B)ᵀ + D for S = [R_BP·P]× = [x − t_BP]× and A, B, D the
/// rotation, cross and translation blocks of C turned into B (R·[v]×·Rᵀ = [R·v]×): two
/// 3×3 products per hole instead of the 3×6 propagation and the rotation back.
#[derive(Debug, Clone, Copy, PartialEq)]
struct ProductInBase {
    /// t_BP, the origin of {P} in B.
    origin: Vector3<f64>,
    rotation: Matrix3<f64>,
    cross: Matrix3<f64>,
    translation: Matrix3<f64>,
}

impl ProductInBase {
    fn new(c6: &Matrix6<f64>, m_t_p: &Transform, b_t_p: &Transform) -> Self {
        let r = (b_t_p.rotation * m_t_p.rotation.inverse())
            .to_rotation_matrix()
            .into_inner();
        let block = |i: usize, j: usize| {
            let b: Matrix3<f64> = c6.fixed_view::<3, 3>(i, j).into_owned();
            r * b * r.transpose()
        };
        Self {
            origin: b_t_p.translation.vector,
            rotation: block(0, 0),
            cross: block(0, 3),
            translation: block(3, 3),
        }
    }

    fn at(&self, x: &Vector3<f64>) -> Matrix3<f64> {
        let s = skew(&(x - self.origin));
        let sb = s * self.cross;
        s * self.rotation * s.transpose() - sb - sb.transpose() + self.translation
    }
}

/// Covariance (mm², axes of B) of the product best-fit's error at the point `x` (B
/// coordinates) of a station with B_T_P `b_t_p`: the fit's 6×6 covariance `c6` (rotation
/// δθ in {M} axes, R_true = exp([δθ]×)·R, then the translation t, mm) of M_T_P `m_t_p`,
/// propagated to y = M_T_P·P (δy = δθ × R·P + δt) and rotated into B.
pub fn product_position_covariance(
    c6: &Matrix6<f64>,
    m_t_p: &Transform,
    b_t_p: &Transform,
    x: &Vector3<f64>,
) -> Matrix3<f64> {
    let p = b_t_p.inverse() * Point3::from(*x);
    let rp = m_t_p.rotation * p.coords;
    let mut j = nalgebra::Matrix3x6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0).copy_from(&(-skew(&rp)));
    j.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&Matrix3::identity());
    let in_m = j * c6 * j.transpose();
    // B axes from M axes: R_BM = R_BP · R_PM.
    let r = (b_t_p.rotation * m_t_p.rotation.inverse())
        .to_rotation_matrix()
        .into_inner();
    r * in_m * r.transpose()
}

/// The predicted error of a compensation from its rehearsal (the accuracy study's
/// "honest uncertainty", `reentry_fixtures::study`): at the calibration the reference
/// holes were scanned once more (readings q⁰, no re-entry yet), so the rigid fit
/// T0: p → q⁰ is what a compensation would have applied then, and the eq. 22 error
/// vectors e_j become the rehearsed compensated errors e⁰_j = e_j + R_PB·(T0·x_j − x_j)
/// (x_j = B_T_P·P_j). Their [`prediction_quantile`] Q at 95 % is the arm-and-layout part;
/// what changed in the readings since the rehearsal (noise, repeatability, an outlier)
/// gives σ_n = √(Σ‖r_i − r⁰_i‖² / (2(3m − 6))) from the fit's residual vectors, and the
/// fit's TRE rescaled to σ_n is its effect at a hole; with what the validation does not see
/// ([`UnseenBudget`], C_u) r(x) = √(Q² + r95(TRE_n(x) + C_u(x))²), r95 = [`radius_95`].
///
/// What the radius covers, and what it does not:
/// - Holes drilled in the arm configuration (KUKA Status: shoulder, elbow, wrist side) of
///   the validation poses. The arm's error is a different field in each configuration
///   (tenths of a mm apart at the same TCP pose), and Q has seen only the validation's.
///   A drilling program keeps the configuration it starts in (LIN keeps Status), so the
///   validation has to be measured in that one; holes drilled with the wrist flipped
///   against the validation are covered far less often (docs/demo.md).
/// - The error as the eq. 23 validation measures it: e⁰ carries the tracker's reading
///   noise and the product frame's error, which the true drilling error does not, and
///   r adds the re-entry fit's TRE to a Q that holds the rehearsal fit's own; for the
///   true error at a drilled hole r errs on the safe side (the demo's seeds 1–10: 99.2 %
///   of the executed holes, `cargo run -p reentry-fixtures --example krl_coverage`).
/// - A share over the holes, not a bound per hole: Q is one value for the panel, so
///   holes where the compensated error is larger (far from the reference holes) are
///   covered less often than the others, and the share of one station's holes within
///   r scatters from station to station with sd √(0.95·0.05/(n + 2)) ≈ 3 % for n = 50
///   validation poses (the coverage of the order statistic of rank 0.95·(n + 1)).
#[derive(Debug, Clone, PartialEq)]
pub struct RehearsalModel {
    /// Q: the 95 % prediction quantile of the rehearsed compensated errors ‖e⁰_j‖, mm.
    pub rehearsed_95_mm: f64,
    /// σ_n: sd per coordinate of what changed in the reference readings since the
    /// rehearsal, mm (infinite with fewer than 3 holes left in the fit).
    pub sigma_new_mm: f64,
    /// The hole (index into the fit's input) whose residual changed most since the
    /// rehearsal (`None` when no hole is left).
    pub most_changed: Option<usize>,
    /// ‖r_i − r⁰_i‖ of that hole, mm.
    pub most_changed_mm: f64,
    /// The re-entry fit (for its TRE geometry).
    pub fit: RigidFit,
    /// Centroid of the reference holes the fit kept, in the fit's FROM frame (B).
    pub centroid: Vector3<f64>,
    /// What the validation does not see ([`UnseenBudget`]; none until
    /// [`with_unseen`](Self::with_unseen)).
    pub unseen: UnseenBudget,
}

impl RehearsalModel {
    /// The model of the re-entry `fit` (fitted to `q_now` ≈ ΔT·`p`, the robust fit's
    /// `removed` indices into these) with rehearsal readings `q0` of the same holes
    /// (p in the calibration base, all three slices in the fit's order), for a station
    /// with B_T_P `product_in_base` whose eq. 22 validation gave `validation`:
    /// (nominal hole P_j in {P}, error vector e_j in {P}). `None` when the rehearsal
    /// cannot be fitted (fewer than 3 holes left), the slices differ in length, or there
    /// is no validation.
    pub fn new(
        p: &[Vector3<f64>],
        q0: &[Vector3<f64>],
        q_now: &[Vector3<f64>],
        fit: &RigidFit,
        product_in_base: &Transform,
        validation: &[(Vector3<f64>, Vector3<f64>)],
    ) -> Option<Self> {
        if p.len() != q0.len() || p.len() != q_now.len() || validation.is_empty() {
            return None;
        }
        let active: Vec<usize> = (0..p.len()).filter(|i| !fit.removed.contains(i)).collect();
        let pa: Vec<Vector3<f64>> = active.iter().map(|&i| p[i]).collect();
        let q0a: Vec<Vector3<f64>> = active.iter().map(|&i| q0[i]).collect();
        let opts = FitOptions {
            max_rotation_sd_deg: f64::INFINITY,
            ..FitOptions::default()
        };
        let t0 = rigid_fit(&pa, &q0a, None, &opts).ok()?.transform;
        // The rehearsed compensated errors e⁰_j = e_j + R_PB·(T0·x_j − x_j).
        let r_pb = product_in_base
            .rotation
            .inverse()
            .to_rotation_matrix()
            .into_inner();
        let mut norms: Vec<f64> = validation
            .iter()
            .map(|(pj, e)| {
                let x = product_in_base * Point3::from(*pj);
                (e + r_pb * ((t0 * x) - x)).norm()
            })
            .collect();
        norms.sort_by(f64::total_cmp);
        let rehearsed_95_mm = prediction_quantile(&norms, 0.95);
        // σ_n from the change of the residual vectors since the rehearsal: with H the
        // fit's hat map, r − r⁰ = (I − H)(ε − ε⁰), E‖r − r⁰‖² = 2σ_n²(3m − 6).
        let t_now = fit.transform;
        let changes: Vec<f64> = active
            .iter()
            .map(|&i| {
                let x = Point3::from(p[i]);
                let r = q_now[i] - (t_now * x).coords;
                let r0 = q0[i] - (t0 * x).coords;
                (r - r0).norm_squared()
            })
            .collect();
        let dof = (3 * active.len()).saturating_sub(6);
        let sigma_new_mm = if dof == 0 {
            f64::INFINITY
        } else {
            (changes.iter().sum::<f64>() / (2.0 * dof as f64)).sqrt()
        };
        let worst = changes.iter().enumerate().max_by(|a, b| a.1.total_cmp(b.1));
        Some(Self {
            rehearsed_95_mm,
            sigma_new_mm,
            most_changed: worst.map(|(k, _)| active[k]),
            most_changed_mm: worst.map_or(0.0, |(_, v)| v.sqrt()),
            fit: fit.clone(),
            centroid: pa.iter().sum::<Vector3<f64>>() / pa.len() as f64,
            unseen: UnseenBudget::default(),
        })
    }

    /// The model with what the validation does not see added to its prediction.
    pub fn with_unseen(self, unseen: UnseenBudget) -> Self {
        Self { unseen, ..self }
    }

    /// Predicted 95 % error (mm) at hole `p` (in {P}) of a station with B_T_P `b_t_p`.
    pub fn predicted_95(&self, b_t_p: &Transform, p: &Vector3<f64>) -> f64 {
        self.predictor(b_t_p).at(p)
    }

    /// [`predicted_95`](Self::predicted_95) for the station with B_T_P `b_t_p`, what does
    /// not depend on the hole computed once (a study predicts a hundred holes per model).
    pub fn predictor(&self, b_t_p: &Transform) -> Predictor<'_> {
        // TRE of the new noise alone: the fit's TRE rescaled from its σ to σ_n, plus what
        // the validation does not see (B axes, as the TRE's up to the ΔT's rotation of a
        // hundredth of a degree). Q is a 95 % radius: an independent addition's 95 %
        // radius adds in quadrature (exact for Gaussians of proportional covariance). Its
        // expected square, the trace, would add only ~1/2.6 of that for a 3-D error
        // (χ²₃ 95 % = 7.81 against a mean of 3) and under-covered (docs/accuracy.md).
        let scale = if self.fit.sigma_mm > 0.0 {
            (self.sigma_new_mm / self.fit.sigma_mm).powi(2)
        } else {
            0.0
        };
        Predictor {
            model: self,
            b_t_p: (
                b_t_p.rotation.to_rotation_matrix().into_inner(),
                b_t_p.translation.vector,
            ),
            fit: (
                self.fit
                    .transform
                    .rotation
                    .to_rotation_matrix()
                    .into_inner(),
                self.fit.transform.translation.vector,
            ),
            scale,
            unseen: self.unseen.at(b_t_p),
        }
    }

    /// Whether the readings agree with the rehearsal:
    /// σ_n ≤ [`MAX_CHANGE_FACTOR`]·`scanner_sigma_mm`.
    pub fn consistent(&self, scanner_sigma_mm: f64) -> bool {
        self.sigma_new_mm <= MAX_CHANGE_FACTOR * scanner_sigma_mm
    }
}

/// [`RehearsalModel::predicted_95`] at the holes of one station
/// ([`RehearsalModel::predictor`]).
#[derive(Debug, Clone, Copy)]
pub struct Predictor<'m> {
    model: &'m RehearsalModel,
    /// B_T_P and the fit's transform as rotation matrix and translation.
    b_t_p: (Matrix3<f64>, Vector3<f64>),
    fit: (Matrix3<f64>, Vector3<f64>),
    /// (σ_n / σ)².
    scale: f64,
    unseen: UnseenAt,
}

impl Predictor<'_> {
    /// Predicted 95 % error (mm) at hole `p` (in {P}).
    pub fn at(&self, p: &Vector3<f64>) -> f64 {
        let m = self.model;
        let x = self.b_t_p.0 * p + self.b_t_p.1;
        // RigidFit::position_covariance at x, with the fit's rotation as a matrix.
        let b = skew(&(self.fit.0 * x + self.fit.1 - m.fit.centroid));
        let tre = b * m.fit.rotation_covariance * b.transpose() + m.fit.centroid_covariance;
        let added = tre * self.scale + self.unseen.covariance(&x, &m.centroid);
        (m.rehearsed_95_mm.powi(2) + radius_95(&added).powi(2)).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Cholesky, Isometry3, Point3};
    use rand::seq::index::sample;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};
    use reentry_metrology::geometry::fit::{FitOptions, rigid_fit};

    /// A flat 2000 × 1000 mm panel: a grid of work holes and a grid of candidates.
    fn panel(nx: usize, ny: usize) -> Vec<Vector3<f64>> {
        let mut out = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                out.push(Vector3::new(
                    2000.0 * i as f64 / (nx - 1) as f64,
                    1000.0 * j as f64 / (ny - 1) as f64,
                    0.0,
                ));
            }
        }
        out
    }

    fn model() -> ErrorModel {
        ErrorModel::isotropic(0.2, 0.15)
    }

    #[test]
    fn tre_equals_the_fits_position_covariance() {
        // A rigid fit with known σ through noise-free points: its TRE is ours, rotated.
        let refs = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(1500.0, 100.0, 20.0),
            Vector3::new(200.0, 900.0, -30.0),
            Vector3::new(1800.0, 1000.0, 10.0),
            Vector3::new(900.0, 500.0, 150.0),
        ];
        let t = Isometry3::new(
            Vector3::new(2300.0, 1000.0, 700.0),
            Vector3::new(0.3, -1.2, 0.7),
        );
        let to: Vec<Vector3<f64>> = refs.iter().map(|p| (t * Point3::from(*p)).coords).collect();
        let fit = rigid_fit(
            &refs,
            &to,
            None,
            &FitOptions {
                sigma_mm: Some(0.2),
                ..Default::default()
            },
        )
        .unwrap();
        let reg = Registration::new(&refs, 0.2).unwrap();
        let r = t.rotation.to_rotation_matrix().into_inner();
        for x in [
            Vector3::new(-300.0, 1200.0, 0.0),
            Vector3::new(1000.0, 400.0, 0.0),
        ] {
            let ours = r * reg.tre(&x) * r.transpose();
            let theirs = fit.position_covariance(&x);
            assert!((ours - theirs).abs().max() < 1e-12 * theirs.abs().max().max(1.0));
        }
    }

    /// The product best-fit's 6×6 covariance propagated to a point is the fit's own
    /// position covariance (in {M} axes), rotated into B; the unseen budget adds the
    /// reflector offset isotropically and the part's strain along x − c.
    #[test]
    fn unseen_budget_propagates_the_product_fit() {
        let p: Vec<Vector3<f64>> = [
            (0.0, 0.0, 0.0),
            (2000.0, 0.0, 10.0),
            (2000.0, 1100.0, -20.0),
            (0.0, 1100.0, 5.0),
            (1000.0, 550.0, 40.0),
        ]
        .iter()
        .map(|&(x, y, z)| Vector3::new(x, y, z))
        .collect();
        let m_t_p = Isometry3::new(
            Vector3::new(11_000.0, 6000.0, 100.0),
            Vector3::new(0.01, -0.02, 1.1),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let m: Vec<Vector3<f64>> = p
            .iter()
            .map(|x| {
                let n = Vector3::from_fn(|_, _| StandardNormal.sample(&mut rng));
                (m_t_p * Point3::from(*x)).coords + n * 0.03
            })
            .collect();
        let fit = rigid_fit(&p, &m, None, &FitOptions::default()).unwrap();
        let b_t_p = Isometry3::new(
            Vector3::new(2500.0, -900.0, 400.0),
            Vector3::new(0.0, 0.0, 0.4),
        );
        for hole in [
            Vector3::new(1500.0, 300.0, 0.0),
            Vector3::new(-200.0, 1300.0, 0.0),
        ] {
            let x = (b_t_p * Point3::from(hole)).coords;
            let ours = product_position_covariance(&fit.covariance, &fit.transform, &b_t_p, &x);
            let r = (b_t_p.rotation * fit.transform.rotation.inverse())
                .to_rotation_matrix()
                .into_inner();
            let theirs = r * fit.position_covariance(&hole) * r.transpose();
            assert!(
                (ours - theirs).abs().max() < 1e-9 * theirs.abs().max(),
                "{ours} {theirs}"
            );
            let budget = UnseenBudget {
                product: None,
                tcp_offset_sigma_mm: 0.02,
                part_strain_sigma: 23e-6,
            };
            let c = x - Vector3::new(500.0, 0.0, 0.0);
            let cov = budget.covariance(&b_t_p, &x, &(x - c));
            let expected = 3.0 * 0.02f64.powi(2) + (23e-6 * c.norm()).powi(2);
            assert!((cov.trace() - expected).abs() < 1e-15, "{cov}");
            // Along x − c the strain adds; across it only the offset.
            let u = c.normalize();
            assert!(
                ((u.transpose() * cov * u)[(0, 0)] - 0.02f64.powi(2) - (23e-6 * c.norm()).powi(2))
                    .abs()
                    < 1e-15
            );
        }
    }

    /// The rule that adds an independent error to the rehearsed quantile Q: with e⁰ and
    /// the addition d both isotropic Gaussian (sd s and c per axis), Q from 50 e⁰ and the
    /// addition's 95 % radius in quadrature cover a new e⁰ + d 95 % of the time; adding
    /// d's expected square (its trace, the rule before) under-covers. Tolerance: 4
    /// binomial sd of the pooled fraction (the draws are independent).
    #[test]
    fn an_addition_adds_its_95_radius_in_quadrature() {
        let refs = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(2000.0, 0.0, 0.0),
            Vector3::new(0.0, 1000.0, 0.0),
            Vector3::new(2000.0, 1000.0, 0.0),
        ];
        let fit = rigid_fit(&refs, &refs, None, &FitOptions::default()).unwrap();
        let (s, c) = (0.1, 0.08);
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let mut g = |sd: f64| -> Vector3<f64> {
            Vector3::from_fn(|_, _| StandardNormal.sample(&mut rng)) * sd
        };
        let n = 20_000;
        let (mut ours, mut trace) = (0usize, 0usize);
        for _ in 0..n {
            let mut e0: Vec<f64> = (0..50).map(|_| g(s).norm()).collect();
            e0.sort_by(f64::total_cmp);
            let model = RehearsalModel {
                rehearsed_95_mm: prediction_quantile(&e0, 0.95),
                sigma_new_mm: 0.0,
                most_changed: None,
                most_changed_mm: 0.0,
                fit: fit.clone(),
                centroid: Vector3::zeros(),
                unseen: UnseenBudget {
                    product: None,
                    tcp_offset_sigma_mm: c,
                    part_strain_sigma: 0.0,
                },
            };
            let e = (g(s) + g(c)).norm();
            let r = model.predicted_95(&Transform::identity(), &Vector3::new(500.0, 300.0, 0.0));
            ours += usize::from(e <= r);
            let r_trace = (model.rehearsed_95_mm.powi(2) + 3.0 * c * c).sqrt();
            trace += usize::from(e <= r_trace);
        }
        let sd = (0.95f64 * 0.05 / n as f64).sqrt();
        let (f, ft) = (ours as f64 / n as f64, trace as f64 / n as f64);
        assert!((f - 0.95).abs() < 4.0 * sd, "quadrature of 95 % radii: {f}");
        assert!(ft < 0.95 - 4.0 * sd, "trace rule: {ft}");
    }

    #[test]
    fn collinear_references_are_refused() {
        let line: Vec<Vector3<f64>> = (0..4)
            .map(|i| Vector3::new(100.0 * i as f64, 0.0, 0.0))
            .collect();
        assert!(Registration::new(&line, 0.1).is_none());
        assert!(Registration::new(&line[..2], 0.1).is_none());
        assert!(worst_case(&line, &panel(3, 3), &model()).is_none());
    }

    #[test]
    fn spread_out_beats_clustered() {
        let work = panel(21, 11);
        // Candidates: the four corners and a tight cluster of 4 near the centre.
        let mut cand = vec![
            Vector3::new(0.0, 0.0, 0.0),
            Vector3::new(2000.0, 0.0, 0.0),
            Vector3::new(0.0, 1000.0, 0.0),
            Vector3::new(2000.0, 1000.0, 0.0),
        ];
        for (dx, dy) in [(0.0, 0.0), (60.0, 0.0), (0.0, 60.0), (60.0, 60.0)] {
            cand.push(Vector3::new(970.0 + dx, 470.0 + dy, 0.0));
        }
        let a = advise(&cand, &work, 4, &model()).unwrap();
        assert_eq!(a.chosen, vec![0, 1, 2, 3]);
        assert_eq!(a.search, Search::Exhaustive);
        let clustered = worst_case(&cand[4..], &work, &model()).unwrap().0;
        assert!(
            a.predicted_max_error_mm < clustered / 3.0,
            "{a:?} vs {clustered}"
        );
        // The worst case of the corners is at the panel's edge, not inside.
        let w = work[a.worst_work_hole];
        assert!(
            w.x == 0.0 || w.x == 2000.0 || w.y == 0.0 || w.y == 1000.0,
            "{w}"
        );
    }

    #[test]
    fn choice_beats_every_random_subset_in_a_sample() {
        let work = panel(25, 13);
        let cand = panel(16, 9);
        let m = model();
        let a = advise(&cand, &work, 6, &m).unwrap();
        assert_eq!(a.search, Search::GreedyExchange);
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        for _ in 0..300 {
            let s: Vec<Vector3<f64>> = sample(&mut rng, cand.len(), 6)
                .iter()
                .map(|i| cand[i])
                .collect();
            if let Some((v, _)) = worst_case(&s, &work, &m) {
                assert!(
                    a.predicted_max_error_mm <= v + 1e-12,
                    "{v} < {}",
                    a.predicted_max_error_mm
                );
            }
        }
        // The paper-like layout (corners + edge midpoints) is no better either.
        let p = paper_like(&cand, &work, 6);
        let pv = worst_case(&p.iter().map(|&i| cand[i]).collect::<Vec<_>>(), &work, &m)
            .unwrap()
            .0;
        assert!(a.predicted_max_error_mm <= pv + 1e-12);
        // Exchange improves on greedy or equals it.
        assert!(a.predicted_max_error_mm <= a.greedy_max_error_mm + 1e-12);
    }

    #[test]
    fn exchange_reaches_the_exhaustive_optimum_on_small_sets() {
        // 12 scattered candidates, k = 4: 495 subsets, enumerated; greedy + exchange on
        // the same problem (forced by calling the internals) must not be worse than greedy
        // and, here, reach the optimum.
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let work = panel(11, 6);
        let m = model();
        for _ in 0..5 {
            let cand: Vec<Vector3<f64>> = (0..12)
                .map(|_| {
                    Vector3::new(
                        rng.random_range(0.0..2000.0),
                        rng.random_range(0.0..1000.0),
                        0.0,
                    )
                })
                .collect();
            let best = advise(&cand, &work, 4, &m).unwrap();
            assert_eq!(best.search, Search::Exhaustive);
            let obj = Objective {
                candidates: &cand,
                screen: work.clone(),
                model: &m,
            };
            let g = greedy(&obj, 4);
            let (x, _) = exchange(&obj, &g);
            let (fg, fx) = (obj.value(&g), obj.value(&x));
            assert!(fx <= fg);
            // Exhaustive is optimal: nothing beats it.
            assert!(best.predicted_max_error_mm <= fx + 1e-12);
        }
    }

    #[test]
    fn screening_finds_the_true_worst_case() {
        // A curved panel: the worst case over all work holes equals the advisor's figure.
        let work: Vec<Vector3<f64>> = panel(30, 15)
            .into_iter()
            .map(|p| Vector3::new(p.x, p.y, -(p.x - 1000.0).powi(2) / 6000.0))
            .collect();
        let cand: Vec<Vector3<f64>> = work.iter().step_by(7).copied().collect();
        let m = ErrorModel::isotropic(0.2, 0.0);
        let a = advise(&cand, &work, 5, &m).unwrap();
        let refs: Vec<Vector3<f64>> = a.chosen.iter().map(|&i| cand[i]).collect();
        let (v, i) = worst_case(&refs, &work, &m).unwrap();
        assert_eq!(i, a.worst_work_hole);
        assert!((v - a.predicted_max_error_mm).abs() < 1e-12 * v);
        // Brute force over every work hole gives the same worst case.
        let all = error_map(&refs, &work, &m).unwrap();
        assert_eq!(all.iter().cloned().fold(0.0, f64::max), v);
    }

    #[test]
    fn fast_radius_equals_the_geometry_one() {
        use reentry_metrology::geometry::fit::radius_95 as slow;
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        for _ in 0..200 {
            let a = Matrix3::from_fn(|_, _| rng.random_range(-1.0..1.0));
            let mut c = a * a.transpose();
            if rng.random_bool(0.3) {
                c = Matrix3::identity() * 0.04 + c * 1e-3;
            }
            let (f, s) = (radius_95(&c), slow(&c));
            assert!((f - s).abs() < 1e-6 * s, "{f} vs {s}");
        }
        assert_eq!(radius_95(&Matrix3::zeros()), 0.0);
    }

    #[test]
    fn bad_requests_are_refused() {
        let work = panel(3, 3);
        assert!(matches!(
            advise(&work, &work, 2, &model()),
            Err(AdvisorError::BadK { .. })
        ));
        assert!(matches!(
            advise(&work, &work, 10, &model()),
            Err(AdvisorError::BadK { .. })
        ));
        assert!(matches!(
            advise(&work, &[], 3, &model()),
            Err(AdvisorError::NoWorkHoles)
        ));
        let bad = ErrorModel::isotropic(0.0, 0.1);
        assert!(matches!(
            advise(&work, &work, 3, &bad),
            Err(AdvisorError::BadModel(_))
        ));
        let line: Vec<Vector3<f64>> = (0..5)
            .map(|i| Vector3::new(10.0 * i as f64, 0.0, 0.0))
            .collect();
        assert!(matches!(
            advise(&line, &work, 3, &model()),
            Err(AdvisorError::Degenerate)
        ));
    }

    #[test]
    fn paper_like_is_corners_and_edge_midpoints() {
        let work = panel(21, 11);
        let cand = panel(5, 3);
        let p = paper_like(&cand, &work, 6);
        let mut xy: Vec<(i64, i64)> = p
            .iter()
            .map(|&i| (cand[i].x as i64, cand[i].y as i64))
            .collect();
        xy.sort_unstable();
        assert_eq!(
            xy,
            vec![
                (0, 0),
                (0, 1000),
                (1000, 0),
                (1000, 1000),
                (2000, 0),
                (2000, 1000)
            ]
        );
    }

    fn nrm(rng: &mut ChaCha8Rng) -> f64 {
        StandardNormal.sample(rng)
    }

    /// Draw `n` errors from N(0, cov) and count how often |e| ≤ radius_95(cov).
    fn gaussian_coverage(cov: &Matrix3<f64>, radius: f64, n: usize, seed: u64) -> Coverage {
        let l = Cholesky::new(*cov).unwrap().l();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut c = Coverage::default();
        for _ in 0..n {
            let z = Vector3::from_fn(|_, _| nrm(&mut rng));
            c.add((l * z).norm(), radius);
        }
        c
    }

    #[test]
    fn coverage_of_gaussian_errors_is_95_percent_within_its_binomial_sd() {
        let n = 20_000;
        // radius_95 is exact for isotropic and two-equal-eigenvalue covariances.
        let iso = Matrix3::identity() * 0.04;
        let flat = Matrix3::from_diagonal(&Vector3::new(0.04, 0.04, 0.0004));
        for (k, cov) in [iso, flat].iter().enumerate() {
            let c = gaussian_coverage(cov, radius_95(cov), n, 10 + k as u64);
            assert_eq!(c.n, n);
            let sd = c.binomial_sd(0.95);
            assert!(
                (c.fraction() - 0.95).abs() < 3.0 * sd,
                "{k}: {} ± {sd}",
                c.fraction()
            );
        }
        // A general anisotropic covariance: the radius is approximate, its true coverage
        // here is 0.9513 (10⁶ independent draws, sd 0.0002), so 0.002 of bias plus the
        // sampling band.
        let a = Matrix3::new(0.05, 0.01, 0.0, 0.01, 0.02, 0.004, 0.0, 0.004, 0.01);
        let c = gaussian_coverage(&a, radius_95(&a), n, 12);
        assert!(
            (c.fraction() - 0.95).abs() < 0.002 + 3.0 * c.binomial_sd(0.95),
            "{}",
            c.fraction()
        );
        // A radius 20 % too small is caught: its coverage is far below 95 %.
        let c = gaussian_coverage(&iso, 0.8 * radius_95(&iso), n, 13);
        assert!(
            c.fraction() < 0.95 - 10.0 * c.binomial_sd(0.95),
            "{}",
            c.fraction()
        );
        // Bookkeeping.
        let c = Coverage::of(&[0.1, 0.3, f64::NAN], &[0.2, 0.2, 1.0]);
        assert_eq!((c.n, c.covered), (3, 1));
        assert_eq!(c.merged(c), Coverage { n: 6, covered: 2 });
    }

    #[test]
    fn positioning_covariance_recovers_a_known_sigma() {
        // 400 validation points over the panel with isotropic 0.15 mm errors and a rigid
        // offset: Σ ≈ 0.0225·I (each diagonal from 3n − 6 dof: rel. sd ≈ √(2/398) ≈ 7 %).
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let nominal: Vec<Vector3<f64>> = (0..400)
            .map(|_| {
                Vector3::new(
                    rng.random_range(0.0..2000.0),
                    rng.random_range(0.0..1000.0),
                    rng.random_range(-100.0..0.0),
                )
            })
            .collect();
        let t = Isometry3::new(Vector3::new(0.5, -0.3, 0.2), Vector3::new(0.0, 0.0, 1e-4));
        let measured: Vec<Vector3<f64>> = nominal
            .iter()
            .map(|p| (t * Point3::from(*p)).coords + Vector3::from_fn(|_, _| 0.15 * nrm(&mut rng)))
            .collect();
        let (s, dof) = positioning_covariance(&nominal, &measured).unwrap();
        assert_eq!(dof, 1194);
        for i in 0..3 {
            assert!((s[(i, i)] - 0.0225).abs() < 0.0225 * 0.25, "{s}");
        }
        assert!(positioning_covariance(&nominal[..2], &measured[..2]).is_none());
    }

    /// The predictor (rotations as matrices, the product best-fit's blocks turned into B
    /// once) against the direct formulas: `product_position_covariance`'s propagation and
    /// `RigidFit::position_covariance`. Each product rounds to a few ulp of its largest
    /// term, so the covariances agree to 64 ulp of |u|²‖A‖ + 2|u|‖B‖ + ‖D‖ (u the hole's
    /// offset from {P}'s origin); r95² = g·χ²ₕ moves by at most 8·√3 times the covariance's
    /// change (χ²₃ 95 % < 8), and r = √(Q² + r95²) by that over 2r.
    #[test]
    fn the_predictor_is_the_direct_formula_to_rounding() {
        let p: Vec<Vector3<f64>> = panel(3, 2);
        let m_t_p = Isometry3::new(
            Vector3::new(9000.0, 4000.0, 200.0),
            Vector3::new(0.01, -0.02, 1.3),
        );
        let b_t_p = Isometry3::new(
            Vector3::new(2500.0, -900.0, 400.0),
            Vector3::new(0.002, 0.001, 0.4),
        );
        let mut rng = ChaCha8Rng::seed_from_u64(31);
        let noisy = |t: &Isometry3<f64>, rng: &mut ChaCha8Rng| -> Vec<Vector3<f64>> {
            p.iter()
                .map(|x| (t * Point3::from(*x)).coords + Vector3::from_fn(|_, _| 0.03 * nrm(rng)))
                .collect()
        };
        let product =
            rigid_fit(&p, &noisy(&m_t_p, &mut rng), None, &FitOptions::default()).unwrap();
        let x_of = |h: &Vector3<f64>| (b_t_p * Point3::from(*h)).coords;
        let xs: Vec<Vector3<f64>> = p.iter().map(x_of).collect();
        let dt = Isometry3::new(Vector3::new(2.0, -1.5, 0.5), Vector3::new(1e-3, 0.0, 2e-3));
        // Rehearsal readings at the holes (B), then the re-entry's with fresh noise.
        let jitter =
            |v: &Vector3<f64>, rng: &mut ChaCha8Rng| v + Vector3::from_fn(|_, _| 0.03 * nrm(rng));
        let q0: Vec<Vector3<f64>> = xs.iter().map(|x| jitter(x, &mut rng)).collect();
        let q: Vec<Vector3<f64>> = q0
            .iter()
            .map(|v| jitter(&(dt * Point3::from(*v)).coords, &mut rng))
            .collect();
        let fit = rigid_fit(&xs, &q, None, &FitOptions::default()).unwrap();
        let validation: Vec<(Vector3<f64>, Vector3<f64>)> = p
            .iter()
            .map(|h| (*h, Vector3::new(0.05, -0.02, 0.01)))
            .collect();
        let unseen = UnseenBudget {
            product: Some((product.covariance, product.transform)),
            tcp_offset_sigma_mm: 0.02,
            part_strain_sigma: 23e-6,
        };
        let m = RehearsalModel::new(&xs, &q0, &q, &fit, &b_t_p, &validation)
            .unwrap()
            .with_unseen(unseen);
        assert!(m.sigma_new_mm > 0.0, "{m:?}");
        let c6 = &product.covariance;
        let norm = |i: usize, j: usize| c6.fixed_view::<3, 3>(i, j).norm();
        let predictor = m.predictor(&b_t_p);
        for h in panel(5, 4) {
            let x = x_of(&h);
            let u = (x - b_t_p.translation.vector).norm();
            let bound =
                64.0 * f64::EPSILON * (u * u * norm(0, 0) + 2.0 * u * norm(0, 3) + norm(3, 3));
            let direct = product_position_covariance(c6, &product.transform, &b_t_p, &x);
            let ours = ProductInBase::new(c6, &product.transform, &b_t_p).at(&x);
            assert!((ours - direct).norm() <= bound, "{ours} vs {direct}");
            let scale = (m.sigma_new_mm / m.fit.sigma_mm).powi(2);
            let added = m.fit.position_covariance(&x) * scale
                + Matrix3::identity() * 0.02f64.powi(2)
                + (x - m.centroid) * (x - m.centroid).transpose() * 23e-6f64.powi(2)
                + direct;
            let r = (m.rehearsed_95_mm.powi(2) + radius_95(&added).powi(2)).sqrt();
            let tol = 8.0 * 3f64.sqrt() * bound / (2.0 * r);
            assert!(
                (predictor.at(&h) - r).abs() <= tol,
                "{} vs {r}",
                predictor.at(&h)
            );
            assert_eq!(predictor.at(&h), m.predicted_95(&b_t_p, &h));
        }
    }

    #[test]
    fn rehearsal_model_sees_what_changed_since_the_rehearsal() {
        // Six reference holes on a panel, rehearsal readings q⁰ = T0·p + arm error ε; after
        // a re-entry ΔT the readings are ΔT·(T0·p + ε) (the same arm error) — nothing
        // changed: σ_n ≈ 0 — then one hole's reading moves 2 mm: σ_n grows, that hole is
        // named.
        let p: Vec<Vector3<f64>> = panel(3, 2)
            .iter()
            .map(|x| x + Vector3::new(1000.0, -500.0, 300.0))
            .collect();
        let t0 = Isometry3::new(
            Vector3::new(0.05, -0.03, 0.02),
            Vector3::new(0.0, 0.0, 2e-5),
        );
        let dt = Isometry3::new(Vector3::new(2.0, -1.5, 0.5), Vector3::new(1e-3, 0.0, 2e-3));
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let q0: Vec<Vector3<f64>> = p
            .iter()
            .map(|x| (t0 * Point3::from(*x)).coords + Vector3::from_fn(|_, _| 0.1 * nrm(&mut rng)))
            .collect();
        let q: Vec<Vector3<f64>> = q0.iter().map(|x| (dt * Point3::from(*x)).coords).collect();
        let b_t_p = Isometry3::new(Vector3::new(1000.0, -500.0, 300.0), Vector3::zeros());
        // Eq. 22 error vectors: 19 of 0.1·k mm along x.
        let validation: Vec<(Vector3<f64>, Vector3<f64>)> = (1..=19)
            .map(|k| {
                (
                    Vector3::new(100.0 * k as f64, 500.0, 0.0),
                    Vector3::new(0.01 * k as f64, 0.0, 0.0),
                )
            })
            .collect();
        let opts = FitOptions::default();
        let fit = rigid_fit(&p, &q, None, &opts).unwrap();
        let m = RehearsalModel::new(&p, &q0, &q, &fit, &b_t_p, &validation).unwrap();
        // Only the residuals' rotation by ΔT differs: |angle ΔT|·|r| ≈ 2e-3 · 0.2 mm.
        assert!(m.sigma_new_mm < 1e-3, "{m:?}");
        assert!(m.consistent(0.025));
        // Q of 19 rehearsed errors at 95 % is the largest (rank 19 of 19): e_j moved by
        // the rehearsal fit's T0 (B_T_P has no rotation here).
        let t0_hat = rigid_fit(&p, &q0, None, &opts).unwrap().transform;
        let largest = validation
            .iter()
            .map(|(pj, e)| {
                let x = b_t_p * Point3::from(*pj);
                (e + (t0_hat * x - x)).norm()
            })
            .fold(0.0, f64::max);
        assert!((m.rehearsed_95_mm - largest).abs() < 1e-12, "{m:?}");
        assert!(
            (m.predicted_95(&b_t_p, &Vector3::new(0.0, 0.0, 0.0)) - m.rehearsed_95_mm).abs() < 1e-6
        );
        let mut moved = q.clone();
        moved[4].z += 2.0;
        let fit = rigid_fit(&p, &moved, None, &opts).unwrap();
        let m = RehearsalModel::new(&p, &q0, &moved, &fit, &b_t_p, &validation).unwrap();
        assert_eq!(m.most_changed, Some(4));
        assert!(!m.consistent(0.025), "{m:?}");
        assert!(m.predicted_95(&b_t_p, &Vector3::new(0.0, 0.0, 0.0)) > m.rehearsed_95_mm);
        // Mismatched inputs and no validation are refused.
        assert!(RehearsalModel::new(&p[..5], &q0, &q, &fit, &b_t_p, &validation).is_none());
        assert!(RehearsalModel::new(&p, &q0, &q, &fit, &b_t_p, &[]).is_none());
    }

    #[test]
    fn map_svg_has_one_dot_per_hole_and_the_marks() {
        let work = panel(5, 3);
        let vals: Vec<f64> = (0..work.len()).map(|i| i as f64 * 0.01).collect();
        let svg = error_map_svg("map <test>", &work, &vals, &[("R1".into(), work[0])]);
        assert_eq!(svg.matches("<title>").count(), work.len());
        assert!(svg.contains("map &lt;test&gt;"));
        assert!(svg.contains(">R1<"));
        assert!(svg.ends_with("</svg>\n"));
        assert_eq!(heat(0.0), "#313695");
        assert_eq!(heat(1.0), "#d73027");
    }
}
