//! 3D circle fit: the plane by SVD of the centred points, an algebraic circle in that
//! plane by the Hyper fit (Al-Sharadqah & Chernov 2009: no essential bias, so it stays
//! good on short arcs where Kåsa's fit shrinks the radius), then a geometric
//! Levenberg–Marquardt over centre, normal and radius with two residuals per point — the
//! in-plane radial distance and the out-of-plane distance. Reports centre, unit normal,
//! radius, rms, arc span and their standard deviations from σ²·(JᵀJ)⁻¹.
//!
//! # Noise model and σ
//! Each point has isotropic Gaussian noise of sd σ per coordinate; both residuals then
//! have variance σ² (the tangential component does not enter), so σ is given or estimated
//! as √(RSS/(2n − 6)) and floored at [`CircleOptions::min_sigma_mm`].
//!
//! # Refusals
//! Fewer than 4 points (3 define a circle exactly and leave nothing to check it); NaN/∞;
//! collinear or coincident points; and a fit whose predicted centre sd (√trace) exceeds
//! [`CircleOptions::max_center_sd_mm`] or whose normal sd exceeds
//! [`CircleOptions::max_normal_sd_deg`] — an arc too short (or too noisy) for the stated
//! accuracy.
//!
//! # Normal's sign
//! The normal follows the right-hand rule of the points' order (the points turn
//! counter-clockwise about it as the index grows); [`super::base`] fixes the physical sign
//! from the commanded joint angles. Points are only flagged (χ²(2) test of each point's
//! distance at the Bonferroni level α/n), never removed.

use super::{FitError, principal_axes, stats};
use nalgebra::{Matrix4, Matrix6, SymmetricEigen, Unit, Vector3, Vector4, Vector6};

/// Options of [`fit_circle`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CircleOptions {
    /// Known sd of a point per coordinate, mm; `None`: estimate from the residuals.
    pub sigma_mm: Option<f64>,
    /// Floor for an estimated σ, mm.
    pub min_sigma_mm: f64,
    /// Refuse when the centre's predicted sd (√ of the covariance's trace) exceeds this, mm.
    pub max_center_sd_mm: f64,
    /// Refuse when the normal's predicted sd exceeds this, degrees.
    pub max_normal_sd_deg: f64,
    /// Levenberg–Marquardt iteration limit.
    pub max_iterations: usize,
    /// Family-wise false-alarm probability of the per-point outlier flag.
    pub outlier_alpha: f64,
}

impl Default for CircleOptions {
    fn default() -> Self {
        Self {
            sigma_mm: None,
            min_sigma_mm: 0.001,
            max_center_sd_mm: 1.0,
            max_normal_sd_deg: 0.05,
            max_iterations: 200,
            outlier_alpha: 0.01,
        }
    }
}

/// A fitted 3D circle.
#[derive(Debug, Clone, PartialEq)]
pub struct Circle {
    /// Centre, mm.
    pub center: Vector3<f64>,
    /// Unit normal (right-hand rule of the points' order).
    pub normal: Unit<Vector3<f64>>,
    /// Radius, mm.
    pub radius: f64,
    /// RMS of the 3D distances of the points from the circle, mm.
    pub rms_mm: f64,
    /// Largest distance of a point from the circle, mm.
    pub max_residual_mm: f64,
    /// The arc the points cover: 360° minus the largest angular gap between neighbours.
    pub arc_deg: f64,
    /// Per point: 3D distance from the circle, mm.
    pub residuals: Vec<f64>,
    /// Per point: in-plane radial residual (distance from the axis minus the radius), mm.
    pub radial: Vec<f64>,
    /// Per point: signed distance from the circle's plane along the normal, mm.
    pub axial: Vec<f64>,
    /// Per point: fails the χ²(2) test of its distance.
    pub outlier: Vec<bool>,
    /// The σ the covariance uses: given, or the estimate floored at `min_sigma_mm`.
    pub sigma_mm: f64,
    /// The raw estimate √(RSS/(2n − 6)), mm.
    pub sigma_estimate_mm: f64,
    /// Whether σ was estimated.
    pub sigma_estimated: bool,
    /// Standard deviation of each centre coordinate, mm.
    pub center_sd_mm: Vector3<f64>,
    /// Standard deviation of the normal's direction (√ of the two tilt variances), deg.
    pub normal_sd_deg: f64,
    /// Standard deviation of the radius, mm.
    pub radius_sd_mm: f64,
    /// 6×6 covariance of (centre x, y, z in mm; normal tilts towards `tangent[0]` and
    /// `tangent[1]` in rad; radius in mm). A tilt (a, b) means the normal
    /// normalize(n + a·t₀ + b·t₁).
    pub covariance: Matrix6<f64>,
    /// Orthonormal tangent basis of the tilts, with tangent[0] × tangent[1] = normal.
    pub tangent: [Vector3<f64>; 2],
    /// Levenberg–Marquardt iterations used.
    pub iterations: usize,
}

impl Circle {
    /// The phase (rad) of a point about the centre, counter-clockwise about the normal from
    /// `tangent[0]`.
    pub fn phase(&self, p: &Vector3<f64>) -> f64 {
        let d = p - self.center;
        d.dot(&self.tangent[1]).atan2(d.dot(&self.tangent[0]))
    }
}

/// A unit vector perpendicular to `n`.
fn perpendicular(n: &Vector3<f64>) -> Vector3<f64> {
    let k = n.iamin();
    let mut a = Vector3::zeros();
    a[k] = 1.0;
    let v = a - n * n.dot(&a);
    v / v.norm()
}

/// Hyper algebraic circle fit in 2D: (centre u, centre v, radius), or `None` when the
/// points do not determine a finite circle.
pub fn hyper_fit(u: &[f64], v: &[f64]) -> Option<(f64, f64, f64)> {
    let n = u.len().min(v.len());
    if n < 3 {
        return None;
    }
    let nf = n as f64;
    let mu = u.iter().take(n).sum::<f64>() / nf;
    let mv = v.iter().take(n).sum::<f64>() / nf;
    let s = (u
        .iter()
        .zip(v)
        .map(|(a, b)| (a - mu).powi(2) + (b - mv).powi(2))
        .sum::<f64>()
        / nf)
        .sqrt();
    if !(s > 0.0 && s.is_finite()) {
        return None;
    }
    let mut g = Matrix4::zeros();
    let mut mean = Vector4::zeros();
    for (a, b) in u.iter().zip(v) {
        let (x, y) = ((a - mu) / s, (b - mv) / s);
        let row = Vector4::new(x * x + y * y, x, y, 1.0);
        g += row * row.transpose();
        mean += row;
    }
    mean /= nf;
    let e = SymmetricEigen::new(g);
    let (lmax, kmin) = (e.eigenvalues.max(), e.eigenvalues.imin());
    let a = if e.eigenvalues[kmin] <= 1e-14 * lmax {
        e.eigenvectors.column(kmin).into_owned()
    } else {
        let sq = e.eigenvalues.map(|l| l.max(0.0).sqrt());
        let w = e.eigenvectors * Matrix4::from_diagonal(&sq) * e.eigenvectors.transpose();
        let winv = e.eigenvectors
            * Matrix4::from_diagonal(&sq.map(|l| 1.0 / l))
            * e.eigenvectors.transpose();
        let nmat = Matrix4::new(
            8.0 * mean[0],
            4.0 * mean[1],
            4.0 * mean[2],
            2.0,
            4.0 * mean[1],
            1.0,
            0.0,
            0.0,
            4.0 * mean[2],
            0.0,
            1.0,
            0.0,
            2.0,
            0.0,
            0.0,
            0.0,
        );
        let ninv = nmat.try_inverse()?;
        let k = w * ninv * w;
        let k = (k + k.transpose()) * 0.5;
        let ek = SymmetricEigen::new(k);
        let mut order = [0usize, 1, 2, 3];
        order.sort_by(|&i, &j| ek.eigenvalues[i].total_cmp(&ek.eigenvalues[j]));
        winv * ek.eigenvectors.column(order[1])
    };
    if a[0].abs() < f64::MIN_POSITIVE {
        return None;
    }
    let cu = -a[1] / (2.0 * a[0]);
    let cv = -a[2] / (2.0 * a[0]);
    let r2 = a[1] * a[1] + a[2] * a[2] - 4.0 * a[0] * a[3];
    let r = r2.max(0.0).sqrt() / (2.0 * a[0].abs());
    let out = (mu + s * cu, mv + s * cv, s * r);
    (out.0.is_finite() && out.1.is_finite() && out.2.is_finite() && out.2 > 0.0).then_some(out)
}

/// The circle state the geometric fit iterates on.
#[derive(Debug, Clone, Copy)]
struct State {
    c: Vector3<f64>,
    n: Vector3<f64>,
    r: f64,
    e1: Vector3<f64>,
    e2: Vector3<f64>,
}

impl State {
    fn new(c: Vector3<f64>, n: Vector3<f64>, r: f64, hint: Vector3<f64>) -> Self {
        let n = n.normalize();
        let mut e1 = hint - n * n.dot(&hint);
        if e1.norm() < 1e-6 {
            e1 = perpendicular(&n);
        }
        let e1 = e1.normalize();
        Self {
            c,
            n,
            r,
            e1,
            e2: n.cross(&e1),
        }
    }

    fn step(&self, d: &Vector6<f64>) -> Self {
        let n = self.n + self.e1 * d[3] + self.e2 * d[4];
        Self::new(
            self.c + Vector3::new(d[0], d[1], d[2]),
            n,
            self.r + d[5],
            self.e1,
        )
    }

    /// (radial, axial) residuals and their Jacobian rows for one point.
    fn point(&self, p: &Vector3<f64>) -> ([f64; 2], [Vector6<f64>; 2]) {
        let d = p - self.c;
        let h = d.dot(&self.n);
        let q = d - self.n * h;
        let rho = q.norm().max(1e-300);
        let u = q / rho;
        let (d1, d2) = (d.dot(&self.e1), d.dot(&self.e2));
        let jr = Vector6::new(-u.x, -u.y, -u.z, -h * d1 / rho, -h * d2 / rho, -1.0);
        let ja = Vector6::new(-self.n.x, -self.n.y, -self.n.z, d1, d2, 0.0);
        ([rho - self.r, h], [jr, ja])
    }

    /// (cost, JᵀJ, Jᵀf).
    fn normal_equations(&self, pts: &[Vector3<f64>]) -> (f64, Matrix6<f64>, Vector6<f64>) {
        let (mut cost, mut jtj, mut jtf) = (0.0, Matrix6::zeros(), Vector6::zeros());
        for p in pts {
            let (f, j) = self.point(p);
            for k in 0..2 {
                cost += f[k] * f[k];
                jtj += j[k] * j[k].transpose();
                jtf += j[k] * f[k];
            }
        }
        (cost, jtj, jtf)
    }

    fn cost(&self, pts: &[Vector3<f64>]) -> f64 {
        pts.iter()
            .map(|p| {
                let (f, _) = self.point(p);
                f[0] * f[0] + f[1] * f[1]
            })
            .sum()
    }
}

/// Geometric Levenberg–Marquardt from `s`; returns the last state, the iterations used
/// and whether it converged.
fn levenberg_marquardt(
    pts: &[Vector3<f64>],
    mut s: State,
    max_iterations: usize,
) -> (State, usize, bool) {
    let mut lambda = 1e-3;
    let (mut cost, mut jtj, mut jtf) = s.normal_equations(pts);
    for it in 1..=max_iterations {
        let mut a = jtj;
        for k in 0..6 {
            a[(k, k)] += lambda * jtj[(k, k)].max(1e-300);
        }
        let Some(ch) = a.cholesky() else {
            lambda *= 10.0;
            continue;
        };
        let d = ch.solve(&(-jtf));
        let cand = s.step(&d);
        let new_cost = cand.cost(pts);
        if new_cost.is_finite() && new_cost <= cost {
            let len_step = Vector3::new(d[0], d[1], d[2]).norm() + d[5].abs();
            let tilt_step = d[3].hypot(d[4]);
            let small = len_step <= 1e-12 * s.r.max(1.0) && tilt_step <= 1e-13;
            let flat = cost - new_cost <= 1e-15 * cost;
            s = cand;
            (cost, jtj, jtf) = s.normal_equations(pts);
            lambda = (lambda * 0.1).max(1e-12);
            if small || flat || cost == 0.0 {
                return (s, it, true);
            }
        } else {
            lambda *= 10.0;
            if lambda > 1e16 {
                // No descent direction left: at the minimum to rounding.
                return (s, it, true);
            }
        }
    }
    (s, max_iterations, false)
}

/// The arc covered by points at phases `ph` (rad): 2π minus the largest gap, in degrees.
fn arc_span_deg(mut ph: Vec<f64>) -> f64 {
    if ph.len() < 2 {
        return 0.0;
    }
    ph.sort_by(f64::total_cmp);
    let mut gap = ph[0] + std::f64::consts::TAU - ph[ph.len() - 1];
    for w in ph.windows(2) {
        gap = gap.max(w[1] - w[0]);
    }
    (std::f64::consts::TAU - gap).to_degrees()
}

/// Wrap an angle difference into (−π, π].
pub(crate) fn wrap(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let w = a - t * (a / t).round();
    if w <= -std::f64::consts::PI { w + t } else { w }
}

/// Refuses non-finite points, fewer than 4, and a σ that is not finite and positive.
fn check_points(points: &[Vector3<f64>], opts: &CircleOptions) -> Result<(), FitError> {
    let n = points.len();
    if let Some(index) = points.iter().position(|p| !p.iter().all(|c| c.is_finite())) {
        return Err(FitError::NonFinite { index });
    }
    if n < 4 {
        return Err(FitError::TooFewPoints { n, min: 4 });
    }
    if let Some(s) = opts.sigma_mm
        && !(s.is_finite() && s > 0.0)
    {
        return Err(FitError::Inconsistent {
            reason: format!("sigma must be finite and > 0, got {s}"),
        });
    }
    Ok(())
}

/// The start of the geometric fit: the points' plane and the algebraic (hyper) circle
/// in it; refuses collinear points and an unbounded radius.
fn initial_state(points: &[Vector3<f64>]) -> Result<State, FitError> {
    let n = points.len();
    // Plane.
    let (m, [l1, l2, _], [e1, _, n0]) = principal_axes(points);
    if l1.is_nan() || l1 <= 0.0 || l2 <= 1e-18 * l1 {
        return Err(FitError::Degenerate {
            reason: "the points are collinear (or coincide): they define no circle".into(),
        });
    }
    let e2 = n0.cross(&e1);
    let (u, v): (Vec<f64>, Vec<f64>) = points
        .iter()
        .map(|p| ((p - m).dot(&e1), (p - m).dot(&e2)))
        .unzip();
    let extent = (l1 / n as f64).sqrt();
    let Some((cu, cv, r0)) = hyper_fit(&u, &v).filter(|&(_, _, r)| r < 1e7 * extent) else {
        return Err(FitError::Degenerate {
            reason: "the points are nearly collinear: the circle's radius is unbounded".into(),
        });
    };
    Ok(State::new(m + e1 * cu + e2 * cv, n0, r0, e1))
}

/// A point's phase about the circle `s` (rad, from `e1` towards `e2`).
fn phase(s: &State, p: &Vector3<f64>) -> f64 {
    let d = p - s.c;
    d.dot(&s.e2).atan2(d.dot(&s.e1))
}

/// The circle with its normal oriented by the points' order (they turn positively).
fn oriented(points: &[Vector3<f64>], s: State) -> State {
    let turn: f64 = points
        .windows(2)
        .map(|w| wrap(phase(&s, &w[1]) - phase(&s, &w[0])))
        .sum();
    if turn < 0.0 {
        State::new(s.c, -s.n, s.r, s.e1)
    } else {
        s
    }
}

/// Per point: the radial and axial residuals and their length.
fn residuals(points: &[Vector3<f64>], s: &State) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
    let (mut radial, mut axial, mut residuals) = (vec![], vec![], vec![]);
    for p in points {
        let (f, _) = s.point(p);
        radial.push(f[0]);
        axial.push(f[1]);
        residuals.push(f[0].hypot(f[1]));
    }
    (radial, axial, residuals)
}

/// Fit a circle to 3D points; see the module docs.
pub fn fit_circle(points: &[Vector3<f64>], opts: &CircleOptions) -> Result<Circle, FitError> {
    let n = points.len();
    check_points(points, opts)?;
    let start = initial_state(points)?;
    let (s, iterations, converged) = levenberg_marquardt(points, start, opts.max_iterations);
    let s = oriented(points, s);

    let (cost, jtj, _) = s.normal_equations(points);
    let dof = 2 * n - 6;
    let sigma_estimate = (cost / dof as f64).sqrt();
    let sigma = opts
        .sigma_mm
        .unwrap_or_else(|| sigma_estimate.max(opts.min_sigma_mm));
    let Some(inv) = jtj.try_inverse() else {
        return Err(FitError::Degenerate {
            reason: "the circle's parameters are undetermined".into(),
        });
    };
    let cov = inv * (sigma * sigma);
    let center_sd = Vector3::new(cov[(0, 0)], cov[(1, 1)], cov[(2, 2)]).map(|v| v.max(0.0).sqrt());
    let normal_sd_deg = (cov[(3, 3)] + cov[(4, 4)]).max(0.0).sqrt().to_degrees();
    let center_sd_total = center_sd.norm();
    let arc_deg = arc_span_deg(points.iter().map(|p| phase(&s, p)).collect());
    // A fit that wanders without converging is almost always an arc too short to
    // determine the circle; say so when its sds confirm it.
    let too_short =
        !(center_sd_total <= opts.max_center_sd_mm && normal_sd_deg <= opts.max_normal_sd_deg);
    if !converged && !too_short {
        return Err(FitError::NoConvergence {
            what: "circle fit (Levenberg–Marquardt)",
            iterations,
        });
    }
    if too_short {
        return Err(FitError::ArcTooShort {
            arc_deg,
            center_sd_mm: center_sd_total,
            normal_sd_deg,
            max_center_sd_mm: opts.max_center_sd_mm,
            max_normal_sd_deg: opts.max_normal_sd_deg,
        });
    }
    let (radial, axial, residuals) = residuals(points, &s);
    let crit = stats::chi2_quantile(2.0, 1.0 - opts.outlier_alpha / n as f64) * sigma * sigma;
    let outlier = residuals.iter().map(|r| r * r > crit).collect();
    Ok(Circle {
        center: s.c,
        normal: Unit::new_normalize(s.n),
        radius: s.r,
        rms_mm: (cost / n as f64).sqrt(),
        max_residual_mm: residuals.iter().fold(0.0, |a: f64, &b| a.max(b)),
        arc_deg,
        residuals,
        radial,
        axial,
        outlier,
        sigma_mm: sigma,
        sigma_estimate_mm: sigma_estimate,
        sigma_estimated: opts.sigma_mm.is_none(),
        center_sd_mm: center_sd,
        normal_sd_deg,
        radius_sd_mm: cov[(5, 5)].max(0.0).sqrt(),
        covariance: cov,
        tangent: [s.e1, s.e2],
        iterations,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, Normal};

    struct Truth {
        c: Vector3<f64>,
        n: Vector3<f64>,
        r: f64,
        e1: Vector3<f64>,
        e2: Vector3<f64>,
    }

    fn truth(rng: &mut ChaCha8Rng, r: f64) -> Truth {
        let axis =
            Vector3::<f64>::new(rng.random(), rng.random(), rng.random()) - Vector3::repeat(0.5);
        let q = UnitQuaternion::from_scaled_axis(axis.normalize() * rng.random_range(0.0..3.0));
        let c = Vector3::new(8000.0, -6000.0, 1500.0)
            + Vector3::<f64>::new(rng.random(), rng.random(), rng.random()) * 1000.0;
        Truth {
            c,
            n: q * Vector3::z(),
            r,
            e1: q * Vector3::x(),
            e2: q * Vector3::y(),
        }
    }

    fn arc(t: &Truth, n: usize, start_deg: f64, span_deg: f64) -> Vec<Vector3<f64>> {
        (0..n)
            .map(|k| {
                let a = (start_deg + span_deg * k as f64 / (n - 1) as f64).to_radians();
                t.c + (t.e1 * a.cos() + t.e2 * a.sin()) * t.r
            })
            .collect()
    }

    fn add_noise(rng: &mut ChaCha8Rng, pts: &mut [Vector3<f64>], sigma: f64) {
        let nd = Normal::new(0.0, sigma).unwrap();
        for p in pts {
            *p += Vector3::new(nd.sample(rng), nd.sample(rng), nd.sample(rng));
        }
    }

    fn lax() -> CircleOptions {
        CircleOptions {
            max_center_sd_mm: 1e9,
            max_normal_sd_deg: 1e9,
            ..CircleOptions::default()
        }
    }

    #[test]
    fn hyper_is_exact_on_exact_points() {
        let u: Vec<f64> = (0..7).map(|k| 3.0 + 2.0 * (0.3 * k as f64).cos()).collect();
        let v: Vec<f64> = (0..7)
            .map(|k| -1.0 + 2.0 * (0.3 * k as f64).sin())
            .collect();
        let (cu, cv, r) = hyper_fit(&u, &v).unwrap();
        assert!((cu - 3.0).abs() < 1e-9 && (cv + 1.0).abs() < 1e-9 && (r - 2.0).abs() < 1e-9);
        assert!(hyper_fit(&[0.0, 1.0, 2.0], &[0.0, 1.0, 2.0]).is_none_or(|(_, _, r)| r > 1e6));
    }

    #[test]
    fn exact_on_noise_free_arcs() {
        let mut rng = ChaCha8Rng::seed_from_u64(20);
        for span in [10.0, 45.0, 120.0, 359.0] {
            let t = truth(&mut rng, 1200.0);
            let pts = arc(&t, 12, 17.0, span);
            let c = fit_circle(&pts, &lax()).unwrap();
            assert!(
                (c.center - t.c).norm() < 1e-7,
                "{span}: {}",
                (c.center - t.c).norm()
            );
            assert!((c.radius - t.r).abs() < 1e-7);
            assert!(
                (c.normal.into_inner() - t.n).norm() < 1e-10,
                "sign follows order"
            );
            assert!(c.max_residual_mm < 1e-8);
            // The span is 360° minus the largest gap between neighbours.
            let expect = f64::min(span, 360.0 - span / 11.0);
            assert!((c.arc_deg - expect).abs() < 1e-6, "{}", c.arc_deg);
        }
        // Reversed order flips the normal.
        let t = truth(&mut rng, 500.0);
        let mut pts = arc(&t, 9, 0.0, 90.0);
        pts.reverse();
        let c = fit_circle(&pts, &CircleOptions::default()).unwrap();
        assert!((c.normal.into_inner() + t.n).norm() < 1e-10);
        assert!((c.normal.into_inner() - c.tangent[0].cross(&c.tangent[1])).norm() < 1e-12);
    }

    /// Noisy arcs from 10° to 360°: errors against the predicted covariance. Over `trials`
    /// fits per arc the median centre error must lie within the predicted centre sd and the
    /// median standardised radius error |Δr|/sd must be near the normal distribution's
    /// 0.674 (per arc ±0.2, i.e. ±3.5 sampling sd at 200 trials; pooled over the arcs
    /// ±0.08, ±3 sd at 1200). Where the errors are small against the radius (all but the
    /// 10° arc at 20 µm, whose ~5 mm centre error bends the linearisation) the median
    /// squared Mahalanobis distance of all six parameters must be near χ²(6)'s median 5.35
    /// (sampling sd ≈ 0.29 at 200 trials; the band is about ±3.3 of those).
    #[test]
    fn noisy_arcs_match_predicted_sd() {
        let mut rng = ChaCha8Rng::seed_from_u64(21);
        let trials = 200;
        let mut pooled = vec![];
        for (span, sigma, full) in [
            (10.0, 0.02, false),
            (10.0, 0.002, true),
            (30.0, 0.02, true),
            (90.0, 0.02, true),
            (180.0, 0.02, true),
            (360.0, 0.02, true),
        ] {
            let (mut zr, mut d2, mut ce, mut sd) = (vec![], vec![], vec![], vec![]);
            for _ in 0..trials {
                let t = truth(&mut rng, 800.0);
                let n = 25;
                let span_pts = if span == 360.0 {
                    360.0 * 24.0 / 25.0
                } else {
                    span
                };
                let mut pts = arc(&t, n, rng.random_range(0.0..360.0), span_pts);
                add_noise(&mut rng, &mut pts, sigma);
                let c = fit_circle(&pts, &lax()).unwrap();
                zr.push((c.radius - t.r).abs() / c.radius_sd_mm);
                let n_hat = c.normal.into_inner();
                let nt = t.n / t.n.dot(&n_hat);
                let dp = Vector6::new(
                    c.center.x - t.c.x,
                    c.center.y - t.c.y,
                    c.center.z - t.c.z,
                    -nt.dot(&c.tangent[0]),
                    -nt.dot(&c.tangent[1]),
                    c.radius - t.r,
                );
                let inv = c.covariance.try_inverse().unwrap();
                d2.push((dp.transpose() * inv * dp)[0]);
                ce.push((c.center - t.c).norm());
                sd.push(c.center_sd_mm.norm());
            }
            let med = |v: &mut Vec<f64>| {
                v.sort_by(f64::total_cmp);
                v[v.len() / 2]
            };
            pooled.extend_from_slice(&zr);
            let (mzr, md2, mce, msd) = (med(&mut zr), med(&mut d2), med(&mut ce), med(&mut sd));
            assert!(
                (0.474..0.874).contains(&mzr),
                "{span}° σ {sigma}: median |Δr|/sd {mzr}"
            );
            assert!(
                mce < msd,
                "{span}° σ {sigma}: median centre error {mce} vs sd {msd}"
            );
            if full {
                assert!(
                    (4.4..6.4).contains(&md2),
                    "{span}° σ {sigma}: median Mahalanobis² {md2}"
                );
            }
        }
        pooled.sort_by(f64::total_cmp);
        let m = pooled[pooled.len() / 2];
        assert!((0.594..0.754).contains(&m), "pooled median |Δr|/sd {m}");
    }

    #[test]
    fn refusals() {
        let mut rng = ChaCha8Rng::seed_from_u64(22);
        let t = truth(&mut rng, 1000.0);
        let pts = arc(&t, 10, 0.0, 60.0);
        assert_eq!(
            fit_circle(&pts[..3], &CircleOptions::default()).unwrap_err(),
            FitError::TooFewPoints { n: 3, min: 4 }
        );
        let mut bad = pts.clone();
        bad[4].z = f64::NAN;
        assert_eq!(
            fit_circle(&bad, &CircleOptions::default()).unwrap_err(),
            FitError::NonFinite { index: 4 }
        );
        let line: Vec<_> = (0..8)
            .map(|k| Vector3::new(1.0, 2.0, 3.0) * k as f64 + Vector3::new(100.0, 0.0, 0.0))
            .collect();
        assert!(matches!(
            fit_circle(&line, &CircleOptions::default()),
            Err(FitError::Degenerate { .. })
        ));
        // A 2° arc of a 1 m circle with 20 µm noise: centre known to ~mm only.
        let mut short = arc(&t, 20, 0.0, 2.0);
        add_noise(&mut rng, &mut short, 0.02);
        let e = fit_circle(&short, &CircleOptions::default()).unwrap_err();
        let FitError::ArcTooShort {
            arc_deg,
            center_sd_mm,
            ..
        } = e.clone()
        else {
            panic!("{e}")
        };
        assert!((1.0..5.0).contains(&arc_deg) && center_sd_mm > 0.2, "{e}");
        // The same points pass with a stated accuracy they meet.
        let ok = CircleOptions {
            max_center_sd_mm: 10.0 * center_sd_mm,
            max_normal_sd_deg: 90.0,
            ..CircleOptions::default()
        };
        assert!(fit_circle(&short, &ok).is_ok());
    }

    #[test]
    fn a_gross_point_is_flagged() {
        let mut rng = ChaCha8Rng::seed_from_u64(23);
        let t = truth(&mut rng, 900.0);
        let mut pts = arc(&t, 20, 0.0, 120.0);
        add_noise(&mut rng, &mut pts, 0.02);
        pts[7] += t.n * 1.0;
        // σ estimated: with a known σ the 1 mm point tilts the plane enough to push its
        // neighbours over the limit too (circles get no robust removal). The inflated σ
        // also inflates the centre sd beyond the default limit, hence `lax`.
        let c = fit_circle(&pts, &lax()).unwrap();
        let flagged: Vec<usize> = (0..20).filter(|&i| c.outlier[i]).collect();
        assert_eq!(flagged, vec![7]);
    }

    #[test]
    fn wrap_stays_in_half_open_interval() {
        use std::f64::consts::PI;
        for a in [-7.0, -PI, -0.1, 0.0, PI, 3.0 * PI, 9.5] {
            let w = wrap(a);
            assert!(w > -PI && w <= PI + 1e-15, "{a} -> {w}");
            assert!(
                ((a - w) / std::f64::consts::TAU - ((a - w) / std::f64::consts::TAU).round()).abs()
                    < 1e-12
            );
        }
    }
}
