//! `airswarm latency`: the paper's Table I for our stack. Commands go station -> bridge -> drone
//! and back; the bridge stamps each transit, so a round trip splits into the station<->bridge
//! link, the bridge's forwarding, and the bridge<->drone link (which includes the drone).
//!
//! Without `--config` it builds the whole chain on loopback (a simulated drone, a bridge, the
//! driver) and measures this machine; with `--config` it measures the configured drones, each
//! behind a bridge whose stats port is `stats_port` on the drone's configured address.

use anyhow::{bail, Context, Result};
use clap::Args;
use driver::{LinkOptions, Swarm};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use tello::Query;

#[derive(Args, Debug)]
pub struct LatencyArgs {
    /// Swarm config of drones behind bridges; without it, a loopback chain is built and measured.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Commands per drone.
    #[arg(long, default_value_t = 500)]
    pub commands: usize,
    /// The bridges' stats port.
    #[arg(long, default_value_t = 8899)]
    pub stats_port: u16,
    /// Also write the table as JSON here.
    #[arg(long)]
    pub json: Option<PathBuf>,
}

#[derive(serde::Serialize)]
struct Row {
    segment: &'static str,
    n: usize,
    min_ms: f64,
    max_ms: f64,
    mean_ms: f64,
    p50_ms: f64,
    p99_ms: f64,
}

fn row(segment: &'static str, mut v: Vec<f64>) -> Row {
    v.sort_by(f64::total_cmp);
    let at = |p: f64| if v.is_empty() { f64::NAN } else { v[((v.len() - 1) as f64 * p).round() as usize] };
    Row {
        segment,
        n: v.len(),
        min_ms: at(0.0),
        max_ms: at(1.0),
        mean_ms: if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 },
        p50_ms: at(0.5),
        p99_ms: at(0.99),
    }
}

pub async fn run(args: LatencyArgs) -> Result<()> {
    // The loopback chain, when no config is given: sim drone, bridge, station.
    let mut _keep: Option<(sim::Fleet, bridge::Bridge)> = None;
    let cfg = match &args.config {
        Some(path) => config::SwarmConfig::load(path)?,
        None => {
            let fleet = sim::Fleet::start(sim::FleetOptions { bind: "127.0.50.1".parse()?, ..Default::default() }).await?;
            let b = bridge::Bridge::start(bridge::BridgeConfig {
                drone: bridge::DroneSide {
                    address: "127.0.50.1".parse()?,
                    bind: "127.0.50.3".parse()?,
                    command_port: 8889,
                    state_port: 8890,
                    video_port: 11111,
                },
                station: bridge::StationSide {
                    bind: "127.0.50.2".parse()?,
                    peer: "127.0.50.4".parse()?,
                    command_port: 8889,
                    state_port: 8890,
                    video_port: 11111,
                    stats_port: args.stats_port,
                },
                faults: Default::default(),
            })
            .await?;
            _keep = Some((fleet, b));
            config::SwarmConfig::for_simulator(1, "127.0.50.2".parse()?, "127.0.50.4".parse()?, tello::Sdk::V2_0)
        }
    };
    // No pause between commands: it would count in the round trips measured here.
    let opts = LinkOptions { min_gap: Duration::ZERO, ..Default::default() };
    let swarm = Swarm::open(&cfg, opts).await?;
    let (mut link, mut fwd, mut fwd_cmd, mut fwd_reply, mut air, mut total) = (vec![], vec![], vec![], vec![], vec![], vec![]);
    for d in swarm.drones() {
        d.connect().await.with_context(|| format!("connecting to {}", d.id()))?;
        let bar = indicatif::ProgressBar::new(args.commands as u64).with_message(d.id().to_string());
        let stats_addr = SocketAddr::new(d.config().address.ip(), args.stats_port);
        let mut pairs = Vec::new();
        // In batches that the bridge's answer can carry in one datagram.
        let mut left = args.commands;
        while left > 0 {
            let batch = left.min(250);
            left -= batch;
            let mut rtts = Vec::new();
            for _ in 0..batch {
                let t = Instant::now();
                d.query(Query::Battery).await?;
                rtts.push(t.elapsed().as_secs_f64() * 1000.0);
                bar.inc(1);
            }
            let stats = bridge::fetch_stats(cfg.station.bind, stats_addr, batch, Duration::from_secs(2))
                .await
                .with_context(|| format!("no stats from the bridge at {stats_addr}"))?;
            let transits: Vec<bridge::Transit> = serde_json::from_value(stats["transits"].clone())?;
            if transits.len() < rtts.len() {
                bail!("bridge {stats_addr} saw {} of {} commands (loss on the way?)", transits.len(), rtts.len());
            }
            // The last transits are ours, in order.
            pairs.extend(rtts.into_iter().zip(transits));
        }
        bar.finish_and_clear();
        for (rtt, t) in &pairs {
            let (fc, fr, dr) = (t.forward_command_us / 1000.0, t.forward_reply_us / 1000.0, t.drone_round_trip_us / 1000.0);
            link.push(rtt - fc - fr - dr);
            fwd.push(fc + fr);
            fwd_cmd.push(t.forward_command_us);
            fwd_reply.push(t.forward_reply_us);
            air.push(dr);
            total.push(*rtt);
        }
    }
    // On loopback, the same commands straight to the drone show what the bridge adds.
    let mut direct = Vec::new();
    if args.config.is_none() {
        let c = config::SwarmConfig::for_simulator(1, "127.0.50.1".parse()?, "127.0.50.5".parse()?, tello::Sdk::V2_0);
        let straight = Swarm::open(&c, LinkOptions { min_gap: Duration::ZERO, ..Default::default() }).await?;
        let d = straight.drone("d1")?;
        d.connect().await?;
        for _ in 0..args.commands {
            let t = Instant::now();
            d.query(Query::Battery).await?;
            direct.push(t.elapsed().as_secs_f64() * 1000.0);
        }
    }
    let mut rows = vec![
        row("station <-> bridge link (round trip)", link),
        row("bridge forwarding (command + reply)", fwd),
        row("bridge <-> drone link (round trip, with the drone)", air),
        row("total round trip at the station", total),
    ];
    let added = if direct.is_empty() {
        None
    } else {
        let d = row("round trip straight to the drone (no bridge)", direct);
        let (p50, p99) = ((rows[3].p50_ms - d.p50_ms) * 1000.0, (rows[3].p99_ms - d.p99_ms) * 1000.0);
        rows.push(d);
        Some((p50, p99))
    };
    // These two are per datagram, in microseconds (the `_ms` fields hold microseconds here).
    let per_datagram = vec![
        row("bridge forwarding per command datagram (us)", fwd_cmd),
        row("bridge forwarding per reply datagram (us)", fwd_reply),
    ];
    println!("{:<52} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9}", "segment (ms)", "n", "min", "max", "mean", "p50", "p99");
    for r in &rows {
        println!("{:<52} {:>6} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3}", r.segment, r.n, r.min_ms, r.max_ms, r.mean_ms, r.p50_ms, r.p99_ms);
    }
    for r in &per_datagram {
        println!("{:<52} {:>6} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}", r.segment, r.n, r.min_ms, r.max_ms, r.mean_ms, r.p50_ms, r.p99_ms);
    }
    if let Some((p50, p99)) = added {
        println!("the bridge adds {p50:.1} us to the median round trip and {p99:.1} us to the p99 (two forwardings)");
    }
    if let Some(path) = &args.json {
        let v = serde_json::json!({ "milliseconds": rows, "per_datagram_microseconds": per_datagram,
            "bridge_adds_round_trip_us": added.map(|(p50, p99)| serde_json::json!({"p50": p50, "p99": p99})) });
        std::fs::write(path, serde_json::to_string_pretty(&v)?).with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
