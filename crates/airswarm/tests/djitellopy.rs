//! DJITelloPy 2.5.0 (from PyPI, installed by `scripts/test` into `.venv`) flies the simulator.
//!
//! DJITelloPy binds 0.0.0.0:8889 and 0.0.0.0:8890 itself, so it runs on its own host: the test
//! creates two network namespaces joined by a veth pair, the drones in one and the client in
//! the other, with addresses that exist only inside them, and removes both afterwards. It needs
//! root and iproute2; without them it fails with a message, it never skips.

mod common;

use common::{python, root, start_until, Net, Proc};

/// Two namespaces, `drones` and `client`, on one /24 that exists only between them.
fn drones_and_client(tag: &str, drone_ips: &[&str], client_ip: &str) -> (Net, String, String) {
    let mut net = Net::new(tag);
    let drones = net.host("drones");
    let client = net.host("client");
    let d: Vec<String> = drone_ips.iter().map(|a| format!("{a}/24")).collect();
    let d: Vec<&str> = d.iter().map(String::as_str).collect();
    net.link(&drones, &d, &client, &[&format!("{client_ip}/24")]);
    (net, drones, client)
}

fn start_sim(net: &Net, ns: &str, drones: usize, base: &str, truth: &str) -> Proc {
    let mut c = net.exec(ns);
    c.args([
        env!("CARGO_BIN_EXE_airswarm"),
        "sim",
        "--drones",
        &drones.to_string(),
        "--bind",
        base,
        "--truth",
        truth,
    ]);
    start_until(c, "true poses on")
}

fn run_peer(net: &Net, client: &str, args: &[&str]) -> Vec<serde_json::Value> {
    let script = root().join("tests/peers/djitellopy_flight.py");
    let out = net
        .exec(client)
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
    stdout
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect()
}

#[test]
fn djitellopy_flies_one_simulated_drone() {
    let (net, drones, client) = drones_and_client("s", &["10.233.1.11"], "10.233.1.2");
    let _sim = start_sim(&net, &drones, 1, "10.233.1.11", "10.233.1.11:9999");
    let checks = run_peer(
        &net,
        &client,
        &["single", "10.233.1.11", "10.233.1.11:9999"],
    );
    let names: Vec<&str> = checks.iter().filter_map(|c| c["check"].as_str()).collect();
    assert_eq!(
        names,
        [
            "connect",
            "get_battery",
            "takeoff",
            "move_forward(50)",
            "rotate_clockwise(90)",
            "move_up(30)",
            "get_height",
            "land",
            "motions"
        ]
    );
    assert!(checks.iter().all(|c| c["ok"] != false));
    assert_eq!(checks.last().unwrap()["done"], true);
}

#[test]
fn djitellopy_swarm_flies_three_simulated_drones() {
    let (net, drones, client) = drones_and_client(
        "w",
        &["10.233.2.11", "10.233.2.12", "10.233.2.13"],
        "10.233.2.2",
    );
    let _sim = start_sim(&net, &drones, 3, "10.233.2.11", "10.233.2.11:9999");
    let checks = run_peer(
        &net,
        &client,
        &[
            "swarm",
            "10.233.2.11:9999",
            "10.233.2.11",
            "10.233.2.12",
            "10.233.2.13",
        ],
    );
    assert_eq!(
        checks.iter().filter(|c| c["ok"] == true).count(),
        5,
        "{checks:?}"
    );
    assert_eq!(checks.last().unwrap()["done"], true);
}

#[test]
fn djitellopy_reads_the_simulated_camera() {
    let (net, drones, client) = drones_and_client("v", &["10.233.3.11"], "10.233.3.2");
    let mut c = net.exec(&drones);
    c.args([
        env!("CARGO_BIN_EXE_airswarm"),
        "sim",
        "--drones",
        "1",
        "--bind",
        "10.233.3.11",
        "--video",
        "320x240@15",
    ]);
    let _sim = start_until(c, "drone 1 listening");
    let checks = run_peer(&net, &client, &["video", "10.233.3.11", "320", "240"]);
    let names: Vec<&str> = checks.iter().filter_map(|c| c["check"].as_str()).collect();
    assert_eq!(
        names,
        ["streamon", "frame size", "frame content", "streamoff"],
        "{checks:?}"
    );
    assert_eq!(checks.last().unwrap()["done"], true);
}
