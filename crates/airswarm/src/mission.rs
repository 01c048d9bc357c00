//! `airswarm mission --config F MISSION.toml`: the SDK mission of `swarm::sdk_mission`, one
//! progress bar per drone while it flies, then every step as a table.

use anyhow::{bail, Result};
use indicatif::{MultiProgress, ProgressBar, ProgressStyle};
use std::collections::HashMap;
use std::path::Path;
use std::sync::{Arc, Mutex};
use swarm::sdk_mission::{MissionProgress, SdkMission};

struct Bars {
    all: MultiProgress,
    style: ProgressStyle,
    by_id: Mutex<HashMap<String, ProgressBar>>,
}

impl Bars {
    fn with<F: FnOnce(&ProgressBar)>(&self, id: &str, f: F) {
        let by_id = self.by_id.lock().unwrap_or_else(|e| e.into_inner());
        if let Some(b) = by_id.get(id) {
            f(b);
        }
    }
}

impl MissionProgress for Bars {
    fn begin(&self, id: &str, steps: usize) {
        let bar = self.all.add(ProgressBar::new(steps as u64));
        bar.set_style(self.style.clone());
        bar.set_prefix(id.to_string());
        let mut by_id = self.by_id.lock().unwrap_or_else(|e| e.into_inner());
        by_id.insert(id.to_string(), bar);
    }

    fn step(&self, id: &str, done: usize, what: &str) {
        self.with(id, |b| {
            b.set_position(done as u64);
            b.set_message(what.to_string());
        });
    }

    fn finish(&self, id: &str, completed: bool) {
        self.with(id, |b| {
            b.finish_with_message(if completed { "done" } else { "FAILED" })
        });
    }
}

pub async fn run(config: &Path, mission: &Path) -> Result<()> {
    let cfg = config::SwarmConfig::load(config)?;
    let m = SdkMission::load(mission)?;
    let bars = Arc::new(Bars {
        all: MultiProgress::with_draw_target(indicatif::ProgressDrawTarget::stderr()),
        style: ProgressStyle::with_template("{prefix:>4} [{bar:30}] {pos}/{len} {msg}")
            .unwrap_or_else(|_| ProgressStyle::default_bar())
            .progress_chars("=> "),
        by_id: Mutex::new(HashMap::new()),
    });
    let report = swarm::sdk_mission::run(
        &cfg.station,
        &cfg.drones,
        &m,
        driver::LinkOptions::default(),
        bars,
    )
    .await?;
    print!("{}", swarm::sdk_mission::table(&report));
    if report.iter().any(|d| !d.completed) {
        bail!("the mission did not complete on every drone");
    }
    Ok(())
}
