//! H.264 over RTP (RFC 3550 packets, RFC 6184 payloads), as the Anafi streams it: a NAL unit
//! that fits goes in one packet, a larger one in FU-A fragments; the marker bit ends a picture;
//! the clock is 90 kHz. [`Packetizer`] is the drone's side, [`Depacketizer`] the station's: it
//! turns packets back into Annex-B NAL units and drops a fragmented unit that lost a piece
//! (counted), so the decoder sees a missing slice, never a corrupt one.

use crate::annexb::nal_units;

/// The RTP header without CSRCs or extension.
pub const HEADER_LEN: usize = 12;
/// The largest payload per packet: a packet fits a 1500-byte Ethernet frame with IP and UDP.
pub const MAX_PAYLOAD: usize = 1400;
/// The dynamic payload type the SDP announces for H.264.
pub const PAYLOAD_TYPE: u8 = 96;
const NAL_STAP_A: u8 = 24;
const NAL_FU_A: u8 = 28;

/// The drone's side: access units in, RTP packets out.
#[derive(Debug, Clone)]
pub struct Packetizer {
    /// The stream's synchronisation source, sent in every packet.
    pub ssrc: u32,
    seq: u16,
}

impl Packetizer {
    /// A packetizer for the stream `ssrc`, its sequence numbers from 0.
    pub fn new(ssrc: u32) -> Packetizer {
        Packetizer { ssrc, seq: 0 }
    }

    fn packet(&mut self, marker: bool, timestamp_90k: u32, payload: &[&[u8]]) -> Vec<u8> {
        let len: usize = payload.iter().map(|p| p.len()).sum();
        let mut p = Vec::with_capacity(HEADER_LEN + len);
        p.push(0x80);
        p.push(PAYLOAD_TYPE | if marker { 0x80 } else { 0 });
        p.extend_from_slice(&self.seq.to_be_bytes());
        p.extend_from_slice(&timestamp_90k.to_be_bytes());
        p.extend_from_slice(&self.ssrc.to_be_bytes());
        for part in payload {
            p.extend_from_slice(part);
        }
        self.seq = self.seq.wrapping_add(1);
        p
    }

    /// One access unit (Annex-B, start codes included) as packets; the last carries the marker.
    pub fn packetize(&mut self, access_unit: &[u8], timestamp_90k: u32) -> Vec<Vec<u8>> {
        let nals = nal_units(access_unit);
        let mut out = Vec::new();
        for (k, nal) in nals.iter().enumerate() {
            let last_nal = k + 1 == nals.len();
            if nal.len() <= MAX_PAYLOAD {
                out.push(self.packet(last_nal, timestamp_90k, &[nal]));
                continue;
            }
            // FU-A: the NAL header's F and NRI bits in the indicator, its type in the FU header.
            let (header, body) = (nal[0], &nal[1..]);
            let indicator = (header & 0xE0) | NAL_FU_A;
            let pieces: Vec<&[u8]> = body.chunks(MAX_PAYLOAD - 2).collect();
            for (j, piece) in pieces.iter().enumerate() {
                let (start, end) = (j == 0, j + 1 == pieces.len());
                let fu =
                    (header & 0x1F) | if start { 0x80 } else { 0 } | if end { 0x40 } else { 0 };
                out.push(self.packet(last_nal && end, timestamp_90k, &[&[indicator, fu], piece]));
            }
        }
        out
    }
}

/// One received packet's header fields.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RtpHeader {
    /// The marker bit: for H.264, the last packet of a picture.
    pub marker: bool,
    /// Payload type (96 for this stream's H.264).
    pub payload_type: u8,
    /// Sequence number (wraps at 2^16).
    pub seq: u16,
    /// Media timestamp (90 kHz for video).
    pub timestamp: u32,
    /// Synchronisation source: which stream.
    pub ssrc: u32,
}

/// Why a packet was dropped.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum RtpError {
    /// Fewer bytes (given) than the 12 of a header.
    #[error("{0} bytes: shorter than an RTP header")]
    Short(usize),
    /// An RTP version (given) other than 2.
    #[error("RTP version {0}, not 2")]
    Version(u8),
    /// The header's CSRCs, extension or padding run past the packet.
    #[error("header, CSRCs, extension or padding longer than the packet")]
    Length,
    /// Another payload type (given) than H.264's.
    #[error("payload type {0}, not H.264's {PAYLOAD_TYPE}")]
    PayloadType(u8),
    /// No payload after the header.
    #[error("empty payload")]
    Empty,
    /// A payload NAL unit type (given) this depacketizer does not take.
    #[error("NAL unit type {0} is not carried over RTP")]
    Unsupported(u8),
}

/// Parses an RTP packet: its header and payload (CSRCs, extension and padding removed).
pub fn parse(packet: &[u8]) -> Result<(RtpHeader, &[u8]), RtpError> {
    if packet.len() < HEADER_LEN {
        return Err(RtpError::Short(packet.len()));
    }
    let version = packet[0] >> 6;
    if version != 2 {
        return Err(RtpError::Version(version));
    }
    let padding = packet[0] & 0x20 != 0;
    let extension = packet[0] & 0x10 != 0;
    let csrcs = (packet[0] & 0x0F) as usize;
    let mut start = HEADER_LEN + 4 * csrcs;
    if extension {
        let words = packet.get(start + 2..start + 4).ok_or(RtpError::Length)?;
        start += 4 + 4 * u16::from_be_bytes([words[0], words[1]]) as usize;
    }
    let mut end = packet.len();
    if padding {
        let pad = *packet.last().ok_or(RtpError::Length)? as usize;
        end = end.checked_sub(pad).ok_or(RtpError::Length)?;
    }
    if start > end {
        return Err(RtpError::Length);
    }
    let h = RtpHeader {
        marker: packet[1] & 0x80 != 0,
        payload_type: packet[1] & 0x7F,
        seq: u16::from_be_bytes([packet[2], packet[3]]),
        timestamp: u32::from_be_bytes([packet[4], packet[5], packet[6], packet[7]]),
        ssrc: u32::from_be_bytes([packet[8], packet[9], packet[10], packet[11]]),
    };
    Ok((h, &packet[start..end]))
}

/// Counters of a received stream.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RtpStats {
    /// Packets taken (valid H.264 over RTP).
    pub packets: u64,
    /// Packets missing from the sequence.
    pub lost: u64,
    /// Packets that were not H.264 over RTP (bad header, another payload type).
    pub malformed: u64,
    /// Fragmented NAL units dropped because a fragment was lost.
    pub broken_units: u64,
}

/// The station's side: packets in, Annex-B NAL units out.
#[derive(Debug, Default)]
pub struct Depacketizer {
    last_seq: Option<u16>,
    fragment: Option<Vec<u8>>,
    /// What it has received, lost and dropped so far.
    pub stats: RtpStats,
}

impl Depacketizer {
    /// A depacketizer with nothing received yet.
    pub fn new() -> Depacketizer {
        Depacketizer::default()
    }

    /// One packet: its NAL units with start codes (none while a fragmented unit is in
    /// progress), and whether it ends a picture.
    pub fn push(&mut self, packet: &[u8]) -> (Vec<u8>, bool) {
        let (h, payload) = match parse(packet).and_then(|(h, p)| {
            if h.payload_type != PAYLOAD_TYPE {
                Err(RtpError::PayloadType(h.payload_type))
            } else if p.is_empty() {
                Err(RtpError::Empty)
            } else {
                Ok((h, p))
            }
        }) {
            Ok(v) => v,
            Err(_) => {
                self.stats.malformed += 1;
                return (Vec::new(), false);
            }
        };
        self.stats.packets += 1;
        if let Some(last) = self.last_seq {
            let gap = h.seq.wrapping_sub(last);
            if gap == 0 || gap > 0x8000 {
                // A duplicate or a late packet: what it carried was given up on.
                return (Vec::new(), false);
            }
            if gap > 1 {
                self.stats.lost += u64::from(gap - 1);
                if self.fragment.take().is_some() {
                    self.stats.broken_units += 1;
                }
            }
        }
        self.last_seq = Some(h.seq);
        let mut out = Vec::new();
        let t = payload[0] & 0x1F;
        match t {
            1..=23 => push_nal(&mut out, payload),
            NAL_STAP_A => {
                let mut rest = &payload[1..];
                while rest.len() >= 2 {
                    let n = u16::from_be_bytes([rest[0], rest[1]]) as usize;
                    let Some(nal) = rest.get(2..2 + n) else {
                        self.stats.malformed += 1;
                        break;
                    };
                    push_nal(&mut out, nal);
                    rest = &rest[2 + n..];
                }
            }
            NAL_FU_A if payload.len() >= 2 => {
                let fu = payload[1];
                let (start, end) = (fu & 0x80 != 0, fu & 0x40 != 0);
                if start {
                    if self.fragment.is_some() {
                        self.stats.broken_units += 1;
                    }
                    self.fragment = Some(vec![(payload[0] & 0xE0) | (fu & 0x1F)]);
                }
                match &mut self.fragment {
                    Some(f) => f.extend_from_slice(&payload[2..]),
                    // The start was lost: counted when the gap was seen.
                    None => return (out, h.marker),
                }
                if end {
                    if let Some(f) = self.fragment.take() {
                        push_nal(&mut out, &f);
                    }
                }
            }
            _ => self.stats.malformed += 1,
        }
        (out, h.marker)
    }
}

fn push_nal(out: &mut Vec<u8>, nal: &[u8]) {
    out.extend_from_slice(&[0, 0, 0, 1]);
    out.extend_from_slice(nal);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit(sizes: &[usize]) -> Vec<u8> {
        let mut au = Vec::new();
        for (k, n) in sizes.iter().enumerate() {
            au.extend_from_slice(&[0, 0, 0, 1, 0x65]);
            au.extend((0..*n).map(|i| ((i * 7 + k) % 251) as u8 | 1));
        }
        au
    }

    #[test]
    fn small_and_large_units_come_back_byte_for_byte() {
        let au = unit(&[100, 5000, 1399, 1400]);
        let mut p = Packetizer::new(0x1234_5678);
        let packets = p.packetize(&au, 9000);
        assert!(packets.iter().all(|p| p.len() <= HEADER_LEN + MAX_PAYLOAD));
        let markers: Vec<bool> = packets.iter().map(|p| parse(p).unwrap().0.marker).collect();
        assert_eq!(markers.iter().filter(|m| **m).count(), 1);
        assert!(markers[markers.len() - 1]);
        let mut d = Depacketizer::new();
        let mut back = Vec::new();
        for pk in &packets {
            back.extend(d.push(pk).0);
        }
        assert_eq!(back, au);
        assert_eq!(d.stats.lost, 0);
    }

    #[test]
    fn a_lost_fragment_drops_only_its_unit() {
        let au = unit(&[3000, 200]);
        let mut p = Packetizer::new(1);
        let packets = p.packetize(&au, 0);
        let mut d = Depacketizer::new();
        let mut back = Vec::new();
        for (k, pk) in packets.iter().enumerate() {
            if k != 1 {
                back.extend(d.push(pk).0);
            }
        }
        // Only the 200-byte unit survives.
        assert_eq!(back.len(), 4 + 1 + 200);
        assert_eq!((d.stats.lost, d.stats.broken_units), (1, 1));
    }

    #[test]
    fn bad_packets_are_counted_not_fatal() {
        let mut d = Depacketizer::new();
        for bad in [
            &[][..],
            &[0x80; 5],
            &[0x40; 20],
            &[0x80, 0x61, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0x65],
        ] {
            assert!(d.push(bad).0.is_empty());
        }
        assert_eq!(d.stats.malformed, 4);
        // Padding longer than the packet.
        let mut pk = vec![0xA0, 96, 0, 1, 0, 0, 0, 0, 0, 0, 0, 0, 0x65, 200];
        assert!(d.push(&pk).0.is_empty());
        pk[0] = 0x80;
        assert_eq!(d.push(&pk).0, [0, 0, 0, 1, 0x65, 200]);
    }

    proptest::proptest! {
        /// Any bytes, as packets one after another: counted or decoded, never a panic.
        #[test]
        fn no_packet_panics_the_depacketizer(
            packets in proptest::collection::vec(proptest::collection::vec(proptest::prelude::any::<u8>(), 0..64), 0..16),
        ) {
            let mut d = Depacketizer::new();
            for p in &packets {
                let _ = d.push(p);
            }
        }
    }
}
