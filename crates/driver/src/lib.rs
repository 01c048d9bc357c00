//! The drivers: the async link to Tello drones (sockets, reply pairing, retries, keepalive, link
//! statistics) and to Parrot Anafis ([`anafi`]: ARSDK's handshake and frames, acknowledged
//! commands, an inner velocity loop over attitude piloting), both behind [`drone::Drone`].
//!
//! It owns everything between a typed [`tello::Command`] and a UDP datagram, and knows nothing of
//! control, video or the simulator: a real drone, a bridge and a simulated drone look the same.
//!
//! # Brief overview
//! - [`Swarm::open`] binds the station's sockets for a [`station::StationAddress`] and its
//!   [`station::DroneConfig`]s (the configuration file fills them in): one command socket
//!   for every drone (replies are told apart by source address) and one state socket per local
//!   state port (datagrams told apart by source IP). One drone and many go through the same code.
//! - [`Tello`] is one drone's handle. [`Tello::send`] keeps one command outstanding, checks its
//!   arguments before anything is sent, gives each command a timeout that fits it (a
//!   `forward 500` at 10 cm/s waits over 50 s), retries only commands that are safe to repeat and
//!   pairs replies through [`pairing`], so late and duplicate replies are dropped, never
//!   mistaken for the next command's. [`Tello::rc`] sends stick input without waiting,
//!   rate-limited; a keepalive task re-sends the last stick input before the drone's 15 s
//!   auto-land.
//! - [`Tello::state`] is the latest state datagram with its receive time; [`Tello::stats`] gives
//!   [`drone::LinkStats`] (RTT, reply loss, state rate and age, connection state).
//! - [`Tello`] implements [`drone::Drone`], the interface the flight layer flies every family
//!   through; a velocity setpoint becomes `rc` sticks through the drone's identified response.

#![warn(missing_docs)]

pub mod anafi;
pub mod evidence;
mod interface;
mod link;
pub mod motion;
pub mod pairing;
mod stats;

pub use self::anafi::Anafi;
/// The entries of the configuration file the drivers take (defined in `config`).
pub use config::{AnafiConfig, DroneConfig, StationAddress};
pub use link::{DriverError, LinkOptions, StateSample, Swarm, Tello};
