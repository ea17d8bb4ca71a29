//! The ROS 2 messages vservo reads and writes, as serde structs in the field order of their
//! `.msg`/`.srv` definitions (CDR encodes a struct as its fields in order, nothing else).
//! No maintained crate carries these as plain serde types for `ros2-client`, so they are
//! written out here; each names its ROS type in [`RosType::TYPE`].
//!
//! Wire notes: the messages are identical on Humble, Jazzy and Kilted (none of these types
//! changed between them). A `.srv` with an empty request (`std_srvs/Trigger`) is encoded with
//! the one `uint8 structure_needs_at_least_one_member` that rosidl adds to empty structs.

use serde::{Deserialize, Serialize};

/// A message's ROS package and type name ("sensor_msgs", "Image"), and its definition as
/// rosbag2 stores it beside the messages (MCAP schema encoding `ros2msg`: the `.msg` text,
/// then each type it uses after a line of 80 `=` and `MSG: pkg/Name`).
pub trait RosType {
    const TYPE: (&'static str, &'static str);
    const DEFINITION: &'static str;
    /// "pkg/msg/Name", as rosbag2 and `ros2 topic` write a type.
    fn type_name() -> String {
        format!("{}/msg/{}", Self::TYPE.0, Self::TYPE.1)
    }
}

macro_rules! ros_message {
    ($t:ty, $pkg:literal, $name:literal, $def:expr) => {
        impl RosType for $t {
            const TYPE: (&'static str, &'static str) = ($pkg, $name);
            const DEFINITION: &'static str = $def;
        }
        impl ros2_client::Message for $t {}
    };
}

/// The definitions of the types the messages below are made of, from their published
/// `.msg` files (comments left out: they are not part of the type).
macro_rules! dependency {
    ($name:literal, $body:literal) => {
        concat!(
            "================================================================================\nMSG: ",
            $name,
            "\n",
            $body
        )
    };
}
macro_rules! header_deps {
    () => {
        concat!(
            dependency!("std_msgs/Header", "builtin_interfaces/Time stamp\nstring frame_id\n"),
            dependency!("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n")
        )
    };
}

/// builtin_interfaces/Time.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// Seconds since the epoch of the clock that stamped it.
    pub fn secs(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
    pub fn is_zero(&self) -> bool {
        self.sec == 0 && self.nanosec == 0
    }
    /// This machine's clock now (ROS time without simulated time is the system clock).
    pub fn now() -> Self {
        let d = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default();
        Self { sec: d.as_secs().min(i32::MAX as u64) as i32, nanosec: d.subsec_nanos() }
    }
}

/// std_msgs/Header.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

/// sensor_msgs/Image.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    /// Bytes per row (≥ width × bytes per pixel).
    pub step: u32,
    /// Read and written as one byte string (not byte by byte: a 1080p frame is 6 MB).
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}
ros_message!(
    Image,
    "sensor_msgs",
    "Image",
    concat!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
        header_deps!()
    )
);

/// sensor_msgs/CompressedImage (image_transport's `…/compressed`: `format` "jpeg", "png", or
/// "mono8; jpeg compressed mono8" and the like).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CompressedImage {
    pub header: Header,
    pub format: String,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}
ros_message!(
    CompressedImage,
    "sensor_msgs",
    "CompressedImage",
    concat!("std_msgs/Header header\nstring format\nuint8[] data\n", header_deps!())
);

/// sensor_msgs/RegionOfInterest.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

/// sensor_msgs/CameraInfo.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    /// K, row-major 3×3.
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}
ros_message!(
    CameraInfo,
    "sensor_msgs",
    "CameraInfo",
    concat!(
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nRegionOfInterest roi\n",
        header_deps!(),
        dependency!(
            "sensor_msgs/RegionOfInterest",
            "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n"
        )
    )
);

/// geometry_msgs/Vector3.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

impl From<nalgebra::Vector3<f64>> for Vector3 {
    fn from(v: nalgebra::Vector3<f64>) -> Self {
        Self { x: v.x, y: v.y, z: v.z }
    }
}

/// geometry_msgs/Twist.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}

/// geometry_msgs/TwistStamped.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}
ros_message!(
    TwistStamped,
    "geometry_msgs",
    "TwistStamped",
    concat!(
        "std_msgs/Header header\nTwist twist\n",
        header_deps!(),
        dependency!("geometry_msgs/Twist", "Vector3 linear\nVector3 angular\n"),
        dependency!("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n")
    )
);

/// std_msgs/String.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}
ros_message!(StringMsg, "std_msgs", "String", "string data\n");

/// std_srvs/SetBool request.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SetBoolRequest {
    pub data: bool,
}
impl ros2_client::Message for SetBoolRequest {}

/// std_srvs/SetBool and std_srvs/Trigger response.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct SuccessResponse {
    pub success: bool,
    pub message: String,
}
impl ros2_client::Message for SuccessResponse {}

/// std_srvs/Trigger request: empty, so one placeholder byte on the wire.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TriggerRequest {
    pub structure_needs_at_least_one_member: u8,
}
impl ros2_client::Message for TriggerRequest {}

/// std_msgs/Int8 (Humble's MoveIt Servo publishes its status code as one on `~/status`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct Int8Msg {
    pub data: i8,
}
ros_message!(Int8Msg, "std_msgs", "Int8", "int8 data\n");

/// moveit_msgs/ServoStatus (Jazzy's and later MoveIt Servo on `~/status`): the status code
/// (`moveit_servo::StatusCode`) and its text.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ServoStatus {
    pub code: i8,
    pub message: String,
}
ros_message!(ServoStatus, "moveit_msgs", "ServoStatus", "int8 code\nstring message\n");

/// moveit_msgs/ServoCommandType request: `command_type` JOINT_JOG 0, TWIST 1, POSE 2.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ServoCommandTypeRequest {
    pub command_type: i8,
}
impl ros2_client::Message for ServoCommandTypeRequest {}

impl ServoCommandTypeRequest {
    pub const JOINT_JOG: i8 = 0;
    pub const TWIST: i8 = 1;
    pub const POSE: i8 = 2;
}

/// moveit_msgs/ServoCommandType response.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct ServoCommandTypeResponse {
    pub success: bool,
}
impl ros2_client::Message for ServoCommandTypeResponse {}

/// geometry_msgs/Quaternion (x, y, z, w).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

/// geometry_msgs/Transform: the child frame's origin and orientation in the parent frame.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

impl Transform {
    /// parent_from_child as an isometry (the quaternion normalised; None if it is zero or
    /// not finite).
    pub fn isometry(&self) -> Option<nalgebra::Isometry3<f64>> {
        let (t, q) = (self.translation, self.rotation);
        let q = nalgebra::Quaternion::new(q.w, q.x, q.y, q.z);
        let n = q.norm();
        if !(n.is_finite() && n > 1e-9) || ![t.x, t.y, t.z].iter().all(|v| v.is_finite()) {
            return None;
        }
        Some(nalgebra::Isometry3::from_parts(
            nalgebra::Translation3::new(t.x, t.y, t.z),
            nalgebra::UnitQuaternion::from_quaternion(q),
        ))
    }

    pub fn from_isometry(iso: &nalgebra::Isometry3<f64>) -> Self {
        let q = iso.rotation.quaternion();
        Self { translation: iso.translation.vector.into(), rotation: Quaternion { x: q.i, y: q.j, z: q.k, w: q.w } }
    }
}

/// geometry_msgs/TransformStamped: `child_frame_id`'s pose in `header.frame_id`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

/// tf2_msgs/TFMessage (`/tf`, `/tf_static`).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}
ros_message!(
    TfMessage,
    "tf2_msgs",
    "TFMessage",
    concat!(
        "geometry_msgs/TransformStamped[] transforms\n",
        dependency!(
            "geometry_msgs/TransformStamped",
            "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
        ),
        header_deps!(),
        dependency!("geometry_msgs/Transform", "Vector3 translation\nQuaternion rotation\n"),
        dependency!("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
        dependency!("geometry_msgs/Quaternion", "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n")
    )
);

/// apriltag_msgs/Point (christianrauch/apriltag_msgs `msg/Point.msg`: `float64 x`,
/// `float64 y`): a point in pixels, as libapriltag reports it (pixel centres at half-integers).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AprilTagPoint {
    pub x: f64,
    pub y: f64,
}

/// apriltag_msgs/AprilTagDetection (`msg/AprilTagDetection.msg`: `string family`, `int32 id`,
/// `int32 hamming`, `float32 goodness`, `float32 decision_margin`, `Point centre`,
/// `Point[4] corners`, `float64[9] homography`). christianrauch/apriltag_ros fills it from
/// libapriltag's `apriltag_detection_t`: `family` is the family's name ("tag36h11"), `centre`
/// is `c`, `corners` is `p` copied as it is (libapriltag's order, see
/// [`crate::io::ros2::detections::corners_from_library`]) and `homography` is `H`, row-major.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AprilTagDetection {
    pub family: String,
    pub id: i32,
    pub hamming: i32,
    pub goodness: f32,
    pub decision_margin: f32,
    pub centre: AprilTagPoint,
    /// A fixed array of four: no length on the wire.
    pub corners: [AprilTagPoint; 4],
    pub homography: [f64; 9],
}

/// apriltag_msgs/AprilTagDetectionArray (`msg/AprilTagDetectionArray.msg`: `std_msgs/Header
/// header`, `AprilTagDetection[] detections`): what apriltag_ros publishes on `detections`
/// for every image, its header the image's (so `header.stamp` is the frame's time), and
/// empty when no tag was seen.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AprilTagDetectionArray {
    pub header: Header,
    pub detections: Vec<AprilTagDetection>,
}
ros_message!(
    AprilTagDetectionArray,
    "apriltag_msgs",
    "AprilTagDetectionArray",
    concat!(
        "std_msgs/Header header\nAprilTagDetection[] detections\n",
        header_deps!(),
        dependency!(
            "apriltag_msgs/AprilTagDetection",
            "string family\nint32 id\nint32 hamming\nfloat32 goodness\nfloat32 decision_margin\nPoint centre\nPoint[4] corners\nfloat64[9] homography\n"
        ),
        dependency!("apriltag_msgs/Point", "float64 x\nfloat64 y\n")
    )
);

/// A message as rosbag2 stores it (and DDS carries it): the 4-byte CDR encapsulation header
/// (little-endian plain CDR, `00 01 00 00`), then the fields in order.
pub fn to_cdr<T: Serialize>(msg: &T) -> Vec<u8> {
    let mut out = vec![0u8, 1, 0, 0];
    // Writing into a Vec cannot fail; a type serde cannot encode as CDR is a bug here.
    cdr_encoding::to_writer::<T, byteorder::LittleEndian, _>(&mut out, msg)
        .expect("the message types here all encode as CDR");
    out
}

/// A message from CDR with its encapsulation header (either byte order), or why not.
pub fn from_cdr<T: serde::de::DeserializeOwned>(bytes: &[u8]) -> Result<T, String> {
    let (Some(head), Some(body)) = (bytes.get(..4), bytes.get(4..)) else {
        return Err(format!("{} bytes: shorter than CDR's 4-byte header", bytes.len()));
    };
    let decoded = match (head[0], head[1]) {
        (0, 0) => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        (0, 1) => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        _ => return Err(format!("encapsulation {:02x} {:02x} is not plain CDR", head[0], head[1])),
    };
    decoded.map(|(m, _)| m).map_err(|e| format!("does not decode: {e}"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cdr_round_trips_and_lays_out_fields_as_the_wire_does() {
        let t = TwistStamped {
            header: Header { stamp: Time { sec: 7, nanosec: 9 }, frame_id: "ab".into() },
            twist: Twist { linear: Vector3 { x: 1.0, y: 2.0, z: 3.0 }, angular: Vector3 { x: -1.0, y: 0.5, z: 0.0 } },
        };
        let b = to_cdr(&t);
        // header; sec, nanosec, string length 3, "ab\0" (15 bytes), one byte to align the six
        // doubles at 8 (counted from the end of the header).
        assert_eq!(&b[..4], &[0, 1, 0, 0]);
        assert_eq!(&b[4..16], &[7, 0, 0, 0, 9, 0, 0, 0, 3, 0, 0, 0]);
        assert_eq!(&b[16..19], b"ab\0");
        assert_eq!(b.len(), 4 + 16 + 48);
        assert_eq!(from_cdr::<TwistStamped>(&b).unwrap(), t);
        assert!(from_cdr::<TwistStamped>(&b[..20]).is_err());
        assert!(from_cdr::<TwistStamped>(&[0, 1]).unwrap_err().contains("4-byte"));
    }

    #[test]
    fn an_apriltag_detection_array_lays_out_as_cdr_does() {
        // The layout worked out by hand from the three .msg files of apriltag_msgs and CDR's
        // rules (each primitive aligned to its size, counted from the end of the 4-byte
        // encapsulation header; a sequence and a string lead with a uint32 length, the
        // string's counting its NUL; a fixed array has no length).
        let det = AprilTagDetection {
            family: "tag36h11".into(),
            id: 3,
            hamming: 1,
            goodness: 0.0,
            decision_margin: 42.5,
            centre: AprilTagPoint { x: 100.5, y: 200.25 },
            corners: [
                AprilTagPoint { x: 1.0, y: 2.0 },
                AprilTagPoint { x: 3.0, y: 4.0 },
                AprilTagPoint { x: 5.0, y: 6.0 },
                AprilTagPoint { x: 7.0, y: 8.0 },
            ],
            homography: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        };
        let m = AprilTagDetectionArray {
            header: Header { stamp: Time { sec: 5, nanosec: 6 }, frame_id: "cam".into() },
            detections: vec![det],
        };
        let b = to_cdr(&m);
        let body = &b[4..];
        let f64_at = |o: usize| f64::from_le_bytes(body[o..o + 8].try_into().unwrap());
        let u32_at = |o: usize| u32::from_le_bytes(body[o..o + 4].try_into().unwrap());
        // Header: sec, nanosec, "cam" (length 4 with its NUL) → 16 bytes.
        assert_eq!(&body[..16], &[5, 0, 0, 0, 6, 0, 0, 0, 4, 0, 0, 0, b'c', b'a', b'm', 0]);
        // detections: one element; family "tag36h11" (9 with the NUL) at 20..24 + 24..33.
        assert_eq!(u32_at(16), 1);
        assert_eq!(u32_at(20), 9);
        assert_eq!(&body[24..33], b"tag36h11\0");
        // id, hamming at 36 and 40 (33 padded to 36); goodness 44, decision_margin 48.
        assert_eq!((u32_at(36), u32_at(40)), (3, 1));
        assert_eq!(f32::from_le_bytes(body[44..48].try_into().unwrap()), 0.0);
        assert_eq!(f32::from_le_bytes(body[48..52].try_into().unwrap()), 42.5);
        // centre at 56 (52 padded to 8), the four corners at 72 without a length, then H.
        assert_eq!(&body[52..56], &[0, 0, 0, 0]);
        assert_eq!((f64_at(56), f64_at(64)), (100.5, 200.25));
        let corners: Vec<f64> = (0..8).map(|i| f64_at(72 + 8 * i)).collect();
        assert_eq!(corners, [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]);
        assert_eq!((f64_at(136), f64_at(136 + 4 * 8), f64_at(136 + 8 * 8)), (1.0, 1.0, 1.0));
        assert_eq!(body.len(), 136 + 72);
        assert_eq!(from_cdr::<AprilTagDetectionArray>(&b).unwrap(), m);
        assert_eq!(AprilTagDetectionArray::type_name(), "apriltag_msgs/msg/AprilTagDetectionArray");
        for u in [
            "MSG: apriltag_msgs/AprilTagDetection",
            "Point[4] corners",
            "MSG: apriltag_msgs/Point",
            "MSG: std_msgs/Header",
        ] {
            assert!(AprilTagDetectionArray::DEFINITION.contains(u), "{u}");
        }
    }

    #[test]
    fn definitions_name_every_type_they_use() {
        for (def, uses) in [
            (
                TwistStamped::DEFINITION,
                &["MSG: std_msgs/Header", "MSG: geometry_msgs/Vector3", "MSG: builtin_interfaces/Time"][..],
            ),
            (CameraInfo::DEFINITION, &["MSG: sensor_msgs/RegionOfInterest", "float64[12] p"][..]),
            (Image::DEFINITION, &["uint8[] data", "MSG: std_msgs/Header"][..]),
        ] {
            for u in uses {
                assert!(def.contains(u), "{u} missing from {def}");
            }
        }
        assert_eq!(Image::type_name(), "sensor_msgs/msg/Image");
    }
}
