//! The `--bag` options shared by `slam`, `map build` and `reloc eval`.

use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug, Clone, Default)]
pub struct BagArgs {
    /// A ROS 2 bag: a rosbag2 folder (with metadata.yaml), an .mcap or a .db3 file. Its
    /// topics: realsense-ros's when present, else the one stereo or RGB-D pair it holds, else
    /// --left/--right or --rgb/--depth.
    #[arg(long, value_name = "PATH")]
    pub bag: Option<PathBuf>,
    /// The left picture topic (stereo; a bag's or, with --ros, live).
    #[arg(long, value_name = "TOPIC")]
    pub left: Option<String>,
    /// The right picture topic (stereo).
    #[arg(long, value_name = "TOPIC")]
    pub right: Option<String>,
    /// The colour topic (RGB-D).
    #[arg(long, value_name = "TOPIC")]
    pub rgb: Option<String>,
    /// The depth topic, aligned to the colour (RGB-D).
    #[arg(long, value_name = "TOPIC")]
    pub depth: Option<String>,
    /// The sensor_msgs/Imu topic (for gravity).
    #[arg(long, value_name = "TOPIC")]
    pub imu: Option<String>,
    /// The frame whose trajectory is written (default: the IMU's when /tf_static links it to
    /// the camera, else the camera's).
    #[arg(long, value_name = "FRAME")]
    pub body_frame: Option<String>,
}

impl BagArgs {
    /// The topics these flags choose.
    pub fn choice(&self) -> ::bag::TopicChoice {
        ::bag::TopicChoice {
            left: self.left.clone(),
            right: self.right.clone(),
            rgb: self.rgb.clone(),
            depth: self.depth.clone(),
            imu: self.imu.clone(),
            body_frame: self.body_frame.clone(),
        }
    }
}
