//! The fixed-IP problem for real: three simulated Tellos that are all 192.168.10.1, each in its
//! own network namespace behind its own bridge namespace, and a station namespace that reaches
//! them only through the bridges (`airswarm bridge`). Our driver and DJITelloPy both fly all three.
//!
//!   station 10.77.k.1 --veth-- 10.77.k.2 bridge k 192.168.10.2 --veth-- 192.168.10.1 drone k

mod common;

use common::{python, root, start_until, truth_in, Net, Proc};

struct Rig {
    net: Net,
    station: String,
    drones: Vec<String>,
    _procs: Vec<Proc>,
    dir: std::path::PathBuf,
}

fn rig(tag: &str, faults: &str) -> Rig {
    let mut net = Net::new(tag);
    let station = net.host("st");
    let dir = common::scratch(&format!("bridged-{tag}"));
    std::fs::create_dir_all(&dir).unwrap();
    let mut procs = Vec::new();
    let mut drones = Vec::new();
    for k in 1..=3 {
        let b = net.host(&format!("b{k}"));
        let d = net.host(&format!("d{k}"));
        net.link(
            &station,
            &[&format!("10.77.{k}.1/24")],
            &b,
            &[&format!("10.77.{k}.2/24")],
        );
        net.link(&b, &["192.168.10.2/24"], &d, &["192.168.10.1/24"]);
        let mut sim = net.exec(&d);
        sim.args([
            env!("CARGO_BIN_EXE_airswarm"),
            "sim",
            "--drones",
            "1",
            "--bind",
            "192.168.10.1",
            "--truth",
            "127.0.0.1:9999",
            "--seed",
            &k.to_string(),
        ]);
        procs.push(start_until(sim, "true poses on"));
        let cfg = dir.join(format!("bridge{k}.toml"));
        std::fs::write(
            &cfg,
            format!("[drone]\naddress = \"192.168.10.1\"\nbind = \"192.168.10.2\"\n[station]\nbind = \"10.77.{k}.2\"\npeer = \"10.77.{k}.1\"\n{faults}"),
        )
        .unwrap();
        let mut bridge = net.exec(&b);
        bridge
            .args([env!("CARGO_BIN_EXE_airswarm"), "bridge", "--config"])
            .arg(&cfg);
        procs.push(start_until(bridge, "bridge:"));
        drones.push(d);
    }
    let swarm = (1..=3)
        .map(|k| format!("[[drone]]\nid = \"d{k}\"\naddress = \"10.77.{k}.2\"\n"))
        .collect::<String>();
    std::fs::write(
        dir.join("swarm.toml"),
        format!("[station]\nbind = \"0.0.0.0\"\n{swarm}"),
    )
    .unwrap();
    Rig {
        net,
        station,
        drones,
        _procs: procs,
        dir,
    }
}

fn motions(r: &Rig, k: usize) -> Vec<String> {
    let t = truth_in(&r.net, &r.drones[k], "127.0.0.1:9999");
    t[0]["motions"]
        .as_array()
        .unwrap()
        .iter()
        .map(|m| m.as_str().unwrap().to_string())
        .collect()
}

#[test]
fn three_drones_with_one_ip_fly_through_their_bridges() {
    let r = rig("br", "");
    std::fs::write(
        r.dir.join("mission.toml"),
        "[all]\ncommands = [\"battery?\", \"takeoff\", \"forward 50\", \"land\"]\n",
    )
    .unwrap();
    let out = r
        .net
        .exec(&r.station)
        .args([env!("CARGO_BIN_EXE_airswarm"), "mission", "--config"])
        .arg(r.dir.join("swarm.toml"))
        .arg(r.dir.join("mission.toml"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "our driver through the bridges:\n{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for k in 0..3 {
        let t = truth_in(&r.net, &r.drones[k], "127.0.0.1:9999");
        assert!(
            (t[0]["x_m"].as_f64().unwrap() - 0.5).abs() < 0.01,
            "drone {k}: {t}"
        );
        assert_eq!(motions(&r, k), ["takeoff", "forward 50", "land"]);
    }
    // DJITelloPy, from the same station, through the same bridges.
    let out = r
        .net
        .exec(&r.station)
        .arg(python())
        .arg(root().join("tests/peers/djitellopy_flight.py"))
        .args(["swarm", "-", "10.77.1.2", "10.77.2.2", "10.77.3.2"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "DJITelloPy through the bridges:\n{}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    for k in 0..3 {
        assert_eq!(
            motions(&r, k),
            [
                "takeoff",
                "forward 50",
                "land",
                "takeoff",
                "forward 40",
                "land"
            ],
            "drone {k}"
        );
    }
    // Each bridge counted what it relayed, and answers its station.
    let code = "import socket,sys\ns=socket.socket(socket.AF_INET,socket.SOCK_DGRAM)\ns.settimeout(2)\ns.sendto(b'transits 20',('10.77.2.2',8899))\nsys.stdout.write(s.recv(1<<20).decode())";
    let out = r
        .net
        .exec(&r.station)
        .args(["python3", "-c", code])
        .output()
        .unwrap();
    let stats: serde_json::Value = serde_json::from_slice(&out.stdout).expect("bridge stats JSON");
    assert!(
        stats["commands"]["forwarded"].as_u64().unwrap() >= 8,
        "{stats}"
    );
    assert!(stats["state"]["forwarded"].as_u64().unwrap() > 50);
    assert_eq!(stats["commands"]["rejected"], 0);
    assert!(stats["transits"].as_array().unwrap().len() >= 8);
}
