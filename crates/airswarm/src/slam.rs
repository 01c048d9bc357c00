//! `airswarm slam`: the flags of a [`mapping::session`], its progress bar, and its summary.

use anyhow::Result;
use clap::Args;
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct SlamArgs {
    #[command(flatten)]
    pub sequence: crate::flags::SequenceArgs,
    /// Monocular: the metric scale's source. `auto`: --scale-between, else the state's height
    /// and velocities (fused when they agree, refused when not); `height`, `velocity`,
    /// `given`: that one alone; `none`: the SLAM's own units.
    #[arg(long, default_value = "auto")]
    pub scale: slam::scale::Choice,
    /// Monocular: the camera moved METRES (straight line) between recording times T1 and T2
    /// (seconds, the recording's clock), measured by you: `T1,T2,METRES`.
    #[arg(long, value_name = "T1,T2,METRES")]
    pub scale_between: Option<slam::scale::GivenDistance>,
    /// The relocalization map to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Every tracked frame's pose, TUM format (the body's for EuRoC, the camera's for TUM).
    #[arg(long)]
    pub trajectory: PathBuf,
    /// The keyframes' poses, TUM format.
    #[arg(long)]
    pub keyframes: Option<PathBuf>,
    /// Top view of the trajectory and landmarks (default: beside the map, `.svg`).
    #[arg(long)]
    pub svg: Option<PathBuf>,
    /// ORB features per image.
    #[arg(long, default_value_t = 1200)]
    pub features: usize,
    /// Do not look for loops.
    #[arg(long)]
    pub no_loops: bool,
    /// Stereo-inertial: the IMU (EuRoC `imu0`, a bag's or live `sensor_msgs/Imu`) predicts each
    /// frame and gives gravity; one the cameras contradict is refused and said so.
    #[arg(long)]
    pub inertial: bool,
    /// Tracking waits for mapping after each keyframe (repeatable results, slower).
    #[arg(long)]
    pub sequential: bool,
    /// Keep the first camera's frame (x right, y down, z forward) instead of making z up.
    #[arg(long)]
    pub camera_frame: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// Map the recording into MAP, whose frame is kept (merged as `map merge` does): --out gets
    /// the extended map, --trajectory the recording in MAP's frame.
    #[arg(long, value_name = "MAP")]
    pub extend: Option<PathBuf>,
    /// Map live ROS 2 topics (realsense-ros's stereo pair unless --left/--right or
    /// --rgb/--depth say otherwise) as they arrive; ends on Ctrl-C, --duration-s or --idle-s.
    #[arg(long, conflicts_with_all = ["euroc", "tum", "bag"])]
    pub ros: bool,
    #[command(flatten)]
    pub dds: crate::flags::DdsArgs,
    /// Pairs a live run holds while SLAM is busy (more absorbs slow frames, at the cost of lag
    /// and 0.7 MB a 752x480 pair); one finding them all taken is dropped and counted.
    #[arg(long, default_value_t = bag::live::DEFAULT_QUEUE, requires = "ros")]
    pub ros_queue: usize,
    /// How long a live run waits for the cameras' first camera_info and pictures.
    #[arg(long, default_value_t = 30.0, requires = "ros")]
    pub ros_wait_s: f64,
    /// Stop a live run after this long.
    #[arg(long, requires = "ros")]
    pub duration_s: Option<f64>,
    /// Stop a live run when no message has come for this long.
    #[arg(long, default_value_t = 5.0, requires = "ros")]
    pub idle_s: f64,
}

impl SlamArgs {
    /// The session these flags ask for.
    fn options(&self) -> Result<mapping::session::SessionOptions> {
        let mut o = mapping::session::SessionOptions::new(&self.out, &self.trajectory);
        o.sequence = self.sequence.options();
        o.scale = self.scale;
        o.scale_between = self.scale_between;
        if self.ros {
            o.live = Some(mapping::session::LiveOptions {
                domain: self.dds.domain(ros::security::MAPPER_ENCLAVE)?,
                queue: self.ros_queue,
                wait_s: self.ros_wait_s,
                duration_s: self.duration_s,
                idle_s: self.idle_s,
            });
        }
        o.keyframes = self.keyframes.clone();
        o.svg = self.svg.clone();
        o.features = self.features;
        o.no_loops = self.no_loops;
        o.inertial = self.inertial;
        o.sequential = self.sequential;
        o.camera_frame = self.camera_frame;
        o.extend = self.extend.clone();
        Ok(o)
    }
}

pub fn run(args: SlamArgs) -> Result<()> {
    let summary = mapping::session::run(&args.options()?, &crate::progress::Bar::new("slam"))?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        print!("{}", summary.describe());
    }
    Ok(())
}
