//! What the mapping tests share: the recordings named as the library takes them, a map built,
//! relocalization and SLAM sessions run and their summaries as the JSON `airswarm` prints, our
//! APE beside evo's.

#![allow(dead_code)]

use airswarm_mapping::relocalization::RelocEvalOptions;
use airswarm_mapping::sequence::RecordedSequence;
use airswarm_mapping::session::{Quiet, SessionOptions, SessionProgress};
pub use eval::trajectory::{Alignment, Format};
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::Mutex;

pub fn data(rel: &str) -> PathBuf {
    testdata::shared(rel)
}

/// A EuRoC folder's `frames`, scored against `gt`.
pub fn euroc_seq(dir: &Path, gt: &Path, frames: &str) -> RecordedSequence {
    RecordedSequence {
        euroc: Some(dir.to_path_buf()),
        gt: Some(gt.to_path_buf()),
        frames: frames.parse().unwrap(),
        ..Default::default()
    }
}

/// A TUM folder's `frames`, with the `camera.yaml` beside them and its own ground truth.
pub fn tum_seq(dir: &Path, frames: &str) -> RecordedSequence {
    RecordedSequence {
        tum: Some(dir.to_path_buf()),
        camera: Some(dir.join("camera.yaml")),
        frames: frames.parse().unwrap(),
        ..Default::default()
    }
}

/// `map build` of `seq` into `out` (2 000 features, its own vocabulary).
pub fn build(seq: &RecordedSequence, out: &Path) -> airswarm_mapping::prior::Built {
    airswarm_mapping::prior::build(seq, out, None, 2000, &Quiet).expect("building the map")
}

/// `reloc eval`'s summary, as its JSON.
pub fn reloc(o: &RelocEvalOptions) -> Value {
    let s = airswarm_mapping::relocalization::evaluate(o, &Quiet).expect("relocalizing");
    serde_json::to_value(s).unwrap()
}

/// Our APE of `est` against `gt`, as `airswarm eval ape --json` prints it.
pub fn ape(gt: &Path, est: &Path, format: Format, alignment: Alignment) -> Value {
    let mut c = eval::trajectory::FileComparison::ape(gt, est);
    c.format = format;
    c.options.alignment = alignment;
    let (found, _) = eval::trajectory::compare_files(&c).expect("comparing");
    serde_json::to_value(found).unwrap()
}

pub fn assert_same(ours: &Value, evo: &std::collections::HashMap<String, f64>, what: &str) {
    for k in ["rmse", "mean", "median", "std", "min", "max"] {
        let (a, b) = (ours[k].as_f64().unwrap(), evo[k]);
        assert!((a - b).abs() < 1e-5, "{what}: {k} ours {a:.7}, evo {b:.6}");
    }
}

/// A SLAM session of `seq` writing `TAG.map` and `TAG.tum` into `dir`.
pub fn session(seq: RecordedSequence, dir: &Path, tag: &str) -> SessionOptions {
    let mut o = SessionOptions::new(
        &dir.join(format!("{tag}.map")),
        &dir.join(format!("{tag}.tum")),
    );
    o.sequence = seq;
    o
}

/// `slam --sequential` of `seq` (tracking waits for the mapper after each keyframe, so a test
/// scores what the SLAM computes from its input, not how its two threads interleaved on a busy
/// machine: on a loaded CI host, with local BA taking 86 s, the TUM APE went from 0.6 to
/// 2.4 cm), with `TAG-kf.tum`; its summary as JSON.
pub fn slam(seq: RecordedSequence, dir: &Path, tag: &str) -> Value {
    slam_with(seq, dir, tag, |_| {})
}

/// [`slam`] with `set` changing the session's options first.
pub fn slam_with(
    seq: RecordedSequence,
    dir: &Path,
    tag: &str,
    set: impl FnOnce(&mut SessionOptions),
) -> Value {
    let mut o = session(seq, dir, tag);
    o.sequential = true;
    o.keyframes = Some(dir.join(format!("{tag}-kf.tum")));
    set(&mut o);
    let s = airswarm_mapping::session::run(&o, &Quiet).expect("the SLAM session");
    let s = serde_json::to_value(s).unwrap();
    // No keyframe ever waited behind another for the mapper.
    assert_eq!(s["mapper_queue_max"], 1, "{s}");
    s
}

/// A session's notes, kept (what `airswarm slam` prints above its bar).
#[derive(Default)]
pub struct Notes(pub Mutex<Vec<String>>);

impl SessionProgress for Notes {
    fn start(&self, _: Option<u64>) {}
    fn frame(&self, _: Option<String>) {}
    fn note(&self, line: String) {
        self.0.lock().unwrap().push(line);
    }
    fn finishing(&self, _: &str) {}
    fn done(&self) {}
}

/// A TUM pose line's `[t, x, y, z, qx, qy, qz, qw]`.
pub fn tum_rows(text: &str) -> Vec<[f64; 8]> {
    text.lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|s| s.parse().unwrap()).collect();
            v.try_into().unwrap()
        })
        .collect()
}
