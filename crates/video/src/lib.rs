//! The Tello's H.264 video: datagrams in, timestamped pictures out.
//!
//! It owns Annex-B parsing and access-unit assembly ([`annexb`]), decoding with FFmpeg's
//! libavcodec ([`decoder`]), encoding as a Tello camera does ([`encoder`]), reading recorded
//! streams ([`source`]), and the per-drone receiver that hands pictures to any number of consumers
//! ([`receiver`]), and H.264 over RTP ([`rtp`]) with the RTSP that starts it ([`rtsp`]), as the
//! Anafi streams. It knows nothing of the command protocol, of control, or of what consumers do
//! with pictures.

#![warn(missing_docs)]

pub mod annexb;
pub mod decoder;
pub mod encoder;
pub mod receiver;
pub mod rtp;
pub mod rtsp;
pub mod source;

pub use annexb::{AccessUnit, Assembler};
pub use decoder::{DecodeStats, Decoder, Picture};

/// Why video could not be decoded, encoded, read or received.
#[derive(Debug, thiserror::Error)]
pub enum VideoError {
    /// libavcodec failed to set up or open a codec.
    #[error("libavcodec: {0}")]
    Codec(ffmpeg_next::Error),
    /// The linked libavcodec lacks the H.264 decoder (or, for the encoder, libx264).
    #[error("this libavcodec has no H.264 decoder")]
    NoH264,
    /// A recorded stream could not be read.
    #[error("{path}: {source}")]
    Read {
        /// The file.
        path: String,
        /// The I/O error.
        source: std::io::Error,
    },
    /// A length-prefixed datagram capture ends inside a record.
    #[error("{path}: datagram capture truncated at byte {offset}: a record says {len} bytes, {left} remain")]
    Truncated {
        /// The file.
        path: String,
        /// Byte offset of the truncated record.
        offset: usize,
        /// Bytes the record claims (4 where its length prefix itself is cut).
        len: usize,
        /// Bytes left in the file after the prefix (or, for a cut prefix, from the offset).
        left: usize,
    },
    /// A picture given to the encoder is not its size (or its planes are short).
    #[error("picture is {got:?}, the encoder takes {want:?}")]
    Size {
        /// The encoder's (width, height), pixels.
        want: (usize, usize),
        /// The picture's (width, height), pixels.
        got: (usize, usize),
    },
    /// The video socket could not be bound (or the decoder thread not started).
    #[error("video socket {addr}: {source}")]
    Bind {
        /// The address asked for.
        addr: std::net::SocketAddr,
        /// The I/O error.
        source: std::io::Error,
    },
}
