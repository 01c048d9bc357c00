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
use video::{Assembler, Decoder, Picture};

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
    Stereo(StereoSweep),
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

/// `WxH` as numbers.
pub fn parse_size(s: &str) -> Result<(usize, usize)> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| anyhow::anyhow!("size {s:?}: expected WIDTHxHEIGHT"))?;
    let (w, h): (usize, usize) = (w.parse()?, h.parse()?);
    if w < 16 || h < 16 || w % 2 == 1 || h % 2 == 1 {
        anyhow::bail!("size {s:?}: even, at least 16x16");
    }
    Ok((w, h))
}

fn render(size: &str, pose: geometry::Pose, out: &Path) -> Result<()> {
    let (w, h) = parse_size(size)?;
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
    write_png(out, &p.to_rgb(), w, h, png::ColorType::Rgb)?;
    println!(
        "{w}x{h}: render {render_ms:.1} ms, encode {encode_ms:.1} ms per picture \
         ({bytes} bytes for {rounds}); {}",
        out.display()
    );
    Ok(())
}

/// A 4x4 row-major matrix in EuRoC's sensor.yaml layout.
fn t_bs(m: [[f64; 4]; 4]) -> String {
    let rows: Vec<String> = m
        .iter()
        .map(|r| {
            r.iter()
                .map(|v| format!("{v:.6}"))
                .collect::<Vec<_>>()
                .join(", ")
        })
        .collect();
    format!(
        "T_BS:\n  cols: 4\n  rows: 4\n  data: [{}]\n",
        rows.join(",\n         ")
    )
}

#[allow(clippy::too_many_arguments)]
/// Where the stereo rig of `video stereo` goes.
#[derive(Debug, Clone, Copy, PartialEq, clap::ValueEnum)]
pub enum RigPath {
    /// A circle round the room's centre at 1.2 m, facing out.
    Circle,
    /// A figure of eight of that half-width, turning once as it goes (it crosses its own path
    /// in the middle, a second loop to close).
    Eight,
    /// A loop in the vertical plane x = 0 facing +x, that half-width along y and 0.9-1.7 m up,
    /// yawing +/-20 deg (where `demo --vision` flies its letters).
    Wall,
}

/// A simulated stereo recording along `path`, written to `out` as a EuRoC folder.
#[derive(Args, Debug, Clone)]
pub struct StereoSweep {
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
    #[arg(long, value_enum, default_value = "circle")]
    pub path: RigPath,
    /// Turns the whole path about the room's vertical axis through its centre (the wall loop
    /// turned 90 degrees sweeps the wall at +y: two sweeps for a map of several sessions).
    #[arg(long, default_value_t = 0.0, allow_hyphen_values = true)]
    pub turn_deg: f64,
}

/// A body pose and its velocity turned by `angle_rad` about the room's vertical axis.
fn turned(
    body: geometry::Pose,
    velocity: geometry::Vec3,
    angle_rad: f64,
) -> (geometry::Pose, geometry::Vec3) {
    let turn = |v| geometry::Pose::new(0.0, 0.0, 0.0, angle_rad).body_to_world(v);
    (
        geometry::Pose {
            position_m: turn(body.position_m),
            yaw_rad: body.yaw_rad + angle_rad,
        },
        turn(velocity),
    )
}

impl RigPath {
    /// The body pose at phase `a` (0 to 2 pi over the sweep) and its velocity per radian of `a`.
    fn at(self, radius_m: f64, a: f64) -> (geometry::Pose, geometry::Vec3) {
        use geometry::{Pose, Vec3};
        match self {
            RigPath::Circle => (
                Pose::new(radius_m * a.cos(), radius_m * a.sin(), 1.2, a),
                Vec3::new(-radius_m * a.sin(), radius_m * a.cos(), 0.0),
            ),
            RigPath::Eight => (
                Pose::new(radius_m * a.sin(), radius_m * a.sin() * a.cos(), 1.2, a),
                Vec3::new(radius_m * a.cos(), radius_m * (2.0 * a).cos(), 0.0),
            ),
            // An ellipse across the letters' plane; the yaw swings twice per loop so that
            // every place is seen from a little to either side.
            RigPath::Wall => (
                Pose::new(
                    0.0,
                    radius_m * a.sin(),
                    1.3 + 0.4 * a.cos(),
                    20f64.to_radians() * (2.0 * a).sin(),
                ),
                Vec3::new(0.0, radius_m * a.cos(), -0.4 * a.sin()),
            ),
        }
    }
}

pub fn stereo(sweep: &StereoSweep) -> Result<()> {
    let StereoSweep {
        ref out,
        frames,
        rate_hz,
        ref size,
        hfov_deg,
        baseline_m,
        radius_m,
        path,
        turn_deg,
    } = *sweep;
    let (w, h) = parse_size(size)?;
    anyhow::ensure!(
        frames > 0 && rate_hz > 0 && hfov_deg > 10.0 && hfov_deg < 170.0 && baseline_m > 0.0,
        "frames, rate, field of view (10-170 deg) and baseline must be positive"
    );
    let scene = scene::Scene::room(&scene::texture_dir())?;
    let f = (w as f64 / 2.0) / (hfov_deg.to_radians() / 2.0).tan();
    let cam = camera::Camera {
        name: "stereo".into(),
        width: w as u32,
        height: h as u32,
        fx: f,
        fy: f,
        cx: (w as f64 - 1.0) / 2.0,
        cy: (h as f64 - 1.0) / 2.0,
        distortion: [0.0; 5],
    };
    let rays = scene::Rays::new(cam.clone());
    let mav = out.join("mav0");
    // Camera axes in the body frame (forward-left-up): x right = -y, y down = -z, z forward = x;
    // as the rows of R_BS.
    let rot = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];
    let mut csv = vec![String::from("#timestamp [ns],filename\n"); 2];
    let mut gt = String::from("#timestamp, p_RS_R_x [m], p_RS_R_y [m], p_RS_R_z [m], q_RS_w [], q_RS_x [], q_RS_y [], q_RS_z [], v_RS_R_x [m s^-1], v_RS_R_y [m s^-1], v_RS_R_z [m s^-1], b_w_RS_S_x [rad s^-1], b_w_RS_S_y [rad s^-1], b_w_RS_S_z [rad s^-1], b_a_RS_S_x [m s^-2], b_a_RS_S_y [m s^-2], b_a_RS_S_z [m s^-2]\n");
    let mut tum = String::from("# timestamp tx ty tz qx qy qz qw (body in world)\n");
    for (k, dy) in [(0usize, 0.0), (1, -baseline_m)] {
        let dir = mav.join(format!("cam{k}"));
        std::fs::create_dir_all(dir.join("data"))
            .with_context(|| format!("creating {}", dir.display()))?;
        // T_BS: sensor to body; its rotation's columns are the sensor's axes in the body frame.
        let m = [
            [rot[0][0], rot[0][1], rot[0][2], 0.0],
            [rot[1][0], rot[1][1], rot[1][2], dy],
            [rot[2][0], rot[2][1], rot[2][2], 0.0],
            [0.0, 0.0, 0.0, 1.0],
        ];
        let yaml = format!(
            "%YAML:1.0\nsensor_type: camera\ncomment: AirSwarm simulated stereo cam{k} (rectified pinhole)\n{}rate_hz: {rate_hz}\nresolution: [{w}, {h}]\ncamera_model: pinhole\nintrinsics: [{f:.6}, {f:.6}, {:.6}, {:.6}] #fu, fv, cu, cv\ndistortion_model: radial-tangential\ndistortion_coefficients: [0.0, 0.0, 0.0, 0.0]\n",
            t_bs(m), cam.cx, cam.cy
        );
        std::fs::write(dir.join("sensor.yaml"), yaml).context("writing sensor.yaml")?;
    }
    std::fs::create_dir_all(mav.join("state_groundtruth_estimate0"))
        .context("creating the ground truth folder")?;
    std::fs::write(
        mav.join("body.yaml"),
        "%YAML:1.0\ncomment: AirSwarm simulated stereo rig (body: x forward, y left, z up)\n",
    )
    .context("writing body.yaml")?;
    let bar = indicatif::ProgressBar::new(frames as u64).with_message("rendering pairs");
    let omega = 2.0 * std::f64::consts::PI / frames as f64;
    for i in 0..frames {
        let t_ns: u64 = 1_000_000_000 + i as u64 * 1_000_000_000 / rate_hz as u64;
        let (body, velocity) = path.at(radius_m, omega * i as f64);
        let (body, velocity) = turned(body, velocity, turn_deg.to_radians());
        let yaw = body.yaw_rad;
        for (k, dy) in [(0usize, 0.0), (1, -baseline_m)] {
            let offset = body.body_to_world(geometry::Vec3::new(0.0, dy, 0.0));
            let pose = geometry::Pose {
                position_m: body.position_m + offset,
                yaw_rad: yaw,
            };
            let (pw, ph, yuv) = scene.render(&rays, &pose);
            let name = format!("{t_ns}.png");
            write_png(
                &mav.join(format!("cam{k}/data/{name}")),
                &yuv[..pw * ph],
                pw,
                ph,
                png::ColorType::Grayscale,
            )?;
            csv[k].push_str(&format!("{t_ns},{name}\n"));
        }
        let (qw, qz) = ((yaw / 2.0).cos(), (yaw / 2.0).sin());
        let (p, v) = (body.position_m, velocity * (omega * rate_hz as f64));
        gt.push_str(&format!(
            "{t_ns},{:.6},{:.6},{:.6},{qw:.9},0,0,{qz:.9},{:.6},{:.6},{:.6},0,0,0,0,0,0\n",
            p.x, p.y, p.z, v.x, v.y, v.z
        ));
        tum.push_str(&format!(
            "{:.9} {:.6} {:.6} {:.6} 0 0 {qz:.9} {qw:.9}\n",
            t_ns as f64 / 1e9,
            p.x,
            p.y,
            p.z
        ));
        bar.inc(1);
    }
    bar.finish_and_clear();
    for (k, rows) in csv.iter().enumerate() {
        std::fs::write(mav.join(format!("cam{k}/data.csv")), rows).context("writing data.csv")?;
    }
    std::fs::write(mav.join("state_groundtruth_estimate0/data.csv"), gt)
        .context("writing the ground truth")?;
    let body_at = |t_s: f64| {
        let (body, _) = path.at(radius_m, omega * rate_hz as f64 * (t_s - 1.0));
        turned(
            body,
            geometry::Vec3::new(0.0, 0.0, 0.0),
            turn_deg.to_radians(),
        )
        .0
    };
    write_imu(
        &mav.join("imu0"),
        &body_at,
        1.0,
        1.0 + frames as f64 / rate_hz as f64,
    )?;
    std::fs::write(out.join("groundtruth_tum.txt"), tum).context("writing the TUM ground truth")?;
    println!(
        "{frames} stereo pairs ({w}x{h}, baseline {baseline_m} m, fx {f:.1}) in {}",
        out.display()
    );
    Ok(())
}

/// Reassembly and decoding times per picture over `rounds` passes of a capture.
/// An IMU on the sweep's body (its axes, x forward, y left, z up), as EuRoC's `imu0`: 200
/// samples a second from half a second before `from_s` to half a second after `to_s`, with the
/// white noise of EuRoC's ADIS16448 and a constant bias (seeded: the same sweep, the same
/// samples). The rate and specific force are the path's own derivatives.
fn write_imu(
    dir: &Path,
    body_at: &dyn Fn(f64) -> geometry::Pose,
    from_s: f64,
    to_s: f64,
) -> Result<()> {
    const RATE_HZ: f64 = 200.0;
    const GYRO_NOISE: f64 = 1.6968e-4;
    const ACCEL_NOISE: f64 = 2.0e-3;
    let gyro_bias = [0.004, -0.003, 0.006];
    let accel_bias = [0.05, -0.04, 0.03];
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let mut rng = faults::Rng::new(0x1AB0);
    let mut rows = String::from("#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]\n");
    let (sg, sa) = (GYRO_NOISE * RATE_HZ.sqrt(), ACCEL_NOISE * RATE_HZ.sqrt());
    let h = 1e-3;
    let first = ((from_s - 0.5) * RATE_HZ).ceil() as i64;
    let last = ((to_s + 0.5) * RATE_HZ).floor() as i64;
    for k in first..=last {
        let t = k as f64 / RATE_HZ;
        let (b0, b1, b2) = (body_at(t - h), body_at(t), body_at(t + h));
        let acc_w = (b2.position_m - b1.position_m * 2.0 + b0.position_m) * (1.0 / (h * h));
        let yaw_rate = geometry::wrap_rad(b2.yaw_rad - b0.yaw_rad) / (2.0 * h);
        // Specific force: acceleration less gravity, in the body's axes.
        let f_w = acc_w + geometry::Vec3::new(0.0, 0.0, 9.81);
        let f_b = geometry::Pose::new(0.0, 0.0, 0.0, b1.yaw_rad).world_to_body(f_w);
        let gyro = [0.0, 0.0, yaw_rate];
        let accel = [f_b.x, f_b.y, f_b.z];
        let mut row = format!("{}", (t * 1e9).round() as i64);
        for i in 0..3 {
            row.push_str(&format!(
                ",{:.9}",
                gyro[i] + gyro_bias[i] + sg * rng.gaussian()
            ));
        }
        for i in 0..3 {
            row.push_str(&format!(
                ",{:.9}",
                accel[i] + accel_bias[i] + sa * rng.gaussian()
            ));
        }
        rows.push_str(&row);
        rows.push('\n');
    }
    std::fs::write(dir.join("data.csv"), rows).context("writing imu0/data.csv")?;
    std::fs::write(
        dir.join("sensor.yaml"),
        format!("%YAML:1.0\nsensor_type: imu\ncomment: AirSwarm simulated IMU on the body (bias gyro {gyro_bias:?} rad/s, accel {accel_bias:?} m/s^2)\nT_BS:\n  cols: 4\n  rows: 4\n  data: [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0]\nrate_hz: {RATE_HZ}\ngyroscope_noise_density: {GYRO_NOISE:e}\ngyroscope_random_walk: 1.9393e-05\naccelerometer_noise_density: {ACCEL_NOISE:e}\naccelerometer_random_walk: 3.0000e-3\n"),
    )
    .context("writing imu0/sensor.yaml")
}

fn bench(capture: &Path, rounds: usize) -> Result<()> {
    let dgrams = video::source::read_datagrams(capture)?;
    let bar = indicatif::ProgressBar::new(rounds as u64).with_message("decoding");
    let (mut assemble_s, mut decode_s, mut pictures, mut size) = (0.0, 0.0, 0u64, (0, 0));
    for _ in 0..rounds {
        let mut asm = Assembler::new();
        let mut dec = Decoder::new()?;
        for d in &dgrams {
            let t = Instant::now();
            let units = asm.push_datagram(d);
            assemble_s += t.elapsed().as_secs_f64();
            for au in units {
                let t = Instant::now();
                let got = dec.decode(&au);
                decode_s += t.elapsed().as_secs_f64();
                if let Some(p) = got.first() {
                    size = (p.width, p.height);
                }
                pictures += got.len() as u64;
            }
        }
        let t = Instant::now();
        pictures += dec.finish().len() as u64;
        decode_s += t.elapsed().as_secs_f64();
        bar.inc(1);
    }
    bar.finish_and_clear();
    let per = |s: f64| 1000.0 * s / pictures.max(1) as f64;
    println!("{:<34} {:>12}", "per picture", "ms");
    println!(
        "{:<34} {:>12.4}",
        "receive-side reassembly",
        per(assemble_s)
    );
    println!(
        "{:<34} {:>12.3}",
        format!("libavcodec decode ({}x{})", size.0, size.1),
        per(decode_s)
    );
    println!(
        "{pictures} pictures from {} datagrams x {rounds} rounds, one thread",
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
    if let Some(dir) = png {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    let mut asm = Assembler::new();
    let mut dec = Decoder::new()?;
    let mut pictures: Vec<Picture> = Vec::new();
    let mut decode_s = Vec::new();
    let mut feed = |dec: &mut Decoder, au: &video::AccessUnit, pictures: &mut Vec<Picture>| {
        let t = Instant::now();
        let got = dec.decode(au);
        decode_s.push(t.elapsed().as_secs_f64());
        pictures.extend(got);
    };
    for c in &chunks {
        let units = if datagrams {
            asm.push_datagram(c)
        } else {
            asm.push(c, false)
        };
        for au in units {
            feed(&mut dec, &au, &mut pictures);
        }
    }
    if let Some(au) = asm.flush() {
        feed(&mut dec, &au, &mut pictures);
    }
    pictures.extend(dec.finish());
    if framemd5 {
        println!("#format: frame checksums\n#version: 2\n#hash: MD5");
        if let Some(p) = pictures.first() {
            println!("#tb 0: 1/25\n#media_type 0: video\n#codec_id 0: rawvideo");
            println!("#dimensions 0: {}x{}\n#sar 0: 0/1", p.width, p.height);
        }
        println!("#stream#, dts,        pts, duration,     size, hash");
        for (i, p) in pictures.iter().enumerate() {
            println!(
                "0, {i:>10}, {i:>10}, {:>8}, {:>8}, {}",
                1,
                p.yuv420p.len(),
                p.md5()
            );
        }
    }
    if let Some(dir) = png {
        for (i, p) in pictures.iter().enumerate() {
            write_png(
                &dir.join(format!("frame{i:05}.png")),
                &p.to_rgb(),
                p.width,
                p.height,
                png::ColorType::Rgb,
            )?;
        }
    }
    let s = dec.stats;
    let mean_ms = if decode_s.is_empty() {
        0.0
    } else {
        1000.0 * decode_s.iter().sum::<f64>() / decode_s.len() as f64
    };
    eprintln!(
        "{}: {} access units, {} pictures{}, {} skipped waiting for SPS/PPS, {} refused, {} damaged, {} stray bytes; decode {mean_ms:.2} ms per unit",
        file.display(),
        s.units,
        s.pictures,
        pictures.first().map_or(String::new(), |p| format!(" {}x{}", p.width, p.height)),
        s.skipped,
        s.failed,
        s.damaged,
        asm.skipped_bytes,
    );
    Ok(())
}

/// Writes 8-bit pixels (`Grayscale` or `Rgb`) as a PNG file.
fn write_png(path: &Path, pixels: &[u8], w: usize, h: usize, color: png::ColorType) -> Result<()> {
    let file =
        std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    enc.set_color(color);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()
        .and_then(|mut wr| wr.write_image_data(pixels))
        .with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
