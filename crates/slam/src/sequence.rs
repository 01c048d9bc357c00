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
        Cameras::Mono(camera) => Sensor::Monocular(camera.clone()),
    }
}

/// A recording's IMU samples handed to the SLAM as its frames come: each frame gets the
/// samples up to a little past its stamp (so that its interval ends between two samples).
pub struct ImuFeed<'a> {
    samples: &'a [dataset::imu::ImuSample],
    next: usize,
    lookahead_s: f64,
}

impl<'a> ImuFeed<'a> {
    /// A feed of `samples` (in file order) from an IMU sampling at `rate_hz`, which sets the
    /// lookahead (1.5 periods).
    pub fn new(samples: &'a [dataset::imu::ImuSample], rate_hz: f64) -> ImuFeed<'a> {
        ImuFeed {
            samples,
            next: 0,
            lookahead_s: 1.5 / rate_hz.max(1.0),
        }
    }

    /// Pushes the samples stamped up to `stamp_s` (and the lookahead), in file order: the
    /// SLAM counts and drops those out of order.
    pub fn until(&mut self, slam: &mut Slam, stamp_s: f64) {
        while let Some(s) = self.samples.get(self.next) {
            if s.stamp_s > stamp_s + self.lookahead_s {
                break;
            }
            slam.push_imu(*s);
            self.next += 1;
        }
    }
}

/// Tracks one frame read.
pub fn track(slam: &mut Slam, frame: &Loaded) -> Result<Tracking, SlamError> {
    let second = match &frame.second {
        LoadedSecond::Depth(d) => Second::Depth(&d.data),
        LoadedSecond::Right(r) => Second::Right(gray(r)),
        LoadedSecond::None => Second::None,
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
