//! Maps of several sessions as files (`airswarm map merge`, `map optimize`): [`atlas`]'s merge
//! and optimisation over map files, with their reports as a table or JSON.

use crate::{bail, Context, MappingError};
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

fn load(path: &Path) -> Result<map::Map, MappingError> {
    map::file::load(path).with_context(|| format!("loading {}", path.display()))
}

fn save(map: &map::Map, path: &Path) -> Result<(), MappingError> {
    map::file::save(map, path).with_context(|| format!("writing {}", path.display()))
}

/// What a merge made.
pub struct Merged {
    /// The merged map's file.
    pub out: PathBuf,
    /// Its keyframes.
    pub keyframes: usize,
    /// Its landmarks.
    pub landmarks: usize,
    /// Where each later map went, and the global bundle adjustment.
    pub report: atlas::MergeReport,
}

/// Merges the maps at `paths` (the first gives the world frame) into `out`.
pub fn merge(
    paths: &[PathBuf],
    out: &Path,
    options: &atlas::MergeOptions,
) -> Result<Merged, MappingError> {
    if paths.iter().any(|m| m == out) {
        bail!(
            "--out {} is one of the maps being merged: write elsewhere",
            out.display()
        );
    }
    let maps = paths
        .iter()
        .map(|p| Ok((p.display().to_string(), load(p)?)))
        .collect::<Result<Vec<_>, MappingError>>()?;
    let (map, report) = atlas::merge(maps, options).context("merging the maps")?;
    save(&map, out)?;
    Ok(Merged {
        out: out.to_path_buf(),
        keyframes: map.keyframes.len(),
        landmarks: map.landmarks.len(),
        report,
    })
}

/// One global bundle adjustment of the map at `path`, then culling, into `out`.
pub fn optimize(
    path: &Path,
    out: &Path,
    iterations: usize,
) -> Result<atlas::Adjustment, MappingError> {
    let (map, a) = atlas::optimize(load(path)?, iterations).context("optimizing the map")?;
    save(&map, out)?;
    Ok(a)
}

/// A global bundle adjustment as JSON.
pub fn adjustment_json(a: &atlas::Adjustment) -> serde_json::Value {
    serde_json::json!({
        "keyframes": a.keyframes,
        "landmarks": a.landmarks,
        "observations": a.observations,
        "initial_rms_px": a.initial_rms_px,
        "final_rms_px": a.final_rms_px,
        "outliers": a.outliers,
        "culled_landmarks": a.culled_landmarks,
        "iterations": a.iterations,
    })
}

/// A global bundle adjustment in two lines.
pub fn describe_adjustment(a: &atlas::Adjustment) -> String {
    format!(
        "global BA    {} keyframes, {} landmarks, {} observations, {} iterations\n\
         \x20            reprojection RMS {:.2} px -> {:.2} px; {} outlying observations dropped, {} landmarks culled\n",
        a.keyframes,
        a.landmarks,
        a.observations,
        a.iterations,
        a.initial_rms_px,
        a.final_rms_px,
        a.outliers,
        a.culled_landmarks
    )
}

impl Merged {
    /// The merge as JSON.
    pub fn to_json(&self) -> serde_json::Value {
        let overlaps: Vec<_> = self
            .report
            .overlaps
            .iter()
            .map(|o| {
                let t = o.first_from_added.translation_m;
                serde_json::json!({
                    "map": o.name,
                    "keyframes": o.keyframes,
                    "localized": o.localized,
                    "agreeing": o.agreeing,
                    "translation_m": [t.x, t.y, t.z],
                    "rotation_deg": geometry::rigid::rotation_angle_rad(&o.first_from_added.rotation).to_degrees(),
                    "scale": o.scale,
                    "residual_m": o.residual_m,
                    "fused_landmarks": o.fused_landmarks,
                    "attached_observations": o.attached_observations,
                })
            })
            .collect();
        serde_json::json!({
            "out": self.out.display().to_string(),
            "keyframes": self.keyframes,
            "landmarks": self.landmarks,
            "overlaps": overlaps,
            "adjustment": adjustment_json(&self.report.adjustment),
        })
    }

    /// The merge as a table: a row per later map, the adjustment, what was written.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{:<28} {:>9} {:>9} {:>8} {:>10} {:>8} {:>7} {:>10} {:>6}\n",
            "map",
            "keyframes",
            "localized",
            "agreeing",
            "moved (m)",
            "turn",
            "scale",
            "resid (m)",
            "fused"
        );
        for o in &self.report.overlaps {
            let _ = writeln!(
                out,
                "{:<28} {:>9} {:>9} {:>8} {:>10.3} {:>7.1}° {:>7.4} {:>10.4} {:>6}",
                o.name,
                o.keyframes,
                o.localized,
                o.agreeing,
                o.first_from_added.translation_m.norm(),
                geometry::rigid::rotation_angle_rad(&o.first_from_added.rotation).to_degrees(),
                o.scale,
                o.residual_m,
                o.fused_landmarks
            );
        }
        out.push_str(&describe_adjustment(&self.report.adjustment));
        let _ = writeln!(
            out,
            "wrote {}: {} keyframes, {} landmarks",
            self.out.display(),
            self.keyframes,
            self.landmarks
        );
        out
    }
}
