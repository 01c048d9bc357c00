//! Typed SDK commands: argument rules, wire encoding and wire decoding.

use std::fmt;

/// The SDK generation a drone speaks. Some commands and ranges exist only in later versions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Default)]
pub enum Sdk {
    /// Plain Tello, firmware 01.04.x.
    V1_3,
    /// Tello EDU, firmware 02.04.x.
    #[default]
    V2_0,
    /// RoboMaster TT, and Tello EDU on firmware 02.05.x and later.
    V3_0,
}

impl Sdk {
    /// The answer of `sdk?`, or `None` where the firmware does not know the query (1.3).
    pub fn sdk_reply(self) -> Option<&'static str> {
        match self {
            Sdk::V1_3 => None,
            Sdk::V2_0 => Some("20"),
            Sdk::V3_0 => Some("30"),
        }
    }
}

impl std::str::FromStr for Sdk {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.trim() {
            "1.3" | "13" => Ok(Sdk::V1_3),
            "2.0" | "2" | "20" => Ok(Sdk::V2_0),
            "3.0" | "3" | "30" => Ok(Sdk::V3_0),
            other => Err(format!(
                "unknown SDK version {other:?} (expected 1.3, 2.0 or 3.0)"
            )),
        }
    }
}

impl fmt::Display for Sdk {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Sdk::V1_3 => "1.3",
            Sdk::V2_0 => "2.0",
            Sdk::V3_0 => "3.0",
        })
    }
}

/// Body-axis direction of a relative move.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Direction {
    /// `up`: climb (body z, up).
    Up,
    /// `down`: descend.
    Down,
    /// `left`: to the drone's left (body y).
    Left,
    /// `right`: to the drone's right.
    Right,
    /// `forward`: where the front camera looks (body x).
    Forward,
    /// `back`: away from where the front camera looks.
    Back,
}

impl Direction {
    /// Every direction, in the order of the SDK guide.
    pub const ALL: [Direction; 6] = [
        Direction::Up,
        Direction::Down,
        Direction::Left,
        Direction::Right,
        Direction::Forward,
        Direction::Back,
    ];
    /// The command word on the wire (`up`, `forward`, ...).
    pub fn word(self) -> &'static str {
        match self {
            Direction::Up => "up",
            Direction::Down => "down",
            Direction::Left => "left",
            Direction::Right => "right",
            Direction::Forward => "forward",
            Direction::Back => "back",
        }
    }
}

/// Sense of a rotation seen from above: `cw` (clockwise) or `ccw`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Rotation {
    /// `cw`: clockwise seen from above (the heading, `yaw`, grows).
    Clockwise,
    /// `ccw`: counter-clockwise seen from above.
    CounterClockwise,
}

/// Direction of a `flip`, relative to the drone's body: `l`, `r`, `f` or `b` on the wire.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum FlipDir {
    /// `flip l`: roll over to the left.
    Left,
    /// `flip r`: roll over to the right.
    Right,
    /// `flip f`: pitch over forwards.
    Forward,
    /// `flip b`: pitch over backwards.
    Back,
}

impl FlipDir {
    fn letter(self) -> &'static str {
        match self {
            FlipDir::Left => "l",
            FlipDir::Right => "r",
            FlipDir::Forward => "f",
            FlipDir::Back => "b",
        }
    }
}

/// A mission pad id as written on the wire: `m1`..`m8`, and in SDK 3.0 `m-1` and `m-2`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct MissionPadId(pub i8);

/// Read commands (`xxx?`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Query {
    /// `speed?`: the speed set for moves (reply in cm/s).
    Speed,
    /// `battery?`: the battery charge, percent.
    Battery,
    /// `time?`: the motors' running time (reply e.g. `12s`).
    Time,
    /// `wifi?`: the Wi-Fi signal-to-noise ratio.
    Wifi,
    /// `sdk?` (SDK 2.0+): the SDK version (`20`, `30`).
    Sdk,
    /// `sn?` (SDK 2.0+): the serial number.
    Sn,
    /// `hardware?` (SDK 3.0): the hardware (`TELLO` or `RMTT`).
    Hardware,
    /// `wifiversion?` (SDK 3.0): the Wi-Fi module's version.
    WifiVersion,
    /// `ap?` (SDK 3.0): the access point the drone joins in station mode.
    Ap,
    /// `ssid?` (SDK 3.0): the drone's own Wi-Fi network name.
    Ssid,
    /// `height?`: height above the take-off point (reply in dm, e.g. `81dm`).
    Height,
    /// `temp?`: the lowest and highest internal temperature (reply e.g. `63~66C`).
    Temp,
    /// `attitude?`: pitch, roll and yaw in degrees (`pitch:P;roll:R;yaw:Y;`).
    Attitude,
    /// `baro?`: barometric altitude, metres with an arbitrary zero.
    Baro,
    /// `acceleration?`: accelerations, 0.001 g (`agx:X;agy:Y;agz:Z;`).
    Acceleration,
    /// `tof?`: the downward time-of-flight range (reply in mm, e.g. `801mm`).
    Tof,
    /// `active?` (SDK 3.0): whether the drone is flying (`1`) or not (`0`).
    Active,
}

impl Query {
    /// Every read command, in the order of the SDK guides.
    pub const ALL: [Query; 17] = [
        Query::Speed,
        Query::Battery,
        Query::Time,
        Query::Wifi,
        Query::Sdk,
        Query::Sn,
        Query::Hardware,
        Query::WifiVersion,
        Query::Ap,
        Query::Ssid,
        Query::Height,
        Query::Temp,
        Query::Attitude,
        Query::Baro,
        Query::Acceleration,
        Query::Tof,
        Query::Active,
    ];

    /// The command on the wire, question mark included (`battery?`).
    pub fn word(self) -> &'static str {
        match self {
            Query::Speed => "speed?",
            Query::Battery => "battery?",
            Query::Time => "time?",
            Query::Wifi => "wifi?",
            Query::Sdk => "sdk?",
            Query::Sn => "sn?",
            Query::Hardware => "hardware?",
            Query::WifiVersion => "wifiversion?",
            Query::Ap => "ap?",
            Query::Ssid => "ssid?",
            Query::Height => "height?",
            Query::Temp => "temp?",
            Query::Attitude => "attitude?",
            Query::Baro => "baro?",
            Query::Acceleration => "acceleration?",
            Query::Tof => "tof?",
            Query::Active => "active?",
        }
    }

    fn min_sdk(self) -> Sdk {
        match self {
            Query::Sdk | Query::Sn => Sdk::V2_0,
            Query::Hardware | Query::WifiVersion | Query::Ap | Query::Ssid | Query::Active => {
                Sdk::V3_0
            }
            _ => Sdk::V1_3,
        }
    }
}

/// One SDK command. Numbers are kept as the wire's integers, in the units their names give;
/// [`Command::check`] says whether a drone of a given SDK accepts them.
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub enum Command {
    /// Enter SDK mode; starts the state stream.
    Command,
    /// `takeoff`: take off and hover; answered once airborne.
    Takeoff,
    /// `land`: land; answered on the ground.
    Land,
    /// `streamon`: start the H.264 video stream (by default to UDP port 11111).
    StreamOn,
    /// `streamoff`: stop the video stream.
    StreamOff,
    /// Cut the motors at once. The drone usually sends no reply.
    Emergency,
    /// Hover now, cancelling a running move (which then reports `forced stop`).
    Stop,
    /// Reboot; no reply.
    Reboot,
    /// `motoron` (SDK 3.0): spin the motors at idle, on the ground, without taking off.
    MotorOn,
    /// `motoroff` (SDK 3.0): stop the motors `motoron` started.
    MotorOff,
    /// `throwfly` (SDK 3.0): take off when tossed (within 5 s of the command).
    ThrowFly,
    /// Resets the 15 s watchdog (SDK 3.0, undocumented).
    Keepalive,
    /// `up`, `down`, `left`, `right`, `forward`, `back`: a straight move in the body frame.
    Move {
        /// Which way, in the body frame.
        direction: Direction,
        /// How far, cm (20..=500).
        distance_cm: i32,
    },
    /// `cw` or `ccw`: turn on the spot.
    Rotate {
        /// Which sense, seen from above.
        rotation: Rotation,
        /// How far, degrees (1..=360; 1..=3600 in SDK 1.3).
        angle_deg: i32,
    },
    /// `flip l|r|f|b`: a flip (the drone refuses it below 50 % battery).
    Flip(FlipDir),
    /// `go x y z speed [mid]`: fly straight to a point, relative to the drone's body (x
    /// forward, y left, z up) or, with a pad, to the pad's frame.
    Go {
        /// Forward, cm (-500..=500).
        x_cm: i32,
        /// Left, cm (-500..=500).
        y_cm: i32,
        /// Up, cm (-500..=500; 0..=500 above a pad in SDK 3.0).
        z_cm: i32,
        /// Speed, cm/s (10..=100).
        speed_cm_s: i32,
        /// The mission pad whose frame the point is in (SDK 2.0+); `None` for the body frame.
        pad: Option<MissionPadId>,
    },
    /// `curve x1 y1 z1 x2 y2 z2 speed [mid]`: fly an arc through `p1` to `p2`, both in the
    /// body frame (or the pad's); the arc's radius must lie within 0.5..=10 m.
    Curve {
        /// The point the arc passes through: x forward, y left, z up, cm (each -500..=500).
        p1_cm: [i32; 3],
        /// The arc's end: x forward, y left, z up, cm (each -500..=500).
        p2_cm: [i32; 3],
        /// Speed along the arc, cm/s (10..=60).
        speed_cm_s: i32,
        /// The mission pad whose frame both points are in (SDK 2.0+); `None` for the body frame.
        pad: Option<MissionPadId>,
    },
    /// `jump x y z speed yaw mid1 mid2` (SDK 2.0+): fly to a point in pad `pad1`'s frame,
    /// find pad `pad2` there and turn to `yaw_deg` in its frame.
    Jump {
        /// The point in `pad1`'s frame: x, y, z, cm (each -500..=500).
        p_cm: [i32; 3],
        /// Speed, cm/s (10..=100).
        speed_cm_s: i32,
        /// Heading to turn to over `pad2`, degrees (-360..=360).
        yaw_deg: i32,
        /// The pad the drone starts over.
        pad1: MissionPadId,
        /// The pad the drone flies to.
        pad2: MissionPadId,
    },
    /// `speed x`: the speed of later moves.
    Speed {
        /// Speed, cm/s (10..=100).
        speed_cm_s: i32,
    },
    /// Stick input, each channel -100..=100. Never answered.
    Rc {
        /// Roll channel: -100 (left) ..= 100 (right).
        left_right: i32,
        /// Pitch channel: -100 (back) ..= 100 (forward).
        forward_back: i32,
        /// Throttle channel: -100 (down) ..= 100 (up).
        up_down: i32,
        /// Yaw channel: -100 (counter-clockwise) ..= 100 (clockwise).
        yaw: i32,
    },
    /// `wifi ssid pass`: rename the drone's own Wi-Fi network and set its password.
    Wifi {
        /// The new network name (printable ASCII, no spaces).
        ssid: String,
        /// The new password (printable ASCII, no spaces).
        password: String,
    },
    /// `ap ssid pass` (SDK 2.0+): join an access point as a station.
    Ap {
        /// The access point's network name (printable ASCII, no spaces).
        ssid: String,
        /// Its password (printable ASCII, no spaces).
        password: String,
    },
    /// `mon` (SDK 2.0+): turn mission pad detection on.
    MissionPadOn,
    /// `moff` (SDK 2.0+): turn mission pad detection off.
    MissionPadOff,
    /// 0 = downward camera, 1 = forward, 2 = both.
    MissionPadDirection(i32),
    /// SDK 3.0: client-side ports for state and video.
    Port {
        /// The client's port for state datagrams (1025..=65535).
        state_port: i32,
        /// The client's port for video (1025..=65535).
        video_port: i32,
    },
    /// 5, 15 or 30 frames per second (`low`, `middle`, `high`).
    SetFps(i32),
    /// 0 = auto, 1..=5 Mbps.
    SetBitrate(i32),
    /// 720 or 480 (`high`, `low`).
    SetResolution(i32),
    /// 0 = forward camera, 1 = downward camera.
    DownVision(i32),
    /// A read command (`battery?`, ...).
    Query(Query),
    /// SDK 3.0 commands passed to the open-source controller; the text after `EXT `.
    Ext(String),
}

/// Why a drone would refuse a command's arguments. Raised before anything is sent.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CommandError {
    /// An argument outside the range the drone accepts.
    #[error("{command}: {field} = {value} is outside {min}..={max}")]
    OutOfRange {
        /// The command's wire name.
        command: &'static str,
        /// The argument's name.
        field: &'static str,
        /// The value given.
        value: i64,
        /// The lowest accepted value.
        min: i64,
        /// The highest accepted value.
        max: i64,
    },
    /// A `go`, `curve` or `jump` point whose x, y and z all lie within -20..=20 cm: too short a
    /// move for the drone.
    #[error(
        "{command}: x, y and z all lie within -20..=20 cm; the drone refuses such a short move"
    )]
    TooShort {
        /// The command's wire name.
        command: &'static str,
    },
    /// A `curve` whose arc has a radius outside 0.5..=10 m (or the points are collinear).
    #[error(
        "curve: the arc through the two points has radius {radius_m:.2} m, outside 0.5..=10 m"
    )]
    CurveRadius {
        /// The radius of the circle through the drone (the origin) and both points, m.
        radius_m: f64,
    },
    /// A command the drone's SDK version does not know.
    #[error("{command} needs SDK {needs} but the drone speaks SDK {has}")]
    NotInSdk {
        /// The command's wire name.
        command: &'static str,
        /// The first SDK version that knows it.
        needs: Sdk,
        /// The SDK version the drone speaks.
        has: Sdk,
    },
    /// A text argument (SSID, password, `EXT` text) that is empty or not printable ASCII.
    #[error("{command}: {field} must be non-empty printable ASCII without spaces")]
    BadText {
        /// The command's wire name.
        command: &'static str,
        /// The argument's name.
        field: &'static str,
    },
}

/// Why a datagram is not a valid command (what the simulator answers depends on the kind).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ParseError {
    /// The datagram is not ASCII text.
    #[error("not ASCII text")]
    NotText,
    /// Nothing but whitespace and NULs.
    #[error("empty command")]
    Empty,
    /// A first word no command has (or one the drone's SDK version does not know).
    #[error("unknown command {0:?}")]
    Unknown(String),
    /// A known command with arguments of the wrong number or form.
    #[error("{command}: expected {expected}")]
    Malformed {
        /// The command's wire name.
        command: &'static str,
        /// What its arguments should be, in words.
        expected: &'static str,
    },
    /// Well-formed, but against the drone's argument rules.
    #[error(transparent)]
    Invalid(#[from] CommandError),
}

impl Command {
    /// The first word on the wire (`forward`, `cw`, `battery?`, ...).
    pub fn name(&self) -> &'static str {
        match self {
            Command::Command => "command",
            Command::Takeoff => "takeoff",
            Command::Land => "land",
            Command::StreamOn => "streamon",
            Command::StreamOff => "streamoff",
            Command::Emergency => "emergency",
            Command::Stop => "stop",
            Command::Reboot => "reboot",
            Command::MotorOn => "motoron",
            Command::MotorOff => "motoroff",
            Command::ThrowFly => "throwfly",
            Command::Keepalive => "keepalive",
            Command::Move { direction, .. } => direction.word(),
            Command::Rotate {
                rotation: Rotation::Clockwise,
                ..
            } => "cw",
            Command::Rotate {
                rotation: Rotation::CounterClockwise,
                ..
            } => "ccw",
            Command::Flip(_) => "flip",
            Command::Go { .. } => "go",
            Command::Curve { .. } => "curve",
            Command::Jump { .. } => "jump",
            Command::Speed { .. } => "speed",
            Command::Rc { .. } => "rc",
            Command::Wifi { .. } => "wifi",
            Command::Ap { .. } => "ap",
            Command::MissionPadOn => "mon",
            Command::MissionPadOff => "moff",
            Command::MissionPadDirection(_) => "mdirection",
            Command::Port { .. } => "port",
            Command::SetFps(_) => "setfps",
            Command::SetBitrate(_) => "setbitrate",
            Command::SetResolution(_) => "setresolution",
            Command::DownVision(_) => "downvision",
            Command::Query(q) => q.word(),
            Command::Ext(_) => "EXT",
        }
    }

    /// True for commands that physically move the drone. Their replies come when the manoeuvre
    /// ends, and a driver must never send one twice.
    pub fn is_motion(&self) -> bool {
        matches!(
            self,
            Command::Takeoff
                | Command::Land
                | Command::Move { .. }
                | Command::Rotate { .. }
                | Command::Flip(_)
                | Command::Go { .. }
                | Command::Curve { .. }
                | Command::Jump { .. }
                | Command::ThrowFly
                | Command::MotorOn
                | Command::MotorOff
        )
    }

    /// True where the drone sends no reply at all (`rc`, `emergency` in practice, `reboot`).
    pub fn expects_no_reply(&self) -> bool {
        matches!(
            self,
            Command::Rc { .. } | Command::Emergency | Command::Reboot
        )
    }

    /// True where sending the command twice has the same effect as sending it once, so a lost
    /// reply may be answered by sending it again.
    pub fn is_idempotent(&self) -> bool {
        !self.is_motion()
            && !matches!(
                self,
                Command::Emergency
                    | Command::Reboot
                    | Command::Wifi { .. }
                    | Command::Ap { .. }
                    | Command::Ext(_)
            )
    }

    /// The minimum SDK version that knows the command.
    pub fn min_sdk(&self) -> Sdk {
        match self {
            Command::Stop
            | Command::Go { pad: Some(_), .. }
            | Command::Curve { pad: Some(_), .. }
            | Command::Jump { .. }
            | Command::Ap { .. }
            | Command::MissionPadOn
            | Command::MissionPadOff
            | Command::MissionPadDirection(_) => Sdk::V2_0,
            Command::Reboot
            | Command::MotorOn
            | Command::MotorOff
            | Command::ThrowFly
            | Command::Keepalive
            | Command::Port { .. }
            | Command::SetFps(_)
            | Command::SetBitrate(_)
            | Command::SetResolution(_)
            | Command::DownVision(_)
            | Command::Ext(_) => Sdk::V3_0,
            Command::Query(q) => q.min_sdk(),
            _ => Sdk::V1_3,
        }
    }

    /// Applies the drone's argument rules for `sdk`.
    pub fn check(&self, sdk: Sdk) -> Result<(), CommandError> {
        let name = self.name();
        let needs = self.min_sdk();
        if sdk < needs {
            return Err(CommandError::NotInSdk {
                command: name,
                needs,
                has: sdk,
            });
        }
        let range = |field: &'static str, value: i32, min: i32, max: i32| {
            if value < min || value > max {
                Err(CommandError::OutOfRange {
                    command: name,
                    field,
                    value: value.into(),
                    min: min.into(),
                    max: max.into(),
                })
            } else {
                Ok(())
            }
        };
        let point = |p: [i32; 3], zmin: i32| -> Result<(), CommandError> {
            range("x", p[0], -500, 500)?;
            range("y", p[1], -500, 500)?;
            range("z", p[2], zmin, 500)?;
            if p.iter().all(|c| (-20..=20).contains(c)) {
                return Err(CommandError::TooShort { command: name });
            }
            Ok(())
        };
        let pad = |p: MissionPadId| {
            let min = if sdk >= Sdk::V3_0 { -2 } else { 1 };
            if p.0 == 0 {
                return range("mid", 0, 1, 8);
            }
            range("mid", p.0.into(), min, 8)
        };
        let text = |field: &'static str, s: &str| {
            if s.is_empty() || !s.bytes().all(|b| b.is_ascii_graphic()) {
                Err(CommandError::BadText {
                    command: name,
                    field,
                })
            } else {
                Ok(())
            }
        };
        match self {
            Command::Move { distance_cm, .. } => range("distance_cm", *distance_cm, 20, 500),
            Command::Rotate { angle_deg, .. } => {
                let max = if sdk == Sdk::V1_3 { 3600 } else { 360 };
                range("angle_deg", *angle_deg, 1, max)
            }
            Command::Go {
                x_cm,
                y_cm,
                z_cm,
                speed_cm_s,
                pad: p,
            } => {
                let zmin = if p.is_some() && sdk >= Sdk::V3_0 {
                    0
                } else {
                    -500
                };
                point([*x_cm, *y_cm, *z_cm], zmin)?;
                range("speed_cm_s", *speed_cm_s, 10, 100)?;
                p.map_or(Ok(()), pad)
            }
            Command::Curve {
                p1_cm,
                p2_cm,
                speed_cm_s,
                pad: p,
            } => {
                point(*p1_cm, -500)?;
                point(*p2_cm, -500)?;
                range("speed_cm_s", *speed_cm_s, 10, 60)?;
                let radius_m = curve_radius_cm(*p1_cm, *p2_cm) / 100.0;
                if !(0.5..=10.0).contains(&radius_m) {
                    return Err(CommandError::CurveRadius { radius_m });
                }
                p.map_or(Ok(()), pad)
            }
            Command::Jump {
                p_cm,
                speed_cm_s,
                yaw_deg,
                pad1,
                pad2,
            } => {
                point(*p_cm, -500)?;
                range("speed_cm_s", *speed_cm_s, 10, 100)?;
                range("yaw_deg", *yaw_deg, -360, 360)?;
                pad(*pad1)?;
                pad(*pad2)
            }
            Command::Speed { speed_cm_s } => range("speed_cm_s", *speed_cm_s, 10, 100),
            Command::Rc {
                left_right,
                forward_back,
                up_down,
                yaw,
            } => {
                range("left_right", *left_right, -100, 100)?;
                range("forward_back", *forward_back, -100, 100)?;
                range("up_down", *up_down, -100, 100)?;
                range("yaw", *yaw, -100, 100)
            }
            Command::Wifi { ssid, password } | Command::Ap { ssid, password } => {
                text("ssid", ssid)?;
                text("password", password)
            }
            Command::MissionPadDirection(d) => range("direction", *d, 0, 2),
            Command::Port {
                state_port,
                video_port,
            } => {
                range("state_port", *state_port, 1025, 65535)?;
                range("video_port", *video_port, 1025, 65535)
            }
            Command::SetFps(f) => match f {
                5 | 15 | 30 => Ok(()),
                _ => range("fps", *f, 30, 30),
            },
            Command::SetBitrate(b) => range("mbps", *b, 0, 5),
            Command::SetResolution(r) => match r {
                480 | 720 => Ok(()),
                _ => range("lines", *r, 720, 720),
            },
            Command::DownVision(d) => range("camera", *d, 0, 1),
            Command::Ext(s) => {
                if s.is_empty() || !s.bytes().all(|b| b.is_ascii_graphic() || b == b' ') {
                    Err(CommandError::BadText {
                        command: name,
                        field: "text",
                    })
                } else {
                    Ok(())
                }
            }
            _ => Ok(()),
        }
    }

    /// Decodes one command datagram. Argument rules are applied for `sdk`; a command the
    /// firmware does not know at that version is reported as [`ParseError::Unknown`].
    pub fn parse(datagram: &[u8], sdk: Sdk) -> Result<Command, ParseError> {
        let text = std::str::from_utf8(datagram).map_err(|_| ParseError::NotText)?;
        if !text.is_ascii() {
            return Err(ParseError::NotText);
        }
        let text = text.trim_matches(|c: char| c.is_ascii_whitespace() || c == '\0');
        let mut words = text.split_ascii_whitespace();
        let head = words.next().ok_or(ParseError::Empty)?;
        let args: Vec<&str> = words.collect();
        let command = parse_words(head, &args, text)?;
        match command.check(sdk) {
            Err(CommandError::NotInSdk { .. }) => Err(ParseError::Unknown(head.to_string())),
            Err(e) => Err(e.into()),
            Ok(()) => Ok(command),
        }
    }
}

fn parse_words(head: &str, args: &[&str], text: &str) -> Result<Command, ParseError> {
    let malformed =
        |command: &'static str, expected: &'static str| ParseError::Malformed { command, expected };
    let int = |command: &'static str, s: &str| -> Result<i32, ParseError> {
        s.parse::<i32>()
            .map_err(|_| malformed(command, "integer arguments"))
    };
    let ints = |command: &'static str, n: usize| -> Result<Vec<i32>, ParseError> {
        if args.len() != n {
            return Err(malformed(command, ARITY[n.min(ARITY.len() - 1)]));
        }
        args.iter().map(|a| int(command, a)).collect()
    };
    let none = |c: Command| -> Result<Command, ParseError> {
        if args.is_empty() {
            Ok(c)
        } else {
            Err(malformed(c.name(), "no arguments"))
        }
    };
    let pad = |command: &'static str, s: &str| -> Result<MissionPadId, ParseError> {
        s.strip_prefix('m')
            .and_then(|n| n.parse::<i8>().ok())
            .map(MissionPadId)
            .ok_or(malformed(command, "a mission pad m1..m8"))
    };
    if let Some(q) = Query::ALL.iter().find(|q| q.word() == head) {
        return none(Command::Query(*q));
    }
    if let Some(d) = Direction::ALL.iter().find(|d| d.word() == head) {
        let v = ints(d.word(), 1)?;
        return Ok(Command::Move {
            direction: *d,
            distance_cm: v[0],
        });
    }
    Ok(match head {
        "command" => none(Command::Command)?,
        "takeoff" => none(Command::Takeoff)?,
        "land" => none(Command::Land)?,
        "streamon" => none(Command::StreamOn)?,
        "streamoff" => none(Command::StreamOff)?,
        "emergency" => none(Command::Emergency)?,
        "stop" => none(Command::Stop)?,
        "reboot" => none(Command::Reboot)?,
        "motoron" => none(Command::MotorOn)?,
        "motoroff" => none(Command::MotorOff)?,
        "throwfly" => none(Command::ThrowFly)?,
        "keepalive" => none(Command::Keepalive)?,
        "mon" => none(Command::MissionPadOn)?,
        "moff" => none(Command::MissionPadOff)?,
        "cw" | "ccw" => {
            let v = ints(if head == "cw" { "cw" } else { "ccw" }, 1)?;
            let rotation = if head == "cw" {
                Rotation::Clockwise
            } else {
                Rotation::CounterClockwise
            };
            Command::Rotate {
                rotation,
                angle_deg: v[0],
            }
        }
        "flip" => match args {
            ["l"] => Command::Flip(FlipDir::Left),
            ["r"] => Command::Flip(FlipDir::Right),
            ["f"] => Command::Flip(FlipDir::Forward),
            ["b"] => Command::Flip(FlipDir::Back),
            _ => return Err(malformed("flip", "one of l, r, f, b")),
        },
        "go" => {
            let (nums, p) = match args.len() {
                4 => (args, None),
                5 => (&args[..4], Some(pad("go", args[4])?)),
                _ => return Err(malformed("go", "x y z speed [mid]")),
            };
            let v: Vec<i32> = nums
                .iter()
                .map(|a| int("go", a))
                .collect::<Result<_, _>>()?;
            Command::Go {
                x_cm: v[0],
                y_cm: v[1],
                z_cm: v[2],
                speed_cm_s: v[3],
                pad: p,
            }
        }
        "curve" => {
            let (nums, p) = match args.len() {
                7 => (args, None),
                8 => (&args[..7], Some(pad("curve", args[7])?)),
                _ => return Err(malformed("curve", "x1 y1 z1 x2 y2 z2 speed [mid]")),
            };
            let v: Vec<i32> = nums
                .iter()
                .map(|a| int("curve", a))
                .collect::<Result<_, _>>()?;
            Command::Curve {
                p1_cm: [v[0], v[1], v[2]],
                p2_cm: [v[3], v[4], v[5]],
                speed_cm_s: v[6],
                pad: p,
            }
        }
        "jump" => {
            if args.len() != 7 {
                return Err(malformed("jump", "x y z speed yaw mid1 mid2"));
            }
            let v: Vec<i32> = args[..5]
                .iter()
                .map(|a| int("jump", a))
                .collect::<Result<_, _>>()?;
            Command::Jump {
                p_cm: [v[0], v[1], v[2]],
                speed_cm_s: v[3],
                yaw_deg: v[4],
                pad1: pad("jump", args[5])?,
                pad2: pad("jump", args[6])?,
            }
        }
        "speed" => Command::Speed {
            speed_cm_s: ints("speed", 1)?[0],
        },
        "rc" => {
            let v = ints("rc", 4)?;
            Command::Rc {
                left_right: v[0],
                forward_back: v[1],
                up_down: v[2],
                yaw: v[3],
            }
        }
        "wifi" | "ap" => match args {
            [ssid, password] => {
                let (ssid, password) = (ssid.to_string(), password.to_string());
                if head == "wifi" {
                    Command::Wifi { ssid, password }
                } else {
                    Command::Ap { ssid, password }
                }
            }
            _ => {
                return Err(malformed(
                    if head == "wifi" { "wifi" } else { "ap" },
                    "ssid password",
                ))
            }
        },
        "mdirection" => Command::MissionPadDirection(ints("mdirection", 1)?[0]),
        "port" => {
            let v = ints("port", 2)?;
            Command::Port {
                state_port: v[0],
                video_port: v[1],
            }
        }
        "setfps" => Command::SetFps(match args {
            ["high"] => 30,
            ["middle"] => 15,
            ["low"] => 5,
            _ => return Err(malformed("setfps", "high, middle or low")),
        }),
        "setbitrate" => Command::SetBitrate(ints("setbitrate", 1)?[0]),
        "setresolution" => Command::SetResolution(match args {
            ["high"] => 720,
            ["low"] => 480,
            _ => return Err(malformed("setresolution", "high or low")),
        }),
        "downvision" => Command::DownVision(ints("downvision", 1)?[0]),
        "EXT" => {
            let rest = text[3..].trim();
            if rest.is_empty() {
                return Err(malformed("EXT", "a controller command"));
            }
            Command::Ext(rest.to_string())
        }
        other => return Err(ParseError::Unknown(other.to_string())),
    })
}

const ARITY: [&str; 5] = [
    "no arguments",
    "one integer",
    "two integers",
    "three integers",
    "four integers",
];

/// Radius in cm of the circle through the origin, `p1` and `p2` (infinite when collinear).
fn curve_radius_cm(p1: [i32; 3], p2: [i32; 3]) -> f64 {
    let a = p1.map(f64::from);
    let b = p2.map(f64::from);
    let d = [a[0] - b[0], a[1] - b[1], a[2] - b[2]];
    let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    let cross = [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ];
    let area2 = norm(cross);
    if area2 < 1e-9 {
        return f64::INFINITY;
    }
    norm(a) * norm(b) * norm(d) / (2.0 * area2)
}

impl fmt::Display for MissionPadId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "m{}", self.0)
    }
}

impl fmt::Display for Command {
    /// The exact wire string.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let name = self.name();
        match self {
            Command::Move { distance_cm, .. } => write!(f, "{name} {distance_cm}"),
            Command::Rotate { angle_deg, .. } => write!(f, "{name} {angle_deg}"),
            Command::Flip(d) => write!(f, "flip {}", d.letter()),
            Command::Go {
                x_cm,
                y_cm,
                z_cm,
                speed_cm_s,
                pad,
            } => {
                write!(f, "go {x_cm} {y_cm} {z_cm} {speed_cm_s}")?;
                pad.map_or(Ok(()), |p| write!(f, " {p}"))
            }
            Command::Curve {
                p1_cm: a,
                p2_cm: b,
                speed_cm_s,
                pad,
            } => {
                write!(
                    f,
                    "curve {} {} {} {} {} {} {speed_cm_s}",
                    a[0], a[1], a[2], b[0], b[1], b[2]
                )?;
                pad.map_or(Ok(()), |p| write!(f, " {p}"))
            }
            Command::Jump {
                p_cm: p,
                speed_cm_s,
                yaw_deg,
                pad1,
                pad2,
            } => {
                write!(
                    f,
                    "jump {} {} {} {speed_cm_s} {yaw_deg} {pad1} {pad2}",
                    p[0], p[1], p[2]
                )
            }
            Command::Speed { speed_cm_s } => write!(f, "speed {speed_cm_s}"),
            Command::Rc {
                left_right,
                forward_back,
                up_down,
                yaw,
            } => {
                write!(f, "rc {left_right} {forward_back} {up_down} {yaw}")
            }
            Command::Wifi { ssid, password } | Command::Ap { ssid, password } => {
                write!(f, "{name} {ssid} {password}")
            }
            Command::MissionPadDirection(d) => write!(f, "mdirection {d}"),
            Command::Port {
                state_port,
                video_port,
            } => write!(f, "port {state_port} {video_port}"),
            Command::SetFps(fps) => f.write_str(match fps {
                5 => "setfps low",
                15 => "setfps middle",
                _ => "setfps high",
            }),
            Command::SetBitrate(b) => write!(f, "setbitrate {b}"),
            Command::SetResolution(r) => f.write_str(if *r == 480 {
                "setresolution low"
            } else {
                "setresolution high"
            }),
            Command::DownVision(d) => write!(f, "downvision {d}"),
            Command::Ext(s) => write!(f, "EXT {s}"),
            _ => f.write_str(name),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ok(s: &str, sdk: Sdk) -> Command {
        let c = Command::parse(s.as_bytes(), sdk).unwrap_or_else(|e| panic!("{s}: {e}"));
        assert_eq!(c.to_string(), s, "round trip");
        c
    }

    #[test]
    fn encodes_exact_wire_strings() {
        let cases = [
            "command",
            "takeoff",
            "land",
            "streamon",
            "streamoff",
            "emergency",
            "stop",
            "forward 50",
            "back 500",
            "up 20",
            "cw 90",
            "ccw 360",
            "flip l",
            "go 50 0 0 30",
            "go 0 0 100 10 m3",
            "curve 100 100 0 200 0 0 30",
            "speed 10",
            "rc -100 0 50 100",
            "mon",
            "moff",
            "mdirection 2",
            "battery?",
            "speed?",
            "height?",
            "tof?",
            "sdk?",
            "sn?",
            "wifi MyNet secret1",
        ];
        for s in cases {
            ok(s, Sdk::V2_0);
        }
        for s in [
            "port 9000 11112",
            "setfps middle",
            "setbitrate 0",
            "setresolution low",
            "keepalive",
            "motoron",
            "EXT led 255 0 0",
            "hardware?",
            "go 0 0 100 10 m-2",
            "jump 100 0 50 50 90 m1 m2",
            "downvision 1",
        ] {
            ok(s, Sdk::V3_0);
        }
        assert_eq!(
            Command::Rc {
                left_right: 1,
                forward_back: -2,
                up_down: 3,
                yaw: -4
            }
            .to_string(),
            "rc 1 -2 3 -4"
        );
    }

    #[test]
    fn applies_the_drone_range_rules() {
        let e = |s: &str| Command::parse(s.as_bytes(), Sdk::V2_0).unwrap_err();
        assert!(matches!(
            e("forward 19"),
            ParseError::Invalid(CommandError::OutOfRange { .. })
        ));
        assert!(matches!(
            e("forward 501"),
            ParseError::Invalid(CommandError::OutOfRange { .. })
        ));
        assert!(matches!(
            e("cw 361"),
            ParseError::Invalid(CommandError::OutOfRange { .. })
        ));
        Command::parse(b"cw 3600", Sdk::V1_3).unwrap();
        // The spec's two observed `out of range` cases.
        assert!(matches!(
            e("go 10 10 10 20"),
            ParseError::Invalid(CommandError::TooShort { .. })
        ));
        assert!(matches!(
            e("go -10 15 0 26"),
            ParseError::Invalid(CommandError::TooShort { .. })
        ));
        Command::parse(b"go 21 0 0 20", Sdk::V2_0).unwrap();
        assert!(matches!(
            e("go 100 0 0 101"),
            ParseError::Invalid(CommandError::OutOfRange { .. })
        ));
        assert!(matches!(
            e("curve 100 100 0 200 0 0 61"),
            ParseError::Invalid(CommandError::OutOfRange { .. })
        ));
        // Collinear points: infinite radius. A tiny arc: radius under 0.5 m.
        assert!(matches!(
            e("curve 100 0 0 200 0 0 30"),
            ParseError::Invalid(CommandError::CurveRadius { .. })
        ));
        assert!(matches!(
            e("curve 30 30 0 60 0 0 30"),
            ParseError::Invalid(CommandError::CurveRadius { .. })
        ));
        assert!(matches!(
            e("rc 0 0 0 101"),
            ParseError::Invalid(CommandError::OutOfRange { .. })
        ));
        assert!(matches!(e("port 80 11111"), ParseError::Unknown(_)));
        assert!(matches!(
            Command::parse(b"port 80 11111", Sdk::V3_0).unwrap_err(),
            ParseError::Invalid(CommandError::OutOfRange { .. })
        ));
        assert!(matches!(e("forward"), ParseError::Malformed { .. }));
        assert!(matches!(e("forward x"), ParseError::Malformed { .. }));
        assert!(matches!(e("takeoff now"), ParseError::Malformed { .. }));
        assert!(matches!(e("dance"), ParseError::Unknown(_)));
        assert!(matches!(e("  "), ParseError::Empty));
        assert!(matches!(
            Command::parse(&[0xff, 0x41], Sdk::V2_0).unwrap_err(),
            ParseError::NotText
        ));
        assert!(matches!(
            Command::parse(b"sdk?", Sdk::V1_3).unwrap_err(),
            ParseError::Unknown(_)
        ));
    }

    #[test]
    fn curve_radius_matches_geometry() {
        // Half circle of radius 1 m: through (100,100,0) to (200,0,0).
        assert!((curve_radius_cm([100, 100, 0], [200, 0, 0]) - 100.0).abs() < 1e-9);
    }

    #[test]
    fn classifies_commands() {
        assert!(Command::Move {
            direction: Direction::Forward,
            distance_cm: 50
        }
        .is_motion());
        assert!(!Command::Query(Query::Battery).is_motion());
        assert!(Command::Query(Query::Battery).is_idempotent());
        assert!(!Command::Takeoff.is_idempotent());
        assert!(Command::Rc {
            left_right: 0,
            forward_back: 0,
            up_down: 0,
            yaw: 0
        }
        .expects_no_reply());
        assert!(Command::Command.is_idempotent());
    }
}
