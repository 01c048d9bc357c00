//! `airswarm resilience`: many seeded runs of a scripted mission over a bad link, all at once,
//! each on its own simulated drone with its own fault seed, checked against the drone's truth.
//!
//! A run succeeds when every command succeeds, the drone performed exactly the mission's motions
//! (none twice, none missing), it never landed itself, every read got its own answer (the height
//! read matches the true height; the battery read the true battery), and it ends where the
//! mission puts it.

use anyhow::{Context, Result};
use clap::Args;
use driver::{LinkOptions, Swarm};
use std::net::{IpAddr, Ipv4Addr};
use std::time::Instant;
use tello::{Command, Query, QueryValue};

#[derive(Args, Debug, Clone)]
pub struct ResilienceArgs {
    /// Number of seeded runs (one simulated drone each, flown at the same time).
    #[arg(long, default_value_t = 100)]
    pub runs: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Datagram loss in every direction (commands, replies, state).
    #[arg(long, default_value_t = 0.2)]
    pub loss: f64,
    #[arg(long, default_value_t = 50.0)]
    pub delay_ms: f64,
    #[arg(long, default_value_t = 30.0)]
    pub jitter_ms: f64,
    /// A total outage of `outage_s` at the end of every `outage_every_s`.
    #[arg(long, default_value_t = 2.0)]
    pub outage_s: f64,
    #[arg(long, default_value_t = 15.0)]
    pub outage_every_s: f64,
    /// First simulated drone's address (run k uses this + k - 1).
    #[arg(long, default_value = "127.0.40.1")]
    pub bind: Ipv4Addr,
    #[arg(long, default_value = "127.0.41.1")]
    pub station: IpAddr,
    /// Also write the results as JSON here.
    #[arg(long)]
    pub json: Option<std::path::PathBuf>,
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

#[derive(serde::Serialize)]
struct RunResult {
    run: usize,
    ok: bool,
    why: Option<String>,
    seconds: f64,
    retries: u64,
    timeouts: u64,
    lost_motions_resent: u64,
    inferred_completions: u64,
    late_replies: u64,
    stale_replies: u64,
}

pub async fn run(args: ResilienceArgs) -> Result<()> {
    let profile = faults::FaultProfile {
        loss: args.loss,
        delay_ms: args.delay_ms,
        jitter_ms: args.jitter_ms,
        outage_every_s: (args.outage_s > 0.0).then_some(args.outage_every_s),
        outage_s: args.outage_s,
        ..Default::default()
    };
    let opts = sim::FleetOptions {
        drones: args.runs,
        bind: IpAddr::V4(args.bind),
        seed: args.seed,
        commands: profile.clone(),
        replies: profile.clone(),
        state: profile.clone(),
        // Calm air: the check is that the mission ends where it puts the drone, which a hover
        // drifting between moves would blur; the link is what is under test.
        dynamics: sim::Dynamics::calm(),
        ..Default::default()
    };
    let fleet = sim::Fleet::start(opts).await?;
    let cfg =
        config::SwarmConfig::for_simulator(args.runs, 0, args.bind, args.station, tello::Sdk::V2_0);
    let swarm = Swarm::open(&cfg.station, &cfg.drones, LinkOptions::default()).await?;
    println!(
        "{} seeded runs at once: loss {} each way, delay {} +/- {} ms, \
         {} s outage every {} s; mission: {}",
        args.runs,
        args.loss,
        args.delay_ms,
        args.jitter_ms,
        args.outage_s,
        args.outage_every_s,
        MISSION.join(", ")
    );
    let bar = indicatif::ProgressBar::new(args.runs as u64).with_message("missions");
    let mut tasks = Vec::new();
    for (k, d) in swarm.drones().iter().cloned().enumerate() {
        let truth = fleet.watch_truth(k).context("truth")?;
        let bar = bar.clone();
        tasks.push(tokio::spawn(async move {
            let t = Instant::now();
            let why = fly(&d, &truth).await.err().map(|e| {
                let t = truth.borrow().clone();
                format!("{e} (the drone performed {:?}, {:?})", t.motions, t.flight)
            });
            bar.inc(1);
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
        results.push(t.await.context("run task")?);
    }
    bar.finish_and_clear();
    // Truth checks that need the whole flight: motions exactly once, no auto-land, end pose.
    for r in results.iter_mut().filter(|r| r.ok) {
        let t = fleet.truth(r.run).context("truth")?;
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
    let ok = results.iter().filter(|r| r.ok).count();
    let sum = |f: fn(&RunResult) -> u64| results.iter().map(f).sum::<u64>();
    let mean_s = results.iter().map(|r| r.seconds).sum::<f64>() / results.len().max(1) as f64;
    println!();
    println!("{:<44} {:>10}", "measure", "value");
    println!("{:<44} {:>10}", "runs", results.len());
    println!("{:<44} {:>10}", "missions completed and verified", ok);
    println!("{:<44} {:>10.1}", "mean mission time (s)", mean_s);
    println!(
        "{:<44} {:>10}",
        "retries of safe commands",
        sum(|r| r.retries)
    );
    println!(
        "{:<44} {:>10}",
        "lost motion commands sent again",
        sum(|r| r.lost_motions_resent)
    );
    println!(
        "{:<44} {:>10}",
        "motions completed with their reply lost",
        sum(|r| r.inferred_completions)
    );
    println!(
        "{:<44} {:>10}",
        "late replies absorbed",
        sum(|r| r.late_replies)
    );
    println!(
        "{:<44} {:>10}",
        "stale replies dropped",
        sum(|r| r.stale_replies)
    );
    println!("{:<44} {:>10}", "timeouts", sum(|r| r.timeouts));
    for r in results.iter().filter(|r| !r.ok) {
        println!("run {} failed: {}", r.run, r.why.as_deref().unwrap_or("?"));
    }
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&results)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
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
