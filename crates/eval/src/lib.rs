//! Evaluation of flights: how far a flown path is from its reference, and the plots people look
//! at (SVG, written by hand: no plotting stack to build).
//!
//! It knows paths as point lists, nothing of drones or links.

#![warn(missing_docs)]

pub mod motive;
pub mod plot;
pub mod trajectory;

use geometry::{distance_to_polyline, Vec3};

/// How a pose source comes back after losing its input. For each gap of more than `gap_s` between consecutive frames `(stamp_s, localized)`: the time
/// from the first frame after it to the first localized one (None: none ever was).
pub fn recovery_after_gaps(frames: &[(f64, bool)], gap_s: f64) -> Vec<Option<f64>> {
    let mut out = Vec::new();
    for k in 1..frames.len() {
        if frames[k].0 - frames[k - 1].0 > gap_s {
            let start = frames[k].0;
            out.push(frames[k..].iter().find(|f| f.1).map(|f| f.0 - start));
        }
    }
    out
}

/// Summary statistics of a list of errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    /// How many errors.
    pub n: usize,
    /// Root mean square, in the errors' unit.
    pub rms: f64,
    /// Mean, in the errors' unit.
    pub mean: f64,
    /// Largest, in the errors' unit.
    pub max: f64,
}

impl ErrorStats {
    /// The statistics of `errors`; `None` for an empty list.
    pub fn of(errors: &[f64]) -> Option<ErrorStats> {
        let s = trajectory::Statistics::of(errors)?;
        Some(ErrorStats {
            n: errors.len(),
            rms: s.rmse,
            mean: s.mean,
            max: s.max,
        })
    }
}

/// How far each flown point lies from the reference path (cross-track error: a drone that runs
/// late along the path but on it scores zero).
pub fn path_errors(flown: &[Vec3], reference: &[Vec3]) -> Vec<f64> {
    flown
        .iter()
        .map(|p| distance_to_polyline(*p, reference))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovery_counts_from_the_first_frame_after_each_gap() {
        let f = |t: f64, ok: bool| (t, ok);
        let frames = [
            f(0.0, true),
            f(0.1, true),
            // 1 s gap, then two lost frames before a fix.
            f(1.1, false),
            f(1.2, false),
            f(1.3, true),
            // A short gap is not an outage.
            f(1.6, true),
            // A gap after which nothing localizes.
            f(3.0, false),
        ];
        let r = recovery_after_gaps(&frames, 0.5);
        assert_eq!(r.len(), 2);
        assert!((r[0].unwrap() - 0.2).abs() < 1e-9);
        assert_eq!(r[1], None);
        assert!(recovery_after_gaps(&[], 0.5).is_empty());
    }

    #[test]
    fn statistics_and_path_distance() {
        let s = ErrorStats::of(&[3.0, 4.0]).unwrap();
        assert!((s.rms - (12.5f64).sqrt()).abs() < 1e-12);
        assert_eq!(s.max, 4.0);
        assert!(ErrorStats::of(&[]).is_none());
        let path = [
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(1.0, 1.0, 0.0),
        ];
        let e = path_errors(
            &[
                Vec3::new(0.5, 0.1, 0.0),
                Vec3::new(1.2, 0.5, 0.0),
                Vec3::new(1.0, 2.0, 0.0),
            ],
            &path,
        );
        assert!(
            (e[0] - 0.1).abs() < 1e-12 && (e[1] - 0.2).abs() < 1e-12 && (e[2] - 1.0).abs() < 1e-12
        );
    }
}
