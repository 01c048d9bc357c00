//! The Tello's H.264 video: datagrams in, timestamped pictures out.
//!
//! It owns Annex-B parsing and access-unit assembly ([`annexb`]), decoding with FFmpeg's
//! libavcodec ([`decoder`]), encoding as a Tello camera does ([`encoder`]), reading recorded
//! streams ([`source`]), and the per-drone receiver that hands pictures to any number of consumers
//! ([`receiver`]), and H.264 over RTP ([`rtp`]) with the RTSP that starts it ([`rtsp`]), as the
//! Anafi streams. It knows nothing of the command protocol, of control, or of what consumers do
//! with pictures.

pub mod annexb;
pub mod decoder;
pub mod encoder;
pub mod receiver;
pub mod rtp;
pub mod rtsp;
pub mod source;

pub use annexb::{AccessUnit, Assembler};
pub use decoder::{DecodeStats, Decoder, Picture};

#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    #[error("libavcodec: {0}")]
    Codec(ffmpeg_next::Error),
    #[error("this libavcodec has no H.264 decoder")]
    NoH264,
    #[error("{path}: {source}")]
    Read {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}: datagram capture truncated at byte {offset}: a record says {len} bytes, {left} remain")]
    Truncated {
        path: String,
        offset: usize,
        len: usize,
        left: usize,
    },
    #[error("picture is {got:?}, the encoder takes {want:?}")]
    Size {
        want: (usize, usize),
        got: (usize, usize),
    },
    #[error("video socket {addr}: {source}")]
    Bind {
        addr: std::net::SocketAddr,
        source: std::io::Error,
    },
}
