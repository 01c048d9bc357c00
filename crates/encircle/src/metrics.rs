//! How well an encirclement went, from what really happened (true poses), never from what the
//! pursuers believed.

use crate::target::Dash;
use geometry::{wrap_rad, Vec3};
use serde::Serialize;
use std::f64::consts::PI;

/// One instant of a run.
#[derive(Debug, Clone, PartialEq)]
pub struct Sample {
    /// Time since the run started, s.
    pub t_s: f64,
    /// The target's true position, world frame.
    pub target_m: Vec3,
    /// Where the estimator put it, if it was tracking.
    pub estimate_m: Option<Vec3>,
    /// The pursuers' true positions, by index.
    pub pursuers_m: Vec<Vec3>,
    /// The radius the pursuers were flying (desired or grown).
    pub radius_m: f64,
}

/// Thresholds of "encircled": all must hold for `hold_s`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EncircledRule {
    /// The estimation error must stay below this, m.
    pub estimate_m: f64,
    /// The RMS radius error must stay below this, m.
    pub radius_m: f64,
    /// The RMS spacing error must stay below this, degrees.
    pub phase_deg: f64,
    /// How long all three must hold without a break, s.
    pub hold_s: f64,
}

impl Default for EncircledRule {
    fn default() -> Self {
        EncircledRule {
            estimate_m: 0.2,
            radius_m: 0.2,
            phase_deg: 20.0,
            hold_s: 1.0,
        }
    }
}

/// Per-instant errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Errors {
    /// Distance from the estimate to the true target (None: no estimate).
    pub estimate_m: Option<f64>,
    /// RMS over pursuers of horizontal distance to the target minus the desired radius.
    pub radius_m: f64,
    /// RMS over neighbouring pairs of the angular spacing minus 2 pi / N, in degrees.
    pub phase_deg: f64,
    /// Smallest distance of any pursuer to the target.
    pub min_distance_m: f64,
}

/// The errors of one instant, against the desired (not the grown) radius.
pub fn errors(s: &Sample, desired_radius_m: f64) -> Errors {
    let t = s.target_m;
    let n = s.pursuers_m.len();
    let radial: Vec<f64> = s
        .pursuers_m
        .iter()
        .map(|q| ((q.x - t.x).powi(2) + (q.y - t.y).powi(2)).sqrt() - desired_radius_m)
        .collect();
    let radius_m = rms(&radial).unwrap_or(0.0);
    let mut angles: Vec<f64> = s
        .pursuers_m
        .iter()
        .map(|q| (q.y - t.y).atan2(q.x - t.x))
        .collect();
    angles.sort_by(f64::total_cmp);
    let phase_deg = if n < 2 {
        0.0
    } else {
        let share = 2.0 * PI / n as f64;
        let spacing: Vec<f64> = (0..n)
            .map(|i| {
                let gap = if i + 1 < n {
                    angles[i + 1] - angles[i]
                } else {
                    angles[0] + 2.0 * PI - angles[i]
                };
                wrap_rad(gap - share)
            })
            .collect();
        rms(&spacing).unwrap_or(0.0).to_degrees()
    };
    let min_distance_m = s
        .pursuers_m
        .iter()
        .map(|q| (*q - t).norm())
        .fold(f64::INFINITY, f64::min);
    Errors {
        estimate_m: s.estimate_m.map(|e| (e - t).norm()),
        radius_m,
        phase_deg,
        min_distance_m,
    }
}

fn rms(v: &[f64]) -> Option<f64> {
    eval::ErrorStats::of(v).map(|s| s.rms)
}

/// How the swarm answered one dash.
#[derive(Debug, Clone, Serialize)]
pub struct DashOutcome {
    /// When the dash started, s.
    pub start_s: f64,
    /// When it ended, s.
    pub end_s: f64,
    /// Its direction, world frame, degrees counter-clockwise from +x.
    pub direction_deg: f64,
    /// The gap between pursuers it aimed through, degrees.
    pub gap_deg: f64,
    /// Seconds from the end of the dash until encircled again (None: never, before the end).
    pub reencircled_after_s: Option<f64>,
    /// Smallest distance of any pursuer to the target from the dash's start until encircled
    /// again.
    pub min_distance_m: f64,
}

/// Error statistics over a set of instants.
#[derive(Debug, Clone, Serialize, Default)]
pub struct Rms {
    /// How many instants.
    pub samples: usize,
    /// RMS distance of the estimate from the target (instants with an estimate).
    pub estimation_error_rms_m: Option<f64>,
    /// RMS of the instants' radius errors.
    pub radius_error_rms_m: Option<f64>,
    /// RMS of the instants' spacing errors.
    pub phase_error_rms_deg: Option<f64>,
}

fn rms_over(samples: &[Sample], errs: &[Errors], keep: impl Fn(f64) -> bool) -> Rms {
    let idx: Vec<usize> = (0..samples.len())
        .filter(|&i| keep(samples[i].t_s))
        .collect();
    let pick = |f: &dyn Fn(&Errors) -> Option<f64>| -> Vec<f64> {
        idx.iter().filter_map(|&i| f(&errs[i])).collect()
    };
    Rms {
        samples: idx.len(),
        estimation_error_rms_m: rms(&pick(&|e| e.estimate_m)),
        radius_error_rms_m: rms(&pick(&|e| Some(e.radius_m))),
        phase_error_rms_deg: rms(&pick(&|e| Some(e.phase_deg))),
    }
}

/// A run's scores.
#[derive(Debug, Clone, Serialize)]
pub struct Scores {
    /// The rule "encircled" was judged by.
    pub rule: EncircledRule,
    /// Seconds from the start until first encircled (the start of the first held window).
    pub time_to_encircle_s: Option<f64>,
    /// After the first encirclement, leaving out each dash until the swarm re-encircled.
    pub steady: Rms,
    /// After the first encirclement, everything.
    pub after_encircled: Rms,
    /// Each dash and how it was answered.
    pub dashes: Vec<DashOutcome>,
    /// Longest re-encirclement after a dash (None: a dash was never answered, or none came).
    pub max_reencircle_s: Option<f64>,
    /// Smallest true distance of any pursuer to the target over the whole run.
    pub min_distance_to_target_m: f64,
    /// Smallest true distance between two pursuers.
    pub min_pursuer_separation_m: f64,
}

/// Scores a run's samples against `desired_radius_m` and `rule`.
pub fn score(
    samples: &[Sample],
    dashes: &[Dash],
    desired_radius_m: f64,
    rule: EncircledRule,
) -> Scores {
    let errs: Vec<Errors> = samples
        .iter()
        .map(|s| errors(s, desired_radius_m))
        .collect();
    let ok: Vec<bool> = errs
        .iter()
        .map(|e| {
            e.estimate_m.is_some_and(|x| x < rule.estimate_m)
                && e.radius_m < rule.radius_m
                && e.phase_deg < rule.phase_deg
        })
        .collect();
    // First time from `from_s` at which `ok` holds without a break for `hold_s`.
    let held_from = |from_s: f64| -> Option<f64> {
        let mut start: Option<f64> = None;
        for (s, &good) in samples.iter().zip(&ok) {
            if s.t_s < from_s {
                continue;
            }
            match (good, start) {
                (true, None) => start = Some(s.t_s),
                (true, Some(t0)) if s.t_s - t0 >= rule.hold_s => return Some(t0),
                (false, _) => start = None,
                _ => {}
            }
        }
        None
    };
    let first = held_from(f64::NEG_INFINITY);
    let outcomes: Vec<DashOutcome> = dashes
        .iter()
        .map(|d| {
            let back = held_from(d.end_s);
            let until = back.unwrap_or(f64::INFINITY);
            let min_distance_m = samples
                .iter()
                .zip(&errs)
                .filter(|(s, _)| s.t_s >= d.start_s && s.t_s <= until)
                .map(|(_, e)| e.min_distance_m)
                .fold(f64::INFINITY, f64::min);
            DashOutcome {
                start_s: d.start_s,
                end_s: d.end_s,
                direction_deg: d.direction_deg,
                gap_deg: d.gap_deg,
                reencircled_after_s: back.map(|b| b - d.end_s),
                min_distance_m,
            }
        })
        .collect();
    let windows: Vec<(f64, f64)> = outcomes
        .iter()
        .map(|o| {
            (
                o.start_s,
                o.reencircled_after_s.map_or(f64::INFINITY, |r| o.end_s + r),
            )
        })
        .collect();
    let t0 = first.unwrap_or(f64::INFINITY);
    let steady = rms_over(samples, &errs, |t| {
        t >= t0 && !windows.iter().any(|(a, b)| t >= *a && t < *b)
    });
    let after_encircled = rms_over(samples, &errs, |t| t >= t0);
    let max_reencircle_s = if outcomes.iter().any(|o| o.reencircled_after_s.is_none()) {
        None
    } else {
        outcomes
            .iter()
            .filter_map(|o| o.reencircled_after_s)
            .reduce(f64::max)
    };
    let min_sep = samples
        .iter()
        .flat_map(|s| {
            let p = &s.pursuers_m;
            (0..p.len()).flat_map(move |a| (a + 1..p.len()).map(move |b| (p[a] - p[b]).norm()))
        })
        .fold(f64::INFINITY, f64::min);
    Scores {
        rule,
        time_to_encircle_s: first,
        steady,
        after_encircled,
        dashes: outcomes,
        max_reencircle_s,
        min_distance_to_target_m: errs
            .iter()
            .map(|e| e.min_distance_m)
            .fold(f64::INFINITY, f64::min),
        min_pursuer_separation_m: min_sep,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn errors_of_a_perfect_and_a_skewed_pair() {
        let t = Vec3::new(1.0, 1.0, 1.0);
        let s = Sample {
            t_s: 0.0,
            target_m: t,
            estimate_m: Some(t),
            pursuers_m: vec![t + Vec3::new(1.2, 0.0, 0.3), t + Vec3::new(-1.2, 0.0, 0.3)],
            radius_m: 1.2,
        };
        let e = errors(&s, 1.2);
        assert!(e.radius_m < 1e-12 && e.phase_deg < 1e-9 && e.estimate_m == Some(0.0));
        // 90 degrees apart instead of 180, one at 1.0 m instead of 1.2.
        let s = Sample {
            pursuers_m: vec![t + Vec3::new(1.0, 0.0, 0.0), t + Vec3::new(0.0, 1.2, 0.0)],
            ..s
        };
        let e = errors(&s, 1.2);
        assert!((e.phase_deg - 90.0).abs() < 1e-9, "{e:?}");
        assert!((e.radius_m - (0.04f64 / 2.0).sqrt()).abs() < 1e-12);
        assert!((e.min_distance_m - 1.0).abs() < 1e-12);
    }
}
