//! `airswarm resilience`: many seeded runs of a scripted mission over a bad link, all at once,
//! each on its own simulated drone with its own fault seed, checked against the drone's truth.
//!
//! A run succeeds when every command succeeds, the drone performed exactly the mission's motions
//! (none twice, none missing), it never landed itself, every read got its own answer (the height
//! read matches the true height; the battery read the true battery), and it ends where the
//! mission puts it.

use crate::HarnessError;
use driver::{LinkOptions, Swarm};
use std::fmt::Write as _;
use std::net::{IpAddr, Ipv4Addr};
use std::sync::Arc;
use std::time::Instant;
use tello::{Command, Query, QueryValue};

/// What to fly, over which link.
#[derive(Debug, Clone)]
pub struct ResilienceOptions {
    /// Seeded runs, one simulated drone each, flown at the same time.
    pub runs: usize,
    /// The first run's fault seed.
    pub seed: u64,
    /// The faults on every direction (commands, replies, state).
    pub link: faults::FaultProfile,
    /// The first simulated drone's address (run k uses this + k - 1).
    pub bind: Ipv4Addr,
    /// The station's address.
    pub station: IpAddr,
}

// `speed 20` first: with a known speed the driver can tell how long a move must last, so it can
// prove that a move did not happen during a 2 s silence (a 50 cm move at 20 cm/s lasts 2.5 s).
const MISSION: &[&str] = &[
    "battery?",
    "speed 20",
    "takeoff",
    "forward 50",
    "cw 90",
    "height?",
    "up 30",
    "back 50",
    "land",
];
const MOTIONS: &[&str] = &["takeoff", "forward 50", "cw 90", "up 30", "back 50", "land"];

/// One seeded run's outcome and what its link did.
#[derive(Debug, Clone, serde::Serialize)]
pub struct RunResult {
    /// The run (its drone's index).
    pub run: usize,
    /// Completed and verified.
    pub ok: bool,
    /// Why not, when not.
    pub why: Option<String>,
    /// How long the mission took.
    pub seconds: f64,
    /// Retries of safe commands.
    pub retries: u64,
    /// Commands that timed out.
    pub timeouts: u64,
    /// Lost motion commands sent again.
    pub lost_motions_resent: u64,
    /// Motions completed with their reply lost.
    pub inferred_completions: u64,
    /// Late replies absorbed.
    pub late_replies: u64,
    /// Stale replies dropped.
    pub stale_replies: u64,
}

/// The mission, as the runs fly it.
pub fn mission() -> &'static [&'static str] {
    MISSION
}

/// Flies every run at once and checks each against the truth; `done` is called as each run
/// ends (a progress bar).
pub async fn run(
    o: &ResilienceOptions,
    done: Arc<dyn Fn() + Send + Sync>,
) -> Result<Vec<RunResult>, HarnessError> {
    let opts = sim::FleetOptions {
        drones: o.runs,
        bind: IpAddr::V4(o.bind),
        seed: o.seed,
        commands: o.link.clone(),
        replies: o.link.clone(),
        state: o.link.clone(),
        // Calm air: the check is that the mission ends where it puts the drone, which a hover
        // drifting between moves would blur; the link is what is under test.
        dynamics: sim::Dynamics::calm(),
        ..Default::default()
    };
    let sim_failed = |e: &dyn std::fmt::Display| HarnessError::Options(format!("simulator: {e}"));
    let fleet = sim::Fleet::start(opts).await.map_err(|e| sim_failed(&e))?;
    let cfg = config::SwarmConfig::for_simulator(o.runs, 0, o.bind, o.station, tello::Sdk::V2_0);
    let swarm = Swarm::open(&cfg.station, &cfg.drones, LinkOptions::default())
        .await
        .map_err(swarm::SwarmError::from)?;
    let mut tasks = Vec::new();
    for (k, d) in swarm.drones().iter().cloned().enumerate() {
        let truth = fleet
            .watch_truth(k)
            .ok_or_else(|| sim_failed(&format!("no truth for drone {k}")))?;
        let done = done.clone();
        tasks.push(tokio::spawn(async move {
            let t = Instant::now();
            let why = fly(&d, &truth).await.err().map(|e| {
                let t = truth.borrow().clone();
                format!("{e} (the drone performed {:?}, {:?})", t.motions, t.flight)
            });
            done();
            let st = d.stats();
            RunResult {
                run: k,
                ok: why.is_none(),
                why,
                seconds: t.elapsed().as_secs_f64(),
                retries: st.retries,
                timeouts: st.timeouts,
                lost_motions_resent: st.lost_motions_resent,
                inferred_completions: st.inferred_completions,
                late_replies: st.late_replies,
                stale_replies: st.stale_replies,
            }
        }));
    }
    let mut results = Vec::new();
    for t in tasks {
        results.push(t.await.map_err(|e| sim_failed(&e))?);
    }
    // Truth checks that need the whole flight: motions exactly once, no auto-land, end pose.
    for r in results.iter_mut().filter(|r| r.ok) {
        let t = fleet.truth(r.run).ok_or_else(|| sim_failed(&"no truth"))?;
        let spawn_y = r.run as f64;
        if t.motions != MOTIONS {
            r.ok = false;
            r.why = Some(format!("motions performed {:?}", t.motions));
        } else if t.auto_landings > 0 {
            r.ok = false;
            r.why = Some("the drone landed itself (watchdog or battery)".into());
        } else if (t.x_m - 0.5).abs() > 0.05
            || (t.y_m - spawn_y - 0.5).abs() > 0.05
            || (t.yaw_rad.to_degrees() + 90.0).abs() > 2.0
            || t.flight != sim::FlightPhase::Landed
        {
            r.ok = false;
            r.why = Some(format!(
                "ended at ({:.2}, {:.2}) yaw {:.0} {:?}",
                t.x_m,
                t.y_m - spawn_y,
                t.yaw_rad.to_degrees(),
                t.flight
            ));
        }
    }
    fleet.shutdown().await;
    Ok(results)
}

/// The results as a table (measure, value), then a line per failed run.
pub fn table(results: &[RunResult]) -> String {
    let ok = results.iter().filter(|r| r.ok).count();
    let sum = |f: fn(&RunResult) -> u64| results.iter().map(f).sum::<u64>();
    let mean_s = results.iter().map(|r| r.seconds).sum::<f64>() / results.len().max(1) as f64;
    let mut out = String::new();
    let mut row = |what: &str, v: String| {
        let _ = writeln!(out, "{what:<44} {v:>10}");
    };
    row("measure", "value".into());
    row("runs", results.len().to_string());
    row("missions completed and verified", ok.to_string());
    row("mean mission time (s)", format!("{mean_s:.1}"));
    row("retries of safe commands", sum(|r| r.retries).to_string());
    row(
        "lost motion commands sent again",
        sum(|r| r.lost_motions_resent).to_string(),
    );
    row(
        "motions completed with their reply lost",
        sum(|r| r.inferred_completions).to_string(),
    );
    row("late replies absorbed", sum(|r| r.late_replies).to_string());
    row(
        "stale replies dropped",
        sum(|r| r.stale_replies).to_string(),
    );
    row("timeouts", sum(|r| r.timeouts).to_string());
    for r in results.iter().filter(|r| !r.ok) {
        let _ = writeln!(
            out,
            "run {} failed: {}",
            r.run,
            r.why.as_deref().unwrap_or("?")
        );
    }
    out
}

/// Flies the mission, checking each reply as it comes.
async fn fly(
    d: &driver::Tello,
    truth: &tokio::sync::watch::Receiver<sim::Truth>,
) -> Result<(), String> {
    d.connect().await.map_err(|e| format!("connect: {e}"))?;
    for text in MISSION {
        let cmd = Command::parse(text.as_bytes(), d.sdk()).map_err(|e| e.to_string())?;
        match cmd {
            Command::Query(q) => {
                let v = d.query(q).await.map_err(|e| format!("{text}: {e}"))?;
                let t = truth.borrow().clone();
                match (q, v) {
                    (Query::Height, QueryValue::Height_m(h)) if (h - t.z_m).abs() <= 0.1 => {}
                    (Query::Battery, QueryValue::BatteryPct(b))
                        if (f64::from(b) - t.battery_pct).abs() <= 2.0 => {}
                    (_, v) => {
                        return Err(format!(
                            "{text} answered {v:?}: another command's reply \
                             (truth z {:.2} battery {:.1})",
                            t.z_m, t.battery_pct
                        ))
                    }
                }
            }
            _ => d.execute(&cmd).await.map_err(|e| format!("{text}: {e}"))?,
        }
    }
    Ok(())
}
