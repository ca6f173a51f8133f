//! The figures of the report that the files do not hold directly, recomputed from them with
//! the library's own functions: the predicted 95 % error at every work hole (reentry.json
//! keeps only the largest) and the standard deviations of ΔT's X Y Z A B C.
//!
//! The prediction is the compensation's ([`reentry_station::workflow::compensate`]): the
//! target registration error of ΔT at hole x = B_T_P·P, from reentry.json's 6×6 covariance
//! (rotation rad, then translation mm): cov(x) = J·C·Jᵀ, J = [−[ΔR·x]×, I] — the same matrix
//! as `RigidFit::position_covariance`. Fit only: its [`radius_95`]. With the rehearsal:
//! √(Q² + r95(cov(x)·(σ_n/σ)² + C_u(x))²), Q from station.json's rehearsal by
//! [`RehearsalModel::new`] (the rehearsal fit over the holes the re-entry fit kept), C_u
//! the cell's declared budgets of what the validation does not see ([`UnseenBudget`],
//! about the centroid of those holes; with the product best-fit's error for the methods
//! `tracked` and `differential`, which do not absorb it), r95 = `advisor::radius_95`. The
//! rehearsal's points are in the form of the station's method
//! ([`rehearsal_in_method_form`]), as the compensation fitted them.

use nalgebra::{Matrix3, Matrix3x6, Matrix6, Point3, Rotation3, Vector3};
use reentry_kinematics::frames::{Transform, abc_from_rotation};
use reentry_metrology::geometry::fit::{FitOptions, radius_95, rigid_fit};
use reentry_metrology::points::Hole;
use reentry_station::advisor::{RehearsalModel, UnseenBudget};
use reentry_station::station::{Prediction, StationFile};
use reentry_station::workflow::rehearsal_in_method_form;

/// What the per-hole prediction needs from station.json and reentry.json.
#[derive(Debug, Clone)]
pub struct PredictionInput<'a> {
    /// B_T_P of station.json.
    pub product_in_base: Transform,
    /// ΔT of reentry.json.
    pub correction: Transform,
    /// reentry.json `covariance`.
    pub covariance: Matrix6<f64>,
    /// reentry.json `sigma_mm`.
    pub sigma_mm: f64,
    /// reentry.json `prediction`.
    pub prediction: Prediction,
    /// reentry.json `rehearsal_change_sigma_mm`.
    pub change_sigma_mm: Option<f64>,
    /// station.json (its `rehearsal`, `method` and `tracked`).
    pub station: &'a StationFile,
    /// M_T_B of station.json.
    pub base_in_tracker: Transform,
    /// The cell's reference holes, in the compensation's order.
    pub reference_holes: &'a [Hole],
    /// reentry.json `removed`.
    pub removed: &'a [String],
    /// The cell's declared budgets of what the validation does not see.
    pub unseen: UnseenBudget,
}

/// Covariance (mm²) of ΔT's image of the calibration-base point `x`.
pub fn position_covariance(
    correction: &Transform,
    cov: &Matrix6<f64>,
    x: &Vector3<f64>,
) -> Matrix3<f64> {
    let y = correction.rotation * x;
    let mut j = Matrix3x6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(-y.cross_matrix()));
    j.fixed_view_mut::<3, 3>(0, 3)
        .copy_from(&Matrix3::identity());
    j * cov * j.transpose()
}

/// Q: the rehearsal's 95 % quantile of the rehearsed compensated errors, over the
/// reference holes the re-entry fit kept. `None` when the rehearsal lacks a hole or cannot
/// be fitted.
fn rehearsed_95(input: &PredictionInput<'_>) -> Option<(f64, Vector3<f64>)> {
    let rehearsal = input.station.rehearsal.as_ref()?;
    let kept: Vec<&Hole> = input
        .reference_holes
        .iter()
        .filter(|h| !input.removed.contains(&h.name))
        .collect();
    // In the station's method's form, as the compensation fitted them.
    let (p, q0) = rehearsal_in_method_form(
        input.station,
        &input.base_in_tracker,
        &input.product_in_base,
        &kept,
    )?;
    let opts = FitOptions {
        max_rotation_sd_deg: f64::INFINITY,
        ..FitOptions::default()
    };
    let fit0 = rigid_fit(&p, &q0, None, &opts).ok()?;
    let validation: Vec<(Vector3<f64>, Vector3<f64>)> = rehearsal
        .validation
        .iter()
        .map(|v| (Vector3::from(v.p), Vector3::from(v.error_mm)))
        .collect();
    RehearsalModel::new(&p, &q0, &q0, &fit0, &input.product_in_base, &validation)
        .map(|m| (m.rehearsed_95_mm, m.centroid))
}

/// The predicted 95 % error (mm) at each of `work` (nominal in {P}), as the compensation
/// computed its largest. `None` when the prediction stands on the rehearsal but it cannot
/// be rebuilt from station.json.
pub fn per_hole(input: &PredictionInput<'_>, work: &[Hole]) -> Option<Vec<f64>> {
    let q = match input.prediction {
        Prediction::FitOnly => None,
        Prediction::Rehearsal => Some(rehearsed_95(input)?),
    };
    let scale = match input.change_sigma_mm {
        Some(s) if input.sigma_mm > 0.0 => (s / input.sigma_mm).powi(2),
        _ => 0.0,
    };
    let unseen = input.unseen.at(&input.product_in_base);
    Some(
        work.iter()
            .map(|h| {
                let x = (input.product_in_base * Point3::from(h.p)).coords;
                let cov = position_covariance(&input.correction, &input.covariance, &x);
                match q {
                    None => radius_95(&cov),
                    Some((q, c)) => {
                        let added = cov * scale + unseen.covariance(&x, &c);
                        (q * q + reentry_station::advisor::radius_95(&added).powi(2)).sqrt()
                    }
                }
            })
            .collect(),
    )
}

/// Standard deviations of ΔT as KUKA X Y Z (mm) and A B C (degrees): the translation's
/// from the covariance's diagonal, the angles' by the numerical Jacobian of A B C with
/// respect to the small rotation δθ (ΔR_true = exp([δθ]×)·ΔR).
pub fn kuka_sd(correction: &Transform, cov: &Matrix6<f64>) -> [f64; 6] {
    let r = correction.rotation.to_rotation_matrix();
    let abc = |d: Vector3<f64>| {
        let (a, b, c) = abc_from_rotation(&(Rotation3::new(d) * r));
        Vector3::new(a, b, c)
    };
    const H: f64 = 1e-7;
    let mut j = Matrix3::zeros();
    for k in 0..3 {
        let mut d = Vector3::zeros();
        d[k] = H;
        let col = (abc(d) - abc(-d)) / (2.0 * H);
        j.set_column(k, &col);
    }
    let rot = cov.fixed_view::<3, 3>(0, 0).into_owned();
    let angles = j * rot * j.transpose();
    let sd = |v: f64| v.max(0.0).sqrt();
    [
        sd(cov[(3, 3)]),
        sd(cov[(4, 4)]),
        sd(cov[(5, 5)]),
        sd(angles[(0, 0)]),
        sd(angles[(1, 1)]),
        sd(angles[(2, 2)]),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;
    use reentry_kinematics::frames::Kuka;
    use reentry_metrology::geometry::fit::rigid_fit;

    /// The covariance of the image of a point from the stored 6×6 is the fit's own TRE.
    #[test]
    fn position_covariance_matches_the_fits() {
        let dt = Kuka::new(3.0, -2.0, 1.5, 0.2, -0.1, 0.05).to_transform();
        let p: Vec<Vector3<f64>> = [
            [1000.0, 200.0, 50.0],
            [2500.0, 300.0, 80.0],
            [1800.0, 1400.0, 20.0],
            [1100.0, 1300.0, 60.0],
            [2200.0, 800.0, 10.0],
        ]
        .iter()
        .map(|a| Vector3::from(*a))
        .collect();
        // Deterministic "noise" so σ is estimated and nonzero.
        let q: Vec<Vector3<f64>> = p
            .iter()
            .enumerate()
            .map(|(i, x)| {
                let e = Vector3::new(0.01 * (i as f64).sin(), -0.012 * (i as f64).cos(), 0.008);
                (dt * Point3::from(*x)).coords + e
            })
            .collect();
        let fit = rigid_fit(&p, &q, None, &FitOptions::default()).expect("fit");
        for x in [
            Vector3::new(1500.0, 700.0, 30.0),
            Vector3::new(-400.0, 2500.0, 0.0),
        ] {
            let ours = position_covariance(&fit.transform, &fit.covariance, &x);
            let theirs = fit.position_covariance(&x);
            let scale = theirs.norm();
            assert!((ours - theirs).norm() <= 1e-9 * scale, "{ours} vs {theirs}");
        }
    }

    /// A pure rotation uncertainty about z of sd s shows as sd s in A alone.
    #[test]
    fn angle_sd_of_a_yaw_uncertainty() {
        let dt = Kuka::new(0.0, 0.0, 0.0, 10.0, 0.0, 0.0).to_transform();
        let s = 1e-4_f64;
        let mut cov = Matrix6::zeros();
        cov[(2, 2)] = s * s;
        cov[(3, 3)] = 0.04;
        let sd = kuka_sd(&dt, &cov);
        assert!((sd[0] - 0.2).abs() < 1e-12);
        assert!(
            (sd[3] - s.to_degrees()).abs() < 1e-6 * s.to_degrees(),
            "{sd:?}"
        );
        assert!(sd[4] < 1e-9 && sd[5] < 1e-9, "{sd:?}");
    }
}
