//! `airswarm map merge` and `airswarm map optimize`: arguments to [`atlas`] options, and the
//! tables of what they did.

use anyhow::{bail, Context, Result};
use clap::Args;
use std::path::{Path, PathBuf};

#[derive(Args, Debug)]
pub struct MergeArgs {
    /// The maps, the first giving the world frame.
    #[arg(required = true, num_args = 2..)]
    pub maps: Vec<PathBuf>,
    #[arg(long)]
    pub out: PathBuf,
    /// Estimate each later map's scale too (Sim(3)), for a map known only up to scale.
    #[arg(long)]
    pub sim3: bool,
    /// Keyframes of a later map that must agree on where it lies.
    #[arg(long, default_value_t = 2)]
    pub min_agreeing: usize,
    /// Iterations of the global bundle adjustment after the outliers are dropped (0: none, the
    /// maps only aligned and fused).
    #[arg(long, default_value_t = 10)]
    pub iterations: usize,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

#[derive(Args, Debug)]
pub struct OptimizeArgs {
    pub map: PathBuf,
    #[arg(long)]
    pub out: PathBuf,
    /// Iterations after the outliers are dropped.
    #[arg(long, default_value_t = 10)]
    pub iterations: usize,
    #[arg(long)]
    pub json: bool,
}

fn load(path: &Path) -> Result<map::Map> {
    map::file::load(path).with_context(|| format!("loading {}", path.display()))
}

fn save(map: &map::Map, path: &Path) -> Result<()> {
    map::file::save(map, path).with_context(|| format!("writing {}", path.display()))
}

fn adjustment_json(a: &atlas::Adjustment) -> serde_json::Value {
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

fn print_adjustment(a: &atlas::Adjustment) {
    println!(
        "global BA    {} keyframes, {} landmarks, {} observations, {} iterations",
        a.keyframes, a.landmarks, a.observations, a.iterations
    );
    println!(
        "             reprojection RMS {:.2} px -> {:.2} px; {} outlying observations dropped, {} landmarks culled",
        a.initial_rms_px, a.final_rms_px, a.outliers, a.culled_landmarks
    );
}

pub fn merge(args: &MergeArgs) -> Result<()> {
    if args.maps.iter().any(|m| m == &args.out) {
        bail!(
            "--out {} is one of the maps being merged: write elsewhere",
            args.out.display()
        );
    }
    let maps = args
        .maps
        .iter()
        .map(|p| Ok((p.display().to_string(), load(p)?)))
        .collect::<Result<Vec<_>>>()?;
    let options = atlas::MergeOptions {
        with_scale: args.sim3,
        min_agreeing: args.min_agreeing.max(1),
        iterations: args.iterations,
        ..atlas::MergeOptions::default()
    };
    let (map, report) = atlas::merge(maps, &options).context("merging the maps")?;
    save(&map, &args.out)?;
    if args.json {
        let overlaps: Vec<_> = report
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
        let out = serde_json::json!({
            "out": args.out.display().to_string(),
            "keyframes": map.keyframes.len(),
            "landmarks": map.landmarks.len(),
            "overlaps": overlaps,
            "adjustment": adjustment_json(&report.adjustment),
        });
        println!("{}", serde_json::to_string_pretty(&out)?);
        return Ok(());
    }
    println!(
        "{:<28} {:>9} {:>9} {:>8} {:>10} {:>8} {:>7} {:>10} {:>6}",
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
    for o in &report.overlaps {
        println!(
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
    print_adjustment(&report.adjustment);
    println!(
        "wrote {}: {} keyframes, {} landmarks",
        args.out.display(),
        map.keyframes.len(),
        map.landmarks.len()
    );
    Ok(())
}

pub fn optimize(args: &OptimizeArgs) -> Result<()> {
    let map = load(&args.map)?;
    let (map, a) = atlas::optimize(map, args.iterations).context("optimizing the map")?;
    save(&map, &args.out)?;
    if args.json {
        println!("{}", serde_json::to_string_pretty(&adjustment_json(&a))?);
    } else {
        print_adjustment(&a);
        println!("wrote {}", args.out.display());
    }
    Ok(())
}
