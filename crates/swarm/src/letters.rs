//! The built-in letters as a swarm flies them: one per drone, upright in front of where the
//! drone is, uploaded as a trajectory and flown to its start; the front ends then start them
//! together.

use crate::SwarmError;
use control::trajectory::{letter, place_letter, ReferencePath};
use control::Target;
use flight::{Flight, FlightError};
use geometry::Vec3;
use std::sync::Arc;
use std::time::Duration;

/// Width and height of a letter unless the user says otherwise.
pub const DEFAULT_SIZE_M: (f64, f64) = (0.6, 0.7);
/// Where a letter starts, from the drone: ahead along world x.
pub const IN_FRONT_M: f64 = 0.3;
/// How close to its letter's start a drone must come before the letters start.
pub const START_TOLERANCE_M: f64 = 0.05;
/// How long a drone may take to reach its letter's start before that fails.
pub const START_TIMEOUT: Duration = Duration::from_secs(30);

/// One drone's letter, ready to upload.
#[derive(Debug, Clone)]
pub struct LetterPlan {
    /// The drone.
    pub id: String,
    /// The letter it flies (upper case).
    pub letter: char,
    /// The letter's strokes placed in front of the drone (world frame), timed for its speed.
    pub trajectory: ReferencePath,
}

/// The letters of `text`, whitespace dropped and upper-cased, each one that exists.
pub fn parse(text: &str) -> Result<Vec<char>, SwarmError> {
    let chars: Vec<char> = text
        .chars()
        .filter(|c| !c.is_whitespace())
        .map(|c| c.to_ascii_uppercase())
        .collect();
    if chars.is_empty() {
        return Err(SwarmError::NoLetters);
    }
    match chars.iter().find(|c| letter(**c).is_none()) {
        Some(c) => Err(SwarmError::NoLetter(*c)),
        None => Ok(chars),
    }
}

/// Where drone `id` holds under position control now.
pub fn holding_point(flight: &Flight, id: &str) -> Option<Vec3> {
    flight.reference(id).map(|r| r.target.position_m)
}

/// Drone k of `ids` gets letter k of `letters` (repeating), `size_m` (width, height), its
/// bottom left [`IN_FRONT_M`] ahead of `here(id)`, flown at `speed_m_s` at the peak.
pub fn plan(
    ids: &[String],
    letters: &[char],
    size_m: (f64, f64),
    speed_m_s: f64,
    here: impl Fn(&str) -> Option<Vec3>,
) -> Result<Vec<LetterPlan>, SwarmError> {
    if letters.is_empty() {
        return Err(SwarmError::NoLetters);
    }
    ids.iter()
        .enumerate()
        .map(|(k, id)| {
            let ch = letters[k % letters.len()];
            let stroke = letter(ch).ok_or(SwarmError::NoLetter(ch))?;
            let origin = here(id).ok_or_else(|| SwarmError::NotHolding(id.clone()))?
                + Vec3::new(IN_FRONT_M, 0.0, 0.0);
            let knots = place_letter(&stroke, origin, size_m.0, size_m.1);
            Ok(LetterPlan {
                id: id.clone(),
                letter: ch,
                trajectory: ReferencePath::through(&knots, speed_m_s, 0.0)?,
            })
        })
        .collect()
}

/// Uploads every plan and flies each drone to its letter's start, all at once; one result per
/// plan, in order.
pub async fn upload_and_go_to_start(
    flight: &Arc<Flight>,
    plans: &[LetterPlan],
) -> Vec<(String, Result<(), FlightError>)> {
    let mut goes = Vec::new();
    for p in plans {
        let (f, id, t) = (flight.clone(), p.id.clone(), p.trajectory.clone());
        goes.push(tokio::spawn(async move {
            let start = t.start();
            let r = match f.upload_trajectory(&id, t) {
                Ok(()) => {
                    let target = Target {
                        position_m: start,
                        yaw_deg: 0.0,
                    };
                    f.go_to(&id, target, START_TOLERANCE_M, START_TIMEOUT).await
                }
                Err(e) => Err(e),
            };
            (id, r)
        }));
    }
    let mut out = Vec::new();
    for (g, p) in goes.into_iter().zip(plans) {
        out.push(
            g.await
                .unwrap_or_else(|_| (p.id.clone(), Err(FlightError::Task(p.id.clone())))),
        );
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn letters_are_upper_cased_and_checked() {
        assert_eq!(parse(" n t u").unwrap(), ['N', 'T', 'U']);
        assert!(matches!(parse("NQ"), Err(SwarmError::NoLetter('Q'))));
        assert!(matches!(parse("  "), Err(SwarmError::NoLetters)));
    }

    #[test]
    fn each_drone_gets_its_letter_in_front_of_where_it_holds() {
        let ids: Vec<String> = ["d1", "d2", "d3", "d4"].map(String::from).to_vec();
        let here = |id: &str| {
            let k: f64 = id[1..].parse().unwrap();
            Some(Vec3::new(0.0, k, 1.0))
        };
        let plans = plan(&ids, &['N', 'T'], DEFAULT_SIZE_M, 0.3, here).unwrap();
        let letters: String = plans.iter().map(|p| p.letter).collect();
        assert_eq!(letters, "NTNT");
        for (k, p) in plans.iter().enumerate() {
            let knots = p.trajectory.knots();
            let xs = knots.iter().map(|v| v.x);
            let (lo, hi) = xs.fold((f64::MAX, f64::MIN), |(a, b), x| (a.min(x), b.max(x)));
            // 0.6 m wide, starting 0.3 m ahead; upright in the plane of the drone, 0.7 m tall.
            assert!(
                (lo - IN_FRONT_M).abs() < 1e-9 && (hi - lo - 0.6).abs() < 1e-9,
                "{knots:?}"
            );
            assert!(knots.iter().all(|v| (v.y - (k + 1) as f64).abs() < 1e-9));
            let top = knots.iter().map(|v| v.z).fold(f64::MIN, f64::max);
            assert!((top - 1.7).abs() < 1e-9, "{top}");
        }
        let missing = plan(&ids, &['N'], DEFAULT_SIZE_M, 0.3, |_| None).unwrap_err();
        assert!(matches!(missing, SwarmError::NotHolding(id) if id == "d1"));
    }
}
