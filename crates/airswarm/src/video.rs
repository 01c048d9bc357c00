//! `airswarm video decode FILE [--datagrams] [--framemd5] [--png DIR]`: decodes a raw `.h264`
//! file or a length-prefixed datagram capture exactly as the receiver would (access units by
//! start codes, the short-datagram hint for captures), with libavcodec.
//!
//! `--framemd5` prints one line per picture in the layout of `ffmpeg -f framemd5 -pix_fmt
//! yuv420p`, whose last field is the MD5 of the picture's packed yuv420p planes, so the two
//! compare line by line.

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use std::path::{Path, PathBuf};
use std::time::Instant;
use video::Picture;

#[derive(Args, Debug)]
pub struct VideoArgs {
    #[command(subcommand)]
    pub action: VideoAction,
}

#[derive(Subcommand, Debug)]
pub enum VideoAction {
    /// Decode a recorded stream.
    Decode {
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
    },
    /// Render what a simulated drone's camera sees at a pose, as PNG, with the render and
    /// encode times per picture.
    Render {
        #[arg(long, default_value = "960x720")]
        size: String,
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
    },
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

pub fn run(args: VideoArgs) -> Result<()> {
    match args.action {
        VideoAction::Decode {
            file,
            datagrams,
            framemd5,
            png,
        } => decode(&file, datagrams, framemd5, png.as_deref()),
        VideoAction::Bench { capture, rounds } => bench(&capture, rounds),
        VideoAction::Stereo(sweep) => stereo(&sweep),
        VideoAction::Render {
            size,
            x,
            y,
            z,
            yaw_deg,
            png,
        } => render(
            &size,
            geometry::Pose::new(x, y, z, yaw_deg.to_radians()),
            &png,
        ),
    }
}

fn render(size: &str, pose: geometry::Pose, out: &Path) -> Result<()> {
    let (w, h) = crate::flags::parse_size(size)?;
    let scene = scene::Scene::room(&scene::texture_dir())?;
    let rays = scene::Rays::new(camera::Camera::tello().scaled(w as u32, h as u32));
    let t = Instant::now();
    let rounds = 10;
    let mut pic = None;
    for _ in 0..rounds {
        pic = Some(scene.render(&rays, &pose));
    }
    let render_ms = t.elapsed().as_secs_f64() * 1000.0 / rounds as f64;
    let (w, h, yuv) = pic.context("rendered")?;
    let p = Picture {
        width: w,
        height: h,
        yuv420p: yuv,
        damaged: false,
    };
    let mut enc = video::encoder::Encoder::new(w, h, 30, 30, 2_000_000)?;
    let t = Instant::now();
    let mut bytes = 0;
    for _ in 0..rounds {
        bytes += enc.encode(&p)?.iter().map(|a| a.len()).sum::<usize>();
    }
    let encode_ms = t.elapsed().as_secs_f64() * 1000.0 / rounds as f64;
    dataset::write_png(out, &p.to_rgb(), w, h, true)?;
    println!(
        "{w}x{h}: render {render_ms:.1} ms, encode {encode_ms:.1} ms per picture \
         ({bytes} bytes for {rounds}); {}",
        out.display()
    );
    Ok(())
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
    #[arg(long, default_value = "848x480")]
    pub size: String,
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

fn bench(capture: &Path, rounds: usize) -> Result<()> {
    let dgrams = video::source::read_datagrams(capture)?;
    let bar = indicatif::ProgressBar::new(rounds as u64).with_message("decoding");
    let b = video::source::bench(&dgrams, rounds, &|| bar.inc(1))?;
    bar.finish_and_clear();
    println!("{:<34} {:>12}", "per picture", "ms");
    println!("{:<34} {:>12.4}", "receive-side reassembly", b.assemble_ms);
    let what = format!("libavcodec decode ({}x{})", b.size.0, b.size.1);
    println!("{what:<34} {:>12.3}", b.decode_ms);
    println!(
        "{} pictures from {} datagrams x {rounds} rounds, one thread",
        b.pictures,
        dgrams.len()
    );
    Ok(())
}

fn decode(file: &Path, datagrams: bool, framemd5: bool, png: Option<&Path>) -> Result<()> {
    let chunks: Vec<Vec<u8>> = if datagrams {
        video::source::read_datagrams(file)?
    } else {
        // A raw file has no datagram boundaries: it goes in as one stream, the start codes decide.
        vec![video::source::read_file(file)?]
    };
    let d = video::source::decode_all(&chunks, datagrams)?;
    if framemd5 {
        print!("{}", video::source::framemd5(&d.pictures));
    }
    if let Some(dir) = png {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        for (i, p) in d.pictures.iter().enumerate() {
            let file = dir.join(format!("frame{i:05}.png"));
            dataset::write_png(&file, &p.to_rgb(), p.width, p.height, true)?;
        }
    }
    let s = &d.stats;
    eprintln!(
        "{}: {} access units, {} pictures{}, {} skipped waiting for SPS/PPS, {} refused, {} damaged, {} stray bytes; decode {:.2} ms per unit",
        file.display(),
        s.units,
        s.pictures,
        d.pictures.first().map_or(String::new(), |p| format!(" {}x{}", p.width, p.height)),
        s.skipped,
        s.failed,
        s.damaged,
        d.skipped_bytes,
        d.decode_ms_mean
    );
    Ok(())
}

/// Writes `sweep` through [`harness::stereo::write`], with a progress bar.
pub fn stereo(sweep: &StereoArgs) -> Result<()> {
    let (width, height) = crate::flags::parse_size(&sweep.size)?;
    let o = harness::stereo::StereoSweep {
        out: sweep.out.clone(),
        frames: sweep.frames,
        rate_hz: sweep.rate_hz,
        width,
        height,
        hfov_deg: sweep.hfov_deg,
        baseline_m: sweep.baseline_m,
        radius_m: sweep.radius_m,
        path: sweep.path,
        turn_deg: sweep.turn_deg,
    };
    let bar = indicatif::ProgressBar::new(o.frames as u64).with_message("rendering pairs");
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
