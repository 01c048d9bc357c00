//! The metric scale of a monocular map, from whatever the recording offers, each source
//! checked against the pictures' own motion: a Tello's height (`h`, else `tof`) against the
//! cameras' height in the levelled map, its velocities integrated over windows against the
//! distance the cameras moved in them, and a distance the user measured (the camera's travel
//! between two recording times). Each source gives a scale and its spread over the flight;
//! one whose spread is large disagrees with the pictures and is not used; two that disagree
//! are not fused silently.

use crate::{median, Estimate};
use dataset::tello::TelloState;
use geometry::rigid::Pose3;
use nalgebra::{Matrix4, Vector3, Vector4};

/// A source is trusted when its windows' ratios spread under this share of their median
/// (median absolute deviation): the state's figures then move with the pictures'.
pub const MAX_SPREAD: f64 = 0.2;
/// Two trusted sources are fused when they agree within this share; otherwise the user
/// chooses.
pub const MAX_DISAGREEMENT: f64 = 0.15;
/// An untrusted source contradicts the chosen scale when further from it than this many of
/// its own spreads (and [`MAX_DISAGREEMENT`]).
pub const CONTRADICTION_SPREADS: f64 = 3.0;
/// Velocity windows: at least this long, and the state's own travel in them at least this far
/// (below, the Tello's dm/s steps are noise).
pub const WINDOW_S: f64 = 1.0;
/// ...and the state's travel in a velocity window at least this far (metres).
pub const MIN_WINDOW_TRAVEL_M: f64 = 0.15;
/// The height source needs the state's height to span this much over the tracked frames.
pub const MIN_HEIGHT_SPAN_M: f64 = 0.2;
/// A source needs this many windows (velocity) or frames (height).
pub const MIN_SAMPLES: usize = 3;

/// Where a scale comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "snake_case")]
pub enum ScaleSource {
    /// The Tello's height (`h`, else `tof`) against the cameras' height in the levelled map.
    Height,
    /// The Tello's velocities integrated over windows against the cameras' travel in them.
    Velocity,
    /// A distance the user measured ([`GivenDistance`]).
    Given,
}

impl ScaleSource {
    /// Its name in messages.
    pub fn name(&self) -> &'static str {
        match self {
            ScaleSource::Height => "height",
            ScaleSource::Velocity => "velocity",
            ScaleSource::Given => "given distance",
        }
    }
}

/// What the user asks.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Choice {
    /// The given distance if any, else the trusted state sources (fused when they agree).
    Auto,
    /// This source, trusted or not (said so).
    Only(ScaleSource),
    /// Keep the SLAM's own units.
    None,
}

/// The camera travelled `metres` (straight line) between these recording times.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GivenDistance {
    /// The first recording time (seconds).
    pub from_s: f64,
    /// The second recording time (seconds).
    pub to_s: f64,
    /// The distance between the camera's positions then (metres).
    pub metres: f64,
}

impl std::str::FromStr for GivenDistance {
    type Err = String;
    /// `T1,T2,METRES`.
    fn from_str(s: &str) -> Result<Self, String> {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| format!("{s:?}: {e} (T1,T2,METRES)"))?;
        match v.as_slice() {
            [a, b, m] if a.is_finite() && b.is_finite() && *m > 0.0 && m.is_finite() => {
                Ok(GivenDistance {
                    from_s: *a,
                    to_s: *b,
                    metres: *m,
                })
            }
            _ => Err(format!(
                "{s:?}: give T1,T2,METRES (two recording times and the distance in metres)"
            )),
        }
    }
}

impl std::str::FromStr for Choice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "auto" => Ok(Choice::Auto),
            "height" => Ok(Choice::Only(ScaleSource::Height)),
            "velocity" => Ok(Choice::Only(ScaleSource::Velocity)),
            "given" => Ok(Choice::Only(ScaleSource::Given)),
            "none" => Ok(Choice::None),
            _ => Err(format!(
                "unknown scale source {s:?} (auto, height, velocity, given, none)"
            )),
        }
    }
}

/// One source's figures: metres per map unit, the spread of its samples (share of the
/// median), how many samples, whether it was used, and why not.
#[derive(Debug, Clone, serde::Serialize)]
pub struct SourceScale {
    /// Which source.
    pub source: ScaleSource,
    /// Metres per map unit, if the source gave one.
    pub scale: Option<f64>,
    /// Its samples' spread as a share of the scale (no finer than the field's resolution).
    pub spread: Option<f64>,
    /// Windows (velocity), frames (height) or 1 (given distance).
    pub samples: usize,
    /// Its spread and resolution are within [`MAX_SPREAD`] (a given distance always is).
    pub trusted: bool,
    /// It went into the scale applied.
    pub used: bool,
    /// How far it is from the scale chosen (share of the chosen).
    pub disagreement: Option<f64>,
    /// Height only: up as the height sensor sees it (levelled map's frame), and its angle from
    /// the map's z (noisy along directions the cameras hardly moved in).
    pub up: Option<[f64; 3]>,
    /// ...and that up's angle from the map's z (degrees).
    pub tilt_deg: Option<f64>,
    /// Height only: the field used (`h` or `tof`), and the height above the take-off point
    /// it gives at the levelled map's origin, in metres, so the map's z = 0 can go there.
    pub field: Option<&'static str>,
    /// ...and the height above the take-off point it gives at the map's origin (metres).
    pub h_at_origin_m: Option<f64>,
    /// For people: what it measured, or why it gave no scale.
    pub note: String,
}

/// The scale chosen and every source's figures.
#[derive(Debug, Clone, serde::Serialize)]
pub struct ScaleReport {
    /// Metres per map unit applied (`None`: the map kept its own units).
    pub scale: Option<f64>,
    /// Each source's figures.
    pub sources: Vec<SourceScale>,
    /// One line for people: the scale and where it came from.
    pub summary: String,
    /// Where z = 0 went: the take-off point's height when the height (`h` or `tof`) gave the
    /// scale (the levelling's floor of landmarks, found in the SLAM's own units before the
    /// scale was known, is replaced), else as levelled.
    pub z_datum: String,
}

/// Why no scale was chosen.
#[derive(Debug, thiserror::Error)]
pub enum ScaleError {
    /// No trusted source, or the source asked for gave no scale.
    #[error("no way to the metric scale: {0}")]
    NoSource(String),
    /// Trusted sources disagree past [`MAX_DISAGREEMENT`], or an untrusted one contradicts
    /// the scale chosen.
    #[error("the scale sources disagree: {0}")]
    Disagree(String),
    /// The given distance cannot be used (no tracked frame near its times, or no motion).
    #[error("{0}")]
    Given(String),
}

/// The finest step between the values a field takes (a Tello rounds its figures to whole units
/// of the SDK, or coarser): the resolution the field can give a scale to, whatever its unit.
fn resolution(values: impl Iterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    v.sort_by(f64::total_cmp);
    v.dedup_by(|a, b| (*a - *b).abs() < 1e-9);
    v.windows(2).map(|w| w[1] - w[0]).min_by(f64::total_cmp)
}

/// Median and relative median absolute deviation.
fn robust(mut ratios: Vec<f64>) -> Option<(f64, f64)> {
    let m = median(&mut ratios)?;
    let mut dev: Vec<f64> = ratios.iter().map(|r| (r - m).abs()).collect();
    let mad = median(&mut dev)?;
    (m > 0.0).then_some((m, mad / m))
}

/// The state nearest `t` (within half a second), from states sorted by time.
fn state_at(states: &[TelloState], t: f64) -> Option<&TelloState> {
    let i = states.partition_point(|s| s.stamp_s < t);
    [i.checked_sub(1), Some(i)]
        .into_iter()
        .flatten()
        .filter_map(|k| states.get(k))
        .min_by(|a, b| (a.stamp_s - t).abs().total_cmp(&(b.stamp_s - t).abs()))
        .filter(|s| (s.stamp_s - t).abs() <= 0.5)
}

/// The state's heights, `h` and `tof`, each regressed on the cameras' positions, and the one
/// with the smaller spread kept (the other is described in the note). `h` counts in 10 cm
/// steps, and over a flight that holds a few heights its rounding does not average out: on a
/// simulated survey holding 0.8, 1.1, 1.9 and 0.9 m, `h` against the truth rose 0.98 and 1.05
/// times as fast in two runs, `tof` (centimetres) 1.00.
fn from_height(trajectory: &[Estimate], states: &[TelloState]) -> SourceScale {
    let h = fit_height(trajectory, states, "h", |s| s.height_m);
    let mut tof = fit_height(trajectory, states, "tof", |s| s.tof_m);
    // tof reads the range to the floor below, plus its offset: zero height is what it read on
    // the ground before the take-off (the states while `h` read 0).
    let mut on_ground: Vec<f64> = states
        .iter()
        .take_while(|s| s.height_m.is_none_or(|h| h == 0.0))
        .filter(|s| s.height_m.is_some())
        .filter_map(|s| s.tof_m)
        .collect();
    tof.h_at_origin_m = match (tof.h_at_origin_m, median(&mut on_ground)) {
        (Some(b), Some(ground)) => Some(b - ground),
        _ => None,
    };
    let spread = |s: &SourceScale| s.scale.and(s.spread).unwrap_or(f64::INFINITY);
    let (mut best, other) = if spread(&tof) < spread(&h) {
        (tof, h)
    } else {
        (h, tof)
    };
    let other = match (other.field, other.scale, other.spread) {
        (Some(f), Some(k), Some(sp)) => format!("{f} {k:.3} m/unit (spread {:.0} %)", 100.0 * sp),
        _ => other.note,
    };
    best.note = format!("{}; not used: {other}", best.note);
    best
}

/// One height field regressed on the cameras' positions, `h = w . p + b`: the scale is `|w|`,
/// whatever the map's levelling (a camera tilted on its body, which levelling by the attitude
/// cannot see, tilts the map's z; `w`'s direction is reported as a check). Spread: the
/// residuals' median absolute value, or the field's step, over its span. `h_at_origin_m` is
/// the fit's intercept `b`.
fn fit_height(
    trajectory: &[Estimate],
    states: &[TelloState],
    field: &'static str,
    value: fn(&TelloState) -> Option<f64>,
) -> SourceScale {
    let mut out = SourceScale::empty(ScaleSource::Height);
    out.field = Some(field);
    let pairs: Vec<(Vector3<f64>, f64)> = trajectory
        .iter()
        .filter_map(|e| {
            let s = state_at(states, e.stamp_s)?;
            Some((e.world_from_camera.translation_m, value(s)?))
        })
        .collect();
    out.samples = pairs.len();
    if pairs.len() < MIN_SAMPLES {
        out.note = format!("the recording has no {field} for the tracked frames");
        return out;
    }
    let (lo, hi) = pairs
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| {
            (a.min(p.1), b.max(p.1))
        });
    let span = hi - lo;
    if span < MIN_HEIGHT_SPAN_M {
        out.note = format!(
            "{field} spans {span:.2} m over the tracked frames (under {MIN_HEIGHT_SPAN_M} m: no scale in it)"
        );
        return out;
    }
    let mut ata = Matrix4::zeros();
    let mut atb = Vector4::zeros();
    for (p, h) in &pairs {
        let a = Vector4::new(p.x, p.y, p.z, 1.0);
        ata += a * a.transpose();
        atb += a * *h;
    }
    // A direction the cameras never moved along (a flight in a plane) says nothing of w: a
    // small ridge keeps it out of the fit rather than making the system singular.
    let ridge = 1e-6 * (ata[(0, 0)] + ata[(1, 1)] + ata[(2, 2)]).max(1e-12);
    for i in 0..3 {
        ata[(i, i)] += ridge;
    }
    let Some(x) = ata.lu().solve(&atb) else {
        out.note = format!("the cameras did not move enough to relate {field} to");
        return out;
    };
    let w = Vector3::new(x[0], x[1], x[2]);
    let k = w.norm();
    if !(k > 0.0 && k.is_finite()) {
        out.note = format!("{field} does not change with the cameras' position");
        return out;
    }
    let mut residuals: Vec<f64> = pairs
        .iter()
        .map(|(p, h)| (h - (w.dot(p) + x[3])).abs())
        .collect();
    let spread = median(&mut residuals).unwrap_or(0.0) / span;
    let step = resolution(pairs.iter().map(|p| p.1)).unwrap_or(0.0);
    let up = w / k;
    let tilt_deg = up.z.clamp(-1.0, 1.0).acos().to_degrees();
    out.scale = Some(k);
    out.spread = Some(spread.max(step / span));
    out.up = Some([up.x, up.y, up.z]);
    out.tilt_deg = Some(tilt_deg);
    out.h_at_origin_m = Some(x[3]);
    out.trusted = spread <= MAX_SPREAD && step / span <= MAX_SPREAD;
    out.note = format!(
        "{field} against the cameras' positions (spans {span:.2} m in steps of {step:.2} m; rises along a direction {tilt_deg:.1} deg from the levelled map's up)"
    );
    out
}

/// The state's velocities integrated over windows of [`WINDOW_S`] against the cameras' travel
/// in them (straight-line distances, so the velocities' frame does not matter over a window).
fn from_velocity(trajectory: &[Estimate], states: &[TelloState]) -> SourceScale {
    let mut out = SourceScale::empty(ScaleSource::Velocity);
    let with_v: Vec<&TelloState> = states.iter().filter(|s| s.velocity_m_s.is_some()).collect();
    if with_v.len() < 2 {
        out.note = "the recording has no velocities".into();
        return out;
    }
    let travel = |a: f64, b: f64| -> nalgebra::Vector3<f64> {
        let mut d = nalgebra::Vector3::zeros();
        for w in with_v.windows(2) {
            let (s0, s1) = (w[0], w[1]);
            let (t0, t1) = (s0.stamp_s.max(a), s1.stamp_s.min(b));
            if t1 <= t0 || s1.stamp_s - s0.stamp_s > 0.5 {
                continue;
            }
            let v = s0.velocity_m_s.unwrap_or_default();
            d += nalgebra::Vector3::new(v[0], v[1], v[2]) * (t1 - t0);
        }
        d
    };
    let step = resolution(
        with_v
            .iter()
            .flat_map(|s| s.velocity_m_s.unwrap_or_default()),
    )
    .unwrap_or(0.0);
    let mut ratios = Vec::new();
    let mut speeds = Vec::new();
    let mut start = 0;
    while start < trajectory.len() {
        let t0 = trajectory[start].stamp_s;
        let Some(end) =
            (start + 1..trajectory.len()).find(|&k| trajectory[k].stamp_s - t0 >= WINDOW_S)
        else {
            break;
        };
        let t1 = trajectory[end].stamp_s;
        let state_m = travel(t0, t1).norm();
        let map_units = (trajectory[end].world_from_camera.translation_m
            - trajectory[start].world_from_camera.translation_m)
            .norm();
        if state_m >= MIN_WINDOW_TRAVEL_M && map_units > 1e-6 {
            ratios.push(state_m / map_units);
            speeds.push(state_m / (t1 - t0));
        }
        start = end;
    }
    out.samples = ratios.len();
    if ratios.len() < MIN_SAMPLES {
        out.note = format!(
            "{} windows of {WINDOW_S} s in which the state moved {MIN_WINDOW_TRAVEL_M} m or more ({MIN_SAMPLES} needed)",
            ratios.len()
        );
        return out;
    }
    let Some((s, spread)) = robust(ratios) else {
        out.note = "no positive ratio".into();
        return out;
    };
    // Speeds read in steps as coarse as themselves say little, however steady the ratio.
    let speed = median(&mut speeds).unwrap_or(0.0);
    let coarse = step / speed.max(1e-9);
    out.scale = Some(s);
    out.spread = Some(spread.max(coarse));
    out.trusted = spread <= MAX_SPREAD && coarse <= MAX_SPREAD;
    out.note = format!(
        "velocities over {WINDOW_S} s windows against the cameras' travel (read as dm/s, the SDK 3.0 guide's unit: median speed {speed:.2} m/s, read in steps of {step:.2} m/s)"
    );
    out
}

fn from_given(trajectory: &[Estimate], given: &GivenDistance) -> Result<SourceScale, ScaleError> {
    let at = |t: f64| {
        trajectory
            .iter()
            .min_by(|a, b| (a.stamp_s - t).abs().total_cmp(&(b.stamp_s - t).abs()))
            .filter(|e| (e.stamp_s - t).abs() <= 0.25)
            .ok_or_else(|| {
                ScaleError::Given(format!(
                    "--scale-between: no tracked frame within 0.25 s of {t:.2} s"
                ))
            })
    };
    let (a, b) = (at(given.from_s)?, at(given.to_s)?);
    let units = (b.world_from_camera.translation_m - a.world_from_camera.translation_m).norm();
    if given.metres.is_nan() || given.metres <= 0.0 || units < 1e-6 {
        return Err(ScaleError::Given(format!(
            "--scale-between: {:.2} m between {:.2} s and {:.2} s, where the map moved {units:.4} units",
            given.metres, given.from_s, given.to_s
        )));
    }
    Ok(SourceScale {
        scale: Some(given.metres / units),
        samples: 1,
        trusted: true,
        note: format!(
            "{:.3} m between {:.2} s and {:.2} s",
            given.metres, a.stamp_s, b.stamp_s
        ),
        ..SourceScale::empty(ScaleSource::Given)
    })
}

impl SourceScale {
    fn empty(source: ScaleSource) -> SourceScale {
        SourceScale {
            source,
            scale: None,
            spread: None,
            samples: 0,
            trusted: false,
            used: false,
            disagreement: None,
            up: None,
            tilt_deg: None,
            field: None,
            h_at_origin_m: None,
            note: String::new(),
        }
    }
}

fn describe(s: &SourceScale) -> String {
    match (s.scale, s.spread) {
        (Some(k), Some(sp)) => format!(
            "{} {k:.3} m/unit (spread {:.0} %{})",
            s.source.name(),
            100.0 * sp,
            if s.trusted { "" } else { ", above the limit" }
        ),
        (Some(k), None) => format!("{} {k:.3} m/unit", s.source.name()),
        _ => format!("{}: {}", s.source.name(), s.note),
    }
}

/// Gives a monocular estimate its metric scale: [`estimate`] over its (levelled) trajectory,
/// and the scale chosen applied to it (none applied with [`Choice::None`]).
pub fn apply(
    result: &mut crate::SlamResult,
    states: &[TelloState],
    given: Option<&GivenDistance>,
    choice: Choice,
) -> Result<ScaleReport, ScaleError> {
    let mut report = estimate(&result.trajectory, states, given, choice)?;
    if let Some(k) = report.scale {
        result.scale_by(k);
        let height = report
            .sources
            .iter()
            .find(|s| s.used && s.source == ScaleSource::Height);
        if let Some((b, field)) = height.and_then(|s| Some((s.h_at_origin_m?, s.field?))) {
            // h = up . p + b in metres now, up along z: z + b is the height above take-off.
            result.transform(&Pose3 {
                rotation: nalgebra::Matrix3::identity(),
                translation_m: Vector3::new(0.0, 0.0, b),
            });
            report.z_datum =
                format!("z = 0 at the take-off point's height, from {field} ({b:+.3} m)");
        }
    }
    Ok(report)
}

/// Each source's scale over `trajectory` (the levelled, unscaled estimate), and the one the
/// user's `choice` leads to.
pub fn estimate(
    trajectory: &[Estimate],
    states: &[TelloState],
    given: Option<&GivenDistance>,
    choice: Choice,
) -> Result<ScaleReport, ScaleError> {
    let mut sources = vec![
        from_height(trajectory, states),
        from_velocity(trajectory, states),
    ];
    if let Some(g) = given {
        sources.push(from_given(trajectory, g)?);
    }
    let all = sources.iter().map(describe).collect::<Vec<_>>().join("; ");
    let chosen: Option<f64> = match choice {
        Choice::None => None,
        Choice::Only(src) => {
            let s = sources
                .iter_mut()
                .find(|s| s.source == src)
                .filter(|s| s.scale.is_some())
                .ok_or_else(|| ScaleError::NoSource(format!("--scale {}: {all}", src.name())))?;
            s.used = true;
            s.scale
        }
        Choice::Auto => {
            if let Some(g) = sources.iter_mut().find(|s| s.source == ScaleSource::Given) {
                g.used = true;
                g.scale
            } else {
                let trusted: Vec<usize> = (0..sources.len())
                    .filter(|&i| sources[i].trusted && sources[i].scale.is_some())
                    .collect();
                match trusted.as_slice() {
                    [] => {
                        return Err(ScaleError::NoSource(format!(
                            "{all}. Give a distance you measured (--scale-between T1,T2,METRES), choose a source (--scale height|velocity), or keep the SLAM's units (--scale none)"
                        )))
                    }
                    [i] => {
                        sources[*i].used = true;
                        sources[*i].scale
                    }
                    _ => {
                        let ks: Vec<f64> = trusted.iter().filter_map(|&i| sources[i].scale).collect();
                        let (lo, hi) = ks
                            .iter()
                            .fold((f64::INFINITY, 0.0f64), |(a, b), k| (a.min(*k), b.max(*k)));
                        if hi / lo - 1.0 > MAX_DISAGREEMENT {
                            return Err(ScaleError::Disagree(format!(
                                "{all}. Choose one (--scale height|velocity) or give a distance you measured (--scale-between T1,T2,METRES)"
                            )));
                        }
                        for &i in &trusted {
                            sources[i].used = true;
                        }
                        // Geometric mean: a scale is a ratio.
                        Some((ks.iter().map(|k| k.ln()).sum::<f64>() / ks.len() as f64).exp())
                    }
                }
            }
        }
    };
    if let Some(k) = chosen {
        for s in &mut sources {
            s.disagreement = s.scale.map(|x| x / k - 1.0);
        }
        // A source too noisy to use still contradicts the choice when it is further from it
        // than its own spread allows: then the state is not to be believed (a Tello whose
        // height is off by half reads as steadily as one that is right).
        if choice == Choice::Auto
            && !sources
                .iter()
                .any(|s| s.used && s.source == ScaleSource::Given)
        {
            if let Some(c) = sources.iter().find(|s| {
                !s.used
                    && s.scale.is_some_and(|x| {
                        (x / k).max(k / x) - 1.0
                            > MAX_DISAGREEMENT.max(CONTRADICTION_SPREADS * s.spread.unwrap_or(0.0))
                    })
            }) {
                return Err(ScaleError::Disagree(format!(
                    "{all}: {} is {:.1} times the scale chosen, beyond its own spread. Choose one (--scale height|velocity) or give a distance you measured (--scale-between T1,T2,METRES)",
                    c.source.name(),
                    c.scale.unwrap_or(k) / k
                )));
            }
        }
    }
    let used: Vec<&str> = sources
        .iter()
        .filter(|s| s.used)
        .map(|s| s.source.name())
        .collect();
    let summary = match chosen {
        Some(k) => format!("{k:.4} m/unit from {} ({all})", used.join(" and ")),
        None => format!("none: the map is in the SLAM's units ({all})"),
    };
    Ok(ScaleReport {
        scale: chosen,
        sources,
        summary,
        z_datum: "as levelled".into(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use geometry::rigid::Pose3;

    /// A camera that climbs 1 m and flies 3 m at a map scale of 0.5 units per metre, and the
    /// state that saw it (velocities in m/s, height above take-off).
    fn flight(velocity_gain: f64, height_gain: f64) -> (Vec<Estimate>, Vec<TelloState>) {
        let mut est = Vec::new();
        let mut states = Vec::new();
        for i in 0..200 {
            let t = i as f64 * 0.05;
            let (z, x, vz, vx) = if t < 3.0 {
                (t / 3.0, 0.0, 1.0 / 3.0, 0.0)
            } else {
                (1.0, (t - 3.0) * 3.0 / 7.0, 0.0, 3.0 / 7.0)
            };
            est.push(Estimate {
                stamp_s: t,
                index: i,
                world_from_camera: Pose3 {
                    rotation: nalgebra::Matrix3::identity(),
                    translation_m: Vector3::new(x, 0.0, z) * 0.5,
                },
            });
            // Read finely (a state recorder that keeps decimals), with a little noise.
            let jitter = 1.0 + 0.02 * (i as f64 * 1.7).sin();
            states.push(TelloState {
                stamp_s: t,
                velocity_m_s: Some([
                    vx * velocity_gain * jitter,
                    0.0,
                    -vz * velocity_gain * jitter,
                ]),
                height_m: Some(z * height_gain),
                ..Default::default()
            });
        }
        (est, states)
    }

    #[test]
    fn a_height_held_at_a_few_levels_is_scaled_by_the_finer_field() {
        // Heights held at 0.84, 1.16 and 1.84 m (a survey's legs): `h` in 10 cm steps reads
        // 0.8, 1.2 and 1.8, a slope 3 % off; `tof` in centimetres, 0.1 m above, is right.
        let levels = [0.84, 1.16, 1.84, 1.16];
        let mut est = Vec::new();
        let mut states = Vec::new();
        for i in 0..400 {
            let z: f64 = levels[i / 100];
            let t = i as f64 * 0.05;
            est.push(Estimate {
                stamp_s: t,
                index: i as u32,
                world_from_camera: Pose3 {
                    rotation: nalgebra::Matrix3::identity(),
                    translation_m: Vector3::new(0.01 * i as f64, 0.0, z) * 0.5,
                },
            });
            states.push(TelloState {
                stamp_s: t,
                height_m: Some((z * 10.0).round() / 10.0),
                tof_m: Some(((z + 0.1) * 100.0).round() / 100.0),
                ..Default::default()
            });
        }
        let r = estimate(&est, &states, None, Choice::Only(ScaleSource::Height)).unwrap();
        let height = &r.sources[0];
        assert_eq!(height.field, Some("tof"), "{}", height.note);
        assert!((r.scale.unwrap() - 2.0).abs() < 0.01, "{}", r.summary);
        assert!(height.note.contains("not used: h "), "{}", height.note);
    }

    #[test]
    fn agreeing_sources_are_fused_and_disagreeing_ones_refused() {
        let (est, states) = flight(1.0, 1.0);
        let r = estimate(&est, &states, None, Choice::Auto).unwrap();
        assert!((r.scale.unwrap() - 2.0).abs() < 0.05, "{}", r.summary);
        assert!(r.sources.iter().take(2).all(|s| s.used && s.trusted));
        // Velocities read 2.5 times too fast (the shared flight's dm/s): no silent fusion.
        let (est, states) = flight(2.5, 1.0);
        let e = estimate(&est, &states, None, Choice::Auto).unwrap_err();
        assert!(matches!(e, ScaleError::Disagree(_)), "{e}");
        // A measured distance wins, and the others' disagreement is reported.
        let given = GivenDistance {
            from_s: 3.0,
            to_s: 9.95,
            metres: 3.0 * 6.95 / 7.0,
        };
        let r = estimate(&est, &states, Some(&given), Choice::Auto).unwrap();
        assert!((r.scale.unwrap() - 2.0).abs() < 0.02);
        let v = r
            .sources
            .iter()
            .find(|s| s.source == ScaleSource::Velocity)
            .unwrap();
        assert!((v.disagreement.unwrap() - 1.5).abs() < 0.1);
        // A state with no height and velocities that never move: no scale, said so.
        let still: Vec<TelloState> = states
            .iter()
            .map(|s| TelloState {
                stamp_s: s.stamp_s,
                velocity_m_s: Some([0.0; 3]),
                ..Default::default()
            })
            .collect();
        let e = estimate(&est, &still, None, Choice::Auto).unwrap_err();
        assert!(e.to_string().contains("--scale-between"), "{e}");
        // Velocities read in whole dm/s at 0.4 m/s: steady, but too coarse to trust.
        let coarse: Vec<TelloState> = states
            .iter()
            .map(|s| TelloState {
                velocity_m_s: s
                    .velocity_m_s
                    .map(|v| v.map(|x| (x / 2.5 * 10.0).round() / 10.0)),
                height_m: None,
                ..*s
            })
            .collect();
        let r = estimate(&est, &coarse, None, Choice::Only(ScaleSource::Velocity)).unwrap();
        let v = r
            .sources
            .iter()
            .find(|s| s.source == ScaleSource::Velocity)
            .unwrap();
        assert!(!v.trusted, "{}", r.summary);
        assert!(estimate(&est, &still, None, Choice::None)
            .unwrap()
            .scale
            .is_none());
    }
}
