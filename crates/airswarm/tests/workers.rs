//! Relocalization on worker hosts (issue 39): the station (`airswarm demo --vision --workers
//! ros`, six simulated Tellos at 480x360@15) and two `airswarm worker` processes, each host a
//! network namespace on one veth bridge, DDS discovering across it. The workers take the map
//! the station publishes. One is killed mid-flight, and its drones must keep their poses; in
//! the other test one host is slow (a quarter of a core, by a CPU cgroup) and must lose drones
//! to the other.

mod common;

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::{Duration, Instant};

/// A CPU cgroup (v1) limiting its processes to `quota` of one core; removed when dropped.
struct Cgroup(PathBuf);

impl Cgroup {
    fn new(name: &str, quota: f64) -> Cgroup {
        let dir =
            Path::new("/sys/fs/cgroup/cpu").join(format!("airswarm-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| {
            panic!(
                "a CPU cgroup at {} (needs root and cgroup v1's cpu controller): {e}",
                dir.display()
            )
        });
        std::fs::write(dir.join("cpu.cfs_period_us"), "100000").unwrap();
        std::fs::write(
            dir.join("cpu.cfs_quota_us"),
            format!("{}", (quota * 100_000.0) as u64),
        )
        .unwrap();
        Cgroup(dir)
    }

    fn add(&self, pid: u32) {
        std::fs::write(self.0.join("cgroup.procs"), pid.to_string()).unwrap();
    }
}

impl Drop for Cgroup {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir(&self.0);
    }
}

/// `GET url` from inside namespace `ns`, as JSON.
fn state_in(net: &common::Net, ns: &str, url: &str) -> Value {
    let code = format!(
        "import urllib.request,sys\nsys.stdout.write(urllib.request.urlopen('{url}', timeout=5).read().decode())"
    );
    serde_json::from_slice(&common::python_in(net, ns, &code, &format!("GET {url}")))
        .expect("the dashboard's state as JSON")
}

/// What happens to worker w1 during the flight.
enum Ordeal {
    /// Killed this long after the letters begin.
    Killed(Duration),
    /// Runs on a quarter of a core throughout.
    Slow,
}

/// The summary of a flight with workers w1 and w2, and the logs to show when it fails.
fn fly(tag: &str, ordeal: Ordeal) -> (Value, String) {
    let mut net = common::Net::new(tag);
    let (st, a, b) = (net.host("st"), net.host("w1"), net.host("w2"));
    let ifs = net.switch(&[
        (&st, "10.78.0.1/24"),
        (&a, "10.78.0.2/24"),
        (&b, "10.78.0.3/24"),
    ]);
    let dir = testdata::scratch(&format!("workers-{tag}"));
    std::fs::create_dir_all(&dir).unwrap();
    let slow = matches!(ordeal, Ordeal::Slow).then(|| Cgroup::new(tag, 0.25));
    let worker = |ns: &str, name: &str, interface: &str| {
        let log = std::fs::File::create(dir.join(format!("{name}.log"))).unwrap();
        let mut c = net.exec(ns);
        c.arg(env!("CARGO_BIN_EXE_airswarm"))
            .args(["worker", "--name", name, "--threads", "1"])
            .args(["--ros-domain", "3", "--ros-interface", interface])
            .stdout(log)
            .stderr(Stdio::inherit());
        common::Proc(c.spawn().expect("a worker"))
    };
    let mut w1 = worker(&a, "w1", &ifs[1]);
    if let Some(g) = &slow {
        // `ip netns exec` runs the worker in its own process: this pid is the worker's.
        g.add(w1.0.id());
    }
    let _w2 = worker(&b, "w2", &ifs[2]);
    let report = dir.join("report");
    let mut demo = net.exec(&st);
    demo.arg(env!("CARGO_BIN_EXE_airswarm"))
        .args(["demo", "--vision", "--drones", "6", "--letters", "NTUNTU"])
        .args([
            "--video",
            "480x360@15",
            "--listen",
            "127.0.0.1:0",
            "--seed",
            "3",
        ])
        .args(["--workers", "ros", "--ros-domain", "3"])
        .args(["--ros-interface", &ifs[0], "--report"])
        .arg(&report)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    let mut demo = common::Proc(demo.spawn().expect("the demo"));
    let out = demo.0.stdout.take().expect("stdout");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for l in BufReader::new(out).lines().map_while(Result::ok) {
            println!("demo: {l}");
            let _ = tx.send(l);
        }
    });
    // The map is made first (a stereo sweep and its SLAM); the workers take it from the
    // station, then the drones take off.
    let deadline = Instant::now() + Duration::from_secs(600);
    let (mut flying, mut url) = (false, None);
    while !flying && Instant::now() < deadline {
        match rx.recv_timeout(Duration::from_secs(1)) {
            Ok(l) => {
                flying = l.starts_with("flying the letters");
                if let Some(u) = l.strip_prefix("dashboard: ") {
                    url = Some(u.trim().to_string());
                }
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(_) => break,
        }
    }
    assert!(flying, "the drones never started their letters");
    // The dashboard lists both workers and the drones each relocalizes.
    let url = url.expect("the demo's dashboard address");
    let api = format!("{}/api/state", url.trim_end_matches('/'));
    let state = state_in(&net, &st, &api);
    let rows = state["workers"].as_array().cloned().unwrap_or_default();
    let names: Vec<&str> = rows.iter().filter_map(|r| r["name"].as_str()).collect();
    assert_eq!(
        names,
        vec!["w1", "w2"],
        "the dashboard's workers: {}",
        state["workers"]
    );
    let listed: usize = rows
        .iter()
        .map(|r| r["drones"].as_array().map_or(0, |d| d.len()))
        .sum();
    assert_eq!(listed, 6, "{}", state["workers"]);
    if let Ordeal::Killed(after) = ordeal {
        std::thread::sleep(after);
        w1.0.kill().expect("killing w1");
        println!("w1 killed");
    }
    let status = demo.0.wait().expect("the demo ends");
    let mut err = String::new();
    if let Some(mut e) = demo.0.stderr.take() {
        let _ = std::io::Read::read_to_string(&mut e, &mut err);
    }
    drop(w1);
    let summary: Value = serde_json::from_str(
        &std::fs::read_to_string(report.join("summary.json")).unwrap_or_default(),
    )
    .unwrap_or(Value::Null);
    let logs = |n: &str| std::fs::read_to_string(dir.join(format!("{n}.log"))).unwrap_or_default();
    let context = format!(
        "stderr: {err}\nw1:\n{}\nw2:\n{}\nworkers: {}",
        logs("w1"),
        logs("w2"),
        summary["workers"]
    );
    assert!(status.success(), "the demo failed\n{context}");
    let drones = summary["drones"].as_array().expect("drones");
    assert_eq!(drones.len(), 6);
    for d in drones {
        assert_eq!(d["completed"], true, "{d}\n{context}");
        let rms = d["rms_error_m"].as_f64().unwrap();
        assert!(
            rms <= 0.05,
            "{} flew {} at {rms} m rms\n{context}",
            d["id"],
            d["letter"]
        );
    }
    (summary, context)
}

#[test]
fn a_killed_worker_s_drones_fly_on_with_the_other() {
    let (summary, context) = fly("wk", Ordeal::Killed(Duration::from_secs(8)));
    let w = &summary["workers"];
    let losses = w["losses"].as_array().expect("losses");
    assert_eq!(losses.len(), 1, "{context}");
    let loss = &losses[0];
    assert_eq!(loss["name"], "w1");
    assert!(!loss["drones"].as_array().unwrap().is_empty(), "{context}");
    let gaps = w["longest_gap_s"].as_object().expect("gaps");
    assert_eq!(gaps.len(), 6, "{context}");
    let worst = gaps.values().filter_map(Value::as_f64).fold(0.0, f64::max);
    println!(
        "w1 lost at {:.2} s of the station's clock; its drones {} reassigned {:.2} s after DDS said so, their first poses from w2 {:.2} s after; the longest any drone went without a pose: {worst:.2} s",
        loss["at_s"].as_f64().unwrap_or(0.0),
        loss["drones"],
        loss["reassigned_s"].as_f64().unwrap_or(-1.0),
        loss["first_pose_s"].as_f64().unwrap_or(-1.0),
    );
    assert!(loss["first_pose_s"].as_f64().is_some(), "{context}");
    assert!(
        worst <= 1.0,
        "a drone went {worst} s without a pose\n{context}"
    );
    // Every drone ends on w2.
    let live = w["workers"].as_object().expect("workers");
    assert_eq!(live.keys().collect::<Vec<_>>(), vec!["w2"], "{context}");
    assert_eq!(w["assignment"].as_object().unwrap().len(), 6);
}

#[test]
fn a_slow_worker_loses_drones_to_the_other() {
    let (summary, context) = fly("ws", Ordeal::Slow);
    let w = &summary["workers"];
    let moves = w["moves"].as_array().expect("moves");
    let away: Vec<&Value> = moves
        .iter()
        .filter(|m| m["from"] == "w1" && m["to"] == "w2")
        .collect();
    let on_w1 = w["assignment"]
        .as_object()
        .unwrap()
        .values()
        .filter(|v| *v == "w1")
        .count();
    println!(
        "moved from w1 to w2: {:?}; w1 ends with {on_w1} drones; w1 at the end: {}",
        away.iter()
            .map(|m| format!("{} at {:.1} s", m["drone"], m["at_s"]))
            .collect::<Vec<_>>(),
        w["workers"]["w1"]["status"]
    );
    // Both workers have one thread: by capacity each starts with three.
    assert!(
        !away.is_empty(),
        "the slow worker kept its drones\n{context}"
    );
    assert!(on_w1 < 3, "{context}");
    assert!(w["losses"].as_array().unwrap().is_empty(), "{context}");
}

/// `airswarm run --video --map --workers ros`, as a lab runs it: a simulated Tello on the
/// station's host, one worker on another with the map file given by path, a mission flown on
/// the worker's poses alone; the simulator's truth says where the drone went. The domain is
/// secured with an SROS2 keystore (`ros keystore`), so the video, the map and the poses go
/// encrypted between two RustDDS participants (the other tests here run open).
#[test]
fn run_flies_a_mission_on_a_workers_poses_over_sros2() {
    let dir = testdata::scratch("workers-run");
    std::fs::create_dir_all(&dir).unwrap();
    let seq = dir.join("room");
    // The prior map: a stereo rig circling the room's centre, the SLAM over it, then placed
    // where the sweep started (as the station-on-vision test makes it).
    let airswarm = || std::process::Command::new(env!("CARGO_BIN_EXE_airswarm"));
    common::run_ok(
        airswarm()
            .args(["video", "stereo", "--frames", "72", "--size", "640x480"])
            .args(["--radius-m", "0.5", "--out"])
            .arg(&seq),
    );
    common::run_ok(
        airswarm()
            .args(["slam", "--euroc"])
            .arg(&seq)
            .arg("--out")
            .arg(dir.join("slam.map"))
            .arg("--trajectory")
            .arg(dir.join("slam.tum")),
    );
    let map = dir.join("room.map");
    common::run_ok(
        airswarm()
            .args(["map", "align", "--transform", "0.5,0,0,0", "--out"])
            .arg(&map)
            .arg(dir.join("slam.map")),
    );
    let keys = dir.join("keystore");
    let _ = std::fs::remove_dir_all(&keys);
    for args in [
        vec!["create"],
        vec!["enclave", "/airswarm/station"],
        vec!["enclave", "/airswarm/worker"],
    ] {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_airswarm"))
            .args(["ros", "keystore", args[0]])
            .arg(&keys)
            .args(&args[1..])
            .args(["--ros-domain", "4"])
            .output()
            .unwrap();
        assert!(out.status.success(), "ros keystore {args:?}: {out:?}");
    }
    let mut net = common::Net::new("wr");
    let (st, a) = (net.host("st"), net.host("w1"));
    let ifs = net.switch(&[(&st, "10.79.0.1/24"), (&a, "10.79.0.2/24")]);
    let log = std::fs::File::create(dir.join("w1.log")).unwrap();
    let mut worker = net.exec(&a);
    worker
        .arg(env!("CARGO_BIN_EXE_airswarm"))
        .args(["worker", "--name", "w1", "--threads", "2", "--map"])
        .arg(&map)
        .args([
            "--ros-domain",
            "4",
            "--ros-interface",
            &ifs[1],
            "--ros-keystore",
        ])
        .arg(&keys)
        .stdout(log);
    let _worker = common::Proc(worker.spawn().expect("the worker"));
    let mut sim = net.exec(&st);
    sim.arg(env!("CARGO_BIN_EXE_airswarm"))
        .args([
            "sim",
            "--drones",
            "1",
            "--bind",
            "127.0.93.1",
            "--video",
            "480x360@15",
        ])
        .args(["--truth", "127.0.93.200:9999"]);
    let _sim = common::start_until(sim, "true poses on");
    let cfg = dir.join("one.toml");
    std::fs::write(
        &cfg,
        "[station]\nbind = \"127.0.93.100\"\ncommand_port = 8889\n\n[[drone]]\nid = \"d1\"\naddress = \"127.0.93.1\"\nsdk = \"2.0\"\n",
    )
    .unwrap();
    let mission = dir.join("mission.txt");
    std::fs::write(
        &mission,
        "takeoff d1\nwait 3\ngoto d1 0.5 0 1.2\nwait 4\ngoto d1 0.3 0.3 1.0 45\nwait 4\nland d1\n",
    )
    .unwrap();
    let out = net
        .exec(&st)
        .arg(env!("CARGO_BIN_EXE_airswarm"))
        .args(["run", "--config"])
        .arg(&cfg)
        .args(["--video", "--map"])
        .arg(&map)
        .args([
            "--workers",
            "ros",
            "--ros-domain",
            "4",
            "--ros-interface",
            &ifs[0],
            "--ros-keystore",
        ])
        .arg(&keys)
        .args(["--no-dashboard", "--mission"])
        .arg(&mission)
        .output()
        .expect("airswarm run");
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    let context = format!(
        "{text}\n{}\nw1:\n{}",
        String::from_utf8_lossy(&out.stderr),
        std::fs::read_to_string(dir.join("w1.log")).unwrap_or_default()
    );
    assert!(out.status.success(), "{context}");
    assert!(
        text.contains("secured as /airswarm/station (SROS2)"),
        "{context}"
    );
    assert!(
        text.contains("d1: at Vec3 { x: 0.3, y: 0.3, z: 1.0 }"),
        "{context}"
    );
    // The end table's worker line, with the poses it sent.
    let line = text
        .lines()
        .find(|l| l.starts_with("worker w1:"))
        .unwrap_or_else(|| panic!("no worker line\n{context}"));
    let poses: u64 = line
        .split(", ")
        .find_map(|p| p.strip_suffix(" poses")?.parse().ok())
        .unwrap_or_else(|| panic!("{line}"));
    assert!(poses > 100, "{line}");
    let truth = common::truth_in(&net, &st, "127.0.93.200:9999");
    let d = &truth[0];
    let (x, y) = (d["x_m"].as_f64().unwrap(), d["y_m"].as_f64().unwrap());
    println!("{line}\ntrue position at the end: {x:.3} {y:.3}");
    assert!((x - 0.3).abs() < 0.1 && (y - 0.3).abs() < 0.1, "{context}");
}
