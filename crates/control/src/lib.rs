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
use std::time::Instant;

/// A pose with the time it was measured (not received): its age is what matters to control.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    /// The drone's pose in the world frame.
    pub pose: Pose,
    /// When the pose was measured (the picture taken, the tracker sampled).
    pub measured: Instant,
}

/// How a pose source that solves pictures is doing (visual relocalization): pictures it tried,
/// pictures it localized, and the inliers of those, counted as it goes and read by whoever
/// shows them.
#[derive(Debug, Default)]
pub struct PoseStats {
    /// Pictures the source tried to localize.
    pub frames: std::sync::atomic::AtomicU64,
    /// Pictures it localized.
    pub localized: std::sync::atomic::AtomicU64,
    /// Inliers summed over the localized pictures.
    pub inliers: std::sync::atomic::AtomicU64,
}

impl PoseStats {
    /// (pictures tried, the share localized, mean inliers of the localized ones).
    pub fn summary(&self) -> (u64, f64, f64) {
        use std::sync::atomic::Ordering::Relaxed;
        let (n, ok) = (self.frames.load(Relaxed), self.localized.load(Relaxed));
        let inliers = self.inliers.load(Relaxed);
        (
            n,
            ok as f64 / n.max(1) as f64,
            inliers as f64 / ok.max(1) as f64,
        )
    }
}

/// Anything that knows where a drone is: the simulator's true pose, visual relocalization, an
/// external tracker.
pub trait PoseSource: Send + Sync {
    /// The newest pose, if any has ever been known.
    fn latest(&self) -> Option<PoseSample>;
}

#[cfg(test)]
mod pose_stats_tests {
    use super::PoseStats;
    use std::sync::atomic::Ordering::Relaxed;

    #[test]
    fn the_summary_is_the_share_and_mean_and_empty_is_zero() {
        let s = PoseStats::default();
        assert_eq!(s.summary(), (0, 0.0, 0.0));
        s.frames.store(8, Relaxed);
        s.localized.store(6, Relaxed);
        s.inliers.store(600, Relaxed);
        assert_eq!(s.summary(), (8, 0.75, 100.0));
    }
}
