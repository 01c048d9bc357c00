//! The runtime of the generated messages: ids, the argument encoding and a generic view of any
//! message by its descriptor.
//!
//! A command's payload is its project (feature) id as u8, class id as u8 (0 for features
//! without classes), command id as u16, then its arguments in order, little-endian: integers
//! in their size, enums as i32, float and double in IEEE 754, strings NUL-terminated, binary
//! as a u32 length and its bytes. Bitfields travel as their integer type.

/// A message's identity: (project or feature, class, command).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct MessageId {
    /// The project or feature id: the payload's first byte.
    pub project: u8,
    /// The class id: the second byte (0 for a feature, which has no classes).
    pub class: u8,
    /// The command id within the class or feature: bytes 3-4, little-endian.
    pub command: u16,
}

impl MessageId {
    /// The id of command `command` of class `class` of project or feature `project`.
    pub const fn new(project: u8, class: u8, command: u16) -> MessageId {
        MessageId {
            project,
            class,
            command,
        }
    }
}

impl std::fmt::Display for MessageId {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match describe(*self) {
            Some(d) => f.write_str(d.name),
            None => write!(f, "{}.{}.{}", self.project, self.class, self.command),
        }
    }
}

/// Controller-to-drone command or drone-to-controller event.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    /// Sent by the controller to the drone.
    Command,
    /// Sent by the drone to the controller.
    Event,
}

/// The buffer a message is sent on, from its XML.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Buffer {
    /// Not acknowledged: commands on buffer 10, events on 127 (periodic piloting and state).
    NonAck,
    /// Acknowledged: commands on buffer 11, events on 126.
    Ack,
    /// High priority, acknowledged: commands on buffer 12 (emergency).
    HighPrio,
}

/// Whether an event is one item of a list or a map (its `list_flags` say first, last, empty,
/// remove).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ListKind {
    /// A message of its own, not an item.
    None,
    /// One item of a list.
    List,
    /// One item of a map, keyed by one of its arguments.
    Map,
}

/// An argument's wire type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wire {
    /// A signed byte.
    I8,
    /// An unsigned byte.
    U8,
    /// A little-endian `i16`.
    I16,
    /// A little-endian `u16`.
    U16,
    /// A little-endian `i32`.
    I32,
    /// A little-endian `u32`.
    U32,
    /// A little-endian `i64`.
    I64,
    /// A little-endian `u64`.
    U64,
    /// A little-endian IEEE 754 single (`f32`).
    F32,
    /// A little-endian IEEE 754 double (`f64`).
    F64,
    /// A UTF-8 string ended by a NUL.
    String,
    /// Bytes: their count as a `u32`, then the bytes.
    Binary,
    /// An enum's value, as an `i32`.
    Enum,
}

/// What the XML says of one message.
#[derive(Debug)]
pub struct MessageDesc {
    /// Its id.
    pub id: MessageId,
    /// `feature.Class.Message` (Olympe's spelling).
    pub name: &'static str,
    /// Command or event.
    pub kind: Kind,
    /// The buffer it is sent on.
    pub buffer: Buffer,
    /// Whether it is an item of a list or a map.
    pub list: ListKind,
    /// Its arguments' names as the XML spells them, in wire order.
    pub args: &'static [&'static str],
    /// Its arguments' wire types, in the same order.
    pub wire: &'static [Wire],
}

/// The descriptor of a message id, if the XML names it.
pub fn describe(id: MessageId) -> Option<&'static MessageDesc> {
    let all = crate::generated::MESSAGES;
    all.binary_search_by(|d| d.id.cmp(&id))
        .ok()
        .map(|i| &all[i])
}

/// Why a payload could not be read as a message.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    /// A payload of this many bytes, shorter than the 4-byte id.
    #[error("message of {0} bytes: a header needs 4")]
    Short(usize),
    /// The payload is another message than the one asked for.
    #[error("{found} where {expected} was expected")]
    WrongMessage {
        /// The message asked for.
        expected: MessageId,
        /// The message the payload holds.
        found: MessageId,
    },
    /// An id the XML this build was generated from does not name.
    #[error("message {0}: not in the ARSDK XML this build was generated from")]
    Unknown(MessageId),
    /// The payload ends inside an argument.
    #[error("{id}: argument {arg}: {need} bytes needed, {left} left")]
    Truncated {
        /// The message.
        id: MessageId,
        /// The argument's index (from 0).
        arg: usize,
        /// The bytes the argument needs.
        need: usize,
        /// The bytes left.
        left: usize,
    },
    /// A string argument without its terminating NUL.
    #[error("{id}: argument {arg}: a string without its NUL")]
    UnterminatedString {
        /// The message.
        id: MessageId,
        /// The argument's index (from 0).
        arg: usize,
    },
    /// A string argument that is not UTF-8.
    #[error("{id}: argument {arg}: a string that is not UTF-8")]
    NotUtf8 {
        /// The message.
        id: MessageId,
        /// The argument's index (from 0).
        arg: usize,
    },
}

/// Appends arguments.
#[derive(Debug, Default)]
pub struct Writer {
    /// The bytes written so far.
    pub buf: Vec<u8>,
}

impl Writer {
    /// Appends `v` (one byte).
    pub fn i8(&mut self, v: i8) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends `v` (one byte).
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    /// Appends `v` (little-endian).
    pub fn i16(&mut self, v: i16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends `v` (little-endian).
    pub fn u16(&mut self, v: u16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends `v` (little-endian).
    pub fn i32(&mut self, v: i32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends `v` (little-endian).
    pub fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends `v` (little-endian).
    pub fn i64(&mut self, v: i64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends `v` (little-endian).
    pub fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends `v` (little-endian).
    pub fn f32(&mut self, v: f32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// Appends `v` (little-endian).
    pub fn f64(&mut self, v: f64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    /// A string up to its first NUL (ARSDK's strings are C strings), then the NUL.
    pub fn string(&mut self, v: &str) {
        let bytes = v.as_bytes();
        let end = bytes.iter().position(|b| *b == 0).unwrap_or(bytes.len());
        self.buf.extend_from_slice(&bytes[..end]);
        self.buf.push(0);
    }
    /// Appends binary data: its length as a `u32`, then the bytes.
    pub fn binary(&mut self, v: &[u8]) {
        self.u32(v.len() as u32);
        self.buf.extend_from_slice(v);
    }
}

/// Reads arguments, with the position for errors.
#[derive(Debug)]
pub struct Reader<'a> {
    id: MessageId,
    data: &'a [u8],
    arg: usize,
}

impl<'a> Reader<'a> {
    /// A reader of message `id`'s arguments: `args`, the payload after its 4-byte id.
    pub fn new(id: MessageId, args: &'a [u8]) -> Reader<'a> {
        Reader {
            id,
            data: args,
            arg: 0,
        }
    }

    /// Bytes not read (a newer drone's extra arguments are ignored, as ARSDK does).
    pub fn rest(&self) -> &'a [u8] {
        self.data
    }

    fn take<const N: usize>(&mut self) -> Result<[u8; N], DecodeError> {
        match self.data.split_first_chunk::<N>() {
            Some((head, rest)) => {
                self.data = rest;
                self.arg += 1;
                Ok(*head)
            }
            None => Err(DecodeError::Truncated {
                id: self.id,
                arg: self.arg,
                need: N,
                left: self.data.len(),
            }),
        }
    }

    /// Reads the next argument as an `i8`.
    pub fn i8(&mut self) -> Result<i8, DecodeError> {
        self.take().map(i8::from_le_bytes)
    }
    /// Reads the next argument as a `u8`.
    pub fn u8(&mut self) -> Result<u8, DecodeError> {
        self.take().map(u8::from_le_bytes)
    }
    /// Reads the next argument as an `i16` (little-endian).
    pub fn i16(&mut self) -> Result<i16, DecodeError> {
        self.take().map(i16::from_le_bytes)
    }
    /// Reads the next argument as a `u16` (little-endian).
    pub fn u16(&mut self) -> Result<u16, DecodeError> {
        self.take().map(u16::from_le_bytes)
    }
    /// Reads the next argument as an `i32` (little-endian).
    pub fn i32(&mut self) -> Result<i32, DecodeError> {
        self.take().map(i32::from_le_bytes)
    }
    /// Reads the next argument as a `u32` (little-endian).
    pub fn u32(&mut self) -> Result<u32, DecodeError> {
        self.take().map(u32::from_le_bytes)
    }
    /// Reads the next argument as an `i64` (little-endian).
    pub fn i64(&mut self) -> Result<i64, DecodeError> {
        self.take().map(i64::from_le_bytes)
    }
    /// Reads the next argument as a `u64` (little-endian).
    pub fn u64(&mut self) -> Result<u64, DecodeError> {
        self.take().map(u64::from_le_bytes)
    }
    /// Reads the next argument as an `f32` (little-endian).
    pub fn f32(&mut self) -> Result<f32, DecodeError> {
        self.take().map(f32::from_le_bytes)
    }
    /// Reads the next argument as an `f64` (little-endian).
    pub fn f64(&mut self) -> Result<f64, DecodeError> {
        self.take().map(f64::from_le_bytes)
    }
    /// Reads the next argument as a NUL-terminated UTF-8 string.
    pub fn string(&mut self) -> Result<String, DecodeError> {
        let (id, arg) = (self.id, self.arg);
        let end = self
            .data
            .iter()
            .position(|b| *b == 0)
            .ok_or(DecodeError::UnterminatedString { id, arg })?;
        let s = std::str::from_utf8(&self.data[..end])
            .map_err(|_| DecodeError::NotUtf8 { id, arg })?
            .to_string();
        self.data = &self.data[end + 1..];
        self.arg += 1;
        Ok(s)
    }
    /// Reads the next argument as binary data: a `u32` length, then that many bytes.
    pub fn binary(&mut self) -> Result<Vec<u8>, DecodeError> {
        let arg = self.arg;
        let len = self.u32()? as usize;
        if len > self.data.len() {
            return Err(DecodeError::Truncated {
                id: self.id,
                arg,
                need: len,
                left: self.data.len(),
            });
        }
        let (v, rest) = self.data.split_at(len);
        self.data = rest;
        Ok(v.to_vec())
    }
}

/// The id at the start of a command payload, and its arguments.
pub fn split(payload: &[u8]) -> Result<(MessageId, &[u8]), DecodeError> {
    match payload {
        [p, c, a, b, args @ ..] => Ok((MessageId::new(*p, *c, u16::from_le_bytes([*a, *b])), args)),
        _ => Err(DecodeError::Short(payload.len())),
    }
}

/// One generated message type.
pub trait Message: Sized {
    /// Its id.
    const ID: MessageId;
    /// Its name, `feature.Class.Message` (Olympe's spelling).
    const NAME: &'static str;
    /// Command or event.
    const KIND: Kind;
    /// The buffer the XML sends it on.
    const BUFFER: Buffer;

    /// Appends its arguments, in wire order, to `w`.
    fn encode_args(&self, w: &mut Writer);
    /// Reads its arguments from `r` (bytes after them are left unread).
    fn decode_args(r: &mut Reader<'_>) -> Result<Self, DecodeError>;

    /// The payload of a data frame: id and arguments.
    fn encode(&self) -> Vec<u8> {
        let mut w = Writer {
            buf: Vec::with_capacity(16),
        };
        w.u8(Self::ID.project);
        w.u8(Self::ID.class);
        w.u16(Self::ID.command);
        self.encode_args(&mut w);
        w.buf
    }

    /// This message from a data frame's payload; an error if the payload is another message
    /// or malformed.
    fn decode(payload: &[u8]) -> Result<Self, DecodeError> {
        let (id, args) = split(payload)?;
        if id != Self::ID {
            return Err(DecodeError::WrongMessage {
                expected: Self::ID,
                found: id,
            });
        }
        Self::decode_args(&mut Reader::new(id, args))
    }
}

/// One argument of any message, as read through its descriptor.
#[derive(Debug, Clone, PartialEq)]
pub enum Value {
    /// A signed integer or an enum's value.
    Int(i64),
    /// An unsigned integer (bitfields included).
    Unsigned(u64),
    /// A float or double.
    Float(f64),
    /// A string.
    Str(String),
    /// Binary data.
    Bytes(Vec<u8>),
}

/// Any message, by its descriptor: for logging and counting what no typed handler takes.
pub fn decode_any(payload: &[u8]) -> Result<(&'static MessageDesc, Vec<Value>), DecodeError> {
    let (id, args) = split(payload)?;
    let desc = describe(id).ok_or(DecodeError::Unknown(id))?;
    let mut r = Reader::new(id, args);
    let mut values = Vec::with_capacity(desc.wire.len());
    for w in desc.wire {
        values.push(match w {
            Wire::I8 => Value::Int(r.i8()?.into()),
            Wire::U8 => Value::Unsigned(r.u8()?.into()),
            Wire::I16 => Value::Int(r.i16()?.into()),
            Wire::U16 => Value::Unsigned(r.u16()?.into()),
            Wire::I32 | Wire::Enum => Value::Int(r.i32()?.into()),
            Wire::U32 => Value::Unsigned(r.u32()?.into()),
            Wire::I64 => Value::Int(r.i64()?),
            Wire::U64 => Value::Unsigned(r.u64()?),
            Wire::F32 => Value::Float(r.f32()?.into()),
            Wire::F64 => Value::Float(r.f64()?),
            Wire::String => Value::Str(r.string()?),
            Wire::Binary => Value::Bytes(r.binary()?),
        });
    }
    Ok((desc, values))
}
