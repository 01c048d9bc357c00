//! Parrot's ARSDK as the Anafi speaks it, without sockets: the connection handshake (JSON over
//! TCP port 44444, [`handshake`]), the UDP frame layer (7-byte v1 headers, the buffers and their
//! acknowledgements, ping and pong, [`frame`]) and every ARSDK message, generated from the XML
//! that ships in Parrot's `parrot-olympe` wheel ([`generated`], by `codegen.py`; the runtime it
//! uses is [`message`]).
//!
//! It owns the byte formats and nothing else: no sockets, timers, retransmission or drone
//! behaviour (the Anafi driver and the simulated Anafi do those). Malformed input is a typed
//! error, never a panic.

pub mod frame;
// Generated code, compared byte for byte with its generator's output: not reformatted.
#[rustfmt::skip]
pub mod generated;
pub mod handshake;
pub mod message;

pub use frame::{BufferId, DataType, Frame, FrameError};
pub use generated::*;
pub use message::{DecodeError, Message, MessageId};
