//! `airswarm latency`: the paper's Table I for our stack. Commands go station -> bridge -> drone
//! and back; the bridge stamps each transit, so a round trip splits into the station<->bridge
//! link, the bridge's forwarding, and the bridge<->drone link (which includes the drone). Without
//! a configuration the whole chain is built on loopback (a simulated drone, a bridge, the
//! driver); with one, the configured drones are measured, each behind a bridge. And the paper's
//! Table II: a simulated drone's video, capture to decoded picture.

use crate::shim::Context;
use crate::HarnessError;
use driver::{LinkOptions, Swarm};
use std::fmt::Write as _;
use std::net::SocketAddr;
use std::time::{Duration, Instant};
use tello::Query;

/// What the video table measures.
#[derive(Debug, Clone)]
pub struct VideoLatencyOptions {
    /// The stream's size, pixels.
    pub width: u32,
    /// The stream's height, pixels.
    pub height: u32,
    /// Pictures a second asked for.
    pub fps: u32,
    /// Pictures measured, after 15 to warm up.
    pub frames: usize,
    /// The simulated video link.
    pub link: sim::camera::VideoLink,
}

/// The paper's Table II for one stream.
#[derive(Debug, Clone, serde::Serialize)]
pub struct VideoTable {
    /// `WIDTHxHEIGHT`.
    pub resolution: String,
    /// Pictures a second asked for.
    pub fps_requested: u32,
    /// Pictures a second decoded.
    pub fps_received: f64,
    /// The stream's bit rate.
    pub bitrate_kbit_s: f64,
    /// Pictures measured.
    pub frames: usize,
    /// Capture to decoded picture: least.
    pub latency_min_ms: f64,
    /// Largest.
    pub latency_max_ms: f64,
    /// Mean.
    pub latency_mean_ms: f64,
    /// Standard deviation.
    pub latency_std_ms: f64,
    /// Pictures lost on the link.
    pub frames_lost: u64,
    /// Mean decoding time.
    pub decode_ms_mean: f64,
}

impl VideoTable {
    /// The table as printed.
    pub fn table(&self) -> String {
        let t = self;
        format!(
            "video, simulated drone to decoded picture (capture, encode, UDP, reassembly, decode)\n\
             {:<12} {:>8} {:>8} {:>10} {:>8} {:>8} {:>8} {:>8} {:>7}\n\
             {:<12} {:>8} {:>8.1} {:>10.0} {:>8.1} {:>8.1} {:>8.1} {:>8.1} {:>7}\n",
            "resolution", "fps", "rx fps", "kbit/s", "min ms", "max ms", "mean ms", "std ms", "lost",
            t.resolution,
            t.fps_requested,
            t.fps_received,
            t.bitrate_kbit_s,
            t.latency_min_ms,
            t.latency_max_ms,
            t.latency_mean_ms,
            t.latency_std_ms,
            t.frames_lost
        )
    }
}

/// A simulated drone streams stamped pictures (capture time painted in); each decoded picture's
/// stamp against the clock gives capture-to-picture latency: render, encode, UDP, reassembly,
/// decode.
pub async fn video_table(
    o: &VideoLatencyOptions,
    tick: &(dyn Fn() + Send + Sync),
) -> Result<VideoTable, HarnessError> {
    let (w, h) = (o.width, o.height);
    if w < sim::camera::STAMP_MIN_WIDTH || o.frames == 0 {
        return Err(HarnessError::Options(format!(
            "the video table reads a capture stamp painted into each picture: the stream must be \
             at least {} pixels wide (not {w}), and at least one picture measured",
            sim::camera::STAMP_MIN_WIDTH
        )));
    }
    let opts = sim::camera::VideoOptions {
        width: w,
        height: h,
        fps: o.fps.clamp(1, 60),
        stamp: true,
        link: o.link,
    };
    let fleet = sim::Fleet::start(sim::FleetOptions {
        bind: std::net::Ipv4Addr::new(127, 0, 51, 1).into(),
        video: Some(opts),
        ..Default::default()
    })
    .await
    .context("the simulator")?;
    let rx = video::receiver::Receiver::start(SocketAddr::from(([127, 0, 51, 100], 11111)))
        .await
        .context("the receiver")?;
    let client = tokio::net::UdpSocket::bind("127.0.51.100:0")
        .await
        .context("the client")?;
    let mut buf = [0u8; 64];
    for cmd in ["command", "streamon"] {
        let asked = client.send_to(cmd.as_bytes(), "127.0.51.1:8889").await;
        asked.context(cmd)?;
        let answer = tokio::time::timeout(Duration::from_secs(3), client.recv_from(&mut buf));
        let Ok(Ok((n, _))) = answer.await else {
            return Err(HarnessError::Failed(format!(
                "{cmd}: the simulated drone did not answer"
            )));
        };
        if &buf[..n] != b"ok" {
            let said = String::from_utf8_lossy(&buf[..n]);
            return Err(HarnessError::Failed(format!("{cmd}: {said}")));
        }
    }
    let mut frames = rx.subscribe();
    let epoch = fleet.epoch();
    let mut latencies = Vec::new();
    let mut seen = 0;
    while latencies.len() < o.frames {
        let f = match tokio::time::timeout(Duration::from_secs(5), frames.recv()).await {
            Ok(Ok(f)) => f,
            Ok(Err(tokio::sync::broadcast::error::RecvError::Lagged(_))) => continue,
            _ => {
                return Err(HarnessError::Failed(format!(
                    "the stream stopped after {seen} pictures"
                )))
            }
        };
        seen += 1;
        tick();
        if seen <= 15 {
            continue;
        }
        // Stamps that never read (a damaged stream) end the measurement, not hang it.
        if seen > 15 + 4 * o.frames + 60 {
            return Err(HarnessError::Failed(format!(
                "{} of {seen} pictures had a readable capture stamp",
                latencies.len()
            )));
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
    fleet.shutdown().await;
    Ok(t)
}

/// One segment's times.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LatencyRow {
    /// What was timed.
    pub segment: &'static str,
    /// Samples.
    pub n: usize,
    /// Least.
    pub min_ms: f64,
    /// Largest.
    pub max_ms: f64,
    /// Mean.
    pub mean_ms: f64,
    /// Median.
    pub p50_ms: f64,
    /// 99th percentile.
    pub p99_ms: f64,
}

fn row(segment: &'static str, mut v: Vec<f64>) -> LatencyRow {
    let mut at = |p: f64| geometry::stats::percentile(&mut v, p).unwrap_or(f64::NAN);
    let (min_ms, max_ms, p50_ms, p99_ms) = (at(0.0), at(1.0), at(0.5), at(0.99));
    LatencyRow {
        segment,
        n: v.len(),
        min_ms,
        max_ms,
        mean_ms: if v.is_empty() {
            f64::NAN
        } else {
            v.iter().sum::<f64>() / v.len() as f64
        },
        p50_ms,
        p99_ms,
    }
}

/// What the link table measures.
#[derive(Debug, Clone)]
pub struct LinkLatencyOptions {
    /// Drones behind bridges; `None`: a loopback chain is built and measured.
    pub config: Option<config::SwarmConfig>,
    /// Commands per drone.
    pub commands: usize,
    /// The bridges' stats port.
    pub stats_port: u16,
}

/// The paper's Table I for our stack.
#[derive(Debug, Clone, serde::Serialize)]
pub struct LinkTable {
    /// Each segment, in milliseconds.
    pub milliseconds: Vec<LatencyRow>,
    /// The bridge's forwarding per datagram (its `_ms` fields hold microseconds).
    pub per_datagram_microseconds: Vec<LatencyRow>,
    /// What the bridge adds to the round trip, µs (loopback only).
    pub bridge_adds_round_trip_us: Option<BridgeAdds>,
}

/// What the bridge adds to the round trip, µs: two forwardings.
#[derive(Debug, Clone, Copy, serde::Serialize)]
pub struct BridgeAdds {
    /// At the median.
    pub p50: f64,
    /// At the 99th percentile.
    pub p99: f64,
}

impl LinkTable {
    /// The table as printed.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{:<52} {:>6} {:>9} {:>9} {:>9} {:>9} {:>9}\n",
            "segment (ms)", "n", "min", "max", "mean", "p50", "p99"
        );
        for r in &self.milliseconds {
            let _ = writeln!(
                out,
                "{:<52} {:>6} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {:>9.3}",
                r.segment, r.n, r.min_ms, r.max_ms, r.mean_ms, r.p50_ms, r.p99_ms
            );
        }
        for r in &self.per_datagram_microseconds {
            let _ = writeln!(
                out,
                "{:<52} {:>6} {:>9.1} {:>9.1} {:>9.1} {:>9.1} {:>9.1}",
                r.segment, r.n, r.min_ms, r.max_ms, r.mean_ms, r.p50_ms, r.p99_ms
            );
        }
        if let Some(BridgeAdds { p50, p99 }) = self.bridge_adds_round_trip_us {
            let _ = writeln!(out, "the bridge adds {p50:.1} us to the median round trip and {p99:.1} us to the p99 (two forwardings)");
        }
        out
    }
}

/// Times `o.commands` battery queries per drone and splits each round trip with the bridge's
/// transit stamps; `tick` is called per command.
pub async fn link_table(
    o: &LinkLatencyOptions,
    tick: &(dyn Fn() + Send + Sync),
) -> Result<LinkTable, HarnessError> {
    let ip = |s: [u8; 4]| std::net::IpAddr::from(s);
    // The loopback chain, when no config is given: sim drone, bridge, station.
    let mut _keep: Option<(sim::Fleet, bridge::Bridge)> = None;
    let cfg = match &o.config {
        Some(c) => c.clone(),
        None => {
            let fleet = sim::Fleet::start(sim::FleetOptions {
                bind: ip([127, 0, 50, 1]),
                ..Default::default()
            })
            .await
            .context("the simulator")?;
            let b = bridge::Bridge::start(bridge::BridgeConfig {
                drone: bridge::DroneSide {
                    address: ip([127, 0, 50, 1]),
                    bind: ip([127, 0, 50, 3]),
                    command_port: 8889,
                    state_port: 8890,
                    video_port: 11111,
                },
                station: bridge::StationSide {
                    bind: ip([127, 0, 50, 2]),
                    peer: ip([127, 0, 50, 4]),
                    command_port: 8889,
                    state_port: 8890,
                    video_port: 11111,
                    stats_port: o.stats_port,
                },
                faults: Default::default(),
            })
            .await
            .context("the bridge")?;
            _keep = Some((fleet, b));
            config::SwarmConfig::for_simulator(
                1,
                0,
                std::net::Ipv4Addr::new(127, 0, 50, 2),
                ip([127, 0, 50, 4]),
                tello::Sdk::V2_0,
            )
        }
    };
    // No pause between commands: it would count in the round trips measured here.
    let opts = LinkOptions {
        min_gap: Duration::ZERO,
        ..Default::default()
    };
    let swarm = Swarm::open(&cfg.station, &cfg.drones, opts)
        .await
        .map_err(swarm::SwarmError::from)?;
    let (mut link, mut fwd, mut fwd_cmd, mut fwd_reply, mut air, mut total) =
        (vec![], vec![], vec![], vec![], vec![], vec![]);
    for d in swarm.drones() {
        d.connect()
            .await
            .with_context(|| format!("connecting to {}", d.id()))?;
        let stats_addr = SocketAddr::new(d.config().address.ip(), o.stats_port);
        let mut pairs = Vec::new();
        // In batches that the bridge's answer can carry in one datagram.
        let mut left = o.commands;
        while left > 0 {
            let batch = left.min(250);
            left -= batch;
            let mut rtts = Vec::new();
            for _ in 0..batch {
                let t = Instant::now();
                d.query(Query::Battery)
                    .await
                    .map_err(swarm::SwarmError::from)?;
                rtts.push(t.elapsed().as_secs_f64() * 1000.0);
                tick();
            }
            let stats =
                bridge::fetch_stats(cfg.station.bind, stats_addr, batch, Duration::from_secs(2))
                    .await
                    .ok_or_else(|| {
                        HarnessError::Failed(format!("no stats from the bridge at {stats_addr}"))
                    })?;
            let transits: Vec<bridge::Transit> = serde_json::from_value(stats["transits"].clone())
                .context("the bridge's transits")?;
            if transits.len() < rtts.len() {
                return Err(HarnessError::Failed(format!(
                    "bridge {stats_addr} saw {} of {} commands (loss on the way?)",
                    transits.len(),
                    rtts.len()
                )));
            }
            // The last transits are ours, in order.
            pairs.extend(rtts.into_iter().zip(transits));
        }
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
    if o.config.is_none() {
        let c = config::SwarmConfig::for_simulator(
            1,
            0,
            std::net::Ipv4Addr::new(127, 0, 50, 1),
            ip([127, 0, 50, 5]),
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
        .await
        .map_err(swarm::SwarmError::from)?;
        let d = straight.drone("d1").map_err(swarm::SwarmError::from)?;
        d.connect().await.map_err(swarm::SwarmError::from)?;
        for _ in 0..o.commands {
            let t = Instant::now();
            d.query(Query::Battery)
                .await
                .map_err(swarm::SwarmError::from)?;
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
    Ok(LinkTable {
        milliseconds: rows,
        per_datagram_microseconds: per_datagram,
        bridge_adds_round_trip_us: added.map(|(p50, p99)| BridgeAdds { p50, p99 }),
    })
}
