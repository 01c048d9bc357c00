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

#![warn(missing_docs)]

pub mod margins;
pub mod pd;
pub mod safety;
pub mod trajectory;

pub use margins::{AxisLoop, Margins};
pub use pd::{ControllerConfig, Gains, PdController, Reference, Target};

pub use geometry::{BodyVelocity, Pose, Vec3};

/// Where poses come from, defined beside the Drone interface: the controller reads them.
pub use drone::{PoseSample, PoseSource, PoseStats};
