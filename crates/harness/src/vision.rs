//! The vision demo's scoring: each drone's relocalized poses against the simulator's truth at
//! each picture's capture, and the truth as a pose source for the dashboard to draw.

use control::PoseSample;
use geometry::Vec3;
use serde::Serialize;
use station::vision::VisionRig;
use std::sync::Arc;
use std::time::Instant;

/// A simulated drone's true pose as a pose source, for the dashboard to draw beside the vision
/// pose (never flown on).
struct TruthSource(tokio::sync::watch::Receiver<sim::Truth>);

impl control::PoseSource for TruthSource {
    fn latest(&self) -> Option<PoseSample> {
        Some(PoseSample {
            pose: self.0.borrow().pose(),
            measured: Instant::now(),
        })
    }
}

/// Every drone's true pose, by id (drone k of `ids` is the fleet's drone k).
pub fn truths(fleet: &sim::Fleet, ids: &[String]) -> Vec<(String, Arc<dyn control::PoseSource>)> {
    ids.iter()
        .enumerate()
        .filter_map(|(k, id)| {
            let t: Arc<dyn control::PoseSource> = Arc::new(TruthSource(fleet.watch_truth(k)?));
            Some((id.clone(), t))
        })
        .collect()
}

/// Each drone's vision figures: `rig`'s fixes scored against the pictures the simulator took
/// (drone k of the rig is the fleet's drone k).
pub fn score(rig: &VisionRig, fleet: &sim::Fleet) -> Vec<VisionScore> {
    use std::sync::atomic::Ordering::Relaxed;
    let flown_s = rig.started().elapsed().as_secs_f64();
    rig.receivers
        .iter()
        .zip(&rig.stats)
        .enumerate()
        .map(|(k, ((id, rx), (_, st)))| {
            let v = rx.stats();
            let fixes = rig.fixes(k);
            let shots = fleet.shots(k);
            let mut pairs = Vec::new();
            let (mut pos, mut yaw, mut not_flying) = (Vec::new(), Vec::new(), 0);
            for (arrival, p) in &fixes {
                let Some(shot) = sim::camera::shot_arriving(&shots, *arrival) else {
                    continue;
                };
                // On the ground the camera sees the room from below the mapped views; the
                // controller does not fly on those fixes, so they are counted apart.
                if !shot.flying {
                    not_flying += 1;
                    continue;
                }
                pos.push((p.position_m - shot.pose.position_m).norm());
                yaw.push(geometry::wrap_deg(p.yaw_deg() - shot.pose.yaw_deg()).abs());
                pairs.push((shot.pose.position_m, p.position_m));
            }
            let ape = eval::ErrorStats::of(&pos);
            let mut ages = rig.pose_ages_ms(k);
            let mut age = |p| geometry::stats::percentile(&mut ages, p);
            let (tried, localized) = (st.frames.load(Relaxed), st.localized.load(Relaxed));
            VisionScore {
                id: id.clone(),
                pictures_decoded: v.frames,
                pictures_lost: v.frames_lost(),
                pictures_damaged: v.damaged,
                pictures_solved: tried,
                pictures_skipped: v.frames.saturating_sub(tried),
                localized,
                fixes_not_flying: not_flying,
                localized_share_of_solved: localized as f64 / tried.max(1) as f64,
                relocalization_hz: localized as f64 / flown_s.max(1e-9),
                mean_inliers: st.inliers.load(Relaxed) as f64 / localized.max(1) as f64,
                ape_rmse_m: ape.map(|a| a.rms),
                ape_max_m: ape.map(|a| a.max),
                yaw_rmse_deg: eval::ErrorStats::of(&yaw).map(|a| a.rms),
                pose_age_ms_p50: age(0.5),
                pose_age_ms_p90: age(0.9),
                solve_s: st.solve_us.load(Relaxed) as f64 / 1e6,
                truth_and_vision: pairs,
            }
        })
        .collect()
}

/// One drone's vision figures for the report (the paper's Table III, and what the link did).
#[derive(Serialize, Clone)]
pub struct VisionScore {
    /// The drone.
    pub id: String,
    /// Median time from a picture's arrival at the station to its pose reaching the drone's
    /// pose source, ms.
    pub pose_age_ms_p50: Option<f64>,
    /// The same, 90th percentile.
    pub pose_age_ms_p90: Option<f64>,
    /// Time this process spent solving its pictures, s (none when workers solve them).
    pub solve_s: f64,
    /// Pictures decoded from its stream.
    pub pictures_decoded: u64,
    /// Pictures lost on the link.
    pub pictures_lost: u64,
    /// Pictures decoded with damage (a lost slice concealed).
    pub pictures_damaged: u64,
    /// Pictures the relocalizer took up; the rest arrived while it was busy with an older one.
    pub pictures_solved: u64,
    /// Pictures never solved: a newer one had arrived.
    pub pictures_skipped: u64,
    /// Pictures that gave a pose.
    pub localized: u64,
    /// Fixes from pictures taken on the ground, taking off or landing (not scored).
    pub fixes_not_flying: usize,
    /// `localized` over `pictures_solved`.
    pub localized_share_of_solved: f64,
    /// Poses a second over the flight.
    pub relocalization_hz: f64,
    /// Mean PnP inliers of a pose.
    pub mean_inliers: f64,
    /// Vision position against the true position at the picture's capture, in flight (no
    /// alignment: the map is in the room's frame).
    pub ape_rmse_m: Option<f64>,
    /// The largest such error.
    pub ape_max_m: Option<f64>,
    /// Heading error, rms.
    pub yaw_rmse_deg: Option<f64>,
    /// Each scored fix: the true position and the vision one.
    #[serde(skip)]
    pub truth_and_vision: Vec<(Vec3, Vec3)>,
}
