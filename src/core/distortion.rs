//! Lens distortion in OpenCV's model (radial k1, k2, k3 with the rational k4, k5, k6;
//! tangential p1, p2), on normalized coordinates. The paper's p_i (13) are ideal pinhole
//! pixels, p = A m (14): a real lens bends m before A, so corners found in an image are
//! mapped back through [`Distortion::undistort`] before the homography (15).
//!
//! Never touches: OpenCV, files.

use nalgebra::Vector2;
use serde::{Deserialize, Serialize};

/// The coefficients in OpenCV's order `(k1, k2, p1, p2[, k3[, k4, k5, k6]])`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "Vec<f64>", into = "Vec<f64>")]
pub struct Distortion {
    pub k1: f64,
    pub k2: f64,
    pub p1: f64,
    pub p2: f64,
    pub k3: f64,
    pub k4: f64,
    pub k5: f64,
    pub k6: f64,
}

/// Distortion coefficients OpenCV's model does not take.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum DistortionError {
    #[error("distortion coefficient {0} is not finite or beyond 1e4")]
    NotFinite(f64),
    #[error("{0} distortion coefficients: thin-prism and tilt terms (beyond k6) are not supported")]
    ThinPrismOrTilt(usize),
    #[error("{0} distortion coefficients: expected 4, 5 or 8 (k1, k2, p1, p2[, k3[, k4, k5, k6]])")]
    Count(usize),
}

impl TryFrom<Vec<f64>> for Distortion {
    type Error = DistortionError;
    fn try_from(v: Vec<f64>) -> Result<Self, DistortionError> {
        Self::from_coefficients(&v)
    }
}

impl From<Distortion> for Vec<f64> {
    fn from(d: Distortion) -> Self {
        d.coefficients()
    }
}

impl Distortion {
    /// From OpenCV's list: 0, 4, 5 or 8 finite numbers (|c| ≤ 1e4); trailing zeros beyond 8
    /// (thin-prism and tilt terms left at zero) are accepted.
    pub fn from_coefficients(c: &[f64]) -> Result<Self, DistortionError> {
        if let Some(x) = c.iter().find(|x| !(x.abs() <= 1e4)) {
            return Err(DistortionError::NotFinite(*x));
        }
        if c.len() > 8 && c[8..].iter().any(|&x| x != 0.0) {
            return Err(DistortionError::ThinPrismOrTilt(c.len()));
        }
        if !matches!(c.len(), 0 | 4 | 5 | 8 | 12 | 14) {
            return Err(DistortionError::Count(c.len()));
        }
        let g = |i: usize| c.get(i).copied().unwrap_or(0.0);
        Ok(Self { k1: g(0), k2: g(1), p1: g(2), p2: g(3), k3: g(4), k4: g(5), k5: g(6), k6: g(7) })
    }

    /// The list in OpenCV's order, as short as the nonzero terms allow (4, 5 or 8; empty
    /// for none).
    pub fn coefficients(&self) -> Vec<f64> {
        let all = vec![self.k1, self.k2, self.p1, self.p2, self.k3, self.k4, self.k5, self.k6];
        if self.is_none() {
            Vec::new()
        } else if self.k4 != 0.0 || self.k5 != 0.0 || self.k6 != 0.0 {
            all
        } else if self.k3 != 0.0 {
            all[..5].to_vec()
        } else {
            all[..4].to_vec()
        }
    }

    pub fn is_none(&self) -> bool {
        self.coefficients_all().iter().all(|&x| x == 0.0)
    }

    fn coefficients_all(&self) -> [f64; 8] {
        [self.k1, self.k2, self.p1, self.p2, self.k3, self.k4, self.k5, self.k6]
    }

    /// Ideal normalized coordinates → as the lens images them.
    pub fn distort(&self, m: &Vector2<f64>) -> Vector2<f64> {
        let (x, y) = (m.x, m.y);
        let r2 = x * x + y * y;
        let (r4, r6) = (r2 * r2, r2 * r2 * r2);
        let radial =
            (1.0 + self.k1 * r2 + self.k2 * r4 + self.k3 * r6) / (1.0 + self.k4 * r2 + self.k5 * r4 + self.k6 * r6);
        Vector2::new(
            x * radial + 2.0 * self.p1 * x * y + self.p2 * (r2 + 2.0 * x * x),
            y * radial + self.p1 * (r2 + 2.0 * y * y) + 2.0 * self.p2 * x * y,
        )
    }

    /// As imaged → ideal normalized coordinates: Newton's method on distort(m) = seen from
    /// m = seen. None where it does not converge to 1e-12 (beyond the lens's monotonic
    /// region, where the model folds back).
    pub fn undistort(&self, seen: &Vector2<f64>) -> Option<Vector2<f64>> {
        if self.is_none() {
            return Some(*seen);
        }
        if !(seen.x.is_finite() && seen.y.is_finite()) {
            return None;
        }
        let mut m = *seen;
        for _ in 0..50 {
            let f = self.distort(&m) - seen;
            if f.norm() < 1e-12 * (1.0 + seen.norm()) {
                return Some(m);
            }
            // Central differences: the Jacobian to ~1e-10, ample for Newton's steps.
            let h = 1e-6 * (1.0 + m.norm());
            let dx =
                (self.distort(&(m + Vector2::new(h, 0.0))) - self.distort(&(m - Vector2::new(h, 0.0)))) / (2.0 * h);
            let dy =
                (self.distort(&(m + Vector2::new(0.0, h))) - self.distort(&(m - Vector2::new(0.0, h)))) / (2.0 * h);
            let j = nalgebra::Matrix2::from_columns(&[dx, dy]);
            // A fold (det ≤ 0) means the model is not invertible here.
            if !(j.determinant() > 1e-9) {
                return None;
            }
            let step = j.try_inverse()? * f;
            m -= step;
            if !(m.x.is_finite() && m.y.is_finite()) {
                return None;
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lens() -> Distortion {
        Distortion::from_coefficients(&[-0.3, 0.12, 0.001, -0.0005, -0.02]).unwrap()
    }

    #[test]
    fn undistort_inverts_distort_over_a_wide_field() {
        let d = lens();
        for i in -10..=10 {
            for j in -10..=10 {
                let m = Vector2::new(i as f64 * 0.06, j as f64 * 0.05);
                let back = d.undistort(&d.distort(&m)).expect("converges");
                assert!((back - m).norm() < 1e-11, "{m:?} → {back:?}");
            }
        }
    }

    #[test]
    fn rational_terms_and_zero() {
        let d = Distortion::from_coefficients(&[0.2, -0.1, 0.0, 0.0, 0.01, 0.1, 0.02, 0.001]).unwrap();
        let m = Vector2::new(0.3, -0.2);
        assert!((d.undistort(&d.distort(&m)).unwrap() - m).norm() < 1e-11);
        assert_eq!(d.coefficients().len(), 8);
        let none = Distortion::default();
        assert!(none.is_none() && none.distort(&m) == m && none.coefficients().is_empty());
    }

    #[test]
    fn coefficient_lists_are_checked() {
        assert!(Distortion::from_coefficients(&[0.1, 0.2, 0.0]).is_err());
        assert!(Distortion::from_coefficients(&[f64::NAN, 0.0, 0.0, 0.0]).is_err());
        assert!(Distortion::from_coefficients(&[0.1; 14]).is_err());
        assert_eq!(
            Distortion::from_coefficients(&[0.1, 0.2, 0.0, 0.0, 0.0]).unwrap().coefficients(),
            vec![0.1, 0.2, 0.0, 0.0]
        );
    }

    #[test]
    fn a_fold_is_refused_not_followed() {
        // Strong barrel distortion folds back beyond r ≈ 1: no ideal point there.
        let d = Distortion::from_coefficients(&[-0.5, 0.0, 0.0, 0.0]).unwrap();
        assert!(d.undistort(&Vector2::new(2.0, 0.0)).is_none());
    }
}
