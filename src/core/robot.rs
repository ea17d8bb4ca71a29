//! Commands in the robot's frames. The paper's commands are body twists: fixed camera,
//! (v_e, ω_e) of the target frame F in F's own axes — ẋ_f = R v_e, Ṙ = R [ω_e]× (61), (77);
//! camera-in-hand, (v_c, ω_c) of the camera in its own axes (44), (45). A robot takes a twist
//! of its tool: in the tool's own axes, or its velocity and angular velocity in the base's
//! axes (as e.g. a "speedl"/Cartesian velocity interface does). This module converts.
//!
//! For a frame B rigidly attached to the moving frame A, with B_from_A = (R_BA, p) (p: A's
//! origin in B), the body twists are related by ω_B = R_BA ω_A and v_B = R_BA v_A − ω_B × p
//! (the velocity of B's origin = that of A's origin + ω × (B's origin − A's origin)).
//! Re-expressing the body twist of B in another frame's axes C needs only R_CB.
//!
//! Never touches: I/O, OpenCV, Rerun.

use nalgebra::{Isometry3, Matrix4, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Serialize, Serializer};

use crate::core::control::Configuration;
use crate::core::geometry::so3;

/// The frame a command is given in.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
pub enum CommandFrame {
    /// The paper's: (v_e, ω_e) in F (fixed camera), (v_c, ω_c) in the camera frame (in hand).
    #[default]
    Paper,
    /// The moving body's velocity and angular velocity in the camera's axes (fixed camera:
    /// of the tool, or the target when no `tool_from_target` is given; in hand: the paper's).
    Camera,
    /// The tool's velocity and angular velocity in the robot base's axes (fixed camera; needs
    /// `base_from_camera`).
    Base,
    /// The tool's body twist: its origin's velocity and its angular velocity in its own axes.
    Tool,
}

impl CommandFrame {
    pub fn name(self) -> &'static str {
        match self {
            CommandFrame::Paper => "paper",
            CommandFrame::Camera => "camera",
            CommandFrame::Base => "base",
            CommandFrame::Tool => "tool",
        }
    }
}

impl Serialize for CommandFrame {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(self.name())
    }
}

/// Where things are mounted (each optional; [`check`] says which a frame needs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Mounting {
    /// The fixed camera's pose in the robot base (its extrinsics). With the camera in hand:
    /// the camera's pose in the base at this frame, as the arm has moved it (from TF: no flag
    /// gives it), for commands in the base's axes.
    pub base_from_camera: Option<Isometry3<f64>>,
    /// Fixed camera: the target frame F in the tool frame (the target is on the end-effector).
    pub tool_from_target: Option<Isometry3<f64>>,
    /// Camera-in-hand: the camera in the tool frame (the hand–eye transform).
    pub tool_from_camera: Option<Isometry3<f64>>,
}

/// A converted command: which frame's axes, the velocity of which point.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct RobotTwist {
    pub frame: CommandFrame,
    /// Whose origin `v` is the velocity of: "tool", "target" or "camera".
    pub point: &'static str,
    pub v: Vector3<f64>,
    pub omega: Vector3<f64>,
}

/// A robot frame that cannot be formed, or a transform that is not one.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum RobotError {
    #[error("--tool-from-camera is the hand–eye transform of --config camera-in-hand; with a fixed camera give --tool-from-target")]
    HandEyeWithFixedCamera,
    #[error("--command-frame base needs --base-from-camera (the fixed camera's pose in the robot base)")]
    BaseNeedsExtrinsics,
    #[error("--command-frame tool needs --tool-from-target (the target's pose in the tool frame)")]
    ToolNeedsTargetMount,
    #[error("--tool-from-target is for --config fixed-camera (the target on the end-effector); in hand give --tool-from-camera")]
    TargetMountInHand,
    #[error("--base-from-camera is the fixed camera's extrinsics; with the camera in hand it moves")]
    ExtrinsicsInHand,
    #[error("--command-frame base with the camera in hand needs the tool's pose in the base as the arm moves (the robot's forward kinematics) and the hand–eye transform: vservo reads both from TF with --ros2-image (the images' frame, --ros2-tool-frame, --ros2-base-frame); without TF use --command-frame tool with --tool-from-camera")]
    BaseInHandNeedsTf,
    #[error(
        "--command-frame tool needs --tool-from-camera (the camera's pose in the tool frame, the hand–eye transform)"
    )]
    ToolNeedsHandEye,
    #[error("not a list of numbers ({0})")]
    NotNumbers(String),
    #[error("a number is not finite")]
    NotFinite,
    #[error("rotation vector of {0:.3} rad: more than a full turn (radians expected)")]
    BeyondFullTurn(f64),
    #[error("the 4×4 matrix's last row is {0:?}, not [0, 0, 0, 1]")]
    NotHomogeneous([f64; 4]),
    #[error("the 4×4 matrix's upper-left 3×3 is not a rotation (‖RᵀR − I‖_max = {off:.2e}, det {det:.4})")]
    NotRotation { off: f64, det: f64 },
    #[error(
        "{0} numbers: expected 6 (rx,ry,rz,tx,ty,tz: rotation vector in rad, translation in m) or 16 (a 4×4 matrix)"
    )]
    Count(usize),
}

/// Whether `frame` can be formed for `configuration` from `mounting`, and no transform is
/// given that the configuration cannot use.
pub fn check(configuration: Configuration, frame: CommandFrame, m: &Mounting) -> Result<(), RobotError> {
    match configuration {
        Configuration::FixedCamera => {
            if m.tool_from_camera.is_some() {
                return Err(RobotError::HandEyeWithFixedCamera);
            }
            match frame {
                CommandFrame::Base if m.base_from_camera.is_none() => Err(RobotError::BaseNeedsExtrinsics),
                CommandFrame::Tool if m.tool_from_target.is_none() => Err(RobotError::ToolNeedsTargetMount),
                _ => Ok(()),
            }
        }
        Configuration::CameraInHand => {
            if m.tool_from_target.is_some() {
                return Err(RobotError::TargetMountInHand);
            }
            if m.base_from_camera.is_some() && frame != CommandFrame::Base {
                return Err(RobotError::ExtrinsicsInHand);
            }
            match frame {
                CommandFrame::Base if m.base_from_camera.is_none() || m.tool_from_camera.is_none() => {
                    Err(RobotError::BaseInHandNeedsTf)
                }
                CommandFrame::Tool if m.tool_from_camera.is_none() => Err(RobotError::ToolNeedsHandEye),
                _ => Ok(()),
            }
        }
    }
}

/// The body twist of B from that of A, with `b_from_a` = B_from_A (see the module docs).
pub fn body_twist_of_attached(
    b_from_a: &Isometry3<f64>,
    v_a: &Vector3<f64>,
    omega_a: &Vector3<f64>,
) -> (Vector3<f64>, Vector3<f64>) {
    let r = b_from_a.rotation;
    let omega_b = r * omega_a;
    (r * v_a - omega_b.cross(&b_from_a.translation.vector), omega_b)
}

/// The rotation from the fixed camera's axes to those of a twist in `frame` (camera or base):
/// the base's extrinsics for the base frame, identity for the camera's.
pub fn outer_from_camera(frame: CommandFrame, m: &Mounting) -> Rotation3<f64> {
    match (frame, &m.base_from_camera) {
        (CommandFrame::Base, Some(b)) => b.rotation.to_rotation_matrix(),
        _ => Rotation3::identity(),
    }
}

/// Converts the paper's command (v, ω) to `frame` (which [`check`] accepted). `cam_from_target`
/// is R of (5) (the target's orientation in the camera, R = R̄ R*), used by the fixed camera's
/// camera and base frames.
pub fn to_frame(
    configuration: Configuration,
    frame: CommandFrame,
    m: &Mounting,
    v: &Vector3<f64>,
    omega: &Vector3<f64>,
    cam_from_target: &Rotation3<f64>,
) -> RobotTwist {
    let twist = |point, (v, omega)| RobotTwist { frame, point, v, omega };
    match configuration {
        Configuration::FixedCamera => {
            if frame == CommandFrame::Paper {
                return twist("target", (*v, *omega));
            }
            let (point, (vt, wt), cam_from_tool) = match &m.tool_from_target {
                Some(tt) => (
                    "tool",
                    body_twist_of_attached(tt, v, omega),
                    cam_from_target * tt.rotation.inverse().to_rotation_matrix(),
                ),
                None => ("target", (*v, *omega), *cam_from_target),
            };
            match frame {
                CommandFrame::Tool => twist(point, (vt, wt)),
                CommandFrame::Camera | CommandFrame::Base | CommandFrame::Paper => {
                    let r = outer_from_camera(frame, m) * cam_from_tool;
                    twist(point, (r * vt, r * wt))
                }
            }
        }
        Configuration::CameraInHand => match (frame, &m.tool_from_camera) {
            (CommandFrame::Tool, Some(tc)) => twist("tool", body_twist_of_attached(tc, v, omega)),
            // The tool's body twist turned into the base's axes by the tool's orientation in
            // the base now (R_BT = R_BC R_TC⁻¹): the velocity of the tool's origin.
            (CommandFrame::Base, Some(tc)) if m.base_from_camera.is_some() => {
                let (vt, wt) = body_twist_of_attached(tc, v, omega);
                let bc = m.base_from_camera.unwrap_or_else(Isometry3::identity);
                let r = bc.rotation * tc.rotation.inverse();
                twist("tool", (r * vt, r * wt))
            }
            _ => twist("camera", (*v, *omega)),
        },
    }
}

/// Parses a rigid transform: "rx,ry,rz,tx,ty,tz" (rotation vector in rad, translation in m),
/// or the text of a 4×4 homogeneous matrix (16 numbers, row-major, separated by spaces,
/// commas, semicolons or brackets — as numpy.savetxt or a JSON [[…], …] array writes it).
pub fn parse_transform(text: &str) -> Result<Isometry3<f64>, RobotError> {
    let nums: Result<Vec<f64>, _> = text
        .split(|c: char| c.is_whitespace() || ",;[]".contains(c))
        .filter(|s| !s.is_empty())
        .map(|s| s.parse::<f64>())
        .collect();
    let nums = nums.map_err(|e| RobotError::NotNumbers(e.to_string()))?;
    if nums.iter().any(|x| !x.is_finite()) {
        return Err(RobotError::NotFinite);
    }
    match nums.len() {
        6 => {
            let rv = Vector3::new(nums[0], nums[1], nums[2]);
            if rv.norm() > 2.0 * std::f64::consts::PI {
                return Err(RobotError::BeyondFullTurn(rv.norm()));
            }
            Ok(Isometry3::from_parts(
                Translation3::new(nums[3], nums[4], nums[5]),
                UnitQuaternion::from_rotation_matrix(&so3::exp(&rv)),
            ))
        }
        16 => {
            let t = Matrix4::from_row_slice(&nums);
            let last = t.fixed_view::<1, 4>(3, 0);
            if (last[0].abs() + last[1].abs() + last[2].abs() + (last[3] - 1.0).abs()) > 1e-9 {
                return Err(RobotError::NotHomogeneous([last[0], last[1], last[2], last[3]]));
            }
            let r = t.fixed_view::<3, 3>(0, 0).into_owned();
            let off = (r.transpose() * r - nalgebra::Matrix3::identity()).abs().max();
            if off > 1e-4 || r.determinant() < 0.0 {
                return Err(RobotError::NotRotation { off, det: r.determinant() });
            }
            let rot = so3::nearest_rotation(&r);
            Ok(Isometry3::from_parts(
                Translation3::new(t[(0, 3)], t[(1, 3)], t[(2, 3)]),
                UnitQuaternion::from_rotation_matrix(&rot),
            ))
        }
        n => Err(RobotError::Count(n)),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn attached_frame_moves_with_the_body() {
        // B's origin and axes, moved by A's body twist for a small dt, agree with B's twist.
        let a = Isometry3::new(Vector3::new(0.3, -0.1, 2.0), Vector3::new(0.2, -0.4, 0.1));
        let b_from_a = Isometry3::new(Vector3::new(0.05, 0.12, -0.2), Vector3::new(-0.3, 0.5, 0.9));
        let (v, w) = (Vector3::new(0.1, -0.2, 0.05), Vector3::new(0.3, 0.1, -0.2));
        let dt = 1e-7;
        let step = |t: &Isometry3<f64>, v: &Vector3<f64>, w: &Vector3<f64>| t * Isometry3::new(v * dt, w * dt);
        let b0 = a * b_from_a.inverse();
        let b1 = step(&a, &v, &w) * b_from_a.inverse();
        let (vb, wb) = body_twist_of_attached(&b_from_a, &v, &w);
        let b1_direct = step(&b0, &vb, &wb);
        assert!((b1.translation.vector - b1_direct.translation.vector).norm() < 1e-12);
        assert!(b1.rotation.angle_to(&b1_direct.rotation) < 1e-12);
    }

    #[test]
    fn in_hand_base_twist_is_the_tools_twist_in_the_base_axes_as_the_arm_stands() {
        // The tool moved by its base-axes twist (v, ω of its origin) and the camera moved by
        // its own body twist end where the hand–eye transform says.
        let base_from_tool = Isometry3::new(Vector3::new(0.4, 0.1, 0.6), Vector3::new(0.3, -1.2, 0.4));
        let tool_from_camera = Isometry3::new(Vector3::new(0.0, 0.05, 0.1), Vector3::new(0.0, 0.0, 1.57));
        let m = Mounting {
            base_from_camera: Some(base_from_tool * tool_from_camera),
            tool_from_camera: Some(tool_from_camera),
            ..Default::default()
        };
        check(Configuration::CameraInHand, CommandFrame::Base, &m).unwrap();
        let (v, w) = (Vector3::new(0.02, -0.01, 0.03), Vector3::new(0.1, 0.2, -0.3));
        let t = to_frame(Configuration::CameraInHand, CommandFrame::Base, &m, &v, &w, &Rotation3::identity());
        assert_eq!(t.point, "tool");
        let dt = 1e-7;
        let cam1 = base_from_tool * tool_from_camera * Isometry3::new(v * dt, w * dt);
        let tool1 = Isometry3::from_parts(
            Translation3::from(base_from_tool.translation.vector + t.v * dt),
            UnitQuaternion::from_scaled_axis(t.omega * dt) * base_from_tool.rotation,
        );
        let cam1_via_tool = tool1 * tool_from_camera;
        assert!((cam1.translation.vector - cam1_via_tool.translation.vector).norm() < 1e-12);
        assert!(cam1.rotation.angle_to(&cam1_via_tool.rotation) < 1e-12);
        // Without the tool's pose in the base (no TF) it cannot be formed.
        let no_tf = Mounting { tool_from_camera: Some(tool_from_camera), ..Default::default() };
        let e = check(Configuration::CameraInHand, CommandFrame::Base, &no_tf).unwrap_err();
        assert_eq!(e, RobotError::BaseInHandNeedsTf);
        assert!(e.to_string().contains("forward kinematics") && e.to_string().contains("TF"), "{e}");
        // A base pose in hand is for the base frame only.
        assert_eq!(check(Configuration::CameraInHand, CommandFrame::Tool, &m), Err(RobotError::ExtrinsicsInHand));
    }

    #[test]
    fn transforms_parse_both_ways() {
        let a = parse_transform("0.1, -0.2, 0.3, 1, 2, 3").unwrap();
        let m = a.to_homogeneous();
        let text: String =
            (0..4).map(|i| (0..4).map(|j| format!("{:.17} ", m[(i, j)])).collect::<String>() + "\n").collect();
        let b = parse_transform(&text).unwrap();
        assert!((a.to_homogeneous() - b.to_homogeneous()).abs().max() < 1e-12);
        assert!(parse_transform("[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]")
            .unwrap()
            .to_homogeneous()
            .is_identity(0.0));
        assert_eq!(parse_transform("1 2 3"), Err(RobotError::Count(3)));
        assert!(parse_transform("1 2 3").unwrap_err().to_string().contains("3 numbers"));
        let scaled = parse_transform("[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]").unwrap_err();
        assert!(matches!(scaled, RobotError::NotRotation { det, .. } if (det - 2.0).abs() < 1e-12), "{scaled:?}");
        assert!(scaled.to_string().contains("not a rotation"));
        assert_eq!(
            parse_transform("[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,1,1]]"),
            Err(RobotError::NotHomogeneous([0.0, 0.0, 1.0, 1.0]))
        );
        assert!(
            matches!(parse_transform("0,0,90,0,0,0"), Err(RobotError::BeyondFullTurn(a)) if (a - 90.0).abs() < 1e-12)
        );
        assert!(parse_transform("0,0,90,0,0,0").unwrap_err().to_string().contains("radians"));
        assert!(matches!(parse_transform("a,b"), Err(RobotError::NotNumbers(_))));
        assert_eq!(parse_transform("0,0,0,1,2,inf"), Err(RobotError::NotFinite));
    }
}
