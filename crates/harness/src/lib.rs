//! What only simulations need, kept out of the front ends and the station: the simulated-swarm
//! rig the demo and the closed-loop tests fly, and the encirclement case study's two simulated
//! worlds.
//!
//! - [`rig`]: simulated drones on loopback flown by the real stack (driver over UDP, one
//!   closed-loop controller per drone) on degraded truth or on poses the caller publishes.
//! - [`encircle_udp`]: the encirclement flown over UDP against simulated Tellos, in real time;
//!   [`encircle_lockstep`]: the same in the simulator's virtual time.
//!
//! It is the only library crate that links the simulator (`sim`); the dashboard, the ROS node
//! and the station never do. It must not know terminals or file formats of reports.
#![warn(missing_docs)]

pub mod demo;
pub mod encircle_lockstep;
pub mod encircle_udp;
pub mod latency;
pub mod maps;
pub mod resilience;
pub mod rig;
pub mod stereo;
pub mod vision;

/// What a simulation harness can fail with.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    /// Options that do not go together.
    #[error("{0}")]
    Options(String),
    /// A step failed (the simulator, a bridge, a socket), with what it was doing.
    #[error("{0}")]
    Failed(String),
    /// The simulated swarm or a swarm command failed.
    #[error(transparent)]
    Swarm(#[from] swarm::SwarmError),
    /// The station's part (video, relocalization, ROS, the report) failed.
    #[error(transparent)]
    Station(#[from] station::StationError),
    /// A mapping session failed.
    #[error(transparent)]
    Mapping(#[from] mapping::MappingError),
    /// A recording could not be written.
    #[error(transparent)]
    Record(#[from] ros::record::RecordError),
    /// A map file could not be read or written.
    #[error(transparent)]
    MapFile(#[from] map::file::MapFileError),
    /// A flight step failed.
    #[error(transparent)]
    Flight(#[from] flight::FlightError),
    /// A drone refused or did not answer.
    #[error(transparent)]
    Drone(#[from] drone::DroneError),
}
