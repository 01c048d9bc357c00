//! The swarm's web dashboard: one page any laptop or tablet in the lab opens, with a live table
//! of drones, a plan view (from the front for upright formations, else from above) and a 3D view (trails, reference paths, geofence), the swarm's buttons
//! and gain edits, updated over a WebSocket; and the same actions as documented HTTP endpoints
//! (`docs/dashboard.md`).
//!
//! It owns the HTTP and WebSocket server, the page (embedded, no CDN: it works with no
//! internet), the JSON snapshot of the swarm, the action API with its token check, and the
//! Host / Origin / content-type rules that keep other web pages out (`guard`). It knows a
//! [`flight::Flight`] and its drones through the [`drone::Drone`] interface (their family is
//! what the interface says); it does not know whether they are real or simulated, nor where
//! poses come from beyond the label and the [`control::PoseStats`] it is given.

#![warn(missing_docs)]

mod api;
pub mod guard;
mod snapshot;
mod thumbnail;

pub use snapshot::{DroneView, Snapshot, WorkerRow};

/// The relocalization workers' rows now, when drones are relocalized on other hosts.
pub type WorkerRows = Arc<dyn Fn() -> Vec<WorkerRow> + Send + Sync>;

use axum::extract::{Request, State};
use axum::http::{header, StatusCode};
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use flight::Flight;
use std::net::SocketAddr;
use std::sync::{Arc, Mutex};
use tokio::task::JoinHandle;

/// Why the dashboard could not start.
#[derive(Debug, thiserror::Error)]
pub enum DashboardError {
    /// The listen address could not be bound (e.g. in use, or not an address of this machine).
    #[error("dashboard: cannot listen on {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: SocketAddr,
        /// The bind error.
        source: std::io::Error,
    },
}

/// Where and how the dashboard serves.
#[derive(Clone)]
pub struct DashboardOptions {
    /// Address and port to serve on (port 0: any free one); `127.0.0.1:8088` by default.
    pub listen: SocketAddr,
    /// Required on every action when set. Listening beyond the loopback interface always sets
    /// one (generated when not given).
    pub token: Option<String>,
    /// What the pose source is, for the table (e.g. "simulator truth").
    pub pose_source: String,
    /// WebSocket updates per second.
    pub update_hz: f64,
    /// Peak speed of letters started from the page.
    pub speed_m_s: f64,
    /// Each drone's video receiver, by drone id, for the thumbnails.
    pub video: Vec<(String, Arc<video::receiver::Receiver>)>,
    /// Each drone's pose source figures, by drone id, when it solves pictures (relocalization).
    pub pose_stats: Vec<(String, Arc<control::PoseStats>)>,
    /// Each drone's true pose, by drone id, where one is known (the simulator's, when the drones
    /// fly on vision): drawn beside the pose they fly on, with the distance between the two.
    pub truth: Vec<(String, Arc<dyn control::PoseSource>)>,
    /// Host names the dashboard answers to besides its address and `localhost` (e.g. the lab
    /// PC's name); any other `Host` is refused.
    pub allow_hosts: Vec<String>,
    /// The relocalization workers, when the station relays video to them.
    pub workers: Option<WorkerRows>,
}

impl Default for DashboardOptions {
    fn default() -> Self {
        DashboardOptions {
            listen: SocketAddr::from(([127, 0, 0, 1], 8088)),
            token: None,
            pose_source: "pose source".into(),
            update_hz: 15.0,
            speed_m_s: 0.3,
            video: Vec::new(),
            pose_stats: Vec::new(),
            truth: Vec::new(),
            allow_hosts: Vec::new(),
            workers: None,
        }
    }
}

pub(crate) struct AppState {
    pub flight: Arc<Flight>,
    pub token: Option<String>,
    pub pose_source: String,
    pub update_hz: f64,
    pub speed_m_s: f64,
    /// The letters or trajectories started from the page, so that `stop` can end them.
    pub mission: Mutex<Option<JoinHandle<()>>>,
    /// What the page's actions did and what was refused, newest last.
    pub log: Mutex<ActionLog>,
    pub video: Vec<(String, Arc<video::receiver::Receiver>)>,
    pub pose_stats: Vec<(String, Arc<control::PoseStats>)>,
    pub truth: Vec<(String, Arc<dyn control::PoseSource>)>,
    pub workers: Option<WorkerRows>,
    /// The newest thumbnail per drone: (picture number, when made, data URL).
    pub thumbnails: Mutex<std::collections::HashMap<String, (u64, std::time::Instant, String)>>,
    /// Each drone's flown positions, for choosing the plan view (`snapshot::plan_view`).
    pub trails:
        Mutex<std::collections::HashMap<String, std::collections::VecDeque<geometry::Vec3>>>,
    pub policy: guard::HostPolicy,
    /// Requests refused by the policy, by kind (`host`, `origin`, `content_type`).
    pub refused: Mutex<std::collections::BTreeMap<&'static str, u64>>,
}

/// A running dashboard. Dropping it stops the server.
pub struct Dashboard {
    /// The address it serves on (with the port chosen when `listen` asked for port 0).
    pub addr: SocketAddr,
    /// The token every action must carry, when one is required (given or generated).
    pub token: Option<String>,
    task: JoinHandle<()>,
}

impl Drop for Dashboard {
    fn drop(&mut self) {
        self.task.abort();
    }
}

impl Dashboard {
    /// Binds `opts.listen` and serves until dropped.
    pub async fn serve(
        flight: Arc<Flight>,
        opts: DashboardOptions,
    ) -> Result<Dashboard, DashboardError> {
        let listener = tokio::net::TcpListener::bind(opts.listen)
            .await
            .map_err(|source| DashboardError::Bind {
                addr: opts.listen,
                source,
            })?;
        let addr = listener.local_addr().unwrap_or(opts.listen);
        let token = match opts.token {
            Some(t) => Some(t),
            None if !opts.listen.ip().is_loopback() => Some(new_token()),
            None => None,
        };
        let state = Arc::new(AppState {
            flight,
            token: token.clone(),
            pose_source: opts.pose_source,
            update_hz: opts.update_hz.clamp(1.0, 60.0),
            speed_m_s: opts.speed_m_s,
            mission: Mutex::new(None),
            log: Mutex::new(ActionLog::default()),
            video: opts.video,
            pose_stats: opts.pose_stats,
            truth: opts.truth,
            workers: opts.workers,
            thumbnails: Mutex::new(Default::default()),
            trails: Mutex::new(Default::default()),
            policy: guard::HostPolicy::new(addr, &opts.allow_hosts),
            refused: Mutex::new(Default::default()),
        });
        let app = Router::new()
            .route("/", get(api::index))
            .route("/app.js", get(api::script))
            .route("/style.css", get(api::style))
            .route("/ws", get(api::websocket))
            .route("/api/state", get(api::state))
            .route("/api/gains", get(api::gains).post(api::set_gains))
            .route("/api/takeoff", post(api::takeoff))
            .route("/api/land", post(api::land))
            .route("/api/emergency", post(api::emergency))
            .route("/api/stop", post(api::stop))
            .route("/api/letters", post(api::letters))
            .route("/api/start", post(api::start))
            .layer(axum::middleware::from_fn_with_state(state.clone(), guarded))
            .with_state(state);
        let task = tokio::spawn(async move {
            // The server ends only with an I/O error on the listener; the flight goes on.
            let _ = axum::serve(listener, app).await;
        });
        Ok(Dashboard { addr, token, task })
    }

    /// The address to open, with the token when one is needed.
    pub fn url(&self) -> String {
        let host = if self.addr.ip().is_unspecified() {
            SocketAddr::new([127, 0, 0, 1].into(), self.addr.port())
        } else {
            self.addr
        };
        match &self.token {
            Some(t) => format!("http://{host}/#token={t}"),
            None => format!("http://{host}/"),
        }
    }
}

/// Serves a request only when the policy lets it through; otherwise 403 with the reason, counted
/// and noted in the page's event list.
async fn guarded(State(s): State<Arc<AppState>>, req: Request, next: Next) -> Response {
    let websocket = req.uri().path() == "/ws"
        || req
            .headers()
            .get(header::UPGRADE)
            .is_some_and(|v| v.as_bytes().eq_ignore_ascii_case(b"websocket"));
    let facts = guard::RequestFacts {
        method: req.method(),
        websocket,
        headers: req.headers(),
    };
    match s.policy.check(&facts, s.token.is_some()) {
        Ok(()) => next.run(req).await,
        Err(refusal) => {
            *lock(&s.refused).entry(refusal.kind()).or_default() += 1;
            let what = format!(
                "refused {} {}: {}",
                req.method(),
                req.uri().path(),
                refusal.reason()
            );
            lock(&s.log).push_repeatable(s.flight.clock_s(), what);
            (
                StatusCode::FORBIDDEN,
                Json(serde_json::json!({ "error": refusal.reason(), "refused": refusal.kind() })),
            )
                .into_response()
        }
    }
}

/// The dashboard's own event lines, the newest 100.
#[derive(Default)]
pub(crate) struct ActionLog {
    /// (clock s, text, how many times in a row).
    lines: Vec<(f64, String, u64)>,
}

impl ActionLog {
    pub fn push(&mut self, t_s: f64, what: String) {
        self.lines.push((t_s, what, 1));
        let keep = self.lines.len().saturating_sub(100);
        self.lines.drain(..keep);
    }

    /// The same line as the newest only counts up, so a page that keeps sending refused
    /// requests cannot push the flight's events out of the list.
    pub fn push_repeatable(&mut self, t_s: f64, what: String) {
        match self.lines.last_mut() {
            Some(last) if last.1 == what => {
                last.0 = t_s;
                last.2 += 1;
            }
            _ => self.push(t_s, what),
        }
    }

    pub fn lines(&self) -> impl Iterator<Item = String> + '_ {
        self.lines.iter().map(|(t, what, n)| {
            if *n > 1 {
                format!("{t:.1} s dashboard: {what} (x{n})")
            } else {
                format!("{t:.1} s dashboard: {what}")
            }
        })
    }
}

/// 128 random bits from the OS, as hex.
fn new_token() -> String {
    use std::io::Read;
    let mut b = [0u8; 16];
    let from_os = std::fs::File::open("/dev/urandom").and_then(|mut f| f.read_exact(&mut b));
    if from_os.is_err() {
        // No /dev/urandom: mix the clock and the process id (still unguessable from the network
        // in practice, and printed only on this machine's console).
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map_or(0, |d| d.as_nanos());
        let x = t ^ ((std::process::id() as u128) << 64);
        b = x.to_le_bytes();
    }
    b.iter().map(|v| format!("{v:02x}")).collect()
}

pub(crate) fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}
