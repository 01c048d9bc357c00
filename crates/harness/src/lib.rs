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

pub mod bench;
pub mod camera_view;
pub mod demo;
pub mod encircle_lockstep;
pub mod encircle_report;
pub mod encircle_udp;
pub mod latency;
pub mod maps;
pub mod resilience;
pub mod rig;
pub mod stereo;
pub mod vision;
pub mod workers_bench;

/// What a simulation harness can fail with.
#[derive(Debug, thiserror::Error)]
pub enum HarnessError {
    /// Options that do not go together.
    #[error("{0}")]
    Options(String),
    /// A step failed (the simulator, a bridge, a socket), with what it was doing.
    #[error("{0}")]
    Failed(String),
    /// A socket or file failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// The driver failed (a benchmark's link).
    #[error(transparent)]
    Driver(#[from] driver::DriverError),
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] sim::SimError),
    /// A recording could not be read.
    #[error(transparent)]
    Recording(#[from] recording::RecordingError),
    /// The SLAM failed.
    #[error(transparent)]
    Slam(#[from] slam::SlamError),
    /// An address in a benchmark does not parse.
    #[error(transparent)]
    Address(#[from] std::net::AddrParseError),
    /// A number in /proc does not parse.
    #[error(transparent)]
    Number(#[from] std::num::ParseIntError),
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
    /// The case study's scenario or take-off failed.
    #[error(transparent)]
    Encircle(#[from] encircle::EncircleError),
    /// A drone refused or did not answer.
    #[error(transparent)]
    Drone(#[from] drone::DroneError),
}

/// anyhow's `Context` and `bail!` for the harness's measurement code, into [`HarnessError`].
pub(crate) mod shim {
    use crate::HarnessError;

    pub(crate) type Result<T, E = HarnessError> = std::result::Result<T, E>;

    /// Adds what was being done to an error.
    pub(crate) trait Context<T> {
        fn context(self, what: &str) -> Result<T>;
        fn with_context<S: std::fmt::Display>(self, what: impl FnOnce() -> S) -> Result<T>;
    }

    impl<T, E: std::fmt::Display> Context<T> for std::result::Result<T, E> {
        fn context(self, what: &str) -> Result<T> {
            self.map_err(|e| HarnessError::Failed(format!("{what}: {e}")))
        }
        fn with_context<S: std::fmt::Display>(self, what: impl FnOnce() -> S) -> Result<T> {
            self.map_err(|e| HarnessError::Failed(format!("{}: {e}", what())))
        }
    }

    impl<T> Context<T> for Option<T> {
        fn context(self, what: &str) -> Result<T> {
            self.ok_or_else(|| HarnessError::Failed(what.to_string()))
        }
        fn with_context<S: std::fmt::Display>(self, what: impl FnOnce() -> S) -> Result<T> {
            self.ok_or_else(|| HarnessError::Failed(what().to_string()))
        }
    }

    macro_rules! bail {
        ($($t:tt)*) => {
            return Err($crate::HarnessError::Failed(format!($($t)*)))
        };
    }
    pub(crate) use bail;
}
