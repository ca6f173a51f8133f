//! Fixed-point numbers for KRL text: exactly three decimals, no exponent, never `-0.000`.
//!
//! A value is rounded once, to integer thousandths, when it is made; writing it is integer
//! formatting (fast, and the same digits on every platform). This module does not decide
//! units; callers pass mm, degrees, m/s or seconds.

use super::KrlError;
use std::fmt;

/// Largest magnitude written. KRL `REAL` is a 32-bit float (24-bit mantissa): at 1e5 its
/// resolution is already 0.008, so larger values cannot carry three meaningful decimals.
pub const MAX_ABS: f64 = 1.0e5;

/// A value with exactly three decimals (stored as integer thousandths).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Fixed3(i64);

impl Fixed3 {
    /// Round `v` to thousandths; refuses non-finite values and |v| > [`MAX_ABS`], naming
    /// `what` (called lazily, only on error).
    pub fn new(v: f64, what: impl FnOnce() -> String) -> Result<Self, KrlError> {
        if !v.is_finite() || v.abs() > MAX_ABS {
            return Err(KrlError::Value {
                what: what(),
                value: v,
                reason: format!("must be finite and within ±{MAX_ABS}"),
            });
        }
        // |v·1000| ≤ 1e8, exact in i64; `round` rounds half away from zero.
        Ok(Self((v * 1000.0).round() as i64))
    }

    /// The rounded value.
    pub fn value(self) -> f64 {
        self.0 as f64 / 1000.0
    }

    /// The value in integer thousandths.
    pub fn thousandths(self) -> i64 {
        self.0
    }
}

impl fmt::Display for Fixed3 {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        // Integer thousandths: zero has no sign, so `-0.000` cannot be written.
        let sign = if self.0 < 0 { "-" } else { "" };
        let n = self.0.unsigned_abs();
        write!(f, "{sign}{}.{:03}", n / 1000, n % 1000)
    }
}

/// True when `s` is a number as this module writes it: optional `-`, digits, `.`, exactly
/// three digits, not `-0.000`.
pub fn is_fixed3(s: &str) -> bool {
    let body = s.strip_prefix('-').unwrap_or(s);
    let Some((int, frac)) = body.split_once('.') else {
        return false;
    };
    let ok = !int.is_empty()
        && int.bytes().all(|b| b.is_ascii_digit())
        && (int == "0" || !int.starts_with('0'))
        && frac.len() == 3
        && frac.bytes().all(|b| b.is_ascii_digit());
    ok && !(s.starts_with('-') && int.bytes().all(|b| b == b'0') && frac == "000")
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn f(v: f64) -> String {
        Fixed3::new(v, String::new)
            .map(|x| x.to_string())
            .unwrap_or_else(|e| e.to_string())
    }

    #[test]
    fn fixed_three_decimals() {
        assert_eq!(f(0.0), "0.000");
        assert_eq!(f(-0.0), "0.000");
        assert_eq!(f(-0.0004), "0.000");
        assert_eq!(f(-0.0005), "-0.001");
        assert_eq!(f(1.5), "1.500");
        assert_eq!(f(-12345.6789), "-12345.679");
        assert_eq!(f(1e-20), "0.000");
        assert_eq!(f(99999.9999), "100000.000");
        assert!(Fixed3::new(f64::NAN, String::new).is_err());
        assert!(Fixed3::new(1e6, String::new).is_err());
        assert!(is_fixed3("0.000") && is_fixed3("-1.250") && is_fixed3("100.000"));
        for bad in ["-0.000", "1e3", "1.25", "01.000", ".500", "1.0000", "-", ""] {
            assert!(!is_fixed3(bad), "{bad}");
        }
    }

    proptest! {
        #[test]
        fn matches_std_and_is_well_formed(v in -MAX_ABS..MAX_ABS) {
            let s = f(v);
            prop_assert!(is_fixed3(&s), "{s}");
            let parsed: f64 = s.parse().map_err(|_| TestCaseError::fail("parse"))?;
            prop_assert!((parsed - v).abs() <= 0.0005 + 1e-9);
        }
    }
}
