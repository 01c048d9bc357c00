//! The web dashboard for a running swarm, as `run` and `demo` serve it.

use control::{PoseSource, PoseStats};
use flight::Flight;
use std::net::SocketAddr;
use std::sync::Arc;

/// Where to serve it and who may act through it.
#[derive(Debug, Clone)]
pub struct DashboardSetup {
    /// The listening address; beyond the loopback interface every action needs the token.
    pub listen: SocketAddr,
    /// The token (default: none on loopback, a random one elsewhere).
    pub token: Option<String>,
    /// Further host names it answers to (DNS rebinding is refused for any other).
    pub allow_hosts: Vec<String>,
}

impl Default for DashboardSetup {
    fn default() -> Self {
        DashboardSetup {
            listen: SocketAddr::from(([127, 0, 0, 1], 8088)),
            token: None,
            allow_hosts: Vec::new(),
        }
    }
}

/// What the dashboard shows beside the flight: where the poses come from, the speed letters
/// fly at, video thumbnails, relocalization figures and (in simulation) the truth.
#[derive(Default)]
pub struct DashboardViews {
    /// The pose source, for people to read.
    pub pose_source: String,
    /// The letters' and trajectories' peak speed.
    pub speed_m_s: f64,
    /// Each drone's video receiver, by id.
    pub video: Vec<(String, Arc<video::receiver::Receiver>)>,
    /// Each drone's relocalization figures, by id.
    pub pose_stats: Vec<(String, Arc<PoseStats>)>,
    /// A pose to draw beside the flown one (a simulator's truth), by id; never flown on.
    pub truth: Vec<(String, Arc<dyn PoseSource>)>,
    /// The relocalization workers, when the drones are relocalized on other hosts.
    pub workers: Option<dashboard::WorkerRows>,
}

/// Serves the dashboard and says where; a port already taken is reported through `say` and the
/// flight goes on without it (`None`).
pub async fn serve(
    setup: &DashboardSetup,
    flight: Arc<Flight>,
    views: DashboardViews,
    say: &mut dyn FnMut(String),
) -> Option<dashboard::Dashboard> {
    let opts = dashboard::DashboardOptions {
        listen: setup.listen,
        token: setup.token.clone(),
        pose_source: views.pose_source,
        speed_m_s: views.speed_m_s,
        video: views.video,
        pose_stats: views.pose_stats,
        truth: views.truth,
        workers: views.workers,
        allow_hosts: setup.allow_hosts.clone(),
        ..Default::default()
    };
    match dashboard::Dashboard::serve(flight, opts).await {
        Ok(d) => {
            say(format!("dashboard: {}", d.url()));
            if let Some(t) = &d.token {
                say(format!("dashboard token: {t}"));
            }
            Some(d)
        }
        Err(e) => {
            say(format!("warning: {e}; going on without the dashboard"));
            None
        }
    }
}
