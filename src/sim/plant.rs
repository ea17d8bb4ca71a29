//! A rigid-body plant: integrates commanded velocities on SE(3) (explicit Euler on the
//! group: the increment is exact for a constant velocity over the step's rotation).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::geometry::so3;

/// Who moves.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum Configuration {
    /// Fixed camera, the target (end-effector) moves with (v_e, ω_e) expressed in F:
    /// ẋ_f = R v_e, Ṙ = R [ω_e]× (61), (77).
    #[default]
    FixedCamera,
    /// Camera-in-hand, the camera moves with (v_c, ω_c) expressed in its own frame:
    /// ṁ̄ = −v_c + [m̄]× ω_c (45), [ω_c]× = −Ṙ Rᵀ (44).
    CameraInHand,
}

/// The relative pose `cam_from_target` (m̄ = R s + x) and how it evolves.
#[derive(Clone, Debug, PartialEq)]
pub struct Plant {
    pub cam_from_target: Isometry3<f64>,
    pub configuration: Configuration,
}

impl Plant {
    pub fn new(cam_from_target: Isometry3<f64>, configuration: Configuration) -> Self {
        Self { cam_from_target, configuration }
    }

    /// Applies (v, ω) for `dt_secs`.
    pub fn step(&mut self, v: &Vector3<f64>, omega: &Vector3<f64>, dt_secs: f64) {
        let delta = Isometry3::from_parts(
            Translation3::from(v * dt_secs),
            UnitQuaternion::from_rotation_matrix(&so3::exp(&(omega * dt_secs))),
        );
        self.cam_from_target = match self.configuration {
            // The target frame moves in its own frame: T ← T Δ.
            Configuration::FixedCamera => self.cam_from_target * delta,
            // The camera moves in its own frame: points seen from the new frame, T ← Δ⁻¹ T.
            Configuration::CameraInHand => delta.inverse() * self.cam_from_target,
        };
        self.cam_from_target.rotation.renormalize();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn camera_in_hand_point_velocity_is_45() {
        // ṁ̄ = −v_c + [m̄]× ω_c
        let t0 = Isometry3::new(Vector3::new(0.1, -0.2, 3.0), Vector3::new(0.3, 0.1, -0.2));
        let s = Point3::new(0.1, -0.1, 0.0);
        let (v, w) = (Vector3::new(0.1, 0.2, -0.3), Vector3::new(0.05, -0.1, 0.2));
        let dt = 1e-6;
        let mut p = Plant::new(t0, Configuration::CameraInHand);
        let m0 = (t0 * s).coords;
        p.step(&v, &w, dt);
        let rate = ((p.cam_from_target * s).coords - m0) / dt;
        assert!((rate - (-v + m0.cross(&w))).norm() < 1e-5);
    }

    #[test]
    fn fixed_camera_point_velocity_is_77() {
        // ṁ̄_1 = R v_e + R [ω_e]× s_1
        let t0 = Isometry3::new(Vector3::new(0.1, -0.2, 3.0), Vector3::new(0.3, 0.1, -0.2));
        let s = Point3::new(0.1, -0.1, 0.0);
        let (v, w) = (Vector3::new(0.1, 0.2, -0.3), Vector3::new(0.05, -0.1, 0.2));
        let dt = 1e-6;
        let mut p = Plant::new(t0, Configuration::FixedCamera);
        let m0 = (t0 * s).coords;
        p.step(&v, &w, dt);
        let rate = ((p.cam_from_target * s).coords - m0) / dt;
        let r = t0.rotation.to_rotation_matrix();
        assert!((rate - (r * v + r * w.cross(&s.coords))).norm() < 1e-5);
    }
}
