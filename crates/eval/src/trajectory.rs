//! Trajectories in the file formats evo reads (TUM, KITTI, EuRoC ground truth), and the absolute
//! and relative pose errors computed the way evo computes them (nearest-timestamp association,
//! Umeyama alignment, the same pose relations and statistics), so our numbers and evo's agree.

pub use geometry::rigid::{rotation_angle_rad, Pose3};
use nalgebra::{Matrix3, Vector3};
use std::fmt;

/// Why a trajectory could not be read or evaluated.
#[derive(Debug, thiserror::Error)]
pub enum TrajectoryError {
    /// A line of the file is malformed.
    #[error("line {line}: {reason}")]
    Parse {
        /// The line number, from 1.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// The file (or the evaluation) has no poses.
    #[error("the trajectory has no poses")]
    Empty,
    /// No pair of stamps lies within `max_diff_s` of each other.
    #[error("found no matching timestamps within {max_diff_s} s")]
    NoMatches {
        /// The largest stamp difference allowed (seconds).
        max_diff_s: f64,
    },
    /// Trajectories to pair by index (one has no stamps) differ in length: reference's and
    /// estimate's pose counts.
    #[error("trajectories must have the same number of poses to pair by index ({0} vs {1})")]
    LengthMismatch(usize, usize),
    /// Too few associated pairs to align.
    #[error("alignment needs at least {need} pose pairs, got {got}")]
    TooFewForAlignment {
        /// Pairs needed.
        need: usize,
        /// Pairs associated.
        got: usize,
    },
    /// Anything else: a degenerate alignment, a bad option or export.
    #[error("{0}")]
    Invalid(String),
}

/// A sequence of poses, stamped (TUM, EuRoC) or only ordered (KITTI).
#[derive(Debug, Clone, Default)]
pub struct Trajectory {
    /// One stamp per pose (seconds); `None` for an unstamped (KITTI) trajectory.
    pub stamps_s: Option<Vec<f64>>,
    /// The poses in order: the tracked frame in the trajectory's world frame (metres).
    pub poses: Vec<Pose3>,
}

/// The file formats, as evo's `tum`, `kitti` and `euroc` subcommands read them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Format {
    /// `t tx ty tz qx qy qz qw` per line, seconds.
    Tum,
    /// 12 numbers per line: a 3x4 `[R|t]` row-major, no stamps.
    Kitti,
    /// EuRoC `state_groundtruth_estimate0/data.csv`: `t_ns, px, py, pz, qw, qx, qy, qz, ...`.
    Euroc,
}

impl std::str::FromStr for Format {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "tum" => Ok(Format::Tum),
            "kitti" => Ok(Format::Kitti),
            "euroc" => Ok(Format::Euroc),
            _ => Err(format!(
                "unknown trajectory format {s:?} (tum, kitti, euroc)"
            )),
        }
    }
}

fn numbers(line: &str, separators: &[char], line_no: usize) -> Result<Vec<f64>, TrajectoryError> {
    line.split(|c: char| separators.contains(&c))
        .map(str::trim)
        .filter(|s| !s.is_empty())
        .map(|s| {
            s.parse::<f64>().map_err(|_| TrajectoryError::Parse {
                line: line_no,
                reason: format!("{s:?} is not a number"),
            })
        })
        .collect()
}

impl Trajectory {
    /// Reads a trajectory file's text in `format`; blank lines and `#` comments are skipped.
    pub fn parse(text: &str, format: Format) -> Result<Trajectory, TrajectoryError> {
        let mut stamps = Vec::new();
        let mut poses = Vec::new();
        for (i, raw) in text.lines().enumerate() {
            let line_no = i + 1;
            let line = raw.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            let bad = |reason: String| TrajectoryError::Parse {
                line: line_no,
                reason,
            };
            match format {
                Format::Tum => {
                    let v = numbers(line, &[' ', '\t', ','], line_no)?;
                    if v.len() != 8 {
                        return Err(bad(format!(
                            "TUM lines have 8 numbers (t tx ty tz qx qy qz qw), found {}",
                            v.len()
                        )));
                    }
                    let pose = Pose3::from_quaternion(
                        Vector3::new(v[1], v[2], v[3]),
                        v[7],
                        v[4],
                        v[5],
                        v[6],
                    )
                    .ok_or_else(|| bad("zero quaternion".into()))?;
                    stamps.push(v[0]);
                    poses.push(pose);
                }
                Format::Kitti => {
                    let v = numbers(line, &[' ', '\t'], line_no)?;
                    if v.len() != 12 {
                        return Err(bad(format!(
                            "KITTI lines have 12 numbers (3x4 row-major), found {}",
                            v.len()
                        )));
                    }
                    let rotation =
                        Matrix3::new(v[0], v[1], v[2], v[4], v[5], v[6], v[8], v[9], v[10]);
                    poses.push(Pose3 {
                        rotation,
                        translation_m: Vector3::new(v[3], v[7], v[11]),
                    });
                }
                Format::Euroc => {
                    let v = numbers(line, &[','], line_no)?;
                    if v.len() < 8 {
                        return Err(bad(format!(
                            "EuRoC lines start with t_ns, p xyz, q wxyz (8 numbers), found {}",
                            v.len()
                        )));
                    }
                    let pose = Pose3::from_quaternion(
                        Vector3::new(v[1], v[2], v[3]),
                        v[4],
                        v[5],
                        v[6],
                        v[7],
                    )
                    .ok_or_else(|| bad("zero quaternion".into()))?;
                    stamps.push(v[0] / 1e9);
                    poses.push(pose);
                }
            }
        }
        if poses.is_empty() {
            return Err(TrajectoryError::Empty);
        }
        let stamps_s = (format != Format::Kitti).then_some(stamps);
        Ok(Trajectory { stamps_s, poses })
    }

    /// TUM text: `t tx ty tz qx qy qz qw`, one pose per line.
    pub fn to_tum(&self) -> String {
        let mut out = String::new();
        for (i, p) in self.poses.iter().enumerate() {
            let t = self.stamps_s.as_ref().map_or(i as f64, |s| s[i]);
            let [w, x, y, z] = p.quaternion_wxyz();
            let tr = p.translation_m;
            out.push_str(&format!(
                "{t:.9} {:.9} {:.9} {:.9} {x:.9} {y:.9} {z:.9} {w:.9}\n",
                tr.x, tr.y, tr.z
            ));
        }
        out
    }

    fn select(&self, ids: &[usize]) -> Trajectory {
        Trajectory {
            stamps_s: self
                .stamps_s
                .as_ref()
                .map(|s| ids.iter().map(|&i| s[i]).collect()),
            poses: ids.iter().map(|&i| self.poses[i]).collect(),
        }
    }
}

/// evo's `matching_time_indices`: for each stamp of `a`, the closest stamp of `b` within
/// `max_diff_s` (binary search when `b` is sorted, a linear scan otherwise; ties go to the
/// earlier).
fn matching_time_indices(a: &[f64], b: &[f64], max_diff_s: f64) -> (Vec<usize>, Vec<usize>) {
    let (mut ia, mut ib) = (Vec::new(), Vec::new());
    if b.is_empty() {
        return (ia, ib);
    }
    let sorted = b.windows(2).all(|w| w[1] >= w[0]);
    for (i, &t) in a.iter().enumerate() {
        if !sorted {
            let (j, d) = b.iter().enumerate().map(|(j, &s)| (j, (s - t).abs())).fold(
                (0, f64::INFINITY),
                |best, x| if x.1 < best.1 { x } else { best },
            );
            if d <= max_diff_s {
                ia.push(i);
                ib.push(j);
            }
            continue;
        }
        if t < b[0] - max_diff_s || t > b[b.len() - 1] + max_diff_s {
            continue;
        }
        // numpy's searchsorted(side="right"), clamped.
        let j = b.partition_point(|&s| s <= t).min(b.len() - 1);
        let upper = b[j] - t;
        let lower = if j > 0 { t - b[j - 1] } else { f64::INFINITY };
        if upper <= max_diff_s && upper < lower {
            ia.push(i);
            ib.push(j);
        } else if lower <= max_diff_s && lower <= upper {
            ia.push(i);
            ib.push(j - 1);
        }
    }
    (ia, ib)
}

/// Pairs the poses of two trajectories: by nearest timestamp (starting from the shorter, as evo
/// does) when both are stamped, by index otherwise.
pub fn associate(
    reference: &Trajectory,
    estimate: &Trajectory,
    max_diff_s: f64,
) -> Result<(Trajectory, Trajectory), TrajectoryError> {
    match (&reference.stamps_s, &estimate.stamps_s) {
        (Some(sr), Some(se)) => {
            let second_longer = se.len() > sr.len();
            let (short, long) = if second_longer { (sr, se) } else { (se, sr) };
            let (is, il) = matching_time_indices(short, long, max_diff_s);
            if is.is_empty() {
                return Err(TrajectoryError::NoMatches { max_diff_s });
            }
            let (ir, ie) = if second_longer { (is, il) } else { (il, is) };
            Ok((reference.select(&ir), estimate.select(&ie)))
        }
        _ => {
            if reference.poses.len() != estimate.poses.len() {
                return Err(TrajectoryError::LengthMismatch(
                    reference.poses.len(),
                    estimate.poses.len(),
                ));
            }
            Ok((reference.clone(), estimate.clone()))
        }
    }
}

/// Umeyama's least-squares similarity from points `x` onto points `y`: `(R, t, c)` with
/// `y ~ c R x + t` (c = 1 unless `with_scale`). The same algebra as evo's `umeyama_alignment`.
pub fn umeyama(
    x: &[Vector3<f64>],
    y: &[Vector3<f64>],
    with_scale: bool,
) -> Option<(Matrix3<f64>, Vector3<f64>, f64)> {
    let n = x.len();
    if n == 0 || n != y.len() {
        return None;
    }
    let nf = n as f64;
    let mean_x = x.iter().sum::<Vector3<f64>>() / nf;
    let mean_y = y.iter().sum::<Vector3<f64>>() / nf;
    let sigma_x = x.iter().map(|p| (p - mean_x).norm_squared()).sum::<f64>() / nf;
    let mut cov = Matrix3::zeros();
    for (px, py) in x.iter().zip(y) {
        cov += (py - mean_y) * (px - mean_x).transpose();
    }
    cov /= nf;
    let svd = cov.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let mut s = Matrix3::identity();
    if u.determinant() * v_t.determinant() < 0.0 {
        s[(2, 2)] = -1.0;
    }
    let r = u * s * v_t;
    let c = if with_scale {
        if sigma_x <= 0.0 {
            return None;
        }
        (Matrix3::from_diagonal(&svd.singular_values) * s).trace() / sigma_x
    } else {
        1.0
    };
    let t = mean_y - c * (r * mean_x);
    Some((r, t, c))
}

/// How the estimate is aligned onto the reference before errors are taken (evo's `-a`, `-s`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Alignment {
    /// Not aligned: both are taken in their own frames as they are.
    None,
    /// A rigid transform (rotation and translation), fitted by Umeyama to the positions.
    Se3,
    /// A rigid transform and a scale (a monocular estimate's unknown scale).
    Sim3,
}

impl std::str::FromStr for Alignment {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "none" => Ok(Alignment::None),
            "se3" => Ok(Alignment::Se3),
            "sim3" => Ok(Alignment::Sim3),
            _ => Err(format!("unknown alignment {s:?} (none, se3, sim3)")),
        }
    }
}

/// Which part of the pose error is measured (evo's `--pose_relation`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Relation {
    /// Translation error, metres.
    Trans,
    /// Chordal rotation error `||R - I||_F` (unitless).
    Rot,
    /// `||E - I||_F` of the 4x4 error.
    Full,
    /// Rotation angle of the error, degrees.
    AngleDeg,
    /// Rotation angle of the error, radians.
    AngleRad,
}

impl std::str::FromStr for Relation {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "trans" | "trans_part" => Ok(Relation::Trans),
            "rot" | "rot_part" => Ok(Relation::Rot),
            "full" => Ok(Relation::Full),
            "angle_deg" => Ok(Relation::AngleDeg),
            "angle_rad" => Ok(Relation::AngleRad),
            _ => Err(format!(
                "unknown pose relation {s:?} (trans, rot, full, angle_deg, angle_rad)"
            )),
        }
    }
}

/// How an APE or RPE is computed (evo's options); the default is evo's.
#[derive(Debug, Clone, Copy)]
pub struct Options {
    /// Alignment of the estimate onto the reference.
    pub alignment: Alignment,
    /// The part of the pose error measured.
    pub relation: Relation,
    /// Largest stamp difference of an associated pair.
    pub max_diff_s: f64,
    /// RPE only: the index distance of a relative pair.
    pub delta_frames: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            alignment: Alignment::None,
            relation: Relation::Trans,
            max_diff_s: 0.01,
            delta_frames: 1,
        }
    }
}

/// The statistics evo prints, under evo's names (`std` is the population deviation).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Statistics {
    /// Root mean square error.
    pub rmse: f64,
    /// Mean error.
    pub mean: f64,
    /// Median error (mean of the middle two for an even count).
    pub median: f64,
    /// Population standard deviation.
    pub std: f64,
    /// Smallest error.
    pub min: f64,
    /// Largest error.
    pub max: f64,
    /// Sum of squared errors.
    pub sse: f64,
}

impl Statistics {
    /// The statistics of `errors` (in their unit); `None` for an empty list.
    pub fn of(errors: &[f64]) -> Option<Statistics> {
        if errors.is_empty() {
            return None;
        }
        let n = errors.len() as f64;
        let sse: f64 = errors.iter().map(|e| e * e).sum();
        let mean = errors.iter().sum::<f64>() / n;
        let mut sorted = errors.to_vec();
        sorted.sort_by(f64::total_cmp);
        let m = sorted.len();
        let median = if m % 2 == 1 {
            sorted[m / 2]
        } else {
            (sorted[m / 2 - 1] + sorted[m / 2]) / 2.0
        };
        let std = (errors.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / n).sqrt();
        Some(Statistics {
            rmse: (sse / n).sqrt(),
            mean,
            median,
            std,
            min: sorted[0],
            max: sorted[m - 1],
            sse,
        })
    }
}

/// One APE or RPE result.
#[derive(Debug, Clone, serde::Serialize)]
pub struct Evaluation {
    /// Associated pose pairs (for RPE: the pairs the relative errors were taken over).
    pub pairs: usize,
    /// Scale of the alignment (1 unless Sim(3)).
    pub scale: f64,
    /// Statistics of the errors, in the relation's unit.
    #[serde(flatten)]
    pub statistics: Statistics,
    /// The error of each pair, in order.
    #[serde(skip)]
    pub errors: Vec<f64>,
}

impl fmt::Display for Evaluation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let s = &self.statistics;
        writeln!(f, "pairs   {}", self.pairs)?;
        writeln!(f, "scale   {:.6}", self.scale)?;
        for (name, v) in [
            ("rmse", s.rmse),
            ("mean", s.mean),
            ("median", s.median),
            ("std", s.std),
            ("min", s.min),
            ("max", s.max),
            ("sse", s.sse),
        ] {
            writeln!(f, "{name:<7} {v:.6}")?;
        }
        Ok(())
    }
}

/// Associates, then aligns the estimate onto the reference (positions only, as evo does).
fn prepare(
    reference: &Trajectory,
    estimate: &Trajectory,
    opts: &Options,
) -> Result<(Trajectory, Trajectory, f64), TrajectoryError> {
    let (r, mut e) = associate(reference, estimate, opts.max_diff_s)?;
    let mut scale = 1.0;
    if opts.alignment != Alignment::None {
        let need = 3;
        if r.poses.len() < need {
            return Err(TrajectoryError::TooFewForAlignment {
                need,
                got: r.poses.len(),
            });
        }
        let x: Vec<_> = e.poses.iter().map(|p| p.translation_m).collect();
        let y: Vec<_> = r.poses.iter().map(|p| p.translation_m).collect();
        let (rot, t, c) = umeyama(&x, &y, opts.alignment == Alignment::Sim3).ok_or_else(|| {
            TrajectoryError::Invalid("alignment failed: degenerate positions".into())
        })?;
        scale = c;
        for p in &mut e.poses {
            *p = Pose3 {
                rotation: rot * p.rotation,
                translation_m: rot * (p.translation_m * c) + t,
            };
        }
    }
    Ok((r, e, scale))
}

fn relation_error(e: &Pose3, relation: Relation) -> f64 {
    match relation {
        Relation::Trans => e.translation_m.norm(),
        Relation::Rot => (e.rotation - Matrix3::identity()).norm(),
        Relation::Full => e.distance_from_identity(),
        Relation::AngleRad => rotation_angle_rad(&e.rotation),
        Relation::AngleDeg => rotation_angle_rad(&e.rotation).to_degrees(),
    }
}

fn finish(errors: Vec<f64>, scale: f64) -> Result<Evaluation, TrajectoryError> {
    let statistics = Statistics::of(&errors).ok_or(TrajectoryError::Empty)?;
    Ok(Evaluation {
        pairs: errors.len(),
        scale,
        statistics,
        errors,
    })
}

/// Absolute pose error: per pair, `E = T_est^-1 T_ref` (translation: `|p_est - p_ref|`).
pub fn ape(
    reference: &Trajectory,
    estimate: &Trajectory,
    opts: &Options,
) -> Result<Evaluation, TrajectoryError> {
    let (r, e, scale) = prepare(reference, estimate, opts)?;
    let errors = r
        .poses
        .iter()
        .zip(&e.poses)
        .map(|(pr, pe)| match opts.relation {
            Relation::Trans => (pe.translation_m - pr.translation_m).norm(),
            rel => relation_error(&pe.inverse().compose(pr), rel),
        })
        .collect();
    finish(errors, scale)
}

/// The clock offset found between an estimate and its reference (two unsynchronised clocks,
/// as a camera's and a motion-capture take's), and the APE at it.
#[derive(Debug, Clone, serde::Serialize)]
pub struct OffsetSearch {
    /// Added to the estimate's stamps to put them on the reference's clock.
    pub offset_s: f64,
    /// The APE with the estimate shifted by `offset_s`.
    pub evaluation: Evaluation,
}

/// Searches `offset_s` within `range_s` of the offset that starts both together (0.05 s steps,
/// then 0.002 s around the best; a recording stamped in Unix time against a take that starts
/// at 0 is thus searched where they overlap) for the smallest APE rmse, among offsets that pair at least 90 % of the estimate's poses (a
/// shift that pairs only a few could otherwise fit them alone).
pub fn ape_with_offset(
    reference: &Trajectory,
    estimate: &Trajectory,
    opts: &Options,
    range_s: f64,
) -> Result<OffsetSearch, TrajectoryError> {
    let Some(stamps) = &estimate.stamps_s else {
        return Err(TrajectoryError::Invalid(
            "a clock offset is searched only between stamped trajectories".into(),
        ));
    };
    if !(range_s.is_finite() && range_s >= 0.0) {
        return Err(TrajectoryError::Invalid(format!(
            "offset range {range_s} s is not a non-negative number"
        )));
    }
    let shifted = |offset_s: f64| Trajectory {
        stamps_s: Some(stamps.iter().map(|t| t + offset_s).collect()),
        poses: estimate.poses.clone(),
    };
    let need = (0.9 * estimate.poses.len() as f64).ceil() as usize;
    let at = |offset_s: f64| -> Option<Evaluation> {
        ape(reference, &shifted(offset_s), opts)
            .ok()
            .filter(|e| e.pairs >= need)
    };
    let mut best: Option<(f64, Evaluation)> = None;
    let consider = |offset_s: f64, best: &mut Option<(f64, Evaluation)>| {
        if let Some(e) = at(offset_s) {
            if best
                .as_ref()
                .is_none_or(|b| e.statistics.rmse < b.1.statistics.rmse)
            {
                *best = Some((offset_s, e));
            }
        }
    };
    let centre = match (&reference.stamps_s, stamps.first()) {
        (Some(r), Some(e)) if !r.is_empty() => r[0] - e,
        _ => 0.0,
    };
    let coarse = (range_s / 0.05).ceil() as i64;
    for k in -coarse..=coarse {
        consider(
            centre + (k as f64 * 0.05).clamp(-range_s, range_s),
            &mut best,
        );
    }
    if let Some(centre) = best.as_ref().map(|b| b.0) {
        for k in -25..=25 {
            consider(centre + k as f64 * 0.002, &mut best);
        }
    }
    let (offset_s, evaluation) = best.ok_or(TrajectoryError::NoMatches {
        max_diff_s: opts.max_diff_s,
    })?;
    Ok(OffsetSearch {
        offset_s,
        evaluation,
    })
}

/// Relative pose error over consecutive pairs `delta_frames` apart:
/// `E = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j)` with Q the reference and P the estimate.
pub fn rpe(
    reference: &Trajectory,
    estimate: &Trajectory,
    opts: &Options,
) -> Result<Evaluation, TrajectoryError> {
    if opts.delta_frames == 0 {
        return Err(TrajectoryError::Invalid(
            "delta must be at least 1 frame".into(),
        ));
    }
    let (r, e, scale) = prepare(reference, estimate, opts)?;
    let ids: Vec<usize> = (0..e.poses.len()).step_by(opts.delta_frames).collect();
    let errors: Vec<f64> = ids
        .windows(2)
        .map(|w| {
            let (i, j) = (w[0], w[1]);
            let q = r.poses[i].inverse().compose(&r.poses[j]);
            let p = e.poses[i].inverse().compose(&e.poses[j]);
            relation_error(&q.inverse().compose(&p), opts.relation)
        })
        .collect();
    if errors.is_empty() {
        return Err(TrajectoryError::Invalid(format!(
            "no pose pairs {} frames apart",
            opts.delta_frames
        )));
    }
    finish(errors, scale)
}

/// Two trajectory files compared as `evo_ape` / `evo_rpe` compare them.
#[derive(Debug, Clone)]
pub struct FileComparison<'a> {
    /// The reference (ground truth).
    pub reference: &'a std::path::Path,
    /// The estimate.
    pub estimate: &'a std::path::Path,
    /// Both TUM, both KITTI, or a EuRoC csv reference against a TUM estimate.
    pub format: Format,
    /// The reference is an OptiTrack Motive CSV export: this rigid body's track.
    pub motive_body: Option<&'a str>,
    /// Alignment, relation, association and RPE step.
    pub options: Options,
    /// RPE instead of APE.
    pub relative: bool,
    /// APE only: search the estimate's clock offset within this many seconds.
    pub search_offset_s: Option<f64>,
}

impl<'a> FileComparison<'a> {
    /// The APE of `estimate` against `reference`, both TUM, with evo's default options.
    pub fn ape(reference: &'a std::path::Path, estimate: &'a std::path::Path) -> Self {
        FileComparison {
            reference,
            estimate,
            format: Format::Tum,
            motive_body: None,
            options: Options::default(),
            relative: false,
            search_offset_s: None,
        }
    }
}

/// What `compare_files` found; as JSON, the one it holds.
#[derive(Debug, Clone, serde::Serialize)]
#[serde(untagged)]
pub enum Comparison {
    /// The APE or RPE.
    Evaluation(Evaluation),
    /// The APE at the clock offset found.
    Offset(OffsetSearch),
}

impl std::fmt::Display for Comparison {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Comparison::Evaluation(e) => write!(f, "{e}"),
            Comparison::Offset(o) => write!(
                f,
                "offset  {:.3} s (added to the estimate's stamps)\n{}",
                o.offset_s, o.evaluation
            ),
        }
    }
}

fn read_file(path: &std::path::Path, format: Format) -> Result<Trajectory, TrajectoryError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| TrajectoryError::Invalid(format!("reading {}: {e}", path.display())))?;
    Trajectory::parse(&text, format)
        .map_err(|e| TrajectoryError::Invalid(format!("reading {}: {e}", path.display())))
}

/// Reads both files and evaluates them; with a Motive reference, also says how many of its
/// frames lacked the body (skipped).
pub fn compare_files(c: &FileComparison) -> Result<(Comparison, usize), TrajectoryError> {
    let (reference_format, estimate_format) = match c.format {
        Format::Tum => (Format::Tum, Format::Tum),
        Format::Kitti => (Format::Kitti, Format::Kitti),
        Format::Euroc => (Format::Euroc, Format::Tum),
    };
    let (reference, untracked) = match c.motive_body {
        Some(body) => {
            let text = std::fs::read_to_string(c.reference).map_err(|e| {
                TrajectoryError::Invalid(format!("reading {}: {e}", c.reference.display()))
            })?;
            let b = crate::motive::parse(&text, body).map_err(|e| {
                TrajectoryError::Invalid(format!("reading {}: {e}", c.reference.display()))
            })?;
            (b.trajectory, b.untracked_frames)
        }
        None => (read_file(c.reference, reference_format)?, 0),
    };
    let estimate = read_file(c.estimate, estimate_format)?;
    let found = match (c.search_offset_s, c.relative) {
        (Some(_), true) => {
            return Err(TrajectoryError::Invalid(
                "a clock offset is searched for APE only".into(),
            ))
        }
        (Some(range_s), false) => {
            Comparison::Offset(ape_with_offset(&reference, &estimate, &c.options, range_s)?)
        }
        (None, true) => Comparison::Evaluation(rpe(&reference, &estimate, &c.options)?),
        (None, false) => Comparison::Evaluation(ape(&reference, &estimate, &c.options)?),
    };
    Ok((found, untracked))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::UnitQuaternion;

    fn tum(lines: &[(f64, [f64; 3], f64)]) -> Trajectory {
        let text: String = lines
            .iter()
            .map(|(t, p, yaw)| {
                format!(
                    "{t} {} {} {} 0 0 {} {}\n",
                    p[0],
                    p[1],
                    p[2],
                    (yaw / 2.0).sin(),
                    (yaw / 2.0).cos()
                )
            })
            .collect();
        Trajectory::parse(&text, Format::Tum).unwrap()
    }

    #[test]
    fn association_takes_the_nearest_stamp_within_the_limit() {
        let (a, b) =
            matching_time_indices(&[0.0, 1.0, 2.0, 5.0], &[0.004, 0.995, 1.006, 2.02], 0.01);
        assert_eq!(a, vec![0, 1]);
        assert_eq!(b, vec![0, 1]);
        // Unsorted second list: linear scan finds the same.
        let (a, b) = matching_time_indices(&[1.0], &[3.0, 1.001, 0.0], 0.01);
        assert_eq!((a, b), (vec![0], vec![1]));
    }

    #[test]
    fn umeyama_recovers_a_similarity() {
        let rot = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1)
            .to_rotation_matrix()
            .into_inner();
        let t = Vector3::new(1.0, -2.0, 0.5);
        let x: Vec<_> = [
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 2.0, 0.0],
            [0.0, 0.0, 3.0],
            [1.0, 1.0, 1.0],
        ]
        .iter()
        .map(|p| Vector3::new(p[0], p[1], p[2]))
        .collect();
        let y: Vec<_> = x.iter().map(|p| rot * p * 2.5 + t).collect();
        let (r, tt, c) = umeyama(&x, &y, true).unwrap();
        assert!((r - rot).norm() < 1e-9 && (tt - t).norm() < 1e-9 && (c - 2.5).abs() < 1e-9);
    }

    #[test]
    fn ape_and_rpe_of_a_shifted_copy() {
        let gt = tum(&[
            (0.0, [0.0, 0.0, 0.0], 0.0),
            (1.0, [1.0, 0.0, 0.0], 0.5),
            (2.0, [1.0, 1.0, 0.0], 1.0),
            (3.0, [0.0, 1.0, 1.0], 1.5),
        ]);
        let mut est = gt.clone();
        for p in &mut est.poses {
            p.translation_m += Vector3::new(0.1, 0.0, 0.0);
        }
        let o = Options::default();
        let a = ape(&gt, &est, &o).unwrap();
        assert_eq!(a.pairs, 4);
        assert!((a.statistics.rmse - 0.1).abs() < 1e-12);
        let aligned = ape(
            &gt,
            &est,
            &Options {
                alignment: Alignment::Se3,
                ..o
            },
        )
        .unwrap();
        assert!(aligned.statistics.rmse < 1e-9);
        // A constant world offset leaves every relative motion unchanged.
        let r = rpe(&gt, &est, &o).unwrap();
        assert_eq!(r.pairs, 3);
        assert!(r.statistics.max < 1e-12);
    }

    #[test]
    fn bad_lines_are_reported_with_their_number() {
        let e = Trajectory::parse("# header\n0 1 2 3 0 0 0 1\n1 2 x 4 0 0 0 1\n", Format::Tum)
            .unwrap_err();
        assert!(e.to_string().starts_with("line 3"), "{e}");
        assert!(matches!(
            Trajectory::parse("1 2 3\n", Format::Kitti),
            Err(TrajectoryError::Parse { line: 1, .. })
        ));
        assert!(matches!(
            Trajectory::parse("# nothing\n", Format::Tum),
            Err(TrajectoryError::Empty)
        ));
        assert!(Trajectory::parse("0 0 0 0 0 0 0 0\n", Format::Tum).is_err());
    }
}
