//! The map file: a fixed header (magic, format version, payload length, CRC-32 of the payload)
//! followed by the payload in bincode 1 (little-endian, fixed-width integers). Layout and the
//! version history are in docs/map-format.md.

use crate::Map;
use std::io::Write;
use std::path::Path;

/// The first 8 bytes of every map file.
pub const MAGIC: &[u8; 8] = b"AIRSWMAP";
/// Bumped whenever the payload's layout changes; older or newer files are refused by name.
pub const FORMAT_VERSION: u32 = 2;
const HEADER_BYTES: usize = 24;

/// Why a map could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum MapFileError {
    /// The caller names the file (`loading PATH: ...`); `path` is kept for programs.
    #[error("{error}")]
    Io {
        /// The file read or written.
        path: String,
        /// What the system said.
        error: std::io::Error,
    },
    /// Shorter than the header, or another magic.
    #[error("not an AirSwarm map (the file does not start with {MAGIC:?})")]
    NotAMap,
    /// Written in another format version than [`FORMAT_VERSION`].
    #[error("map format version {found}, this build reads version {FORMAT_VERSION}: rebuild the map with `airswarm map build`")]
    Version {
        /// The file's version.
        found: u32,
    },
    /// The payload is shorter or longer than the header announces.
    #[error("the map file is truncated: {expected} payload bytes announced, {found} present")]
    Truncated {
        /// Payload bytes announced.
        expected: u64,
        /// Payload bytes present.
        found: u64,
    },
    /// The payload's CRC-32 is not the header's.
    #[error("the map file is damaged: checksum {found:08x}, expected {expected:08x}")]
    Checksum {
        /// The header's CRC-32.
        expected: u32,
        /// The payload's CRC-32.
        found: u32,
    },
    /// The payload does not decode, or refers to things that do not exist ([`Map::validate`]).
    #[error("the map file's contents are inconsistent: {0}")]
    Invalid(String),
    /// The map could not be serialized.
    #[error("could not encode the map: {0}")]
    Encode(String),
}

/// The map as a file's bytes: header then payload.
pub fn to_bytes(map: &Map) -> Result<Vec<u8>, MapFileError> {
    let payload = bincode::serialize(map).map_err(|e| MapFileError::Encode(e.to_string()))?;
    let mut out = Vec::with_capacity(HEADER_BYTES + payload.len());
    out.extend_from_slice(MAGIC);
    out.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&crc32fast::hash(&payload).to_le_bytes());
    out.extend_from_slice(&payload);
    Ok(out)
}

/// Reads a map from a file's bytes, checking the header, the checksum and every reference.
pub fn from_bytes(bytes: &[u8]) -> Result<Map, MapFileError> {
    if bytes.len() < HEADER_BYTES || &bytes[..8] != MAGIC {
        return Err(MapFileError::NotAMap);
    }
    let word =
        |at: usize| u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]]);
    let version = word(8);
    if version != FORMAT_VERSION {
        return Err(MapFileError::Version { found: version });
    }
    let mut len = [0u8; 8];
    len.copy_from_slice(&bytes[12..20]);
    let expected = u64::from_le_bytes(len);
    let payload = &bytes[HEADER_BYTES..];
    if payload.len() as u64 != expected {
        return Err(MapFileError::Truncated {
            expected,
            found: payload.len() as u64,
        });
    }
    let (want, got) = (word(20), crc32fast::hash(payload));
    if want != got {
        return Err(MapFileError::Checksum {
            expected: want,
            found: got,
        });
    }
    // A payload that passed the checksum but does not decode was written by a different layout.
    let map: Map = bincode::options()
        .with_fixint_encoding()
        .allow_trailing_bytes()
        .with_limit(expected)
        .deserialize(payload)
        .map_err(|e| MapFileError::Invalid(e.to_string()))?;
    map.validate().map_err(MapFileError::Invalid)?;
    Ok(map)
}

/// Writes atomically (a temporary file renamed over the target), so a crash never leaves half a
/// map.
pub fn save(map: &Map, path: &Path) -> Result<(), MapFileError> {
    let io = |error| MapFileError::Io {
        path: path.display().to_string(),
        error,
    };
    let bytes = to_bytes(map)?;
    let tmp = path.with_extension("tmp");
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(&bytes).map_err(io)?;
    f.sync_all().map_err(io)?;
    std::fs::rename(&tmp, path).map_err(io)
}

/// Reads and checks the map file at `path` ([`from_bytes`]).
pub fn load(path: &Path) -> Result<Map, MapFileError> {
    let bytes = std::fs::read(path).map_err(|error| MapFileError::Io {
        path: path.display().to_string(),
        error,
    })?;
    from_bytes(&bytes)
}

use bincode::Options as _;
