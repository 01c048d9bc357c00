//! ROS 2 on the real wire protocol: Cyclone DDS (the `cyclonedds` package from PyPI, a DDS
//! implementation nobody here wrote) joins as a foreign ROS 2 participant from another network
//! namespace, reads a simulated drone's battery and pose, and drives it with `cmd_vel`; the
//! simulator's true pose says it moved. Discovery stays inside the two namespaces the test
//! creates (multicast routed onto their veth link).

mod common;

use common::{start_reading, truth_in, Net};
use std::io::Write;
use std::process::{Command, Stdio};

fn multicast_on_veth(net: &Net, ns: &str) {
    let out = Command::new("ip").args(["-n", ns, "-o", "link", "show", "type", "veth"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    let dev = text.split(':').nth(1).map(|d| d.trim().split('@').next().unwrap_or("").to_string()).expect("a veth device");
    common::ip(&["-n", ns, "route", "add", "224.0.0.0/4", "dev", &dev]);
    let _ = net;
}

#[test]
fn cyclone_dds_reads_battery_and_pose_and_drives_with_cmd_vel() {
    let mut net = Net::new("r2");
    let a = net.host("a");
    let b = net.host("b");
    net.link(&a, &["10.233.66.1/24"], &b, &["10.233.66.2/24"]);
    multicast_on_veth(&net, &a);
    multicast_on_veth(&net, &b);

    let bin = env!("CARGO_BIN_EXE_airswarm");
    let mut sim = net.exec(&a);
    sim.args([bin, "sim", "--drones", "1", "--truth", "127.0.0.1:9999"]);
    let _sim = common::start_until(sim, "drone 1 listening");

    let dir = common::root().join("target/test-artifacts/ros2");
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("tello1.toml");
    std::fs::write(&config, "[station]\nbind = \"127.0.0.1\"\ncommand_port = 8889\n\n[[drone]]\nid = \"d1\"\nname = \"tello1\"\naddress = \"127.0.1.1\"\nsdk = \"2.0\"\n").unwrap();
    let mut run = net.exec(&a);
    run.arg(bin).args(["run", "--no-dashboard", "--ros", "--truth", "127.0.0.1:9999", "--config"]).arg(&config).stdin(Stdio::piped());
    let (mut run, seen) = start_reading(run, "ROS 2 on domain 0: /tello1");
    assert!(seen.iter().any(|l| l.contains("/tello1")), "{seen:?}");
    let mut stdin = run.0.stdin.take().unwrap();
    writeln!(stdin, "takeoff d1").unwrap();
    // A Tello's take-off (spin-up, climb, settle) takes several seconds.
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
    let before = loop {
        let t = truth_in(&net, &a, "127.0.0.1:9999")[0].clone();
        if t["flight"] == "Flying" || std::time::Instant::now() > deadline {
            break t;
        }
        std::thread::sleep(std::time::Duration::from_millis(200));
    };
    assert_eq!(before["flight"], "Flying", "{before}");

    let out = net.exec(&b).arg(common::python()).arg(common::root().join("tests/peers/ros2_peer.py")).args(["tello1", "20", "0.3", "2"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "peer failed: {text}\n{}", String::from_utf8_lossy(&out.stderr));
    let seen: serde_json::Value = serde_json::from_str(text.trim()).unwrap_or_else(|e| panic!("{e}: {text}"));

    let battery = seen["battery"].as_array().unwrap();
    assert!(!battery.is_empty(), "no battery message: {seen}");
    let truth_pct = before["battery_pct"].as_f64().unwrap() / 100.0;
    for m in battery {
        let p = m["percentage"].as_f64().unwrap();
        assert!((p - truth_pct).abs() < 0.03, "battery {p} vs the simulator's {truth_pct}");
        assert_eq!(m["present"], true);
        assert_eq!(m["technology"], 3);
    }
    let poses = seen["pose"].as_array().unwrap();
    assert!(poses.len() >= 20, "{} poses", poses.len());
    for p in poses {
        assert_eq!(p["frame_id"], "world");
        assert!((p["x"].as_f64().unwrap() - before["x_m"].as_f64().unwrap()).abs() < 0.05, "{p} vs {before}");
        assert!((p["z"].as_f64().unwrap() - 0.8).abs() < 0.05, "{p}");
        assert!((p["qw"].as_f64().unwrap() - 1.0).abs() < 1e-6);
    }
    let mut lat: Vec<f64> = seen["pose_latency_ms"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    lat.sort_by(f64::total_cmp);
    println!("pose age at the peer (measurement to receipt): median {:.1} ms, max {:.1} ms", lat[lat.len() / 2], lat[lat.len() - 1]);

    // Two seconds at 0.3 m/s forward (body x = world x at yaw 0), then a stop.
    std::thread::sleep(std::time::Duration::from_secs(2));
    let after = truth_in(&net, &a, "127.0.0.1:9999")[0].clone();
    let moved = after["x_m"].as_f64().unwrap() - before["x_m"].as_f64().unwrap();
    assert!(moved > 0.3 && moved < 1.2, "moved {moved} m: {after}");
    assert!(after["y_m"].as_f64().unwrap().abs() < 0.1, "{after}");
    let v = after["velocity_m_s"][0].as_f64().unwrap();
    assert!(v.abs() < 0.05, "still moving at {v} m/s after the stop: {after}");
    writeln!(stdin, "land d1").unwrap();
    writeln!(stdin, "quit").unwrap();
    drop(stdin);
    let _ = run.0.wait();
}
