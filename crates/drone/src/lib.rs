//! The Drone interface: what flying any drone needs, whatever drone it is.
//!
//! It owns the [`Drone`] trait and the types it speaks in: [`DroneError`], [`Connection`],
//! [`LinkStats`], [`Telemetry`] and [`VideoSource`]; and beside it the pose a drone is flown
//! on: [`PoseSource`] (anything that knows where a drone is), its [`PoseSample`]s and the
//! [`PoseStats`] of a source that solves pictures. The flight layer, the dashboard, the ROS node
//! and the encirclement world hold `Arc<dyn Drone>`, so a swarm of Tellos, Anafis or both, real
//! or simulated, is flown by the same code above this crate (Crazyswarm2's one interface for sim
//! and hardware).
//!
//! It must not know any protocol (the Tello SDK, ARSDK), socket, simulator or controller: a
//! driver crate implements the trait for its family. What only the Tello does (its SDK text
//! commands and state string, which tello_ros exposes) is the extension trait [`TelloSdk`],
//! reached through [`Drone::tello_sdk`], so a front end needs no driver to use it; anything else
//! family-specific stays in the driver, reached by [`Drone::as_any`] downcasting.

#![warn(missing_docs)]

use geometry::BodyVelocity;
use std::any::Any;
use std::future::Future;
use std::net::SocketAddr;
use std::pin::Pin;
use std::time::{Duration, Instant};

/// What a [`Drone`]'s waiting calls return: a boxed future, so the trait stays object-safe.
pub type DroneFuture<'a, T> = Pin<Box<dyn Future<Output = Result<T, DroneError>> + Send + 'a>>;

/// The drone families AirSwarm flies (a configuration file's `kind`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Family {
    /// DJI/Ryze Tello and Tello EDU: the UDP text SDK.
    Tello,
    /// Parrot Anafi: ARSDK.
    Anafi,
}

impl Family {
    /// The family's name as a configuration file's `kind` spells it (`"tello"`, `"anafi"`).
    pub fn name(self) -> &'static str {
        match self {
            Family::Tello => "tello",
            Family::Anafi => "anafi",
        }
    }
}

impl std::fmt::Display for Family {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Why a [`Drone`] call failed.
#[derive(Debug, thiserror::Error)]
pub enum DroneError {
    /// The drone never answered the command, however many times it was sent.
    #[error("{command}: no reply from drone {drone} after {attempts} tries over {waited:?}")]
    Timeout {
        /// The drone's configuration id.
        drone: String,
        /// The command, as sent.
        command: String,
        /// How many times it was sent.
        attempts: u32,
        /// Time from the first send until giving up.
        waited: Duration,
    },
    /// The drone answered, but not with success.
    #[error("{command}: drone {drone} answered {reply:?}")]
    Refused {
        /// The drone's configuration id.
        drone: String,
        /// The command, as sent.
        command: String,
        /// The drone's answer, as text.
        reply: String,
    },
    /// A `stop` ended the motion before it finished.
    #[error("{command}: cancelled by stop")]
    Cancelled {
        /// The command that was cancelled.
        command: String,
    },
    /// The drone's family has no such capability.
    #[error("drone {drone} ({family}) cannot {what}")]
    Unsupported {
        /// The drone's configuration id.
        drone: String,
        /// Its family.
        family: Family,
        /// What was asked of it, as a verb phrase ("stream video").
        what: &'static str,
    },
    /// Anything else the driver reports (a socket that cannot be bound, a command that fails
    /// its own checks before anything is sent): the driver's own error, kept whole.
    #[error(transparent)]
    Link(Box<dyn std::error::Error + Send + Sync>),
}

/// Where the link to a drone stands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Connection {
    /// `connect` was never called, has not finished, or failed (no telemetry ever arrived).
    #[default]
    Disconnected,
    /// Connected, telemetry fresh.
    Connected,
    /// Was connected; no telemetry for longer than the driver's timeout.
    Lost,
}

/// A snapshot of one drone's link. Every family counts commands, datagrams, replies and
/// telemetry; the motion-evidence counters (`lost_motions_resent` to `hidden_motions`) belong to
/// links whose motions answer only when done (the Tello's) and stay zero elsewhere.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinkStats {
    /// Where the link stands now.
    pub connection: Connection,
    /// Commands the API was asked to send (each counted once, however many tries).
    pub commands: u64,
    /// Command datagrams sent, retries and stick input included.
    pub datagrams_sent: u64,
    /// Command datagrams sent again after a try got no reply in time.
    pub retries: u64,
    /// Commands given up on after every try went unanswered.
    pub timeouts: u64,
    /// Replies paired with the command they answer.
    pub replies: u64,
    /// Replies that fit no outstanding command and were dropped.
    pub stale_replies: u64,
    /// Late replies to commands that had timed out, absorbed so they pair with nothing.
    pub late_replies: u64,
    /// Reply datagrams that could not be parsed.
    pub malformed_replies: u64,
    /// `forced stop` notices received (a motion ended by `stop`).
    pub forced_stops: u64,
    /// Stick (velocity) commands sent: the Tello's `rc`, the Anafi's PCMD.
    pub rc_sent: u64,
    /// Stick commands sent only to keep an idle link from timing out.
    pub keepalives: u64,
    /// Motions sent again because the state stream showed the drone never started them.
    pub lost_motions_resent: u64,
    /// Motions taken as done from the state stream because their reply never came.
    pub inferred_completions: u64,
    /// Commands refused as busy right after an inferred completion, re-sent.
    pub busy_retries: u64,
    /// Motions whose start could have fallen in a state gap: never sent again, to be safe.
    pub hidden_motions: u64,
    /// Times the link was re-established after telemetry silence.
    pub reconnects: u64,
    /// Fraction of command datagrams that got no reply in time.
    pub reply_loss: f64,
    /// Round-trip time of instant commands (not motions, which answer when done).
    pub rtt_last_ms: Option<f64>,
    /// Mean round-trip time, ms.
    pub rtt_mean_ms: Option<f64>,
    /// Median of the recent round-trip times, ms.
    pub rtt_p50_ms: Option<f64>,
    /// Longest round-trip time, ms.
    pub rtt_max_ms: Option<f64>,
    /// Telemetry messages received.
    pub states: u64,
    /// Telemetry messages dropped as malformed.
    pub malformed_states: u64,
    /// Telemetry messages per second over the last two seconds.
    pub state_rate_hz: f64,
    /// Time since the last telemetry message.
    pub state_age_ms: Option<f64>,
}

/// What every family reports of itself, in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Telemetry {
    /// Battery charge, percent (0 to 100).
    pub battery_pct: i32,
    /// Height above the take-off point.
    pub height_m: f64,
    /// Roll angle as the drone reports it, degrees.
    pub roll_deg: f64,
    /// Pitch angle as the drone reports it, degrees.
    pub pitch_deg: f64,
    /// Heading as the drone reports it (its own zero), clockwise positive.
    pub yaw_deg: f64,
    /// Velocity as the drone estimates it, in its own reporting frame.
    pub velocity_m_s: [f64; 3],
    /// Downward range to the ground, where the drone has a range sensor.
    pub range_m: Option<f64>,
    /// The lowest and highest of the drone's temperature readings, where it reports them.
    pub temperature_c: Option<[f64; 2]>,
}

/// One telemetry message with its receive time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TelemetrySample {
    /// The message's contents.
    pub telemetry: Telemetry,
    /// When it was received (monotonic clock).
    pub received: Instant,
    /// Receive time as Unix seconds, for recordings.
    pub unix_s: f64,
    /// Number of this message in the drone's stream (1 = first): a new number is a new sample.
    pub seq: u64,
}

/// Where a drone's camera stream can be received once [`Drone::start_video`] has started it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum VideoSource {
    /// Raw H.264 in UDP datagrams arriving at this local address (the Tello's stream).
    UdpH264 {
        /// The local address to bind and receive on.
        local: SocketAddr,
    },
    /// An RTSP URL (RTP H.264: the Anafi's stream).
    Rtsp {
        /// The stream's `rtsp://` URL.
        url: String,
    },
}

/// One drone, whatever its family, real or simulated.
///
/// Calls that wait for the drone return a [`DroneFuture`]; the velocity setpoint does not wait
/// (it is sent at the control rate, and the driver keeps the drone's link alive between setpoints).
pub trait Drone: Send + Sync + 'static {
    /// The configuration's id, unique in a swarm.
    fn id(&self) -> &str;
    /// Which family the drone belongs to.
    fn family(&self) -> Family;
    /// Where its commands go (the drone, or the bridge that stands for it), for people to read.
    fn address(&self) -> String;
    /// Opens the drone's command mode and waits for its first telemetry.
    fn connect(&self) -> DroneFuture<'_, ()>;
    /// Returns once the drone is hovering.
    fn takeoff(&self) -> DroneFuture<'_, ()>;
    /// Returns once the drone is on the ground.
    fn land(&self) -> DroneFuture<'_, ()>;
    /// Stops the motors at once, wherever the drone is.
    fn emergency(&self) -> DroneFuture<'_, ()>;
    /// Flies at this body velocity (x forward, y left, z up, yaw rate counter-clockwise) until the
    /// next setpoint; zero hovers. The driver turns it into its family's stick or attitude
    /// command through [`Drone::response`].
    fn set_velocity(&self, v: &BodyVelocity) -> Result<(), DroneError>;
    /// How this drone answers a velocity setpoint (dead time, lag, stick curve), which the
    /// controller designs its feedforward on and the driver inverts.
    fn response(&self) -> &identify::Response;
    /// The newest telemetry, if any arrived.
    fn telemetry(&self) -> Option<TelemetrySample>;
    /// Where the link stands now.
    fn connection(&self) -> Connection;
    /// A snapshot of the link's counters and timings.
    fn link_stats(&self) -> LinkStats;
    /// Starts the camera stream and says where to receive it.
    fn start_video(&self) -> DroneFuture<'_, VideoSource>;
    /// The Tello SDK's text interface, for a drone that speaks it; `None` for other families.
    fn tello_sdk(&self) -> Option<&dyn TelloSdk> {
        None
    }
    /// For what only one driver does (mission pads): downcast to the driver's type.
    fn as_any(&self) -> &dyn Any;
}

/// What only a drone speaking the Tello SDK's text does: raw SDK commands (tello_ros's
/// `tello_action`) and its own state string (`flight_data`). The driver implements it; front
/// ends reach it through [`Drone::tello_sdk`] without knowing the driver.
pub trait TelloSdk: Send + Sync {
    /// The SDK version the drone speaks (which commands and state fields it has).
    fn sdk(&self) -> tello::Sdk;
    /// The newest state string, parsed, with its receive time as Unix seconds.
    fn state_string(&self) -> Option<(tello::State, f64)>;
    /// Sends one SDK command and waits for the answer (`None` for a command the drone never
    /// answers). The future owns what it needs, so a caller may spawn it.
    fn send_sdk(&self, cmd: tello::Command) -> DroneFuture<'static, Option<tello::Reply>>;
}

/// A pose with the time it was measured (not received): its age is what matters to control.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseSample {
    /// The drone's pose in the world frame.
    pub pose: geometry::Pose,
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
    /// Time spent solving, summed over the pictures tried, microseconds.
    pub solve_us: std::sync::atomic::AtomicU64,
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
