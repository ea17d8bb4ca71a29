//! A rigid-body plant: integrates commanded velocities on SE(3), exactly for a velocity held
//! constant over the step (the group exponential).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use crate::core::control::Configuration;
use crate::core::geometry::so3;
use crate::core::robot::{CommandFrame, Mounting, RobotTwist};

/// The motion of a body under a body twist (v, ω) held for `dt`: exp of the twist on SE(3),
/// rotation exp(ω dt), displacement J(ω dt) v dt in the starting axes.
fn body_motion(v: &Vector3<f64>, omega: &Vector3<f64>, dt: f64) -> Isometry3<f64> {
    let phi = omega * dt;
    Isometry3::from_parts(
        Translation3::from(so3::left_jacobian(&phi) * v * dt),
        UnitQuaternion::from_rotation_matrix(&so3::exp(&phi)),
    )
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
        let delta = body_motion(v, omega, dt_secs);
        self.cam_from_target = match self.configuration {
            // The target frame moves in its own frame: T ← T Δ.
            Configuration::FixedCamera => self.cam_from_target * delta,
            // The camera moves in its own frame: points seen from the new frame, T ← Δ⁻¹ T.
            Configuration::CameraInHand => delta.inverse() * self.cam_from_target,
        };
        self.cam_from_target.rotation.renormalize();
    }

    /// Applies a twist given in a robot frame (see [`crate::core::robot`]) for `dt_secs`, the way
    /// the robot would: it moves its tool (or, in the camera frame's or base's axes, the
    /// tool's origin by v dt and its orientation by exp(ω dt) from the left), and the target
    /// or camera follows through `mounting`. Independent of [`crate::core::robot::to_frame`], so the
    /// two check each other.
    pub fn step_robot(&mut self, twist: &RobotTwist, mounting: &Mounting, dt_secs: f64) {
        let body = |t: &Isometry3<f64>| t * body_motion(&twist.v, &twist.omega, dt_secs);
        // Moves the pose of a frame given in outer axes: origin by v dt, axes rotated by exp(ω dt).
        let spatial = |t: &Isometry3<f64>| {
            let r = UnitQuaternion::from_rotation_matrix(&so3::exp(&(twist.omega * dt_secs)));
            Isometry3::from_parts(Translation3::from(t.translation.vector + twist.v * dt_secs), r * t.rotation)
        };
        let id = Isometry3::identity();
        match (self.configuration, twist.frame) {
            (_, CommandFrame::Paper) | (Configuration::CameraInHand, CommandFrame::Camera) => {
                self.step(&twist.v, &twist.omega, dt_secs)
            }
            (Configuration::FixedCamera, frame) => {
                let tool_from_target = if twist.point == "tool" { mounting.tool_from_target.unwrap_or(id) } else { id };
                let cam_from_tool = self.cam_from_target * tool_from_target.inverse();
                let moved = match frame {
                    CommandFrame::Tool => body(&cam_from_tool),
                    CommandFrame::Camera => spatial(&cam_from_tool),
                    _ => {
                        let base_from_camera = mounting.base_from_camera.unwrap_or(id);
                        base_from_camera.inverse() * spatial(&(base_from_camera * cam_from_tool))
                    }
                };
                self.cam_from_target = moved * tool_from_target;
            }
            (Configuration::CameraInHand, _) => {
                // The target is fixed in the world: move the tool there, see the target from
                // the camera it carries.
                let tool_from_camera = mounting.tool_from_camera.unwrap_or(id);
                let target_from_tool = self.cam_from_target.inverse() * tool_from_camera.inverse();
                self.cam_from_target = (body(&target_from_tool) * tool_from_camera).inverse();
            }
        }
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

    /// The robot frames: the plant moved by the converted twist (converted back by its own
    /// kinematics) moves like the plant moved by the paper's command.
    #[test]
    fn converted_twists_move_the_plant_alike() {
        use crate::core::robot::{to_frame, Mounting};
        let t0 = Isometry3::new(Vector3::new(0.1, -0.2, 3.0), Vector3::new(0.3, 0.1, -0.2));
        let (v, w) = (Vector3::new(0.1, 0.2, -0.3), Vector3::new(0.05, -0.1, 0.2));
        let m = Mounting {
            base_from_camera: Some(Isometry3::new(Vector3::new(1.0, 0.5, 0.8), Vector3::new(2.0, -0.3, 0.4))),
            tool_from_target: Some(Isometry3::new(Vector3::new(0.02, -0.05, 0.15), Vector3::new(0.1, 2.5, -0.2))),
            tool_from_camera: None,
        };
        let in_hand = Mounting {
            base_from_camera: None,
            tool_from_target: None,
            tool_from_camera: Some(Isometry3::new(Vector3::new(0.03, 0.0, 0.1), Vector3::new(0.0, 0.0, 1.5))),
        };
        let dt = 1e-6;
        for (cfg, m, frames) in [
            (Configuration::FixedCamera, m, &[CommandFrame::Camera, CommandFrame::Base, CommandFrame::Tool][..]),
            (
                Configuration::FixedCamera,
                Mounting { tool_from_target: None, ..m },
                &[CommandFrame::Camera, CommandFrame::Base][..],
            ),
            (Configuration::CameraInHand, in_hand, &[CommandFrame::Camera, CommandFrame::Tool][..]),
        ] {
            let mut paper = Plant::new(t0, cfg);
            paper.step(&v, &w, dt);
            for &f in frames {
                let tw = to_frame(cfg, f, &m, &v, &w, &t0.rotation.to_rotation_matrix());
                assert!(
                    (tw.v - v).norm() > 1e-3
                        || (tw.omega - w).norm() > 1e-3
                        || f == CommandFrame::Camera && cfg == Configuration::CameraInHand,
                    "{f:?} is a different twist"
                );
                let mut robot = Plant::new(t0, cfg);
                robot.step_robot(&tw, &m, dt);
                let (a, b) = (paper.cam_from_target, robot.cam_from_target);
                // Rates agree to O(dt).
                assert!(
                    (a.translation.vector - b.translation.vector).norm() / dt < 1e-5,
                    "{cfg:?} {f:?}: {}",
                    (a.translation.vector - b.translation.vector).norm() / dt
                );
                assert!(a.rotation.angle_to(&b.rotation) / dt < 1e-5, "{cfg:?} {f:?}");
            }
        }
    }

    #[test]
    fn body_motion_is_the_integral_of_a_constant_twist() {
        let (v, w) = (Vector3::new(0.3, -0.2, 0.5), Vector3::new(0.8, 0.4, -1.1));
        let mut fine = Isometry3::identity();
        let n = 20000;
        for _ in 0..n {
            fine *= Isometry3::from_parts(
                Translation3::from(v * (0.7 / n as f64)),
                UnitQuaternion::from_scaled_axis(w * (0.7 / n as f64)),
            );
        }
        let exact = body_motion(&v, &w, 0.7);
        assert!(
            (fine.translation.vector - exact.translation.vector).norm() < 1e-5,
            "{}",
            (fine.translation.vector - exact.translation.vector).norm()
        );
        assert!(fine.rotation.angle_to(&exact.rotation) < 1e-9);
        // Tiny rotations: no cancellation.
        assert!((body_motion(&v, &(w * 1e-9), 1.0).translation.vector - v).norm() < 1e-9);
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
