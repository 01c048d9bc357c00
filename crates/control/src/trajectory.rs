//! References for the controller: waypoint lists with arrival tolerances, time-parameterised
//! trajectories (minimum-jerk quintics between knots, so speed and acceleration are zero at every
//! corner), the built-in letters, formation offsets and trajectory files.

use crate::pd::Target;
use geometry::Vec3;
use std::path::Path;

/// A point to reach, and how close counts as arrived.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Waypoint {
    /// Where to be (world frame) and the heading to hold.
    pub target: Target,
    /// Arrived once within this distance of the target position, m.
    pub tolerance_m: f64,
    /// And within this heading error, degrees.
    pub tolerance_deg: f64,
}

impl Waypoint {
    /// Whether a drone at `position_m` with heading `yaw_deg` is within both tolerances.
    pub fn reached(&self, position_m: Vec3, yaw_deg: f64) -> bool {
        (self.target.position_m - position_m).norm() <= self.tolerance_m
            && geometry::wrap_deg(self.target.yaw_deg - yaw_deg).abs() <= self.tolerance_deg
    }
}

/// One quintic piece from `from` to `to` over `duration_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Piece {
    t0_s: f64,
    duration_s: f64,
    from: Vec3,
    to: Vec3,
}

/// A time-parameterised path through knots at a constant yaw.
#[derive(Debug, Clone, PartialEq)]
pub struct ReferencePath {
    pieces: Vec<Piece>,
    knots: Vec<Vec3>,
    /// The heading held all along, world frame, degrees counter-clockwise.
    pub yaw_deg: f64,
}

/// Why a trajectory could not be built or loaded.
#[derive(Debug, thiserror::Error)]
pub enum ReferencePathError {
    /// Fewer than two distinct points.
    #[error("a trajectory needs at least two points")]
    TooShort,
    /// The peak speed (m/s) is not positive and finite.
    #[error("speed {0} m/s must be positive")]
    BadSpeed(f64),
    /// A trajectory file's contents are wrong.
    #[error("{path}:{line}: {message}")]
    File {
        /// The file.
        path: String,
        /// 1-based line of the bad row; 0 for the whole file (too few points).
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A trajectory file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The underlying I/O error.
        source: std::io::Error,
    },
}

/// Minimum-jerk blend s(u) = 10u^3 - 15u^4 + 6u^5 and its derivative.
fn min_jerk(u: f64) -> (f64, f64) {
    let u = u.clamp(0.0, 1.0);
    let (u2, u3) = (u * u, u * u * u);
    (
        10.0 * u3 - 15.0 * u3 * u + 6.0 * u3 * u2,
        30.0 * u2 - 60.0 * u3 + 30.0 * u2 * u2,
    )
}

impl ReferencePath {
    /// Through `knots` in order, each piece timed so its peak speed is `peak_speed_m_s`
    /// (a minimum-jerk piece peaks at 1.875 times its mean speed).
    pub fn through(
        knots: &[Vec3],
        peak_speed_m_s: f64,
        yaw_deg: f64,
    ) -> Result<ReferencePath, ReferencePathError> {
        if knots.len() < 2 {
            return Err(ReferencePathError::TooShort);
        }
        if !(peak_speed_m_s > 0.0 && peak_speed_m_s.is_finite()) {
            return Err(ReferencePathError::BadSpeed(peak_speed_m_s));
        }
        let mut t = 0.0;
        let mut pieces = Vec::new();
        for w in knots.windows(2) {
            let d = (w[1] - w[0]).norm();
            if d < 1e-9 {
                continue;
            }
            let duration_s = 1.875 * d / peak_speed_m_s;
            pieces.push(Piece {
                t0_s: t,
                duration_s,
                from: w[0],
                to: w[1],
            });
            t += duration_s;
        }
        if pieces.is_empty() {
            return Err(ReferencePathError::TooShort);
        }
        Ok(ReferencePath {
            pieces,
            knots: knots.to_vec(),
            yaw_deg,
        })
    }

    /// Time from the first knot to the last, s.
    pub fn duration_s(&self) -> f64 {
        self.pieces.last().map_or(0.0, |p| p.t0_s + p.duration_s)
    }

    /// The first knot, where the trajectory starts.
    pub fn start(&self) -> Vec3 {
        self.knots[0]
    }

    /// The reference path: the polyline through the knots.
    pub fn knots(&self) -> &[Vec3] {
        &self.knots
    }

    /// Reference position and velocity `t_s` after the start (held at the ends).
    pub fn sample(&self, t_s: f64) -> (Target, Vec3) {
        let i = self
            .pieces
            .partition_point(|p| p.t0_s + p.duration_s < t_s)
            .min(self.pieces.len() - 1);
        let p = &self.pieces[i];
        let u = (t_s - p.t0_s) / p.duration_s;
        let (s, ds) = min_jerk(u);
        let d = p.to - p.from;
        let v = if (0.0..=1.0).contains(&u) {
            d * (ds / p.duration_s)
        } else {
            Vec3::ZERO
        };
        (
            Target {
                position_m: p.from + d * s,
                yaw_deg: self.yaw_deg,
            },
            v,
        )
    }

    /// The same trajectory moved by `offset` (formations).
    pub fn shifted(&self, offset: Vec3) -> ReferencePath {
        let knots: Vec<Vec3> = self.knots.iter().map(|k| *k + offset).collect();
        let pieces = self
            .pieces
            .iter()
            .map(|p| Piece {
                from: p.from + offset,
                to: p.to + offset,
                ..*p
            })
            .collect();
        ReferencePath {
            pieces,
            knots,
            yaw_deg: self.yaw_deg,
        }
    }

    /// Reads a CSV of `x_m,y_m,z_m` rows (a header line is allowed; `#` starts a comment).
    pub fn load_csv(
        path: &Path,
        peak_speed_m_s: f64,
        yaw_deg: f64,
    ) -> Result<ReferencePath, ReferencePathError> {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|source| ReferencePathError::Io {
            path: name.clone(),
            source,
        })?;
        let mut knots = Vec::new();
        for (i, line) in text.lines().enumerate() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty()
                || (knots.is_empty() && line.chars().any(|c| c.is_ascii_alphabetic()))
            {
                continue;
            }
            let v: Result<Vec<f64>, _> = line.split(',').map(|f| f.trim().parse::<f64>()).collect();
            match v {
                Ok(v) if v.len() == 3 && v.iter().all(|x| x.is_finite()) => {
                    knots.push(Vec3::new(v[0], v[1], v[2]))
                }
                _ => {
                    return Err(ReferencePathError::File {
                        path: name,
                        line: i + 1,
                        message: format!("expected x_m,y_m,z_m, got {line:?}"),
                    })
                }
            }
        }
        ReferencePath::through(&knots, peak_speed_m_s, yaw_deg).map_err(|e| match e {
            ReferencePathError::TooShort => ReferencePathError::File {
                path: name,
                line: 0,
                message: "fewer than two points".into(),
            },
            other => other,
        })
    }
}

/// A letter as one continuous stroke in the unit square (u to the right, v up). Strokes that
/// need the pen lifted are joined by retracing part of the letter.
pub fn letter(ch: char) -> Option<Vec<[f64; 2]>> {
    Some(match ch.to_ascii_uppercase() {
        'N' => vec![[0.0, 0.0], [0.0, 1.0], [1.0, 0.0], [1.0, 1.0]],
        'T' => vec![[0.0, 1.0], [1.0, 1.0], [0.5, 1.0], [0.5, 0.0]],
        'U' => vec![
            [0.0, 1.0],
            [0.0, 0.25],
            [0.15, 0.04],
            [0.5, 0.0],
            [0.85, 0.04],
            [1.0, 0.25],
            [1.0, 1.0],
        ],
        'I' => vec![[0.5, 1.0], [0.5, 0.0]],
        'L' => vec![[0.0, 1.0], [0.0, 0.0], [1.0, 0.0]],
        'V' => vec![[0.0, 1.0], [0.5, 0.0], [1.0, 1.0]],
        'Z' => vec![[0.0, 1.0], [1.0, 1.0], [0.0, 0.0], [1.0, 0.0]],
        _ => return None,
    })
}

/// Places a letter upright in the vertical plane through `origin` (its bottom-left corner),
/// `u` along world x and `v` along world z.
pub fn place_letter(stroke: &[[f64; 2]], origin: Vec3, width_m: f64, height_m: f64) -> Vec<Vec3> {
    stroke
        .iter()
        .map(|[u, v]| origin + Vec3::new(u * width_m, 0.0, v * height_m))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::distance_to_polyline as distance_to_path;

    #[test]
    fn minimum_jerk_pieces_stop_at_every_corner() {
        let knots = [
            Vec3::ZERO,
            Vec3::new(1.0, 0.0, 0.0),
            Vec3::new(1.0, 0.0, 1.0),
        ];
        let t = ReferencePath::through(&knots, 0.3, 0.0).unwrap();
        assert!((t.duration_s() - 2.0 * 1.875 / 0.3).abs() < 1e-9);
        let (a, va) = t.sample(0.0);
        assert_eq!(a.position_m, Vec3::ZERO);
        assert_eq!(va, Vec3::ZERO);
        let half = 1.875 / 0.3 / 2.0;
        let (m, vm) = t.sample(half);
        assert!((m.position_m.x - 0.5).abs() < 1e-9);
        assert!((vm.x - 0.3).abs() < 1e-9, "peak speed {vm:?}");
        let (c, vc) = t.sample(1.875 / 0.3);
        assert!((c.position_m - knots[1]).norm() < 1e-9 && vc.norm() < 1e-9);
        let (end, _) = t.sample(1e9);
        assert!((end.position_m - knots[2]).norm() < 1e-12);
        // Every sample lies on the polyline.
        for k in 0..200 {
            let (s, _) = t.sample(t.duration_s() * k as f64 / 199.0);
            assert!(distance_to_path(s.position_m, t.knots()) < 1e-9);
        }
    }

    #[test]
    fn letters_are_placed_upright() {
        for ch in ['N', 'T', 'U'] {
            let pts = place_letter(&letter(ch).unwrap(), Vec3::new(1.0, 2.0, 0.8), 0.6, 0.8);
            assert!(pts.iter().all(|p| p.y == 2.0
                && (0.8..=1.6 + 1e-9).contains(&p.z)
                && (1.0..=1.6 + 1e-9).contains(&p.x)));
            ReferencePath::through(&pts, 0.3, 0.0).unwrap();
        }
        assert!(letter('?').is_none());
    }

    #[test]
    fn waypoints_and_paths() {
        let w = Waypoint {
            target: Target {
                position_m: Vec3::ZERO,
                yaw_deg: 179.0,
            },
            tolerance_m: 0.1,
            tolerance_deg: 5.0,
        };
        assert!(w.reached(Vec3::new(0.05, 0.05, 0.0), -178.0));
        assert!(!w.reached(Vec3::new(0.1, 0.1, 0.0), 179.0));
        let path = [Vec3::ZERO, Vec3::new(1.0, 0.0, 0.0)];
        assert!((distance_to_path(Vec3::new(0.5, 0.2, 0.0), &path) - 0.2).abs() < 1e-12);
        assert!((distance_to_path(Vec3::new(2.0, 0.0, 0.0), &path) - 1.0).abs() < 1e-12);
        let t = ReferencePath::through(&path, 0.5, 0.0)
            .unwrap()
            .shifted(Vec3::new(0.0, 1.0, 0.0));
        assert_eq!(t.start(), Vec3::new(0.0, 1.0, 0.0));
        assert!(ReferencePath::through(&[Vec3::ZERO], 0.3, 0.0).is_err());
        assert!(ReferencePath::through(&path, 0.0, 0.0).is_err());
    }

    #[test]
    fn reads_trajectory_files() {
        let dir = std::env::temp_dir().join(format!("airswarm-traj-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let good = dir.join("good.csv");
        std::fs::write(&good, "x_m,y_m,z_m\n0,0,1\n1,0,1 # corner\n1,1,1\n").unwrap();
        let t = ReferencePath::load_csv(&good, 0.3, 0.0).unwrap();
        assert_eq!(t.knots().len(), 3);
        let bad = dir.join("bad.csv");
        std::fs::write(&bad, "0,0,1\n1,zero,1\n").unwrap();
        match ReferencePath::load_csv(&bad, 0.3, 0.0) {
            Err(ReferencePathError::File { line, .. }) => assert_eq!(line, 2),
            other => panic!("{other:?}"),
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
