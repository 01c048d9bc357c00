//! Reply datagrams: classification, and typed values for read commands.

use crate::command::Query;
use crate::units;

/// One reply datagram, classified.
#[derive(Debug, Clone, PartialEq)]
pub enum Reply {
    /// `ok`.
    Ok,
    /// `error`, or `error <reason>`.
    Error(ErrorReason),
    /// `out of range` (any case).
    OutOfRange,
    /// `unknown command`, sometimes followed by `: <cmd>`.
    UnknownCommand(Option<String>),
    /// `forced stop`: sent out of sequence for a move cancelled by `stop`. It answers no command.
    ForcedStop,
    /// `led ok`, `matrix ok`, `ETT ok`: success of an `EXT` command.
    ExtOk(String),
    /// Anything else: the value of a read command (`63`, `81dm`, `TELLO`, ...).
    Value(String),
}

/// The reasons the drone gives after `error`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ErrorReason {
    /// Bare `error` (low battery at take-off is a common cause).
    Generic,
    /// `error Motor stop`: the drone thinks its motors are off (or thermal protection).
    MotorStop,
    /// `error Not joystick`: refused because of stick mode or a command conflict.
    NotJoystick,
    /// `error Auto land`: the drone is landing by itself.
    AutoLand,
    /// `error No valid imu`.
    NoValidImu,
    /// Any other reason, as the drone wrote it.
    Other(String),
}

impl ErrorReason {
    /// The reason as the drone writes it after `error ` (empty for [`ErrorReason::Generic`]).
    pub fn reason(&self) -> &str {
        match self {
            ErrorReason::Generic => "",
            ErrorReason::MotorStop => "Motor stop",
            ErrorReason::NotJoystick => "Not joystick",
            ErrorReason::AutoLand => "Auto land",
            ErrorReason::NoValidImu => "No valid imu",
            ErrorReason::Other(s) => s,
        }
    }
}

/// Why a datagram is not a reply, or a reply not the value a query asked for.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ReplyError {
    /// The datagram is not printable ASCII text.
    #[error("reply is not ASCII text")]
    NotText,
    /// Nothing but whitespace and NULs.
    #[error("empty reply")]
    Empty,
    /// A value that does not read as what the query answers.
    #[error("{query}: cannot read {text:?} as {expected}")]
    BadValue {
        /// The query, as on the wire (`height?`).
        query: &'static str,
        /// The reply's text.
        text: String,
        /// What the value should look like, in words.
        expected: &'static str,
    },
    /// An acknowledgement or error where a query's value was expected.
    #[error("{query}: the drone answered {text:?} instead of a value")]
    NotAValue {
        /// The query, as on the wire (`height?`).
        query: &'static str,
        /// The reply, as the drone sent it.
        text: String,
    },
}

impl Reply {
    /// Classifies one datagram; trailing `\r\n`, spaces and NULs are ignored.
    pub fn parse(datagram: &[u8]) -> Result<Reply, ReplyError> {
        let text = std::str::from_utf8(datagram).map_err(|_| ReplyError::NotText)?;
        if !text.is_ascii() {
            return Err(ReplyError::NotText);
        }
        let text = text.trim_matches(|c: char| c.is_ascii_whitespace() || c == '\0');
        if text.is_empty() {
            return Err(ReplyError::Empty);
        }
        if !text.bytes().all(|b| b.is_ascii_graphic() || b == b' ') {
            return Err(ReplyError::NotText);
        }
        let lower = text.to_ascii_lowercase();
        Ok(if lower == "ok" {
            Reply::Ok
        } else if lower == "out of range" {
            Reply::OutOfRange
        } else if lower == "forced stop" {
            Reply::ForcedStop
        } else if let Some(rest) = lower.strip_prefix("unknown command") {
            let cmd = rest.trim_start_matches(':').trim();
            Reply::UnknownCommand(
                (!cmd.is_empty()).then(|| text[text.len() - cmd.len()..].to_string()),
            )
        } else if lower == "error" {
            Reply::Error(ErrorReason::Generic)
        } else if let Some(rest) = lower.strip_prefix("error ") {
            let reason = text[text.len() - rest.len()..].trim();
            Reply::Error(match rest.trim() {
                "motor stop" => ErrorReason::MotorStop,
                "not joystick" => ErrorReason::NotJoystick,
                "auto land" => ErrorReason::AutoLand,
                "no valid imu" => ErrorReason::NoValidImu,
                _ => ErrorReason::Other(reason.to_string()),
            })
        } else if lower.ends_with(" ok") && lower.split(' ').count() == 2 {
            Reply::ExtOk(text.to_string())
        } else {
            Reply::Value(text.to_string())
        })
    }

    /// True for the replies that mean the command was carried out.
    pub fn is_success(&self) -> bool {
        matches!(self, Reply::Ok | Reply::ExtOk(_))
    }

    /// True for replies that can only answer a control or set command (never a read).
    pub fn is_ack(&self) -> bool {
        !matches!(self, Reply::Value(_))
    }
}

impl std::fmt::Display for Reply {
    /// The reply as the simulator sends it.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Reply::Ok => f.write_str("ok"),
            Reply::Error(ErrorReason::Generic) => f.write_str("error"),
            Reply::Error(e) => write!(f, "error {}", e.reason()),
            Reply::OutOfRange => f.write_str("out of range"),
            Reply::UnknownCommand(None) => f.write_str("unknown command"),
            Reply::UnknownCommand(Some(c)) => write!(f, "unknown command: {c}"),
            Reply::ForcedStop => f.write_str("forced stop"),
            Reply::ExtOk(s) | Reply::Value(s) => f.write_str(s),
        }
    }
}

/// A unit suffix seen on read replies.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Unit {
    /// No suffix: a bare number.
    None,
    /// `dm`.
    Decimetre,
    /// `cm`.
    Centimetre,
    /// `mm`.
    Millimetre,
    /// `s`.
    Second,
    /// `C` (or `c`): degrees Celsius.
    Celsius,
}

/// A number with its unit suffix, e.g. `81dm` or `801mm`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measure {
    /// The number, in `unit`.
    pub value: f64,
    /// Its unit suffix.
    pub unit: Unit,
}

impl Measure {
    /// Reads the leading number and any unit suffix. Never assumes a bare integer.
    pub fn parse(text: &str) -> Option<Measure> {
        let t = text.trim();
        let end = t
            .char_indices()
            .find(|&(i, c)| !(c.is_ascii_digit() || c == '.' || ((c == '-' || c == '+') && i == 0)))
            .map_or(t.len(), |(i, _)| i);
        let value: f64 = t[..end].parse().ok()?;
        let unit = match t[end..].trim() {
            "" => Unit::None,
            "dm" => Unit::Decimetre,
            "cm" => Unit::Centimetre,
            "mm" => Unit::Millimetre,
            "s" => Unit::Second,
            "C" | "c" => Unit::Celsius,
            _ => return None,
        };
        Some(Measure { value, unit })
    }

    /// The value in metres, for length units (a bare number is taken in `bare`).
    fn metres(self, bare: Unit) -> f64 {
        let unit = if self.unit == Unit::None {
            bare
        } else {
            self.unit
        };
        match unit {
            Unit::Decimetre => units::dm_to_m(self.value),
            Unit::Centimetre => units::cm_to_m(self.value),
            Unit::Millimetre => units::mm_to_m(self.value),
            _ => self.value,
        }
    }
}

/// The typed answer to a read command, in SI units.
// Variant names carry their unit (`Height_m`), as the style guide asks.
#[allow(non_camel_case_types)]
#[derive(Debug, Clone, PartialEq)]
pub enum QueryValue {
    /// `speed?`: the speed set for moves, m/s.
    SpeedM_S(f64),
    /// `battery?`: the charge, percent (0..=100).
    BatteryPct(u8),
    /// `time?`: the motors' running time, s.
    FlightTimeS(f64),
    /// `wifi?`: the Wi-Fi signal-to-noise ratio, as the drone gives it.
    WifiSnr(i32),
    /// `height?`: height above the take-off point, m.
    Height_m(f64),
    /// `tof?`: the downward time-of-flight range, m.
    Tof_m(f64),
    /// `baro?`: barometric altitude, m, arbitrary zero.
    Baro_m(f64),
    /// Lowest and highest internal temperature.
    TempC {
        /// Lowest, °C.
        low: f64,
        /// Highest, °C (the lowest again when the drone gives one number).
        high: f64,
    },
    /// `attitude?`: the attitude, degrees.
    AttitudeDeg {
        /// Pitch, degrees.
        pitch: i32,
        /// Roll, degrees.
        roll: i32,
        /// Yaw (heading relative to power-on, clockwise positive), degrees.
        yaw: i32,
    },
    /// Accelerations in m/s^2 (the wire's 0.001 g, see [`crate::units`]).
    AccelM_S2([f64; 3]),
    /// The text of a reply with no number in it (`sn?`, `ssid?`, `sdk?`, ...).
    Text(String),
}

impl Query {
    /// Reads a reply to this query. Acknowledgements and errors are [`ReplyError::NotAValue`].
    pub fn parse_value(self, reply: &Reply) -> Result<QueryValue, ReplyError> {
        let text = match reply {
            Reply::Value(t) => t.as_str(),
            other => {
                return Err(ReplyError::NotAValue {
                    query: self.word(),
                    text: other.to_string(),
                })
            }
        };
        let bad = |expected: &'static str| ReplyError::BadValue {
            query: self.word(),
            text: text.to_string(),
            expected,
        };
        let measure = || Measure::parse(text).ok_or(bad("a number with an optional unit"));
        Ok(match self {
            Query::Speed => QueryValue::SpeedM_S(measure()?.metres(Unit::Centimetre)),
            Query::Battery => {
                let v = measure()?.value;
                if !(0.0..=100.0).contains(&v) {
                    return Err(bad("a percentage 0..=100"));
                }
                QueryValue::BatteryPct(v as u8)
            }
            Query::Time => QueryValue::FlightTimeS(measure()?.value),
            Query::Wifi => QueryValue::WifiSnr(measure()?.value as i32),
            Query::Height => QueryValue::Height_m(measure()?.metres(Unit::Centimetre)),
            Query::Tof => QueryValue::Tof_m(measure()?.metres(Unit::Centimetre)),
            Query::Baro => QueryValue::Baro_m(measure()?.value),
            Query::Temp => {
                // Seen as `63~66C`, or a single number.
                let body = text.trim_end_matches(['C', 'c']);
                let mut parts = body.split('~').map(|p| p.trim().parse::<f64>());
                let low = parts
                    .next()
                    .and_then(Result::ok)
                    .ok_or(bad("a temperature range low~highC"))?;
                let high = match parts.next() {
                    Some(h) => h.map_err(|_| bad("a temperature range low~highC"))?,
                    None => low,
                };
                QueryValue::TempC { low, high }
            }
            Query::Attitude => {
                let v = key_values(text, &["pitch", "roll", "yaw"])
                    .ok_or(bad("pitch:P;roll:R;yaw:Y;"))?;
                QueryValue::AttitudeDeg {
                    pitch: v[0] as i32,
                    roll: v[1] as i32,
                    yaw: v[2] as i32,
                }
            }
            Query::Acceleration => {
                let v =
                    key_values(text, &["agx", "agy", "agz"]).ok_or(bad("agx:X;agy:Y;agz:Z;"))?;
                QueryValue::AccelM_S2(v.map(units::milli_g_to_m_s2))
            }
            _ => QueryValue::Text(text.to_string()),
        })
    }
}

/// Reads `k1:v1;k2:v2;k3:v3;` (or three space-separated numbers).
fn key_values(text: &str, keys: &[&str; 3]) -> Option<[f64; 3]> {
    let mut out = [None; 3];
    for piece in text.split(';').filter(|p| !p.trim().is_empty()) {
        let (k, v) = piece.split_once(':')?;
        let i = keys.iter().position(|key| *key == k.trim())?;
        out[i] = Some(v.trim().parse().ok()?);
    }
    if out.iter().all(Option::is_none) {
        let nums: Vec<f64> = text
            .split_ascii_whitespace()
            .map(|w| w.parse().ok())
            .collect::<Option<_>>()?;
        if nums.len() == 3 {
            return Some([nums[0], nums[1], nums[2]]);
        }
    }
    Some([out[0]?, out[1]?, out[2]?])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classifies_real_replies() {
        let p = |s: &str| Reply::parse(s.as_bytes()).unwrap();
        assert_eq!(p("ok"), Reply::Ok);
        assert_eq!(p("ok\r\n"), Reply::Ok);
        assert_eq!(p("error"), Reply::Error(ErrorReason::Generic));
        assert_eq!(p("error Motor stop"), Reply::Error(ErrorReason::MotorStop));
        assert_eq!(p("error Motor Stop"), Reply::Error(ErrorReason::MotorStop));
        assert_eq!(
            p("error Not joystick"),
            Reply::Error(ErrorReason::NotJoystick)
        );
        assert_eq!(p("error Auto land"), Reply::Error(ErrorReason::AutoLand));
        assert_eq!(
            p("error No valid imu"),
            Reply::Error(ErrorReason::NoValidImu)
        );
        assert_eq!(
            p("error Weird"),
            Reply::Error(ErrorReason::Other("Weird".into()))
        );
        assert_eq!(p("out of range"), Reply::OutOfRange);
        assert_eq!(p("Out of Range"), Reply::OutOfRange);
        assert_eq!(p("unknown command"), Reply::UnknownCommand(None));
        assert_eq!(
            p("unknown command: sdk?"),
            Reply::UnknownCommand(Some("sdk?".into()))
        );
        assert_eq!(p("forced stop"), Reply::ForcedStop);
        assert_eq!(p("matrix ok"), Reply::ExtOk("matrix ok".into()));
        assert_eq!(p("led ok"), Reply::ExtOk("led ok".into()));
        assert_eq!(p("63\n"), Reply::Value("63".into()));
        assert_eq!(p("81dm"), Reply::Value("81dm".into()));
        assert!(Reply::parse(b"").is_err());
        assert!(Reply::parse(b"\r\n").is_err());
        assert!(Reply::parse(&[0xcc, 0x01]).is_err());
        assert_eq!(Reply::parse(b"o\x01k"), Err(ReplyError::NotText));
        for r in [
            "ok",
            "error",
            "error Motor stop",
            "out of range",
            "unknown command: sdk?",
            "forced stop",
            "63",
        ] {
            assert_eq!(p(r).to_string(), r);
        }
    }

    #[test]
    fn reads_values_with_units() {
        let v = |q: Query, s: &str| q.parse_value(&Reply::parse(s.as_bytes()).unwrap()).unwrap();
        assert_eq!(v(Query::Height, "81dm"), QueryValue::Height_m(8.1));
        assert_eq!(v(Query::Height, "0dm"), QueryValue::Height_m(0.0));
        assert_eq!(v(Query::Tof, "801mm"), QueryValue::Tof_m(0.801));
        assert_eq!(v(Query::Battery, "63\n"), QueryValue::BatteryPct(63));
        assert_eq!(v(Query::Speed, "100.0"), QueryValue::SpeedM_S(1.0));
        assert_eq!(
            v(Query::Temp, "63~66C"),
            QueryValue::TempC {
                low: 63.0,
                high: 66.0
            }
        );
        assert_eq!(v(Query::Time, "12s"), QueryValue::FlightTimeS(12.0));
        assert_eq!(v(Query::Baro, "18.92"), QueryValue::Baro_m(18.92));
        assert_eq!(
            v(Query::Attitude, "pitch:1;roll:-2;yaw:30;"),
            QueryValue::AttitudeDeg {
                pitch: 1,
                roll: -2,
                yaw: 30
            }
        );
        assert!(Query::Battery.parse_value(&Reply::Ok).is_err());
        assert!(Query::Battery
            .parse_value(&Reply::Value("lots".into()))
            .is_err());
        assert!(Query::Battery
            .parse_value(&Reply::Value("101".into()))
            .is_err());
    }
}
