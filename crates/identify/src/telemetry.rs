//! Flight telemetry as logged by a Tello app at about 10 Hz: the sticks sent and the drone's own
//! state (`../shared/data/tello-telemetry`: CSV with a header row; `timestamp` ms, `trackMode`,
//! `Uyaw Uz Ux Uy` the sticks, then `pitch roll yaw` deg, `vx vy vz` dm/s in the frame of yaw 0,
//! `tof` cm).

use crate::IdentifyError;
use std::path::Path;

/// One logged row, in SI units and the Tello's own conventions (yaw clockwise).
#[derive(Debug, Clone, PartialEq)]
pub struct TelemetryRow {
    /// Time on the log's clock, s (`timestamp`, ms).
    pub t_s: f64,
    /// False where the app was not tracking: the sticks it logged may not have been sent.
    pub sticks_sent: bool,
    /// `rc a b c d`: right, forward, up, clockwise, each -100..=100.
    pub rc: [f64; 4],
    /// Pitch, degrees (`pitch`).
    pub pitch_deg: f64,
    /// Roll, degrees (`roll`).
    pub roll_deg: f64,
    /// Heading, degrees, clockwise positive (`yaw`).
    pub yaw_deg: f64,
    /// Velocity in the frame of yaw 0 (x forward then, y right), m/s.
    pub v_m_s: [f64; 3],
    /// Downward time-of-flight range, m (`tof`, cm; about 0.1 m on the ground).
    pub tof_m: f64,
}

/// One flight's rows, in time order.
#[derive(Debug, Clone)]
pub struct Log {
    /// The log's name: its file name.
    pub name: String,
    /// Its rows, time increasing.
    pub rows: Vec<TelemetryRow>,
}

const COLUMNS: [&str; 13] = [
    "timestamp",
    "trackMode",
    "Ux",
    "Uz",
    "Uy",
    "Uyaw",
    "pitch",
    "roll",
    "yaw",
    "vx",
    "vy",
    "vz",
    "tof",
];

impl Log {
    /// Reads the CSV file at `path` (see [`Log::parse`]); its file name becomes the log's name.
    pub fn load(path: &Path) -> Result<Log, IdentifyError> {
        let text = std::fs::read_to_string(path).map_err(|source| IdentifyError::Io {
            path: path.display().to_string(),
            source,
        })?;
        let name = path.file_name().map_or_else(
            || path.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        Log::parse(&name, &text)
    }

    /// Reads the CSV; a missing column, a bad number or time running backwards is an error with
    /// its line.
    pub fn parse(name: &str, text: &str) -> Result<Log, IdentifyError> {
        let mut lines = text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty());
        let (_, header) = lines.next().ok_or_else(|| IdentifyError::Format {
            log: name.into(),
            line: 1,
            why: "empty file".into(),
        })?;
        let names: Vec<&str> = header.split(',').map(str::trim).collect();
        let mut at = [0usize; COLUMNS.len()];
        for (i, c) in COLUMNS.iter().enumerate() {
            at[i] = names
                .iter()
                .position(|n| n == c)
                .ok_or_else(|| IdentifyError::Format {
                    log: name.into(),
                    line: 1,
                    why: format!("no column {c:?}"),
                })?;
        }
        let mut rows: Vec<TelemetryRow> = Vec::new();
        for (n, line) in lines {
            let fields: Vec<&str> = line.split(',').map(str::trim).collect();
            let mut v = [0f64; COLUMNS.len()];
            for (i, &col) in at.iter().enumerate() {
                let f = fields.get(col).ok_or_else(|| IdentifyError::Format {
                    log: name.into(),
                    line: n + 1,
                    why: format!("no {} field", COLUMNS[i]),
                })?;
                v[i] = f
                    .parse()
                    .ok()
                    .filter(|x: &f64| x.is_finite())
                    .ok_or_else(|| IdentifyError::Format {
                        log: name.into(),
                        line: n + 1,
                        why: format!("{} = {f:?} is not a number", COLUMNS[i]),
                    })?;
            }
            let row = TelemetryRow {
                t_s: v[0] / 1000.0,
                sticks_sent: v[1] != 0.0,
                rc: [v[2], v[3], v[4], v[5]].map(|s| s.clamp(-100.0, 100.0)),
                pitch_deg: v[6],
                roll_deg: v[7],
                yaw_deg: v[8],
                v_m_s: [v[9] / 10.0, v[10] / 10.0, v[11] / 10.0],
                tof_m: v[12] / 100.0,
            };
            if rows.last().is_some_and(|r| row.t_s <= r.t_s) {
                return Err(IdentifyError::Format {
                    log: name.into(),
                    line: n + 1,
                    why: "time does not increase".into(),
                });
            }
            rows.push(row);
        }
        if rows.len() < 20 {
            return Err(IdentifyError::Format {
                log: name.into(),
                line: 1,
                why: format!("{} rows: too few to identify anything", rows.len()),
            });
        }
        Ok(Log {
            name: name.into(),
            rows,
        })
    }
}
