//! Relocalization on worker hosts (issue 39): the station (`airswarm demo --vision --workers
//! ros`, six simulated Tellos at 480x360@15) and two `airswarm worker` processes, each host a
//! network namespace on one veth bridge, DDS discovering across it. The workers take the map
//! the station publishes; one is killed mid-flight, and its drones must keep their poses.

mod common;

use serde_json::Value;
use std::io::{BufRead, BufReader};
use std::process::Stdio;
use std::time::{Duration, Instant};

#[test]
fn a_killed_worker_s_drones_fly_on_with_the_other() {
    let mut net = common::Net::new("wk");
    let (st, a, b) = (net.host("st"), net.host("w1"), net.host("w2"));
    let ifs = net.switch(&[
        (&st, "10.78.0.1/24"),
        (&a, "10.78.0.2/24"),
        (&b, "10.78.0.3/24"),
    ]);
    let dir = testdata::scratch("workers");
    std::fs::create_dir_all(&dir).unwrap();
    let worker = |ns: &str, name: &str, interface: &str| {
        let log = std::fs::File::create(dir.join(format!("{name}.log"))).unwrap();
        let mut c = net.exec(ns);
        c.arg(env!("CARGO_BIN_EXE_airswarm"))
            .args(["worker", "--name", name, "--threads", "1"])
            .args(["--workers-domain", "3", "--workers-interface", interface])
            .stdout(log)
            .stderr(Stdio::inherit());
        common::Proc(c.spawn().expect("a worker"))
    };
    let mut w1 = worker(&a, "w1", &ifs[1]);
    let _w2 = worker(&b, "w2", &ifs[2]);
    let report = dir.join("report");
    let mut demo = net.exec(&st);
    demo.arg(env!("CARGO_BIN_EXE_airswarm"))
        .args(["demo", "--vision", "--drones", "6", "--letters", "NTUNTU"])
        .args(["--video", "480x360@15", "--no-dashboard", "--seed", "3"])
        .args(["--workers", "ros", "--workers-domain", "3"])
        .args(["--workers-interface", &ifs[0], "--report"])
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
    let mut flying = None;
    while Instant::now() < deadline {
        match rx.recv_timeout(Duration::from_secs(1)) {
            Ok(l) if l.starts_with("flying the letters") => {
                flying = Some(Instant::now());
                break;
            }
            Ok(_) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(_) => break,
        }
    }
    assert!(flying.is_some(), "the drones never started their letters");
    std::thread::sleep(Duration::from_secs(8));
    w1.0.kill().expect("killing w1");
    let killed = Instant::now();
    println!("w1 killed");
    let status = demo.0.wait().expect("the demo ends");
    let mut err = String::new();
    if let Some(mut e) = demo.0.stderr.take() {
        let _ = std::io::Read::read_to_string(&mut e, &mut err);
    }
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
        "w1 lost at {:.2} s of the station's clock; its drones {} reassigned {:.2} s after DDS said so, their first poses from w2 {:.2} s after; the longest any drone went without a pose: {worst:.2} s; {:.1} s from the kill to the demo's end",
        loss["at_s"].as_f64().unwrap_or(0.0),
        loss["drones"],
        loss["reassigned_s"].as_f64().unwrap_or(-1.0),
        loss["first_pose_s"].as_f64().unwrap_or(-1.0),
        killed.elapsed().as_secs_f64(),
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
