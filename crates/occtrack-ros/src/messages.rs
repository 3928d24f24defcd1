//! The ROS 2 message types occtrack reads and writes: a few of `common_interfaces`
//! (`std_msgs`, `geometry_msgs`, Jazzy), as serde structs whose field order is the
//! definition's, so that plain CDR ([`encode`], [`decode`]) gives the bytes any ROS 2 node
//! sends.
//!
//! Each top-level type carries, through [`RosMessage`], its name, its `ros2msg` schema (the
//! definition followed by those of the types it uses, each after a line of 80 `=` and
//! `MSG: package/Name`, the text rosbag2 and Foxglove read from an MCAP schema) and its RIHS01
//! type hash (the SHA-256 of its type description, REP 2011), which rosbag2's `metadata.yaml`
//! and rmw_zenoh's key expressions name. The hashes are those of Jazzy's definitions; the CI
//! checks every one, and every schema, against an independent ROS 2 implementation
//! (`rosbags`' typestore, `tools/check_bag.py`).

use byteorder::{BigEndian, LittleEndian};
use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};
use serde_big_array::BigArray;

/// A message type of `common_interfaces`.
pub trait RosMessage: Serialize + DeserializeOwned {
    /// Its full name, e.g. `geometry_msgs/msg/PoseStamped`.
    const TYPE: &'static str;
    /// Its `ros2msg` schema: its definition and those of the types it uses.
    const SCHEMA: &'static str;
    /// Its RIHS01 type hash (`RIHS01_` and 64 hexadecimal digits).
    const HASH: &'static str;
}

/// `builtin_interfaces/msg/Time`: seconds and nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Time {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds past `sec`, below 10⁹.
    pub nanosec: u32,
}

impl Time {
    /// The time of `nanoseconds` since the start (simulation time 0).
    pub fn from_nanoseconds(nanoseconds: u64) -> Self {
        Self {
            sec: i32::try_from(nanoseconds / 1_000_000_000).unwrap_or(i32::MAX),
            nanosec: (nanoseconds % 1_000_000_000) as u32,
        }
    }

    /// Nanoseconds since time 0 (`None` before it, or for `nanosec` ≥ 10⁹).
    pub fn nanoseconds(&self) -> Option<u64> {
        let sec = u64::try_from(self.sec).ok()?;
        (self.nanosec < 1_000_000_000).then(|| sec * 1_000_000_000 + u64::from(self.nanosec))
    }
}

/// `std_msgs/msg/Header`.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Header {
    /// When the data holds.
    pub stamp: Time,
    /// The frame the data is expressed in.
    pub frame_id: String,
}

/// `geometry_msgs/msg/Point`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Point {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Vector3`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Vector3 {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
}

/// `geometry_msgs/msg/Quaternion`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    /// x.
    pub x: f64,
    /// y.
    pub y: f64,
    /// z.
    pub z: f64,
    /// w.
    pub w: f64,
}

impl Default for Quaternion {
    /// The identity (the definition's defaults).
    fn default() -> Self {
        Self { x: 0.0, y: 0.0, z: 0.0, w: 1.0 }
    }
}

/// `geometry_msgs/msg/Pose`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Pose {
    /// Position.
    pub position: Point,
    /// Orientation.
    pub orientation: Quaternion,
}

/// `geometry_msgs/msg/PoseStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PoseStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The pose.
    pub pose: Pose,
}

/// `geometry_msgs/msg/PoseWithCovariance`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    /// The pose.
    pub pose: Pose,
    /// Row-major 6 × 6 covariance of (x, y, z, rotation about x, y, z).
    #[serde(with = "BigArray")]
    pub covariance: [f64; 36],
}

/// `geometry_msgs/msg/PoseWithCovarianceStamped`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovarianceStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The pose and its covariance.
    pub pose: PoseWithCovariance,
}

/// `geometry_msgs/msg/Twist`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct Twist {
    /// Linear velocity.
    pub linear: Vector3,
    /// Angular velocity.
    pub angular: Vector3,
}

/// `geometry_msgs/msg/TwistStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct TwistStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The velocity.
    pub twist: Twist,
}

/// `geometry_msgs/msg/PointStamped`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct PointStamped {
    /// Stamp and frame.
    pub header: Header,
    /// The point.
    pub point: Point,
}

/// `std_msgs/msg/ColorRGBA`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ColorRgba {
    /// Red, 0–1.
    pub r: f32,
    /// Green, 0–1.
    pub g: f32,
    /// Blue, 0–1.
    pub b: f32,
    /// Opacity, 0–1.
    pub a: f32,
}

/// `builtin_interfaces/msg/Duration`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Duration {
    /// Whole seconds.
    pub sec: i32,
    /// Nanoseconds past `sec`.
    pub nanosec: u32,
}

/// `sensor_msgs/msg/CompressedImage` (a marker's texture; occtrack leaves it empty).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CompressedImage {
    /// Stamp and frame.
    pub header: Header,
    /// The encoding, e.g. `png`.
    pub format: String,
    /// The bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/UVCoordinate`.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct UvCoordinate {
    /// u.
    pub u: f32,
    /// v.
    pub v: f32,
}

/// `visualization_msgs/msg/MeshFile` (a marker's mesh; occtrack leaves it empty).
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct MeshFile {
    /// The file's name.
    pub filename: String,
    /// Its bytes.
    pub data: Vec<u8>,
}

/// `visualization_msgs/msg/Marker` (Jazzy: with texture and mesh fields).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct Marker {
    /// Stamp and frame.
    pub header: Header,
    /// Namespace: with `id`, which marker a message replaces.
    pub ns: String,
    /// Identifier within `ns`.
    pub id: i32,
    /// Shape ([`Marker::CUBE`], [`Marker::SPHERE`], [`Marker::CYLINDER`], [`Marker::LINE_LIST`], …).
    #[serde(rename = "type")]
    pub kind: i32,
    /// [`Marker::ADD`] (add or replace).
    pub action: i32,
    /// The shape's pose.
    pub pose: Pose,
    /// Its size along its axes (a line list: the line width in x).
    pub scale: Vector3,
    /// Its colour.
    pub color: ColorRgba,
    /// How long it stays (0: until replaced).
    pub lifetime: Duration,
    /// Whether it follows its frame.
    pub frame_locked: bool,
    /// A line list's end points, in pairs.
    pub points: Vec<Point>,
    /// Per-point colours (empty: `color`).
    pub colors: Vec<ColorRgba>,
    /// Texture (unused).
    pub texture_resource: String,
    /// Texture (unused).
    pub texture: CompressedImage,
    /// Texture coordinates (unused).
    pub uv_coordinates: Vec<UvCoordinate>,
    /// Text (unused).
    pub text: String,
    /// Mesh (unused).
    pub mesh_resource: String,
    /// Mesh (unused).
    pub mesh_file: MeshFile,
    /// Mesh (unused).
    pub mesh_use_embedded_materials: bool,
}

impl Marker {
    /// A box.
    pub const CUBE: i32 = 1;
    /// An ellipsoid (scale: its diameters).
    pub const SPHERE: i32 = 2;
    /// An elliptic cylinder along its z axis.
    pub const CYLINDER: i32 = 3;
    /// Line segments between consecutive pairs of `points`.
    pub const LINE_LIST: i32 = 5;
    /// Add, or replace the marker of the same `ns` and `id`.
    pub const ADD: i32 = 0;
}

/// `visualization_msgs/msg/MarkerArray`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MarkerArray {
    /// The markers.
    pub markers: Vec<Marker>,
}

/// The line between a schema's definitions.
macro_rules! separator {
    () => {
        "================================================================================\n"
    };
}

macro_rules! header_schema {
    () => {
        concat!(
            separator!(),
            "MSG: std_msgs/Header\n",
            "builtin_interfaces/Time stamp\n",
            "string frame_id\n",
            separator!(),
            "MSG: builtin_interfaces/Time\n",
            "int32 sec\n",
            "uint32 nanosec\n"
        )
    };
}

macro_rules! pose_schema {
    () => {
        concat!(
            separator!(),
            "MSG: geometry_msgs/Pose\n",
            "geometry_msgs/Point position\n",
            "geometry_msgs/Quaternion orientation\n",
            point_schema!(),
            separator!(),
            "MSG: geometry_msgs/Quaternion\n",
            "float64 x 0\n",
            "float64 y 0\n",
            "float64 z 0\n",
            "float64 w 1\n"
        )
    };
}

macro_rules! point_schema {
    () => {
        concat!(separator!(), "MSG: geometry_msgs/Point\n", "float64 x\n", "float64 y\n", "float64 z\n")
    };
}

/// `geometry_msgs/Twist`'s definition and the one of the type it uses (its own schema, and the
/// tail of `TwistStamped`'s).
macro_rules! twist_schema {
    () => {
        concat!(
            "geometry_msgs/Vector3 linear\n",
            "geometry_msgs/Vector3 angular\n",
            separator!(),
            "MSG: geometry_msgs/Vector3\n",
            "float64 x\n",
            "float64 y\n",
            "float64 z\n"
        )
    };
}

impl RosMessage for MarkerArray {
    const TYPE: &'static str = "visualization_msgs/msg/MarkerArray";
    const SCHEMA: &'static str = concat!(
        "visualization_msgs/Marker[] markers\n",
        separator!(),
        "MSG: visualization_msgs/Marker\n",
        "int32 ARROW=0\n",
        "int32 CUBE=1\n",
        "int32 SPHERE=2\n",
        "int32 CYLINDER=3\n",
        "int32 LINE_STRIP=4\n",
        "int32 LINE_LIST=5\n",
        "int32 CUBE_LIST=6\n",
        "int32 SPHERE_LIST=7\n",
        "int32 POINTS=8\n",
        "int32 TEXT_VIEW_FACING=9\n",
        "int32 MESH_RESOURCE=10\n",
        "int32 TRIANGLE_LIST=11\n",
        "int32 ARROW_STRIP=12\n",
        "int32 ADD=0\n",
        "int32 MODIFY=0\n",
        "int32 DELETE=2\n",
        "int32 DELETEALL=3\n",
        "std_msgs/Header header\n",
        "string ns\n",
        "int32 id\n",
        "int32 type\n",
        "int32 action\n",
        "geometry_msgs/Pose pose\n",
        "geometry_msgs/Vector3 scale\n",
        "std_msgs/ColorRGBA color\n",
        "builtin_interfaces/Duration lifetime\n",
        "bool frame_locked\n",
        "geometry_msgs/Point[] points\n",
        "std_msgs/ColorRGBA[] colors\n",
        "string texture_resource\n",
        "sensor_msgs/CompressedImage texture\n",
        "visualization_msgs/UVCoordinate[] uv_coordinates\n",
        "string text\n",
        "string mesh_resource\n",
        "visualization_msgs/MeshFile mesh_file\n",
        "bool mesh_use_embedded_materials\n",
        header_schema!(),
        pose_schema!(),
        separator!(),
        "MSG: geometry_msgs/Vector3\n",
        "float64 x\n",
        "float64 y\n",
        "float64 z\n",
        separator!(),
        "MSG: std_msgs/ColorRGBA\n",
        "float32 r\n",
        "float32 g\n",
        "float32 b\n",
        "float32 a\n",
        separator!(),
        "MSG: builtin_interfaces/Duration\n",
        "int32 sec\n",
        "uint32 nanosec\n",
        separator!(),
        "MSG: sensor_msgs/CompressedImage\n",
        "std_msgs/Header header\n",
        "string format\n",
        "uint8[] data\n",
        separator!(),
        "MSG: visualization_msgs/UVCoordinate\n",
        "float32 u\n",
        "float32 v\n",
        separator!(),
        "MSG: visualization_msgs/MeshFile\n",
        "string filename\n",
        "uint8[] data\n"
    );
    const HASH: &'static str = "RIHS01_86cb8800b6fb05b5eff1abd7a56f62a5641d3ae9a1c29e78e67e704f1d067dcf";
}

impl RosMessage for PoseStamped {
    const TYPE: &'static str = "geometry_msgs/msg/PoseStamped";
    const SCHEMA: &'static str =
        concat!("std_msgs/Header header\n", "geometry_msgs/Pose pose\n", header_schema!(), pose_schema!());
    const HASH: &'static str = "RIHS01_10f3786d7d40fd2b54367835614bff85d4ad3b5dab62bf8bca0cc232d73b4cd8";
}

impl RosMessage for PoseWithCovarianceStamped {
    const TYPE: &'static str = "geometry_msgs/msg/PoseWithCovarianceStamped";
    const SCHEMA: &'static str = concat!(
        "std_msgs/Header header\n",
        "geometry_msgs/PoseWithCovariance pose\n",
        header_schema!(),
        separator!(),
        "MSG: geometry_msgs/PoseWithCovariance\n",
        "geometry_msgs/Pose pose\n",
        "float64[36] covariance\n",
        pose_schema!()
    );
    const HASH: &'static str = "RIHS01_26432f9803e43727d3c8f668d1fdb3c630f548af631e2f4e31382371bfea3b6e";
}

impl RosMessage for TwistStamped {
    const TYPE: &'static str = "geometry_msgs/msg/TwistStamped";
    const SCHEMA: &'static str = concat!(
        "std_msgs/Header header\n",
        "geometry_msgs/Twist twist\n",
        header_schema!(),
        separator!(),
        "MSG: geometry_msgs/Twist\n",
        twist_schema!()
    );
    const HASH: &'static str = "RIHS01_5f0fcd4f81d5d06ad9b4c4c63e3ea51b82d6ae4d0558f1d475229b1121db6f64";
}

impl RosMessage for Twist {
    const TYPE: &'static str = "geometry_msgs/msg/Twist";
    const SCHEMA: &'static str = twist_schema!();
    const HASH: &'static str = "RIHS01_9c45bf16fe0983d80e3cfe750d6835843d265a9a6c46bd2e609fcddde6fb8d2a";
}

/// `rosgraph_msgs/msg/Clock`: the simulation time a `/clock` publisher gives every node.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct Clock {
    /// The current time.
    pub clock: Time,
}

impl RosMessage for Clock {
    const TYPE: &'static str = "rosgraph_msgs/msg/Clock";
    const SCHEMA: &'static str = concat!(
        "builtin_interfaces/Time clock\n",
        separator!(),
        "MSG: builtin_interfaces/Time\n",
        "int32 sec\n",
        "uint32 nanosec\n"
    );
    const HASH: &'static str = "RIHS01_692f7a66e93a3c83e71765d033b60349ba68023a8c689a79e48078bcb5c58564";
}

impl RosMessage for PointStamped {
    const TYPE: &'static str = "geometry_msgs/msg/PointStamped";
    const SCHEMA: &'static str =
        concat!("std_msgs/Header header\n", "geometry_msgs/Point point\n", header_schema!(), point_schema!());
    const HASH: &'static str = "RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897";
}

/// A CDR payload that cannot be decoded.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CdrError {
    /// Shorter than the 4-byte encapsulation header.
    #[error("the payload has {0} bytes, fewer than the 4 of the CDR encapsulation header")]
    Truncated(usize),
    /// An encapsulation other than plain CDR (little- or big-endian).
    #[error("encapsulation {0:#06x} is not plain CDR (0x0000 big-endian, 0x0001 little-endian)")]
    Encapsulation(u16),
    /// The body does not decode as the type.
    #[error("the payload does not decode as {ty}: {reason}")]
    Body {
        /// The type expected.
        ty: &'static str,
        /// What the decoder said.
        reason: String,
    },
}

/// The CDR payload of `message` as ROS 2 sends it: the encapsulation header of little-endian
/// plain CDR (`00 01 00 00`), then the body, aligned from its first byte.
pub fn encode<M: RosMessage>(message: &M) -> Vec<u8> {
    let mut bytes = vec![0x00, 0x01, 0x00, 0x00];
    // The types above hold only numbers, fixed arrays and strings, which plain CDR always
    // encodes: an error here is a bug of this module, not of its input.
    let body =
        cdr_encoding::to_vec::<M, LittleEndian>(message).expect("plain CDR encodes every common_interfaces type");
    bytes.extend_from_slice(&body);
    bytes
}

/// The message of a CDR payload (either byte order).
///
/// # Errors
/// [`CdrError`] for a short payload, another encapsulation or a body that is not the type.
pub fn decode<M: RosMessage>(payload: &[u8]) -> Result<M, CdrError> {
    if payload.len() < 4 {
        return Err(CdrError::Truncated(payload.len()));
    }
    let kind = u16::from_be_bytes([payload[0], payload[1]]);
    let body = &payload[4..];
    let decoded = match kind {
        0x0001 => cdr_encoding::from_bytes::<M, LittleEndian>(body),
        0x0000 => cdr_encoding::from_bytes::<M, BigEndian>(body),
        other => return Err(CdrError::Encapsulation(other)),
    };
    decoded.map(|(m, _)| m).map_err(|e| CdrError::Body { ty: M::TYPE, reason: e.to_string() })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pose_stamped() -> PoseStamped {
        PoseStamped {
            header: Header { stamp: Time { sec: 0, nanosec: 100_000_000 }, frame_id: "world".to_owned() },
            pose: Pose { position: Point { x: 1.0, y: 2.0, z: 3.0 }, orientation: Quaternion::default() },
        }
    }

    #[test]
    fn a_pose_stamped_encodes_as_ros_2_does() {
        // The bytes rosbags 0.11.9's `serialize_cdr` (an independent ROS 2 implementation)
        // gives for this message: header, stamp (0 s, 10⁸ ns), "world" with its terminator and
        // its length 6, padding to 8, then seven float64.
        let expected = "000100000000000000e1f50506000000776f726c6400000000000000000000000000f03f\
                        00000000000000400000000000000840000000000000000000000000000000000000000000\
                        000000000000000000f03f";
        let hex: String = encode(&pose_stamped()).iter().map(|b| format!("{b:02x}")).collect();
        assert_eq!(hex, expected);
    }

    #[test]
    fn every_type_round_trips_in_both_byte_orders() {
        let m = pose_stamped();
        assert_eq!(decode::<PoseStamped>(&encode(&m)).unwrap(), m);
        let mut cov = [0.0; 36];
        cov.iter_mut().enumerate().for_each(|(i, c)| *c = i as f64 * 0.5 - 3.0);
        let c = PoseWithCovarianceStamped {
            header: m.header.clone(),
            pose: PoseWithCovariance { pose: m.pose, covariance: cov },
        };
        assert_eq!(decode::<PoseWithCovarianceStamped>(&encode(&c)).unwrap(), c);
        let t = TwistStamped {
            header: Header { stamp: Time { sec: 3, nanosec: 7 }, frame_id: "q".to_owned() },
            twist: Twist { linear: Vector3 { x: 0.1, y: -0.2, z: 0.3 }, angular: Vector3::default() },
        };
        assert_eq!(decode::<TwistStamped>(&encode(&t)).unwrap(), t);
        let p = PointStamped { header: Header::default(), point: Point { x: -1.5, y: 0.25, z: 9.0 } };
        assert_eq!(decode::<PointStamped>(&encode(&p)).unwrap(), p);
        let marker = Marker {
            header: m.header.clone(),
            ns: "bodies".into(),
            id: 3,
            kind: Marker::LINE_LIST,
            points: vec![Point { x: 1.0, y: 2.0, z: 3.0 }; 3],
            colors: vec![ColorRgba { r: 0.5, g: 0.25, b: 1.0, a: 0.75 }],
            frame_locked: true,
            ..Marker::default()
        };
        let a = MarkerArray { markers: vec![marker.clone(), Marker::default(), marker] };
        assert_eq!(decode::<MarkerArray>(&encode(&a)).unwrap(), a);
        // Big-endian: the same body with the other header and byte order.
        let mut be = vec![0x00, 0x00, 0x00, 0x00];
        be.extend(cdr_encoding::to_vec::<PointStamped, BigEndian>(&p).unwrap());
        assert_eq!(decode::<PointStamped>(&be).unwrap(), p);
    }

    #[test]
    fn bad_payloads_are_errors() {
        assert_eq!(decode::<PointStamped>(&[0, 1]), Err(CdrError::Truncated(2)));
        assert_eq!(decode::<PointStamped>(&[0, 2, 0, 0, 1, 2]), Err(CdrError::Encapsulation(2)));
        let bytes = encode(&pose_stamped());
        let err = decode::<PoseWithCovarianceStamped>(&bytes[..bytes.len() - 8]).unwrap_err();
        assert!(matches!(err, CdrError::Body { ty: "geometry_msgs/msg/PoseWithCovarianceStamped", .. }), "{err}");
    }

    #[test]
    fn garbage_and_huge_lengths_are_errors() {
        // A sequence that claims 2³² − 1 markers, a string that claims 4 GB: errors, not an
        // allocation of that size.
        let mut huge = vec![0x00, 0x01, 0x00, 0x00];
        huge.extend(u32::MAX.to_le_bytes());
        assert!(decode::<MarkerArray>(&huge).is_err());
        assert!(decode::<PointStamped>(&[0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xff, 0xff, 0xff, 0x7f]).is_err());
        // Seeded random payloads of every type: each decodes or is an error.
        let mut state = 0x2545_f491_4f6c_dd1du64;
        for len in 0..400usize {
            let mut bytes = vec![0x00, 0x01, 0x00, 0x00];
            bytes.extend((0..len % 97).map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                state as u8
            }));
            let _ = decode::<MarkerArray>(&bytes);
            let _ = decode::<PoseWithCovarianceStamped>(&bytes);
            let _ = decode::<TwistStamped>(&bytes);
            let _ = decode::<PointStamped>(&bytes);
        }
    }

    #[test]
    fn nanoseconds_round_trip_through_time() {
        for ns in [0, 1, 999_999_999, 1_000_000_000, 40_100_000_000] {
            assert_eq!(Time::from_nanoseconds(ns).nanoseconds(), Some(ns));
        }
        assert_eq!(Time { sec: -1, nanosec: 0 }.nanoseconds(), None);
        assert_eq!(Time { sec: 1, nanosec: 1_000_000_000 }.nanoseconds(), None);
    }
}
