//! Recorded streams: a raw `.h264` file, or a datagram capture as
//! `[u32 little-endian length][payload]` records (the shared data's `*.lenprefixed.bin`).

use crate::VideoError;
use std::path::Path;

/// The whole file, as a raw `.h264` stream is read.
pub fn read_file(path: &Path) -> Result<Vec<u8>, VideoError> {
    std::fs::read(path).map_err(|source| VideoError::Read {
        path: path.display().to_string(),
        source,
    })
}

/// The datagrams of a length-prefixed capture, in order.
pub fn read_datagrams(path: &Path) -> Result<Vec<Vec<u8>>, VideoError> {
    let data = read_file(path)?;
    parse_datagrams(&data).map_err(|(offset, len, left)| VideoError::Truncated {
        path: path.display().to_string(),
        offset,
        len,
        left,
    })
}

/// Splits length-prefixed records; the error gives (offset, length claimed, bytes left).
pub fn parse_datagrams(data: &[u8]) -> Result<Vec<Vec<u8>>, (usize, usize, usize)> {
    let mut out = Vec::new();
    let mut at = 0;
    while at < data.len() {
        let Some(head) = data.get(at..at + 4) else {
            return Err((at, 4, data.len() - at));
        };
        let len = u32::from_le_bytes([head[0], head[1], head[2], head[3]]) as usize;
        let body = data
            .get(at + 4..at + 4 + len)
            .ok_or((at, len, data.len() - at - 4))?;
        out.push(body.to_vec());
        at += 4 + len;
    }
    Ok(out)
}

/// A recording decoded whole, as the receiver would: access units by start codes (and, for a
/// capture, the short-datagram hint), libavcodec behind.
pub struct Decoded {
    /// Every picture, in order.
    pub pictures: Vec<crate::Picture>,
    /// The decoder's counts.
    pub stats: crate::DecodeStats,
    /// Bytes before the first start code or between units that belong to none.
    pub skipped_bytes: u64,
    /// Mean decoding time per access unit.
    pub decode_ms_mean: f64,
}

impl Decoded {
    /// One line of what decoding `name` found: units, pictures and their size, what was
    /// skipped, refused or damaged, and the time per unit.
    pub fn describe(&self, name: &str) -> String {
        let s = &self.stats;
        let size = self
            .pictures
            .first()
            .map_or(String::new(), |p| format!(" {}x{}", p.width, p.height));
        format!(
            "{name}: {} access units, {} pictures{size}, {} skipped waiting for SPS/PPS, \
             {} refused, {} damaged, {} stray bytes; decode {:.2} ms per unit",
            s.units,
            s.pictures,
            s.skipped,
            s.failed,
            s.damaged,
            self.skipped_bytes,
            self.decode_ms_mean
        )
    }
}

/// Decodes the recording at `path`: a datagram capture (`datagrams`), or a raw file, which
/// has no datagram boundaries and so goes in as one stream where the start codes decide.
pub fn decode_recording(path: &Path, datagrams: bool) -> Result<Decoded, VideoError> {
    let chunks = if datagrams {
        read_datagrams(path)?
    } else {
        vec![read_file(path)?]
    };
    decode_all(&chunks, datagrams)
}

/// Decodes `chunks`: datagrams (`datagrams`) or one raw stream.
pub fn decode_all(chunks: &[Vec<u8>], datagrams: bool) -> Result<Decoded, VideoError> {
    let mut asm = crate::Assembler::new();
    let mut dec = crate::Decoder::new()?;
    let mut pictures = Vec::new();
    let mut decode_s = Vec::new();
    let mut feed = |dec: &mut crate::Decoder, au: &crate::AccessUnit, pictures: &mut Vec<_>| {
        let t = std::time::Instant::now();
        let got = dec.decode(au);
        decode_s.push(t.elapsed().as_secs_f64());
        pictures.extend(got);
    };
    for c in chunks {
        let units = if datagrams {
            asm.push_datagram(c)
        } else {
            asm.push(c, false)
        };
        for au in units {
            feed(&mut dec, &au, &mut pictures);
        }
    }
    if let Some(au) = asm.flush() {
        feed(&mut dec, &au, &mut pictures);
    }
    pictures.extend(dec.finish());
    let decode_ms_mean = if decode_s.is_empty() {
        0.0
    } else {
        1000.0 * decode_s.iter().sum::<f64>() / decode_s.len() as f64
    };
    Ok(Decoded {
        pictures,
        stats: dec.stats,
        skipped_bytes: asm.skipped_bytes,
        decode_ms_mean,
    })
}

/// The pictures' checksums in the layout of `ffmpeg -f framemd5 -pix_fmt yuv420p`, whose last
/// field is the MD5 of each picture's packed yuv420p planes, so the two compare line by line.
pub fn framemd5(pictures: &[crate::Picture]) -> String {
    use std::fmt::Write as _;
    let mut out = String::from("#format: frame checksums\n#version: 2\n#hash: MD5\n");
    if let Some(p) = pictures.first() {
        out.push_str("#tb 0: 1/25\n#media_type 0: video\n#codec_id 0: rawvideo\n");
        let _ = writeln!(out, "#dimensions 0: {}x{}\n#sar 0: 0/1", p.width, p.height);
    }
    out.push_str("#stream#, dts,        pts, duration,     size, hash\n");
    for (i, p) in pictures.iter().enumerate() {
        let _ = writeln!(
            out,
            "0, {i:>10}, {i:>10}, {:>8}, {:>8}, {}",
            1,
            p.yuv420p.len(),
            p.md5()
        );
    }
    out
}

/// Reassembly and decoding times over `rounds` passes of a datagram capture, one thread.
pub struct DecodeBench {
    /// Reassembly per picture.
    pub assemble_ms: f64,
    /// Decoding per picture.
    pub decode_ms: f64,
    /// The pictures' size.
    pub size: (usize, usize),
    /// Pictures decoded over all rounds.
    pub pictures: u64,
    /// Datagrams per round.
    pub datagrams: usize,
    /// Passes over the capture.
    pub rounds: usize,
}

impl DecodeBench {
    /// The benchmark as a table: milliseconds per picture for reassembly and decoding.
    pub fn table(&self) -> String {
        let decode = format!("libavcodec decode ({}x{})", self.size.0, self.size.1);
        format!(
            "{:<34} {:>12}\n{:<34} {:>12.4}\n{decode:<34} {:>12.3}\n\
             {} pictures from {} datagrams x {} rounds, one thread\n",
            "per picture",
            "ms",
            "receive-side reassembly",
            self.assemble_ms,
            self.decode_ms,
            self.pictures,
            self.datagrams,
            self.rounds
        )
    }
}

/// Times `rounds` passes of `datagrams` through the assembler and the decoder; `tick` after each.
pub fn bench(
    datagrams: &[Vec<u8>],
    rounds: usize,
    tick: &dyn Fn(),
) -> Result<DecodeBench, VideoError> {
    use std::time::Instant;
    let (mut assemble_s, mut decode_s, mut pictures, mut size) = (0.0, 0.0, 0u64, (0, 0));
    for _ in 0..rounds {
        let mut asm = crate::Assembler::new();
        let mut dec = crate::Decoder::new()?;
        for d in datagrams {
            let t = Instant::now();
            let units = asm.push_datagram(d);
            assemble_s += t.elapsed().as_secs_f64();
            for au in units {
                let t = Instant::now();
                let got = dec.decode(&au);
                decode_s += t.elapsed().as_secs_f64();
                if let Some(p) = got.first() {
                    size = (p.width, p.height);
                }
                pictures += got.len() as u64;
            }
        }
        let t = Instant::now();
        pictures += dec.finish().len() as u64;
        decode_s += t.elapsed().as_secs_f64();
        tick();
    }
    let per = |s: f64| 1000.0 * s / pictures.max(1) as f64;
    Ok(DecodeBench {
        assemble_ms: per(assemble_s),
        decode_ms: per(decode_s),
        size,
        pictures,
        datagrams: datagrams.len(),
        rounds,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_split_and_truncation_is_reported() {
        let mut d = Vec::new();
        for p in [&b"abc"[..], b"", b"xy"] {
            d.extend_from_slice(&(p.len() as u32).to_le_bytes());
            d.extend_from_slice(p);
        }
        assert_eq!(
            parse_datagrams(&d).unwrap(),
            vec![b"abc".to_vec(), vec![], b"xy".to_vec()]
        );
        assert_eq!(parse_datagrams(&d[..d.len() - 1]), Err((11, 2, 1)));
        assert_eq!(parse_datagrams(&d[..2]), Err((0, 4, 2)));
    }
}
