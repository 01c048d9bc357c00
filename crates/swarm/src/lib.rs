//! What every front end of a swarm shares, written once: the CLI's mission files and standard
//! input, the web dashboard and the demo all call it.
//!
//! - [`select`]: which drones a command is for (`all`, `d1,d2`, or the dashboard's JSON).
//! - [`letters`]: the built-in letters placed in front of a drone, flown to their start.
//! - [`gains`]: one validated edit of the controller's settings, from `KEY=VALUE` words or JSON.
//! - [`command`]: the swarm command language (`takeoff all`, `letter all NTU`, ...), its parser
//!   and the mission runner that executes it against a [`flight::Flight`].
//! - [`pose`]: pose sources over the network: a simulator's truth, a tracker's datagrams.
//! - [`rig`]: a simulated swarm flown by the real stack on degraded truth (the demo's and the
//!   closed-loop tests').
//!
//! It knows drones by their ids and flies them through [`flight::Flight`]; it knows nothing of
//! the Tello protocol, HTTP or terminals (the runner hands its progress lines to the caller to
//! print).

pub mod command;
pub mod gains;
pub mod letters;
pub mod pose;
pub mod rig;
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
    #[error("{0}")]
    Failed(String),
}
