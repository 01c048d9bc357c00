//! The two real Tello flights of `../shared/data/tello-telemetry`: the response fitted on the
//! one that moves every horizontal stick, scored on it and on the other (which turns only).

use airswarm_identify::{evaluate, identify, Log};

fn log(name: &str) -> Log {
    let p = testdata::shared("tello-telemetry").join(name);
    Log::load(&p).unwrap()
}

const TRACKING: &str = "tv_telemetry_210325_122021_demo_trackMode.txt";
const SPOTLIGHT: &str = "tv_telemetry_210324_115725_demo_spotlight.txt";

#[test]
fn the_real_tello_responds_late_and_slowly_with_a_stick_dependent_gain() {
    let fitted = identify(&[log(TRACKING)]).unwrap();
    let m = &fitted.response;
    // About 1.1 s from stick to speed: half a second of dead time, then a time constant of
    // about 0.6 s (the simulator had 0.25 s and no delay).
    for a in [&m.forward, &m.lateral] {
        assert!(
            (0.3..=0.8).contains(&a.delay_s) && (0.4..=0.9).contains(&a.tau_s),
            "{a:?}"
        );
        // Rising with the stick: 1.1-1.2 cm/s per unit at 25, more at 100.
        assert!(
            (0.008..0.014).contains(&a.gain_at(25.0)) && a.gain_at(100.0) > a.gain_at(25.0),
            "{a:?}"
        );
    }
    // Yaw: quick (about 0.25 s in all) and strongly stick-dependent (0.5 deg/s per unit at 25,
    // 0.7 at 50), with a deadband.
    assert!(m.yaw.delay_s + m.yaw.tau_s <= 0.4, "{:?}", m.yaw);
    assert!(
        (0.4..0.6).contains(&m.yaw.gain_at(25.0))
            && (0.6..0.8).contains(&m.yaw.gain_at(50.0))
            && m.yaw.deadband >= 2.0,
        "{:?}",
        m.yaw
    );
    // Nose down while flying forward, about 0.1 deg per unit.
    assert!(
        (-0.15..-0.05).contains(&m.pitch.deg_per_unit),
        "{:?}",
        m.pitch
    );
    // Hovering is not still: a few cm/s of velocity noise, centimetres of ToF noise.
    assert!(
        (0.01..0.08).contains(&m.hover.velocity_std_m_s) && m.hover.tof_std_m > 0.002,
        "{:?}",
        m.hover
    );
    let q = &fitted.quality[0];
    assert!(
        q.forward.unwrap() >= 0.5 && q.lateral.unwrap() >= 0.5 && q.yaw.unwrap() >= 0.75,
        "{q:?}"
    );
    // The other flight, not fitted on, turns only: its yaw is explained as well.
    let other = evaluate(m, &log(SPOTLIGHT));
    assert!(
        other.forward.is_none() && other.lateral.is_none(),
        "{other:?}"
    );
    assert!(other.yaw.unwrap() >= 0.85, "{other:?}");
}

#[test]
fn a_flight_that_only_turns_cannot_identify_the_horizontal_response() {
    let e = identify(&[log(SPOTLIGHT)]).unwrap_err().to_string();
    assert!(e.contains("forward"), "{e}");
}

#[test]
fn broken_logs_get_their_line() {
    let good = std::fs::read_to_string(testdata::shared("tello-telemetry").join(TRACKING)).unwrap();
    let mut lines: Vec<&str> = good.lines().take(40).collect();
    let bad = lines[5].replacen(',', ",x", 1);
    lines[5] = &bad;
    let e = Log::parse("t.csv", &lines.join("\n"))
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("t.csv:6:") && e.contains("not a number"),
        "{e}"
    );
    let e = Log::parse("t.csv", "timestamp,yaw\n1,2\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("no column \"trackMode\""), "{e}");
    assert!(Log::parse("t.csv", "").is_err());
    let mut swapped: Vec<&str> = good.lines().take(40).collect();
    swapped.swap(10, 11);
    assert!(Log::parse("t.csv", &swapped.join("\n"))
        .unwrap_err()
        .to_string()
        .contains("time does not increase"));
}

#[test]
fn the_shipped_tello_model_is_this_fit() {
    // `Response::tello()` (the simulator's and the controller's default) must be what
    // `airswarm calibrate` gives on the tracking flight today, not a number typed in by hand.
    let fitted = identify(&[log(TRACKING)]).unwrap().response;
    let shipped = airswarm_identify::Response::tello();
    assert_eq!(shipped.from, fitted.from);
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-9 * (1.0 + a.abs());
    for (s, f) in [
        (shipped.forward, fitted.forward),
        (shipped.lateral, fitted.lateral),
        (shipped.yaw, fitted.yaw),
        (shipped.vertical, fitted.vertical),
    ] {
        assert!(
            close(s.delay_s, f.delay_s)
                && close(s.tau_s, f.tau_s)
                && close(s.deadband, f.deadband)
                && close(s.gain[0], f.gain[0])
                && close(s.gain[1], f.gain[1]),
            "shipped {s:?}, fitted {f:?}: rerun calibrate --out crates/identify/tello.toml"
        );
    }
    assert!(close(shipped.hover.drift_m_s, fitted.hover.drift_m_s));
    assert!(close(shipped.pitch.deg_per_unit, fitted.pitch.deg_per_unit));
}
