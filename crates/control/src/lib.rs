//! Position control for drones that only take body-frame velocity: the paper's PD controller,
//! references (hover points, waypoint lists, time-parameterised trajectories), the built-in
//! letters and formations, and the safety checks.
//!
//! It knows poses and time, not sockets: a [`PoseSource`] hands it poses, and it returns a
//! [`BodyVelocity`] that the drone's driver turns into its sticks (through
//! `identify::Response::sticks_for`). It never knows whether a pose came from the simulator, a
//! camera or motion capture.
//!
//! # Layout
//! - [`pd`]: the controller, exactly as the paper defines it.
//! - [`trajectory`]: waypoints with arrival tolerances, minimum-jerk piecewise polynomials,
//!   letters, formation offsets, trajectory files.
//! - [`safety`]: geofence and minimum separation.
//! - [`margins`]: gain and phase margins of the loop against the drone's identified response.

pub mod margins;
pub mod pd;
pub mod safety;
pub mod trajectory;

pub use margins::{AxisLoop, Margins};
pub use pd::{ControllerConfig, Gains, PdController, Reference, Target};

pub use geometry::{BodyVelocity, Pose, Vec3};
use std::time::Instant;

/// A pose with the time it was measured (not received): its age is what matters to control.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    pub pose: Pose,
    pub measured: Instant,
}

/// Anything that knows where a drone is: the simulator's true pose, visual relocalization, an
/// external tracker.
pub trait PoseSource: Send + Sync {
    /// The newest pose, if any has ever been known.
    fn latest(&self) -> Option<PoseSample>;
}
