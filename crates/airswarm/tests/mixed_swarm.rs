//! A mixed swarm from one configuration file: `airswarm sim --drones 1 --anafi 1` stands for a
//! Tello and a Parrot Anafi, and `airswarm run` flies both from that file through the same
//! mission (take off, go to a point, a letter each, land) on the simulator's truth, while its
//! dashboard shows both drones with their family. The simulator's truth checks each step.
//! All traffic stays on loopback.

mod common;

use common::{start_until, Proc};
use std::io::{BufRead, BufReader, Read, Write};
use std::net::TcpStream;
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

const BASE: &str = "127.0.84";

fn truth() -> Vec<serde_json::Value> {
    let s = std::net::UdpSocket::bind((format!("{BASE}.200").as_str(), 0)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(2))).unwrap();
    s.send_to(b"truth?", format!("{BASE}.200:9999")).unwrap();
    let mut buf = vec![0u8; 65536];
    let n = s.recv(&mut buf).unwrap();
    serde_json::from_slice(&buf[..n]).unwrap()
}

/// The dashboard's state, as a script on this machine reads it.
fn dashboard_state(port: u16) -> serde_json::Value {
    let mut s = TcpStream::connect((format!("{BASE}.100").as_str(), port)).unwrap();
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    write!(
        s,
        "GET /api/state HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n\r\n"
    )
    .unwrap();
    let mut resp = String::new();
    s.read_to_string(&mut resp).unwrap();
    let body = resp.split_once("\r\n\r\n").map_or("", |(_, b)| b);
    serde_json::from_str(body).unwrap_or_else(|e| panic!("{e}: {resp}"))
}

fn wait_for(lines: &Mutex<Vec<String>>, prefix: &str, within: Duration) {
    let deadline = Instant::now() + within;
    while Instant::now() < deadline {
        if lines.lock().unwrap().iter().any(|l| l.starts_with(prefix)) {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    panic!(
        "no {prefix:?} from airswarm run: {:?}",
        lines.lock().unwrap()
    );
}

#[test]
fn one_config_flies_a_tello_and_an_anafi_through_run_and_its_dashboard() {
    let bin = env!("CARGO_BIN_EXE_airswarm");
    let mut sim = Command::new(bin);
    sim.args(["sim", "--drones", "1", "--anafi", "1", "--seed", "3"])
        .args(["--bind", &format!("{BASE}.1")])
        .args(["--truth", &format!("{BASE}.200:9999")]);
    let _sim = start_until(sim, "true poses");

    let dir = common::root().join("target/test-artifacts/mixed");
    std::fs::create_dir_all(&dir).unwrap();
    let config = dir.join("mixed.toml");
    std::fs::write(
        &config,
        format!(
            "[station]\nbind = \"{BASE}.100\"\ncommand_port = 8889\n\n\
             [[drone]]\nid = \"t1\"\naddress = \"{BASE}.1\"\n\n\
             [[drone]]\nid = \"a1\"\nkind = \"anafi\"\nname = \"red\"\naddress = \"{BASE}.2\"\n"
        ),
    )
    .unwrap();
    // The Anafi spawned 1 m to the Tello's left; each flies one letter in front of where it
    // holds, after a `goto`.
    let mission = dir.join("mission.txt");
    std::fs::write(
        &mission,
        "takeoff all\ngoto a1 0.4 1.2 1.3\ngoto t1 0.3 -0.2 1.1\nwait 1\n\
         letter all NT\nstart all\nstatus\nland all\n",
    )
    .unwrap();
    let port = 18084;
    let mut run = Command::new(bin);
    run.args(["run", "--config"])
        .arg(&config)
        .args(["--truth", &format!("{BASE}.200:9999")])
        .args(["--listen", &format!("{BASE}.100:{port}")])
        .arg("--mission")
        .arg(&mission)
        .stdout(Stdio::piped());
    let mut child = run.spawn().unwrap();
    let out = child.stdout.take().unwrap();
    let mut run = Proc(child);
    let lines = Arc::new(Mutex::new(Vec::<String>::new()));
    {
        let lines = lines.clone();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                lines.lock().unwrap().push(l);
            }
        });
    }

    wait_for(&lines, "a1: at", Duration::from_secs(60));
    let t = truth();
    let a1 = t
        .iter()
        .find(|d| d["address"] == format!("{BASE}.2:44444"))
        .unwrap();
    let at = [&a1["x_m"], &a1["y_m"], &a1["z_m"]].map(|v| v.as_f64().unwrap());
    let off = ((at[0] - 0.4).powi(2) + (at[1] - 1.2).powi(2) + (at[2] - 1.3).powi(2)).sqrt();
    assert!(off < 0.08, "the Anafi is at {at:?}");
    // The dashboard lists both, with their family, in the file's order, both under control.
    let state = dashboard_state(port);
    let drones = state["drones"].as_array().unwrap();
    let seen: Vec<(&str, &str, &str)> = drones
        .iter()
        .map(|d| {
            (
                d["id"].as_str().unwrap(),
                d["family"].as_str().unwrap(),
                d["link"].as_str().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        seen,
        [("t1", "tello", "connected"), ("a1", "anafi", "connected")]
    );
    assert!(drones[1]["battery_pct"].as_i64().unwrap() > 10, "{state}");
    assert_ne!(drones[1]["mode"], "off", "{state}");

    let deadline = Instant::now() + Duration::from_secs(120);
    let status = loop {
        if let Some(s) = run.0.try_wait().unwrap() {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "airswarm run did not finish: {:?}",
            lines.lock().unwrap()
        );
        std::thread::sleep(Duration::from_millis(100));
    };
    std::thread::sleep(Duration::from_millis(200));
    let lines = lines.lock().unwrap().clone();
    assert!(status.success(), "{lines:?}");
    for want in [
        "t1: letter N uploaded",
        "a1: letter T uploaded",
        "trajectories ended",
    ] {
        assert!(
            lines.iter().any(|l| l.starts_with(want)),
            "{want}: {lines:?}"
        );
    }
    assert!(
        lines.iter().any(|l| l.starts_with("a1: Connected battery")),
        "{lines:?}"
    );
    assert!(!lines.iter().any(|l| l.contains("FAILED")), "{lines:?}");
    // Each took off once and landed once, and is on the ground.
    for d in truth() {
        assert_eq!(d["flight"], "Landed", "{d}");
        let motions: Vec<&str> = d["motions"]
            .as_array()
            .unwrap()
            .iter()
            .map(|m| m.as_str().unwrap())
            .collect();
        assert_eq!(motions.len(), 2, "{d}");
        assert_eq!(motions[0], "takeoff", "{d}");
    }
}
