//! The Tello UDP text SDK (1.3, 2.0 and 3.0) as data: typed commands, replies and state strings.
//!
//! This crate owns the wire format and nothing else. It knows what each datagram means and which
//! arguments the drone accepts; it knows nothing of sockets, time, control or the simulator.
//!
//! # Brief overview
//! - [`Command`] is a typed SDK command. [`Command::check`] applies the drone's argument rules
//!   for an [`Sdk`] version (ranges, the "x, y, z not all within -20..20" rule, the curve radius),
//!   `Display` encodes the exact wire string and [`Command::parse`] decodes one (the simulator
//!   uses it, so both sides share one grammar).
//! - [`Reply`] classifies a reply datagram (`ok`, `error ...`, `out of range`, `forced stop`,
//!   values). [`Query::parse_value`] turns a read reply such as `81dm` into a typed
//!   [`QueryValue`] in SI units.
//! - [`State`] is one state datagram with SI fields; [`State::parse`] reads any of the three SDK
//!   field sets and `Display` writes it back byte for byte.
//! - [`units`] holds every wire-unit conversion.

#![warn(missing_docs)]

mod command;
mod reply;
mod state;
pub mod units;

pub use command::{
    Command, CommandError, Direction, FlipDir, MissionPadId, ParseError, Query, Rotation, Sdk,
};
pub use reply::{ErrorReason, Measure, QueryValue, Reply, ReplyError, Unit};
pub use state::{MissionPad, State, StateError};
