//! The encirclement case study's report (`airswarm encircle`): its summary, the paths and the
//! plots (the top view, the pursuers seen from the target against the circle as the paper shows
//! it, the errors over time), the table of seeds; and the pursuers flown on their own
//! relocalized video.

use crate::shim::{Context, Result};
use crate::HarnessError;
use encircle::{Outcome, Scenario};
use geometry::Vec3;
use serde::Serialize;
use std::fmt::Write as _;
use std::net::{IpAddr, Ipv4Addr};
use std::path::{Path, PathBuf};

/// The vision path's age when a pose reaches the controller: the Tello link's mean latency
/// (174 ms) and the decoding and solving after it; the gains on vision are designed for it.
pub const VISION_POSE_AGE_S: f64 = 0.22;
/// How far above the highest mapped camera the pursuers may fly on vision: room for their
/// circle (0.3 m above the target, +-0.25 m) around a target at the height the room was mapped.
pub const VISION_CEILING_M: f64 = 0.6;

/// The encirclement's `summary.json`.
#[derive(Serialize)]
pub struct EncircleSummary<'a> {
    /// How it was flown.
    pub mode: &'a str,
    /// The scenario flown.
    pub scenario: &'a Scenario,
    /// The scores (estimate, radius, phase, closest approach).
    #[serde(flatten)]
    pub scores: &'a encircle::metrics::Scores,
    /// Ranges measured.
    pub ranges_taken: u64,
    /// Ranges lost.
    pub ranges_dropped: u64,
    /// Ranges the estimator trusted less (far from its prediction).
    pub ranges_down_weighted: u64,
    /// Target manoeuvres the estimator detected.
    pub maneuvers_detected: u64,
    /// Mirror solutions the estimator flipped out of.
    pub mirror_flips: u64,
    /// Times the target estimate was lost.
    pub target_lost: u64,
    /// Stick commands that could not be sent.
    pub rc_send_errors: u64,
    /// What happened, in order.
    pub events: &'a [String],
    /// Each pursuer's vision figures (with --vision): pictures, fixes, APE against the truth.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub vision: Option<&'a [crate::vision::VisionScore]>,
    /// Wall time.
    pub wall_s: f64,
}

impl<'a> EncircleSummary<'a> {
    /// The summary of `outcome`, flown as `mode` in `scenario`.
    pub fn new(
        mode: &'a str,
        scenario: &'a Scenario,
        outcome: &'a Outcome,
        rc_send_errors: u64,
        vision: Option<&'a [crate::vision::VisionScore]>,
        wall_s: f64,
    ) -> EncircleSummary<'a> {
        EncircleSummary {
            mode,
            scenario,
            scores: &outcome.scores,
            ranges_taken: outcome.ranges_taken,
            ranges_dropped: outcome.ranges_dropped,
            ranges_down_weighted: outcome.ranges_capped,
            maneuvers_detected: outcome.maneuvers,
            mirror_flips: outcome.mirror_flips,
            target_lost: outcome.losses,
            rc_send_errors,
            events: &outcome.events,
            vision,
            wall_s,
        }
    }
}

/// Writes a sweep's scores per seed as `sweep.json` into `dir`.
pub fn write_sweep(dir: &Path, runs: &[(u64, Outcome)]) -> Result<()> {
    let scores: Vec<(u64, &encircle::metrics::Scores)> =
        runs.iter().map(|(s, o)| (*s, &o.scores)).collect();
    let json = serde_json::to_string_pretty(&scores).context("the sweep")?;
    std::fs::write(dir.join("sweep.json"), json).context("writing sweep.json")
}

/// How the case study is flown.
pub enum EncircleFlight<'a> {
    /// In the simulator's virtual time: faster than real time and exactly repeatable.
    Lockstep,
    /// Over UDP through the driver, in real time; drone k binds `bind` + k - 1.
    Udp {
        /// The first drone's address.
        bind: Ipv4Addr,
        /// The station's address.
        station: IpAddr,
    },
    /// Over UDP, the pursuers on their own relocalized video.
    Vision(VisionFlight<'a>),
}

impl EncircleFlight<'_> {
    /// How it is flown, in words, for the report.
    pub fn mode(&self) -> &'static str {
        match self {
            EncircleFlight::Lockstep => "lockstep simulator (virtual time)",
            EncircleFlight::Udp { .. } => "UDP simulator (real time)",
            EncircleFlight::Vision(_) => "UDP simulator (real time), pursuers on vision",
        }
    }
}

/// What a flight of the case study gave.
pub struct Flown {
    /// The outcome and its scores.
    pub outcome: Outcome,
    /// Stick commands that could not be sent.
    pub rc_send_errors: u64,
    /// Each pursuer's vision figures, when they flew on vision.
    pub vision: Option<Vec<crate::vision::VisionScore>>,
}

/// Flies `sc` as `how` says; `flown` hears the share of a real-time run done (the vision
/// flight may lower the room's ceiling to where the map holds, hence `&mut`).
pub async fn fly(
    how: &EncircleFlight<'_>,
    sc: &mut Scenario,
    progress: &dyn mapping::session::SessionProgress,
    flown: impl Fn(f64) + Send + 'static,
) -> Result<Flown> {
    let ((outcome, rc_send_errors), vision) = match how {
        EncircleFlight::Lockstep => ((crate::encircle_lockstep::fly(sc)?, 0), None),
        EncircleFlight::Udp { bind, station } => (
            crate::encircle_udp::fly_over_udp(sc, *bind, *station, flown).await?,
            None,
        ),
        EncircleFlight::Vision(v) => {
            let (r, scores) = fly_on_vision(v, sc, progress, flown).await?;
            (r, Some(scores))
        }
    };
    Ok(Flown {
        outcome,
        rc_send_errors,
        vision,
    })
}

/// How the pursuers fly on vision.
pub struct VisionFlight<'a> {
    /// The map (`None`: the room is mapped into `report/map` first).
    pub map: Option<PathBuf>,
    /// The report folder (`vision.csv` is written there).
    pub report: &'a Path,
    /// Each pursuer's simulated camera (its link is set to the Tello's).
    pub video: sim::camera::VideoOptions,
    /// The first drone's address.
    pub bind: Ipv4Addr,
    /// The station's address.
    pub station: IpAddr,
}

/// The pursuers on their own relocalized video: the map (made or given), the fleet streaming
/// over the Tello's link, one relocalizer per pursuer; returns the outcome (with the stick
/// commands that failed) and their vision figures. `flown` hears the share of the run done.
pub async fn fly_on_vision(
    v: &VisionFlight<'_>,
    sc: &mut Scenario,
    progress: &dyn mapping::session::SessionProgress,
    flown: impl Fn(f64) + Send + 'static,
) -> Result<((Outcome, u64), Vec<crate::vision::VisionScore>)> {
    let map = match &v.map {
        Some(m) => m.clone(),
        None => crate::maps::build_room_map(&v.report.join("map"), progress)?,
    };
    // Relocalization holds where the map's cameras looked from: a circle lifted far above them
    // by an estimate's height error gets worse fixes, which lift the estimate further. The
    // room's ceiling for the pursuers is the highest mapped camera plus VISION_CEILING_M.
    let live = livereloc::LiveReloc::load(&map, None, reloc::Estimator::Tracking)
        .map_err(station::StationError::from)?;
    let top_m = live
        .map()
        .keyframes
        .iter()
        .map(|k| k.world_from_camera.translation_m[2])
        .fold(f64::MIN, f64::max);
    if top_m.is_finite() {
        sc.room.max_m[2] = sc.room.max_m[2].min(top_m + VISION_CEILING_M);
        progress.note(format!(
            "vision: the map's cameras reach {top_m:.2} m; the pursuers stay under {:.2} m",
            sc.room.max_m[2]
        ));
    }
    let mut video = v.video;
    video.link = sim::camera::VideoLink::tello();
    video.link.seed = sc.seed;
    let latency = std::time::Duration::from_secs_f64(video.link.latency_ms / 1000.0);
    let mut run =
        crate::encircle_udp::UdpEncirclement::start(sc, v.bind, v.station, Some(video)).await?;
    let feed = run.feed().context("the fleet streams no video")?;
    let live = live.with_latency(latency);
    let receivers = station::vision::open_receivers(run.config(), video::receiver::Decoding::Here)
        .await
        .map_err(HarnessError::from)?;
    let rig = station::vision::VisionRig::start(&live, &receivers, feed, true);
    let outcome = run.fly(sc, flown).await;
    let scores: Vec<_> = crate::vision::score(&rig, run.fleet())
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
    let csv = v.report.join("vision.csv");
    std::fs::write(&csv, rows).with_context(|| format!("writing {}", csv.display()))?;
    Ok((outcome?, scores))
}

/// The pursuers' vision figures as a table.
pub fn vision_table(scores: &[crate::vision::VisionScore]) -> String {
    let mut out = String::from("pursuer  decoded  localized  reloc_hz  ape_cm  max_cm\n");
    for v in scores {
        let _ = writeln!(
            out,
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
    out
}

/// One row per seed: time to encircle, steady errors, dashes, closest approach.
pub fn table<'a>(rows: impl IntoIterator<Item = (u64, &'a Outcome)>) -> String {
    let mut out = String::new();
    let f = |v: Option<f64>, k: f64| v.map_or("-".to_string(), |v| format!("{:.1}", v * k));
    let _ = writeln!(
        out,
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
        let _ = writeln!(
            out,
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
    out
}

/// Writes `summary.json`, `paths.csv`, `top_view.svg`, `circle_view.svg` (the pursuers seen
/// from the target, against the circle) and `errors.svg` into `dir`.
pub fn write_report(dir: &Path, summary: &EncircleSummary, o: &Outcome) -> Result<()> {
    let write = |name: &str, text: &str| {
        std::fs::write(dir.join(name), text).with_context(|| format!("writing {name}"))
    };
    write(
        "summary.json",
        &serde_json::to_string_pretty(summary).context("the summary")?,
    )?;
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
