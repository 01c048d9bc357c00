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
    /// The bag's left picture topic (stereo).
    #[arg(long, value_name = "TOPIC", requires = "bag")]
    pub left: Option<String>,
    /// The bag's right picture topic (stereo).
    #[arg(long, value_name = "TOPIC", requires = "bag")]
    pub right: Option<String>,
    /// The bag's colour topic (RGB-D).
    #[arg(long, value_name = "TOPIC", requires = "bag")]
    pub rgb: Option<String>,
    /// The bag's depth topic, aligned to the colour (RGB-D).
    #[arg(long, value_name = "TOPIC", requires = "bag")]
    pub depth: Option<String>,
    /// The bag's sensor_msgs/Imu topic (for gravity).
    #[arg(long, value_name = "TOPIC", requires = "bag")]
    pub imu: Option<String>,
    /// The frame whose trajectory is written (default: the IMU's when /tf_static links it to
    /// the camera, else the camera's).
    #[arg(long, value_name = "FRAME", requires = "bag")]
    pub body_frame: Option<String>,
}

impl BagArgs {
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
