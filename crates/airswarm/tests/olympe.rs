//! Parrot's own Olympe 8.5.0 (PyPI) flies a simulated Anafi over loopback: discovery, handshake
//! and frames by Parrot's native ARSDK, then take-off to a hover, its settings (max tilt, vertical
//! and rotation speed) set and answered, `moveBy` one metre forward,
//! its state read back, and a landing; the simulator's truth checks every step.

mod common;

use common::{python, root, start_until};
use std::process::Command;

#[test]
fn olympe_connects_takes_off_moves_by_reads_state_and_lands() {
    let mut sim = Command::new(env!("CARGO_BIN_EXE_airswarm"));
    sim.args([
        "sim",
        "--drones",
        "0",
        "--anafi",
        "1",
        "--bind",
        "127.0.94.1",
        "--truth",
        "127.0.94.100:9000",
    ]);
    let _sim = start_until(sim, "true poses on");
    let out = Command::new(python())
        .arg(root().join("crates/airswarm/tests/olympe_flight.py"))
        .args(["127.0.94.1", "127.0.94.100:9000"])
        .output()
        .expect("run Olympe");
    let stdout = String::from_utf8_lossy(&out.stdout);
    let steps: Vec<serde_json::Value> = stdout
        .lines()
        .filter_map(|l| serde_json::from_str(l).ok())
        .collect();
    let step = |name: &str| {
        steps
            .iter()
            .find(|s| s["step"] == name)
            .unwrap_or_else(|| {
                panic!(
                    "Olympe never reported {name}: {stdout}\n{}",
                    String::from_utf8_lossy(&out.stderr)
                )
            })
            .clone()
    };
    let f = |v: &serde_json::Value| v.as_f64().unwrap_or(f64::NAN);
    let c = step("connect");
    assert_eq!(c["ok"], true, "{c}");
    // Olympe's first try waits up to 45 s by its own rule; a working drone answers at once.
    assert!(f(&c["seconds"]) < 10.0, "{c}");
    assert_eq!(
        c["truth"]["sdk_mode"], true,
        "the drone saw no controller: {c}"
    );
    let t = step("takeoff");
    assert_eq!(t["ok"], true, "{t}");
    assert!(
        t["state"].as_str().unwrap_or("").contains("hovering"),
        "{t}"
    );
    assert!((f(&t["truth"]["z_m"]) - 1.0).abs() < 0.15, "{t}");
    // The settings setters answer with the events Olympe waits for, carrying the new values.
    let st = step("settings");
    assert_eq!(st["ok"], true, "{st}");
    assert_eq!(
        (
            f(&st["max_tilt"]),
            f(&st["max_vertical"]),
            f(&st["max_rotation"])
        ),
        (25.0, 1.5, 120.0),
        "{st}"
    );
    let m = step("moveBy");
    assert_eq!(m["ok"], true, "{m}");
    assert!((f(&m["dX"]) - 1.0).abs() < 0.05, "{m}");
    assert!((f(&m["truth"]["x_m"]) - 1.0).abs() < 0.05, "{m}");
    assert!(f(&m["truth"]["y_m"]).abs() < 0.05, "{m}");
    let s = step("state");
    assert!(
        (f(&s["altitude"]) - f(&s["truth"]["z_m"])).abs() < 0.1,
        "{s}"
    );
    let battery = f(&s["battery"]);
    assert!(
        (battery - f(&s["truth"]["battery_pct"])).abs() <= 1.0,
        "{s}"
    );
    let l = step("land");
    assert_eq!(l["ok"], true, "{l}");
    assert_eq!(l["truth"]["flight"], "Landed", "{l}");
    assert_eq!(l["truth"]["z_m"], 0.0, "{l}");
    let motions: Vec<String> = l["truth"]["motions"]
        .as_array()
        .map(|a| {
            a.iter()
                .filter_map(|m| m.as_str().map(String::from))
                .collect()
        })
        .unwrap_or_default();
    assert_eq!(
        motions,
        ["takeoff", "moveBy 1.00 0.00 0.00 0.00", "landing"],
        "each command performed once: {l}"
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
