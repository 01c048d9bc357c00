//! The real Tello flight in `shared/data/tello-state`: every state string parses and writes back
//! byte for byte.

use airswarm_tello::State;
use std::path::PathBuf;

fn data(rel: &str) -> PathBuf {
    testdata::shared(rel)
}

#[test]
fn every_real_state_string_round_trips() {
    let text =
        std::fs::read_to_string(data("tello-state/states_raw.txt")).expect("shared data present");
    let mut n = 0;
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let (_t, raw) = line.split_once('\t').expect("time<TAB>state");
        let state = State::parse(raw.as_bytes()).unwrap_or_else(|e| panic!("{raw}: {e}"));
        assert_eq!(state.to_string(), raw);
        assert!(state.pad.is_none(), "SDK 1.3 flight has no pad block");
        assert!((0..=100).contains(&state.battery_pct));
        n += 1;
    }
    assert_eq!(n, 216);
}

#[test]
fn the_real_flight_climbs_and_lands() {
    let text = std::fs::read_to_string(data("tello-state/states_raw.txt")).unwrap();
    let heights: Vec<f64> = text
        .lines()
        .filter(|l| !l.starts_with('#'))
        .map(|l| {
            State::parse(l.split_once('\t').unwrap().1.as_bytes())
                .unwrap()
                .height_m
        })
        .collect();
    let max = heights.iter().cloned().fold(0.0, f64::max);
    assert!(max > 0.5 && max < 2.0, "take-off height {max}");
    assert_eq!(heights[0], 0.0);
}
