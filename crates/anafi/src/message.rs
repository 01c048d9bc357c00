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
    pub project: u8,
    pub class: u8,
    pub command: u16,
}

impl MessageId {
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
    Command,
    Event,
}

/// The buffer a message is sent on, from its XML.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Buffer {
    NonAck,
    Ack,
    HighPrio,
}

/// Whether an event is one item of a list or a map (its `list_flags` say first, last, empty,
/// remove).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ListKind {
    None,
    List,
    Map,
}

/// An argument's wire type.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wire {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
    String,
    Binary,
    Enum,
}

/// What the XML says of one message.
#[derive(Debug)]
pub struct MessageDesc {
    pub id: MessageId,
    /// `feature.Class.Message` (Olympe's spelling).
    pub name: &'static str,
    pub kind: Kind,
    pub buffer: Buffer,
    pub list: ListKind,
    pub args: &'static [&'static str],
    pub wire: &'static [Wire],
}

/// The descriptor of a message id, if the XML names it.
pub fn describe(id: MessageId) -> Option<&'static MessageDesc> {
    let all = crate::generated::MESSAGES;
    all.binary_search_by(|d| d.id.cmp(&id))
        .ok()
        .map(|i| &all[i])
}

#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("message of {0} bytes: a header needs 4")]
    Short(usize),
    #[error("{found} where {expected} was expected")]
    WrongMessage {
        expected: MessageId,
        found: MessageId,
    },
    #[error("message {0}: not in the ARSDK XML this build was generated from")]
    Unknown(MessageId),
    #[error("{id}: argument {arg}: {need} bytes needed, {left} left")]
    Truncated {
        id: MessageId,
        arg: usize,
        need: usize,
        left: usize,
    },
    #[error("{id}: argument {arg}: a string without its NUL")]
    UnterminatedString { id: MessageId, arg: usize },
    #[error("{id}: argument {arg}: a string that is not UTF-8")]
    NotUtf8 { id: MessageId, arg: usize },
}

/// Appends arguments.
#[derive(Debug, Default)]
pub struct Writer {
    pub buf: Vec<u8>,
}

impl Writer {
    pub fn i8(&mut self, v: i8) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u8(&mut self, v: u8) {
        self.buf.push(v);
    }
    pub fn i16(&mut self, v: i16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u16(&mut self, v: u16) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i32(&mut self, v: i32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u32(&mut self, v: u32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn i64(&mut self, v: i64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn u64(&mut self, v: u64) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
    pub fn f32(&mut self, v: f32) {
        self.buf.extend_from_slice(&v.to_le_bytes());
    }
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

    pub fn i8(&mut self) -> Result<i8, DecodeError> {
        self.take().map(i8::from_le_bytes)
    }
    pub fn u8(&mut self) -> Result<u8, DecodeError> {
        self.take().map(u8::from_le_bytes)
    }
    pub fn i16(&mut self) -> Result<i16, DecodeError> {
        self.take().map(i16::from_le_bytes)
    }
    pub fn u16(&mut self) -> Result<u16, DecodeError> {
        self.take().map(u16::from_le_bytes)
    }
    pub fn i32(&mut self) -> Result<i32, DecodeError> {
        self.take().map(i32::from_le_bytes)
    }
    pub fn u32(&mut self) -> Result<u32, DecodeError> {
        self.take().map(u32::from_le_bytes)
    }
    pub fn i64(&mut self) -> Result<i64, DecodeError> {
        self.take().map(i64::from_le_bytes)
    }
    pub fn u64(&mut self) -> Result<u64, DecodeError> {
        self.take().map(u64::from_le_bytes)
    }
    pub fn f32(&mut self) -> Result<f32, DecodeError> {
        self.take().map(f32::from_le_bytes)
    }
    pub fn f64(&mut self) -> Result<f64, DecodeError> {
        self.take().map(f64::from_le_bytes)
    }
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
    const ID: MessageId;
    const NAME: &'static str;
    const KIND: Kind;
    const BUFFER: Buffer;

    fn encode_args(&self, w: &mut Writer);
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
    Int(i64),
    Unsigned(u64),
    Float(f64),
    Str(String),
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
