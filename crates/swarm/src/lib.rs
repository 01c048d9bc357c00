//! What every front end of a swarm shares, written once: the CLI's mission files and standard
//! input, the web dashboard and the demo all call it.
//!
//! - [`select`]: which drones a command is for (`all`, `d1,d2`, or the dashboard's JSON).
//! - [`letters`]: the built-in letters placed in front of a drone, flown to their start.
//! - [`gains`]: one validated edit of the controller's settings, from `KEY=VALUE` words or JSON.
//! - [`command`]: the swarm command language (`takeoff all`, `letter all NTU`, ...), its parser
//!   and the mission runner that executes it against a [`flight::Flight`].
//! - [`pose`]: pose sources over the network: a simulator's truth, a tracker's datagrams.
//! - [`sdk_mission`]: mission files of SDK commands per drone (`airswarm mission`), flown by
//!   every drone at once, with the progress handed to the front end.
//! - [`mixed`]: every drone of a configuration file, Tello or Anafi, opened as a `Drone`.
//!
//! It knows drones by their ids and flies them through [`flight::Flight`] (SDK missions through
//! the driver); it knows nothing of HTTP or terminals (the runners hand their progress to the
//! caller to show) nor of how the driver pairs a datagram with its reply.

pub mod command;
pub mod gains;
pub mod letters;
pub mod mixed;
pub mod pose;
pub mod sdk_mission;
pub mod select;

pub use command::{Mission, SwarmCommand};
pub use gains::GainEdit;
pub use select::Selection;

#[derive(Debug, thiserror::Error)]
pub enum SwarmError {
    #[error("no drone {id:?} (have {have})")]
    UnknownDrone { id: String, have: String },
    #[error("no drones selected")]
    NoneSelected,
    #[error("no built-in letter {0:?} (have N, T, U, I, L, V, Z)")]
    NoLetter(char),
    #[error("no letters")]
    NoLetters,
    #[error("{0}: not flying under position control, or no pose")]
    NotHolding(String),
    #[error("gains: {0}")]
    Gains(String),
    #[error("{0}")]
    Syntax(String),
    #[error(transparent)]
    Trajectory(#[from] control::trajectory::TrajectoryError),
    #[error(transparent)]
    Flight(#[from] flight::FlightError),
    #[error("{path}: {why}")]
    MissionFile { path: String, why: String },
    #[error(transparent)]
    Driver(#[from] driver::DriverError),
    #[error("{0}")]
    Failed(String),
}
