//! State datagrams (`pitch:0;roll:-1;...;agz:-993.00;`), SDK 1.3, 2.0 and 3.0 field sets.

use crate::units;
use std::fmt;

/// Mission-pad block of SDK 2.0/3.0 state strings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MissionPad {
    /// Pad id 1..=8, or the sentinels -1 (2.0: none; 3.0: detection on, none seen) and -2 (3.0:
    /// detection off).
    pub id: i32,
    /// Drone relative to the pad (wire: cm).
    pub offset_m: [f64; 3],
    /// `mpry`: pitch, roll, yaw relative to the pad.
    pub attitude_deg: [i32; 3],
}

/// One state datagram in SI units. Unit assumptions are in [`crate::units`].
#[derive(Debug, Clone, PartialEq)]
pub struct State {
    /// Present in SDK 2.0/3.0 strings, absent in 1.3.
    pub pad: Option<MissionPad>,
    /// `pitch`, degrees.
    pub pitch_deg: i32,
    /// `roll`, degrees.
    pub roll_deg: i32,
    /// Heading relative to power-on, clockwise positive, degrees.
    pub yaw_deg: i32,
    /// `vgx vgy vgz` (wire: dm/s).
    pub velocity_m_s: [f64; 3],
    /// `templ`: the lowest internal temperature, °C.
    pub temp_low_c: i32,
    /// `temph`: the highest internal temperature, °C.
    pub temp_high_c: i32,
    /// Downward time-of-flight range (wire: cm; 10 on the ground).
    pub tof_m: f64,
    /// Height above the take-off point (wire: cm).
    pub height_m: f64,
    /// `bat`: battery charge, percent.
    pub battery_pct: i32,
    /// Barometric altitude, arbitrary zero.
    pub baro_m: f64,
    /// Motor-on time.
    pub motor_time_s: i32,
    /// `agx agy agz` (wire: 0.001 g).
    pub accel_m_s2: [f64; 3],
    /// Keys this parser does not know, in the order received; written back after `agz`.
    pub extra: Vec<(String, String)>,
}

/// Why a datagram is not a state string.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum StateError {
    /// The datagram is not ASCII.
    #[error("state datagram is not ASCII text")]
    NotText,
    /// A `;`-separated field without its `key:value` colon.
    #[error("state field {0:?} has no ':'")]
    NoColon(String),
    /// A known field whose value is not a number (or, for `mpry`, three integers).
    #[error("state field {key}: cannot read {value:?} as a number")]
    BadNumber {
        /// The field's key.
        key: String,
        /// Its value, as received.
        value: String,
    },
    /// A field every state string has (or one of a partial pad block) is absent.
    #[error("state datagram lacks field {0}")]
    Missing(&'static str),
    /// A known field appears twice.
    #[error("state datagram has field {0} twice")]
    Duplicate(String),
}

// Field indices, in the drone's fixed order.
const KEYS: [&str; 21] = [
    "mid", "x", "y", "z", "mpry", "pitch", "roll", "yaw", "vgx", "vgy", "vgz", "templ", "temph",
    "tof", "h", "bat", "baro", "time", "agx", "agy", "agz",
];
const PAD_FIELDS: usize = 5;

impl State {
    /// Parses one datagram: `key:value;` pairs in any order, unknown keys kept, whitespace and a
    /// trailing `\r\n` tolerated, the pad block optional (all five pad fields or none).
    pub fn parse(datagram: &[u8]) -> Result<State, StateError> {
        if !datagram.is_ascii() {
            return Err(StateError::NotText);
        }
        let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
        let mut nums = [0.0f64; 21];
        let mut mpry = [0i32; 3];
        let mut seen = 0u32;
        let mut extra = Vec::new();
        let mut next = 0usize;
        for piece in datagram.split(|&c| c == b';') {
            let piece = trim(piece);
            if piece.is_empty() {
                continue;
            }
            let colon = piece
                .iter()
                .position(|&c| c == b':')
                .ok_or_else(|| StateError::NoColon(text(piece)))?;
            let (key, value) = (trim(&piece[..colon]), trim(&piece[colon + 1..]));
            // The drone's fixed order makes the next key the likely one.
            let i = if KEYS.get(next).is_some_and(|k| k.as_bytes() == key) {
                next
            } else if let Some(i) = KEYS.iter().position(|k| k.as_bytes() == key) {
                i
            } else {
                extra.push((text(key), text(value)));
                continue;
            };
            next = i + 1;
            if seen & (1 << i) != 0 {
                return Err(StateError::Duplicate(text(key)));
            }
            seen |= 1 << i;
            let bad = || StateError::BadNumber {
                key: text(key),
                value: text(value),
            };
            if i == 4 {
                let mut parts = value.split(|&c| c == b',');
                for slot in &mut mpry {
                    *slot = parts
                        .next()
                        .and_then(|p| parse_int(trim(p)))
                        .ok_or_else(bad)?;
                }
                if parts.next().is_some() {
                    return Err(bad());
                }
            } else {
                nums[i] = parse_number(value).ok_or_else(bad)?;
            }
        }
        let pad_mask = (1u32 << PAD_FIELDS) - 1;
        let pad = match seen & pad_mask {
            0 => None,
            m if m == pad_mask => Some(MissionPad {
                id: nums[0] as i32,
                offset_m: [nums[1], nums[2], nums[3]].map(units::cm_to_m),
                attitude_deg: mpry,
            }),
            m => {
                return Err(StateError::Missing(
                    KEYS[(!m & pad_mask).trailing_zeros() as usize],
                ))
            }
        };
        let core = !pad_mask & ((1u32 << KEYS.len()) - 1);
        if seen & core != core {
            return Err(StateError::Missing(
                KEYS[(!seen & core).trailing_zeros() as usize],
            ));
        }
        Ok(State {
            pad,
            pitch_deg: nums[5] as i32,
            roll_deg: nums[6] as i32,
            yaw_deg: nums[7] as i32,
            velocity_m_s: [nums[8], nums[9], nums[10]].map(units::dm_s_to_m_s),
            temp_low_c: nums[11] as i32,
            temp_high_c: nums[12] as i32,
            tof_m: units::cm_to_m(nums[13]),
            height_m: units::cm_to_m(nums[14]),
            battery_pct: nums[15] as i32,
            baro_m: nums[16],
            motor_time_s: nums[17] as i32,
            accel_m_s2: [nums[18], nums[19], nums[20]].map(units::milli_g_to_m_s2),
            extra,
        })
    }
}

fn trim(b: &[u8]) -> &[u8] {
    let junk = |c: &u8| c.is_ascii_whitespace() || *c == 0;
    let start = b.iter().position(|c| !junk(c)).unwrap_or(b.len());
    let end = b.iter().rposition(|c| !junk(c)).map_or(start, |e| e + 1);
    &b[start..end]
}

/// Decimals by hand (the hot path). `m / 10^k` with both exact in f64 is correctly rounded, so
/// the result equals `str::parse`'s; anything longer or with an exponent goes to `str::parse`.
fn parse_number(s: &[u8]) -> Option<f64> {
    let (neg, body) = match s.first()? {
        b'-' => (true, &s[1..]),
        b'+' => (false, &s[1..]),
        _ => (false, s),
    };
    let mut mantissa: u64 = 0;
    let mut digits = 0;
    let mut frac: Option<u32> = None;
    for &c in body {
        match c {
            b'0'..=b'9' => {
                digits += 1;
                if digits > 15 {
                    return slow_number(s);
                }
                mantissa = mantissa * 10 + u64::from(c - b'0');
                if let Some(f) = &mut frac {
                    *f += 1;
                }
            }
            b'.' if frac.is_none() => frac = Some(0),
            _ => return slow_number(s),
        }
    }
    if digits == 0 {
        return slow_number(s);
    }
    let v = match frac {
        None | Some(0) => mantissa as f64,
        Some(k) => mantissa as f64 / POW10[k as usize],
    };
    Some(if neg { -v } else { v })
}

// Exact powers of ten up to the 15 digits the fast path takes (`powi` costs a libm call).
const POW10: [f64; 16] = [
    1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15,
];

fn slow_number(s: &[u8]) -> Option<f64> {
    let v: f64 = std::str::from_utf8(s).ok()?.parse().ok()?;
    v.is_finite().then_some(v)
}

fn parse_int(s: &[u8]) -> Option<i32> {
    let (neg, digits) = match s.first()? {
        b'-' => (true, &s[1..]),
        b'+' => (false, &s[1..]),
        _ => (false, s),
    };
    if digits.is_empty() || digits.len() > 9 {
        return None;
    }
    let mut v: i32 = 0;
    for &d in digits {
        if !d.is_ascii_digit() {
            return None;
        }
        v = v * 10 + i32::from(d - b'0');
    }
    Some(if neg { -v } else { v })
}

impl fmt::Display for State {
    /// The datagram as the drone sends it (without the trailing `\r\n`): ints as `%d`, floats as
    /// `%.2f`, in the drone's field order.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let i = |v: f64| v.round() as i64;
        if let Some(p) = &self.pad {
            let o = p.offset_m.map(units::m_to_cm);
            let a = p.attitude_deg;
            write!(
                f,
                "mid:{};x:{};y:{};z:{};mpry:{},{},{};",
                p.id,
                i(o[0]),
                i(o[1]),
                i(o[2]),
                a[0],
                a[1],
                a[2]
            )?;
        }
        let v = self.velocity_m_s.map(units::m_s_to_dm_s);
        let a = self.accel_m_s2.map(units::m_s2_to_milli_g);
        write!(
            f,
            "pitch:{};roll:{};yaw:{};vgx:{};vgy:{};vgz:{};templ:{};temph:{};tof:{};h:{};bat:{};baro:{:.2};time:{};\
             agx:{:.2};agy:{:.2};agz:{:.2};",
            self.pitch_deg,
            self.roll_deg,
            self.yaw_deg,
            i(v[0]),
            i(v[1]),
            i(v[2]),
            self.temp_low_c,
            self.temp_high_c,
            i(units::m_to_cm(self.tof_m)),
            i(units::m_to_cm(self.height_m)),
            self.battery_pct,
            self.baro_m,
            self.motor_time_s,
            a[0],
            a[1],
            a[2]
        )?;
        for (k, v) in &self.extra {
            write!(f, "{k}:{v};")?;
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const V13: &str =
        "pitch:0;roll:-1;yaw:0;vgx:0;vgy:0;vgz:0;templ:46;temph:49;tof:10;h:0;bat:100;baro:18.92;\
                       time:0;agx:-12.00;agy:16.00;agz:-993.00;";
    const V20: &str =
        "mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:0;roll:5;yaw:0;vgx:0;vgy:0;vgz:0;templ:44;temph:47;\
                       tof:10;h:0;bat:100;baro:17.84;time:0;agx:10.00;agy:-98.00;agz:-988.00;";
    const V30: &str = "mid:-1;x:-100;y:-100;z:-100;mpry:-1,-1,-1;pitch:0;roll:0;yaw:-3;vgx:0;vgy:0;vgz:1;\
                       templ:58;temph:60;tof:71;h:50;bat:82;baro:-57.14;time:14;agx:17.00;agy:-4.00;agz:-956.00;";

    #[test]
    fn parses_all_three_field_sets_and_writes_them_back() {
        for s in [V13, V20, V30] {
            let st = State::parse(s.as_bytes()).unwrap();
            assert_eq!(st.to_string(), s);
            let crlf = format!("{s}\r\n");
            assert_eq!(State::parse(crlf.as_bytes()).unwrap(), st);
        }
        let st = State::parse(V30.as_bytes()).unwrap();
        let pad = st.pad.unwrap();
        assert_eq!(pad.id, -1);
        assert_eq!(pad.offset_m, [-1.0, -1.0, -1.0]);
        assert_eq!(pad.attitude_deg, [-1, -1, -1]);
        assert_eq!(st.height_m, 0.5);
        assert_eq!(st.tof_m, 0.71);
        assert!((st.velocity_m_s[2] - 0.1).abs() < 1e-12);
        assert!((st.accel_m_s2[2] + 0.956 * units::G_M_S2).abs() < 1e-9);
        assert!(State::parse(V13.as_bytes()).unwrap().pad.is_none());
    }

    #[test]
    fn rejects_broken_strings_with_the_field_named() {
        assert_eq!(State::parse(b"pitch:0;"), Err(StateError::Missing("roll")));
        let no_bat = V13.replace("bat:100;", "");
        assert_eq!(
            State::parse(no_bat.as_bytes()),
            Err(StateError::Missing("bat"))
        );
        let bad = V13.replace("tof:10", "tof:ten");
        assert!(matches!(
            State::parse(bad.as_bytes()),
            Err(StateError::BadNumber { .. })
        ));
        let half_pad = format!("mid:1;{V13}");
        assert_eq!(
            State::parse(half_pad.as_bytes()),
            Err(StateError::Missing("x"))
        );
        let twice = format!("{V13}bat:3;");
        assert!(matches!(
            State::parse(twice.as_bytes()),
            Err(StateError::Duplicate(_))
        ));
        assert!(matches!(
            State::parse(b"pitch"),
            Err(StateError::NoColon(_))
        ));
        assert!(matches!(
            State::parse(b"baro:inf;"),
            Err(StateError::BadNumber { .. })
        ));
        assert_eq!(State::parse(&[0xff]), Err(StateError::NotText));
    }

    #[test]
    fn the_fast_number_path_agrees_with_str_parse() {
        for t in [
            "18.92",
            "-142.60",
            "-0.00",
            "0",
            "-993.00",
            "1.5",
            "123456789.12",
            "1234567890123456.5",
            "007",
            "3.",
            "1e3",
            "+4.25",
        ] {
            let want: f64 = t.parse().unwrap();
            let got = parse_number(t.as_bytes()).unwrap();
            assert_eq!(got.to_bits(), want.to_bits(), "{t}");
        }
        for t in ["", "-", ".", "1.2.3", "12a", "inf", "NaN"] {
            assert_eq!(parse_number(t.as_bytes()), None, "{t}");
        }
    }

    #[test]
    fn keeps_unknown_keys() {
        let s = format!("{V13}wifi:90;");
        let st = State::parse(s.as_bytes()).unwrap();
        assert_eq!(st.extra, vec![("wifi".to_string(), "90".to_string())]);
        assert_eq!(st.to_string(), s);
    }
}
