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
