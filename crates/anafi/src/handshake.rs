//! The connection handshake: the controller opens TCP port 44444 of the drone and sends one JSON
//! object; the drone answers one JSON object (ARSDK's device side ends it with a NUL) and both
//! close the connection. From then on they talk UDP: the controller sends to the drone's
//! `c2d_port`, the drone to the controller's `d2c_port`.

use serde::{Deserialize, Serialize};

/// The TCP port a drone listens on for the handshake.
pub const PORT: u16 = 44444;
/// The port ARSDK drones take commands on unless they say otherwise.
pub const DEFAULT_C2D_PORT: u16 = 54321;

/// Why a handshake message could not be read, or the drone's answer was a refusal.
#[derive(Debug, thiserror::Error)]
pub enum HandshakeError {
    /// The bytes are not the JSON object expected.
    #[error("handshake: not JSON ({0})")]
    Json(#[from] serde_json::Error),
    /// The drone answered with this non-zero status.
    #[error("handshake: the drone refused the connection (status {0})")]
    Refused(i32),
    /// The drone accepted without saying which UDP port it takes commands on.
    #[error("handshake: the drone accepted but gave no c2d_port")]
    NoPort,
}

/// What the controller sends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConnectRequest {
    /// The local UDP port the drone is to send to.
    pub d2c_port: u16,
    /// The controller's name (ARSDK-NG's backend sends e.g. "olympe"); empty if absent.
    #[serde(default)]
    pub controller_name: String,
    /// The controller's type (e.g. "desktop"); empty if absent.
    #[serde(default)]
    pub controller_type: String,
    /// The drone's serial, if the controller wants only that one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub device_id: Option<String>,
    /// The controller's QoS mode (0: none), passed through and not interpreted here.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qos_mode: Option<i32>,
    /// Frame protocol versions the controller speaks (ARSDK-NG adds them; absent: 1 only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub proto_v_min: Option<u32>,
    /// The highest frame protocol version the controller speaks (absent: 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub proto_v_max: Option<u32>,
}

/// What the drone answers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConnectResponse {
    /// 0: accepted; anything else refuses.
    pub status: i32,
    /// The drone's UDP port for commands; required when it accepts.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c2d_port: Option<u16>,
    /// ARStream (v1 video) fragment size, bytes (an Anafi says 65000).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arstream_fragment_size: Option<u32>,
    /// ARStream (v1 video) fragments per frame at most (an Anafi says 4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arstream_fragment_maximum_number: Option<u32>,
    /// ARStream (v1 video) acknowledgement interval (an Anafi says -1: none).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub arstream_max_ack_interval: Option<i32>,
    /// The drone's port for firmware updates (an Anafi says 51).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c2d_update_port: Option<u16>,
    /// The drone's port for user files (an Anafi says 21).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub c2d_user_port: Option<u16>,
    /// The drone's QoS mode (0: none; an Anafi says 0).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub qos_mode: Option<i32>,
    /// The frame protocol version chosen; absent means 1 (the 7-byte header this crate speaks).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub proto_v: Option<u32>,
}

impl ConnectResponse {
    /// An Anafi's acceptance, data on `c2d_port`, frame protocol 1.
    pub fn accept(c2d_port: u16) -> ConnectResponse {
        ConnectResponse {
            status: 0,
            c2d_port: Some(c2d_port),
            arstream_fragment_size: Some(65000),
            arstream_fragment_maximum_number: Some(4),
            arstream_max_ack_interval: Some(-1),
            c2d_update_port: Some(51),
            c2d_user_port: Some(21),
            qos_mode: Some(0),
            proto_v: Some(1),
        }
    }

    /// The bytes a drone writes back: the JSON and its NUL.
    pub fn to_bytes(&self) -> Vec<u8> {
        let mut v = serde_json::to_vec(self).unwrap_or_default();
        v.push(0);
        v
    }

    /// The drone's answer, trailing NULs allowed; the port to send to if it accepted.
    pub fn parse(bytes: &[u8]) -> Result<(ConnectResponse, u16), HandshakeError> {
        let r: ConnectResponse = serde_json::from_slice(trim_nul(bytes))?;
        if r.status != 0 {
            return Err(HandshakeError::Refused(r.status));
        }
        let port = r.c2d_port.ok_or(HandshakeError::NoPort)?;
        Ok((r, port))
    }
}

impl ConnectRequest {
    /// The bytes a controller writes: the JSON object, without a NUL.
    pub fn to_bytes(&self) -> Vec<u8> {
        serde_json::to_vec(self).unwrap_or_default()
    }

    /// A controller's request, trailing NULs allowed.
    pub fn parse(bytes: &[u8]) -> Result<ConnectRequest, HandshakeError> {
        Ok(serde_json::from_slice(trim_nul(bytes))?)
    }
}

fn trim_nul(bytes: &[u8]) -> &[u8] {
    let end = bytes.iter().rposition(|b| *b != 0).map_or(0, |i| i + 1);
    &bytes[..end]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_arsdk_ng_request_and_an_anafi_answer_parse() {
        // What ARSDK-NG's controller backend sends (its own field names and order).
        let req = br#"{ "controller_name": "olympe", "controller_type": "desktop", "d2c_port": 9988, "qos_mode": 0, "proto_v_min": 1, "proto_v_max": 3 }"#;
        let r = ConnectRequest::parse(req).unwrap();
        assert_eq!((r.d2c_port, r.proto_v_max), (9988, Some(3)));
        let answer = ConnectResponse::accept(54321).to_bytes();
        assert_eq!(answer.last(), Some(&0));
        let (resp, port) = ConnectResponse::parse(&answer).unwrap();
        assert_eq!((port, resp.proto_v), (54321, Some(1)));
        assert!(matches!(
            ConnectResponse::parse(br#"{"status": -1}"#),
            Err(HandshakeError::Refused(-1))
        ));
        assert!(matches!(
            ConnectResponse::parse(br#"{"status": 0}"#),
            Err(HandshakeError::NoPort)
        ));
        assert!(ConnectRequest::parse(b"\x00\xff{").is_err());
    }
}
