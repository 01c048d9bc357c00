//! The UDP frame layer (ARSDK protocol version 1): every datagram holds one or more frames, each
//! a 7-byte header (data type, buffer id, 8-bit sequence number, 32-bit little-endian size of
//! the whole frame) and its payload.
//!
//! Buffers: the controller sends commands on 10 (no ack), 11 (with ack) and 12 (high priority,
//! with ack, retried until acknowledged); the drone sends events on 127 (no ack), 126 (with ack)
//! and 125 (low priority). A frame with ack is acknowledged on buffer id + 128 with the
//! acknowledged sequence number as its one-byte payload. Buffer 0 carries pings, which the
//! other side echoes unchanged on buffer 1 (pong).

/// Size of a v1 frame header.
pub const HEADER_LEN: usize = 7;
/// Largest frame this layer accepts: a UDP datagram cannot carry more.
pub const MAX_FRAME_LEN: usize = 65_507;

/// How a frame is carried.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataType {
    /// An acknowledgement of a frame sent with ack.
    Ack = 1,
    /// Data the receiver does not acknowledge.
    NoAck = 2,
    /// Low-latency data, not acknowledged (ARSDK's type for latency-bound streams).
    LowLatency = 3,
    /// Data the receiver acknowledges (a [`DataType::Ack`] frame on buffer id + 128).
    WithAck = 4,
}

impl DataType {
    /// The data type of header byte `v`; `None` if it is not 1-4.
    pub fn from_u8(v: u8) -> Option<DataType> {
        match v {
            1 => Some(DataType::Ack),
            2 => Some(DataType::NoAck),
            3 => Some(DataType::LowLatency),
            4 => Some(DataType::WithAck),
            _ => None,
        }
    }
}

/// The buffer ids both sides use.
pub struct BufferId;

impl BufferId {
    /// Pings, from either side; the other echoes each one on [`BufferId::PONG`].
    pub const PING: u8 = 0;
    /// Pongs: a ping's payload echoed back unchanged.
    pub const PONG: u8 = 1;
    /// Controller to drone: commands without ack (the XML's non-ack buffer, e.g. piloting).
    pub const C2D_NOACK: u8 = 10;
    /// Controller to drone: commands with ack.
    pub const C2D_ACK: u8 = 11;
    /// Controller to drone: high-priority commands with ack (emergency), retried until
    /// acknowledged.
    pub const C2D_EMERGENCY: u8 = 12;
    /// Drone to controller: events without ack (periodic state).
    pub const D2C_NOACK: u8 = 127;
    /// Drone to controller: events with ack.
    pub const D2C_ACK: u8 = 126;
    /// Drone to controller: low-priority events.
    pub const D2C_LOWPRIO: u8 = 125;
    /// An acknowledgement of buffer `b` travels on `b + ACK_OFFSET`.
    pub const ACK_OFFSET: u8 = 128;
}

/// Why a frame could not be read from a datagram or written into one.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Fewer bytes left where a frame starts than its 7-byte header needs.
    #[error("frame at byte {offset}: {left} bytes left, a header needs 7")]
    PartialHeader {
        /// Where the frame starts in the datagram (bytes).
        offset: usize,
        /// The bytes left from there.
        left: usize,
    },
    /// A data type byte that is none of 1-4.
    #[error("frame at byte {offset}: data type {value} is not 1-4")]
    BadType {
        /// Where the frame starts in the datagram (bytes).
        offset: usize,
        /// The data type byte read.
        value: u8,
    },
    /// A size field smaller than the 7-byte header it is part of.
    #[error("frame at byte {offset}: size {size} is smaller than its own header")]
    TooSmall {
        /// Where the frame starts in the datagram (bytes).
        offset: usize,
        /// The size the header gives (whole frame, bytes).
        size: u32,
    },
    /// A frame whose size runs past the end of the datagram.
    #[error("frame at byte {offset}: size {size} runs past the datagram's {len} bytes")]
    Truncated {
        /// Where the frame starts in the datagram (bytes).
        offset: usize,
        /// The size the header gives (whole frame, bytes).
        size: u32,
        /// The datagram's length (bytes).
        len: usize,
    },
    /// An acknowledgement frame without the acknowledged sequence number.
    #[error("an acknowledgement needs the acknowledged sequence number as its payload")]
    EmptyAck,
    /// A payload of this many bytes, too large for one UDP datagram with its header.
    #[error("a payload of {0} bytes does not fit in one datagram")]
    TooLarge(usize),
}

/// One frame.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ArsdkFrame {
    /// How the frame is carried.
    pub data_type: DataType,
    /// The buffer it travels on (see [`BufferId`]).
    pub buffer: u8,
    /// Its sequence number on that buffer (8 bits, wrapping).
    pub seq: u8,
    /// Its payload: a message (see [`crate::message`]), an acknowledged sequence number, or a
    /// ping's data.
    pub payload: Vec<u8>,
}

impl ArsdkFrame {
    /// The acknowledgement of this frame (sent with ack), numbered `seq` in the ack buffer.
    pub fn ack(&self, seq: u8) -> ArsdkFrame {
        ArsdkFrame {
            data_type: DataType::Ack,
            buffer: self.buffer.wrapping_add(BufferId::ACK_OFFSET),
            seq,
            payload: vec![self.seq],
        }
    }

    /// For an acknowledgement: the buffer and sequence number it acknowledges.
    pub fn acknowledges(&self) -> Result<(u8, u8), FrameError> {
        acknowledged(self.buffer, &self.payload)
    }

    /// Appends the encoded frame to `out`.
    pub fn encode_into(&self, out: &mut Vec<u8>) -> Result<(), FrameError> {
        encode_into(self.data_type, self.buffer, self.seq, &self.payload, out)
    }

    /// The encoded frame, header and payload; an error if it does not fit in a datagram.
    pub fn encode(&self) -> Result<Vec<u8>, FrameError> {
        let mut out = Vec::with_capacity(HEADER_LEN + self.payload.len());
        self.encode_into(&mut out)?;
        Ok(out)
    }
}

/// Appends one frame to `out` without building a [`ArsdkFrame`] first.
pub fn encode_into(
    data_type: DataType,
    buffer: u8,
    seq: u8,
    payload: &[u8],
    out: &mut Vec<u8>,
) -> Result<(), FrameError> {
    let size = HEADER_LEN + payload.len();
    if size > MAX_FRAME_LEN {
        return Err(FrameError::TooLarge(payload.len()));
    }
    out.push(data_type as u8);
    out.push(buffer);
    out.push(seq);
    out.extend_from_slice(&(size as u32).to_le_bytes());
    out.extend_from_slice(payload);
    Ok(())
}

/// One frame as it lies in a datagram, borrowing its payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRef<'a> {
    /// How the frame is carried.
    pub data_type: DataType,
    /// The buffer it travels on (see [`BufferId`]).
    pub buffer: u8,
    /// Its sequence number on that buffer (8 bits, wrapping).
    pub seq: u8,
    /// Its payload, borrowed from the datagram.
    pub payload: &'a [u8],
}

fn acknowledged(buffer: u8, payload: &[u8]) -> Result<(u8, u8), FrameError> {
    let seq = *payload.first().ok_or(FrameError::EmptyAck)?;
    Ok((buffer.wrapping_sub(BufferId::ACK_OFFSET), seq))
}

impl FrameRef<'_> {
    /// As [`ArsdkFrame::acknowledges`], without copying the payload.
    pub fn acknowledges(&self) -> Result<(u8, u8), FrameError> {
        acknowledged(self.buffer, self.payload)
    }

    /// An owned copy of this frame.
    pub fn to_frame(&self) -> ArsdkFrame {
        ArsdkFrame {
            data_type: self.data_type,
            buffer: self.buffer,
            seq: self.seq,
            payload: self.payload.to_vec(),
        }
    }
}

/// The frames of one datagram, in order. A malformed frame ends the iteration with its error
/// (its length cannot be trusted, so nothing after it can be found).
pub fn frames(datagram: &[u8]) -> ArsdkFrames<'_> {
    ArsdkFrames {
        data: datagram,
        offset: 0,
        failed: false,
    }
}

/// The frames of one datagram, from [`frames`]: each a [`FrameRef`], or the error that ends
/// them.
pub struct ArsdkFrames<'a> {
    data: &'a [u8],
    offset: usize,
    failed: bool,
}

impl<'a> Iterator for ArsdkFrames<'a> {
    type Item = Result<FrameRef<'a>, FrameError>;

    fn next(&mut self) -> Option<Self::Item> {
        if self.failed || self.offset >= self.data.len() {
            return None;
        }
        let offset = self.offset;
        let rest = &self.data[offset..];
        let r = decode_one(rest, offset);
        match r {
            Ok((frame, used)) => {
                self.offset += used;
                Some(Ok(frame))
            }
            Err(e) => {
                self.failed = true;
                Some(Err(e))
            }
        }
    }
}

fn decode_one(rest: &[u8], offset: usize) -> Result<(FrameRef<'_>, usize), FrameError> {
    let [t, buffer, seq, s0, s1, s2, s3, ..] = *rest else {
        return Err(FrameError::PartialHeader {
            offset,
            left: rest.len(),
        });
    };
    let data_type = DataType::from_u8(t).ok_or(FrameError::BadType { offset, value: t })?;
    let size = u32::from_le_bytes([s0, s1, s2, s3]);
    if (size as usize) < HEADER_LEN {
        return Err(FrameError::TooSmall { offset, size });
    }
    if size as usize > rest.len() {
        return Err(FrameError::Truncated {
            offset,
            size,
            len: offset + rest.len(),
        });
    }
    let payload = &rest[HEADER_LEN..size as usize];
    Ok((
        FrameRef {
            data_type,
            buffer,
            seq,
            payload,
        },
        size as usize,
    ))
}

/// Whether a frame numbered `seq` on a buffer whose last accepted number was `last` is new
/// (ARSDK's rule: ahead, or more than 10 behind, which is the 8-bit counter wrapping). A
/// repeated frame with ack is acknowledged again but not processed twice.
pub fn is_new(last: Option<u8>, seq: u8) -> bool {
    match last {
        None => true,
        Some(last) => {
            let diff = i16::from(seq) - i16::from(last);
            // Ahead, or so far behind that the counter wrapped.
            !(-10..=0).contains(&diff)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_has_a_seven_byte_header_with_its_whole_size() {
        let f = ArsdkFrame {
            data_type: DataType::WithAck,
            buffer: BufferId::C2D_ACK,
            seq: 7,
            payload: vec![1, 0, 1, 0],
        };
        let bytes = f.encode().unwrap();
        assert_eq!(bytes, [4, 11, 7, 11, 0, 0, 0, 1, 0, 1, 0]);
        let back: Vec<_> = frames(&bytes).collect();
        assert_eq!(
            back,
            vec![Ok(FrameRef {
                data_type: DataType::WithAck,
                buffer: 11,
                seq: 7,
                payload: &[1, 0, 1, 0],
            })]
        );
        // Its acknowledgement: buffer 139, the acknowledged number as payload.
        let ack = f.ack(3);
        assert_eq!(ack.encode().unwrap(), [1, 139, 3, 8, 0, 0, 0, 7]);
        assert_eq!(ack.acknowledges(), Ok((11, 7)));
    }

    #[test]
    fn several_frames_share_a_datagram_and_a_bad_one_ends_it() {
        let mut d = Vec::new();
        encode_into(DataType::NoAck, 127, 1, b"ab", &mut d).unwrap();
        encode_into(DataType::NoAck, 0, 2, &[9; 8], &mut d).unwrap();
        let n = d.len();
        d.extend_from_slice(&[2, 127, 3, 200, 0, 0, 0, 1]);
        let got: Vec<_> = frames(&d).collect();
        assert_eq!(got.len(), 3);
        assert_eq!(got[0].as_ref().unwrap().payload, b"ab");
        assert_eq!(got[1].as_ref().unwrap().buffer, 0);
        assert_eq!(
            got[2],
            Err(FrameError::Truncated {
                offset: n,
                size: 200,
                len: n + 8
            })
        );
        assert!(matches!(
            frames(&[9, 1, 1, 7, 0, 0, 0]).next(),
            Some(Err(FrameError::BadType { value: 9, .. }))
        ));
        assert!(matches!(
            frames(&[2, 1, 1, 3, 0, 0, 0]).next(),
            Some(Err(FrameError::TooSmall { size: 3, .. }))
        ));
        assert!(matches!(
            frames(&[2, 1]).next(),
            Some(Err(FrameError::PartialHeader { left: 2, .. }))
        ));
    }

    #[test]
    fn sequence_numbers_wrap_and_repeats_are_not_new() {
        assert!(is_new(None, 0));
        assert!(is_new(Some(4), 5));
        assert!(!is_new(Some(5), 5));
        assert!(!is_new(Some(5), 3));
        // 255 -> 0 is the counter wrapping, not a frame from the past.
        assert!(is_new(Some(255), 0));
        assert!(is_new(Some(250), 2));
    }
}
