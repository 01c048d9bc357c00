//! Seeded encirclements in the simulator's virtual time: convergence, accuracy, re-encirclement
//! and safety, for 2, 3 and 4 pursuers, with and without range dropouts.

use airswarm_encircle::lockstep::LockstepWorld;
use airswarm_encircle::target::Behaviour;
use airswarm_encircle::{run, Outcome, Scenario};

fn fly(sc: &Scenario) -> Outcome {
    let mut world = LockstepWorld::new(sc).expect("take-off in the lockstep simulator");
    run(&mut world, sc, &mut |_| {})
}

fn show(label: &str, o: &Outcome) {
    let s = &o.scores;
    let f = |x: Option<f64>| x.map_or("-".to_string(), |v| format!("{v:.3}"));
    eprintln!(
        "{label}: enc {} | est {} rad {} ph {} | all est {} rad {} | re {:?} | min {:.2} sep {:.2}",
        f(s.time_to_encircle_s), f(s.steady.estimation_error_rms_m), f(s.steady.radius_error_rms_m), f(s.steady.phase_error_rms_deg),
        f(s.after_encircled.estimation_error_rms_m), f(s.after_encircled.radius_error_rms_m),
        s.dashes.iter().map(|d| d.reencircled_after_s.map(|x| (x * 10.0).round() / 10.0)).collect::<Vec<_>>(), s.min_distance_to_target_m, s.min_pursuer_separation_m
    );
}

#[test]
fn explore() {
    for behaviour in [Behaviour::Hover, Behaviour::Walk, Behaviour::Evader] {
        for pursuers in [2, 3, 4] {
            for dropout in [0.0, 0.2] {
                for seed in 0..std::env::var("SEEDS").map_or(2, |n| n.parse().unwrap()) {
                    let mut sc = Scenario { pursuers, seed, duration_s: 90.0, ..Default::default() };
                    sc.target.behaviour = behaviour;
                    sc.range.dropout = dropout;
                    if let Ok(q) = std::env::var("WIN") { sc.estimator.window_s = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("PWIN") { sc.estimator.pair_window_s = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("PP") { sc.estimator.prior_position_m = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("PV") { sc.estimator.prior_velocity_m_s = q.parse().unwrap(); }
                                        if let Ok(q) = std::env::var("W") { sc.encircle.angular_speed_rad_s = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("RB") { sc.range.bias_m = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("CRUISE") { sc.target.evader_cruise = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("LAG") { sc.encircle.response_lag_s = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("KR") { sc.encircle.k_radial = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("R") { sc.encircle.radius_m = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("WS") { sc.target.walk_speed_m_s = q.parse().unwrap(); }
                    if std::env::var("BEH").is_ok_and(|b| b != format!("{behaviour:?}")) { continue; }
                    if std::env::var("N").is_ok_and(|b| b != format!("{pursuers}")) { continue; }
                    let o = fly(&sc);
                    show(&format!("{behaviour:?} n={pursuers} drop={dropout} seed={seed}"), &o);
                }
            }
        }
    }
}

#[test]
fn trace() {
    let mut sc = Scenario { pursuers: std::env::var("N").map_or(2, |n| n.parse().unwrap()), seed: std::env::var("SEED").map_or(0, |n| n.parse().unwrap()), duration_s: std::env::var("DUR").map_or(45.0, |n| n.parse().unwrap()), target: encircle_target(match std::env::var("BEH").as_deref() { Ok("Walk") => Behaviour::Walk, Ok("Evader") => Behaviour::Evader, _ => Behaviour::Hover }), ..Default::default() };
    if let Ok(q) = std::env::var("CRUISE") { sc.target.evader_cruise = q.parse().unwrap(); }
    if let Ok(q) = std::env::var("WIN") { sc.estimator.window_s = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("PWIN") { sc.estimator.pair_window_s = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("PP") { sc.estimator.prior_position_m = q.parse().unwrap(); }
                    if let Ok(q) = std::env::var("PV") { sc.estimator.prior_velocity_m_s = q.parse().unwrap(); }
    if let Ok(q) = std::env::var("W") { sc.encircle.angular_speed_rad_s = q.parse().unwrap(); }
    let o = fly(&sc);
    show("trace", &o);
    for s in o.samples.iter().filter(|s| s.t_s > std::env::var("FROM").map_or(0.0, |v| v.parse().unwrap())).step_by(8) {
        let e = airswarm_encircle::metrics::errors(s, 1.2);
        eprintln!("{:5.1} err est {:?} rad {:.3} ph {:.1}", s.t_s, e.estimate_m, e.radius_m, e.phase_deg);
    }
    for (s, e) in o.samples.iter().zip(o.samples.iter().map(|s| o.estimates.iter().find(|e| e.0 == s.t_s))).filter(|(s, _)| s.t_s > std::env::var("FROM").map_or(0.0, |v| v.parse().unwrap())).step_by(8) {
        eprintln!("{:?}", e.map(|e| format!("v {:.2} {:.2} sig {:.2} {:.2} {:.2} b {:.2} man {}", e.1.velocity_m_s.x, e.1.velocity_m_s.y, e.1.sigma_position_m.x, e.1.sigma_position_m.y, e.1.sigma_position_m.z, e.1.bias_m, e.1.maneuvering)));
        eprintln!("{:5.1} T {:5.2} {:5.2} {:5.2} E {:?} P {:?}", s.t_s, s.target_m.x, s.target_m.y, s.target_m.z, s.estimate_m.map(|e| format!("{:.2} {:.2} {:.2}", e.x, e.y, e.z)), s.pursuers_m.iter().map(|p| format!("{:.2} {:.2} {:.2}", p.x, p.y, p.z)).collect::<Vec<_>>());
    }
}

fn encircle_target(b: Behaviour) -> airswarm_encircle::target::TargetConfig {
    airswarm_encircle::target::TargetConfig { behaviour: b, ..Default::default() }
}
