//! The entries of the file that the drivers take: the station's local address and port, and
//! per drone its address, local ports and SDK version (a Tello's) or its address (an Anafi's).

use std::net::{IpAddr, SocketAddr};
use std::path::PathBuf;
use tello::Sdk;

/// The Tello's own ports: commands, state, video.
pub const DEFAULT_COMMAND_PORT: u16 = 8889;
/// The local port a Tello sends its state to.
pub const DEFAULT_STATE_PORT: u16 = 8890;
/// The local port a Tello sends its H.264 video to.
pub const DEFAULT_VIDEO_PORT: u16 = 11111;

/// The station side: what the driver binds locally.
#[derive(Debug, Clone, PartialEq)]
pub struct StationAddress {
    /// Local address of the command and state sockets.
    pub bind: IpAddr,
    /// Local port commands leave from and replies return to (0: any free port).
    pub command_port: u16,
}

/// One drone.
#[derive(Debug, Clone, PartialEq)]
pub struct DroneConfig {
    /// Unique id in the swarm (the configuration's `id`).
    pub id: String,
    /// Name for people to read (defaults to the id).
    pub name: String,
    /// Where its commands go (drone, or the bridge that stands for it).
    pub address: SocketAddr,
    /// Local port its state arrives on.
    pub state_port: u16,
    /// Local port its video arrives on.
    pub video_port: u16,
    /// SDK version the drone speaks: which commands and state fields it has.
    pub sdk: Sdk,
    /// Camera calibration file, if any.
    pub camera: Option<PathBuf>,
}

/// One Anafi of the configuration.
#[derive(Debug, Clone, PartialEq)]
pub struct AnafiConfig {
    /// Unique id in the swarm (the configuration's `id`).
    pub id: String,
    /// Name for people to read (defaults to the id).
    pub name: String,
    /// The drone's address (its Wi-Fi access point's: 192.168.42.1).
    pub address: IpAddr,
    /// The local address to bind the data socket on.
    pub bind: IpAddr,
}

impl AnafiConfig {
    /// Where its camera streams: RTSP on port 554, path `/live`.
    pub fn video_url(&self) -> String {
        format!("rtsp://{}/live", SocketAddr::new(self.address, 554))
    }
}
