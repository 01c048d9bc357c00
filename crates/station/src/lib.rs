//! The ground station as a library: what `airswarm run` and `demo` do, for a user's own Rust
//! program to call (the examples in `examples/` do).
//!
//! - [`station`]: a swarm opened from its configuration file with its pose sources, video,
//!   live relocalization, dashboard and ROS 2 ([`Station`], [`StationOptions`]).
//! - [`vision`]: the vision rig, every drone's video relocalized against the shared map into
//!   its pose source, relocalized here or on workers (`livereloc`).
//! - [`letters`]: the letters flight (take off, fly each drone's letter at once, land) and its
//!   report (summary, paths, plots).
//! - [`calibrate`]: a drone's response identified from its telemetry logs, with the loop's
//!   margins on it.
//! - [`ros`], [`dashboard`]: ROS 2 with its recording, and the web dashboard, as both front
//!   ends start them.
//!
//! It flies any [`drone::Drone`] through [`flight::Flight`], real or simulated alike: it must not
//! know the simulator (simulation-only rigs are `airswarm-harness`'s) nor terminals (progress
//! is handed to a `say` callback; the caller prints it).
#![warn(missing_docs)]

pub mod calibrate;
pub mod dashboard;
pub mod letters;
pub mod ros;
pub mod station;
pub mod vision;

pub use station::{PoseInputs, Station, StationOptions};

/// What can stop a station.
#[derive(Debug, thiserror::Error)]
pub enum StationError {
    /// Options that do not go together.
    #[error("{0}")]
    Options(String),
    /// A drone could not be opened or a swarm command failed.
    #[error(transparent)]
    Swarm(#[from] swarm::SwarmError),
    /// A socket the station needs could not be bound.
    #[error("binding {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: std::net::SocketAddr,
        /// Why.
        source: std::io::Error,
    },
    /// A video receiver could not start.
    #[error(transparent)]
    Video(#[from] video::VideoError),
    /// The camera calibration could not be read.
    #[error(transparent)]
    Camera(#[from] camera::CameraError),
    /// The map could not be loaded for relocalization.
    #[error(transparent)]
    Live(#[from] livereloc::LiveError),
    /// Relocalizing on workers could not start.
    #[error(transparent)]
    Workers(#[from] livereloc::WorkerError),
    /// ROS 2 could not start.
    #[error(transparent)]
    Ros(#[from] ::ros::RosError),
    /// The recording could not be written.
    #[error(transparent)]
    Record(#[from] ::ros::record::RecordError),
    /// A report file could not be written.
    #[error("writing {path}: {source}")]
    Write {
        /// The file.
        path: std::path::PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// A flight step failed for a reason the flight layer reports.
    #[error(transparent)]
    Flight(#[from] flight::FlightError),
}

/// One SDK command sent to one Tello of a configuration, and its answer.
pub struct SdkAnswer {
    /// The command as parsed.
    pub command: tello::Command,
    /// The drone's reply (`None` for a command it never answers).
    pub reply: Option<tello::Reply>,
    /// The round trip.
    pub ms: f64,
}

/// Sends `text` (an SDK command, e.g. `battery?`) to the Tello `id` of `cfg`, entering SDK mode
/// first unless it is `command` itself (`airswarm drone`).
pub async fn sdk_command(
    cfg: &config::SwarmConfig,
    id: &str,
    text: &str,
) -> Result<SdkAnswer, StationError> {
    let d = cfg
        .drone(id)
        .ok_or_else(|| StationError::Options(format!("no Tello {id:?} in the configuration")))?;
    let command = tello::Command::parse(text.as_bytes(), d.sdk)
        .map_err(|e| StationError::Options(format!("{text:?}: {e}")))?;
    let swarm = driver::Swarm::open(
        &cfg.station,
        std::slice::from_ref(d),
        driver::LinkOptions::default(),
    )
    .await
    .map_err(swarm::SwarmError::from)?;
    let drone = swarm.drone(id).map_err(swarm::SwarmError::from)?;
    if command != tello::Command::Command {
        drone.connect().await.map_err(swarm::SwarmError::from)?;
    }
    let t = std::time::Instant::now();
    let reply = drone
        .send(&command)
        .await
        .map_err(swarm::SwarmError::from)?;
    Ok(SdkAnswer {
        command,
        reply,
        ms: t.elapsed().as_secs_f64() * 1000.0,
    })
}
