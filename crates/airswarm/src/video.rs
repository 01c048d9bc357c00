//! `airswarm video decode|render|stereo|bench`: recorded streams decoded as the receiver would
//! ([`video::source`]; `--framemd5` in `ffmpeg -f framemd5`'s layout), the simulated camera.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use std::path::PathBuf;

#[derive(Args, Debug)]
pub struct VideoArgs {
    #[command(subcommand)]
    pub action: VideoAction,
}

#[derive(Subcommand, Debug)]
pub enum VideoAction {
    /// Decode a recorded stream.
    Decode(DecodeArgs),
    /// Render what a simulated drone's camera sees at a pose, as PNG, with the render and
    /// encode times per picture.
    Render(RenderArgs),
    /// A stereo sequence of the simulated room with true poses, as a EuRoC folder
    /// (mav0/cam0, mav0/cam1 with sensor.yaml, ground truth), for mapping.
    Stereo(StereoArgs),
    /// Time reassembly and decoding of a datagram capture, per picture, on one core.
    Bench {
        /// A length-prefixed datagram capture (the shared data's real Tello clip).
        capture: PathBuf,
        #[arg(long, default_value_t = 10)]
        rounds: usize,
    },
}

#[derive(Args, Debug)]
pub struct DecodeArgs {
    file: PathBuf,
    /// The file holds datagrams as `[u32 LE length][payload]` records.
    #[arg(long)]
    datagrams: bool,
    /// Print ffmpeg-style frame checksums.
    #[arg(long)]
    framemd5: bool,
    /// Write every picture as PNG (RGB) into this folder.
    #[arg(long)]
    png: Option<PathBuf>,
}

#[derive(Args, Debug)]
pub struct RenderArgs {
    #[arg(long, default_value = "960x720", value_parser = sim::camera::parse_size)]
    size: (u32, u32),
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    x: f64,
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    y: f64,
    #[arg(long, default_value_t = 1.2)]
    z: f64,
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    yaw_deg: f64,
    #[arg(long)]
    png: PathBuf,
}

pub fn run(args: VideoArgs) -> Result<()> {
    match args.action {
        VideoAction::Decode(d) => decode(&d),
        VideoAction::Bench { capture, rounds } => {
            let dgrams = video::source::read_datagrams(&capture)?;
            let bar = crate::progress::counter(rounds as u64, "decoding");
            let b = video::source::bench(&dgrams, rounds, &|| bar.inc(1))?;
            bar.finish_and_clear();
            print!("{}", b.table());
            Ok(())
        }
        VideoAction::Stereo(sweep) => stereo(&sweep),
        VideoAction::Render(r) => {
            let (w, h) = r.size;
            let pose = geometry::Pose::new(r.x, r.y, r.z, r.yaw_deg.to_radians());
            let v = harness::camera_view::render(w, h, &pose)?;
            let p = &v.picture;
            dataset::write_png(&r.png, &p.to_rgb(), p.width, p.height, true)?;
            println!("{v}; {}", r.png.display());
            Ok(())
        }
    }
}

/// A simulated stereo recording along `path`, written to `out` as a EuRoC folder.
#[derive(Args, Debug, Clone)]
pub struct StereoArgs {
    #[arg(long)]
    pub out: PathBuf,
    #[arg(long, default_value_t = 200)]
    pub frames: usize,
    #[arg(long, default_value_t = 20)]
    pub rate_hz: u32,
    /// Each camera's size (a RealSense D455's: 848x480).
    #[arg(long, default_value = "848x480", value_parser = sim::camera::parse_size)]
    pub size: (u32, u32),
    /// Horizontal field of view of each (rectified, undistorted) camera.
    #[arg(long, default_value_t = 90.0)]
    pub hfov_deg: f64,
    /// Distance from cam0 to cam1, to the right.
    #[arg(long, default_value_t = 0.095)]
    pub baseline_m: f64,
    /// The circle's radius, or the half-width of the eight or the wall loop.
    #[arg(long, default_value_t = 1.0)]
    pub radius_m: f64,
    /// `circle` (round the room's centre at 1.2 m, facing out), `eight` (a figure of eight,
    /// turning once), or `wall` (a loop in front of the letters' wall, 0.9-1.7 m up).
    #[arg(long, default_value = "circle")]
    pub path: harness::stereo::RigPath,
    /// Turns the whole path about the room's vertical axis through its centre (the wall loop
    /// turned 90 degrees sweeps the wall at +y: two sweeps for a map of several sessions).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub turn_deg: f64,
}

fn decode(d: &DecodeArgs) -> Result<()> {
    let decoded = video::source::decode_recording(&d.file, d.datagrams)?;
    if d.framemd5 {
        print!("{}", video::source::framemd5(&decoded.pictures));
    }
    if let Some(dir) = &d.png {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (i, p) in decoded.pictures.iter().enumerate() {
            let file = dir.join(format!("frame{i:05}.png"));
            dataset::write_png(&file, &p.to_rgb(), p.width, p.height, true)?;
        }
    }
    eprintln!("{}", decoded.describe(&d.file.display().to_string()));
    Ok(())
}

/// Writes `sweep` through [`harness::stereo::write`], with a progress bar.
pub fn stereo(sweep: &StereoArgs) -> Result<()> {
    let (width, height) = sweep.size;
    let o = harness::stereo::StereoSweep {
        out: sweep.out.clone(),
        frames: sweep.frames,
        rate_hz: sweep.rate_hz,
        width: width as usize,
        height: height as usize,
        hfov_deg: sweep.hfov_deg,
        baseline_m: sweep.baseline_m,
        radius_m: sweep.radius_m,
        path: sweep.path,
        turn_deg: sweep.turn_deg,
    };
    let bar = crate::progress::counter(o.frames as u64, "rendering pairs");
    let f = harness::stereo::write(&o, &|| bar.inc(1))?;
    bar.finish_and_clear();
    println!(
        "{} stereo pairs ({width}x{height}, baseline {} m, fx {f:.1}) in {}",
        o.frames,
        o.baseline_m,
        o.out.display()
    );
    Ok(())
}
