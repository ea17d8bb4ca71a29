//! The hold between frames: the laws (28)–(29) and (47)–(48) are continuous in time, but a
//! camera measures once a frame and the robot keeps the command until the next one (a
//! zero-order hold of T seconds). Holding a twist does not move the target point O_1 the way
//! the continuous law intends:
//!
//! - **Body hold** (a twist kept in the moving body's own axes: the paper's commands, the tool
//!   frame's, the camera-in-hand camera's). The body turns by ω T over the hold, and the
//!   velocity it keeps in its own axes turns with it as seen from the camera: O_1's mean
//!   velocity is the intended one rotated by about ω T/2, an error of |ω| |ṁ̄_1| T/2 that the
//!   feedback only removes with a lag of τ_v. Fixed camera: ṁ̄_1 = R (v_e + ω_e × s_1) from
//!   (5) and (61), and R(t) = R exp(ω_e t), so the part v_e + ω_e × ŝ_1 is given turned back
//!   by exp(−ω_e T/2). Camera in hand: ṁ̄_1 = −v_c + m̄_1 × ω_c (45) turns as d/dt ṁ̄_1 =
//!   −ω_c × ṁ̄_1, so the part v_c − m̄_1 × ω_c (m̄_1 = ẑ_1* m_1 / α_1, as (48) forms it) is
//!   given turned ahead by exp(ω_c T/2).
//! - **Spatial hold** (a twist kept in fixed outer axes: a fixed camera's camera or base frame,
//!   a Cartesian "speedl" interface, MoveIt Servo with a static command frame). The reference
//!   point P moves in a straight line and O_1 = P + r turns about it, r(t) = exp(ω t) r: O_1's
//!   mean velocity is v_P + ω × exp(ω T/2) r, so v_P is given less ω × (exp(ω T/2) − I) r.
//!
//! Each correction is exact to second order in T (the mean of a rotation over the hold is
//! its midpoint's) and vanishes as T → 0, where the paper's continuous law is recovered. On
//! the paper's scene at 30 frames/s it takes the truth RMS of e_v from 0.34 to 0.03 px
//! (docs/experiments.md). Never touches: I/O.

use nalgebra::{Rotation3, Vector3};
use serde::Serialize;

use crate::core::camera::Intrinsics;
use crate::core::control::{Command, Configuration, Estimates, Measurement};
use crate::core::geometry::so3;
use crate::core::robot::{outer_from_camera, CommandFrame, Mounting, RobotTwist};

/// How the robot keeps a command between two frames.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[serde(rename_all = "kebab-case")]
pub enum Hold {
    /// As the command frame implies: body for the paper's and the tool
    /// frame's twists and with the camera in hand, spatial for a fixed camera's camera and
    /// base frames.
    #[default]
    Auto,
    /// The twist is kept in the moving body's axes (a tool-frame twist re-expressed at the
    /// robot's own servo rate).
    Body,
    /// The twist is kept in fixed outer axes (the fixed camera's or the robot base's).
    Spatial,
    /// No correction: the continuous-time law as the paper writes it.
    None,
}

/// A hold that cannot apply to a command frame.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum HoldError {
    /// A spatial hold asked for a body twist (any frame but a fixed camera's camera or base).
    #[error("--hold spatial: a command in the {} frame{} is a body twist (it turns with what moves); a spatial hold is for a fixed camera's camera or base frame", frame.name(), if *configuration == Configuration::CameraInHand { " with the camera in hand" } else { "" })]
    SpatialOnBodyTwist { configuration: Configuration, frame: CommandFrame },
}

impl Hold {
    /// The hold a robot gives a command in `frame`: [`Hold::Auto`] made definite; a spatial
    /// hold only where the twist is in fixed outer axes.
    pub fn resolve(self, configuration: Configuration, frame: CommandFrame) -> Result<Hold, HoldError> {
        let outer =
            configuration == Configuration::FixedCamera && matches!(frame, CommandFrame::Camera | CommandFrame::Base);
        match self {
            Hold::Auto if outer => Ok(Hold::Spatial),
            Hold::Auto => Ok(Hold::Body),
            Hold::Spatial if !outer => Err(HoldError::SpatialOnBodyTwist { configuration, frame }),
            h => Ok(h),
        }
    }
}

/// Fixed camera, body hold: v_e with its part v_e + ω_e × ŝ_1 (O_1's velocity in F's axes)
/// turned back by exp(−ω_e T/2) (module docs).
pub fn body_fixed_camera(c: &Command, est: &Estimates, hold_secs: f64) -> Vector3<f64> {
    let lever = c.omega.cross(&est.s1);
    so3::exp(&(-c.omega * (hold_secs / 2.0))) * (c.v + lever) - lever
}

/// Camera in hand, body hold: v_c with its part v_c − m̄_1 × ω_c turned ahead by
/// exp(ω_c T/2), m̄_1 = ẑ_1* m_1 / α_1 (module docs).
pub fn body_in_hand(
    c: &Command,
    camera: &Intrinsics,
    m: &Measurement,
    est: &Estimates,
    hold_secs: f64,
) -> Vector3<f64> {
    let m1 = camera.ray_from_pixel(&m.p1_px);
    let rotation_part = (est.z1_star / m.alpha1) * m1.cross(&c.omega);
    rotation_part + so3::exp(&(c.omega * (hold_secs / 2.0))) * (c.v - rotation_part)
}

/// Fixed camera, spatial hold: `twist` (from [`crate::core::robot::to_frame`] in the camera's
/// or base's axes) with v_P less ω × (exp(ω T/2) − I) r, r the lever from its point P to O_1
/// (ŝ_1 in F) in the same axes. `cam_from_target` is R of (5).
pub fn spatial(
    twist: &RobotTwist,
    mounting: &Mounting,
    cam_from_target: &Rotation3<f64>,
    est: &Estimates,
    hold_secs: f64,
) -> RobotTwist {
    // P in F: the target's origin, or the tool's when the target is mounted on a tool.
    let p_in_f = match (twist.point, &mounting.tool_from_target) {
        ("tool", Some(tt)) => tt.inverse().translation.vector,
        _ => Vector3::zeros(),
    };
    let r = outer_from_camera(twist.frame, mounting) * (cam_from_target * (est.s1 - p_in_f));
    let turned = so3::exp(&(twist.omega * (hold_secs / 2.0))) * r;
    RobotTwist { v: twist.v - twist.omega.cross(&(turned - r)), ..*twist }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Isometry3, Point3, UnitQuaternion};

    /// O_1's displacement over a hold of `h`, from exp of the body twist on SE(3) (fine Euler
    /// steps): fixed camera, m̄_1 = T s_1 with T ← T Δ.
    fn moved_body_fixed(
        t0: &Isometry3<f64>,
        s1: &Vector3<f64>,
        v: &Vector3<f64>,
        w: &Vector3<f64>,
        h: f64,
    ) -> Vector3<f64> {
        let n = 20_000;
        let mut t = *t0;
        for _ in 0..n {
            let d = Isometry3::from_parts(
                (v * (h / n as f64)).into(),
                UnitQuaternion::from_scaled_axis(w * (h / n as f64)),
            );
            t *= d;
        }
        (t * Point3::from(*s1)).coords - (t0 * Point3::from(*s1)).coords
    }

    fn command(v: Vector3<f64>, omega: Vector3<f64>) -> Command {
        let z = Vector3::zeros();
        Command { v, omega, e_v: z, e_omega: z, z1_star_rate: 0.0, s1_rate: z }
    }

    #[test]
    fn body_hold_moves_o1_by_the_laws_velocity_held() {
        // The law wants ṁ̄_1 = R (v + ω × s_1); the corrected twist held for h moves O_1 by
        // that times h to O(h³), the uncorrected one only to O(h²).
        let t0 = Isometry3::new(Vector3::new(0.1, -0.2, 3.0), Vector3::new(0.3, 0.1, -0.2));
        let s1 = Vector3::new(0.15, -0.1, 0.05);
        let (v, w) = (Vector3::new(0.3, 0.2, -0.1), Vector3::new(0.2, -0.4, 0.5));
        let est = Estimates { z1_star: 3.0, s1 };
        let want = |h: f64| t0.rotation * (v + w.cross(&s1)) * h;
        let errs: Vec<(f64, f64)> = [0.04, 0.02]
            .iter()
            .map(|&h| {
                let held = body_fixed_camera(&command(v, w), &est, h);
                (
                    (moved_body_fixed(&t0, &s1, &held, &w, h) - want(h)).norm(),
                    (moved_body_fixed(&t0, &s1, &v, &w, h) - want(h)).norm(),
                )
            })
            .collect();
        // Corrected: third order (halving h divides the error by ~8); plain: second (~4).
        assert!(errs[0].0 < 0.05 * errs[0].1, "{errs:?}");
        assert!((errs[0].0 / errs[1].0) > 6.0, "{errs:?}");
        assert!((errs[0].1 / errs[1].1) < 4.5, "{errs:?}");
    }

    #[test]
    fn in_hand_hold_moves_o1_by_the_laws_velocity_held() {
        // Camera in hand: ṁ̄ = −v + m̄ × ω held in the camera's moving axes.
        let camera = Intrinsics::paper();
        let mbar0 = Vector3::new(0.2, -0.1, 1.5);
        let p1 = camera.project(&mbar0).unwrap();
        let m = Measurement { p1_px: p1, alpha1: 1.0, theta: Vector3::zeros(), rotation_bar: Rotation3::identity() };
        let est = Estimates { z1_star: mbar0.z, s1: Vector3::zeros() };
        let (v, w) = (Vector3::new(0.3, 0.2, -0.1), Vector3::new(0.2, -0.4, 0.5));
        let want = |h: f64| (-v + mbar0.cross(&w)) * h;
        let moved = |v: &Vector3<f64>, h: f64| {
            let n = 20_000;
            let mut x = mbar0;
            for _ in 0..n {
                x += (-v + x.cross(&w)) * (h / n as f64);
            }
            x - mbar0
        };
        let h = 0.04;
        let held = body_in_hand(&command(v, w), &camera, &m, &est, h);
        let (good, plain) = ((moved(&held, h) - want(h)).norm(), (moved(&v, h) - want(h)).norm());
        assert!(good < 0.05 * plain, "{good} {plain}");
    }

    #[test]
    fn spatial_hold_moves_o1_by_the_laws_velocity_held() {
        // Fixed camera, command in the camera's axes for the target's origin: O_1 = P + r.
        let r_cam = Rotation3::from_scaled_axis(Vector3::new(0.3, 0.1, -0.2));
        let s1 = Vector3::new(0.15, -0.1, 0.05);
        let est = Estimates { z1_star: 3.0, s1 };
        let (vp, w) = (Vector3::new(0.3, 0.2, -0.1), Vector3::new(0.2, -0.4, 0.5));
        let twist = RobotTwist { frame: CommandFrame::Camera, point: "target", v: vp, omega: w };
        let r0 = r_cam * s1;
        let h = 0.04;
        let want = (vp + w.cross(&r0)) * h;
        let moved = |v: &Vector3<f64>| v * h + so3::exp(&(w * h)) * r0 - r0;
        let held = spatial(&twist, &Mounting::default(), &r_cam, &est, h);
        let (good, plain) = ((moved(&held.v) - want).norm(), (moved(&vp) - want).norm());
        assert!(good < 0.05 * plain, "{good} {plain}");
        // No rotation, no correction.
        let still = RobotTwist { omega: Vector3::zeros(), ..twist };
        assert_eq!(spatial(&still, &Mounting::default(), &r_cam, &est, h).v, vp);
    }

    #[test]
    fn auto_follows_the_command_frame_and_spatial_needs_outer_axes() {
        use CommandFrame::*;
        let (fixed, hand) = (Configuration::FixedCamera, Configuration::CameraInHand);
        assert_eq!(Hold::Auto.resolve(fixed, Paper), Ok(Hold::Body));
        assert_eq!(Hold::Auto.resolve(fixed, Tool), Ok(Hold::Body));
        assert_eq!(Hold::Auto.resolve(fixed, Camera), Ok(Hold::Spatial));
        assert_eq!(Hold::Auto.resolve(fixed, Base), Ok(Hold::Spatial));
        assert_eq!(Hold::Auto.resolve(hand, Camera), Ok(Hold::Body));
        assert_eq!(Hold::Auto.resolve(hand, Tool), Ok(Hold::Body));
        assert!(Hold::Spatial.resolve(hand, Camera).is_err());
        assert!(Hold::Spatial.resolve(fixed, Paper).is_err());
        assert_eq!(Hold::None.resolve(fixed, Base), Ok(Hold::None));
    }
}
