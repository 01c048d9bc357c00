//! The prior map without SLAM: built from a recording at its ground-truth poses
//! (`airswarm map build`), moved into the lab's frame by a transform or by points known in both
//! (`map align`), and described (`map info`).

use crate::sequence::RecordedSequence;
use crate::{bail, Context, MappingError};
use geometry::rigid::Pose3;
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// What `build` made.
#[derive(Debug, Clone)]
pub struct Built {
    /// Keyframes in the map.
    pub keyframes: usize,
    /// Landmarks in the map.
    pub landmarks: usize,
    /// Observations per landmark, on average.
    pub observations_per_landmark: f64,
    /// Words of its vocabulary.
    pub words: usize,
    /// The file's size.
    pub bytes: u64,
    /// Wall time.
    pub seconds: f64,
    /// Frames skipped for want of their right image or depth.
    pub skipped_no_second_image: usize,
    /// Frames skipped for want of ground truth.
    pub skipped_no_pose: usize,
}

impl Built {
    /// What was skipped (one line each, when any was) and then the map written to `out`.
    pub fn describe(&self, out: &Path) -> String {
        let mut text = String::new();
        if self.skipped_no_second_image > 0 {
            text += &format!(
                "skipped {} frames without their right image or depth\n",
                self.skipped_no_second_image
            );
        }
        if self.skipped_no_pose > 0 {
            text += &format!(
                "skipped {} frames without ground truth (TUM's first frames precede its ground truth)\n",
                self.skipped_no_pose
            );
        }
        text + &format!(
            "map {}: {} keyframes, {} landmarks ({:.1} observations each), {} words, {:.1} MiB, {:.1} s\n",
            out.display(),
            self.keyframes,
            self.landmarks,
            self.observations_per_landmark,
            self.words,
            self.bytes as f64 / (1 << 20) as f64,
            self.seconds
        )
    }
}

/// Builds a map of `seq` at its ground-truth poses (a TUM folder's own when `seq.gt` is unset)
/// into `out`, reusing `vocabulary`'s words when given.
pub fn build(
    seq: &RecordedSequence,
    out: &Path,
    vocabulary: Option<&Path>,
    features: usize,
    progress: &dyn crate::session::SessionProgress,
) -> Result<Built, MappingError> {
    let mut options = map::build::BuildOptions::default();
    options.orb.features = features;
    let vocabulary = match vocabulary {
        Some(p) => Some(
            map::file::load(p)
                .with_context(|| format!("loading the vocabulary's map {}", p.display()))?
                .vocabulary,
        ),
        None => None,
    };
    let recording = seq.recording()?;
    let gt = match (&seq.gt, &recording) {
        (Some(p), _) => Some(dataset::read_ground_truth(p).context("the ground truth")?),
        (None, recording::Recording::Tum { .. }) => None,
        (None, _) => bail!("map build places frames at their ground truth: give --gt FILE"),
    };
    let started = Instant::now();
    progress.finishing("mapping");
    let mut shown = 0;
    let surveyed = survey::survey(
        &recording,
        gt.as_ref(),
        &seq.frames,
        options,
        vocabulary,
        &mut |done, of, rep| {
            if shown == 0 {
                progress.start(Some(of as u64));
            }
            for _ in shown..done {
                progress.frame(Some(format!("{} points, {} fused", rep.points, rep.fused)));
            }
            shown = shown.max(done);
        },
    )
    .context("building the map")?;
    progress.done();
    let map = surveyed.map;
    map::file::save(&map, out).with_context(|| format!("writing {}", out.display()))?;
    let observations: usize = map.landmarks.iter().map(|l| l.observations.len()).sum();
    Ok(Built {
        keyframes: map.keyframes.len(),
        landmarks: map.landmarks.len(),
        observations_per_landmark: observations as f64 / map.landmarks.len().max(1) as f64,
        words: map.vocabulary.words(),
        bytes: std::fs::metadata(out).map(|m| m.len()).unwrap_or(0),
        seconds: started.elapsed().as_secs_f64(),
        skipped_no_second_image: surveyed.skipped.no_second_image,
        skipped_no_pose: surveyed.skipped.no_pose,
    })
}

/// How `align` moves a map.
#[derive(Debug, Clone)]
pub enum Placement {
    /// `x,y,z,yaw_deg`: where the map's origin goes and how far it turns about z.
    Transform(String),
    /// A file of `name map_x map_y map_z lab_x lab_y lab_z` lines (metres; `#` comments).
    Points(std::path::PathBuf),
}

/// Moves the map at `path` into the lab's frame and writes it to `out`; returns, for points,
/// how many were fitted and the worst residual (metres).
pub fn align(
    path: &Path,
    out: &Path,
    how: &Placement,
) -> Result<Option<(usize, f64)>, MappingError> {
    let mut m = map::file::load(path).with_context(|| format!("loading {}", path.display()))?;
    let (lab_from_map, fit) = match how {
        Placement::Transform(t) => (parse_transform(t)?, None),
        Placement::Points(p) => {
            let (pose, n, worst) = fit_points(p)?;
            (pose, Some((n, worst)))
        }
    };
    m.transform(&lab_from_map);
    map::file::save(&m, out).with_context(|| format!("writing {}", out.display()))?;
    Ok(fit)
}

fn parse_transform(t: &str) -> Result<Pose3, MappingError> {
    let v: Vec<f64> = t
        .split(',')
        .map(|s| s.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .context("--transform wants x,y,z,yaw_deg")?;
    let [x, y, z, yaw_deg] = v[..] else {
        bail!("--transform wants 4 numbers: x,y,z,yaw_deg");
    };
    Ok(Pose3 {
        rotation: nalgebra::Rotation3::from_euler_angles(0.0, 0.0, yaw_deg.to_radians())
            .into_inner(),
        translation_m: nalgebra::Vector3::new(x, y, z),
    })
}

fn fit_points(p: &Path) -> Result<(Pose3, usize, f64), MappingError> {
    let text = std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?;
    let (mut from, mut to) = (Vec::new(), Vec::new());
    for (n, line) in text.lines().enumerate() {
        let line = line.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let v: Vec<f64> = line
            .split_whitespace()
            .skip(1)
            .map(str::parse)
            .collect::<Result<_, _>>()
            .with_context(|| format!("{} line {}: not a number", p.display(), n + 1))?;
        let [a, b, c, d, e, f] = v[..] else {
            bail!(
                "{} line {}: want name map_x map_y map_z lab_x lab_y lab_z",
                p.display(),
                n + 1
            );
        };
        from.push(nalgebra::Vector3::new(a, b, c));
        to.push(nalgebra::Vector3::new(d, e, f));
    }
    if from.len() < 3 {
        bail!(
            "{}: need 3 or more points, found {}",
            p.display(),
            from.len()
        );
    }
    let (r, t, _) = eval::trajectory::umeyama(&from, &to, false)
        .context("the points are degenerate (collinear?)")?;
    let fit = Pose3 {
        rotation: r,
        translation_m: t,
    };
    let worst = from
        .iter()
        .zip(&to)
        .map(|(a, b)| (fit.transform_point(*a) - b).norm())
        .fold(0.0, f64::max);
    Ok((fit, from.len(), worst))
}

/// What the map at `path` holds, a line per figure.
pub fn info(path: &Path) -> Result<String, MappingError> {
    let m = map::file::load(path).with_context(|| format!("loading {}", path.display()))?;
    let observations: usize = m.landmarks.iter().map(|l| l.observations.len()).sum();
    let mut out = String::new();
    let _ = writeln!(out, "source          {}", m.info.source);
    let _ = writeln!(out, "created by      {}", m.info.created_by);
    let _ = writeln!(out, "keyframes       {}", m.keyframes.len());
    let _ = writeln!(
        out,
        "landmarks       {} ({:.1} observations each)",
        m.landmarks.len(),
        observations as f64 / m.landmarks.len().max(1) as f64
    );
    let _ = writeln!(
        out,
        "vocabulary      {} words (branching {}, depth {})",
        m.vocabulary.words(),
        m.vocabulary.branching(),
        m.vocabulary.depth()
    );
    let _ = writeln!(
        out,
        "memory          {:.1} KiB per keyframe",
        m.bytes_per_keyframe() as f64 / 1024.0
    );
    Ok(out)
}
