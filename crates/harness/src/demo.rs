//! The demo (`airswarm demo`): a simulated swarm flies one letter per drone at once, closed-loop
//! with the paper's PD controller on a degraded true pose, or on each drone's own video
//! relocalized against a map (the paper's loop); the flight is scored against the simulator's
//! truth and written as a report folder (`station::letters::write_report`).

use crate::vision::VisionScore;
use crate::HarnessError;
use flight::pose::StreamOptions;
use flight::FlightConfig;
use geometry::Vec3;
use serde::Serialize;
use std::fmt::Write as _;
use std::net::{IpAddr, Ipv4Addr};
use std::path::PathBuf;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The drones fly on their own video.
#[derive(Debug, Clone)]
pub struct DemoVision {
    /// The prior map, in the room's frame.
    pub map: PathBuf,
    /// Each drone's simulated camera and video link.
    pub video: sim::camera::VideoOptions,
    /// What the station takes as the link's latency when it stamps a pose.
    pub latency: Duration,
    /// How pictures become poses.
    pub estimator: reloc::Estimator,
    /// The pose source as the report names it.
    pub label: String,
    /// Relocalize on workers over ROS 2 (this domain) instead of in this process.
    pub workers: Option<livereloc::DdsSetup>,
}

impl DemoVision {
    /// The drones on `map` with camera `video`, solved by `estimator`; the station takes
    /// `latency_ms` as the link's age (default: the link's mean), and `link` names the link for
    /// the report.
    pub fn new(
        map: &std::path::Path,
        video: sim::camera::VideoOptions,
        latency_ms: Option<f64>,
        estimator: reloc::Estimator,
        link: &str,
    ) -> DemoVision {
        let latency_ms = latency_ms.unwrap_or(video.link.latency_ms);
        let (w, h, fps) = (video.width, video.height, video.fps);
        DemoVision {
            map: map.to_path_buf(),
            video,
            latency: Duration::from_secs_f64(latency_ms / 1000.0),
            estimator,
            label: format!(
                "vision ({}, {estimator:?}, {w}x{h}@{fps}, {link} link)",
                map.display()
            ),
            workers: None,
        }
    }
}

/// What the demo flies.
#[derive(Debug, Clone)]
pub struct DemoOptions {
    /// Simulated drones, the last `anafi` of them Parrot Anafis.
    pub drones: usize,
    /// How many of `drones` are Anafis.
    pub anafi: usize,
    /// Letters handed out to the drones in order.
    pub letters: Vec<char>,
    /// Peak speed along each stroke.
    pub speed_m_s: f64,
    /// How each controller sees its true pose without vision (rate, noise, latency, dropout).
    pub pose: StreamOptions,
    /// The simulator's seed.
    pub seed: u64,
    /// The controller (gains, feedforward, latency prediction).
    pub flight: FlightConfig,
    /// No wind, gusts or sensor noise.
    pub calm: bool,
    /// The first drone's address; drone k is this + k - 1.
    pub bind: Ipv4Addr,
    /// The station's address.
    pub station: IpAddr,
    /// Fly on vision instead of the degraded truth.
    pub vision: Option<DemoVision>,
    /// The report folder.
    pub report: PathBuf,
    /// The dashboard, if served.
    pub dashboard: Option<station::dashboard::DashboardSetup>,
    /// ROS 2 and recording.
    pub ros: station::ros::RosSetup,
}

impl Default for DemoOptions {
    /// `airswarm demo`'s defaults: three Tellos fly N, T and U at 0.3 m/s on the truth seen at
    /// 30 Hz with 1 cm noise and the video path's 170 ms age, from 127.0.1.1 on, in wind.
    fn default() -> Self {
        DemoOptions {
            drones: 3,
            anafi: 0,
            letters: vec!['N', 'T', 'U'],
            speed_m_s: 0.3,
            pose: StreamOptions {
                latency_s: 0.17,
                ..StreamOptions::default()
            },
            seed: 0,
            flight: FlightConfig::default(),
            calm: false,
            bind: Ipv4Addr::new(127, 0, 1, 1),
            station: IpAddr::from([127, 0, 0, 1]),
            vision: None,
            report: PathBuf::from("report"),
            dashboard: None,
            ros: station::ros::RosSetup::default(),
        }
    }
}

/// One drone's letter in the report.
#[derive(Serialize)]
pub struct DroneSummary {
    /// The drone.
    pub id: String,
    /// Its family (`tello`, `anafi`).
    pub family: String,
    /// Its letter.
    pub letter: String,
    /// Flown path against the reference path: distance of each flown point to the letter.
    pub rms_error_m: Option<f64>,
    /// The largest such distance.
    pub max_error_m: Option<f64>,
    /// Flown position against the reference position at the same instant.
    pub rms_tracking_error_m: Option<f64>,
    /// Observations on the letter.
    pub samples: usize,
    /// Flew its letter and landed.
    pub completed: bool,
    /// The first step that failed, or `not landed`.
    pub failure: Option<String>,
    /// With vision: the pictures, the relocalization and its error against the truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vision: Option<VisionScore>,
}

/// The demo's `summary.json`.
#[derive(Serialize)]
pub struct DemoSummary {
    /// Every drone's letter.
    pub drones: Vec<DroneSummary>,
    /// Peak speed along each stroke.
    pub speed_m_s: f64,
    /// The degraded truth's noise (per axis), rate, latency and dropout (unused on vision).
    pub pose_noise_m: f64,
    /// Poses per second.
    pub pose_rate_hz: f64,
    /// Pose age when delivered.
    pub pose_latency_ms: f64,
    /// Share of poses never delivered.
    pub pose_dropout: f64,
    /// The control loop's rate.
    pub control_rate_hz: f64,
    /// The reference feedforward gain.
    pub velocity_feedforward: f64,
    /// `simulator truth + noise`, or `vision (MAP, ESTIMATOR, VIDEO, LINK)`.
    pub pose_source: String,
    /// The survey flight and the SLAM over its recording, when the map was made so.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub survey: Option<serde_json::Value>,
    /// Whether poses were carried forward to now before use.
    pub predict_latency: bool,
    /// Wall time of the whole demo.
    pub wall_s: f64,
    /// The flight's events (failsafes, refusals).
    pub events: Vec<String>,
    /// The relocalization workers, when the drones were relocalized on them.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub workers: Option<livereloc::dispatch::DispatchStatus>,
}

/// Flies the demo, writes its report into `o.report` and returns its summary (with `survey`
/// as given). Progress is said through `say`.
pub async fn run(
    o: &DemoOptions,
    survey: Option<serde_json::Value>,
    say: &mut dyn FnMut(String),
) -> Result<DemoSummary, HarnessError> {
    let wall = Instant::now();
    if o.drones == 0 {
        return Err(HarnessError::Options("need at least one drone".into()));
    }
    if o.anafi > o.drones {
        return Err(HarnessError::Options(format!(
            "{} Anafis of {} drones: the Anafis are counted among the drones",
            o.anafi, o.drones
        )));
    }
    let mut fleet = sim::FleetOptions {
        drones: o.drones - o.anafi,
        anafi: o.anafi,
        bind: IpAddr::V4(o.bind),
        seed: o.seed,
        ..Default::default()
    };
    if o.calm {
        fleet.dynamics.disturbance = None;
    }
    if let Some(v) = &o.vision {
        if o.anafi > 0 {
            return Err(HarnessError::Options(
                "vision flies Tellos only (the Anafi's RTSP stream is not relocalized here)".into(),
            ));
        }
        // Side by side across the mapped wall, each letter (upright, along x) centred on the
        // plane the sweep flew.
        let n = o.drones as f64;
        let back_m = swarm::letters::IN_FRONT_M + swarm::letters::DEFAULT_SIZE_M.0 / 2.0;
        fleet.spawns = (0..o.drones)
            .map(|k| {
                geometry::Pose::new(
                    -back_m,
                    (k as f64 - (n - 1.0) / 2.0) * fleet.spacing_m,
                    0.0,
                    0.0,
                )
            })
            .collect();
        fleet.video = Some(v.video);
    }
    // Each controller reads the true pose through a degraded stream: it never sees the truth.
    let rig = crate::rig::SimRig::start(crate::rig::RigOptions {
        fleet,
        station: o.station,
        pose: o.pose.clone(),
        flight: o.flight.clone(),
        vision: o.vision.is_some(),
    })
    .await?;
    let (fleet, cfg, flight) = (&rig.fleet, &rig.config, rig.flight.clone());
    let vision = match (&o.vision, &rig.feed) {
        (Some(v), Some(feed)) => Some(match &v.workers {
            None => {
                let live = livereloc::LiveReloc::load(&v.map, None, v.estimator)
                    .map_err(station::StationError::from)?
                    .with_latency(v.latency);
                let decoding = video::receiver::Decoding::Here;
                let receivers = station::vision::open_receivers(cfg, decoding).await?;
                station::vision::VisionRig::start(&live, &receivers, feed, true)
            }
            Some(dds) => {
                let mut o = livereloc::dispatch::DispatchOptions::for_map_file(&v.map, dds.clone())
                    .map_err(station::StationError::from)?;
                o.latency = v.latency;
                let decoding = video::receiver::Decoding::Relay;
                let receivers = station::vision::open_receivers(cfg, decoding).await?;
                say(format!(
                    "relaying {} drones' video to relocalization workers on ROS 2 {}",
                    receivers.len(),
                    dds.domain.describe()
                ));
                station::vision::VisionRig::remote(&receivers, feed, true, o)?
            }
        }),
        _ => None,
    };
    let pose_source = match &o.vision {
        Some(v) => v.label.clone(),
        None => "simulator truth + noise".into(),
    };
    let truths = crate::vision::truths(fleet, &flight.ids());
    let _dashboard = match &o.dashboard {
        Some(setup) => {
            let views = station::dashboard::DashboardViews {
                pose_source: pose_source.clone(),
                speed_m_s: o.speed_m_s,
                video: vision.as_ref().map_or(Vec::new(), |v| v.receivers.clone()),
                pose_stats: vision.as_ref().map_or(Vec::new(), |v| v.stats.clone()),
                workers: vision.as_ref().and_then(|v| v.worker_rows()),
                truth: if vision.is_some() {
                    truths.clone()
                } else {
                    Vec::new()
                },
            };
            station::dashboard::serve(setup, flight.clone(), views, say).await
        }
        None => None,
    };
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
    let ros = station::ros::RosSession::start(&o.ros, flight.clone(), specs, say)?;
    let ids = flight.ids();
    let p = &o.pose;
    say(if vision.is_some() {
        format!(
            "demo: {} simulated drones fly {:?} at {} m/s on {pose_source}",
            ids.len(),
            o.letters.iter().collect::<String>(),
            o.speed_m_s
        )
    } else {
        format!(
            "demo: {} simulated drones fly {:?} at {} m/s \
             (pose noise {} m, {} Hz, latency {} ms, dropout {})",
            ids.len(),
            o.letters.iter().collect::<String>(),
            o.speed_m_s,
            p.noise_m,
            p.rate_hz,
            p.latency_s * 1000.0,
            p.dropout
        )
    });
    // One letter per drone, upright in front of where it spawned, its bottom 1 m up; the
    // flight is observed through the simulator's truth.
    let spawned = |id: &str| {
        let k = ids.iter().position(|i| i == id)?;
        fleet.truth(k).map(|t| Vec3::new(t.x_m, t.y_m, 1.0))
    };
    let observers: Vec<Arc<dyn control::PoseSource>> =
        truths.iter().map(|(_, t)| t.clone()).collect();
    let plan = station::letters::LetterFlight {
        letters: o.letters.clone(),
        speed_m_s: o.speed_m_s,
        streamon: vision.is_some(),
    };
    let flown = station::letters::fly(&flight, &plan, spawned, observers, say).await?;
    let scores = vision.as_ref().map(|v| crate::vision::score(v, fleet));
    let workers = vision.as_ref().and_then(|v| v.workers());
    if let Some(w) = &workers {
        w.lines().into_iter().for_each(&mut *say);
    }
    let mut drones = Vec::new();
    for (k, id) in ids.iter().enumerate() {
        let s = flown.score(k);
        let landed = fleet
            .truth(k)
            .is_some_and(|t| t.flight == sim::FlightPhase::Landed);
        let failure = flown.failure[k].clone();
        drones.push(DroneSummary {
            id: id.clone(),
            family: rig.swarm.drones()[k].family().to_string(),
            letter: flown.refs[k].0.to_string(),
            rms_error_m: s.path.map(|p| p.rms),
            max_error_m: s.path.map(|p| p.max),
            rms_tracking_error_m: s.rms_tracking_error_m,
            samples: s.flown.len(),
            completed: failure.is_none() && landed && !s.flown.is_empty(),
            failure: failure.or_else(|| (!landed).then(|| "not landed".to_string())),
            vision: scores.as_ref().and_then(|s| s.get(k).cloned()),
        });
    }
    if let Some(ros) = ros {
        ros.finish(say)?;
    }
    drop(vision);
    rig.shutdown().await;
    let events: Vec<String> = flight
        .events()
        .iter()
        .map(|e| format!("{:.2} s {}: {}", e.t_s, e.drones.join(","), e.what))
        .collect();
    let summary = DemoSummary {
        drones,
        speed_m_s: o.speed_m_s,
        pose_noise_m: p.noise_m,
        pose_rate_hz: p.rate_hz,
        pose_latency_ms: p.latency_s * 1000.0,
        pose_dropout: p.dropout,
        control_rate_hz: flight.config().controller.rate_hz,
        velocity_feedforward: flight.config().controller.velocity_feedforward,
        pose_source,
        survey,
        predict_latency: flight.config().controller.predict_latency,
        wall_s: wall.elapsed().as_secs_f64(),
        events,
        workers,
    };
    let vision_pairs: Vec<(String, Vec<(Vec3, Vec3)>)> = summary
        .drones
        .iter()
        .filter_map(|d| Some((d.id.clone(), d.vision.as_ref()?.truth_and_vision.clone())))
        .collect();
    let json = serde_json::to_string_pretty(&summary)
        .map_err(|e| HarnessError::Options(format!("summary.json: {e}")))?;
    station::letters::write_report(&station::letters::Report {
        dir: &o.report,
        summary_json: &json,
        flown: &flown,
        vision: &vision_pairs,
    })?;
    Ok(summary)
}

/// The letters table, the vision table and the survey's line.
impl DemoSummary {
    /// The letters table, the vision table and the survey's line, then the events.
    pub fn tables(&self) -> String {
        let summary = self;
        let mut out = String::new();
        macro_rules! println {
            () => {
                out.push('\n');
            };
            ($($t:tt)*) => {
                let _ = writeln!(out, $($t)*);
            };
        }
        println!();
        println!(
            "{:<6} {:<6} {:<6} {:>12} {:>12} {:>16} {:>9}",
            "drone",
            "family",
            "letter",
            "rms_error_m",
            "max_error_m",
            "rms_tracking_m",
            "completed"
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
                let cm =
                    |x: Option<f64>| x.map_or("-".to_string(), |x| format!("{:.2}", 100.0 * x));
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
            let cm = |k: &str| {
                s[k].as_f64()
                    .map_or("-".to_string(), |x| format!("{:.2} cm", 100.0 * x))
            };
            println!();
            println!(
            "survey: {} ({:.0} MB): SLAM APE after SE(3) alignment {}, scale error {}, map frame off the room's by {}",
            s["recording"].as_str().unwrap_or("-"),
            s["recorded_mb"].as_f64().unwrap_or(0.0),
            cm("ape_se3_rmse_m"),
            s["scale_error"]
                .as_f64()
                .map_or("-".to_string(), |e| format!("{:+.2} %", 100.0 * e)),
            cm("frame_offset_m")
        );
        }
        for e in &summary.events {
            println!("event: {e}");
        }
        out
    }
}
