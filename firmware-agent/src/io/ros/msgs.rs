//! The ROS 2 messages the agent reads and writes, as serde structs laid out field for field like
//! their `.msg` definitions, so the same value serialises to CDR for DDS (ros2-client) and for MCAP.
//!
//! Each type carries its ROS 2 name (`pkg/msg/Type`) and its `.msg` text; [`schema`] joins a type's
//! text with the texts of every type it names, separated the way `ros2 bag` writes `ros2msg` schemas
//! (a line of 80 `=` then `MSG: pkg/Type`), which Foxglove and the `mcap` CLI parse.
//!
//! `uint8[]` / `int8[]` fields are `Vec<u8>` with `serde_bytes` (same CDR bytes, one copy instead
//! of a per-element loop); fixed arrays longer than 32 use [`Fixed`].

use serde::de::{DeserializeOwned, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer, Serialize, Serializer};

/// A ROS 2 message type.
pub trait RosMessage: Serialize + DeserializeOwned {
    /// `pkg/msg/Type`, as `ros2 bag` and DDS (with `::msg::dds_::`) name it.
    const TYPE: &'static str;
}

/// `T[N]` for any `N` (serde derives arrays only up to 32): CDR writes fixed arrays without a length.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Fixed<const N: usize>(pub [f64; N]);

impl<const N: usize> Default for Fixed<N> {
    fn default() -> Self {
        Fixed([0.0; N])
    }
}

impl<const N: usize> Serialize for Fixed<N> {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        use serde::ser::SerializeTuple;
        let mut t = s.serialize_tuple(N)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de, const N: usize> Deserialize<'de> for Fixed<N> {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct V<const N: usize>;
        impl<'de, const N: usize> Visitor<'de> for V<N> {
            type Value = Fixed<N>;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                write!(f, "float64[{N}]")
            }
            fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Fixed<N>, A::Error> {
                let mut out = [0.0; N];
                for (i, o) in out.iter_mut().enumerate() {
                    *o = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Fixed(out))
            }
        }
        d.deserialize_tuple(N, V::<N>)
    }
}

macro_rules! ros_type {
    ($t:ty, $name:literal) => {
        impl RosMessage for $t {
            const TYPE: &'static str = $name;
        }
    };
}

// --- builtin_interfaces, std_msgs -------------------------------------------------------------

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Time {
    pub sec: i32,
    pub nanosec: u32,
}

impl Time {
    /// From seconds (negative times clamp to 0, as ROS time cannot be negative).
    pub fn from_secs(t: f64) -> Self {
        let ns = (t.max(0.0) * 1e9).round() as u64;
        Self::from_nanos(ns)
    }
    pub fn from_nanos(ns: u64) -> Self {
        Time {
            sec: (ns / 1_000_000_000).min(i32::MAX as u64) as i32,
            nanosec: (ns % 1_000_000_000) as u32,
        }
    }
    pub fn secs(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }
    pub fn nanos(&self) -> u64 {
        self.sec.max(0) as u64 * 1_000_000_000 + self.nanosec as u64
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

impl Header {
    pub fn new(t: f64, frame_id: &str) -> Self {
        Header {
            stamp: Time::from_secs(t),
            frame_id: frame_id.to_string(),
        }
    }

    /// Moves the stamp by `dt` seconds (a recording replayed later, or looped).
    pub fn shift(&mut self, dt: f64) {
        self.stamp = Time::from_secs(self.stamp.secs() + dt);
    }
}

/// `std_msgs/String`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct StringMsg {
    pub data: String,
}
ros_type!(StringMsg, "std_msgs/msg/String");

// --- geometry_msgs ----------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

impl Default for Quaternion {
    fn default() -> Self {
        Quaternion::from_yaw(0.0)
    }
}

impl Quaternion {
    pub fn from_yaw(yaw: f64) -> Self {
        let h = yaw * 0.5;
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: h.sin(),
            w: h.cos(),
        }
    }
    pub fn from_rpy(roll: f64, pitch: f64, yaw: f64) -> Self {
        let (sr, cr) = (roll * 0.5).sin_cos();
        let (sp, cp) = (pitch * 0.5).sin_cos();
        let (sy, cy) = (yaw * 0.5).sin_cos();
        Quaternion {
            x: sr * cp * cy - cr * sp * sy,
            y: cr * sp * cy + sr * cp * sy,
            z: cr * cp * sy - sr * sp * cy,
            w: cr * cp * cy + sr * sp * sy,
        }
    }
    /// Rotation about z (REP-103 yaw), for any unit quaternion.
    pub fn yaw(&self) -> f64 {
        (2.0 * (self.w * self.z + self.x * self.y))
            .atan2(1.0 - 2.0 * (self.y * self.y + self.z * self.z))
    }
    pub fn is_finite(&self) -> bool {
        [self.x, self.y, self.z, self.w]
            .iter()
            .all(|v| v.is_finite())
    }
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    pub position: Point,
    pub orientation: Quaternion,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub pose: Pose,
    pub covariance: Fixed<36>,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PoseStamped {
    pub header: Header,
    pub pose: Pose,
}
ros_type!(PoseStamped, "geometry_msgs/msg/PoseStamped");

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Twist {
    pub linear: Vector3,
    pub angular: Vector3,
}
ros_type!(Twist, "geometry_msgs/msg/Twist");

impl Twist {
    /// A ground robot's twist: `v` forward (m/s), `w` about z (rad/s).
    pub fn planar(v: f64, w: f64) -> Self {
        Twist {
            linear: Vector3 {
                x: v,
                y: 0.0,
                z: 0.0,
            },
            angular: Vector3 {
                x: 0.0,
                y: 0.0,
                z: w,
            },
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistStamped {
    pub header: Header,
    pub twist: Twist,
}
ros_type!(TwistStamped, "geometry_msgs/msg/TwistStamped");

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct TwistWithCovariance {
    pub twist: Twist,
    pub covariance: Fixed<36>,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Transform {
    pub translation: Vector3,
    pub rotation: Quaternion,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TransformStamped {
    pub header: Header,
    pub child_frame_id: String,
    pub transform: Transform,
}

// --- sensor_msgs ------------------------------------------------------------------------------

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Image {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub is_bigendian: u8,
    pub step: u32,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}
ros_type!(Image, "sensor_msgs/msg/Image");

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RegionOfInterest {
    pub x_offset: u32,
    pub y_offset: u32,
    pub height: u32,
    pub width: u32,
    pub do_rectify: bool,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
    pub r: [f64; 9],
    pub p: [f64; 12],
    pub binning_x: u32,
    pub binning_y: u32,
    pub roi: RegionOfInterest,
}
ros_type!(CameraInfo, "sensor_msgs/msg/CameraInfo");

// --- nav_msgs, tf2_msgs -----------------------------------------------------------------------

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Odometry {
    pub header: Header,
    pub child_frame_id: String,
    pub pose: PoseWithCovariance,
    pub twist: TwistWithCovariance,
}
ros_type!(Odometry, "nav_msgs/msg/Odometry");

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MapMetaData {
    pub map_load_time: Time,
    pub resolution: f32,
    pub width: u32,
    pub height: u32,
    pub origin: Pose,
}

/// `nav_msgs/OccupancyGrid`; `data` holds `int8` cells (-1 unknown, 0..=100), row 0 at `origin`.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct OccupancyGrid {
    pub header: Header,
    pub info: MapMetaData,
    #[serde(with = "serde_bytes")]
    pub data: Vec<u8>,
}
ros_type!(OccupancyGrid, "nav_msgs/msg/OccupancyGrid");

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Path {
    pub header: Header,
    pub poses: Vec<PoseStamped>,
}
ros_type!(Path, "nav_msgs/msg/Path");

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct TfMessage {
    pub transforms: Vec<TransformStamped>,
}
ros_type!(TfMessage, "tf2_msgs/msg/TFMessage");

// --- vision_msgs (4.x, Humble and later) ------------------------------------------------------

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Point2D {
    pub x: f64,
    pub y: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct Pose2D {
    pub position: Point2D,
    pub theta: f64,
}

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BoundingBox2D {
    pub center: Pose2D,
    pub size_x: f64,
    pub size_y: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesis {
    pub class_id: String,
    pub score: f64,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct ObjectHypothesisWithPose {
    pub hypothesis: ObjectHypothesis,
    pub pose: PoseWithCovariance,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection2D {
    pub header: Header,
    pub results: Vec<ObjectHypothesisWithPose>,
    pub bbox: BoundingBox2D,
    pub id: String,
}

impl ObjectHypothesisWithPose {
    /// One class hypothesis at `position` (metres in the header's frame; zero when unmeasured).
    pub fn new(class_id: String, score: f64, position: Point) -> Self {
        Self {
            hypothesis: ObjectHypothesis { class_id, score },
            pose: PoseWithCovariance {
                pose: Pose {
                    position,
                    orientation: Quaternion::default(),
                },
                covariance: Fixed::default(),
            },
        }
    }
}

impl Detection2D {
    /// One hypothesis on the pixel box `[x0, y0, x1, y1]`, as detector nodes publish it.
    pub fn from_box(header: Header, class_id: String, score: f64, b: [f64; 4]) -> Self {
        Self {
            header,
            results: vec![ObjectHypothesisWithPose::new(
                class_id,
                score,
                Point::default(),
            )],
            bbox: BoundingBox2D {
                center: Pose2D {
                    position: Point2D {
                        x: (b[0] + b[2]) / 2.0,
                        y: (b[1] + b[3]) / 2.0,
                    },
                    theta: 0.0,
                },
                size_x: b[2] - b[0],
                size_y: b[3] - b[1],
            },
            id: String::new(),
        }
    }
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection2DArray {
    pub header: Header,
    pub detections: Vec<Detection2D>,
}
ros_type!(Detection2DArray, "vision_msgs/msg/Detection2DArray");

#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct BoundingBox3D {
    pub center: Pose,
    pub size: Vector3,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection3D {
    pub header: Header,
    pub results: Vec<ObjectHypothesisWithPose>,
    pub bbox: BoundingBox3D,
    pub id: String,
}

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Detection3DArray {
    pub header: Header,
    pub detections: Vec<Detection3D>,
}
ros_type!(Detection3DArray, "vision_msgs/msg/Detection3DArray");

#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct VisionClass {
    pub class_id: u16,
    pub class_name: String,
}

/// A detector's class table (latched by its publisher): `class_id` strings of its detections are
/// these ids; `threshold` is the score below which it considers a detection not made.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LabelInfo {
    pub header: Header,
    pub class_map: Vec<VisionClass>,
    pub threshold: f32,
}
ros_type!(LabelInfo, "vision_msgs/msg/LabelInfo");

// --- definitions ------------------------------------------------------------------------------

/// `.msg` texts, fully qualified field types, in the order of the structs above.
const DEFINITIONS: &[(&str, &str)] = &[
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
    (
        "std_msgs/Header",
        "builtin_interfaces/Time stamp\nstring frame_id\n",
    ),
    ("std_msgs/String", "string data\n"),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
    (
        "geometry_msgs/Quaternion",
        "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    ),
    (
        "geometry_msgs/Pose",
        "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    ),
    (
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
    ),
    (
        "geometry_msgs/PoseStamped",
        "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    ),
    (
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    ),
    (
        "geometry_msgs/TwistStamped",
        "std_msgs/Header header\ngeometry_msgs/Twist twist\n",
    ),
    (
        "geometry_msgs/TwistWithCovariance",
        "geometry_msgs/Twist twist\nfloat64[36] covariance\n",
    ),
    (
        "geometry_msgs/Transform",
        "geometry_msgs/Vector3 translation\ngeometry_msgs/Quaternion rotation\n",
    ),
    (
        "geometry_msgs/TransformStamped",
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/Transform transform\n",
    ),
    (
        "sensor_msgs/Image",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n",
    ),
    (
        "sensor_msgs/RegionOfInterest",
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
    ),
    (
        "sensor_msgs/CameraInfo",
        "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n",
    ),
    (
        "nav_msgs/Odometry",
        "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
    ),
    (
        "nav_msgs/MapMetaData",
        "builtin_interfaces/Time map_load_time\nfloat32 resolution\nuint32 width\nuint32 height\ngeometry_msgs/Pose origin\n",
    ),
    (
        "nav_msgs/OccupancyGrid",
        "std_msgs/Header header\nnav_msgs/MapMetaData info\nint8[] data\n",
    ),
    (
        "nav_msgs/Path",
        "std_msgs/Header header\ngeometry_msgs/PoseStamped[] poses\n",
    ),
    (
        "tf2_msgs/TFMessage",
        "geometry_msgs/TransformStamped[] transforms\n",
    ),
    ("vision_msgs/Point2D", "float64 x\nfloat64 y\n"),
    (
        "vision_msgs/Pose2D",
        "vision_msgs/Point2D position\nfloat64 theta\n",
    ),
    (
        "vision_msgs/BoundingBox2D",
        "vision_msgs/Pose2D center\nfloat64 size_x\nfloat64 size_y\n",
    ),
    (
        "vision_msgs/ObjectHypothesis",
        "string class_id\nfloat64 score\n",
    ),
    (
        "vision_msgs/ObjectHypothesisWithPose",
        "vision_msgs/ObjectHypothesis hypothesis\ngeometry_msgs/PoseWithCovariance pose\n",
    ),
    (
        "vision_msgs/Detection2D",
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\nvision_msgs/BoundingBox2D bbox\nstring id\n",
    ),
    (
        "vision_msgs/Detection2DArray",
        "std_msgs/Header header\nvision_msgs/Detection2D[] detections\n",
    ),
    (
        "vision_msgs/BoundingBox3D",
        "geometry_msgs/Pose center\ngeometry_msgs/Vector3 size\n",
    ),
    (
        "vision_msgs/Detection3D",
        "std_msgs/Header header\nvision_msgs/ObjectHypothesisWithPose[] results\nvision_msgs/BoundingBox3D bbox\nstring id\n",
    ),
    (
        "vision_msgs/Detection3DArray",
        "std_msgs/Header header\nvision_msgs/Detection3D[] detections\n",
    ),
    (
        "vision_msgs/VisionClass",
        "uint16 class_id\nstring class_name\n",
    ),
    (
        "vision_msgs/LabelInfo",
        "std_msgs/Header header\nvision_msgs/VisionClass[] class_map\nfloat32 threshold\n",
    ),
];

/// `pkg/msg/Type` → `pkg/Type`.
fn short(type_name: &str) -> String {
    type_name.replacen("/msg/", "/", 1)
}

fn definition(short_name: &str) -> Option<&'static str> {
    DEFINITIONS
        .iter()
        .find(|(n, _)| *n == short_name)
        .map(|(_, d)| *d)
}

/// Field types a definition names (`pkg/Type`, array suffixes removed).
fn field_types(def: &str) -> impl Iterator<Item = &str> {
    def.lines()
        .filter_map(|l| l.split_whitespace().next())
        .map(|t| t.split('[').next().unwrap_or(t))
        .filter(|t| t.contains('/'))
}

/// The `ros2msg` schema of `type_name` (`pkg/msg/Type`): its definition, then every type it
/// depends on (depth first, each once) after a separator line, as `ros2 bag` writes them.
/// `None` for a type this module does not define.
pub fn schema(type_name: &str) -> Option<String> {
    let root = short(type_name);
    let mut out = definition(&root)?.to_string();
    let mut seen = vec![root.clone()];
    let mut stack: Vec<&str> = field_types(definition(&root)?).collect();
    stack.reverse();
    while let Some(t) = stack.pop() {
        if seen.iter().any(|s| s == t) {
            continue;
        }
        let def = definition(t)?;
        seen.push(t.to_string());
        out.push_str(&"=".repeat(80));
        out.push_str("\nMSG: ");
        out.push_str(t);
        out.push('\n');
        out.push_str(def);
        let mut deps: Vec<&str> = field_types(def).collect();
        deps.reverse();
        stack.extend(deps);
    }
    Some(out)
}

/// The ROS 2 types the agent reads or writes.
pub const KNOWN_TYPES: &[&str] = &[
    StringMsg::TYPE,
    PoseStamped::TYPE,
    Twist::TYPE,
    TwistStamped::TYPE,
    Image::TYPE,
    CameraInfo::TYPE,
    Odometry::TYPE,
    OccupancyGrid::TYPE,
    Path::TYPE,
    TfMessage::TYPE,
    Detection2DArray::TYPE,
    Detection3DArray::TYPE,
    LabelInfo::TYPE,
];

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_known_type_has_a_complete_schema() {
        for t in KNOWN_TYPES {
            let s = schema(t).unwrap_or_else(|| panic!("no schema for {t}"));
            // Every named type is defined inside the schema text.
            for line in s.lines() {
                if let Some(dep) = line.split_whitespace().next().filter(|t| t.contains('/')) {
                    let dep = dep.split('[').next().unwrap();
                    assert!(
                        s.contains(&format!("MSG: {dep}\n")),
                        "{t}: schema names {dep} but does not define it"
                    );
                }
            }
        }
    }

    #[test]
    fn image_schema_matches_ros2_bag_layout() {
        let s = schema(Image::TYPE).unwrap();
        let sep = "=".repeat(80);
        assert!(s.starts_with("std_msgs/Header header\nuint32 height\n"));
        assert!(s.contains(&format!("{sep}\nMSG: std_msgs/Header\n")));
        assert!(s.contains(&format!("{sep}\nMSG: builtin_interfaces/Time\nint32 sec\n")));
        assert_eq!(s.matches("MSG: ").count(), 2);
    }

    #[test]
    fn quaternion_yaw_round_trips() {
        for yaw in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            assert!((Quaternion::from_yaw(yaw).yaw() - yaw).abs() < 1e-12);
            assert!((Quaternion::from_rpy(0.0, 0.0, yaw).yaw() - yaw).abs() < 1e-12);
        }
    }

    #[test]
    fn time_conversions() {
        let t = Time::from_secs(12.345_678_9);
        assert_eq!(t.sec, 12);
        assert_eq!(t.nanosec, 345_678_900);
        assert_eq!(Time::from_nanos(t.nanos()), t);
        assert_eq!(Time::from_secs(-1.0), Time::default());
    }
}
