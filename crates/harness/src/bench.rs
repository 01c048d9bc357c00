//! The foundation's benchmarks (`airswarm bench`), each a row of a table with its target:
//!
//! - state parsing: real state strings parsed per second on one core;
//! - driver overhead: API call to datagram, through the real driver and a loopback peer;
//! - simulator load: CPU of an `airswarm sim` process with 10 drones streaming state at 10 Hz;
//! - ARSDK: frames encoded and decoded per second, and an Anafi command's acknowledged round
//!   trip to the simulator;
//! - ORB extraction (ours, as relocalization runs it) on rendered pictures of the room at
//!   the Tello's 960x720 and the demo's 480x360: most of a picture's relocalization;
//! - rendering those pictures: most of a simulated camera's work;
//! - stereo-inertial tracking's IMU work per frame, on EuRoC's real IMU samples;
//! - monocular tracking on a real Tello's 960x720 pictures (the shared motion-capture flight);
//! - recording input: a folder against the same recording as ROS 2 bags, read and mapped.

use crate::shim::{bail, Context, Result};
use config::{DroneConfig, StationAddress};
use driver::{LinkOptions, Swarm};
use std::fmt::Write as _;
use std::net::{SocketAddr, UdpSocket};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tello::{Query, Sdk, State};

/// One measure, its value against its target.
#[derive(Debug, Clone, serde::Serialize)]
pub struct BenchRow {
    /// What was measured.
    #[serde(rename = "measure")]
    pub what: &'static str,
    /// The figure, in `unit`.
    pub value: f64,
    /// Its unit.
    pub unit: &'static str,
    /// What it should reach.
    pub target: &'static str,
    /// Whether it did.
    pub pass: bool,
}

/// Where the benchmarks find their real data and the simulator.
#[derive(Debug, Clone)]
pub struct BenchOptions {
    /// Real state strings (`time<TAB>state` per line).
    pub states: PathBuf,
    /// A EuRoC folder whose real IMU samples the stereo-inertial rows integrate.
    pub imu_euroc: PathBuf,
    /// A Tello flight folder whose pictures the monocular rows track.
    pub tello_flight: PathBuf,
    /// Seconds the simulator's CPU is measured over.
    pub sim_seconds: f64,
    /// The `airswarm` program, run as `airswarm sim` for the simulator's load.
    pub airswarm: PathBuf,
}

/// Runs every benchmark; `note` hears the rows that could not be measured and why.
pub async fn all(o: &BenchOptions, note: &dyn Fn(String)) -> Result<Vec<BenchRow>> {
    let mut rows = Vec::new();
    rows.extend(parse_rate(&o.states)?);
    rows.extend(driver_overhead().await?);
    rows.push(sim_load(&o.airswarm, o.sim_seconds)?);
    rows.push(arsdk_frame_rate());
    rows.push(anafi_latency().await?);
    rows.extend(bundle_adjustment());
    rows.extend(imu_cost(&o.imu_euroc, note));
    rows.extend(monocular_tracking(&o.tello_flight, note)?);
    rows.extend(orb_extraction(note));
    rows.extend(rendering(note));
    Ok(rows)
}

/// The rows as a table.
pub fn table(rows: &[BenchRow]) -> String {
    let mut out = format!(
        "{:<48} {:>12} {:<8} {:<14}\n",
        "measure", "value", "unit", "target"
    );
    for r in rows {
        let _ = writeln!(
            out,
            "{:<48} {:>12.2} {:<8} {:<14} {}",
            r.what,
            r.value,
            r.unit,
            r.target,
            if r.pass { "ok" } else { "MISSED" }
        );
    }
    out
}

fn parse_rate(path: &Path) -> Result<Vec<BenchRow>> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("reading real state strings {}", path.display()))?;
    let strings: Vec<Vec<u8>> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .filter_map(|l| {
            l.split_once('\t')
                .map(|(_, s)| format!("{s}\r\n").into_bytes())
        })
        .collect();
    if strings.is_empty() {
        bail!("{} holds no state strings", path.display());
    }
    let mut n = 0u64;
    let mut checksum = 0i64;
    let t = Instant::now();
    while t.elapsed() < Duration::from_secs(2) {
        for s in &strings {
            let st = State::parse(std::hint::black_box(s))
                .context("a real state string failed to parse")?;
            checksum += i64::from(st.battery_pct);
            n += 1;
        }
    }
    let parse_per_s = n as f64 / t.elapsed().as_secs_f64();
    let parsed: Vec<State> = strings
        .iter()
        .filter_map(|s| State::parse(s).ok())
        .collect();
    let mut m = 0u64;
    let t = Instant::now();
    let mut buf = String::with_capacity(256);
    while t.elapsed() < Duration::from_secs(1) {
        for st in &parsed {
            use std::fmt::Write;
            buf.clear();
            let _ = write!(buf, "{st}");
            checksum += buf.len() as i64;
            m += 1;
        }
    }
    let format_per_s = m as f64 / t.elapsed().as_secs_f64();
    std::hint::black_box(checksum);
    Ok(vec![
        BenchRow {
            what: "state strings parsed / s (one core, real data)",
            value: parse_per_s / 1e6,
            unit: "M/s",
            target: ">= 1 M/s",
            pass: parse_per_s >= 1e6,
        },
        BenchRow {
            what: "state strings formatted / s (one core)",
            value: format_per_s / 1e6,
            unit: "M/s",
            target: "-",
            pass: true,
        },
    ])
}

fn percentile(v: &mut [f64], p: f64) -> f64 {
    geometry::stats::percentile(v, p).unwrap_or(f64::NAN)
}

/// A loopback peer that stamps every datagram's arrival and answers reads with "87".
type Stamps = Arc<Mutex<Vec<Instant>>>;

fn stamping_peer(ip: &str) -> Result<(SocketAddr, Stamps, std::thread::JoinHandle<()>)> {
    let sock = UdpSocket::bind(format!("{ip}:0"))?;
    sock.set_read_timeout(Some(Duration::from_millis(500)))?;
    let addr = sock.local_addr()?;
    let stamps = Arc::new(Mutex::new(Vec::new()));
    let s2 = stamps.clone();
    let h = std::thread::spawn(move || {
        let mut buf = [0u8; 256];
        while let Ok((n, from)) = sock.recv_from(&mut buf) {
            let at = Instant::now();
            if let Ok(mut v) = s2.lock() {
                v.push(at);
            }
            if buf[..n].ends_with(b"?") {
                let _ = sock.send_to(b"87", from);
            }
        }
    });
    Ok((addr, stamps, h))
}

async fn driver_overhead() -> Result<Vec<BenchRow>> {
    let (addr, stamps, peer) = stamping_peer("127.0.5.1")?;
    let cfg = DroneConfig {
        id: "bench".into(),
        name: "bench".into(),
        address: addr,
        state_port: 0,
        video_port: 11111,
        sdk: Sdk::V2_0,
        camera: None,
    };
    let opts = LinkOptions {
        rc_interval: Duration::ZERO,
        min_gap: Duration::ZERO,
        ..Default::default()
    };
    let station = StationAddress {
        bind: "127.0.5.2".parse()?,
        command_port: 0,
    };
    let swarm = Swarm::open(&station, &[cfg], opts).await?;
    let d = swarm.drone("bench")?.clone();
    // rc: fire and forget.
    let mut calls = Vec::new();
    let mut returns = Vec::new();
    for k in 0..4000 {
        let t0 = Instant::now();
        d.rc(k % 100, 0, 0, 0)?;
        returns.push(t0.elapsed().as_secs_f64() * 1e6);
        calls.push(t0);
        tokio::time::sleep(Duration::from_micros(200)).await;
    }
    tokio::time::sleep(Duration::from_millis(100)).await;
    // Each datagram's time on the way (µs): the peer's arrival stamps since the last call, paired
    // with the send times `calls`; a lost one fails the benchmark.
    let wire_us = |calls: &[Instant], what: &str| -> Result<Vec<f64>> {
        let lock = stamps.lock();
        let got = std::mem::take(
            &mut *lock.map_err(|_| crate::HarnessError::Failed("peer lock".into()))?,
        );
        if got.len() != calls.len() {
            bail!(
                "loopback lost {} of {} {what}",
                calls.len() - got.len(),
                calls.len()
            );
        }
        Ok(calls
            .iter()
            .zip(&got)
            .map(|(c, s)| s.duration_since(*c).as_secs_f64() * 1e6)
            .collect())
    };
    let mut rc_wire = wire_us(&calls, "rc datagrams")?;
    // A read command: the whole request path (slot, pairing, timeout set-up) up to the datagram.
    let mut q_calls = Vec::new();
    for _ in 0..2000 {
        let t0 = Instant::now();
        d.query(Query::Battery).await?;
        q_calls.push(t0);
    }
    let mut q_wire = wire_us(&q_calls, "commands")?;
    let rtt = d.stats().rtt_p50_ms.unwrap_or(f64::NAN);
    drop(swarm);
    drop(d);
    let _ = peer.join();
    let rc_ret = percentile(&mut returns, 0.5);
    let rc_med = percentile(&mut rc_wire, 0.5);
    let rc_p99 = percentile(&mut rc_wire, 0.99);
    let q_med = percentile(&mut q_wire, 0.5);
    let q_p99 = percentile(&mut q_wire, 0.99);
    Ok(vec![
        BenchRow {
            what: "rc: API call -> sendto returned, median",
            value: rc_ret,
            unit: "us",
            target: "-",
            pass: true,
        },
        BenchRow {
            what: "rc: API call -> datagram at loopback peer, median",
            value: rc_med,
            unit: "us",
            target: "< 50 us",
            pass: rc_med < 50.0,
        },
        BenchRow {
            what: "rc: API call -> datagram at loopback peer, p99",
            value: rc_p99,
            unit: "us",
            target: "-",
            pass: true,
        },
        BenchRow {
            what: "read command: API call -> datagram at peer, median",
            value: q_med,
            unit: "us",
            target: "< 50 us",
            pass: q_med < 50.0,
        },
        BenchRow {
            what: "read command: API call -> datagram at peer, p99",
            value: q_p99,
            unit: "us",
            target: "-",
            pass: true,
        },
        BenchRow {
            what: "read command: round trip to loopback peer, p50",
            value: rtt * 1000.0,
            unit: "us",
            target: "-",
            pass: true,
        },
    ])
}

/// ARSDK frames (a PCMD in its frame) encoded and decoded back per second on one core.
fn arsdk_frame_rate() -> BenchRow {
    use anafi::Message;
    let mut buf = Vec::with_capacity(64);
    let n = 2_000_000u32;
    let started = Instant::now();
    let mut checksum = 0u64;
    for k in 0..n {
        let p = anafi::ardrone3::piloting::Pcmd {
            flag: 1,
            roll: (k % 200) as i8,
            timestamp_and_seq_num: k,
            ..Default::default()
        };
        buf.clear();
        let _ = anafi::frame::encode_into(
            anafi::DataType::NoAck,
            anafi::BufferId::C2D_NOACK,
            k as u8,
            &p.encode(),
            &mut buf,
        );
        for f in anafi::frame::frames(&buf).flatten() {
            if let Ok(back) = anafi::ardrone3::piloting::Pcmd::decode(f.payload) {
                checksum += u64::from(back.timestamp_and_seq_num);
            }
        }
    }
    let rate = f64::from(n) / started.elapsed().as_secs_f64();
    // The checksum keeps the decoding from being optimised away, and proves it ran.
    let ok = checksum == (0..u64::from(n)).sum::<u64>();
    BenchRow {
        what: "ARSDK frame encode + decode (PCMD), one core",
        value: rate / 1e6,
        unit: "M/s",
        target: ">= 1 M/s",
        pass: ok && rate >= 1e6,
    }
}

/// The SLAM's solver choice, measured: Levenberg-Marquardt with the points eliminated by the
/// Schur complement against the same iterations on the full normal equations, on a local
/// window made up to the mapper's size (11 keyframes), 10 iterations each, one core.
fn bundle_adjustment() -> Vec<BenchRow> {
    let time = |keyframes: usize, points: usize, dense: bool| -> (f64, bool) {
        let (problem, lens, _) = slam::optimize::synthetic_window(keyframes, points);
        let mut best = f64::INFINITY;
        let mut converged = true;
        for _ in 0..if dense { 1 } else { 5 } {
            let mut p = problem.clone();
            let started = Instant::now();
            let r = if dense {
                p.solve_dense(&lens, 10)
            } else {
                p.solve(&lens, 10)
            };
            best = best.min(started.elapsed().as_secs_f64() * 1e3);
            converged &= r.final_cost < 1e-6 * r.initial_cost;
        }
        (best, converged)
    };
    let (schur_small, ok_a) = time(11, 300, false);
    let (dense_small, ok_b) = time(11, 300, true);
    let (schur_real, ok_c) = time(11, 2000, false);
    vec![
        BenchRow {
            what: "local BA 11 kf x 300 pts, Schur LM (10 it)",
            value: schur_small,
            unit: "ms",
            target: "< dense",
            pass: ok_a && schur_small < dense_small,
        },
        BenchRow {
            what: "local BA 11 kf x 300 pts, dense LM (10 it)",
            value: dense_small,
            unit: "ms",
            target: "baseline",
            pass: ok_b,
        },
        BenchRow {
            what: "local BA 11 kf x 2000 pts (all in view), Schur LM",
            value: schur_real,
            unit: "ms",
            target: "-",
            pass: ok_c,
        },
    ]
}

/// Stereo-inertial tracking's IMU work on EuRoC's real 200 Hz samples, best of 20 rounds: one
/// 20 Hz frame's preintegration, a window of 10 keyframes half a second apart solved (the
/// poses those of the resting rig the samples were recorded on), and what a frame costs: its
/// prediction (two preintegrations, from the newest keyframe and from the last frame) and a
/// tenth of a window (a keyframe every 0.5 s).
fn imu_cost(euroc: &std::path::Path, note: &dyn Fn(String)) -> Vec<BenchRow> {
    use slam::inertial::{preintegrate, solve_window, InertialPrior};
    let Some(imu) = dataset::imu::euroc(euroc) else {
        note(format!(
            "IMU rows not measured: no imu0 in {}",
            euroc.display()
        ));
        return Vec::new();
    };
    let t0 = imu.samples[0].stamp_s + 1.0;
    let z = nalgebra::Vector3::zeros();
    let best = |f: &mut dyn FnMut() -> bool| -> (f64, bool) {
        let mut best = f64::INFINITY;
        let mut ok = true;
        for _ in 0..20 {
            let started = Instant::now();
            ok &= f();
            best = best.min(started.elapsed().as_secs_f64() * 1e3);
        }
        (best, ok)
    };
    let (frame_ms, frame_ok) =
        best(&mut || preintegrate(&imu.samples, t0, t0 + 0.05, &z, &z, &imu.noise).is_ok());
    let (window_ms, window_ok) = best(&mut || {
        let stamps: Vec<f64> = (0..10).map(|k| t0 + 0.5 * k as f64).collect();
        let between: Option<Vec<_>> = stamps
            .windows(2)
            .map(|w| preintegrate(&imu.samples, w[0], w[1], &z, &z, &imu.noise).ok())
            .collect();
        let poses = vec![geometry::rigid::Pose3::identity(); stamps.len()];
        between.is_some_and(|b| solve_window(&poses, &b, &InertialPrior::default()).is_ok())
    });
    let (predict_ms, _) = best(&mut || {
        preintegrate(&imu.samples, t0, t0 + 0.25, &z, &z, &imu.noise).is_ok()
            && preintegrate(&imu.samples, t0 + 0.25, t0 + 0.3, &z, &z, &imu.noise).is_ok()
    });
    let per_frame = predict_ms + window_ms / 10.0;
    vec![
        BenchRow {
            what: "IMU preintegration, one 20 Hz frame (10 samples)",
            value: frame_ms * 1e3,
            unit: "us",
            target: "-",
            pass: frame_ok,
        },
        BenchRow {
            what: "IMU window solve, 10 keyframes 0.5 s apart",
            value: window_ms,
            unit: "ms",
            target: "-",
            pass: window_ok,
        },
        BenchRow {
            what: "IMU cost per stereo-inertial frame at 20 Hz",
            value: per_frame,
            unit: "ms",
            target: "< 1 ms",
            pass: frame_ok && window_ok && per_frame < 1.0,
        },
    ]
}

/// Monocular SLAM over a real Tello flight: pictures tracked per second by the tracking thread
/// alone (ORB and tracking; the mapper runs on the other core and its waits are not counted),
/// and the two-view starts tried before the map began.
fn monocular_tracking(dir: &std::path::Path, note: &dyn Fn(String)) -> Result<Vec<BenchRow>> {
    if !dir.join("state.csv").is_file() {
        note(format!(
            "monocular rows not measured: no Tello flight in {}",
            dir.display()
        ));
        return Ok(Vec::new());
    }
    let opened = recording::open(
        &recording::Recording::Tello {
            dir: dir.to_path_buf(),
            camera: None,
        },
        &dataset::FrameSpec::all(),
    )?;
    let mut slam = slam::Slam::new(
        slam::sequence::sensor(&opened.cameras),
        slam::SlamOptions::default(),
    )?;
    let mut tracked = 0usize;
    for item in opened.read() {
        if let recording::Item::Frame(f) = item? {
            if matches!(
                slam::sequence::track(&mut slam, &f)?,
                slam::Tracking::Tracked { .. } | slam::Tracking::Initialized
            ) {
                tracked += 1;
            }
        }
    }
    let s = slam.stats();
    let busy_s = s.seconds.extract + s.seconds.track - s.seconds.mapping_wait;
    let per_s = s.frames as f64 / busy_s.max(1e-9);
    let (w, h) = (opened.camera().width, opened.camera().height);
    Ok(vec![
        BenchRow {
            what: "monocular tracking, real Tello pictures",
            value: per_s,
            unit: "pics/s",
            target: ">= 30 /s",
            pass: per_s >= 30.0 && (w, h) == (960, 720) && tracked * 10 >= s.frames * 8,
        },
        BenchRow {
            what: "monocular: ms per picture, ORB + tracking",
            value: 1e3 * busy_s / s.frames.max(1) as f64,
            unit: "ms",
            target: "-",
            pass: true,
        },
    ])
}

/// The simulated room, or `None` (saying that `what` is not measured) without its photographs.
fn room(what: &str, note: &dyn Fn(String)) -> Option<scene::Scene> {
    scene::Scene::room(&scene::texture_dir())
        .map_err(|e| note(format!("{what} not measured: {e}")))
        .ok()
}

/// ORB extraction (ours, single-threaded) with relocalization's settings, median over rendered
/// views of the room. The targets are the budgets the relocalization numbers leave it: 30 pictures a
/// second at 960x720 is 33 ms a picture, of which matching and PnP take 10-15; three drones at
/// 15-20 Hz on a 2-core station that also renders them leave ~12 ms at 480x360.
fn orb_extraction(note: &dyn Fn(String)) -> Vec<BenchRow> {
    let Some(scene) = room("ORB extraction", note) else {
        return Vec::new();
    };
    let options = reloc::RelocOptions::default().orb;
    let time = |w: u32, h: u32| -> Option<f64> {
        let rays = scene::Rays::new(camera::Camera::tello().scaled(w, h));
        let mut orb = vision::Orb::new(options).ok()?;
        let mut ms = Vec::new();
        for k in 0..8 {
            let pose = geometry::Pose::new(
                0.2 * k as f64 - 0.8,
                0.1 * k as f64 - 0.4,
                1.2,
                (20.0 * k as f64 - 70.0).to_radians(),
            );
            let (w, h, yuv) = scene.render(&rays, &pose);
            let gray = vision::Gray {
                width: w,
                height: h,
                data: &yuv[..w * h],
            };
            for _ in 0..4 {
                let t = Instant::now();
                orb.extract(gray).ok()?;
                ms.push(t.elapsed().as_secs_f64() * 1e3);
            }
        }
        geometry::stats::median(&mut ms)
    };
    let mut rows = Vec::new();
    for (what, w, h, budget_ms, target) in [
        (
            "ORB extraction 960x720, 1500 features, one core",
            960,
            720,
            20.0,
            "<= 20 (30 fps)",
        ),
        (
            "ORB extraction 480x360, 1500 features, one core",
            480,
            360,
            12.0,
            "<= 12 (3x15Hz)",
        ),
    ] {
        match time(w, h) {
            Some(ms) => rows.push(BenchRow {
                what,
                value: ms,
                unit: "ms",
                target,
                pass: ms <= budget_ms,
            }),
            None => note(format!("{what}: not measured (OpenCV failed)")),
        }
    }
    rows
}

/// A simulated camera's picture of the room (ray casting and texture sampling, one core), median
/// over views around the room. The target is what three drones streaming at 20 Hz can spend and
/// leave the station most of a 2-core machine: 60 pictures a second in half a core.
fn rendering(note: &dyn Fn(String)) -> Vec<BenchRow> {
    let Some(scene) = room("rendering", note) else {
        return Vec::new();
    };
    let mut rows = Vec::new();
    for (what, w, h) in [
        ("rendering 480x360 (simulated camera), one core", 480, 360),
        ("rendering 960x720 (simulated camera), one core", 960, 720),
    ] {
        let rays = scene::Rays::new(camera::Camera::tello().scaled(w, h));
        let mut ms: Vec<f64> = (0..24)
            .map(|k| {
                let pose = geometry::Pose::new(
                    0.1 * k as f64 - 1.2,
                    0.05 * k as f64 - 0.6,
                    1.2,
                    (15.0 * k as f64).to_radians(),
                );
                let t = Instant::now();
                std::hint::black_box(scene.render(&rays, &pose));
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        let value = geometry::stats::median(&mut ms).unwrap_or(f64::NAN);
        let small = w == 480;
        rows.push(BenchRow {
            what,
            value,
            unit: "ms",
            target: if small { "<= 8 (3x20Hz)" } else { "-" },
            pass: !small || value <= 8.0,
        });
    }
    rows
}

/// An acknowledged command's round trip to a simulated Anafi on loopback, through the driver.
async fn anafi_latency() -> Result<BenchRow> {
    let fleet = sim::Fleet::start(sim::FleetOptions {
        drones: 0,
        anafi: 1,
        bind: "127.0.97.1".parse()?,
        ..Default::default()
    })
    .await?;
    let a = driver::Anafi::open(driver::AnafiConfig {
        id: "a1".into(),
        name: "a1".into(),
        address: "127.0.97.1".parse()?,
        bind: "127.0.97.100".parse()?,
    })
    .await?;
    a.connect().await?;
    // The date and time Olympe sends on connect: acknowledged, changes nothing.
    let clock = anafi::common::common::CurrentDateTime {
        datetime: "20261215T120000+0000".into(),
    };
    let mut ms = Vec::new();
    for _ in 0..500 {
        let t = Instant::now();
        a.send(&clock).await?;
        ms.push(t.elapsed().as_secs_f64() * 1000.0);
    }
    drop(a);
    fleet.shutdown().await;
    let median = percentile(&mut ms, 0.5);
    Ok(BenchRow {
        what: "Anafi command -> ack from the simulator, median",
        value: median,
        unit: "ms",
        target: "< 1 ms",
        pass: median < 1.0,
    })
}

/// CPU ticks (user + system) of a process, from /proc.
fn cpu_ticks(pid: u32) -> Result<u64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat"))?;
    // Fields after the command name, which is in parentheses and may hold spaces.
    let rest = stat
        .rsplit_once(')')
        .map(|(_, r)| r)
        .context("odd /proc stat")?;
    let f: Vec<&str> = rest.split_whitespace().collect();
    let utime: u64 = f.get(11).context("utime")?.parse()?;
    let stime: u64 = f.get(12).context("stime")?.parse()?;
    Ok(utime + stime)
}

fn sim_load(exe: &Path, seconds: f64) -> Result<BenchRow> {
    let mut child = std::process::Command::new(exe)
        .args([
            "sim",
            "--drones",
            "10",
            "--bind",
            "127.0.6.1",
            "--duration-s",
            &format!("{}", seconds + 5.0),
        ])
        .stdout(std::process::Stdio::null())
        .spawn()
        .context("starting airswarm sim")?;
    let pid = child.id();
    let result = (|| -> Result<BenchRow> {
        std::thread::sleep(Duration::from_millis(500));
        let state = UdpSocket::bind("127.0.6.200:8890").context("binding the state receiver")?;
        state.set_read_timeout(Some(Duration::from_millis(200)))?;
        let cmd = UdpSocket::bind("127.0.6.200:0")?;
        for k in 1..=10 {
            cmd.send_to(b"command", format!("127.0.6.{k}:8889"))?;
        }
        let warm = Instant::now();
        let mut buf = [0u8; 512];
        while warm.elapsed() < Duration::from_secs(1) {
            let _ = state.recv_from(&mut buf);
        }
        let c0 = cpu_ticks(pid)?;
        let t0 = Instant::now();
        let mut states = 0u64;
        while t0.elapsed().as_secs_f64() < seconds {
            if state.recv_from(&mut buf).is_ok() {
                states += 1;
            }
        }
        let c1 = cpu_ticks(pid)?;
        let wall = t0.elapsed().as_secs_f64();
        // Linux reports CPU time in USER_HZ = 100 ticks per second.
        let pct = (c1 - c0) as f64 / 100.0 / wall * 100.0;
        let rate = states as f64 / wall;
        if rate < 90.0 {
            bail!("only {rate:.0} state datagrams/s from 10 drones (expected about 100)");
        }
        Ok(BenchRow {
            what: "simulator, 10 drones streaming 10 Hz state: CPU",
            value: pct,
            unit: "% core",
            target: "< 5 %",
            pass: pct < 5.0,
        })
    })();
    let _ = child.kill();
    let _ = child.wait();
    result
}

/// Seconds to read every frame (decoded) and to map them (sequential SLAM, so repeatable).
fn input_times(r: &recording::Recording, frames: &dataset::FrameSpec) -> Result<(usize, f64, f64)> {
    let started = Instant::now();
    let opened = recording::open(r, frames)?;
    let mut n = 0;
    for item in opened.read() {
        if let recording::Item::Frame(_) = item? {
            n += 1;
        }
    }
    let read_s = started.elapsed().as_secs_f64();
    let started = Instant::now();
    let opened = recording::open(r, frames)?;
    let options = slam::SlamOptions {
        sequential: true,
        ..Default::default()
    };
    let mut s = slam::Slam::new(slam::sequence::sensor(&opened.cameras), options)?;
    for item in opened.read() {
        if let recording::Item::Frame(f) = item? {
            slam::sequence::track(&mut s, &f)?;
        }
    }
    s.finish(&opened.description)?;
    Ok((n, read_s, started.elapsed().as_secs_f64()))
}

/// Reads and maps `folder` and the same recording as `bags`, `runs` times each; the medians as
/// a table.
pub fn input_bench(
    folder: recording::Recording,
    bags: &[PathBuf],
    frames: &dataset::FrameSpec,
    runs: usize,
) -> Result<String> {
    let mut inputs = vec![("folder".to_string(), folder)];
    for b in bags {
        inputs.push((
            format!("bag {}", b.display()),
            recording::Recording::Bag {
                path: b.clone(),
                topics: Default::default(),
            },
        ));
    }
    let median = |mut v: Vec<f64>| geometry::stats::median(&mut v).unwrap_or(f64::NAN);
    let mut table = Vec::new();
    for (name, r) in &inputs {
        let mut read = Vec::new();
        let mut mapped = Vec::new();
        let mut n = 0;
        for _ in 0..runs {
            let (frames_read, r_s, m_s) = input_times(r, frames)?;
            n = frames_read;
            read.push(r_s);
            mapped.push(m_s);
        }
        table.push((name.clone(), n, median(read), median(mapped)));
    }
    let base = table[0].3;
    let mut out = format!(
        "{:<60} {:>7} {:>10} {:>10} {:>10}\n",
        "input", "frames", "read s", "slam s", "vs folder"
    );
    for (name, n, read_s, slam_s) in &table {
        let _ = writeln!(
            out,
            "{:<60} {:>7} {:>10.3} {:>10.3} {:>+9.1}%",
            name,
            n,
            read_s,
            slam_s,
            100.0 * (slam_s / base - 1.0)
        );
    }
    Ok(out)
}
