//! `airswarm encircle`: the paper's case study. Pursuers that know only their own pose and a
//! noisy range to a non-cooperative drone estimate it and circle it, evenly spaced.
//!
//! By default every drone, the target included, is a simulated Tello flown over real UDP
//! through the driver, in real time. `--lockstep` flies the same drone model in virtual time
//! (faster than real time and exactly repeatable), and with `--seeds N` sweeps N seeds and prints
//! one row per run. Either way the report folder gets `summary.json`, `paths.csv`,
//! `top_view.svg` (all paths), `circle_view.svg` (the pursuers seen from the target, against the
//! circle) and `errors.svg` (errors over time).

use anyhow::{bail, Context, Result};
use clap::Args;
use encircle::target::Behaviour;
use encircle::{Outcome, Scenario};
use geometry::Vec3;
use harness::encircle_lockstep::LockstepWorld;
use serde::Serialize;
use std::fmt::Write as _;
use std::net::{IpAddr, Ipv4Addr};
use std::path::{Path, PathBuf};
use std::time::Instant;

#[derive(Args, Debug, Clone)]
pub struct EncircleArgs {
    #[arg(long, default_value_t = 2)]
    pub pursuers: usize,
    /// hover, walk or evader.
    #[arg(long, default_value = "evader")]
    pub target: Behaviour,
    /// Seconds of encirclement after take-off.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    #[arg(long, default_value = "report/encircle")]
    pub report: PathBuf,
    /// Virtual time instead of UDP in real time.
    #[arg(long)]
    pub lockstep: bool,
    /// With --lockstep: run this many seeds from --seed on and print a table.
    #[arg(long, default_value_t = 1)]
    pub seeds: u64,
    #[arg(long, default_value_t = 20.0)]
    pub range_rate_hz: f64,
    #[arg(long, default_value_t = 0.05)]
    pub range_noise_m: f64,
    /// Fraction of range samples lost.
    #[arg(long, default_value_t = 0.0)]
    pub dropout: f64,
    /// A range bias, simulated and known to the estimator (a calibrated antenna delay).
    #[arg(long, default_value_t = 0.0)]
    pub range_bias_m: f64,
    #[arg(long, default_value_t = 1.2)]
    pub radius_m: f64,
    #[arg(long, default_value_t = 0.4)]
    pub angular_speed_rad_s: f64,
    /// No pursuer may come closer to the target.
    #[arg(long, default_value_t = 0.5)]
    pub safe_distance_m: f64,
    /// First drone's address (UDP mode); drone k is this + k - 1, the target last.
    #[arg(long, default_value = "127.0.2.1")]
    pub bind: Ipv4Addr,
    /// Station address the driver binds.
    #[arg(long, default_value = "127.0.0.1")]
    pub station: IpAddr,
    /// No wind, gusts or sensor noise (the identified response stays).
    #[arg(long)]
    pub calm: bool,
    /// The drone the case study was first tuned on: one 0.25 s lag, no dead time, no wind;
    /// the controller designed for it (for comparison).
    #[arg(long, conflicts_with = "calm")]
    pub ideal: bool,
    /// The pursuers fly on poses relocalized from their own simulated video (over the Tello's
    /// video link) against a map of the room made by the SLAM (UDP only); the target is seen
    /// only through the ranges.
    #[arg(long, conflicts_with_all = ["lockstep", "ideal"])]
    pub vision: bool,
    /// With --vision: the prior map (default: a stereo circle round the room mapped by the
    /// SLAM into REPORT/map).
    #[arg(long, requires = "vision")]
    pub map: Option<PathBuf>,
    /// With --vision: the pursuers' cameras, WIDTHxHEIGHT@FPS.
    #[arg(long, default_value = "480x360@15", requires = "vision")]
    pub video: String,
}

/// The vision path's age when a pose reaches the controller: the Tello link's mean latency
/// (174 ms) and the decoding and solving after it.
const VISION_POSE_AGE_S: f64 = 0.22;

/// How far above the highest mapped camera the pursuers may fly on vision: room for their
/// circle (0.3 m above the target, +-0.25 m) around a target at the height the room was mapped.
const VISION_CEILING_M: f64 = 0.6;

impl EncircleArgs {
    fn scenario(&self, seed: u64) -> Scenario {
        let mut sc = Scenario {
            pursuers: self.pursuers,
            duration_s: self.duration,
            seed,
            ..if self.ideal {
                Scenario::ideal()
            } else {
                Scenario::default()
            }
        };
        sc.target.behaviour = self.target;
        sc.range.rate_hz = self.range_rate_hz;
        sc.range.noise_m = self.range_noise_m;
        sc.range.dropout = self.dropout;
        sc.range.bias_m = self.range_bias_m;
        sc.estimator.range_noise_m = self.range_noise_m;
        sc.estimator.range_bias_m = self.range_bias_m;
        if self.vision {
            // The gains are designed for poses that old.
            sc.encircle = encircle::controller::EncircleConfig::designed_for(
                identify::Response::tello(),
                VISION_POSE_AGE_S,
                sc.control_rate_hz,
            );
        }
        sc.wind = sc.wind && !self.calm;
        sc.encircle.radius_m = self.radius_m;
        sc.encircle.angular_speed_rad_s = self.angular_speed_rad_s;
        sc.encircle.safe_distance_m = self.safe_distance_m;
        sc
    }
}

fn progress_bar(duration_s: f64) -> indicatif::ProgressBar {
    let bar = indicatif::ProgressBar::new(duration_s.ceil() as u64).with_message("encircling (s)");
    if let Ok(style) = indicatif::ProgressStyle::with_template("{msg} {bar:40} {pos}/{len}") {
        bar.set_style(style);
    }
    bar
}

#[derive(Serialize)]
struct Summary<'a> {
    mode: &'a str,
    scenario: &'a Scenario,
    #[serde(flatten)]
    scores: &'a encircle::metrics::Scores,
    ranges_taken: u64,
    ranges_dropped: u64,
    ranges_down_weighted: u64,
    maneuvers_detected: u64,
    mirror_flips: u64,
    target_lost: u64,
    rc_send_errors: u64,
    events: &'a [String],
    /// Each pursuer's vision figures (with --vision): pictures, fixes, APE against the truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    vision: Option<&'a [harness::vision::VisionScore]>,
    wall_s: f64,
}

/// The pursuers on their own relocalized video: the map (made or given), the fleet streaming
/// over the Tello's link, one relocalizer per pursuer; prints and returns their vision figures.
async fn fly_on_vision(
    args: &EncircleArgs,
    sc: &mut Scenario,
) -> Result<((Outcome, u64), Vec<harness::vision::VisionScore>)> {
    let map = match &args.map {
        Some(m) => m.clone(),
        None => harness::maps::build_room_map(&args.report.join("map"), &crate::slam::Bar::new())?,
    };
    // Relocalization holds where the map's cameras looked from: a circle lifted far above them
    // by an estimate's height error gets worse fixes, which lift the estimate further. The
    // room's ceiling for the pursuers is the highest mapped camera plus VISION_CEILING_M.
    let live = station::live::LiveReloc::load(&map, None, reloc::Estimator::Tracking)?;
    let top_m = live
        .map()
        .keyframes
        .iter()
        .map(|k| k.world_from_camera.translation_m[2])
        .fold(f64::MIN, f64::max);
    if top_m.is_finite() {
        sc.room.max_m[2] = sc.room.max_m[2].min(top_m + VISION_CEILING_M);
        println!(
            "vision: the map's cameras reach {top_m:.2} m; the pursuers stay under {:.2} m",
            sc.room.max_m[2]
        );
    }
    let mut video = crate::simulate::parse_video(&args.video)?;
    video.link = sim::camera::VideoLink::tello();
    video.link.seed = sc.seed;
    let latency = std::time::Duration::from_secs_f64(video.link.latency_ms / 1000.0);
    let mut run =
        harness::encircle_udp::UdpEncirclement::start(sc, args.bind, args.station, Some(video))
            .await?;
    let feed = run.feed().context("the fleet streams no video")?;
    let live = live.with_latency(latency);
    let receivers = station::vision::open_receivers(run.config()).await?;
    let rig = station::vision::VisionRig::start(&live, &receivers, feed, true);
    let bar = progress_bar(sc.duration_s);
    let shown = bar.clone();
    let duration_s = sc.duration_s;
    let flown = run
        .fly(sc, move |f| shown.set_position((f * duration_s) as u64))
        .await;
    bar.finish_and_clear();
    let scores: Vec<_> = harness::vision::score(&rig, run.fleet())
        .into_iter()
        .take(sc.pursuers)
        .collect();
    run.finish().await;
    let mut rows = String::from("id,true_x_m,true_y_m,true_z_m,vision_x_m,vision_y_m,vision_z_m\n");
    for v in &scores {
        for (t, p) in &v.truth_and_vision {
            let _ = writeln!(
                rows,
                "{},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                v.id, t.x, t.y, t.z, p.x, p.y, p.z
            );
        }
    }
    let csv = args.report.join("vision.csv");
    std::fs::write(&csv, rows).with_context(|| format!("writing {}", csv.display()))?;
    println!("\npursuer  decoded  localized  reloc_hz  ape_cm  max_cm");
    for v in &scores {
        println!(
            "{:<8} {:>8} {:>10} {:>9.1} {:>7} {:>7}",
            v.id,
            v.pictures_decoded,
            v.localized,
            v.relocalization_hz,
            v.ape_rmse_m
                .map_or("-".into(), |a| format!("{:.2}", 100.0 * a)),
            v.ape_max_m
                .map_or("-".into(), |a| format!("{:.2}", 100.0 * a)),
        );
    }
    Ok((flown?, scores))
}

pub async fn run(args: EncircleArgs) -> Result<()> {
    let wall = Instant::now();
    if args.seeds > 1 && !args.lockstep {
        bail!(
            "--seeds needs --lockstep: a sweep in real time would take {} minutes",
            (args.seeds as f64 * args.duration / 60.0).ceil()
        );
    }
    std::fs::create_dir_all(&args.report)
        .with_context(|| format!("creating {}", args.report.display()))?;
    let sc = args.scenario(args.seed);
    sc.validate()?;
    let mode = if args.lockstep {
        "lockstep simulator (virtual time)"
    } else if args.vision {
        "UDP simulator (real time), pursuers on vision"
    } else {
        "UDP simulator (real time)"
    };
    println!(
        "encircle: {} pursuers, target {:?}, {} s, \
         ranges at {} Hz with {} m noise and {} dropout; {mode}",
        sc.pursuers,
        args.target,
        sc.duration_s,
        sc.range.rate_hz,
        sc.range.noise_m,
        sc.range.dropout
    );
    let mut vision = None;
    let mut sc = sc;
    let (outcome, send_errors) = if args.lockstep {
        let mut world = LockstepWorld::new(&sc)?;
        (encircle::run(&mut world, &sc, &mut |_| {}), 0)
    } else if args.vision {
        let (r, v) = fly_on_vision(&args, &mut sc).await?;
        vision = Some(v);
        r
    } else {
        {
            let bar = progress_bar(sc.duration_s);
            let shown = bar.clone();
            let duration_s = sc.duration_s;
            let r = harness::encircle_udp::fly_over_udp(&sc, args.bind, args.station, move |f| {
                shown.set_position((f * duration_s) as u64)
            })
            .await?;
            bar.finish_and_clear();
            r
        }
    };
    let summary = Summary {
        mode,
        scenario: &sc,
        scores: &outcome.scores,
        ranges_taken: outcome.ranges_taken,
        ranges_dropped: outcome.ranges_dropped,
        ranges_down_weighted: outcome.ranges_capped,
        maneuvers_detected: outcome.maneuvers,
        mirror_flips: outcome.mirror_flips,
        target_lost: outcome.losses,
        rc_send_errors: send_errors,
        events: &outcome.events,
        vision: vision.as_deref(),
        wall_s: wall.elapsed().as_secs_f64(),
    };
    write_report(&args.report, &summary, &outcome)?;
    print_table(&[(args.seed, &outcome)]);
    for e in &outcome.events {
        println!("event: {e}");
    }
    let never = summary.scores.time_to_encircle_s.is_none();
    if args.seeds > 1 {
        let mut runs = vec![(args.seed, outcome)];
        let bar = progress_bar(args.seeds as f64);
        for seed in args.seed + 1..args.seed + args.seeds {
            let sc = args.scenario(seed);
            let mut world = LockstepWorld::new(&sc)?;
            runs.push((seed, encircle::run(&mut world, &sc, &mut |_| {})));
            bar.inc(1);
        }
        bar.finish_and_clear();
        println!();
        let rows: Vec<(u64, &Outcome)> = runs.iter().map(|(s, o)| (*s, o)).collect();
        print_table(&rows);
        let scores: Vec<(u64, &encircle::metrics::Scores)> =
            runs.iter().map(|(s, o)| (*s, &o.scores)).collect();
        std::fs::write(
            args.report.join("sweep.json"),
            serde_json::to_string_pretty(&scores)?,
        )
        .context("writing sweep.json")?;
    }
    println!(
        "report in {} ({:.1} s)",
        args.report.display(),
        wall.elapsed().as_secs_f64()
    );
    if never {
        bail!("the pursuers never encircled the target");
    }
    Ok(())
}

fn print_table(rows: &[(u64, &Outcome)]) {
    let f = |v: Option<f64>, k: f64| v.map_or("-".to_string(), |v| format!("{:.1}", v * k));
    println!(
        "{:>5} {:>10} {:>9} {:>10} {:>9} {:>7} {:>12} {:>10}",
        "seed",
        "encircle_s",
        "est_cm",
        "radius_cm",
        "phase_deg",
        "dashes",
        "reencircle_s",
        "min_dist_m"
    );
    for (seed, o) in rows {
        let s = &o.scores;
        let re = match (s.dashes.is_empty(), s.max_reencircle_s) {
            (true, _) => "-".to_string(),
            (false, Some(r)) => format!("{r:.1}"),
            (false, None) => "not all".to_string(),
        };
        println!(
            "{seed:>5} {:>10} {:>9} {:>10} {:>9} {:>7} {:>12} {:>10.2}",
            f(s.time_to_encircle_s, 1.0),
            f(s.steady.estimation_error_rms_m, 100.0),
            f(s.steady.radius_error_rms_m, 100.0),
            f(s.steady.phase_error_rms_deg, 1.0),
            s.dashes.len(),
            re,
            s.min_distance_to_target_m
        );
    }
}

fn write_report(dir: &Path, summary: &Summary, o: &Outcome) -> Result<()> {
    let write = |name: &str, text: &str| {
        std::fs::write(dir.join(name), text).with_context(|| format!("writing {name}"))
    };
    write("summary.json", &serde_json::to_string_pretty(summary)?)?;
    let n = summary.scenario.pursuers;
    let mut csv = String::from(
        "t_s,target_x_m,target_y_m,target_z_m,estimate_x_m,estimate_y_m,estimate_z_m,radius_m",
    );
    for k in 1..=n {
        let _ = write!(csv, ",p{k}_x_m,p{k}_y_m,p{k}_z_m");
    }
    csv.push('\n');
    for s in &o.samples {
        let e = s.estimate_m.map_or(",,".to_string(), |e| {
            format!("{:.4},{:.4},{:.4}", e.x, e.y, e.z)
        });
        let _ = write!(
            csv,
            "{:.3},{:.4},{:.4},{:.4},{e},{:.3}",
            s.t_s, s.target_m.x, s.target_m.y, s.target_m.z, s.radius_m
        );
        for p in &s.pursuers_m {
            let _ = write!(csv, ",{:.4},{:.4},{:.4}", p.x, p.y, p.z);
        }
        csv.push('\n');
    }
    write("paths.csv", &csv)?;

    let xy = |f: &dyn Fn(&encircle::metrics::Sample) -> Option<Vec3>| -> Vec<(f64, f64)> {
        o.samples
            .iter()
            .filter_map(|s| f(s).map(|p| (p.x, p.y)))
            .collect()
    };
    let target = xy(&|s| Some(s.target_m));
    let estimate = xy(&|s| s.estimate_m);
    let pursuers: Vec<Vec<(f64, f64)>> = (0..n)
        .map(|k| xy(&|s| s.pursuers_m.get(k).copied()))
        .collect();
    let labels: Vec<String> = (1..=n).map(|k| format!("pursuer {k}")).collect();
    let mut lines = vec![
        eval::plot::Line {
            label: "target",
            points: &target,
            dashed: false,
        },
        eval::plot::Line {
            label: "estimate",
            points: &estimate,
            dashed: true,
        },
    ];
    for (k, p) in pursuers.iter().enumerate() {
        lines.push(eval::plot::Line {
            label: &labels[k],
            points: p,
            dashed: false,
        });
    }
    write(
        "top_view.svg",
        &eval::plot::lines(
            "Encirclement, top view (m)",
            ("x (m)", "y (m)"),
            &lines,
            true,
        ),
    )?;

    // The paper's view of it: each pursuer seen from the true target (x, y relative to it),
    // from the first encirclement on, against the circle asked for.
    let desired = summary.scenario.encircle.radius_m;
    let from_s = summary.scores.time_to_encircle_s.unwrap_or(f64::INFINITY);
    let relative: Vec<Vec<(f64, f64)>> = (0..n)
        .map(|k| {
            o.samples
                .iter()
                .filter(|s| s.t_s >= from_s)
                .filter_map(|s| {
                    let p = s.pursuers_m.get(k)?;
                    Some((p.x - s.target_m.x, p.y - s.target_m.y))
                })
                .collect()
        })
        .collect();
    let circle: Vec<(f64, f64)> = (0..=120)
        .map(|k| {
            let a = k as f64 / 120.0 * std::f64::consts::TAU;
            (desired * a.cos(), desired * a.sin())
        })
        .collect();
    let mut lines = vec![eval::plot::Line {
        label: "radius asked for",
        points: &circle,
        dashed: true,
    }];
    for (k, p) in relative.iter().enumerate() {
        lines.push(eval::plot::Line {
            label: &labels[k],
            points: p,
            dashed: false,
        });
    }
    write(
        "circle_view.svg",
        &eval::plot::lines(
            "Pursuers around the target, from the first encirclement (m)",
            ("x from the target (m)", "y from the target (m)"),
            &lines,
            true,
        ),
    )?;

    let series = |f: &dyn Fn(&encircle::metrics::Errors) -> Option<f64>| -> Vec<(f64, f64)> {
        o.samples
            .iter()
            .filter_map(|s| f(&encircle::metrics::errors(s, desired)).map(|v| (s.t_s, v)))
            .collect()
    };
    let est = series(&|e| e.estimate_m);
    let radius = series(&|e| Some(e.radius_m));
    let phase = series(&|e| Some(e.phase_deg / 100.0));
    let dashes: Vec<(f64, f64)> = o
        .dashes
        .iter()
        .flat_map(|d| {
            [
                (d.start_s, 0.0),
                (d.start_s, 1.0),
                (d.end_s, 1.0),
                (d.end_s, 0.0),
            ]
        })
        .collect();
    let lines = [
        eval::plot::Line {
            label: "estimation error (m)",
            points: &est,
            dashed: false,
        },
        eval::plot::Line {
            label: "radius error RMS (m)",
            points: &radius,
            dashed: false,
        },
        eval::plot::Line {
            label: "phase error RMS (100 deg)",
            points: &phase,
            dashed: false,
        },
        eval::plot::Line {
            label: "dashes",
            points: &dashes,
            dashed: true,
        },
    ];
    write(
        "errors.svg",
        &eval::plot::lines(
            "Errors over time (from true poses)",
            ("t (s)", "error"),
            &lines,
            false,
        ),
    )?;
    Ok(())
}
