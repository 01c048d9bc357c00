//! The letters flight, the paper's headline result: every drone takes off, flies its letter
//! (N, T, U, ...) in the vertical plane in front of where it took off, all at once, closed-loop
//! on whatever pose source its [`Flight`] reads, then lands; and the report of it (the
//! per-drone figures, `paths.csv` and the plots). Real or simulated drones alike: what was
//! "flown" is whatever observer the caller hands in (the pose flown on, or a simulator's
//! truth to score against).

use crate::StationError;
use control::PoseSource;
use flight::{Flight, FlightError};
use geometry::Vec3;
use std::fmt::Write as _;
use std::path::Path;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What to fly.
#[derive(Debug, Clone)]
pub struct LetterFlight {
    /// Letters handed out to the drones in order, repeating past the last.
    pub letters: Vec<char>,
    /// Peak speed along each stroke.
    pub speed_m_s: f64,
    /// Start each drone's video before take-off (a vision pose source needs it).
    pub streamon: bool,
}

/// One observation of one drone while the letters are flown (30 a second).
#[derive(Debug, Clone, Copy)]
pub struct LetterSample {
    /// The flight's clock.
    pub t_s: f64,
    /// Index of the drone in [`FlownLetters::ids`].
    pub drone: usize,
    /// Whether the drone was on its letter's trajectory (not going to it or landing).
    pub on_trajectory: bool,
    /// Where the reference was, if the controller had one.
    pub reference: Option<Vec3>,
    /// Where the observer saw the drone.
    pub flown: Vec3,
    /// Its heading as observed.
    pub yaw_deg: f64,
}

/// What a letters flight did.
#[derive(Debug, Clone)]
pub struct FlownLetters {
    /// The drones, in the flight's order.
    pub ids: Vec<String>,
    /// Each drone's letter and its reference path's knots.
    pub refs: Vec<(char, Vec<Vec3>)>,
    /// The first step each drone failed, if one did.
    pub failure: Vec<Option<String>>,
    /// Every observation, from take-off to landing.
    pub samples: Vec<LetterSample>,
}

/// One drone's letter as flown against its reference.
#[derive(Debug, Clone)]
pub struct LetterScore {
    /// Each flown point's distance to the letter's path: rms and largest.
    pub path: Option<eval::ErrorStats>,
    /// Flown position against the reference position at the same instant, rms.
    pub rms_tracking_error_m: Option<f64>,
    /// Observations on the letter.
    pub flown: Vec<Vec3>,
    /// Every observation of the flight.
    pub whole: Vec<Vec3>,
}

impl FlownLetters {
    /// Drone `k`'s letter, scored.
    pub fn score(&self, k: usize) -> LetterScore {
        let on: Vec<&LetterSample> = self
            .samples
            .iter()
            .filter(|s| s.drone == k && s.on_trajectory)
            .collect();
        let flown: Vec<Vec3> = on.iter().map(|s| s.flown).collect();
        let tracking: Vec<f64> = on
            .iter()
            .filter_map(|s| s.reference.map(|r| (r - s.flown).norm()))
            .collect();
        let whole = self
            .samples
            .iter()
            .filter(|s| s.drone == k)
            .map(|s| s.flown)
            .collect();
        LetterScore {
            path: eval::ErrorStats::of(&eval::path_errors(&flown, &self.refs[k].1)),
            rms_tracking_error_m: eval::ErrorStats::of(&tracking).map(|t| t.rms),
            flown,
            whole,
        }
    }
}

/// Flies the letters: connect, start video (if asked), take off, plan one letter per drone in
/// front of `origin(id)` (where its letter's bottom centre goes), fly each to its start, fly them
/// all at once, land. `observers[k]` is how drone `k` is seen for the samples. A drone that fails
/// a step is left out of the later steps (it still lands); the flight goes on for the others.
pub async fn fly(
    flight: &Arc<Flight>,
    plan: &LetterFlight,
    origin: impl Fn(&str) -> Option<Vec3>,
    observers: Vec<Arc<dyn PoseSource>>,
    say: &mut dyn FnMut(String),
) -> Result<FlownLetters, StationError> {
    let ids = flight.ids();
    if plan.letters.is_empty() {
        return Err(swarm::SwarmError::NoLetters.into());
    }
    let mut failure: Vec<Option<String>> = vec![None; ids.len()];
    let note = |failure: &mut Vec<Option<String>>,
                results: Vec<(String, Result<(), FlightError>)>,
                step: &str| {
        for (id, r) in results {
            let Some(k) = ids.iter().position(|i| *i == id) else {
                continue;
            };
            if let (Err(e), None) = (r, &failure[k]) {
                failure[k] = Some(format!("{step}: {e}"));
            }
        }
    };
    let samples = Arc::new(Mutex::new(Vec::<LetterSample>::new()));
    let sampler = spawn_sampler(flight.clone(), ids.clone(), observers, samples.clone());

    note(&mut failure, flight.connect(&ids).await, "connect");
    if plan.streamon {
        let mut started = Vec::new();
        for id in &ids {
            let r = match flight.drone(id) {
                Some(d) => d.start_video().await.map(|_| ()).map_err(Into::into),
                None => Err(FlightError::Unknown(id.clone())),
            };
            started.push((id.clone(), r));
        }
        note(&mut failure, started, "streamon");
    }
    let up = still_flying(&ids, &failure);
    note(&mut failure, flight.takeoff(&up).await, "takeoff");
    say("took off".into());

    let each: Vec<char> = (0..ids.len())
        .map(|k| plan.letters[k % plan.letters.len()])
        .collect();
    let plans = swarm::letters::plan(
        &ids,
        &each,
        swarm::letters::DEFAULT_SIZE_M,
        plan.speed_m_s,
        origin,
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
    let at_start = swarm::letters::upload_and_go_to_start(flight, &flying).await;
    note(&mut failure, at_start, "go to the letter's start");
    tokio::time::sleep(Duration::from_secs(1)).await;
    let ready = still_flying(&ids, &failure);
    say("flying the letters".into());
    note(
        &mut failure,
        flight
            .run_trajectories(&ready, Duration::from_millis(500))
            .await,
        "trajectory",
    );
    tokio::time::sleep(Duration::from_secs(1)).await;
    note(&mut failure, flight.land(&ids).await, "land");
    say("landed".into());
    sampler.abort();
    let samples = samples.lock().unwrap_or_else(|e| e.into_inner()).clone();
    Ok(FlownLetters {
        ids,
        refs,
        failure,
        samples,
    })
}

fn still_flying(ids: &[String], failure: &[Option<String>]) -> Vec<String> {
    ids.iter()
        .zip(failure)
        .filter(|(_, f)| f.is_none())
        .map(|(i, _)| i.clone())
        .collect()
}

/// Records every drone's observed pose and its reference at 30 Hz until aborted.
fn spawn_sampler(
    flight: Arc<Flight>,
    ids: Vec<String>,
    observers: Vec<Arc<dyn PoseSource>>,
    samples: Arc<Mutex<Vec<LetterSample>>>,
) -> tokio::task::JoinHandle<()> {
    tokio::spawn(async move {
        let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / 30.0));
        loop {
            tick.tick().await;
            let t_s = flight.clock_s();
            let mut out = samples.lock().unwrap_or_else(|e| e.into_inner());
            for (k, id) in ids.iter().enumerate() {
                let Some(seen) = observers.get(k).and_then(|o| o.latest()) else {
                    continue;
                };
                let r = flight.reference(id);
                out.push(LetterSample {
                    t_s,
                    drone: k,
                    on_trajectory: r.is_some_and(|r| r.on_trajectory),
                    reference: r.map(|r| r.target.position_m),
                    flown: seen.pose.position_m,
                    yaw_deg: seen.pose.yaw_deg(),
                });
            }
        }
    })
}

/// Where a letters report goes and what it holds beside the flight.
pub struct Report<'a> {
    /// The folder (created if missing).
    pub dir: &'a Path,
    /// `summary.json`'s text, written as given.
    pub summary_json: &'a str,
    /// The flight.
    pub flown: &'a FlownLetters,
    /// Per drone with vision poses scored: its label, and each fix's true and vision positions.
    pub vision: &'a [(String, Vec<(Vec3, Vec3)>)],
}

/// Writes `summary.json`, `paths.csv`, `front_view.svg` (the letters alone, as the paper shows
/// them), `view_3d.svg` (the whole flights), `top_view.svg` only when the paths are not upright
/// letters, and with vision `vision.csv` and `vision_view.svg`; a plot with nothing to show is
/// removed so an old one cannot pass for this run's.
pub fn write_report(r: &Report) -> Result<(), StationError> {
    let dir = r.dir;
    let write = |name: &str, text: &str| {
        std::fs::write(dir.join(name), text).map_err(|source| StationError::Write {
            path: dir.join(name),
            source,
        })
    };
    let remove = |name: &str| {
        let p = dir.join(name);
        match std::fs::remove_file(&p) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                Err(StationError::Write { path: p, source: e })
            }
            _ => Ok(()),
        }
    };
    std::fs::create_dir_all(dir).map_err(|source| StationError::Write {
        path: dir.to_path_buf(),
        source,
    })?;
    write("summary.json", r.summary_json)?;
    let (ids, refs) = (&r.flown.ids, &r.flown.refs);
    let mut csv = String::from("t_s,id,letter,on_trajectory,ref_x_m,ref_y_m,ref_z_m,flown_x_m,flown_y_m,flown_z_m,flown_yaw_deg\n");
    for s in &r.flown.samples {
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
    let scores: Vec<LetterScore> = (0..ids.len()).map(|k| r.flown.score(k)).collect();
    let labels: Vec<String> = ids
        .iter()
        .zip(refs)
        .map(|(id, (l, _))| format!("{id} {l}"))
        .collect();
    let series = |letter_only: bool| -> Vec<eval::plot::Series> {
        scores
            .iter()
            .enumerate()
            .map(|(k, s)| eval::plot::Series {
                label: &labels[k],
                reference: &refs[k].1,
                flown: if letter_only { &s.flown } else { &s.whole },
            })
            .collect()
    };
    let (whole, letters) = (series(false), series(true));
    write(
        "front_view.svg",
        &eval::plot::front_view(
            "Front view: the letters as flown (reference dashed)",
            &letters,
        ),
    )?;
    // Upright letters are flat lines from above: a top view only where it shows something.
    if eval::plot::top_view_shows(&whole) {
        write(
            "top_view.svg",
            &eval::plot::top_view("Top view: reference (dashed) and flown paths", &whole),
        )?;
    } else {
        remove("top_view.svg")?;
    }
    write(
        "view_3d.svg",
        &eval::plot::view_3d("Letters in 3D: reference (dashed) and flown paths", &whole),
    )?;
    if r.vision.is_empty() {
        remove("vision.csv")?;
        return remove("vision_view.svg");
    }
    let mut rows = String::from("id,true_x_m,true_y_m,true_z_m,vision_x_m,vision_y_m,vision_z_m\n");
    for (id, pairs) in r.vision {
        for (t, v) in pairs {
            let _ = writeln!(
                rows,
                "{id},{:.4},{:.4},{:.4},{:.4},{:.4},{:.4}",
                t.x, t.y, t.z, v.x, v.y, v.z
            );
        }
    }
    write("vision.csv", &rows)?;
    // Vision poses against the truth at their pictures' capture, one panel per drone.
    let split: Vec<(String, Vec<Vec3>, Vec<Vec3>)> = r
        .vision
        .iter()
        .map(|(id, pairs)| {
            let (t, v) = pairs.iter().copied().unzip();
            (format!("{id} vision"), t, v)
        })
        .collect();
    let panels: Vec<eval::plot::Series> = split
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
    )
}
