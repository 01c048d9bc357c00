//! The swarm configuration file: which drones exist, where they are and how to reach them.
//!
//! One TOML file describes one drone or a mixed swarm through the same code: a `[station]` table
//! (the local address and ports the driver binds) and one `[[drone]]` table per drone (id, name,
//! `kind = "tello"` (the default) or `"anafi"`, address, and for a Tello its ports, SDK version
//! and camera calibration), plus optional `[sim]` settings (seed and fault profiles). [`SwarmConfig::parse`] rejects a broken file with the field and line named.
//! It knows nothing of sockets or flying. The station and drone entries ([`StationAddress`],
//! [`DroneConfig`], [`AnafiConfig`]) are the ones the drivers take: the driver depends on this
//! crate, not the other way round.
//!
//! ```toml
//! [station]
//! bind = "127.0.0.1"      # local address of the command and state sockets
//! command_port = 8889     # local port commands leave from; replies come back to it
//!
//! [[drone]]
//! id = "d1"
//! address = "127.0.1.1"   # the drone (or its bridge); ":port" optional, default 8889
//! state_port = 8890       # local port its state arrives on (SDK 3.0 `port` moves it)
//! video_port = 11111
//! sdk = "2.0"
//! camera = "calib/tello.yaml"
//!
//! [[drone]]
//! id = "a1"
//! kind = "anafi"
//! address = "192.168.42.1" # the Anafi (ARSDK: handshake on TCP 44444, data over UDP)
//! ```

#![warn(missing_docs)]

pub use control::safety::SafetyConfig;
mod entries;
pub use entries::{
    AnafiConfig, DroneConfig, StationAddress, DEFAULT_COMMAND_PORT, DEFAULT_STATE_PORT,
    DEFAULT_VIDEO_PORT,
};
use faults::FaultProfile;
use serde::Deserialize;
use std::collections::HashMap;
use std::net::{IpAddr, SocketAddr};
use std::path::{Path, PathBuf};
use tello::Sdk;
use toml::Spanned;

/// Why a config file could not be used.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file that was being read.
        path: PathBuf,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The text is not valid TOML or breaks a rule of the format.
    #[error("{path}:{line}: {message}")]
    Invalid {
        /// Where the text came from (the file path, or the `origin` given to
        /// [`SwarmConfig::parse`]).
        path: String,
        /// 1-based line of the offending field.
        line: usize,
        /// What is wrong, naming the field.
        message: String,
    },
}

/// Simulator settings: seed and per-direction faults for every simulated drone.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimConfig {
    /// Seed for the simulator's fault randomness (`sim.seed`, default 0).
    pub seed: u64,
    /// Datagrams to the drone (commands).
    pub commands: FaultProfile,
    /// Replies from the drone.
    pub replies: FaultProfile,
    /// State datagrams from the drone.
    pub state: FaultProfile,
}

/// A checked swarm configuration file: the station, every drone and the controller settings.
#[derive(Debug, Clone, PartialEq)]
pub struct SwarmConfig {
    /// `[station]`: the local address and command port the driver binds.
    pub station: StationAddress,
    /// The Tellos.
    pub drones: Vec<DroneConfig>,
    /// The Parrot Anafis.
    pub anafis: Vec<AnafiConfig>,
    /// Every drone's id, Tello or Anafi, in the file's order (the order letters and formation
    /// slots are handed out in).
    pub order: Vec<String>,
    /// `[sim]`: the simulator's seed and fault profiles.
    pub sim: SimConfig,
    /// `[control]`: the PD controller's gains, filter, limits and rate.
    pub control: control::ControllerConfig,
    /// `[safety]`: minimum separation, geofence and low-battery limits.
    pub safety: SafetyConfig,
}

// What the file says, with spans kept for error messages.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFile {
    #[serde(default)]
    station: Option<RawStation>,
    #[serde(default)]
    drone: Vec<RawDrone>,
    #[serde(default)]
    sim: Option<RawSim>,
    control: Option<control::ControllerConfig>,
    safety: Option<SafetyConfig>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawStation {
    bind: Option<Spanned<String>>,
    command_port: Option<Spanned<i64>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawDrone {
    id: Spanned<String>,
    kind: Option<Spanned<String>>,
    name: Option<String>,
    address: Spanned<String>,
    state_port: Option<Spanned<i64>>,
    video_port: Option<Spanned<i64>>,
    sdk: Option<Spanned<String>>,
    camera: Option<String>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSim {
    #[serde(default)]
    seed: u64,
    commands: Option<Spanned<FaultProfile>>,
    replies: Option<Spanned<FaultProfile>>,
    state: Option<Spanned<FaultProfile>>,
}

impl SwarmConfig {
    /// Reads and checks a config file.
    pub fn load(path: &Path) -> Result<SwarmConfig, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let mut cfg = SwarmConfig::parse(&text, &path.display().to_string())?;
        // Camera files are relative to the config file.
        let base = path.parent().unwrap_or(Path::new("."));
        for d in &mut cfg.drones {
            if let Some(c) = &mut d.camera {
                if c.is_relative() {
                    *c = base.join(&*c);
                }
            }
        }
        Ok(cfg)
    }

    /// Parses and checks config text; `origin` names it in errors.
    pub fn parse(text: &str, origin: &str) -> Result<SwarmConfig, ConfigError> {
        let line_of = |offset: usize| text[..offset.min(text.len())].matches('\n').count() + 1;
        let invalid = |offset: usize, message: String| ConfigError::Invalid {
            path: origin.to_string(),
            line: line_of(offset),
            message,
        };
        let raw: RawFile = toml::from_str(text).map_err(|e| {
            let offset = e.span().map_or(0, |s| s.start);
            invalid(offset, e.message().to_string())
        })?;
        let port = |field: &str, v: &Spanned<i64>| -> Result<u16, ConfigError> {
            u16::try_from(*v.get_ref())
                .ok()
                .filter(|p| *p > 0)
                .ok_or_else(|| {
                    invalid(
                        v.span().start,
                        format!("{field} = {} is not a port (1..=65535)", v.get_ref()),
                    )
                })
        };
        let station = match raw.station {
            None => StationAddress {
                bind: IpAddr::from([0, 0, 0, 0]),
                command_port: DEFAULT_COMMAND_PORT,
            },
            Some(s) => StationAddress {
                bind: match &s.bind {
                    None => IpAddr::from([0, 0, 0, 0]),
                    Some(b) => b.get_ref().parse().map_err(|_| {
                        invalid(
                            b.span().start,
                            format!("station.bind = {:?} is not an IP address", b.get_ref()),
                        )
                    })?,
                },
                command_port: s
                    .command_port
                    .as_ref()
                    .map_or(Ok(DEFAULT_COMMAND_PORT), |p| {
                        port("station.command_port", p)
                    })?,
            },
        };
        if raw.drone.is_empty() {
            return Err(invalid(
                text.len(),
                "no [[drone]] table: a swarm needs at least one drone".into(),
            ));
        }
        let mut drones = Vec::new();
        let mut anafis = Vec::new();
        let mut order = Vec::new();
        let mut ids: HashMap<String, usize> = HashMap::new();
        let mut addresses: HashMap<SocketAddr, String> = HashMap::new();
        let mut state_routes: HashMap<(u16, IpAddr), String> = HashMap::new();
        for d in raw.drone {
            let id = d.id.get_ref().trim().to_string();
            if id.is_empty()
                || !id
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                return Err(invalid(
                    d.id.span().start,
                    format!(
                        "drone.id = {:?} must be letters, digits, '-' or '_'",
                        d.id.get_ref()
                    ),
                ));
            }
            if let Some(prev) = ids.insert(id.clone(), d.id.span().start) {
                return Err(invalid(
                    d.id.span().start,
                    format!(
                        "drone.id {id:?} is used twice (first on line {})",
                        line_of(prev)
                    ),
                ));
            }
            let kind = d.kind.as_ref().map_or("tello", |k| k.get_ref().as_str());
            let a = d.address.get_ref().trim();
            match kind {
                "tello" => {}
                "anafi" => {
                    // The Anafi's ports are its own (ARSDK), and its video is RTSP.
                    let tello_only = [
                        ("state_port", d.state_port.as_ref().map(|p| p.span().start)),
                        ("video_port", d.video_port.as_ref().map(|p| p.span().start)),
                        ("sdk", d.sdk.as_ref().map(|p| p.span().start)),
                    ];
                    if let Some((field, Some(at))) = tello_only.iter().find(|(_, at)| at.is_some())
                    {
                        return Err(invalid(
                            *at,
                            format!("drone.{field} is a Tello setting; drone {id:?} is an Anafi"),
                        ));
                    }
                    if d.camera.is_some() {
                        return Err(invalid(
                            d.kind.as_ref().map_or(0, |k| k.span().start),
                            format!("drone {id:?}: camera calibrates a Tello's stream; an Anafi's RTSP stream takes no calibration yet"),
                        ));
                    }
                    let address: IpAddr = a.parse().map_err(|_| {
                        invalid(
                            d.address.span().start,
                            format!("drone.address = {a:?} is not an IP address (an Anafi's ports are fixed)"),
                        )
                    })?;
                    let key = SocketAddr::new(address, anafi::handshake::PORT);
                    if let Some(other) = addresses.insert(key, id.clone()) {
                        return Err(invalid(
                            d.address.span().start,
                            format!("drone.address {address} is also drone {other:?}'s"),
                        ));
                    }
                    order.push(id.clone());
                    anafis.push(AnafiConfig {
                        name: d.name.unwrap_or_else(|| id.clone()),
                        id,
                        address,
                        bind: station.bind,
                    });
                    continue;
                }
                other => {
                    return Err(invalid(
                        d.kind.as_ref().map_or(0, |k| k.span().start),
                        format!("drone.kind = {other:?}: a drone is \"tello\" or \"anafi\""),
                    ))
                }
            }
            let address: SocketAddr = a
                .parse()
                .or_else(|_| {
                    a.parse::<IpAddr>()
                        .map(|ip| SocketAddr::new(ip, DEFAULT_COMMAND_PORT))
                })
                .map_err(|_| {
                    invalid(
                        d.address.span().start,
                        format!("drone.address = {a:?} is not IP or IP:port"),
                    )
                })?;
            if let Some(other) = addresses.insert(address, id.clone()) {
                return Err(invalid(
                    d.address.span().start,
                    format!("drone.address {address} is also drone {other:?}'s"),
                ));
            }
            let state_port = d
                .state_port
                .as_ref()
                .map_or(Ok(DEFAULT_STATE_PORT), |p| port("drone.state_port", p))?;
            let video_port = d
                .video_port
                .as_ref()
                .map_or(Ok(DEFAULT_VIDEO_PORT), |p| port("drone.video_port", p))?;
            let sdk = match &d.sdk {
                None => Sdk::default(),
                Some(s) => s
                    .get_ref()
                    .parse()
                    .map_err(|e: String| invalid(s.span().start, format!("drone.sdk: {e}")))?,
            };
            // State is told apart by local port and source IP; two drones sharing both are
            // ambiguous.
            if let Some(other) = state_routes.insert((state_port, address.ip()), id.clone()) {
                let at = d
                    .state_port
                    .as_ref()
                    .map_or(d.address.span().start, |p| p.span().start);
                return Err(invalid(
                    at,
                    format!("drone {id:?} and drone {other:?} both send state from {} to port {state_port}: give one its own state_port (SDK 3.0) or address", address.ip()),
                ));
            }
            order.push(id.clone());
            drones.push(DroneConfig {
                name: d.name.unwrap_or_else(|| id.clone()),
                id,
                address,
                state_port,
                video_port,
                sdk,
                camera: d.camera.map(PathBuf::from),
            });
        }
        let sim = match raw.sim {
            None => SimConfig::default(),
            Some(s) => {
                let check = |name: &str,
                             p: Option<Spanned<FaultProfile>>|
                 -> Result<FaultProfile, ConfigError> {
                    match p {
                        None => Ok(FaultProfile::default()),
                        Some(p) => {
                            p.get_ref()
                                .validate()
                                .map_err(|e| invalid(p.span().start, format!("sim.{name}: {e}")))?;
                            Ok(p.into_inner())
                        }
                    }
                };
                SimConfig {
                    seed: s.seed,
                    commands: check("commands", s.commands)?,
                    replies: check("replies", s.replies)?,
                    state: check("state", s.state)?,
                }
            }
        };
        let control = raw.control.unwrap_or_default();
        let safety = raw.safety.unwrap_or_default();
        Ok(SwarmConfig {
            station,
            drones,
            anafis,
            order,
            sim,
            control,
            safety,
        })
    }

    /// Every drone's id and name, Tello or Anafi, in the file's order.
    pub fn names(&self) -> Vec<(String, String)> {
        let tellos = self.drones.iter().map(|d| (&d.id, &d.name));
        let anafis = self.anafis.iter().map(|a| (&a.id, &a.name));
        let all: HashMap<&String, &String> = tellos.chain(anafis).collect();
        self.order
            .iter()
            .filter_map(|id| all.get(id).map(|name| (id.clone(), (*name).clone())))
            .collect()
    }

    /// The Tello with this id, if any (Anafis are in [`SwarmConfig::anafis`]).
    pub fn drone(&self, id: &str) -> Option<&DroneConfig> {
        self.drones.iter().find(|d| d.id == id)
    }

    /// A config for a simulator started with `--bind base`, `tellos` Tellos and `anafis` Anafis
    /// (drone k at base+k-1, the Anafis after the Tellos, as the simulator places them).
    /// Commands leave from an ephemeral local port, so it runs beside anything else on 8889.
    pub fn for_simulator(
        tellos: usize,
        anafis: usize,
        base: std::net::Ipv4Addr,
        station: IpAddr,
        sdk: Sdk,
    ) -> SwarmConfig {
        let drones: Vec<DroneConfig> = (0..tellos)
            .map(|k| DroneConfig {
                id: format!("d{}", k + 1),
                name: format!("sim{}", k + 1),
                address: SocketAddr::new(
                    IpAddr::V4(offset_ip(base, k as u32)),
                    DEFAULT_COMMAND_PORT,
                ),
                state_port: DEFAULT_STATE_PORT,
                video_port: DEFAULT_VIDEO_PORT,
                sdk,
                camera: None,
            })
            .collect();
        let anafis: Vec<AnafiConfig> = (tellos..tellos + anafis)
            .map(|k| AnafiConfig {
                id: format!("d{}", k + 1),
                name: format!("anafi{}", k + 1),
                address: IpAddr::V4(offset_ip(base, k as u32)),
                bind: station,
            })
            .collect();
        let order = drones
            .iter()
            .map(|d| d.id.clone())
            .chain(anafis.iter().map(|a| a.id.clone()))
            .collect();
        SwarmConfig {
            station: StationAddress {
                bind: station,
                command_port: 0,
            },
            drones,
            anafis,
            order,
            sim: SimConfig::default(),
            control: control::ControllerConfig::default(),
            safety: SafetyConfig::default(),
        }
    }
}

/// `base + k` as an IPv4 address (the simulator's drone k+1).
pub fn offset_ip(base: std::net::Ipv4Addr, k: u32) -> std::net::Ipv4Addr {
    std::net::Ipv4Addr::from(u32::from(base).wrapping_add(k))
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"
[station]
bind = "127.0.0.1"
command_port = 9000

[[drone]]
id = "d1"
address = "127.0.1.1"
sdk = "3.0"
state_port = 9001

[[drone]]
id = "d2"
name = "bravo"
address = "127.0.1.2:8889"
camera = "tello.yaml"

[sim]
seed = 5
replies = { loss = 0.2, delay_ms = 50, jitter_ms = 30 }

[control]
rate_hz = 50
gains = { kp = [1.0, 1.0, 1.5, 2.0], kd = [0.1, 0.1, 0.1, 0.0] }

[safety]
min_separation_m = 0.6
geofence = { min_m = [-2, -2, 0], max_m = [2, 2, 2.5] }
"#;

    #[test]
    fn reads_one_file_for_many_drones() {
        let c = SwarmConfig::parse(GOOD, "good.toml").unwrap();
        assert_eq!(c.station.command_port, 9000);
        assert_eq!(c.drones.len(), 2);
        assert_eq!(c.drones[0].address, "127.0.1.1:8889".parse().unwrap());
        assert_eq!(c.drones[0].sdk, Sdk::V3_0);
        assert_eq!(c.drones[0].state_port, 9001);
        assert_eq!(c.drones[1].name, "bravo");
        assert_eq!(c.drones[1].sdk, Sdk::V2_0);
        assert_eq!(c.sim.replies.loss, 0.2);
        assert_eq!(c.sim.seed, 5);
        assert_eq!(c.control.rate_hz, 50.0);
        assert_eq!(c.control.gains.kp[2], 1.5);
        assert_eq!(
            c.control.alpha,
            control::ControllerConfig::default().alpha,
            "unset fields keep defaults"
        );
        assert_eq!(c.safety.min_separation_m, 0.6);
        assert!(c.safety.geofence.unwrap().contains(geometry_free_point()));
    }

    #[test]
    fn one_file_holds_tellos_and_anafis_in_its_order() {
        let text = "[station]\nbind = \"127.0.0.1\"\n\
            [[drone]]\nid = \"t1\"\naddress = \"127.0.1.1\"\n\
            [[drone]]\nid = \"a1\"\nkind = \"anafi\"\nname = \"red\"\naddress = \"127.0.1.2\"\n\
            [[drone]]\nid = \"t2\"\nkind = \"tello\"\naddress = \"127.0.1.3\"\n";
        let c = SwarmConfig::parse(text, "mixed.toml").unwrap();
        assert_eq!(c.order, ["t1", "a1", "t2"]);
        let names: Vec<String> = c.names().into_iter().map(|(_, n)| n).collect();
        assert_eq!(names, ["t1", "red", "t2"]);
        assert_eq!(c.drones.len(), 2);
        assert_eq!(
            c.anafis,
            [AnafiConfig {
                id: "a1".into(),
                name: "red".into(),
                address: "127.0.1.2".parse().unwrap(),
                bind: "127.0.0.1".parse().unwrap(),
            }]
        );
        let s = SwarmConfig::for_simulator(
            2,
            1,
            "127.0.9.1".parse().unwrap(),
            c.station.bind,
            Sdk::V2_0,
        );
        assert_eq!(s.order, ["d1", "d2", "d3"]);
        assert_eq!(s.anafis[0].address, "127.0.9.3".parse::<IpAddr>().unwrap());
    }

    #[test]
    fn the_example_files_read() {
        for f in ["sim-swarm.toml", "mixed-swarm.toml"] {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join("../../examples")
                .join(f);
            if let Err(e) = SwarmConfig::load(&path) {
                panic!("{e}");
            }
        }
        let mixed = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../examples/mixed-swarm.toml");
        let c = SwarmConfig::load(&mixed).unwrap();
        assert_eq!((c.drones.len(), c.anafis.len()), (2, 1));
    }

    #[test]
    fn an_anafi_entry_refuses_what_only_a_tello_has() {
        let anafi = "[[drone]]\nid = \"a\"\nkind = \"anafi\"\n";
        let (line, msg) = err(&format!("{anafi}address = \"10.0.0.1\"\nsdk = \"3.0\"\n"));
        assert_eq!(line, 5);
        assert!(msg.contains("Tello setting"), "{msg}");
        let (line, msg) = err(&format!("{anafi}address = \"10.0.0.1:44444\"\n"));
        assert_eq!(line, 4);
        assert!(msg.contains("not an IP address"), "{msg}");
        let (_, msg) = err(&format!(
            "{anafi}address = \"10.0.0.1\"\ncamera = \"c.yaml\"\n"
        ));
        assert!(msg.contains("RTSP"), "{msg}");
        let (line, msg) = err("[[drone]]\nid = \"a\"\nkind = \"bebop\"\naddress = \"10.0.0.1\"\n");
        assert_eq!(line, 3);
        assert!(msg.contains("\"tello\" or \"anafi\""), "{msg}");
        let (_, msg) = err(&format!(
            "{anafi}address = \"10.0.0.1\"\n{anafi}address = \"10.0.0.1\"\n"
        )
        .replacen("id = \"a\"", "id = \"b\"", 1));
        assert!(msg.contains("also drone"), "{msg}");
    }

    fn geometry_free_point() -> control::Vec3 {
        control::Vec3::new(0.0, 0.0, 1.0)
    }

    fn err(text: &str) -> (usize, String) {
        match SwarmConfig::parse(text, "f.toml") {
            Err(ConfigError::Invalid { line, message, .. }) => (line, message),
            other => panic!("expected an error, got {other:?}"),
        }
    }

    #[test]
    fn names_the_field_and_line_of_an_error() {
        let (line, msg) = err("[[drone]]\nid = \"a\"\naddress = \"127.0.1.300\"\n");
        assert_eq!(line, 3);
        assert!(msg.contains("drone.address"), "{msg}");
        let (line, msg) =
            err("[[drone]]\nid = \"a\"\naddress = \"127.0.1.1\"\nstate_port = 70000\n");
        assert_eq!(line, 4);
        assert!(msg.contains("state_port"), "{msg}");
        let (line, msg) = err("[[drone]]\nid = \"a\"\naddress = \"127.0.1.1\"\nsdk = \"4.0\"\n");
        assert_eq!(line, 4);
        assert!(msg.contains("sdk"), "{msg}");
        let (line, msg) = err("[[drone]]\nid = \"a\"\naddress = \"127.0.1.1\"\n[[drone]]\nid = \"a\"\naddress = \"127.0.1.2\"\n");
        assert_eq!(line, 5);
        assert!(msg.contains("twice"), "{msg}");
        let (line, msg) = err("[[drone]]\nid = \"a\"\naddress = \"127.0.1.1\"\nspeed = 3\n");
        assert_eq!(line, 4);
        assert!(msg.contains("speed"), "{msg}");
        let (line, _) = err("[[drone]]\nid = \"a\"\n");
        assert_eq!(line, 1);
        let (_, msg) = err("[[drone]]\nid = \"a\"\naddress = \"10.0.0.1\"\n[[drone]]\nid = \"b\"\naddress = \"10.0.0.1:9999\"\n");
        assert!(msg.contains("state"), "{msg}");
        let (line, msg) = err(
            "[[drone]]\nid = \"a\"\naddress = \"127.0.1.1\"\n[sim]\nreplies = { loss = 2.0 }\n",
        );
        assert_eq!(line, 5);
        assert!(msg.contains("loss"), "{msg}");
        let (line, _) = err("[[drone]\nid = 1\n");
        assert_eq!(line, 1);
        let (_, msg) = err("");
        assert!(msg.contains("drone"));
        let (line, msg) =
            err("[[drone]]\nid = \"a\"\naddress = \"127.0.1.1\"\n[control]\nrate = 3\n");
        assert_eq!(line, 5);
        assert!(msg.contains("rate"), "{msg}");
    }
}
