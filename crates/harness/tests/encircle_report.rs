//! The encirclement through the library as `airswarm encircle` flies it
//! (`harness::encircle_report`): two pursuers and a hovering target, all simulated Tellos that
//! answer as the identified one in wind, flown over real UDP through the driver in real time,
//! with the report folder written; the lockstep sweep's rows; bad scenarios refused.

use airswarm_harness::encircle_lockstep as lockstep;
use airswarm_harness::encircle_report::{
    fly, table, write_report, EncircleFlight, EncircleSummary,
};
use encircle::target::Behaviour;
use encircle::Scenario;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_identified_tellos_in_wind_encircle_a_hovering_one_over_udp() {
    let dir = testdata::scratch("harness-encircle-udp");
    let mut sc = Scenario {
        pursuers: 2,
        duration_s: 36.0,
        seed: 7,
        ..Scenario::default()
    };
    sc.target.behaviour = Behaviour::Hover;
    let how = EncircleFlight::Udp {
        bind: "127.0.60.1".parse().unwrap(),
        station: "127.0.0.1".parse().unwrap(),
    };
    let flown = fly(&how, &mut sc, &mapping::session::Quiet, |_| {})
        .await
        .expect("the flight");
    let o = &flown.outcome;
    let summary = EncircleSummary::new(how.mode(), &sc, o, flown.rc_send_errors, None, 0.0);
    write_report(&dir, &summary, o).expect("the report");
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
}

#[test]
fn the_lockstep_sweep_gives_one_row_per_seed() {
    let scenario = |seed: u64| {
        let mut sc = Scenario {
            pursuers: 4,
            duration_s: 40.0,
            seed,
            ..Scenario::default()
        };
        sc.range.dropout = 0.2;
        sc
    };
    let runs = lockstep::sweep(0..3, &scenario, &|| {}).expect("the sweep");
    assert_eq!(runs.len(), 3);
    assert!(
        runs.iter()
            .all(|(_, o)| o.scores.time_to_encircle_s.is_some()),
        "{:?}",
        runs.iter().map(|(_, o)| &o.scores).collect::<Vec<_>>()
    );
    let text = table(runs.iter().map(|(s, o)| (*s, o)));
    for seed in ["0", "1", "2"] {
        assert!(
            text.lines()
                .any(|l| l.split_whitespace().next() == Some(seed)),
            "{text}"
        );
    }
}

#[test]
fn bad_scenarios_are_refused_with_a_reason() {
    let base = Scenario::default();
    let mut cases = Vec::new();
    cases.push((
        Scenario {
            pursuers: 1,
            ..base.clone()
        },
        "at least 2 pursuers",
    ));
    let mut sc = base.clone();
    sc.range.dropout = 1.5;
    cases.push((sc, "dropout"));
    let mut sc = base.clone();
    sc.encircle.radius_m = 0.3;
    cases.push((sc, "radius must exceed the safety distance"));
    for (sc, why) in cases {
        let err = sc.validate().expect_err(why).to_string();
        assert!(err.contains(why), "{err}");
        assert!(lockstep::fly(&sc).is_err(), "{why}: flown");
    }
    let err = "kamikaze".parse::<Behaviour>().unwrap_err().to_string();
    assert!(err.contains("unknown target behaviour"), "{err}");
}
