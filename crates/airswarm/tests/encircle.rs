//! `airswarm encircle` end to end: two pursuers and a hovering target, all simulated Tellos that
//! answer as the identified one in wind, flown over real UDP through the driver in real time;
//! then the lockstep sweep and bad input.

mod common;

use std::process::Command;

fn report_dir(tag: &str) -> std::path::PathBuf {
    common::scratch(&format!("encircle-{tag}"))
}

#[test]
fn two_identified_tellos_in_wind_encircle_a_hovering_one_over_udp() {
    let dir = report_dir("udp");
    let out = Command::new(env!("CARGO_BIN_EXE_airswarm"))
        .args([
            "encircle",
            "--pursuers",
            "2",
            "--target",
            "hover",
            "--duration",
            "36",
            "--seed",
            "7",
            "--bind",
            "127.0.60.1",
            "--report",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["mode"], "UDP simulator (real time)");
    assert!(s["time_to_encircle_s"].as_f64().unwrap() < 12.0, "{s}");
    let steady = &s["steady"];
    assert!(
        steady["estimation_error_rms_m"].as_f64().unwrap() < 0.10,
        "{s}"
    );
    assert!(steady["radius_error_rms_m"].as_f64().unwrap() < 0.10, "{s}");
    assert!(
        steady["phase_error_rms_deg"].as_f64().unwrap() < 10.0,
        "{s}"
    );
    assert!(
        s["min_distance_to_target_m"].as_f64().unwrap() >= 0.5,
        "{s}"
    );
    // The simulated drones were the identified Tello, with wind, and the gains designed for it.
    assert_eq!(s["scenario"]["wind"], true, "{s}");
    assert!(
        s["scenario"]["encircle"]["k_radial"].as_f64().unwrap() < 1.0,
        "{s}"
    );
    assert!(s["ranges_taken"].as_u64().unwrap() > 2 * 20 * 30, "{s}");
    for f in ["paths.csv", "top_view.svg", "circle_view.svg", "errors.svg"] {
        assert!(std::fs::metadata(dir.join(f)).unwrap().len() > 1000, "{f}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_lockstep_sweep_prints_one_row_per_seed() {
    let dir = report_dir("sweep");
    let out = Command::new(env!("CARGO_BIN_EXE_airswarm"))
        .args([
            "encircle",
            "--lockstep",
            "--seeds",
            "3",
            "--pursuers",
            "4",
            "--dropout",
            "0.2",
            "--duration",
            "40",
            "--report",
        ])
        .arg(&dir)
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sweep: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("sweep.json")).unwrap()).unwrap();
    let runs = sweep.as_array().unwrap();
    assert_eq!(runs.len(), 3);
    assert!(
        runs.iter().all(|r| r[1]["time_to_encircle_s"].is_number()),
        "{sweep}"
    );
    for seed in ["0", "1", "2"] {
        assert!(
            stdout
                .lines()
                .any(|l| l.split_whitespace().next() == Some(seed)),
            "{stdout}"
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn bad_scenarios_are_refused_with_a_reason() {
    for (args, why) in [
        (vec!["--pursuers", "1"], "at least 2 pursuers"),
        (vec!["--dropout", "1.5"], "dropout"),
        (
            vec!["--radius-m", "0.3"],
            "radius must exceed the safety distance",
        ),
        (vec!["--target", "kamikaze"], "unknown target behaviour"),
        // Vision needs the cameras of the real-time simulator.
        (
            vec!["--vision"],
            "'--lockstep' cannot be used with '--vision'",
        ),
    ] {
        let out = Command::new(env!("CARGO_BIN_EXE_airswarm"))
            .args(["encircle", "--lockstep", "--report"])
            .arg(report_dir("bad"))
            .args(&args)
            .output()
            .unwrap();
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !out.status.success() && stderr.contains(why),
            "{args:?}: {stderr}"
        );
    }
}
