//! `docs/first-flight.md` as a user follows it: every file it shows is written, and every `$`
//! command it shows is run as written, against simulated drones at the real drones' addresses.
//! Each part of the guide (an HTML comment `<!-- first-flight: rig NAME -->`) runs in its own
//! network namespaces, so nothing is rewritten and nothing leaves them:
//!
//! - `tello`: the station at 192.168.10.2, one simulated Tello at 192.168.10.1 with its camera;
//! - `anafi`: the station at 192.168.42.2, one simulated Anafi at 192.168.42.1;
//! - `bridged`: the station at 10.0.0.2 on a switch with two Raspberry Pis (10.0.0.11 and .12),
//!   each Pi on the Wi-Fi of its own simulated Tello, both 192.168.10.1.
//!
//! A command line `$ CMD` runs on the station, `pi1$ CMD` on that Pi; a trailing `&` leaves it
//! running until its part ends.

mod common;

use common::{start_until, truth_in, Net, Proc};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// What the guide holds, in its order.
#[derive(Debug)]
enum Step {
    /// A file the guide shows, by the name on its block's first line.
    File { name: String, text: String },
    /// A command line, the host it runs on, and whether it stays running.
    Run {
        host: String,
        line: String,
        background: bool,
    },
}

/// The guide's parts, by rig, with their steps.
fn parse(guide: &str) -> Vec<(String, Vec<Step>)> {
    let mut parts: Vec<(String, Vec<Step>)> = vec![(String::new(), Vec::new())];
    let mut lines = guide.lines();
    while let Some(l) = lines.next() {
        if let Some(rig) = l
            .trim()
            .strip_prefix("<!-- first-flight: rig ")
            .and_then(|r| r.strip_suffix("-->"))
        {
            parts.push((rig.trim().to_string(), Vec::new()));
            continue;
        }
        let Some(lang) = l.strip_prefix("```").filter(|s| !s.is_empty()) else {
            continue;
        };
        let block: Vec<&str> = lines.by_ref().take_while(|l| *l != "```").collect();
        let steps = &mut parts.last_mut().expect("a part").1;
        if lang == "console" {
            for l in &block {
                let Some((host, cmd)) = l.split_once("$ ") else {
                    continue; // output shown in the guide
                };
                let (line, background) = match cmd.trim().strip_suffix(" &") {
                    Some(c) => (c.to_string(), true),
                    None => (cmd.trim().to_string(), false),
                };
                steps.push(Step::Run {
                    host: if host.is_empty() { "station" } else { host }.to_string(),
                    line,
                    background,
                });
            }
        } else if let Some(name) = block.first().and_then(|f| f.strip_prefix("# ")) {
            let name = name.split_whitespace().next().unwrap_or("").to_string();
            steps.push(Step::File {
                name,
                text: block.join("\n") + "\n",
            });
        }
    }
    parts
}

/// A rig's namespaces and what runs in them.
struct Rig {
    net: Net,
    /// Host name in the guide (`station`, `pi1`) to namespace.
    hosts: Vec<(String, String)>,
    /// Simulator namespaces, with their truth endpoint inside.
    drones: Vec<String>,
    procs: Vec<Proc>,
}

const TRUTH: &str = "127.0.0.1:9999";

fn simulator(net: &Net, ns: &str, args: &[&str]) -> Proc {
    let mut sim = net.exec(ns);
    sim.arg(env!("CARGO_BIN_EXE_airswarm"))
        .arg("sim")
        .args(args)
        .args(["--truth", TRUTH]);
    start_until(sim, "true poses on")
}

fn rig(name: &str) -> Rig {
    let mut net = Net::new(&format!("ff{}", &name[..1]));
    let mut hosts = Vec::new();
    let mut drones = Vec::new();
    let mut procs = Vec::new();
    match name {
        // The station and one drone at its real address, on one link.
        "tello" | "anafi" => {
            let (st, dr) = (net.host("st"), net.host("dr"));
            let (station, drone, sim): (_, _, &[&str]) = if name == "tello" {
                // The Tello's own camera is 960x720@30; a smaller stream keeps the debug
                // build's relocalization at the drone's pace on a 2-core machine.
                let sim = &[
                    "--drones",
                    "1",
                    "--bind",
                    "192.168.10.1",
                    "--video",
                    "480x360@15",
                ];
                ("192.168.10.2/24", "192.168.10.1/24", sim)
            } else {
                let sim = &["--drones", "0", "--anafi", "1", "--bind", "192.168.42.1"];
                ("192.168.42.2/24", "192.168.42.1/24", sim)
            };
            net.link(&st, &[station], &dr, &[drone]);
            procs.push(simulator(&net, &dr, sim));
            hosts.push(("station".into(), st));
            drones.push(dr);
        }
        "bridged" => {
            // The lab's network is a switch (a Linux bridge in its own namespace).
            let (lan, st) = (net.host("lan"), net.host("st"));
            net.link(&lan, &[], &st, &["10.0.0.2/24"]);
            hosts.push(("station".into(), st));
            for k in 1..=2 {
                let (pi, dr) = (net.host(&format!("pi{k}")), net.host(&format!("dr{k}")));
                net.link(&lan, &[], &pi, &[&format!("10.0.0.{}/24", 10 + k)]);
                net.link(&pi, &["192.168.10.2/24"], &dr, &["192.168.10.1/24"]);
                procs.push(simulator(
                    &net,
                    &dr,
                    &[
                        "--drones",
                        "1",
                        "--bind",
                        "192.168.10.1",
                        "--seed",
                        &k.to_string(),
                    ],
                ));
                hosts.push((format!("pi{k}"), pi));
                drones.push(dr);
            }
            common::ip(&["-n", &lan, "link", "add", "br0", "type", "bridge"]);
            let out = Command::new("ip")
                .args(["-n", &lan, "-o", "link", "show", "type", "veth"])
                .output()
                .expect("ip link show");
            for l in String::from_utf8_lossy(&out.stdout).lines() {
                // "7: vaX@if6: <...>"
                let dev = l.split(':').nth(1).unwrap_or("").trim();
                let dev = dev.split('@').next().unwrap_or(dev);
                common::ip(&["-n", &lan, "link", "set", dev, "master", "br0"]);
            }
            common::ip(&["-n", &lan, "link", "set", "br0", "up"]);
        }
        other => panic!("docs/first-flight.md names an unknown rig {other:?}"),
    }
    Rig {
        net,
        hosts,
        drones,
        procs,
    }
}

impl Rig {
    fn command(&self, host: &str, line: &str, dir: &Path) -> Command {
        let ns = &self
            .hosts
            .iter()
            .find(|(h, _)| h == host)
            .unwrap_or_else(|| panic!("the guide runs {line:?} on {host:?}, which this rig lacks"))
            .1;
        assert!(
            !line.contains(['"', '\'', '|', ';', '>']),
            "{line:?}: the test runs plain words"
        );
        let mut words = line.split_whitespace();
        assert_eq!(words.next(), Some("airswarm"), "{line:?}");
        let mut c = self.net.exec(ns);
        c.arg(env!("CARGO_BIN_EXE_airswarm"))
            .args(words)
            .current_dir(dir);
        c
    }

    fn truth(&self, k: usize) -> serde_json::Value {
        truth_in(&self.net, &self.drones[k], TRUTH)[0].clone()
    }
}

/// Runs one command to its end (at most 5 minutes); its standard output.
fn finish(mut c: Command, line: &str) -> String {
    let mut child = c
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("start airswarm");
    // Both pipes drained by threads, so that a chatty command never blocks on a full pipe.
    fn drain(mut r: impl std::io::Read + Send + 'static) -> std::thread::JoinHandle<String> {
        std::thread::spawn(move || {
            let mut s = String::new();
            let _ = r.read_to_string(&mut s);
            s
        })
    }
    let o = drain(child.stdout.take().expect("stdout"));
    let e = drain(child.stderr.take().expect("stderr"));
    let deadline = Instant::now() + Duration::from_secs(300);
    let status = loop {
        if let Some(s) = child.try_wait().expect("wait") {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("{line:?} ran for over 5 minutes");
        }
        std::thread::sleep(Duration::from_millis(100));
    };
    let (o, e) = (o.join().unwrap(), e.join().unwrap());
    println!("$ {line}\n{o}{e}");
    assert!(status.success(), "{line:?} failed ({status}):\n{o}\n{e}");
    o
}

#[test]
fn every_command_of_the_first_flight_guide_works_on_simulated_drones() {
    let root = common::root();
    let guide = std::fs::read_to_string(root.join("docs/first-flight.md")).unwrap();
    let parts = parse(&guide);
    assert!(
        !parts[0].1.iter().any(|s| matches!(s, Step::Run { .. })),
        "commands before the first rig marker: {:?}",
        parts[0].1
    );
    let dir: PathBuf = common::scratch("first-flight");
    std::fs::create_dir_all(&dir).unwrap();
    let mut ran = Vec::new();
    for (name, steps) in parts.iter().skip(1) {
        let mut rig = rig(name);
        let mut outputs = Vec::new();
        for step in steps {
            match step {
                Step::File { name, text } => std::fs::write(dir.join(name), text).unwrap(),
                Step::Run {
                    host,
                    line,
                    background,
                } => {
                    let c = rig.command(host, line, &dir);
                    if *background {
                        // A service (the bridge) says where it listens once it is up.
                        let word = line.split_whitespace().nth(1).unwrap_or("");
                        rig.procs.push(start_until(c, &format!("{word}:")));
                    } else {
                        outputs.push((line.clone(), finish(c, line)));
                    }
                    ran.push(line.clone());
                }
            }
        }
        check(name, &rig, &outputs);
    }
    println!("{} commands of the guide ran", ran.len());
    assert!(ran.len() >= 15, "{ran:?}");
}

/// What the simulator says happened, part by part.
fn check(name: &str, rig: &Rig, outputs: &[(String, String)]) {
    let out = |prefix: &str| {
        outputs
            .iter()
            .filter(|(l, _)| l.starts_with(prefix))
            .map(|(_, o)| o.as_str())
            .collect::<Vec<_>>()
    };
    let motions = |t: &serde_json::Value| -> Vec<String> {
        t["motions"]
            .as_array()
            .map(|m| {
                m.iter()
                    .filter_map(|v| v.as_str().map(String::from))
                    .collect()
            })
            .unwrap_or_default()
    };
    match name {
        "tello" => {
            let t = rig.truth(0);
            assert_eq!(t["flight"], "Landed", "{t}");
            let m = motions(&t);
            // The SDK mission's motions, each once, then the take-offs of the two runs.
            for want in ["up 30", "cw 180", "ccw 180"] {
                assert_eq!(m.iter().filter(|x| *x == want).count(), 1, "{m:?}");
            }
            assert_eq!(m.iter().filter(|x| *x == "takeoff").count(), 3, "{m:?}");
            let battery = out("airswarm drone --config my-tello.toml t1 battery?");
            assert!(battery[0].trim().parse::<u32>().is_ok(), "{battery:?}");
            // On vision: most pictures relocalized, and the letter flown to its end.
            let vision = out("airswarm run --config my-tello.toml --video --map")[0];
            let line = vision
                .lines()
                .find(|l| l.starts_with("t1: relocalized"))
                .unwrap_or_else(|| panic!("{vision}"));
            let w: Vec<&str> = line.split_whitespace().collect();
            let (ok, n): (f64, f64) = (w[2].parse().unwrap(), w[4].parse().unwrap());
            assert!(n > 100.0 && ok / n >= 0.7, "{line}");
            assert!(!vision.contains("FAILED"), "{vision}");
        }
        "anafi" => {
            let t = rig.truth(0);
            assert_eq!(t["flight"], "Landed", "{t}");
            let run = out("airswarm run --config my-anafi.toml")[0];
            assert!(run.contains("a1: Connected battery"), "{run}");
            assert!(!run.contains("FAILED"), "{run}");
        }
        "bridged" => {
            let run = out("airswarm run --config swarm.toml")[0];
            assert!(!run.contains("FAILED"), "{run}");
            for k in 0..2 {
                let t = rig.truth(k);
                assert_eq!(t["flight"], "Landed", "{t}");
                assert_eq!(motions(&t), ["takeoff", "land"], "{t}");
                assert!(
                    run.contains(&format!("t{}: Connected battery", k + 1)),
                    "{run}"
                );
            }
        }
        _ => unreachable!(),
    }
}
