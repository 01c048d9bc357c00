//! H.264 Annex-B: NAL units between start codes, and access units (one picture each) from a
//! stream that arrives in datagrams.
//!
//! A picture ends where the next one begins: at an access unit delimiter, SPS, PPS or SEI after
//! a slice, or at a slice whose `first_mb_in_slice` is 0. The common rule "a datagram shorter
//! than 1460 bytes ends a frame" fails for a frame whose size is a multiple of 1460; here it is
//! only a hint that lets a frame go out as soon as its last datagram arrived instead of when the
//! next frame's first one does, and the start codes decide.

/// The NAL unit type of the header byte.
pub fn nal_type(header: u8) -> u8 {
    header & 0x1f
}

/// NAL unit type: a slice of a non-IDR picture.
pub const NAL_SLICE: u8 = 1;
/// NAL unit type: a slice of an IDR picture (a keyframe).
pub const NAL_IDR: u8 = 5;
/// NAL unit type: supplemental enhancement information.
pub const NAL_SEI: u8 = 6;
/// NAL unit type: sequence parameter set.
pub const NAL_SPS: u8 = 7;
/// NAL unit type: picture parameter set.
pub const NAL_PPS: u8 = 8;
/// NAL unit type: access unit delimiter.
pub const NAL_AUD: u8 = 9;

fn is_vcl(t: u8) -> bool {
    (1..=5).contains(&t)
}

/// The offsets of every start code (`00 00 01`, or `00 00 00 01` reported at its first zero).
pub fn start_codes(data: &[u8]) -> Vec<usize> {
    start_codes_from(data, 0)
}

/// As [`start_codes`], for the codes that end at or after `from` (the byte before still counts
/// for a four-byte code).
fn start_codes_from(data: &[u8], from: usize) -> Vec<usize> {
    let mut out = Vec::new();
    let mut i = from;
    while i + 3 <= data.len() {
        if data[i] == 0 && data[i + 1] == 0 && data[i + 2] == 1 {
            out.push(if i > 0 && data[i - 1] == 0 { i - 1 } else { i });
            i += 3;
        } else {
            i += 1;
        }
    }
    out
}

/// Length of the start code at `data[at..]` (3 or 4).
fn code_len(data: &[u8], at: usize) -> usize {
    if data.get(at..at + 4) == Some(&[0, 0, 0, 1]) {
        4
    } else {
        3
    }
}

/// The NAL units of a whole Annex-B buffer (each without its start code). Bytes before the first
/// start code are not a NAL unit and are left out.
pub fn nal_units(data: &[u8]) -> Vec<&[u8]> {
    let codes = start_codes(data);
    codes
        .iter()
        .enumerate()
        .filter_map(|(k, &at)| {
            let begin = at + code_len(data, at);
            let end = codes.get(k + 1).copied().unwrap_or(data.len());
            (begin < end).then(|| &data[begin..end])
        })
        .collect()
}

/// Does this NAL unit start a new picture after `seen_vcl` slices of the current one?
fn starts_picture(nal: &[u8], seen_vcl: bool) -> bool {
    let Some(&h) = nal.first() else { return false };
    let t = nal_type(h);
    if !seen_vcl {
        return false;
    }
    match t {
        NAL_AUD | NAL_SPS | NAL_PPS | NAL_SEI => true,
        // first_mb_in_slice is ue(v): its first bit is 1 exactly when it is 0.
        t if is_vcl(t) => nal.get(1).is_some_and(|b| b & 0x80 != 0),
        _ => false,
    }
}

/// One picture's NAL units, with start codes, ready for the decoder.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct AccessUnit {
    /// The NAL units, each behind its start code (Annex-B).
    pub bytes: Vec<u8>,
    /// Index of the datagram (or chunk) its first byte came in.
    pub first_chunk: u64,
    /// It holds an IDR slice.
    pub keyframe: bool,
    /// It holds an SPS or a PPS.
    pub has_parameter_sets: bool,
}

impl AccessUnit {
    /// One whole access unit received as such (from a ROS 2 `CompressedVideo`, say): whether it
    /// is a keyframe and carries parameter sets is read from its NAL units.
    pub fn from_annexb(bytes: Vec<u8>) -> AccessUnit {
        let types: Vec<u8> = nal_units(&bytes)
            .iter()
            .filter_map(|n| n.first().map(|&h| nal_type(h)))
            .collect();
        AccessUnit {
            keyframe: types.contains(&NAL_IDR),
            has_parameter_sets: types.iter().any(|&t| t == NAL_SPS || t == NAL_PPS),
            first_chunk: 0,
            bytes,
        }
    }
}

/// Turns a byte stream in chunks (datagrams) into access units.
#[derive(Debug, Default)]
pub struct Assembler {
    /// Bytes of the picture in progress (start codes included), perhaps with the beginning of
    /// the next picture.
    buf: Vec<u8>,
    /// Offsets of the start codes in `buf`; the first `decided` have been classified.
    nals: Vec<usize>,
    decided: usize,
    seen_vcl: bool,
    keyframe: bool,
    params: bool,
    first_chunk: u64,
    chunks: u64,
    /// The largest datagram seen: the sender's full size, learnt from the stream (the Tello's
    /// are 1460 bytes, 1458 once a capture tool strips its 2-byte header).
    full_size: usize,
    /// Bytes that fit no NAL unit (before the first start code, or after a picture that ended
    /// early on a short datagram), dropped.
    pub skipped_bytes: u64,
    /// Access units handed out so far.
    pub units: u64,
}

impl Assembler {
    /// An assembler with nothing received yet.
    pub fn new() -> Assembler {
        Assembler::default()
    }

    /// Adds one datagram of a stream sent in datagrams; one shorter than the largest seen so far
    /// may end a picture (see [`Assembler::push`]).
    pub fn push_datagram(&mut self, datagram: &[u8]) -> Vec<AccessUnit> {
        self.full_size = self.full_size.max(datagram.len());
        // Before a full-size datagram is seen nothing can be told.
        let short = self.full_size >= 1000 && datagram.len() < self.full_size;
        self.push(datagram, short)
    }

    /// Adds one chunk of bytes; returns the access units it completed. With `may_end` (the chunk
    /// was shorter than the sender's maximum) a picture whose last NAL unit is a slice is taken
    /// as complete at once.
    pub fn push(&mut self, chunk: &[u8], may_end: bool) -> Vec<AccessUnit> {
        let index = self.chunks;
        self.chunks += 1;
        if self.buf.is_empty() {
            self.first_chunk = index;
        }
        // A start code may straddle two datagrams: scan the joint too.
        let scan_from = self.buf.len().saturating_sub(3);
        self.buf.extend_from_slice(chunk);
        for at in start_codes_from(&self.buf, scan_from) {
            if self.nals.last().is_none_or(|&l| at > l) {
                self.nals.push(at);
            }
        }
        // Bytes before the first start code belong to no NAL unit we can place.
        let lead = self.nals.first().copied().unwrap_or(self.buf.len());
        if lead > 0 {
            self.skipped_bytes += lead as u64;
            self.cut(lead);
        }
        let mut out = Vec::new();
        while self.decided < self.nals.len() {
            let at = self.nals[self.decided];
            let head = at + code_len(&self.buf, at);
            // The header and the first slice byte decide; wait for them.
            if self.buf.len() < head + 2 {
                break;
            }
            let t = nal_type(self.buf[head]);
            if self.decided > 0 && starts_picture(&self.buf[head..head + 2], self.seen_vcl) {
                out.push(self.take(at, index));
            }
            self.note(t);
            self.decided += 1;
        }
        if may_end && self.decided == self.nals.len() && self.seen_vcl {
            let last_is_slice = self
                .nals
                .last()
                .is_some_and(|&at| is_vcl(nal_type(self.buf[at + code_len(&self.buf, at)])));
            if last_is_slice {
                let end = self.buf.len();
                out.push(self.take(end, index + 1));
            }
        }
        out
    }

    fn note(&mut self, t: u8) {
        self.seen_vcl |= is_vcl(t);
        self.keyframe |= t == NAL_IDR;
        self.params |= t == NAL_SPS || t == NAL_PPS;
    }

    /// Drops the first `n` bytes of `buf`, moving the offsets with them.
    fn cut(&mut self, n: usize) {
        self.buf.drain(..n);
        let before = self.nals.len();
        self.nals.retain(|&o| o >= n);
        self.decided = self.decided.saturating_sub(before - self.nals.len());
        for o in &mut self.nals {
            *o -= n;
        }
    }

    /// Emits the bytes before `end` as an access unit; the rest, if any, begins the next one,
    /// whose first byte came in chunk `next_chunk`.
    fn take(&mut self, end: usize, next_chunk: u64) -> AccessUnit {
        let rest = self.buf.split_off(end);
        let bytes = std::mem::replace(&mut self.buf, rest);
        let kept: Vec<usize> = self
            .nals
            .iter()
            .filter(|&&o| o >= end)
            .map(|o| o - end)
            .collect();
        self.decided -= self.nals.len() - kept.len();
        self.nals = kept;
        let au = AccessUnit {
            bytes,
            first_chunk: self.first_chunk,
            keyframe: self.keyframe,
            has_parameter_sets: self.params,
        };
        self.first_chunk = next_chunk;
        self.seen_vcl = false;
        self.keyframe = false;
        self.params = false;
        self.units += 1;
        au
    }

    /// The picture in progress, if it holds a slice (end of stream).
    pub fn flush(&mut self) -> Option<AccessUnit> {
        while self.decided < self.nals.len() {
            let at = self.nals[self.decided];
            let head = at + code_len(&self.buf, at);
            if let Some(&h) = self.buf.get(head) {
                self.note(nal_type(h));
            }
            self.decided += 1;
        }
        let end = self.buf.len();
        let au = self.seen_vcl.then(|| self.take(end, self.chunks));
        self.buf.clear();
        self.nals.clear();
        self.decided = 0;
        au
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A picture: SPS, PPS and an IDR slice, or one P slice, of `len` bytes each.
    fn idr(len: usize) -> Vec<u8> {
        let mut v = vec![
            0, 0, 0, 1, 0x67, 0x4d, 0, 0x28, 0, 0, 0, 1, 0x68, 0xee, 0x3c, 0x80, 0, 0, 0, 1, 0x65,
            0x88,
        ];
        v.resize(v.len() + len, 0xab);
        v
    }

    fn p_slice(len: usize) -> Vec<u8> {
        let mut v = vec![0, 0, 0, 1, 0x41, 0x9a];
        v.resize(v.len() + len, 0x5c);
        v
    }

    fn chunks(stream: &[u8], size: usize) -> Vec<&[u8]> {
        stream.chunks(size).collect()
    }

    fn assemble(stream: &[u8], size: usize, hint: bool) -> Vec<AccessUnit> {
        let mut a = Assembler::new();
        let mut out = Vec::new();
        for c in chunks(stream, size) {
            out.extend(a.push(c, hint && c.len() < size));
        }
        out.extend(a.flush());
        out
    }

    #[test]
    fn pictures_split_at_their_first_slice_even_when_a_frame_fills_whole_datagrams() {
        // The second picture is exactly 2 x 1460 bytes: no short datagram ends it.
        let (a, b, c) = (idr(3000), p_slice(2 * 1460 - 6), p_slice(700));
        let stream = [a.clone(), b.clone(), c.clone()].concat();
        for hint in [false, true] {
            let aus = assemble(&stream, 1460, hint);
            let got: Vec<&[u8]> = aus.iter().map(|u| u.bytes.as_slice()).collect();
            assert_eq!(
                got,
                vec![a.as_slice(), b.as_slice(), c.as_slice()],
                "hint {hint}"
            );
            assert!(aus[0].keyframe && aus[0].has_parameter_sets && !aus[1].keyframe);
        }
    }

    #[test]
    fn a_start_code_split_across_datagrams_is_found() {
        let (a, b) = (p_slice(100), p_slice(50));
        let stream = [a.clone(), b.clone()].concat();
        // Cut inside the second start code, and inside the header.
        for cut in [
            a.len() + 1,
            a.len() + 2,
            a.len() + 3,
            a.len() + 4,
            a.len() + 5,
        ] {
            let mut asm = Assembler::new();
            let mut out = asm.push(&stream[..cut], false);
            out.extend(asm.push(&stream[cut..], false));
            out.extend(asm.flush());
            assert_eq!(out.len(), 2, "cut {cut}");
            assert_eq!(out[0].bytes, a);
            assert_eq!(out[1].bytes, b);
        }
    }

    #[test]
    fn a_short_datagram_sends_the_picture_at_once() {
        let (a, b) = (idr(2000), p_slice(100));
        let mut asm = Assembler::new();
        let mut first = Vec::new();
        for c in chunks(&a, 1460) {
            first.extend(asm.push(c, c.len() < 1460));
        }
        assert_eq!(
            first.len(),
            1,
            "out before the next picture's first datagram"
        );
        assert_eq!(first[0].bytes, a);
        assert_eq!(asm.push(&b, true)[0].bytes, b);
    }

    #[test]
    fn bytes_before_any_start_code_are_counted_and_dropped() {
        let mut asm = Assembler::new();
        assert!(asm.push(&[1, 2, 3, 4, 5], false).is_empty());
        let b = p_slice(10);
        let out = [asm.push(&b, false), asm.flush().into_iter().collect()].concat();
        assert_eq!(asm.skipped_bytes, 5);
        assert_eq!(out[0].bytes, b);
    }
}
