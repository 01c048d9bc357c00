//! The swarm as the page sees it: one JSON object per update.

use crate::{lock, AppState};
use drone::Connection;
use serde::Serialize;

/// One drone's row of the table, and what the views draw of it.
#[derive(Debug, Clone, Serialize)]
pub struct DroneView {
    /// The configuration's id.
    pub id: String,
    /// `tello` or `anafi`.
    pub family: String,
    /// Where its commands go (the drone, or the bridge standing for it).
    pub address: String,
    /// `connected`, `lost` or `disconnected`.
    pub link: &'static str,
    /// Battery charge, percent; `None` before the first telemetry.
    pub battery_pct: Option<i32>,
    /// Height above the take-off point, as the drone reports it.
    pub height_m: Option<f64>,
    /// Downward range to the ground, where the drone has a range sensor.
    pub tof_m: Option<f64>,
    /// Lowest of the drone's temperature readings, deg C, where it reports them.
    pub temp_low_c: Option<i32>,
    /// Highest of the drone's temperature readings, deg C, where it reports them.
    pub temp_high_c: Option<i32>,
    /// Median of the recent command round-trip times, ms.
    pub rtt_ms: Option<f64>,
    /// Fraction of command datagrams that got no reply in time (0 to 1).
    pub reply_loss: f64,
    /// Telemetry messages per second over the last two seconds.
    pub state_hz: f64,
    /// What the pose source is (the same label for every drone).
    pub pose_source: String,
    /// Age of the newest pose; the pose source's quality measure.
    pub pose_age_ms: Option<f64>,
    /// A source that solves pictures (relocalization): pictures tried.
    pub pose_frames: Option<u64>,
    /// The share of those pictures localized (0 to 1).
    pub pose_localized_share: Option<f64>,
    /// The mean inlier count of the localized pictures.
    pub pose_inliers_mean: Option<f64>,
    /// The control loop: `off`, `hold`, `waypoint`, `trajectory`.
    pub mode: &'static str,
    /// World frame, metres.
    pub position_m: Option<[f64; 3]>,
    /// Heading about the world's z axis, counter-clockwise positive, degrees.
    pub yaw_deg: Option<f64>,
    /// The true position, where the dashboard was given one (the simulator's).
    pub truth_m: Option<[f64; 3]>,
    /// Where the control loop asks the drone to be now (world frame, metres).
    pub reference_m: Option<[f64; 3]>,
    /// Knots of the uploaded trajectory.
    pub path_m: Option<Vec<[f64; 3]>>,
    /// A PNG thumbnail of the newest picture as a data URL, when video is on.
    pub video: Option<String>,
    /// Pictures decoded a second, over the last two seconds.
    pub video_fps: Option<f64>,
    /// Pictures that did not come out whole, since the start.
    pub video_frames_lost: Option<u64>,
}

/// The whole swarm as the page sees it: what `GET /api/state` answers and each WebSocket
/// update carries.
#[derive(Debug, Clone, Serialize)]
pub struct Snapshot {
    /// The flight's clock: seconds since it was set up.
    pub t_s: f64,
    /// Every drone, in the flight's order.
    pub drones: Vec<DroneView>,
    /// The safety box the drones must stay in, when the configuration sets one.
    pub geofence: Option<GeofenceView>,
    /// The plan view the page draws beside the 3D view: `top` (x-y) where a view from above
    /// shows the paths as more than lines, else `front` (x-z), as the report's plots choose.
    pub plan_view: &'static str,
    /// Whether actions must carry the dashboard's token.
    pub token_required: bool,
    /// Whether letters or trajectories started from the page are still being flown.
    pub mission_running: bool,
    /// Newest last: the flight's events and what the page's actions did.
    pub events: Vec<String>,
    /// Requests refused as not from this dashboard's page, by kind: `host` (DNS rebinding or a
    /// name not allowed), `origin` (another site, or none), `content_type` (not JSON).
    pub refused: std::collections::BTreeMap<&'static str, u64>,
    /// The relocalization workers, when drones are relocalized on other hosts (else empty).
    pub workers: Vec<WorkerRow>,
}

/// One relocalization worker, as the station sees it.
#[derive(Debug, Clone, Serialize)]
pub struct WorkerRow {
    /// Its name.
    pub name: String,
    /// The drones it relocalizes.
    pub drones: Vec<String>,
    /// Pictures it solves a second.
    pub pictures_per_s: f64,
    /// The share of its threads' time spent solving (0 to 1).
    pub busy: f64,
    /// Median age of its poses when they reach the drones' controllers, from capture, ms.
    pub pose_age_ms_p50: f64,
}

/// The geofence box, world frame, for the 3D view.
#[derive(Debug, Clone, Serialize)]
pub struct GeofenceView {
    /// Lowest x, y, z allowed, m.
    pub min_m: [f64; 3],
    /// Highest x, y, z allowed, m.
    pub max_m: [f64; 3],
}

fn xyz(v: geometry::Vec3) -> [f64; 3] {
    [v.x, v.y, v.z]
}

pub(crate) fn take(s: &AppState) -> Snapshot {
    let f = &s.flight;
    let drones: Vec<DroneView> = f
        .ids()
        .into_iter()
        .map(|id| {
            let d = f.drone(&id);
            let st = d.map(|d| d.link_stats());
            let state = d.and_then(|d| d.telemetry()).map(|s| s.telemetry);
            let temperature = state.as_ref().and_then(|s| s.temperature_c);
            let pose = f.pose(&id);
            let video = s
                .video
                .iter()
                .find(|(v, _)| *v == id)
                .map(|(_, r)| r.stats());
            let quality = s
                .pose_stats
                .iter()
                .find(|(q, _)| *q == id)
                .map(|(_, q)| q.summary());
            DroneView {
                pose_frames: quality.map(|q| q.0),
                pose_localized_share: quality.map(|q| q.1),
                pose_inliers_mean: quality.map(|q| q.2),
                family: d.map_or(String::new(), |d| d.family().to_string()),
                address: d.map_or(String::new(), |d| d.address()),
                link: match st.as_ref().map(|s| s.connection) {
                    Some(Connection::Connected) => "connected",
                    Some(Connection::Lost) => "lost",
                    _ => "disconnected",
                },
                battery_pct: state.as_ref().map(|s| s.battery_pct),
                height_m: state.as_ref().map(|s| s.height_m),
                tof_m: state.as_ref().and_then(|s| s.range_m),
                temp_low_c: temperature.map(|[low, _]| low as i32),
                temp_high_c: temperature.map(|[_, high]| high as i32),
                rtt_ms: st.as_ref().and_then(|s| s.rtt_p50_ms),
                reply_loss: st.as_ref().map_or(0.0, |s| s.reply_loss),
                state_hz: st.as_ref().map_or(0.0, |s| s.state_rate_hz),
                pose_source: s.pose_source.clone(),
                pose_age_ms: pose.map(|p| p.measured.elapsed().as_secs_f64() * 1000.0),
                mode: f.mode(&id).unwrap_or("off"),
                position_m: pose.map(|p| xyz(p.pose.position_m)),
                yaw_deg: pose.map(|p| p.pose.yaw_deg()),
                truth_m: s
                    .truth
                    .iter()
                    .find(|(t, _)| *t == id)
                    .and_then(|(_, t)| t.latest())
                    .map(|t| xyz(t.pose.position_m)),
                reference_m: f.reference(&id).map(|r| xyz(r.target.position_m)),
                path_m: f
                    .uploaded_path(&id)
                    .map(|k| k.into_iter().map(xyz).collect()),
                video: crate::thumbnail::latest(s, &id),
                video_fps: video.as_ref().map(|v| v.fps),
                video_frames_lost: video.as_ref().map(|v| v.frames_lost()),
                id,
            }
        })
        .collect();
    let plan_view = plan_view(s, &drones);
    let mut events: Vec<String> = f
        .events()
        .iter()
        .map(|e| format!("{:.1} s {}: {}", e.t_s, e.drones.join(","), e.what))
        .collect();
    events.extend(lock(&s.log).lines());
    let keep = events.len().saturating_sub(30);
    Snapshot {
        t_s: f.clock_s(),
        drones,
        plan_view,
        geofence: f.config().safety.geofence.map(|g| GeofenceView {
            min_m: g.min_m,
            max_m: g.max_m,
        }),
        token_required: s.token.is_some(),
        mission_running: lock(&s.mission).as_ref().is_some_and(|t| !t.is_finished()),
        events: events.split_off(keep),
        refused: lock(&s.refused).clone(),
        workers: s.workers.as_ref().map_or(Vec::new(), |w| w()),
    }
}

/// Where each drone has been (kept here, so that a page opened mid-flight chooses the same
/// view) together with its uploaded path decide the plan view.
fn plan_view(s: &AppState, drones: &[DroneView]) -> &'static str {
    let vec3 = |p: &[f64; 3]| geometry::Vec3::new(p[0], p[1], p[2]);
    let mut trails = lock(&s.trails);
    for d in drones {
        let Some(p) = d.position_m.as_ref().map(vec3) else {
            continue;
        };
        let trail = trails.entry(d.id.clone()).or_default();
        // A point per 2 cm moved: a hovering drone's trail does not grow.
        if trail.back().is_none_or(|&q| (p - q).norm() >= TRAIL_STEP_M) {
            trail.push_back(p);
            if trail.len() > TRAIL_POINTS {
                trail.pop_front();
            }
        }
    }
    let paths: Vec<Vec<geometry::Vec3>> = drones
        .iter()
        .map(|d| {
            let path = d.path_m.iter().flatten().map(vec3);
            path.chain(trails.get(&d.id).into_iter().flatten().copied())
                .collect()
        })
        .collect();
    if geometry::top_view_shows(&paths) {
        "top"
    } else {
        "front"
    }
}

const TRAIL_STEP_M: f64 = 0.02;
/// 40 m of flight per drone.
const TRAIL_POINTS: usize = 2000;
