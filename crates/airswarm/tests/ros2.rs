//! ROS 2 on the real wire protocol: Cyclone DDS (the `cyclonedds` package from PyPI, a DDS
//! implementation nobody here wrote) joins as a foreign ROS 2 participant and reads every topic
//! of a simulated drone, calls its services (framed as rmw_cyclonedds frames them), drives it
//! with `cmd_vel` and `goal_pose`; the simulator's true pose says it flew. Everything runs in a
//! network namespace the test creates with only `lo` (multicast on, 224.0.0.0/4 routed to it),
//! AirSwarm told to use `lo`. The recording is then read back by the `mcap` and `rosbags`
//! Python packages.

mod common;

use common::{start_reading, truth_in, Net, Proc};
use serde_json::Value;
use std::io::{BufRead, BufReader, Write};
use std::process::{ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

/// The peer, driven a line at a time (tests/peers/ros2_peer.py).
struct Peer {
    _proc: Proc,
    stdin: ChildStdin,
    lines: mpsc::Receiver<String>,
}

impl Peer {
    fn start(mut cmd: Command) -> Peer {
        let mut child = cmd
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("start the Cyclone DDS peer");
        let stdin = child.stdin.take().expect("stdin");
        let out = child.stdout.take().expect("stdout");
        let (tx, lines) = mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines() {
                let Ok(l) = l else { break };
                let _ = tx.send(l);
            }
        });
        Peer {
            _proc: Proc(child),
            stdin,
            lines,
        }
    }

    fn ask(&mut self, line: &str, timeout_s: u64) -> Value {
        writeln!(self.stdin, "{line}").expect("peer stdin");
        let l = self
            .lines
            .recv_timeout(Duration::from_secs(timeout_s))
            .unwrap_or_else(|e| panic!("peer gave no answer to {line:?}: {e}"));
        serde_json::from_str(&l).unwrap_or_else(|e| panic!("{e}: {l}"))
    }
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

fn wait_truth(net: &Net, ns: &str, what: &str, secs: u64, ok: impl Fn(&Value) -> bool) -> Value {
    wait_truth_of(0, net, ns, what, secs, ok)
}

/// As [`wait_truth`], for the simulator's drone `k` (0: the first).
fn wait_truth_of(
    k: usize,
    net: &Net,
    ns: &str,
    what: &str,
    secs: u64,
    ok: impl Fn(&Value) -> bool,
) -> Value {
    common::wait_truth_of(k, net, ns, "127.0.0.1:9999", what, secs, ok)
}

fn percentile(mut v: Vec<f64>, p: f64) -> f64 {
    geometry::stats::percentile(&mut v, p).unwrap_or(f64::NAN)
}

#[test]
fn cyclone_dds_reads_every_topic_calls_services_and_flies_the_drone_then_mcap_reads_the_recording()
{
    let mut net = Net::new("r2");
    let a = net.host("a");
    common::ip(&["-n", &a, "link", "set", "lo", "multicast", "on"]);
    common::ip(&["-n", &a, "route", "add", "224.0.0.0/4", "dev", "lo"]);

    let bin = env!("CARGO_BIN_EXE_airswarm");
    let mut sim = net.exec(&a);
    sim.args([
        bin,
        "sim",
        "--drones",
        "1",
        "--anafi",
        "1",
        "--truth",
        "127.0.0.1:9999",
        "--video",
        "480x360@15",
    ]);
    let _sim = common::start_until(sim, "drone 1 listening");

    let dir = common::root().join("target/test-artifacts/ros2");
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("tello1.toml");
    let record = dir.join("flight.mcap");
    let _ = std::fs::remove_file(&record);
    std::fs::write(&config, "[station]\nbind = \"127.0.0.1\"\ncommand_port = 8889\n\n[[drone]]\nid = \"d1\"\nname = \"tello1\"\naddress = \"127.0.1.1\"\nsdk = \"2.0\"\n\n[[drone]]\nid = \"a1\"\nkind = \"anafi\"\nname = \"red\"\naddress = \"127.0.1.2\"\n").unwrap();
    let mut run = net.exec(&a);
    run.arg(bin)
        .args([
            "run",
            "--no-dashboard",
            "--ros",
            "--ros-interface",
            "lo",
            "--video",
            "--truth",
            "127.0.0.1:9999",
            "--record",
        ])
        .arg(&record)
        .arg("--config")
        .arg(&config)
        .stdin(Stdio::piped());
    let (mut run, seen) = start_reading(run, "d1: video on");
    assert!(
        seen.iter()
            .any(|l| l.starts_with("ROS 2 on domain 0 over lo, open (no DDS Security): /tello1")),
        "{seen:?}"
    );

    let mut peer = Peer::start({
        let mut c = net.exec(&a);
        c.arg(common::python())
            .arg(common::root().join("tests/peers/ros2_peer.py"))
            .arg("tello1");
        c
    });
    let d = peer.ask("discover 30", 40);
    assert_eq!(
        d["missing"],
        serde_json::json!([]),
        "Cyclone DDS and AirSwarm did not discover each other's endpoints: {d}"
    );
    println!(
        "discovery: every endpoint matched after {:.1} s",
        f(&d["s"])
    );
    // On the ground: every topic, with the simulator's values.
    let ground = truth_in(&net, &a, "127.0.0.1:9999")[0].clone();
    let seen = peer.ask("listen 6", 30);
    for topic in [
        "pose",
        "odom",
        "tf",
        "battery",
        "flight_data",
        "link_status",
        "image_raw",
        "camera_info",
    ] {
        assert!(
            f(&seen[topic]["count"]) >= 1.0,
            "nothing on {topic}: {seen}"
        );
    }
    assert!(f(&seen["pose"]["count"]) >= 20.0, "{}", seen["pose"]);
    let pose = &seen["pose"];
    assert_eq!(pose["frame_id"], "world");
    assert!(
        (f(&pose["x"]) - f(&ground["x_m"])).abs() < 0.02 && f(&pose["z"]).abs() < 0.05,
        "{pose} vs {ground}"
    );
    assert_eq!(seen["odom"]["child"], "tello1/base_link");
    assert_eq!(
        (&seen["tf"]["parent"], &seen["tf"]["child"]),
        (&Value::from("world"), &Value::from("tello1/base_link"))
    );
    let pct = f(&ground["battery_pct"]);
    assert!(
        (f(&seen["battery"]["percentage"]) - pct / 100.0).abs() < 0.03,
        "{} vs {pct}",
        seen["battery"]
    );
    assert_eq!(seen["battery"]["technology"], 3);
    assert!(
        (f(&seen["flight_data"]["bat"]) - pct).abs() <= 2.0
            && seen["flight_data"]["raw"]
                .as_str()
                .unwrap()
                .contains(";bat:"),
        "{}",
        seen["flight_data"]
    );
    assert_eq!(seen["flight_data"]["sdk"], 2);
    assert_eq!(seen["link_status"]["level"], 0, "{}", seen["link_status"]);
    assert_eq!(seen["link_status"]["values"]["connection"], "Connected");
    let img = &seen["image_raw"];
    assert_eq!(
        (
            f(&img["width"]),
            f(&img["height"]),
            f(&img["step"]),
            f(&img["bytes"])
        ),
        (480.0, 360.0, 1440.0, 480.0 * 360.0 * 3.0),
        "{img}"
    );
    assert_eq!(img["encoding"], "rgb8");
    assert!(
        f(&img["mean"]) > 20.0 && f(&img["mean"]) < 235.0,
        "a rendered room, not a blank frame: {img}"
    );
    let info = &seen["camera_info"];
    // The Tello's 960x720 calibration, scaled to the 480x360 stream.
    assert!(
        (f(&info["k"][0]) - 921.170702 / 2.0).abs() < 1e-6 && f(&info["k"][8]) == 1.0,
        "{info}"
    );
    assert_eq!(info["model"], "plumb_bob");
    let lat = &seen["latency_ms"];
    let pose_ms: Vec<f64> = lat["pose"].as_array().unwrap().iter().map(f).collect();
    let image_ms: Vec<f64> = lat["image_raw"].as_array().unwrap().iter().map(f).collect();
    println!(
        "at the peer (stamp to receipt, 480x360 at 15 Hz): pose median {:.1} ms p99 {:.1} ms ({} samples); image_raw median {:.1} ms p99 {:.1} ms ({} samples)",
        percentile(pose_ms.clone(), 0.5),
        percentile(pose_ms.clone(), 0.99),
        pose_ms.len(),
        percentile(image_ms.clone(), 0.5),
        percentile(image_ms.clone(), 0.99),
        image_ms.len()
    );

    // Services, answered when done.
    let r = peer.ask("call /tello1/takeoff", 60);
    assert_eq!(r["success"], true, "{r}");
    assert_eq!(r["message"], "d1: ok");
    let before = wait_truth(&net, &a, "take-off", 5, |t| t["flight"] == "Flying");
    let r = peer.ask("action battery?", 40);
    assert_eq!(r["rc"], 1, "{r}");
    let answered: f64 = r["response"]["str"]
        .as_str()
        .unwrap()
        .parse()
        .unwrap_or_else(|_| panic!("{r}"));
    assert!(
        (answered - f(&before["battery_pct"])).abs() <= 1.0,
        "{r} vs {before}"
    );
    let r = peer.ask("action flip sideways", 10);
    assert_eq!(
        (&r["rc"], &r["response"]["rc"]),
        (&Value::from(1), &Value::from(2)),
        "a bad command is answered as an error: {r}"
    );

    // cmd_vel: two seconds forward at 0.3 m/s (body x = world x at yaw 0), then a stop.
    peer.ask("drive 0.3 2", 10);
    std::thread::sleep(Duration::from_secs(2));
    let after = truth_in(&net, &a, "127.0.0.1:9999")[0].clone();
    let moved = f(&after["x_m"]) - f(&before["x_m"]);
    assert!(moved > 0.3 && moved < 1.2, "moved {moved} m: {after}");
    assert!(f(&after["y_m"]).abs() < 0.1, "{after}");
    assert!(
        f(&after["velocity_m_s"][0]).abs() < 0.05,
        "still moving after the stop: {after}"
    );

    // goal_pose: fly there and hold, facing 30 degrees left.
    peer.ask("goal 0.2 0.5 1.1 0.5236", 10);
    let at = wait_truth(&net, &a, "goal_pose", 25, |t| {
        let d = ((f(&t["x_m"]) - 0.2).powi(2)
            + (f(&t["y_m"]) - 0.5).powi(2)
            + (f(&t["z_m"]) - 1.1).powi(2))
        .sqrt();
        d < 0.1 && (f(&t["yaw_rad"]) - std::f64::consts::FRAC_PI_6).abs() < 0.1
    });
    println!("goal_pose reached: {at}");

    // The Anafi of the same file, under its own name: its topics (its camera too) and
    // services, flown by cmd_vel through its inner velocity loop.
    let mut red = Peer::start({
        let mut c = net.exec(&a);
        c.arg(common::python())
            .arg(common::root().join("tests/peers/ros2_peer.py"))
            .arg("red");
        c
    });
    let d = red.ask("discover 30", 40);
    assert_eq!(d["missing"], serde_json::json!([]), "{d}");
    let seen = red.ask("listen 3", 20);
    // Its camera: RTSP/RTP from the simulated Anafi, decoded and published as for a Tello.
    let img = &seen["image_raw"];
    assert!(f(&img["count"]) >= 10.0, "{img}");
    assert_eq!(
        (f(&img["width"]), f(&img["height"])),
        (480.0, 360.0),
        "{img}"
    );
    assert!(f(&img["mean"]) > 20.0 && f(&img["mean"]) < 235.0, "{img}");
    let ground = truth_in(&net, &a, "127.0.0.1:9999")[1].clone();
    assert!(f(&seen["pose"]["count"]) >= 10.0, "{}", seen["pose"]);
    assert!(
        (f(&seen["pose"]["y"]) - f(&ground["y_m"])).abs() < 0.02,
        "{} vs {ground}",
        seen["pose"]
    );
    assert!(
        (f(&seen["battery"]["percentage"]) - f(&ground["battery_pct"]) / 100.0).abs() < 0.03,
        "{}",
        seen["battery"]
    );
    assert_eq!(seen["link_status"]["values"]["connection"], "Connected");
    let r = red.ask("call /red/takeoff", 60);
    assert_eq!(
        (&r["success"], &r["message"]),
        (&Value::from(true), &Value::from("a1: ok")),
        "{r}"
    );
    let before = wait_truth_of(1, &net, &a, "Anafi take-off", 5, |t| {
        t["flight"] == "Flying"
    });
    let r = red.ask("action battery?", 40);
    assert!(
        r["response"]["str"]
            .as_str()
            .unwrap_or("")
            .contains("not a Tello"),
        "{r}"
    );
    red.ask("drive 0.3 2", 10);
    std::thread::sleep(Duration::from_secs(3));
    let after = truth_in(&net, &a, "127.0.0.1:9999")[1].clone();
    let moved = f(&after["x_m"]) - f(&before["x_m"]);
    assert!(
        moved > 0.3 && moved < 1.2,
        "the Anafi moved {moved} m: {after}"
    );

    let r = peer.ask("call /all/land", 60);
    assert_eq!(r["success"], true, "{r}");
    wait_truth(&net, &a, "landing", 10, |t| t["flight"] == "Landed");
    wait_truth_of(1, &net, &a, "Anafi landing", 10, |t| {
        t["flight"] == "Landed"
    });
    writeln!(red.stdin, "quit").unwrap();
    writeln!(peer.stdin, "quit").unwrap();

    let mut stdin = run.0.stdin.take().unwrap();
    writeln!(stdin, "quit").unwrap();
    drop(stdin);
    let status = run.0.wait().unwrap();
    assert!(status.success());

    // The recording, read by Foxglove's mcap (+ mcap-ros2-support) and by rosbags.
    let out = Command::new(common::python())
        .arg(common::root().join("tests/peers/mcap_check.py"))
        .arg(&record)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "mcap_check failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let m: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(m["profile"], "ros2");
    let expect = [
        ("/tello1/pose", "geometry_msgs/msg/PoseStamped", 100.0),
        ("/tello1/odom", "nav_msgs/msg/Odometry", 100.0),
        ("/tf", "tf2_msgs/msg/TFMessage", 100.0),
        ("/tello1/battery", "sensor_msgs/msg/BatteryState", 10.0),
        ("/tello1/flight_data", "tello_msgs/msg/FlightData", 50.0),
        (
            "/tello1/link_status",
            "diagnostic_msgs/msg/DiagnosticStatus",
            10.0,
        ),
        ("/tello1/image_raw", "sensor_msgs/msg/Image", 100.0),
        ("/tello1/camera_info", "sensor_msgs/msg/CameraInfo", 100.0),
        ("/tello1/cmd_vel", "geometry_msgs/msg/Twist", 30.0),
        ("/tello1/goal_pose", "geometry_msgs/msg/PoseStamped", 1.0),
        (
            "/tello1/tello_response",
            "tello_msgs/msg/TelloResponse",
            2.0,
        ),
        // The Anafi: its state, and its answer that SDK text is for Tellos.
        ("/red/pose", "geometry_msgs/msg/PoseStamped", 100.0),
        ("/red/odom", "nav_msgs/msg/Odometry", 100.0),
        ("/red/battery", "sensor_msgs/msg/BatteryState", 10.0),
        (
            "/red/link_status",
            "diagnostic_msgs/msg/DiagnosticStatus",
            10.0,
        ),
        ("/red/cmd_vel", "geometry_msgs/msg/Twist", 30.0),
        ("/red/tello_response", "tello_msgs/msg/TelloResponse", 1.0),
        ("/red/image_raw", "sensor_msgs/msg/Image", 30.0),
        ("/red/camera_info", "sensor_msgs/msg/CameraInfo", 30.0),
    ];
    let mut total = 0.0;
    for (topic, schema, least) in expect {
        let t = &m[topic];
        assert_eq!(t["schema"], schema, "{topic}: {t}");
        assert_eq!(
            (&t["schema_encoding"], &t["message_encoding"]),
            (&Value::from("ros2msg"), &Value::from("cdr")),
            "{topic}"
        );
        assert!(f(&t["count"]) >= least, "{topic}: {} messages", t["count"]);
        assert!(
            m["rosbags"][topic].is_string(),
            "rosbags could not decode {topic}: {}",
            m["rosbags"]
        );
        total += f(&t["count"]);
    }
    assert_eq!(
        f(&m["statistics_messages"]),
        total,
        "the summary's count is every message: {m}"
    );
    // Values: what the peer sent and what the simulator reported come back out.
    let goal = &m["/tello1/goal_pose"]["last"]["pose"]["position"];
    assert_eq!(
        (f(&goal["x"]), f(&goal["y"]), f(&goal["z"])),
        (0.2, 0.5, 1.1)
    );
    assert!((f(&m["/tello1/cmd_vel"]["first"]["linear"]["x"]) - 0.3).abs() < 1e-12);
    let last_pose = &m["/tello1/pose"]["last"]["pose"]["position"];
    assert!(
        f(&last_pose["z"]) < 0.1,
        "the last pose is on the ground: {last_pose}"
    );
    let img = &m["/tello1/image_raw"]["first"];
    assert_eq!(
        (
            f(&img["width"]),
            f(&img["height"]),
            f(&img["data"]["bytes"])
        ),
        (480.0, 360.0, 518400.0),
        "{img}"
    );
    assert_eq!(m["/tello1/tello_response"]["last"]["rc"], 2);
    assert!(
        m["/tello1/image_raw"]["qos"]
            .as_str()
            .unwrap()
            .contains("reliability: 2"),
        "sensor data is best effort"
    );
}
