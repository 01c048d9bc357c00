//! Mission files: a list of SDK commands per drone, flown by all drones at once.
//!
//! ```toml
//! [all]                      # drones not listed below
//! commands = ["takeoff", "forward 50", "land"]
//!
//! [drones.d2]
//! commands = ["takeoff", "cw 90", "land"]
//! ```
//! A drone whose command fails stops its own list (and lands if it took off); the others go on.
//! Every command is parsed for its drone's SDK before anything flies.

use crate::SwarmError;
use driver::{DroneConfig, StationAddress};
use driver::{LinkOptions, Swarm, Tello};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;
use tello::Command;

/// A mission file: the commands each drone flies.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SdkMission {
    /// `[all]`: the commands of every drone not listed in `drones`; those get none without it.
    #[serde(default)]
    pub all: Option<Steps>,
    /// `[drones.ID]`: one drone's own commands, by id.
    #[serde(default)]
    pub drones: BTreeMap<String, Steps>,
}

/// One drone's list of commands.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Steps {
    /// SDK command lines (`takeoff`, `forward 50`, ...), flown in order.
    pub commands: Vec<String>,
}

impl SdkMission {
    /// Reads and parses a mission file (TOML); the commands are checked only by [`run`].
    pub fn load(path: &Path) -> Result<SdkMission, SwarmError> {
        let file = |why: String| SwarmError::MissionFile {
            path: path.display().to_string(),
            why,
        };
        let text = std::fs::read_to_string(path).map_err(|e| file(e.to_string()))?;
        toml::from_str(&text).map_err(|e| file(e.to_string()))
    }

    fn steps_for(&self, id: &str) -> Option<&Steps> {
        self.drones.get(id).or(self.all.as_ref())
    }
}

/// One command as flown.
#[derive(Debug, Clone)]
pub struct StepResult {
    /// The command as sent (`command` for connecting, `land (after failure)` for the landing
    /// after a failed step).
    pub command: String,
    /// The drone's reply, or the error.
    pub reply: String,
    /// From sending it to its reply, s.
    pub seconds: f64,
    /// Whether it succeeded.
    pub ok: bool,
}

/// How one drone's mission went.
#[derive(Debug, Clone)]
pub struct DroneReport {
    /// The drone.
    pub id: String,
    /// Every step tried, in order: connecting, the commands, the landing after a failure.
    pub steps: Vec<StepResult>,
    /// Whether it connected and every command succeeded.
    pub completed: bool,
}

/// Every drone's steps as a table: drone, command, reply, seconds, and the failed ones marked.
pub fn table(reports: &[DroneReport]) -> String {
    let mut out = format!(
        "{:<6} {:<24} {:<28} {:>8}\n",
        "drone", "command", "reply", "seconds"
    );
    for r in reports {
        for s in &r.steps {
            let mark = if s.ok { "" } else { "  <- failed" };
            out += &format!(
                "{:<6} {:<24} {:<28} {:>8.2}{mark}\n",
                r.id, s.command, s.reply, s.seconds
            );
        }
    }
    out
}

/// How a front end shows a mission's progress (a progress bar per drone, a log, nothing).
pub trait MissionProgress: Send + Sync + 'static {
    /// Drone `id` will take `steps` steps (connecting included).
    fn begin(&self, id: &str, steps: usize);
    /// Drone `id` starts `what`; `done` steps are behind it.
    fn step(&self, id: &str, done: usize, what: &str);
    /// Drone `id` is done; `completed` is false when a step failed.
    fn finish(&self, id: &str, completed: bool);
}

/// Flies the mission on every drone of `drones` (a configuration's Tellos) that has steps, all
/// at once.
pub async fn run(
    station: &StationAddress,
    drones: &[DroneConfig],
    mission: &SdkMission,
    opts: LinkOptions,
    progress: std::sync::Arc<dyn MissionProgress>,
) -> Result<Vec<DroneReport>, SwarmError> {
    for id in mission.drones.keys() {
        if !drones.iter().any(|d| d.id == *id) {
            return Err(SwarmError::Syntax(format!(
                "mission names drone {id:?}, which the config does not have"
            )));
        }
    }
    // Parse everything before anything flies.
    let mut plans = Vec::new();
    for d in drones {
        let Some(steps) = mission.steps_for(&d.id) else {
            continue;
        };
        let cmds = steps
            .commands
            .iter()
            .map(|s| {
                Command::parse(s.as_bytes(), d.sdk)
                    .map_err(|e| SwarmError::Syntax(format!("drone {}: {s:?}: {e}", d.id)))
            })
            .collect::<Result<Vec<_>, _>>()?;
        plans.push((d.id.clone(), cmds));
    }
    let swarm = Swarm::open(station, drones, opts).await?;
    let mut tasks = Vec::new();
    for (id, cmds) in plans {
        let drone = swarm.drone(&id)?.clone();
        progress.begin(&id, cmds.len() + 1);
        tasks.push((id, tokio::spawn(fly(drone, cmds, progress.clone()))));
    }
    let mut reports = Vec::new();
    for (id, t) in tasks {
        reports.push(
            t.await
                .map_err(|_| SwarmError::Flight(flight::FlightError::Task(id)))?,
        );
    }
    Ok(reports)
}

async fn fly(
    drone: Tello,
    cmds: Vec<Command>,
    progress: std::sync::Arc<dyn MissionProgress>,
) -> DroneReport {
    let id = drone.id().to_string();
    let mut steps = Vec::new();
    let mut airborne = false;
    let mut completed = true;
    progress.step(&id, 0, "command");
    let t = Instant::now();
    let connected = drone.connect().await;
    steps.push(StepResult {
        command: "command".into(),
        reply: match &connected {
            Ok(()) => "ok".into(),
            Err(e) => e.to_string(),
        },
        seconds: t.elapsed().as_secs_f64(),
        ok: connected.is_ok(),
    });
    if connected.is_err() {
        completed = false;
    }
    for cmd in &cmds {
        if !completed {
            break;
        }
        progress.step(&id, steps.len(), &cmd.to_string());
        let t = Instant::now();
        let r = drone.send(cmd).await;
        let (reply, ok) = match &r {
            Ok(Some(reply)) => (
                reply.to_string(),
                reply.is_success() || matches!(reply, tello::Reply::Value(_)),
            ),
            Ok(None) => ("(no reply expected)".into(), true),
            Err(e) => (e.to_string(), false),
        };
        steps.push(StepResult {
            command: cmd.to_string(),
            reply,
            seconds: t.elapsed().as_secs_f64(),
            ok,
        });
        match cmd {
            Command::Takeoff if ok => airborne = true,
            Command::Land | Command::Emergency if ok => airborne = false,
            _ => {}
        }
        if !ok {
            completed = false;
        }
    }
    if !completed && airborne {
        // A failed step leaves the drone hovering: bring it down rather than wait for the watchdog.
        let t = Instant::now();
        let r = drone.land().await;
        steps.push(StepResult {
            command: "land (after failure)".into(),
            reply: r.as_ref().map_or_else(|e| e.to_string(), |_| "ok".into()),
            seconds: t.elapsed().as_secs_f64(),
            ok: r.is_ok(),
        });
    }
    progress.finish(&id, completed);
    DroneReport {
        id,
        steps,
        completed,
    }
}
