//! Evaluation of flights: how far a flown path is from its reference, and the plots people look
//! at (SVG, written by hand: no plotting stack to build).
//!
//! It knows paths as point lists, nothing of drones or links.

pub mod plot;
pub mod trajectory;

use geometry::{distance_to_polyline, Vec3};

/// Summary statistics of a list of errors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ErrorStats {
    pub n: usize,
    pub rms: f64,
    pub mean: f64,
    pub max: f64,
}

impl ErrorStats {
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
