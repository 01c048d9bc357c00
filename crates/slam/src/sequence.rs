//! Recorded sequences ([`recording`]) tracked: the SLAM's sensor for a recording's cameras,
//! and one frame read tracked.

use crate::{Second, Sensor, Slam, SlamError, Tracking};
use map::build::StereoRig;
use recording::{Cameras, Loaded, LoadedSecond};
use vision::Gray;

/// The SLAM's sensor for a recording's cameras.
pub fn sensor(cameras: &Cameras) -> Sensor {
    match cameras {
        Cameras::Stereo(rig) => Sensor::Stereo(Box::new(StereoRig {
            left: rig.left.clone(),
            right: rig.right.clone(),
            body_from_left: rig.body_from_left,
            body_from_right: rig.body_from_right,
        })),
        Cameras::Rgbd {
            camera,
            depth_per_m,
        } => Sensor::Rgbd {
            camera: camera.clone(),
            depth_per_m: *depth_per_m,
        },
    }
}

/// Tracks one frame read.
pub fn track(slam: &mut Slam, frame: &Loaded) -> Result<Tracking, SlamError> {
    let second = match &frame.second {
        LoadedSecond::Depth(d) => Second::Depth(&d.data),
        LoadedSecond::Right(r) => Second::Right(gray(r)),
    };
    slam.track(
        frame.stamp_s,
        frame.index as u32,
        gray(&frame.image),
        second,
    )
}

fn gray(i: &dataset::GrayImage) -> Gray<'_> {
    Gray {
        width: i.width,
        height: i.height,
        data: &i.data,
    }
}
