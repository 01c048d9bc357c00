//! What the driver needs to reach drones: the station's local address and port, and per drone
//! its address, local ports and SDK version. The configuration file (`config`) fills these in.

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use tello::Sdk;

/// The Tello's own ports: commands, state, video.
pub const DEFAULT_COMMAND_PORT: u16 = 8889;
pub const DEFAULT_STATE_PORT: u16 = 8890;
pub const DEFAULT_VIDEO_PORT: u16 = 11111;

/// The station side: what the driver binds locally.
#[derive(Debug, Clone, PartialEq)]
pub struct Station {
    pub bind: IpAddr,
    pub command_port: u16,
}

/// One drone.
#[derive(Debug, Clone, PartialEq)]
pub struct DroneConfig {
    pub id: String,
    pub name: String,
    /// Where its commands go (drone, or the bridge that stands for it).
    pub address: SocketAddr,
    /// Local port its state arrives on.
    pub state_port: u16,
    /// Local port its video arrives on.
    pub video_port: u16,
    pub sdk: Sdk,
    pub camera: Option<PathBuf>,
}
