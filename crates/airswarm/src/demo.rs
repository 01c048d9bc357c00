//! `airswarm demo`: the main job. Starts a simulated swarm, takes off, flies one letter per
//! drone (N, T, U) at the same time in the vertical plane in front of it, closed-loop with the
//! paper's PD controller on a degraded true pose (or, with `--vision`, on each drone's own video
//! relocalized against a map the SLAM made: `vision_demo`), lands, and writes the report folder:
//! `summary.json`, `paths.csv`, `front_view.svg` and `view_3d.svg` (and `top_view.svg` when the
//! paths are not upright letters; `vision_view.svg`, vision poses against the truth, with
//! `--vision`).

use anyhow::{bail, Context, Result};
use clap::Args;
use flight::pose::StreamOptions;
use flight::FlightConfig;
use geometry::Vec3;
use serde::Serialize;
use std::fmt::Write as _;
use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// The Tello's own stream: what its survey records.
const TELLO_STREAM: &str = "960x720@30";

#[derive(Args, Debug, Clone)]
pub struct DemoArgs {
    /// Number of simulated drones (letters repeat past the third).
    #[arg(long, default_value_t = 3)]
    pub drones: usize,
    /// How many of those drones are Parrot Anafis (the last ones; ARSDK, piloted by attitude).
    #[arg(long, default_value_t = 0)]
    pub anafi: usize,
    /// The demo never opens a window; the flag is accepted for scripts that pass it.
    #[arg(long)]
    pub headless: bool,
    /// Folder for summary.json, paths.csv and the plots.
    #[arg(long, default_value = "report")]
    pub report: PathBuf,
    /// Letters to fly, one per drone.
    #[arg(long, default_value = "NTU")]
    pub letters: String,
    /// Peak speed along each stroke.
    #[arg(long, default_value_t = 0.3)]
    pub speed_m_s: f64,
    /// Pose source: noise (standard deviation per axis), rate, latency and dropouts.
    #[arg(long, default_value_t = 0.01)]
    pub pose_noise_m: f64,
    #[arg(long, default_value_t = 30.0)]
    pub pose_rate_hz: f64,
    /// The video path's age (the paper: about 170 ms): the controller is designed for it.
    #[arg(long, default_value_t = 170.0)]
    pub pose_latency_ms: f64,
    #[arg(long, default_value_t = 0.0)]
    pub pose_dropout: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Reference feedforward gain (0: the paper's PD controller exactly).
    #[arg(long, default_value_t = 1.0)]
    pub feedforward: f64,
    /// Carry each pose forward to now by the commanded motion before the controller uses it
    /// (a Smith predictor; off: the pose as it is, against the reference as it was then).
    #[arg(long)]
    pub predict: bool,
    /// Proportional gains x,y,z,yaw (default: designed for the identified Tello; the paper's
    /// are 2.2,2.2,2.0,2.0).
    #[arg(long, value_delimiter = ',')]
    pub kp: Option<Vec<f64>>,
    /// Derivative gains x,y,z,yaw (the paper's: 0.25,0.25,0.2,0.1).
    #[arg(long, value_delimiter = ',')]
    pub kd: Option<Vec<f64>>,
    /// No wind, gusts or sensor noise in the simulator.
    #[arg(long)]
    pub calm: bool,
    /// First drone's address; drone k is this + k - 1.
    #[arg(long, default_value = "127.0.1.1")]
    pub bind: Ipv4Addr,
    /// Station address the driver binds (state arrives on its port 8890).
    #[arg(long, default_value = "127.0.0.1")]
    pub station: IpAddr,
    /// Fly on each drone's own video relocalized against a prior map (the paper's loop), not
    /// on the noisy truth: the pose options above are then unused.
    #[arg(long)]
    pub vision: bool,
    /// The prior map for --vision, in the room's frame (default: a stereo sweep of the wall
    /// mapped by `airswarm slam` into REPORT/map).
    #[arg(long, requires = "vision", conflicts_with = "mapper")]
    pub map: Option<PathBuf>,
    /// How --vision maps the room: `stereo` (the lab's D455 carried along the wall) or
    /// `tello` (one simulated Tello flown by stick, its video and state recorded, and
    /// `slam --tello` over that recording: no camera but the drones').
    #[arg(long, requires = "vision", value_parser = ["stereo", "tello"])]
    pub mapper: Option<String>,
    /// Each drone's stream for --vision, WIDTHxHEIGHT@FPS (default: the Tello's own). On this
    /// 2-core machine the station solves 28-29 of its 30 pictures a second per drone for three
    /// drones; the newest is always solved, the others are counted as skipped.
    #[arg(long, default_value = TELLO_STREAM)]
    pub video: String,
    /// The video link for --vision: `tello` (the paper's 99-218 ms latency, one datagram in 500
    /// lost, motion blur) or `ideal`.
    #[arg(long, default_value = "tello", value_parser = ["ideal", "tello"])]
    pub video_link: String,
    /// What the station takes as the link's latency when it stamps a vision pose (default:
    /// the link's mean, 174 ms for `tello`, 0 for `ideal`).
    #[arg(long)]
    pub video_latency_ms: Option<f64>,
    /// The relocalization: `tracking` (from the pose the last fixes predict, per-frame behind
    /// it) or `per-frame` (the paper's).
    #[arg(long, default_value = "tracking")]
    pub estimator: reloc::Estimator,
    #[command(flatten)]
    pub dashboard: crate::run::DashboardArgs,
    #[command(flatten)]
    pub ros: crate::run::RosArgs,
}

#[derive(Serialize)]
struct DroneSummary {
    id: String,
    family: String,
    letter: String,
    /// Flown path against the reference path: distance of each flown point to the letter.
    rms_error_m: Option<f64>,
    max_error_m: Option<f64>,
    /// Flown position against the reference position at the same instant.
    rms_tracking_error_m: Option<f64>,
    samples: usize,
    completed: bool,
    failure: Option<String>,
    /// With --vision: the pictures, the relocalization and its error against the truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    vision: Option<crate::vision_demo::VisionScore>,
}

#[derive(Serialize)]
struct Summary {
    drones: Vec<DroneSummary>,
    speed_m_s: f64,
    pose_noise_m: f64,
    pose_rate_hz: f64,
    pose_latency_ms: f64,
    pose_dropout: f64,
    control_rate_hz: f64,
    velocity_feedforward: f64,
    /// `truth + noise`, or `vision (MAP, ESTIMATOR, VIDEO, LINK)`.
    pose_source: String,
    /// With --mapper tello: the survey flight and the SLAM over its recording.
    #[serde(skip_serializing_if = "Option::is_none")]
    survey: Option<crate::vision_demo::TelloSurvey>,
    predict_latency: bool,
    wall_s: f64,
    events: Vec<String>,
}

#[derive(Clone, Copy)]
struct Sample {
    t_s: f64,
    drone: usize,
    on_trajectory: bool,
    reference: Option<Vec3>,
    flown: Vec3,
    yaw_deg: f64,
}

pub async fn run(args: DemoArgs) -> Result<()> {
    let wall = Instant::now();
    let letters = swarm::letters::parse(&args.letters)?;
    if args.drones == 0 {
        bail!("need at least one drone");
    }
    if args.anafi > args.drones {
        bail!(
            "--anafi {} of --drones {}: the Anafis are counted among the drones",
            args.anafi,
            args.drones
        );
    }
    std::fs::create_dir_all(&args.report)
        .with_context(|| format!("creating {}", args.report.display()))?;
    let mut survey = None;
    let map = match (&args.map, args.vision, args.mapper.as_deref()) {
        (Some(m), _, _) => Some(m.clone()),
        (None, true, Some("tello")) => {
            let (m, s) = crate::vision_demo::build_tello_map(
                &args.report.join("map"),
                &crate::vision_demo::SurveyOptions {
                    video: video_options(TELLO_STREAM, &args)?,
                    seed: args.seed,
                    calm: args.calm,
                    bind: IpAddr::V4(args.bind),
                    station: args.station,
                },
            )
            .await?;
            survey = Some(s);
            Some(m)
        }
        (None, true, _) => Some(crate::vision_demo::build_map(&args.report.join("map"))?),
        (None, false, _) => None,
    };
    let mut fleet = sim::FleetOptions {
        drones: args.drones - args.anafi,
        anafi: args.anafi,
        bind: IpAddr::V4(args.bind),
        seed: args.seed,
        ..Default::default()
    };
    if args.calm {
        fleet.dynamics.disturbance = None;
    }
    let mut latency_s = 0.0;
    if args.vision {
        if args.anafi > 0 {
            bail!("--vision flies Tellos only (the Anafi's RTSP stream is not relocalized here)");
        }
        // Side by side across the mapped wall, each letter (upright, along x) centred on the
        // plane the sweep flew.
        let n = args.drones as f64;
        let back_m = swarm::letters::IN_FRONT_M + swarm::letters::DEFAULT_SIZE_M.0 / 2.0;
        fleet.spawns = (0..args.drones)
            .map(|k| {
                geometry::Pose::new(
                    -back_m,
                    (k as f64 - (n - 1.0) / 2.0) * fleet.spacing_m,
                    0.0,
                    0.0,
                )
            })
            .collect();
        let v = video_options(&args.video, &args)?;
        latency_s = args.video_latency_ms.unwrap_or(v.link.latency_ms) / 1000.0;
        fleet.video = Some(v);
    }
    let mut flight_cfg = FlightConfig::default();
    flight_cfg.controller.velocity_feedforward = args.feedforward;
    flight_cfg.controller.predict_latency = args.predict;
    let gains = &mut flight_cfg.controller.gains;
    for (name, set, to) in [
        ("kp", &args.kp, &mut gains.kp),
        ("kd", &args.kd, &mut gains.kd),
    ] {
        match set {
            Some(v) if v.len() == 4 => to.copy_from_slice(v),
            Some(v) => bail!("--{name}: four values x,y,z,yaw, not {}", v.len()),
            None => {}
        }
    }
    // Each controller reads the true pose through a degraded stream: it never sees the truth.
    let rig = harness::rig::SimRig::start(harness::rig::RigOptions {
        fleet,
        station: args.station,
        pose: StreamOptions {
            rate_hz: args.pose_rate_hz,
            noise_m: args.pose_noise_m,
            latency_s: args.pose_latency_ms / 1000.0,
            dropout: args.pose_dropout,
            seed: args.seed,
            ..Default::default()
        },
        flight: flight_cfg,
        vision: args.vision,
    })
    .await?;
    let (fleet, cfg, flight) = (&rig.fleet, &rig.config, rig.flight.clone());
    let vision = match (&map, &rig.feed) {
        (Some(m), Some(feed)) => Some(
            crate::vision_demo::VisionRig::start(
                live::LiveReloc::load(m, None, args.estimator)?,
                Duration::from_secs_f64(latency_s),
                cfg,
                feed,
            )
            .await?,
        ),
        _ => None,
    };
    let pose_source = match &map {
        Some(m) => format!(
            "vision ({}, {:?}, {}, {} link)",
            m.display(),
            args.estimator,
            args.video,
            args.video_link
        ),
        None => "simulator truth + noise".into(),
    };
    let _dashboard = args
        .dashboard
        .start(
            flight.clone(),
            &pose_source,
            args.speed_m_s,
            vision.as_ref().map_or(Vec::new(), |v| v.receivers.clone()),
            vision.as_ref().map_or(Vec::new(), |v| v.stats.clone()),
            vision.as_ref().map_or(Vec::new(), |_| {
                crate::vision_demo::truths(fleet, &flight.ids())
            }),
        )
        .await;
    let specs = cfg
        .names()
        .into_iter()
        .map(|(id, name)| ros::RosDrone {
            id,
            name,
            video: None,
            camera: camera::Camera::tello(),
        })
        .collect();
    let ros = args.ros.start(flight.clone(), specs)?;
    let ids = flight.ids();
    let mut failure: Vec<Option<String>> = vec![None; ids.len()];
    let note = |failure: &mut Vec<Option<String>>,
                results: Vec<(String, Result<(), flight::FlightError>)>,
                step: &str| {
        for (i, (_, r)) in results.into_iter().enumerate() {
            if let (Err(e), None) = (r, &failure[i]) {
                failure[i] = Some(format!("{step}: {e}"));
            }
        }
    };

    // Record the true pose and the reference of every drone at 30 Hz, from take-off to landing.
    let samples = Arc::new(Mutex::new(Vec::<Sample>::new()));
    let recorder = {
        let (flight, samples, ids) = (flight.clone(), samples.clone(), ids.clone());
        let truths: Vec<_> = (0..ids.len())
            .filter_map(|k| fleet.watch_truth(k))
            .collect();
        tokio::spawn(async move {
            let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / 30.0));
            loop {
                tick.tick().await;
                let t_s = flight.clock_s();
                let mut out = samples.lock().unwrap_or_else(|e| e.into_inner());
                for (k, id) in ids.iter().enumerate() {
                    let truth = truths[k].borrow().clone();
                    let r = flight.reference(id);
                    out.push(Sample {
                        t_s,
                        drone: k,
                        on_trajectory: r.is_some_and(|r| r.on_trajectory),
                        reference: r.map(|r| r.target.position_m),
                        flown: Vec3::new(truth.x_m, truth.y_m, truth.z_m),
                        yaw_deg: truth.yaw_rad.to_degrees(),
                    });
                }
            }
        })
    };

    if vision.is_some() {
        println!(
            "demo: {} simulated drones fly {:?} at {} m/s on {pose_source}",
            ids.len(),
            args.letters,
            args.speed_m_s
        );
    } else {
        println!(
            "demo: {} simulated drones fly {:?} at {} m/s \
             (pose noise {} m, {} Hz, latency {} ms, dropout {})",
            ids.len(),
            args.letters,
            args.speed_m_s,
            args.pose_noise_m,
            args.pose_rate_hz,
            args.pose_latency_ms,
            args.pose_dropout
        );
    }
    note(&mut failure, flight.connect(&ids).await, "connect");
    if vision.is_some() {
        let mut started = Vec::new();
        for id in &ids {
            let r = match flight.drone(id) {
                Some(d) => d.start_video().await.map(|_| ()).map_err(Into::into),
                None => Err(flight::FlightError::Unknown(id.clone())),
            };
            started.push((id.clone(), r));
        }
        note(&mut failure, started, "streamon");
    }
    let up: Vec<String> = ids
        .iter()
        .zip(&failure)
        .filter(|(_, f)| f.is_none())
        .map(|(i, _)| i.clone())
        .collect();
    note(&mut failure, flight.takeoff(&up).await, "takeoff");
    println!("took off");

    // One letter per drone, 0.6 m wide and 0.7 m tall, upright in front of where it spawned,
    // its bottom 1 m up.
    let spawned = |id: &str| {
        let k = ids.iter().position(|i| i == id)?;
        fleet.truth(k).map(|t| Vec3::new(t.x_m, t.y_m, 1.0))
    };
    let each: Vec<char> = (0..ids.len()).map(|k| letters[k % letters.len()]).collect();
    let plans = swarm::letters::plan(
        &ids,
        &each,
        swarm::letters::DEFAULT_SIZE_M,
        args.speed_m_s,
        spawned,
    )?;
    let refs: Vec<(char, Vec<Vec3>)> = plans
        .iter()
        .map(|p| (p.letter, p.trajectory.knots().to_vec()))
        .collect();
    let flying: Vec<swarm::letters::LetterPlan> = plans
        .iter()
        .zip(&failure)
        .filter(|(_, f)| f.is_none())
        .map(|(p, _)| p.clone())
        .collect();
    let at_start = swarm::letters::upload_and_go_to_start(&flight, &flying).await;
    let mut noted: Vec<(String, Result<(), flight::FlightError>)> =
        ids.iter().map(|id| (id.clone(), Ok(()))).collect();
    for (id, r) in at_start {
        if let Some(slot) = noted.iter_mut().find(|(i, _)| *i == id) {
            slot.1 = r;
        }
    }
    note(&mut failure, noted, "go to the letter's start");
    tokio::time::sleep(Duration::from_secs(1)).await;
    let ready: Vec<String> = ids
        .iter()
        .zip(&failure)
        .filter(|(_, f)| f.is_none())
        .map(|(i, _)| i.clone())
        .collect();
    println!("flying the letters");
    note(
        &mut failure,
        flight
            .run_trajectories(&ready, Duration::from_millis(500))
            .await,
        "trajectory",
    );
    tokio::time::sleep(Duration::from_secs(1)).await;
    let all: Vec<String> = ids.clone();
    note(&mut failure, flight.land(&all).await, "land");
    println!("landed");
    recorder.abort();
    let scores = vision.as_ref().map(|v| v.score(fleet));

    let samples = samples.lock().unwrap_or_else(|e| e.into_inner()).clone();
    let mut drones = Vec::new();
    let mut series_data = Vec::new();
    for (k, id) in ids.iter().enumerate() {
        let on: Vec<&Sample> = samples
            .iter()
            .filter(|s| s.drone == k && s.on_trajectory)
            .collect();
        let flown: Vec<Vec3> = on.iter().map(|s| s.flown).collect();
        let path = eval::ErrorStats::of(&eval::path_errors(&flown, &refs[k].1));
        let tracking: Vec<f64> = on
            .iter()
            .filter_map(|s| s.reference.map(|r| (r - s.flown).norm()))
            .collect();
        let landed = fleet
            .truth(k)
            .is_some_and(|t| t.flight == sim::FlightPhase::Landed);
        let completed = failure[k].is_none() && landed && !flown.is_empty();
        drones.push(DroneSummary {
            id: id.clone(),
            family: rig.swarm.drones()[k].family().to_string(),
            letter: refs[k].0.to_string(),
            rms_error_m: path.map(|p| p.rms),
            max_error_m: path.map(|p| p.max),
            rms_tracking_error_m: eval::ErrorStats::of(&tracking).map(|t| t.rms),
            samples: flown.len(),
            completed,
            failure: failure[k]
                .clone()
                .or_else(|| (!landed).then(|| "not landed".to_string())),
            vision: scores.as_ref().and_then(|s| s.get(k).cloned()),
        });
        let whole: Vec<Vec3> = samples
            .iter()
            .filter(|s| s.drone == k)
            .map(|s| s.flown)
            .collect();
        series_data.push(Paths {
            label: format!("{id} {}", refs[k].0),
            reference: refs[k].1.clone(),
            whole,
            letter: flown,
        });
    }
    crate::run::finish_ros(ros)?;
    rig.shutdown().await;
    let events: Vec<String> = flight
        .events()
        .iter()
        .map(|e| format!("{:.2} s {}: {}", e.t_s, e.drones.join(","), e.what))
        .collect();
    let summary = Summary {
        drones,
        speed_m_s: args.speed_m_s,
        pose_noise_m: args.pose_noise_m,
        pose_rate_hz: args.pose_rate_hz,
        pose_latency_ms: args.pose_latency_ms,
        pose_dropout: args.pose_dropout,
        control_rate_hz: flight.config().controller.rate_hz,
        velocity_feedforward: args.feedforward,
        pose_source,
        survey,
        predict_latency: args.predict,
        wall_s: wall.elapsed().as_secs_f64(),
        events,
    };
    write_report(&args.report, &summary, &samples, &ids, &refs, &series_data)?;

    println!();
    println!(
        "{:<6} {:<6} {:<6} {:>12} {:>12} {:>16} {:>9}",
        "drone", "family", "letter", "rms_error_m", "max_error_m", "rms_tracking_m", "completed"
    );
    for d in &summary.drones {
        let f = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.4}"));
        println!(
            "{:<6} {:<6} {:<6} {:>12} {:>12} {:>16} {:>9}",
            d.id,
            d.family,
            d.letter,
            f(d.rms_error_m),
            f(d.max_error_m),
            f(d.rms_tracking_error_m),
            d.completed
        );
        if let Some(why) = &d.failure {
            println!("       {why}");
        }
    }
    if summary.drones.iter().any(|d| d.vision.is_some()) {
        println!();
        println!(
            "{:<6} {:>8} {:>6} {:>7} {:>7} {:>10} {:>8} {:>8} {:>9} {:>9} {:>9}",
            "drone",
            "decoded",
            "lost",
            "solved",
            "skipped",
            "localized",
            "share",
            "reloc_hz",
            "ape_cm",
            "max_cm",
            "yaw_deg"
        );
        for d in &summary.drones {
            let Some(v) = &d.vision else { continue };
            let cm = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{:.2}", 100.0 * x));
            println!(
                "{:<6} {:>8} {:>6} {:>7} {:>7} {:>10} {:>7.1}% {:>8.1} {:>9} {:>9} {:>9}",
                d.id,
                v.pictures_decoded,
                v.pictures_lost,
                v.pictures_solved,
                v.pictures_skipped,
                v.localized,
                100.0 * v.localized_share_of_solved,
                v.relocalization_hz,
                cm(v.ape_rmse_m),
                cm(v.ape_max_m),
                v.yaw_rmse_deg
                    .map_or("-".to_string(), |y| format!("{y:.2}"))
            );
        }
    }
    if let Some(s) = &summary.survey {
        let cm = |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{:.2} cm", 100.0 * x));
        println!();
        println!(
            "survey: {} ({:.0} MB): SLAM APE after SE(3) alignment {}, scale error {}, map frame off the room's by {}",
            s.recording.display(),
            s.recorded_mb,
            cm(s.ape_se3_rmse_m),
            s.scale_error
                .map_or("-".to_string(), |e| format!("{:+.2} %", 100.0 * e)),
            cm(s.frame_offset_m)
        );
    }
    for e in &summary.events {
        println!("event: {e}");
    }
    println!(
        "report in {} ({:.1} s)",
        args.report.display(),
        summary.wall_s
    );
    if summary.drones.iter().any(|d| !d.completed) {
        bail!("not every drone completed its letter");
    }
    Ok(())
}

/// A simulated camera streaming `stream` (WIDTHxHEIGHT@FPS) over `--video-link`, seeded.
fn video_options(stream: &str, args: &DemoArgs) -> Result<sim::camera::VideoOptions> {
    let mut v = crate::simulate::parse_video(stream)?;
    if args.video_link == "tello" {
        v.link = sim::camera::VideoLink::tello();
    }
    v.link.seed = args.seed;
    Ok(v)
}

/// One drone's paths for the plots.
struct Paths {
    label: String,
    reference: Vec<Vec3>,
    /// The whole flight.
    whole: Vec<Vec3>,
    /// Only while on the letter's trajectory.
    letter: Vec<Vec3>,
}

fn write_report(
    dir: &std::path::Path,
    summary: &Summary,
    samples: &[Sample],
    ids: &[String],
    refs: &[(char, Vec<Vec3>)],
    series: &[Paths],
) -> Result<()> {
    let write = |name: &str, text: &str| {
        std::fs::write(dir.join(name), text).with_context(|| format!("writing {name}"))
    };
    write("summary.json", &serde_json::to_string_pretty(summary)?)?;
    let mut csv = String::from("t_s,id,letter,on_trajectory,ref_x_m,ref_y_m,ref_z_m,flown_x_m,flown_y_m,flown_z_m,flown_yaw_deg\n");
    for s in samples {
        let (rx, ry, rz) = s
            .reference
            .map_or((String::new(), String::new(), String::new()), |r| {
                (
                    format!("{:.4}", r.x),
                    format!("{:.4}", r.y),
                    format!("{:.4}", r.z),
                )
            });
        let _ = writeln!(
            csv,
            "{:.4},{},{},{},{rx},{ry},{rz},{:.4},{:.4},{:.4},{:.2}",
            s.t_s,
            ids[s.drone],
            refs[s.drone].0,
            s.on_trajectory as u8,
            s.flown.x,
            s.flown.y,
            s.flown.z,
            s.yaw_deg
        );
    }
    write("paths.csv", &csv)?;
    // The whole flight (take-off, the way to the letter, landing) for the 3D view; the letter
    // alone for the front view, as the paper shows it.
    let plot_series: Vec<eval::plot::Series> = series
        .iter()
        .map(|p| eval::plot::Series {
            label: &p.label,
            reference: &p.reference,
            flown: &p.whole,
        })
        .collect();
    let letters: Vec<eval::plot::Series> = series
        .iter()
        .map(|p| eval::plot::Series {
            label: &p.label,
            reference: &p.reference,
            flown: &p.letter,
        })
        .collect();
    write(
        "front_view.svg",
        &eval::plot::front_view(
            "Front view: the letters as flown (reference dashed)",
            &letters,
        ),
    )?;
    // Upright letters are flat lines from above: a top view only where it shows something.
    let top = dir.join("top_view.svg");
    if eval::plot::top_view_shows(&plot_series) {
        write(
            "top_view.svg",
            &eval::plot::top_view("Top view: reference (dashed) and flown paths", &plot_series),
        )?;
    } else if top.exists() {
        std::fs::remove_file(&top)
            .with_context(|| format!("removing the old {}", top.display()))?;
    }
    let mut rows = String::from("id,true_x_m,true_y_m,true_z_m,vision_x_m,vision_y_m,vision_z_m\n");
    for d in &summary.drones {
        for (t, v) in d.vision.iter().flat_map(|v| &v.truth_and_vision) {
            let _ = writeln!(
                rows,
                "{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                d.id, t.x, t.y, t.z, v.x, v.y, v.z
            );
        }
    }
    if summary.drones.iter().any(|d| d.vision.is_some()) {
        write("vision.csv", &rows)?;
    }
    // Vision poses against the truth at their pictures' capture, one panel per drone.
    let seen: Vec<(String, Vec<Vec3>, Vec<Vec3>)> = summary
        .drones
        .iter()
        .filter_map(|d| {
            let v = d.vision.as_ref()?;
            let (t, s) = v.truth_and_vision.iter().copied().unzip();
            Some((format!("{} vision", d.id), t, s))
        })
        .collect();
    let vision_svg = dir.join("vision_view.svg");
    if seen.is_empty() {
        if vision_svg.exists() {
            std::fs::remove_file(&vision_svg)
                .with_context(|| format!("removing the old {}", vision_svg.display()))?;
        }
    } else {
        let panels: Vec<eval::plot::Series> = seen
            .iter()
            .map(|(label, truth, vision)| eval::plot::Series {
                label,
                reference: truth,
                flown: vision,
            })
            .collect();
        write(
            "vision_view.svg",
            &eval::plot::front_view(
                "Front view: vision poses (solid) against the truth at capture (dashed)",
                &panels,
            ),
        )?;
    }
    write(
        "view_3d.svg",
        &eval::plot::view_3d(
            "Letters in 3D: reference (dashed) and flown paths",
            &plot_series,
        ),
    )?;
    Ok(())
}
