//! `airswarm bench workers`: the vision demo flown twice, side by side, on the same map and
//! seed: relocalized in the station's process, then on relocalization workers reached over
//! ROS 2 (started in this process on their own participants, as `airswarm worker` would run
//! them on other hosts). Per path: the poses' age from a picture's arrival to the drone's pose
//! source, the poses a second, the letters, the solving cost per picture and the video's DDS
//! bandwidth per drone: the figures the scaling model in docs/workers.md rests on.

use crate::demo::{DemoOptions, DemoSummary};
use crate::HarnessError;
use livereloc::worker::{WorkerOptions, WorkerReport};
use serde::Serialize;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

/// What the benchmark flies.
#[derive(Debug, Clone)]
pub struct WorkersBench {
    /// The demo as flown on both paths (its `vision` set, `vision.workers` ignored).
    pub demo: DemoOptions,
    /// Workers for the remote path, and threads each.
    pub workers: usize,
    /// Threads of each worker.
    pub threads: usize,
    /// The domain the station and the workers meet on.
    pub dds: livereloc::DdsSetup,
}

/// One path's figures.
#[derive(Debug, Clone, Serialize)]
pub struct WorkersBenchRow {
    /// `in-process` or `N workers over ROS 2`.
    pub path: String,
    /// Pose age from the picture's arrival, ms: the median over the drones of each drone's
    /// median.
    pub pose_age_ms_p50: f64,
    /// The median over the drones of each drone's 90th percentile, ms.
    pub pose_age_ms_p90: f64,
    /// Poses a second per drone (mean).
    pub poses_per_s: f64,
    /// The worst letter, rms, m.
    pub worst_letter_rms_m: f64,
    /// Every letter completed.
    pub completed: bool,
    /// Solving time per picture tried, ms.
    pub solve_ms_per_picture: Option<f64>,
    /// Relayed H.264 per drone, Mbit/s (the remote path only).
    pub video_mbit_s_per_drone: Option<f64>,
}

fn row(path: String, s: &DemoSummary, solve_ms: Option<f64>) -> WorkersBenchRow {
    let mut ages = Vec::new();
    let (mut hz, mut worst, mut done) = (0.0, 0.0f64, true);
    for d in &s.drones {
        done &= d.completed;
        worst = worst.max(d.rms_error_m.unwrap_or(f64::INFINITY));
        if let Some(v) = &d.vision {
            hz += v.relocalization_hz;
            ages.extend(v.pose_age_ms_p50);
        }
    }
    let n = s.drones.len().max(1) as f64;
    let mut p90s: Vec<f64> = s
        .drones
        .iter()
        .filter_map(|d| d.vision.as_ref()?.pose_age_ms_p90)
        .collect();
    let video = s
        .workers
        .as_ref()
        .map(|w| w.bytes as f64 * 8.0 / 1e6 / s.wall_s.max(1e-3) / n);
    WorkersBenchRow {
        path,
        pose_age_ms_p50: geometry::stats::median(&mut ages).unwrap_or(f64::NAN),
        pose_age_ms_p90: geometry::stats::median(&mut p90s).unwrap_or(f64::NAN),
        poses_per_s: hz / n,
        worst_letter_rms_m: worst,
        completed: done,
        solve_ms_per_picture: solve_ms,
        video_mbit_s_per_drone: video,
    }
}

/// Flies both paths, one after the other; progress through `say`.
pub async fn run(
    o: &WorkersBench,
    say: &mut dyn FnMut(String),
) -> Result<Vec<WorkersBenchRow>, HarnessError> {
    let Some(vision) = &o.demo.vision else {
        return Err(HarnessError::Options(
            "the benchmark flies on vision".into(),
        ));
    };
    let mut local = o.demo.clone();
    local.report = o.demo.report.join("in-process");
    if let Some(v) = local.vision.as_mut() {
        v.workers = None;
    }
    say("in-process: flying".into());
    let here = crate::demo::run(&local, None, say).await?;
    let mut remote = o.demo.clone();
    remote.report = o.demo.report.join("workers");
    if let Some(v) = remote.vision.as_mut() {
        v.workers = Some(o.dds.clone());
    }
    let stop = Arc::new(AtomicBool::new(false));
    let mut threads = Vec::new();
    for k in 0..o.workers.max(1) {
        let options = WorkerOptions {
            name: format!("bench{}", k + 1),
            threads: o.threads.max(1),
            map: Some(vision.map.clone()),
            camera: None,
            estimator: vision.estimator,
            dds: o.dds.clone(),
        };
        let flag = stop.clone();
        threads.push(std::thread::spawn(move || {
            livereloc::worker::run(&options, flag, &mut |_| {})
        }));
    }
    say(format!("{} workers over ROS 2: flying", o.workers.max(1)));
    let there = crate::demo::run(&remote, None, say).await;
    stop.store(true, Ordering::Relaxed);
    let mut reports: Vec<WorkerReport> = Vec::new();
    for t in threads {
        if let Ok(Ok(r)) = t.join() {
            reports.push(r);
        }
    }
    let there = there?;
    let per_picture = |pictures: u64, s: f64| (pictures > 0).then(|| 1000.0 * s / pictures as f64);
    let remote_solve = per_picture(
        reports.iter().map(|r| r.pictures).sum(),
        reports.iter().map(|r| r.solve_s).sum(),
    );
    let local_solve = per_picture(
        here.drones
            .iter()
            .filter_map(|d| Some(d.vision.as_ref()?.pictures_solved))
            .sum(),
        here.drones
            .iter()
            .filter_map(|d| Some(d.vision.as_ref()?.solve_s))
            .sum(),
    );
    Ok(vec![
        row("in-process".into(), &here, local_solve),
        row(
            format!("{} workers over ROS 2", o.workers.max(1)),
            &there,
            remote_solve,
        ),
    ])
}

/// The rows as a table.
pub fn table(rows: &[WorkersBenchRow]) -> String {
    let mut out = format!(
        "{:<24} {:>12} {:>12} {:>10} {:>12} {:>10} {:>14} {:>12}\n",
        "path",
        "age_p50_ms",
        "age_p90_ms",
        "poses/s",
        "worst_rms_m",
        "completed",
        "solve_ms/pic",
        "Mbit/s/drone"
    );
    let opt = |v: Option<f64>, digits: usize| v.map_or("-".into(), |v| format!("{v:.digits$}"));
    for r in rows {
        out.push_str(&format!(
            "{:<24} {:>12.1} {:>12.1} {:>10.1} {:>12.4} {:>10} {:>14} {:>12}\n",
            r.path,
            r.pose_age_ms_p50,
            r.pose_age_ms_p90,
            r.poses_per_s,
            r.worst_letter_rms_m,
            r.completed,
            opt(r.solve_ms_per_picture, 2),
            opt(r.video_mbit_s_per_drone, 2),
        ));
    }
    out
}
