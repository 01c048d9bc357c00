//! The ROS 2 messages this node writes (`ros::msg`, serialized by `cdr-encoding`) read back by
//! the checked reader the bag and live inputs use (`bag::cdr`): the two definitions of each
//! layout, one for writing and one for reading, must agree field for field.

use airswarm_ros::msg::{
    CameraInfo, CompressedImage, Header, Image, Imu, Quaternion, RegionOfInterest, TfMessage, Time,
    Transform, TransformStamped, Vector3,
};
use airswarm_ros::record::cdr_payload;
use bag::cdr;

fn header(frame: &str) -> Header {
    Header {
        stamp: Time {
            sec: 1_766_400_000,
            nanosec: 123_456_789,
        },
        frame_id: frame.into(),
    }
}

const STAMP_NS: i64 = 1_766_400_000_123_456_789;

#[test]
fn images_read_back_as_written() {
    let m = Image {
        header: header("cam"),
        height: 2,
        width: 3,
        encoding: "mono8".into(),
        is_bigendian: 0,
        step: 3,
        data: vec![1, 2, 3, 4, 5, 6],
    };
    let bytes = cdr_payload(&m).unwrap();
    let r = cdr::image(&bytes).unwrap();
    assert_eq!(r.header.stamp_ns, STAMP_NS);
    assert_eq!(r.header.frame_id, "cam");
    assert_eq!((r.height, r.width, r.step), (2, 3, 3));
    assert_eq!(r.encoding, "mono8");
    assert!(!r.is_bigendian);
    assert_eq!(r.data, &m.data[..]);

    let c = CompressedImage {
        header: header("cam"),
        format: "jpeg".into(),
        data: vec![0xff, 0xd8, 0xff],
    };
    let bytes = cdr_payload(&c).unwrap();
    let r = cdr::compressed_image(&bytes).unwrap();
    assert_eq!((r.format.as_str(), r.data), ("jpeg", &c.data[..]));
}

#[test]
fn camera_info_reads_back_as_written() {
    let m = CameraInfo {
        header: header("cam_optical"),
        height: 720,
        width: 960,
        distortion_model: "plumb_bob".into(),
        d: vec![0.1, -0.2, 0.001, 0.002, 0.0],
        k: [900.0, 0.0, 480.0, 0.0, 900.0, 360.0, 0.0, 0.0, 1.0],
        r: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
        p: [
            900.0, 0.0, 480.0, -85.5, 0.0, 900.0, 360.0, 0.0, 0.0, 0.0, 1.0, 0.0,
        ],
        binning_x: 1,
        binning_y: 2,
        roi: RegionOfInterest {
            x_offset: 1,
            y_offset: 2,
            height: 3,
            width: 4,
            do_rectify: true,
        },
    };
    let r = cdr::camera_info(&cdr_payload(&m).unwrap()).unwrap();
    assert_eq!(r.header.frame_id, "cam_optical");
    assert_eq!((r.height, r.width), (720, 960));
    assert_eq!(r.distortion_model, "plumb_bob");
    assert_eq!((r.d, r.k, r.r, r.p), (m.d, m.k, m.r, m.p));
    assert_eq!((r.binning_x, r.binning_y), (1, 2));
}

#[test]
fn imu_and_transforms_read_back_as_written() {
    let m = Imu {
        header: header("imu"),
        orientation: Quaternion {
            x: 0.1,
            y: 0.2,
            z: 0.3,
            w: 0.9,
        },
        orientation_covariance: [0.5; 9],
        angular_velocity: Vector3 {
            x: 0.01,
            y: -0.02,
            z: 0.03,
        },
        angular_velocity_covariance: [0.25; 9],
        linear_acceleration: Vector3 {
            x: 0.1,
            y: 9.8,
            z: -0.2,
        },
        linear_acceleration_covariance: [0.125; 9],
    };
    let r = cdr::imu(&cdr_payload(&m).unwrap()).unwrap();
    assert_eq!(r.header.stamp_ns, STAMP_NS);
    assert_eq!(r.orientation, [0.1, 0.2, 0.3, 0.9]);
    assert_eq!(r.angular_velocity_rad_s, [0.01, -0.02, 0.03]);
    assert_eq!(r.linear_acceleration_m_s2, [0.1, 9.8, -0.2]);

    let tf = TfMessage {
        transforms: vec![TransformStamped {
            header: header("base_link"),
            child_frame_id: "cam".into(),
            transform: Transform {
                translation: Vector3 {
                    x: 0.05,
                    y: 0.0,
                    z: -0.01,
                },
                rotation: Quaternion {
                    x: -0.5,
                    y: 0.5,
                    z: -0.5,
                    w: 0.5,
                },
            },
        }],
    };
    let r = cdr::tf_message(&cdr_payload(&tf).unwrap()).unwrap();
    assert_eq!(r.len(), 1);
    assert_eq!(
        (r[0].parent.as_str(), r[0].child.as_str()),
        ("base_link", "cam")
    );
    assert_eq!(r[0].translation_m, [0.05, 0.0, -0.01]);
    assert_eq!(r[0].rotation, [-0.5, 0.5, -0.5, 0.5]);
}
