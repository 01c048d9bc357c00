//! DJITelloPy 2.5.0 (from PyPI, installed by `scripts/test` into `.venv`) flies the simulator.
//!
//! DJITelloPy binds 0.0.0.0:8889 and 0.0.0.0:8890 itself, so it runs on its own host: the test
//! creates two network namespaces joined by a veth pair, the drones in one and the client in
//! the other, with addresses that exist only inside them, and removes both afterwards. It needs
//! root and iproute2; without them it fails with a message, it never skips.

use std::io::{BufRead, BufReader};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn python() -> PathBuf {
    let py = std::env::var_os("AIRSWARM_PEER_PYTHON").map(PathBuf::from).unwrap_or_else(|| root().join(".venv/bin/python"));
    assert!(
        py.exists(),
        "{} not found: run scripts/test (it installs DJITelloPy into .venv) or set AIRSWARM_PEER_PYTHON",
        py.display()
    );
    py
}

fn ip(args: &[&str]) {
    let out = Command::new("ip").args(args).output().expect("iproute2's `ip` must be installed");
    assert!(
        out.status.success(),
        "`ip {}` failed (network namespaces need root): {}",
        args.join(" "),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Two namespaces, `drones` and `client`, on one /24 that exists only between them.
struct Net {
    drones: String,
    client: String,
}

impl Net {
    fn new(tag: &str, drone_ips: &[&str], client_ip: &str) -> Net {
        let id = std::process::id() % 100_000;
        let net = Net { drones: format!("asd-{tag}-{id}"), client: format!("asc-{tag}-{id}") };
        let (vd, vc) = (format!("vd{tag}{id}"), format!("vc{tag}{id}"));
        ip(&["netns", "add", &net.drones]);
        ip(&["netns", "add", &net.client]);
        ip(&["link", "add", &vd, "type", "veth", "peer", "name", &vc]);
        ip(&["link", "set", &vd, "netns", &net.drones]);
        ip(&["link", "set", &vc, "netns", &net.client]);
        for a in drone_ips {
            ip(&["-n", &net.drones, "addr", "add", &format!("{a}/24"), "dev", &vd]);
        }
        ip(&["-n", &net.client, "addr", "add", &format!("{client_ip}/24"), "dev", &vc]);
        for (ns, dev) in [(&net.drones, &vd), (&net.client, &vc)] {
            ip(&["-n", ns, "link", "set", "lo", "up"]);
            ip(&["-n", ns, "link", "set", dev, "up"]);
        }
        net
    }

    fn exec(&self, ns: &str) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns]);
        c
    }
}

impl Drop for Net {
    fn drop(&mut self) {
        // Deleting a namespace removes its end of the veth, and with it the pair.
        let _ = Command::new("ip").args(["netns", "del", &self.drones]).status();
        let _ = Command::new("ip").args(["netns", "del", &self.client]).status();
    }
}

struct Sim(Child);

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn start_sim(net: &Net, drones: usize, base: &str, truth: &str) -> Sim {
    let mut child = net
        .exec(&net.drones)
        .args([env!("CARGO_BIN_EXE_airswarm"), "sim", "--drones", &drones.to_string(), "--bind", base, "--truth", truth])
        .stdout(Stdio::piped())
        .spawn()
        .expect("start airswarm sim");
    let out = child.stdout.take().expect("sim stdout");
    let mut lines = BufReader::new(out).lines();
    let deadline = Instant::now() + Duration::from_secs(10);
    while Instant::now() < deadline {
        match lines.next() {
            Some(Ok(l)) if l.starts_with("true poses on") => return Sim(child),
            Some(Ok(_)) => {}
            _ => break,
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    panic!("the simulator did not start in the namespace");
}

fn run_peer(net: &Net, args: &[&str]) -> Vec<serde_json::Value> {
    let script = root().join("tests/peers/djitellopy_flight.py");
    let out = net
        .exec(&net.client)
        .arg(python())
        .arg(script)
        .args(args)
        .output()
        .expect("run the DJITelloPy peer");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "DJITelloPy flight failed:\n{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    stdout.lines().filter_map(|l| serde_json::from_str(l).ok()).collect()
}

#[test]
fn djitellopy_flies_one_simulated_drone() {
    let net = Net::new("s", &["10.233.1.11"], "10.233.1.2");
    let _sim = start_sim(&net, 1, "10.233.1.11", "10.233.1.11:9999");
    let checks = run_peer(&net, &["single", "10.233.1.11", "10.233.1.11:9999"]);
    let names: Vec<&str> = checks.iter().filter_map(|c| c["check"].as_str()).collect();
    assert_eq!(
        names,
        ["connect", "get_battery", "takeoff", "move_forward(50)", "rotate_clockwise(90)", "move_up(30)", "get_height", "land", "motions"]
    );
    assert!(checks.iter().all(|c| c["ok"] != false));
    assert_eq!(checks.last().unwrap()["done"], true);
}

#[test]
fn djitellopy_swarm_flies_three_simulated_drones() {
    let net = Net::new("w", &["10.233.2.11", "10.233.2.12", "10.233.2.13"], "10.233.2.2");
    let _sim = start_sim(&net, 3, "10.233.2.11", "10.233.2.11:9999");
    let checks = run_peer(&net, &["swarm", "10.233.2.11:9999", "10.233.2.11", "10.233.2.12", "10.233.2.13"]);
    assert_eq!(checks.iter().filter(|c| c["ok"] == true).count(), 5, "{checks:?}");
    assert_eq!(checks.last().unwrap()["done"], true);
}
