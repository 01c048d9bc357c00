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
    /// Instead: the video table (the paper's Table II) for a simulated drone's stream, capture
    /// to decoded picture.
    #[arg(long)]
    pub video: bool,
    #[arg(long, default_value = "960x720")]
    pub video_size: String,
    #[arg(long, default_value_t = 30)]
    pub fps: u32,
    /// Pictures measured (after 15 to warm up).
    #[arg(long, default_value_t = 150)]
    pub frames: usize,
    /// The simulated video link (`tello`: the paper's latency, loss and blur; see `airswarm sim`).
    #[arg(long, default_value = "ideal", value_parser = ["ideal", "tello"])]
    pub video_link: String,
}

#[derive(serde::Serialize)]
struct VideoTable {
    resolution: String,
    fps_requested: u32,
    fps_received: f64,
    bitrate_kbit_s: f64,
    frames: usize,
    latency_min_ms: f64,
    latency_max_ms: f64,
    latency_mean_ms: f64,
    latency_std_ms: f64,
    frames_lost: u64,
    decode_ms_mean: f64,
}

/// A simulated drone streams stamped pictures (capture time painted in); each decoded picture's
/// stamp against the clock gives capture-to-picture latency: render, encode, UDP, reassembly,
/// decode.
async fn video_table(args: &LatencyArgs) -> Result<()> {
    let (w, h) = crate::video::parse_size(&args.video_size)?;
    let opts = sim::camera::VideoOptions {
        width: w as u32,
        height: h as u32,
        fps: args.fps.clamp(1, 60),
        stamp: true,
        link: if args.video_link == "tello" {
            sim::camera::VideoLink::tello()
        } else {
            sim::camera::VideoLink::IDEAL
        },
    };
    let fleet = sim::Fleet::start(sim::FleetOptions {
        bind: "127.0.51.1".parse()?,
        video: Some(opts),
        ..Default::default()
    })
    .await?;
    let rx = video::receiver::Receiver::start("127.0.51.100:11111".parse()?).await?;
    let client = tokio::net::UdpSocket::bind("127.0.51.100:0").await?;
    let mut buf = [0u8; 64];
    for cmd in ["command", "streamon"] {
        client.send_to(cmd.as_bytes(), "127.0.51.1:8889").await?;
        let (n, _) = tokio::time::timeout(Duration::from_secs(3), client.recv_from(&mut buf))
            .await
            .context("the simulated drone did not answer")??;
        anyhow::ensure!(
            &buf[..n] == b"ok",
            "{cmd}: {}",
            String::from_utf8_lossy(&buf[..n])
        );
    }
    let mut frames = rx.subscribe();
    let epoch = fleet.epoch();
    let bar = indicatif::ProgressBar::new((args.frames + 15) as u64).with_message("pictures");
    let mut latencies = Vec::new();
    let mut seen = 0;
    while latencies.len() < args.frames {
        let f = match tokio::time::timeout(Duration::from_secs(5), frames.recv()).await {
            Ok(Ok(f)) => f,
            Ok(Err(tokio::sync::broadcast::error::RecvError::Lagged(_))) => continue,
            _ => bail!("the stream stopped after {seen} pictures"),
        };
        seen += 1;
        bar.inc(1);
        if seen <= 15 {
            continue;
        }
        let Some(stamp) = sim::camera::read_stamp(f.picture.gray(), f.picture.width) else {
            continue;
        };
        let now = (f.decoded.duration_since(epoch).as_millis() % 65536) as u16;
        let ms = now.wrapping_sub(stamp) as f64;
        // A misread stamp shows as an absurd age; it is left out, not counted as latency.
        if ms < 5000.0 {
            latencies.push(ms);
        }
    }
    bar.finish_and_clear();
    let st = rx.stats();
    let n = latencies.len() as f64;
    let mean = latencies.iter().sum::<f64>() / n;
    let t = VideoTable {
        resolution: format!("{w}x{h}"),
        fps_requested: opts.fps,
        fps_received: st.fps,
        bitrate_kbit_s: st.bitrate_kbit_s,
        frames: latencies.len(),
        latency_min_ms: latencies.iter().copied().fold(f64::INFINITY, f64::min),
        latency_max_ms: latencies.iter().copied().fold(0.0, f64::max),
        latency_mean_ms: mean,
        latency_std_ms: (latencies.iter().map(|l| (l - mean).powi(2)).sum::<f64>() / n).sqrt(),
        frames_lost: st.frames_lost(),
        decode_ms_mean: st.decode_ms_mean,
    };
    println!(
        "video, simulated drone to decoded picture (capture, encode, UDP, reassembly, decode)"
    );
    println!(
        "{:<12} {:>8} {:>8} {:>10} {:>8} {:>8} {:>8} {:>8} {:>7}",
        "resolution", "fps", "rx fps", "kbit/s", "min ms", "max ms", "mean ms", "std ms", "lost"
    );
    println!(
        "{:<12} {:>8} {:>8.1} {:>10.0} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>7}",
        t.resolution,
        t.fps_requested,
        t.fps_received,
        t.bitrate_kbit_s,
        t.latency_min_ms,
        t.latency_max_ms,
        t.latency_mean_ms,
        t.latency_std_ms,
        t.frames_lost
    );
    if let Some(path) = &args.json {
        std::fs::write(path, serde_json::to_string_pretty(&t)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    fleet.shutdown().await;
    Ok(())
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
    let at = |p: f64| {
        if v.is_empty() {
            f64::NAN
        } else {
            v[((v.len() - 1) as f64 * p).round() as usize]
        }
    };
    Row {
        segment,
        n: v.len(),
        min_ms: at(0.0),
        max_ms: at(1.0),
        mean_ms: if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        },
        p50_ms: at(0.5),
        p99_ms: at(0.99),
    }
}

pub async fn run(args: LatencyArgs) -> Result<()> {
    if args.video {
        return video_table(&args).await;
    }
    // The loopback chain, when no config is given: sim drone, bridge, station.
    let mut _keep: Option<(sim::Fleet, bridge::Bridge)> = None;
    let cfg = match &args.config {
        Some(path) => config::SwarmConfig::load(path)?,
        None => {
            let fleet = sim::Fleet::start(sim::FleetOptions {
                bind: "127.0.50.1".parse()?,
                ..Default::default()
            })
            .await?;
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
            config::SwarmConfig::for_simulator(
                1,
                0,
                "127.0.50.2".parse()?,
                "127.0.50.4".parse()?,
                tello::Sdk::V2_0,
            )
        }
    };
    // No pause between commands: it would count in the round trips measured here.
    let opts = LinkOptions {
        min_gap: Duration::ZERO,
        ..Default::default()
    };
    let swarm = Swarm::open(&cfg.station, &cfg.drones, opts).await?;
    let (mut link, mut fwd, mut fwd_cmd, mut fwd_reply, mut air, mut total) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    for d in swarm.drones() {
        d.connect()
            .await
            .with_context(|| format!("connecting to {}", d.id()))?;
        let bar =
            indicatif::ProgressBar::new(args.commands as u64).with_message(d.id().to_string());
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
            let stats =
                bridge::fetch_stats(cfg.station.bind, stats_addr, batch, Duration::from_secs(2))
                    .await
                    .with_context(|| format!("no stats from the bridge at {stats_addr}"))?;
            let transits: Vec<bridge::Transit> = serde_json::from_value(stats["transits"].clone())?;
            if transits.len() < rtts.len() {
                bail!(
                    "bridge {stats_addr} saw {} of {} commands (loss on the way?)",
                    transits.len(),
                    rtts.len()
                );
            }
            // The last transits are ours, in order.
            pairs.extend(rtts.into_iter().zip(transits));
        }
        bar.finish_and_clear();
        for (rtt, t) in &pairs {
            let (fc, fr, dr) = (
                t.forward_command_us / 1000.0,
                t.forward_reply_us / 1000.0,
                t.drone_round_trip_us / 1000.0,
            );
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
        let c = config::SwarmConfig::for_simulator(
            1,
            0,
            "127.0.50.1".parse()?,
            "127.0.50.5".parse()?,
            tello::Sdk::V2_0,
        );
        let straight = Swarm::open(
            &c.station,
            &c.drones,
            LinkOptions {
                min_gap: Duration::ZERO,
                ..Default::default()
            },
        )
        .await?;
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
        let (p50, p99) = (
            (rows[3].p50_ms - d.p50_ms) * 1000.0,
            (rows[3].p99_ms - d.p99_ms) * 1000.0,
        );
        rows.push(d);
        Some((p50, p99))
    };
    // These two are per datagram, in microseconds (the `_ms` fields hold microseconds here).
    let per_datagram = vec![
        row("bridge forwarding per command datagram (us)", fwd_cmd),
        row("bridge forwarding per reply datagram (us)", fwd_reply),
    ];
    println!(
        "{:<52} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "segment (ms)", "n", "min", "max", "mean", "p50", "p99"
    );
    for r in &rows {
        println!(
            "{:<52} {:>6} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3}",
            r.segment, r.n, r.min_ms, r.max_ms, r.mean_ms, r.p50_ms, r.p99_ms
        );
    }
    for r in &per_datagram {
        println!(
            "{:<52} {:>6} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
            r.segment, r.n, r.min_ms, r.max_ms, r.mean_ms, r.p50_ms, r.p99_ms
        );
    }
    if let Some((p50, p99)) = added {
        println!("the bridge adds {p50:.1} us to the median round trip and {p99:.1} us to the p99 (two forwardings)");
    }
    if let Some(path) = &args.json {
        let added = added.map(|(p50, p99)| serde_json::json!({"p50": p50, "p99": p99}));
        let v = serde_json::json!({
            "milliseconds": rows,
            "per_datagram_microseconds": per_datagram,
            "bridge_adds_round_trip_us": added
        });
        std::fs::write(path, serde_json::to_string_pretty(&v)?)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    Ok(())
}
