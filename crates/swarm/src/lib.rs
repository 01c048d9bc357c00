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

#![warn(missing_docs)]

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

/// Why a swarm command, edit or mission was refused or failed.
#[derive(Debug, thiserror::Error)]
pub enum SwarmError {
    /// A selection names a drone the swarm does not have.
    #[error("no drone {id:?} (have {have})")]
    UnknownDrone {
        /// The id asked for.
        id: String,
        /// The swarm's ids, joined by commas, for the message.
        have: String,
    },
    /// A selection that resolves to no drone (an empty list).
    #[error("no drones selected")]
    NoneSelected,
    /// A letter with no built-in stroke.
    #[error("no built-in letter {0:?} (have N, T, U, I, L, V, Z)")]
    NoLetter(char),
    /// A letter command with no letters in it.
    #[error("no letters")]
    NoLetters,
    /// The drone (by id) has no point it holds, so a letter cannot be placed in front of it.
    #[error("{0}: not flying under position control, or no pose")]
    NotHolding(String),
    /// A gain edit that does not parse or whose values are out of range.
    #[error("gains: {0}")]
    Gains(String),
    /// A command line or mission that does not parse, or names a drone the configuration lacks.
    #[error("{0}")]
    Syntax(String),
    /// A trajectory file that could not be read or parsed, or points or a speed that make no
    /// trajectory.
    #[error(transparent)]
    Trajectory(#[from] control::trajectory::ReferencePathError),
    /// The flight refused or failed a command.
    #[error(transparent)]
    Flight(#[from] flight::FlightError),
    /// A line of a script failed; nothing after it ran.
    #[error("{line}: {text}: {source}")]
    Line {
        /// The line's number, from 1.
        line: usize,
        /// The line, trimmed.
        text: String,
        /// Why it failed.
        source: Box<SwarmError>,
    },
    /// A mission file that could not be read or is not a valid mission.
    #[error("{path}: {why}")]
    MissionFile {
        /// The file, as given.
        path: String,
        /// The I/O or TOML error.
        why: String,
    },
    /// The driver failed: a socket that would not bind, a command not sent, unanswered or
    /// refused, an id it does not know.
    #[error(transparent)]
    Driver(#[from] driver::DriverError),
    /// A command that ran but did not succeed (e.g. take-off failed on some drones).
    #[error("{0}")]
    Failed(String),
}
