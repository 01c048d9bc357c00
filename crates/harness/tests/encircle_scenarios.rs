//! Seeded encirclements in the simulator's virtual time (the same drone model as the UDP
//! simulator): convergence, accuracy, re-encirclement after dashes and safety, for 2, 3 and 4
//! pursuers, with and without range dropouts. Ranges at 20 Hz with 5 cm noise throughout.
//! The drone the case study was first tuned on (`Scenario::ideal`: a 0.25 s lag, calm air) and
//! the Tello identified from real flights with wind and sensor noise (`Scenario::default`).

use airswarm_harness::encircle_lockstep::LockstepWorld;
use encircle::metrics::Scores;
use encircle::target::Behaviour;
use encircle::{run, Scenario};

fn fly_on(
    base: Scenario,
    pursuers: usize,
    behaviour: Behaviour,
    dropout: f64,
    seed: u64,
    duration_s: f64,
) -> Scores {
    let mut sc = Scenario {
        pursuers,
        seed,
        duration_s,
        ..base
    };
    sc.target.behaviour = behaviour;
    sc.range.dropout = dropout;
    let mut world = LockstepWorld::new(&sc).expect("take-off in the lockstep simulator");
    run(&mut world, &sc, &mut |_| {}).scores
}

/// On the ideal drone, whatever else happens, nobody comes inside the safety distance.
fn fly(pursuers: usize, behaviour: Behaviour, dropout: f64, seed: u64, duration_s: f64) -> Scores {
    let sc = Scenario::ideal();
    let safe = sc.encircle.safe_distance_m;
    let s = fly_on(sc, pursuers, behaviour, dropout, seed, duration_s);
    assert!(
        s.min_distance_to_target_m >= safe,
        "{pursuers} pursuers, seed {seed}: {s:?}"
    );
    s
}

fn steady_within(s: &Scores, est_m: f64, radius_m: f64, phase_deg: f64) {
    let t = s.time_to_encircle_s.expect("encircled");
    assert!(t < 12.0, "{s:?}");
    let st = &s.steady;
    assert!(
        st.estimation_error_rms_m.is_some_and(|e| e <= est_m),
        "{s:?}"
    );
    assert!(
        st.radius_error_rms_m.is_some_and(|e| e <= radius_m),
        "{s:?}"
    );
    assert!(
        st.phase_error_rms_deg.is_some_and(|e| e <= phase_deg),
        "{s:?}"
    );
}

#[test]
fn three_and_four_pursuers_encircle_an_evader_and_re_encircle_within_5_s() {
    for pursuers in [3, 4] {
        for dropout in [0.0, 0.2] {
            for seed in 0..2 {
                let s = fly(pursuers, Behaviour::Evader, dropout, seed, 75.0);
                steady_within(&s, 0.10, 0.10, 10.0);
                assert!(s.dashes.len() >= 3, "{s:?}");
                assert!(
                    s.max_reencircle_s.is_some_and(|r| r <= 5.0),
                    "{pursuers} pursuers, dropout {dropout}, seed {seed}: {:?}",
                    s.dashes
                );
                assert!(s.min_pursuer_separation_m > 0.3, "{s:?}");
            }
        }
    }
}

#[test]
fn two_pursuers_hold_a_hovering_target_in_anti_synchronisation() {
    for dropout in [0.0, 0.2] {
        for seed in 0..2 {
            let s = fly(2, Behaviour::Hover, dropout, seed, 45.0);
            steady_within(&s, 0.10, 0.10, 10.0);
        }
    }
}

#[test]
fn two_pursuers_re_encircle_most_dashes_of_an_evader_within_5_s() {
    // Two pursuers see a dash across the line through them only as both ranges growing alike:
    // some dashes take longer (see docs/encircle.md). Most must still be answered in 5 s.
    let (mut dashes, mut quick) = (0, 0);
    for seed in 0..10 {
        let s = fly(2, Behaviour::Evader, 0.0, seed, 75.0);
        steady_within(&s, 0.10, 0.10, 10.0);
        dashes += s.dashes.len();
        quick += s
            .dashes
            .iter()
            .filter(|d| d.reencircled_after_s.is_some_and(|r| r <= 5.0))
            .count();
    }
    assert!(dashes >= 30, "{dashes}");
    assert!(
        quick as f64 >= 0.75 * dashes as f64,
        "{quick} of {dashes} dashes re-encircled within 5 s"
    );
}

#[test]
fn three_pursuers_follow_a_random_walk() {
    for seed in 0..2 {
        let s = fly(3, Behaviour::Walk, 0.0, seed, 60.0);
        // A wandering target is followed a little behind: the figures are looser than for a
        // target that holds still between dashes.
        steady_within(&s, 0.12, 0.14, 14.0);
    }
}

#[test]
fn on_the_identified_tello_with_wind_two_to_four_pursuers_hold_a_hovering_target() {
    // Seeds 10 and up: the design was checked on 0-4.
    for (pursuers, seed) in [(2, 10), (2, 11), (3, 12), (4, 13)] {
        let s = fly_on(
            Scenario::default(),
            pursuers,
            Behaviour::Hover,
            0.0,
            seed,
            45.0,
        );
        steady_within(&s, 0.10, 0.10, 10.0);
        assert!(s.min_distance_to_target_m >= 0.5, "{s:?}");
    }
}

#[test]
fn on_the_identified_tello_with_wind_pursuers_on_a_wider_circle_keep_clear_of_an_evader() {
    // At 1.2 m a pursuer that answers 1.4 s late cannot always leave the path of a 1 m/s dash
    // (0.33-0.55 m closest on seeds 10-14: docs/encircle.md); on a 1.6 m circle it can.
    for (pursuers, seed) in [(2, 10), (3, 11)] {
        let mut sc = Scenario::default();
        sc.encircle.radius_m = 1.6;
        let s = fly_on(sc, pursuers, Behaviour::Evader, 0.0, seed, 60.0);
        steady_within(&s, 0.10, 0.12, 10.0);
        assert!(s.dashes.len() >= 3, "{s:?}");
        assert!(s.min_distance_to_target_m >= 0.5, "{s:?}");
    }
}
