//! The ROS 2 messages and services we speak, laid out field for field as their `.msg` and
//! `.srv` definitions (CDR serialises them in declaration order), each with its ROS type name
//! and definition text (the `ros2msg` schema MCAP files carry).

use serde::ser::SerializeTuple;
use serde::{Deserialize, Serialize, Serializer};

/// A message type: its ROS name (`geometry_msgs/msg/PoseStamped`) and `.msg` definition, whose
/// field types are written fully qualified (`std_msgs/Header`) so [`crate::schema`] can follow
/// them.
pub trait RosMessage: Serialize {
    /// The ROS package (`geometry_msgs`).
    const PACKAGE: &'static str;
    /// The message's name in its package (`PoseStamped`).
    const NAME: &'static str;
    /// The `.msg` definition text, constants included.
    const DEFINITION: &'static str;
}

macro_rules! ros_message {
    ($t:ty, $pkg:literal, $name:literal, $def:expr) => {
        impl RosMessage for $t {
            const PACKAGE: &'static str = $pkg;
            const NAME: &'static str = $name;
            const DEFINITION: &'static str = $def;
        }
    };
}

/// Definitions of the types only ever nested in others.
pub const NESTED: &[(&str, &str)] = &[
    ("builtin_interfaces/Time", "int32 sec\nuint32 nanosec\n"),
    (
        "std_msgs/Header",
        "builtin_interfaces/Time stamp\nstring frame_id\n",
    ),
    ("geometry_msgs/Point", "float64 x\nfloat64 y\nfloat64 z\n"),
    ("geometry_msgs/Vector3", "float64 x\nfloat64 y\nfloat64 z\n"),
    (
        "geometry_msgs/Quaternion",
        "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    ),
    (
        "geometry_msgs/Pose",
        "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    ),
    (
        "geometry_msgs/Twist",
        "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    ),
    (
        "geometry_msgs/PoseWithCovariance",
        "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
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
        "sensor_msgs/RegionOfInterest",
        "uint32 x_offset\nuint32 y_offset\nuint32 height\nuint32 width\nbool do_rectify\n",
    ),
    ("diagnostic_msgs/KeyValue", "string key\nstring value\n"),
    (
        "diagnostic_msgs/DiagnosticStatus",
        "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\nstring hardware_id\ndiagnostic_msgs/KeyValue[] values\n",
    ),
    (
        "std_msgs/MultiArrayLayout",
        "std_msgs/MultiArrayDimension[] dim\nuint32 data_offset\n",
    ),
    (
        "std_msgs/MultiArrayDimension",
        "string label\nuint32 size\nuint32 stride\n",
    ),
];

/// builtin_interfaces/Time: a stamp in Unix time.
#[derive(Serialize, Deserialize, Debug, Clone, Copy, Default, PartialEq)]
pub struct Time {
    /// `sec`: whole seconds since the Unix epoch.
    pub sec: i32,
    /// `nanosec`: the nanoseconds past `sec` (0 to 999 999 999).
    pub nanosec: u32,
}

impl Time {
    /// The stamp of `t` Unix seconds, rounded to the nanosecond.
    pub fn from_unix_s(t: f64) -> Time {
        let sec = t.floor();
        Time {
            sec: sec as i32,
            nanosec: ((t - sec) * 1e9).round().min(999_999_999.0) as u32,
        }
    }

    /// The system clock now.
    pub fn now() -> Time {
        Time::from_unix_s(unix_now_s())
    }

    /// As Unix seconds.
    pub fn unix_s(&self) -> f64 {
        self.sec as f64 + self.nanosec as f64 * 1e-9
    }

    /// When an `Instant` of this process was, in Unix time.
    pub fn of_instant(t: std::time::Instant) -> Time {
        let now = std::time::Instant::now();
        let unix = unix_now_s();
        match now.checked_duration_since(t) {
            Some(ago) => Time::from_unix_s(unix - ago.as_secs_f64()),
            None => Time::from_unix_s(unix + t.duration_since(now).as_secs_f64()),
        }
    }

    /// The `Instant` of this process this stamp names (now, for one in the future).
    pub fn instant(&self) -> std::time::Instant {
        let ago = unix_now_s() - self.unix_s();
        let now = std::time::Instant::now();
        if ago > 0.0 {
            now.checked_sub(std::time::Duration::from_secs_f64(ago))
                .unwrap_or(now)
        } else {
            now
        }
    }

    /// As Unix nanoseconds (a stamp before 1970 counts from 0).
    pub fn unix_ns(&self) -> u64 {
        (self.sec.max(0) as u64) * 1_000_000_000 + self.nanosec as u64
    }
}

/// The system clock as Unix seconds (0 if it is set before 1970).
pub fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

/// std_msgs/Header
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct Header {
    /// `stamp`: when the data was measured (Unix time).
    pub stamp: Time,
    /// `frame_id`: the tf frame the data is expressed in (`tello1/base_link`).
    pub frame_id: String,
}

/// geometry_msgs/Point, Vector3 (same layout)
#[derive(Serialize, Deserialize, Debug, Clone, Copy, Default, PartialEq)]
pub struct Vector3 {
    /// `x`.
    pub x: f64,
    /// `y`.
    pub y: f64,
    /// `z`.
    pub z: f64,
}

impl From<geometry::Vec3> for Vector3 {
    fn from(v: geometry::Vec3) -> Vector3 {
        Vector3 {
            x: v.x,
            y: v.y,
            z: v.z,
        }
    }
}

impl From<Vector3> for geometry::Vec3 {
    fn from(v: Vector3) -> geometry::Vec3 {
        geometry::Vec3::new(v.x, v.y, v.z)
    }
}

/// geometry_msgs/Quaternion
#[derive(Serialize, Deserialize, Debug, Clone, Copy, Default, PartialEq)]
pub struct Quaternion {
    /// `x`: vector part.
    pub x: f64,
    /// `y`: vector part.
    pub y: f64,
    /// `z`: vector part.
    pub z: f64,
    /// `w`: scalar part (1 for no rotation).
    pub w: f64,
}

impl Quaternion {
    /// A rotation about z (yaw, counter-clockwise positive, radians).
    pub fn from_yaw(yaw_rad: f64) -> Quaternion {
        Quaternion {
            x: 0.0,
            y: 0.0,
            z: (yaw_rad / 2.0).sin(),
            w: (yaw_rad / 2.0).cos(),
        }
    }

    /// The heading of this rotation: the yaw of its body x axis in the world's xy plane.
    pub fn yaw_rad(&self) -> f64 {
        let Quaternion { x, y, z, w } = *self;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }
}

/// geometry_msgs/Pose
#[derive(Serialize, Deserialize, Debug, Clone, Copy, Default, PartialEq)]
pub struct Pose {
    /// `position` (geometry_msgs/Point), m.
    pub position: Vector3,
    /// `orientation`.
    pub orientation: Quaternion,
}

/// geometry_msgs/PoseStamped
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct PoseStamped {
    /// `header`: stamp and the frame `pose` is in.
    pub header: Header,
    /// `pose`.
    pub pose: Pose,
}
ros_message!(
    PoseStamped,
    "geometry_msgs",
    "PoseStamped",
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n"
);

/// geometry_msgs/Twist
#[derive(Serialize, Deserialize, Debug, Clone, Copy, Default, PartialEq)]
pub struct Twist {
    /// `linear`: velocity, m/s.
    pub linear: Vector3,
    /// `angular`: angular velocity about x, y, z, rad/s.
    pub angular: Vector3,
}
ros_message!(
    Twist,
    "geometry_msgs",
    "Twist",
    "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n"
);

/// A 6x6 row-major covariance (`float64[36]`; serde's arrays stop at 32).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Covariance(pub [f64; 36]);

impl Serialize for Covariance {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        let mut t = s.serialize_tuple(36)?;
        for v in &self.0 {
            t.serialize_element(v)?;
        }
        t.end()
    }
}

impl<'de> Deserialize<'de> for Covariance {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Doubles;
        impl<'de> serde::de::Visitor<'de> for Doubles {
            type Value = Covariance;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("36 doubles")
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut seq: A,
            ) -> Result<Covariance, A::Error> {
                let mut c = [0.0; 36];
                for (i, v) in c.iter_mut().enumerate() {
                    *v = seq
                        .next_element()?
                        .ok_or_else(|| serde::de::Error::invalid_length(i, &self))?;
                }
                Ok(Covariance(c))
            }
        }
        d.deserialize_tuple(36, Doubles)
    }
}

/// geometry_msgs/PoseWithCovariance
#[derive(Serialize, Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct PoseWithCovariance {
    /// `pose`.
    pub pose: Pose,
    /// `covariance`: over x, y, z and rotation about x, y, z.
    pub covariance: Covariance,
}

/// geometry_msgs/PoseWithCovarianceStamped
#[derive(Serialize, Deserialize, Debug, Clone, PartialEq)]
pub struct PoseWithCovarianceStamped {
    /// `header`: stamp and the frame `pose` is in.
    pub header: Header,
    /// `pose`, with its covariance.
    pub pose: PoseWithCovariance,
}
ros_message!(
    PoseWithCovarianceStamped,
    "geometry_msgs",
    "PoseWithCovarianceStamped",
    "std_msgs/Header header\ngeometry_msgs/PoseWithCovariance pose\n"
);

/// geometry_msgs/TwistWithCovariance
#[derive(Serialize, Debug, Clone, Copy, PartialEq)]
pub struct TwistWithCovariance {
    /// `twist`.
    pub twist: Twist,
    /// `covariance`: over the linear then the angular components.
    pub covariance: Covariance,
}

/// nav_msgs/Odometry
#[derive(Serialize, Debug, Clone, PartialEq)]
pub struct Odometry {
    /// `header`: stamp and the frame `pose` is in.
    pub header: Header,
    /// `child_frame_id`: the frame `twist` is in (the body's).
    pub child_frame_id: String,
    /// `pose`: the body in the header's frame.
    pub pose: PoseWithCovariance,
    /// `twist`: the body's velocity in `child_frame_id`.
    pub twist: TwistWithCovariance,
}
ros_message!(
    Odometry,
    "nav_msgs",
    "Odometry",
    "std_msgs/Header header\nstring child_frame_id\ngeometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n"
);

/// geometry_msgs/Transform
#[derive(Serialize, Deserialize, Debug, Clone, Copy, Default, PartialEq)]
pub struct Transform {
    /// `translation`, m.
    pub translation: Vector3,
    /// `rotation`.
    pub rotation: Quaternion,
}

/// geometry_msgs/TransformStamped
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct TransformStamped {
    /// `header`: stamp and the parent frame.
    pub header: Header,
    /// `child_frame_id`: the frame the transform places in the parent.
    pub child_frame_id: String,
    /// `transform`: the child frame's pose in the parent.
    pub transform: Transform,
}

/// tf2_msgs/TFMessage
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct TfMessage {
    /// `transforms`.
    pub transforms: Vec<TransformStamped>,
}
ros_message!(
    TfMessage,
    "tf2_msgs",
    "TFMessage",
    "geometry_msgs/TransformStamped[] transforms\n"
);

/// `uint8[]` written as one block (length, then the bytes) instead of byte by byte: a
/// 960x720 picture is 2 MB.
fn cdr_bytes<S: Serializer>(data: &[u8], s: S) -> Result<S::Ok, S::Error> {
    struct Raw<'a>(&'a [u8]);
    impl Serialize for Raw<'_> {
        fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
            s.serialize_bytes(self.0)
        }
    }
    let mut t = s.serialize_tuple(2)?;
    t.serialize_element(&(data.len() as u32))?;
    t.serialize_element(&Raw(data))?;
    t.end()
}

/// sensor_msgs/Image
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct Image {
    /// `header`: capture time and the camera's optical frame.
    pub header: Header,
    /// `height`: rows, pixels.
    pub height: u32,
    /// `width`: columns, pixels.
    pub width: u32,
    /// `encoding`: pixel layout (`rgb8`, `mono8`, ...).
    pub encoding: String,
    /// `is_bigendian`: byte order of multi-byte pixels (1: big-endian).
    pub is_bigendian: u8,
    /// `step`: bytes per row.
    pub step: u32,
    /// `data`: `step * height` bytes, row by row.
    #[serde(serialize_with = "cdr_bytes")]
    pub data: Vec<u8>,
}
ros_message!(
    Image,
    "sensor_msgs",
    "Image",
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring encoding\nuint8 is_bigendian\nuint32 step\nuint8[] data\n"
);

/// sensor_msgs/CompressedImage
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct CompressedImage {
    /// `header`: capture time and the camera's optical frame.
    pub header: Header,
    /// `format`: the compression (`jpeg`, `png`, ...).
    pub format: String,
    /// `data`: the compressed picture.
    #[serde(serialize_with = "cdr_bytes")]
    pub data: Vec<u8>,
}
ros_message!(
    CompressedImage,
    "sensor_msgs",
    "CompressedImage",
    "std_msgs/Header header\nstring format\nuint8[] data\n"
);

/// foxglove_msgs/CompressedVideo: one access unit of a video stream, as Foxglove's schema
/// has it (and Foxglove plays it).
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct CompressedVideo {
    /// `timestamp`: when the picture was taken.
    pub timestamp: Time,
    /// `frame_id`: the camera's frame.
    pub frame_id: String,
    /// `data`: the access unit (for `h264`, Annex-B NAL units behind start codes).
    #[serde(serialize_with = "cdr_bytes")]
    pub data: Vec<u8>,
    /// `format`: the codec (`h264`, `h265`, `vp9`, `av1`).
    pub format: String,
}
ros_message!(
    CompressedVideo,
    "foxglove_msgs",
    "CompressedVideo",
    "builtin_interfaces/Time timestamp\nstring frame_id\nuint8[] data\nstring format\n"
);

/// std_msgs/UInt8MultiArray: bytes with a layout.
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct UInt8MultiArray {
    /// `layout`: the array's dimensions.
    pub layout: MultiArrayLayout,
    /// `data`: the bytes.
    #[serde(serialize_with = "cdr_bytes")]
    pub data: Vec<u8>,
}
ros_message!(
    UInt8MultiArray,
    "std_msgs",
    "UInt8MultiArray",
    "std_msgs/MultiArrayLayout layout\nuint8[] data\n"
);

/// std_msgs/MultiArrayLayout
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct MultiArrayLayout {
    /// `dim`: each dimension's label, size and stride.
    pub dim: Vec<MultiArrayDimension>,
    /// `data_offset`: padding elements at the front of `data`.
    pub data_offset: u32,
}

/// std_msgs/MultiArrayDimension
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct MultiArrayDimension {
    /// `label`: the dimension's name.
    pub label: String,
    /// `size`: elements along it.
    pub size: u32,
    /// `stride`: elements from one step of it to the next, the inner ones included.
    pub stride: u32,
}

/// sensor_msgs/Imu
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct Imu {
    /// `header`: measurement time and the IMU's frame.
    pub header: Header,
    /// `orientation`.
    pub orientation: Quaternion,
    /// `orientation_covariance`: row-major 3x3 about x, y, z (element 0 = -1: no orientation).
    pub orientation_covariance: [f64; 9],
    /// `angular_velocity`, rad/s.
    pub angular_velocity: Vector3,
    /// `angular_velocity_covariance`: row-major 3x3.
    pub angular_velocity_covariance: [f64; 9],
    /// `linear_acceleration`, m/s^2.
    pub linear_acceleration: Vector3,
    /// `linear_acceleration_covariance`: row-major 3x3.
    pub linear_acceleration_covariance: [f64; 9],
}
ros_message!(
    Imu,
    "sensor_msgs",
    "Imu",
    "std_msgs/Header header\ngeometry_msgs/Quaternion orientation\nfloat64[9] orientation_covariance\ngeometry_msgs/Vector3 angular_velocity\nfloat64[9] angular_velocity_covariance\ngeometry_msgs/Vector3 linear_acceleration\nfloat64[9] linear_acceleration_covariance\n"
);

/// sensor_msgs/RegionOfInterest
#[derive(Serialize, Deserialize, Debug, Clone, Copy, Default, PartialEq)]
pub struct RegionOfInterest {
    /// `x_offset`: leftmost pixel of the region.
    pub x_offset: u32,
    /// `y_offset`: topmost pixel of the region.
    pub y_offset: u32,
    /// `height`, pixels (0: the full image).
    pub height: u32,
    /// `width`, pixels (0: the full image).
    pub width: u32,
    /// `do_rectify`: whether the region is to be rectified.
    pub do_rectify: bool,
}

/// sensor_msgs/CameraInfo
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct CameraInfo {
    /// `header`: the image's stamp and the camera's optical frame.
    pub header: Header,
    /// `height`: rows of the calibrated image, pixels.
    pub height: u32,
    /// `width`: columns of the calibrated image, pixels.
    pub width: u32,
    /// `distortion_model` (`plumb_bob`: k1, k2, t1, t2, k3).
    pub distortion_model: String,
    /// `d`: the distortion coefficients.
    pub d: Vec<f64>,
    /// `k`: the intrinsic matrix, row-major 3x3 (fx, 0, cx; 0, fy, cy; 0, 0, 1).
    pub k: [f64; 9],
    /// `r`: the rectification rotation, row-major 3x3 (identity for a monocular camera).
    pub r: [f64; 9],
    /// `p`: the projection matrix, row-major 3x4.
    pub p: [f64; 12],
    /// `binning_x`: horizontal binning (0 or 1: none).
    pub binning_x: u32,
    /// `binning_y`: vertical binning (0 or 1: none).
    pub binning_y: u32,
    /// `roi`: the region of the full image that was captured.
    pub roi: RegionOfInterest,
}
ros_message!(
    CameraInfo,
    "sensor_msgs",
    "CameraInfo",
    "std_msgs/Header header\nuint32 height\nuint32 width\nstring distortion_model\nfloat64[] d\nfloat64[9] k\nfloat64[9] r\nfloat64[12] p\nuint32 binning_x\nuint32 binning_y\nsensor_msgs/RegionOfInterest roi\n"
);

/// sensor_msgs/BatteryState
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct BatteryState {
    /// `header`: measurement time and the drone's frame.
    pub header: Header,
    /// `voltage`, V (NaN: not measured).
    pub voltage: f32,
    /// `temperature`, degrees Celsius (NaN: not measured).
    pub temperature: f32,
    /// `current`, A, negative while discharging (NaN: not measured).
    pub current: f32,
    /// `charge`, Ah (NaN: not measured).
    pub charge: f32,
    /// `capacity`: the charge when full, Ah (NaN: not measured).
    pub capacity: f32,
    /// `design_capacity`: the capacity when new, Ah.
    pub design_capacity: f32,
    /// `percentage`: charge, 0..1
    pub percentage: f32,
    /// `power_supply_status` (`POWER_SUPPLY_STATUS_*`).
    pub power_supply_status: u8,
    /// `power_supply_health` (`POWER_SUPPLY_HEALTH_*`).
    pub power_supply_health: u8,
    /// `power_supply_technology` (`POWER_SUPPLY_TECHNOLOGY_*`).
    pub power_supply_technology: u8,
    /// `present`: a battery is fitted.
    pub present: bool,
    /// `cell_voltage`: per cell, V (empty: unknown).
    pub cell_voltage: Vec<f32>,
    /// `cell_temperature`: per cell, degrees Celsius (empty: unknown).
    pub cell_temperature: Vec<f32>,
    /// `location`: where the battery sits.
    pub location: String,
    /// `serial_number`.
    pub serial_number: String,
}
ros_message!(
    BatteryState,
    "sensor_msgs",
    "BatteryState",
    "uint8 POWER_SUPPLY_STATUS_UNKNOWN=0\nuint8 POWER_SUPPLY_STATUS_CHARGING=1\nuint8 POWER_SUPPLY_STATUS_DISCHARGING=2\nuint8 POWER_SUPPLY_STATUS_NOT_CHARGING=3\nuint8 POWER_SUPPLY_STATUS_FULL=4\nuint8 POWER_SUPPLY_HEALTH_UNKNOWN=0\nuint8 POWER_SUPPLY_TECHNOLOGY_LIPO=3\nstd_msgs/Header header\nfloat32 voltage\nfloat32 temperature\nfloat32 current\nfloat32 charge\nfloat32 capacity\nfloat32 design_capacity\nfloat32 percentage\nuint8 power_supply_status\nuint8 power_supply_health\nuint8 power_supply_technology\nbool present\nfloat32[] cell_voltage\nfloat32[] cell_temperature\nstring location\nstring serial_number\n"
);

/// sensor_msgs/BatteryState `POWER_SUPPLY_STATUS_DISCHARGING`.
pub const POWER_SUPPLY_STATUS_DISCHARGING: u8 = 2;
/// sensor_msgs/BatteryState `POWER_SUPPLY_HEALTH_UNKNOWN`.
pub const POWER_SUPPLY_HEALTH_UNKNOWN: u8 = 0;
/// sensor_msgs/BatteryState `POWER_SUPPLY_TECHNOLOGY_LIPO`.
pub const POWER_SUPPLY_TECHNOLOGY_LIPO: u8 = 3;

/// tello_msgs/FlightData (clydemcqueen/tello_ros), so tello_ros tools read it unchanged. The
/// SDK's raw values: velocities in dm/s, accelerations in 0.001 g, as tello_ros passes them;
/// `raw` is the whole state string, fields this layout lacks included.
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct FlightData {
    /// `header`: receive time and the drone's frame.
    pub header: Header,
    /// `raw`: the state string as received.
    pub raw: String,
    /// `sdk`: `SDK_UNKNOWN` 0, `SDK_1_3` 1, `SDK_2_0` 2 (2.0 and later).
    pub sdk: u8,
    /// `pitch`, degrees.
    pub pitch: i32,
    /// `roll`, degrees.
    pub roll: i32,
    /// `yaw`, degrees, clockwise positive from the drone's own zero.
    pub yaw: i32,
    /// `vgx`, dm/s.
    pub vgx: i32,
    /// `vgy`, dm/s.
    pub vgy: i32,
    /// `vgz`, dm/s.
    pub vgz: i32,
    /// `templ`: lowest temperature, degrees Celsius.
    pub templ: i32,
    /// `temph`: highest temperature, degrees Celsius.
    pub temph: i32,
    /// `tof`: downward time-of-flight range, cm.
    pub tof: i32,
    /// `h`: height above the take-off point, cm.
    pub h: i32,
    /// `bat`: battery, percent.
    pub bat: i32,
    /// `baro`: barometric altitude, m.
    pub baro: f32,
    /// `time`: motor-on time, s.
    pub time: i32,
    /// `agx`: acceleration, 0.001 g.
    pub agx: f32,
    /// `agy`: acceleration, 0.001 g.
    pub agy: f32,
    /// `agz`: acceleration, 0.001 g.
    pub agz: f32,
    /// `mid`: the mission pad seen (-1: none).
    pub mid: i32,
    /// `x`: position relative to the pad, cm (0 without one).
    pub x: i32,
    /// `y`: position relative to the pad, cm (0 without one).
    pub y: i32,
    /// `z`: position relative to the pad, cm (0 without one).
    pub z: i32,
}
ros_message!(
    FlightData,
    "tello_msgs",
    "FlightData",
    "std_msgs/Header header\nstring raw\nuint8 SDK_UNKNOWN=0\nuint8 SDK_1_3=1\nuint8 SDK_2_0=2\nuint8 sdk\nint32 pitch\nint32 roll\nint32 yaw\nint32 vgx\nint32 vgy\nint32 vgz\nint32 templ\nint32 temph\nint32 tof\nint32 h\nint32 bat\nfloat32 baro\nint32 time\nfloat32 agx\nfloat32 agy\nfloat32 agz\nint32 mid\nint32 x\nint32 y\nint32 z\n"
);

/// tello_msgs/TelloResponse: the drone's answer to a `tello_action`.
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct TelloResponse {
    /// `rc`: [`RESPONSE_OK`], [`RESPONSE_ERROR`] or [`RESPONSE_TIMEOUT`].
    pub rc: u8,
    /// `str`: the drone's reply text.
    pub str: String,
}
ros_message!(
    TelloResponse,
    "tello_msgs",
    "TelloResponse",
    "uint8 OK=1\nuint8 ERROR=2\nuint8 TIMEOUT=3\nuint8 rc\nstring str\n"
);
/// tello_msgs/TelloResponse `OK`: the drone answered, not with an error (or the command
/// gets no answer).
pub const RESPONSE_OK: u8 = 1;
/// tello_msgs/TelloResponse `ERROR`: the drone answered with an error, or the command was
/// not sent.
pub const RESPONSE_ERROR: u8 = 2;
/// tello_msgs/TelloResponse `TIMEOUT`: the drone did not answer.
pub const RESPONSE_TIMEOUT: u8 = 3;

/// diagnostic_msgs/KeyValue
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct KeyValue {
    /// `key`: what the value is.
    pub key: String,
    /// `value`, as text.
    pub value: String,
}

/// diagnostic_msgs/DiagnosticStatus: the link's health, as rqt_robot_monitor shows it.
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct DiagnosticStatus {
    /// `level`: one of the `DIAGNOSTIC_*` constants.
    pub level: u8,
    /// `name`: what is being reported on.
    pub name: String,
    /// `message`: the status in words.
    pub message: String,
    /// `hardware_id`: which device.
    pub hardware_id: String,
    /// `values`: the figures behind the status.
    pub values: Vec<KeyValue>,
}
ros_message!(
    DiagnosticStatus,
    "diagnostic_msgs",
    "DiagnosticStatus",
    "byte OK=0\nbyte WARN=1\nbyte ERROR=2\nbyte STALE=3\nbyte level\nstring name\nstring message\nstring hardware_id\ndiagnostic_msgs/KeyValue[] values\n"
);
/// diagnostic_msgs/DiagnosticStatus `OK`.
pub const DIAGNOSTIC_OK: u8 = 0;
/// diagnostic_msgs/DiagnosticStatus `WARN`.
pub const DIAGNOSTIC_WARN: u8 = 1;
/// diagnostic_msgs/DiagnosticStatus `ERROR`.
pub const DIAGNOSTIC_ERROR: u8 = 2;
/// diagnostic_msgs/DiagnosticStatus `STALE`: no recent update.
pub const DIAGNOSTIC_STALE: u8 = 3;

/// diagnostic_msgs/DiagnosticArray: the statuses of one node, as `/diagnostics` carries them.
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct DiagnosticArray {
    /// `header`: when they were reported.
    pub header: Header,
    /// `status`: one per thing reported on.
    pub status: Vec<DiagnosticStatus>,
}
ros_message!(
    DiagnosticArray,
    "diagnostic_msgs",
    "DiagnosticArray",
    "std_msgs/Header header\ndiagnostic_msgs/DiagnosticStatus[] status\n"
);

/// std_srvs/Trigger request (ROS 2 gives an empty request one placeholder byte).
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct TriggerRequest {
    /// The placeholder byte (always 0).
    pub structure_needs_at_least_one_member: u8,
}

/// std_srvs/Trigger response
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct TriggerResponse {
    /// `success`: whether the service did what was asked.
    pub success: bool,
    /// `message`: what happened, in words.
    pub message: String,
}

/// tello_msgs/TelloAction request: any SDK command string.
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct TelloActionRequest {
    /// `cmd`: the SDK command text (`takeoff`, `rc 0 0 0 0`, ...).
    pub cmd: String,
}

/// tello_msgs/TelloAction response (tello_ros's codes); the answer's text goes out on
/// `tello_response`.
#[derive(Serialize, Deserialize, Debug, Clone, Default, PartialEq)]
pub struct TelloActionResponse {
    /// `rc`: [`ACTION_OK`], [`ACTION_ERROR_NOT_CONNECTED`] or [`ACTION_ERROR_BUSY`].
    pub rc: u8,
}
/// tello_msgs/TelloAction `OK`: the command was taken; its outcome follows on
/// `tello_response`.
pub const ACTION_OK: u8 = 1;
/// tello_msgs/TelloAction `ERROR_NOT_CONNECTED`: no link to the drone.
pub const ACTION_ERROR_NOT_CONNECTED: u8 = 2;
/// tello_msgs/TelloAction `ERROR_BUSY`: another command is still running.
pub const ACTION_ERROR_BUSY: u8 = 3;

#[cfg(test)]
mod tests {
    use super::*;

    fn cdr<T: Serialize>(v: &T) -> Vec<u8> {
        cdr_encoding::to_vec::<T, byteorder::LittleEndian>(v).expect("serialises")
    }

    #[test]
    fn image_data_is_a_length_then_the_bytes() {
        let img = Image {
            height: 1,
            width: 2,
            encoding: "rgb8".into(),
            step: 6,
            data: vec![1, 2, 3, 4, 5, 6],
            ..Default::default()
        };
        let b = cdr(&img);
        // The same bytes as serde's element-by-element sequence, which is what peers expect.
        #[derive(Serialize)]
        struct Plain<'a> {
            header: &'a Header,
            height: u32,
            width: u32,
            encoding: &'a str,
            is_bigendian: u8,
            step: u32,
            data: &'a Vec<u8>,
        }
        let p = Plain {
            header: &img.header,
            height: 1,
            width: 2,
            encoding: "rgb8",
            is_bigendian: 0,
            step: 6,
            data: &img.data,
        };
        assert_eq!(b, cdr(&p));
        let (back, _) =
            cdr_encoding::from_bytes::<Image, byteorder::LittleEndian>(&b).expect("reads back");
        assert_eq!(back, img);
    }

    #[test]
    fn covariance_is_36_doubles_without_a_length() {
        let mut c = [0.0; 36];
        c[35] = 2.0;
        let b = cdr(&Covariance(c));
        assert_eq!(b.len(), 36 * 8);
        assert_eq!(&b[35 * 8..], &2.0f64.to_le_bytes());
    }

    #[test]
    fn instants_survive_unix_time() {
        use std::time::Instant;
        let t = Instant::now() - std::time::Duration::from_millis(250);
        let back = Time::of_instant(t).instant();
        let d = if back > t { back - t } else { t - back };
        assert!(d < std::time::Duration::from_millis(5), "{d:?}");
    }

    #[test]
    fn yaw_round_trips_through_a_quaternion() {
        for yaw in [-3.0, -1.0, 0.0, 0.5, 3.1] {
            assert!((Quaternion::from_yaw(yaw).yaw_rad() - yaw).abs() < 1e-12);
        }
    }
}
