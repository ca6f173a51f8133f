//! Method (c), `tracked`: the math shared by the workflow ([`super::compensate()`],
//! [`super::run::run_calibrate`]) and the accuracy study (`reentry_fixtures::study`), so
//! that the figures of the study are those of the code the station runs. Sans-IO: it
//! computes from measurements, it measures nothing.
//!
//! At the calibration the tracker measures every reference hole through a hole adapter
//! (h_i in {M}, mapped into the calibrated base B̂ with inv(M̂_T_B): [`hole_in_base`]) and
//! the reflector at the TCP at each rehearsal scan pose (t_i, likewise into B̂). The
//! scanner's reading there is T_p,i in the tool frame; the controller reports the TCP pose
//! (R_i, c_i), so the reading in the base is q_i = R_i·T_p,i + c_i. Where the scanner
//! should have seen the hole, in the reported tool orientation, is R_i⁻¹·(h_i − t_i); the
//! hand-eye offset is the mean over the scans of the difference ([`hand_eye_offset`]):
//!
//! ```text
//! d_i = R_i⁻¹·(q_i − c_i) − R_i⁻¹·(h_i − t_i),   δ = (1/n) Σ d_i
//! ```
//!
//! At the re-entry each reading is corrected by it, q'_i = q_i − R_i·δ
//! ([`corrected_reading`]), and the robust rigid fit maps the measured holes h_i (in B̂) to
//! the corrected readings q'_i: ΔT = B'_T_B̂.
//!
//! What δ absorbs: the scanner's hand-eye error at the scan stand-off (translation, and the
//! rotation's effect at the stand-off: every scan looks along the hole axis from the same
//! distance), the mean of the holes' scanner biases (countersink, incidence), and the
//! offset between the reflector and the drill TCP (the tracker cannot tell the two apart).
//! Its standard error is the spread of the d_i over √n ([`HandEye::rms_mm`]). The arm's
//! positioning error at the scan pose cancels in d_i (the tracker sees the TCP where it
//! stands), but not in q'_i at the re-entry: as with every method, ΔT absorbs the rigid
//! part of the arm's error at the scan poses.

use nalgebra::{Point3, UnitQuaternion, Vector3};

use reentry_kinematics::frames::Transform;

/// One rehearsal scan as the hand-eye calibration uses it, all in the calibrated base B̂.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandEyeSample {
    /// Rotation R_i of the controller's reported TCP pose at the scan.
    pub rotation: UnitQuaternion<f64>,
    /// Its position c_i, mm.
    pub tcp: Vector3<f64>,
    /// The scanner's reading in the base, q_i = R_i·T_p,i + c_i, mm.
    pub q: Vector3<f64>,
    /// The tracker's reading of the reflector at the TCP there, t_i, mm.
    pub tcp_measured: Vector3<f64>,
    /// The hole as the tracker measured it (hole adapter), h_i, mm.
    pub hole: Vector3<f64>,
}

/// The scanner's hand-eye offset in the tool frame, estimated from the rehearsal scans.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HandEye {
    /// δ, mm (tool frame).
    pub offset_mm: Vector3<f64>,
    /// RMS of ‖d_i − δ‖ over the scans, mm: the scatter of one scan's estimate over its
    /// 3 axes, so δ's standard error per axis is about `rms_mm / √(3 (n − 1))`.
    pub rms_mm: f64,
    /// Number of scans n.
    pub scans: usize,
}

/// One scan's hand-eye difference d_i (see the module docs), tool frame, mm.
pub fn hand_eye_difference(s: &HandEyeSample) -> Vector3<f64> {
    let reading = s.rotation.inverse() * (s.q - s.tcp);
    let expected = s.rotation.inverse() * (s.hole - s.tcp_measured);
    reading - expected
}

/// The hand-eye offset δ = mean d_i over `samples` (`None` without any).
pub fn hand_eye_offset(samples: &[HandEyeSample]) -> Option<HandEye> {
    if samples.is_empty() {
        return None;
    }
    let mut sum = Vector3::zeros();
    for s in samples {
        sum += hand_eye_difference(s);
    }
    let n = samples.len() as f64;
    let offset_mm = sum / n;
    let ss: f64 = samples
        .iter()
        .map(|s| (hand_eye_difference(s) - offset_mm).norm_squared())
        .sum();
    Some(HandEye {
        offset_mm,
        rms_mm: (ss / n).sqrt(),
        scans: samples.len(),
    })
}

/// A reading corrected by the hand-eye offset: q − R·δ, with R the rotation of the
/// controller's reported TCP pose at the scan.
pub fn corrected_reading(
    q: &Vector3<f64>,
    rotation: &UnitQuaternion<f64>,
    offset_mm: &Vector3<f64>,
) -> Vector3<f64> {
    q - rotation * offset_mm
}

/// A tracker point (in {M}) in the calibrated base: inv(M̂_T_B)·m, with `base_t_tracker`
/// = inv(M̂_T_B) (computed once by the caller).
pub fn hole_in_base(base_t_tracker: &Transform, m: &Vector3<f64>) -> Vector3<f64> {
    (base_t_tracker * Point3::from(*m)).coords
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Isometry3;

    /// A scanner offset by δ in the tool frame, seen from several orientations, is
    /// recovered exactly without noise, and the corrected readings are the holes.
    #[test]
    fn recovers_a_constant_tool_frame_offset() {
        let delta = Vector3::new(0.15, -0.08, 0.2);
        let m_t_b = Isometry3::new(Vector3::new(3000.0, -200.0, 50.0), Vector3::z() * 0.3);
        let b_t_m = m_t_b.inverse();
        let mut samples = Vec::new();
        for (i, axis) in [
            Vector3::new(0.0, 0.1, 0.0),
            Vector3::new(0.2, 0.0, 0.3),
            Vector3::new(-0.1, 0.4, 0.0),
        ]
        .iter()
        .enumerate()
        {
            let rotation = UnitQuaternion::from_scaled_axis(*axis);
            let tcp = Vector3::new(1000.0 + 100.0 * i as f64, 50.0, 900.0);
            let hole = tcp + rotation * Vector3::new(150.0, 1.0, -2.0);
            // The scanner reports the hole shifted by δ in the tool frame.
            let t_p = rotation.inverse() * (hole - tcp) + delta;
            let q = rotation * t_p + tcp;
            let in_m = |v: Vector3<f64>| (m_t_b * Point3::from(v)).coords;
            samples.push(HandEyeSample {
                rotation,
                tcp,
                q,
                tcp_measured: hole_in_base(&b_t_m, &in_m(tcp)),
                hole: hole_in_base(&b_t_m, &in_m(hole)),
            });
        }
        let he = hand_eye_offset(&samples).expect("samples");
        assert!((he.offset_mm - delta).norm() < 1e-9, "{he:?}");
        assert!(he.rms_mm < 1e-9);
        assert_eq!(he.scans, 3);
        for s in &samples {
            let c = corrected_reading(&s.q, &s.rotation, &he.offset_mm);
            assert!((c - s.hole).norm() < 1e-9);
        }
        assert!(hand_eye_offset(&[]).is_none());
    }
}
