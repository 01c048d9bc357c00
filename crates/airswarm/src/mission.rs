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

use anyhow::{Context, Result};
use config::SwarmConfig;
use driver::{Drone, LinkOptions, Swarm};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;
use std::time::{Duration, Instant};
use tello::Command;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Mission {
    #[serde(default)]
    pub all: Option<Steps>,
    #[serde(default)]
    pub drones: BTreeMap<String, Steps>,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Steps {
    pub commands: Vec<String>,
}

impl Mission {
    pub fn load(path: &Path) -> Result<Mission> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
    }

    fn steps_for(&self, id: &str) -> Option<&Steps> {
        self.drones.get(id).or(self.all.as_ref())
    }
}

/// One command as flown.
#[derive(Debug, Clone)]
pub struct StepResult {
    pub command: String,
    pub reply: String,
    pub seconds: f64,
    pub ok: bool,
}

#[derive(Debug, Clone)]
pub struct DroneReport {
    pub id: String,
    pub steps: Vec<StepResult>,
    pub completed: bool,
}

/// Flies the mission on every configured drone that has steps.
pub async fn run(
    cfg: &SwarmConfig,
    mission: &Mission,
    opts: LinkOptions,
) -> Result<Vec<DroneReport>> {
    for id in mission.drones.keys() {
        if cfg.drone(id).is_none() {
            anyhow::bail!("mission names drone {id:?}, which the config does not have");
        }
    }
    // Parse everything before anything flies.
    let mut plans = Vec::new();
    for d in &cfg.drones {
        let Some(steps) = mission.steps_for(&d.id) else {
            continue;
        };
        let cmds = steps
            .commands
            .iter()
            .map(|s| {
                Command::parse(s.as_bytes(), d.sdk)
                    .map_err(|e| anyhow::anyhow!("drone {}: {s:?}: {e}", d.id))
            })
            .collect::<Result<Vec<_>>>()?;
        plans.push((d.id.clone(), cmds));
    }
    let swarm = Swarm::open(cfg, opts).await?;
    let bars = MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::stderr());
    let style = ProgressStyle::with_template("{prefix:>4} [{bar:30}] {pos}/{len} {msg}")
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ");
    let mut tasks = Vec::new();
    for (id, cmds) in plans {
        let drone = swarm.drone(&id)?.clone();
        let bar = bars.add(ProgressBar::new(cmds.len() as u64 + 1));
        bar.set_style(style.clone());
        bar.set_prefix(id.clone());
        tasks.push(tokio::spawn(fly(drone, cmds, bar)));
    }
    let mut reports = Vec::new();
    for t in tasks {
        reports.push(t.await.context("a drone's mission task failed")?);
    }
    Ok(reports)
}

async fn fly(drone: Drone, cmds: Vec<Command>, bar: ProgressBar) -> DroneReport {
    let mut steps = Vec::new();
    let mut airborne = false;
    let mut completed = true;
    bar.set_message("command");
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
    bar.inc(1);
    if connected.is_err() {
        completed = false;
    }
    for cmd in &cmds {
        if !completed {
            break;
        }
        bar.set_message(cmd.to_string());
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
        bar.inc(1);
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
    bar.finish_with_message(if completed { "done" } else { "FAILED" });
    tokio::time::sleep(Duration::from_millis(1)).await;
    DroneReport {
        id: drone.id().to_string(),
        steps,
        completed,
    }
}

/// Prints every step as a table.
pub fn print(reports: &[DroneReport]) {
    println!(
        "{:<6} {:<24} {:<28} {:>8}",
        "drone", "command", "reply", "seconds"
    );
    for r in reports {
        for s in &r.steps {
            let mark = if s.ok { "" } else { "  <- failed" };
            println!(
                "{:<6} {:<24} {:<28} {:>8.2}{mark}",
                r.id, s.command, s.reply, s.seconds
            );
        }
    }
}
