//! Where the target is, from ranges alone: the pursuers' ranges, their own positions at each
//! range, and their own motion.
//!
//! 1. **Initial fix** (batch multilateration): ranges are collected while the pursuers move
//!    (each flies a small circle with a vertical oscillation), then the static position that best
//!    explains them is searched on a grid over the room and refined by Gauss-Newton. With
//!    pursuers in one plane a position and its mirror image through that plane explain the
//!    ranges equally well; the search keeps collecting until the best fix beats every distinct
//!    rival clearly, which the pursuers' vertical motion makes happen.
//! 2. **Tracking** (moving-horizon least squares): at every step, the target's position,
//!    velocity and the common range bias are fitted to all ranges of the last few seconds,
//!    each at the position its pursuer had when it measured, with the target moving at constant
//!    velocity over the window; a few Gauss-Newton iterations from the previous solution. Two
//!    pursuers on opposite sides see nothing, to first order, of a displacement across the line
//!    through them; their circling turns that line, so a window that spans part of a turn sees
//!    every direction, and the pursuers' own motion decides the side (a range that shrinks
//!    while a pursuer flies one way puts the target that way). A prior that ties the solution
//!    to the previous one keeps a direction that the window does not see where it was instead
//!    of letting it drift. Iterating the full nonlinear ranges, not one linearisation per range
//!    as a Kalman filter does, is what keeps two pursuers from diverging. A fit whose newest
//!    residuals are far above the range noise means the target manoeuvres (a dash): the window
//!    shortens and the velocity is let free until the fit is good again. Residuals beyond three
//!    standard deviations are down-weighted (Huber), so one outlier cannot drag the estimate.
//!
//! Assumptions: ranges carry a known (calibrated) bias and Gaussian noise; each pursuer knows
//! its own position well (centimetres) at the instant of each range; the target stays in the
//! room and flies no faster than `max_speed_m_s`.

use control::safety::Geofence;
use geometry::Vec3;
use serde::{Deserialize, Serialize};
use std::collections::VecDeque;

const N: usize = 7;
type Mat = [[f64; N]; N];

/// The estimator's settings; lengths in m, times in s.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct EstimatorConfig {
    /// Standard deviation the fit assumes for one range.
    pub range_noise_m: f64,
    /// Seconds of ranges in the fit, with three or more pursuers (they see every direction at
    /// once, so a short window follows a wandering target best).
    pub window_s: f64,
    /// The same with two pursuers, which need part of a turn of their circle in the window.
    pub pair_window_s: f64,
    /// The same while the target manoeuvres.
    pub maneuver_window_s: f64,
    /// How long a detected manoeuvre keeps the short window.
    pub maneuver_hold_s: f64,
    /// Normalised RMS residual of the newest half second above which the target manoeuvres.
    pub maneuver_residual: f64,
    /// How far each step may move from the previous solution unopposed (standard deviations of
    /// the prior): position, velocity.
    pub prior_position_m: f64,
    /// The velocity's prior standard deviation (ten times larger while manoeuvring).
    pub prior_velocity_m_s: f64,
    /// The same for the height and the vertical velocity, with two pursuers: drones hold their
    /// height, and the height trades against the horizontal distance in both ranges, so a free
    /// height lets two pursuers slide into a wrong solution after a dash.
    pub prior_height_m: f64,
    /// The vertical velocity's prior standard deviation, with two pursuers.
    pub prior_vertical_velocity_m_s: f64,
    /// Seconds after a fix during which the height moves as freely as the rest.
    pub height_settle_s: f64,
    /// A weak pull of the velocity towards zero: a target does not drift on forever, and what
    /// the ranges cannot see of its velocity should fade rather than carry the estimate away.
    pub still_prior_m_s: f64,
    /// The ranges' calibrated bias (an antenna delay), taken off every range. An unknown bias
    /// cannot be told from the target's height here: both lengthen every range alike while
    /// the pursuers circle at one height.
    pub range_bias_m: f64,
    /// The fastest the target can fly.
    pub max_speed_m_s: f64,
    /// Seconds of ranges the initial fix uses (at least; more while it is ambiguous).
    pub init_s: f64,
    /// Grid step of the initial search.
    pub search_step_m: f64,
    /// After this long without a fit that explains the ranges the target is lost: the track is
    /// dropped and the initial search starts again (the pursuers explore meanwhile).
    pub lost_after_s: f64,
}

impl Default for EstimatorConfig {
    fn default() -> Self {
        EstimatorConfig {
            range_noise_m: 0.05,
            window_s: 3.0,
            pair_window_s: 8.0,
            maneuver_window_s: 1.0,
            maneuver_hold_s: 0.7,
            maneuver_residual: 2.5,
            prior_position_m: 0.2,
            prior_velocity_m_s: 0.02,
            prior_height_m: 0.1,
            prior_vertical_velocity_m_s: 0.005,
            height_settle_s: 5.0,
            still_prior_m_s: 0.2,
            range_bias_m: 0.0,
            max_speed_m_s: 1.5,
            init_s: 3.0,
            search_step_m: 0.2,
            lost_after_s: 1.5,
        }
    }
}

/// The target as the estimator sees it at `t_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TargetEstimate {
    /// The time it is for, s.
    pub t_s: f64,
    /// The target's position, world frame.
    pub position_m: Vec3,
    /// The target's velocity, world frame.
    pub velocity_m_s: Vec3,
    /// The range bias in the fit (held at the calibrated `range_bias_m`).
    pub bias_m: f64,
    /// Standard deviation of the position per axis.
    pub sigma_position_m: Vec3,
    /// True while a detected manoeuvre keeps the short window.
    pub maneuvering: bool,
}

struct Track {
    /// Time of the solution `x` = (position at t_s, velocity, bias).
    t_s: f64,
    x: [f64; N],
    cov: Mat,
    window: VecDeque<(f64, Vec3, f64)>,
    maneuver_until_s: f64,
    /// Ranges older than this belong to a motion the model no longer describes (before the
    /// newest manoeuvre) and stay out of the long window.
    floor_s: f64,
    /// Since when no fit explains the ranges (None: the last one did).
    bad_since_s: Option<f64>,
    /// When the initial fix was made.
    fixed_s: f64,
}

enum Phase {
    Collecting(Vec<(f64, Vec3, f64)>),
    Tracking(Box<Track>),
}

/// The range-only estimator: collects ranges for an initial fix, then tracks.
pub struct TargetEstimator {
    cfg: EstimatorConfig,
    room: Geofence,
    phase: Phase,
    /// Ranges down-weighted as outliers in their newest fit.
    pub capped: u64,
    /// Ranges added to the tracking window.
    pub used: u64,
    /// Manoeuvres detected.
    pub maneuvers: u64,
    /// Times the track was lost and searched for again.
    pub losses: u64,
    /// Times the mirror image through two pursuers' line explained the ranges better.
    pub flips: u64,
    /// Each pursuer's newest position.
    latest: Vec<Option<Vec3>>,
    next_fix_s: f64,
}

impl TargetEstimator {
    /// `room` bounds the initial search: the target is somewhere inside it.
    pub fn new(mut cfg: EstimatorConfig, room: Geofence, pursuers: usize) -> TargetEstimator {
        if pursuers < 3 {
            cfg.window_s = cfg.pair_window_s;
        } else {
            // Three or more see the height directly: it needs no extra stiffness.
            cfg.prior_height_m = cfg.prior_position_m;
            cfg.prior_vertical_velocity_m_s = cfg.prior_velocity_m_s;
        }
        TargetEstimator {
            cfg,
            room,
            phase: Phase::Collecting(Vec::new()),
            capped: 0,
            used: 0,
            maneuvers: 0,
            losses: 0,
            flips: 0,
            latest: Vec::new(),
            next_fix_s: f64::NEG_INFINITY,
        }
    }

    /// True once an initial fix is made, until the track is lost.
    pub fn is_tracking(&self) -> bool {
        matches!(self.phase, Phase::Tracking(_))
    }

    /// One range `range_m` measured at `t_s` by a sensor at `sensor_m`, in time order.
    /// `pursuer` says which pursuer measured it.
    pub fn add_range(&mut self, t_s: f64, pursuer: usize, sensor_m: Vec3, range_m: f64) {
        if !range_m.is_finite() || !t_s.is_finite() {
            return;
        }
        if self.latest.len() <= pursuer {
            self.latest.resize(pursuer + 1, None);
        }
        self.latest[pursuer] = Some(sensor_m);
        match &mut self.phase {
            Phase::Collecting(buf) => {
                buf.push((t_s, sensor_m, range_m));
                let t0 = buf[0].0;
                // The search is costly: tried at most twice a second.
                if t_s - t0 >= self.cfg.init_s && buf.len() >= 20 && t_s >= self.next_fix_s {
                    self.next_fix_s = t_s + 0.5;
                    if let Some(mut track) =
                        initial_fix(&unbiased(buf, self.cfg.range_bias_m), &self.cfg, &self.room)
                    {
                        track.window = buf
                            .iter()
                            .copied()
                            .filter(|m| m.0 >= t_s - self.cfg.window_s)
                            .collect();
                        self.phase = Phase::Tracking(Box::new(track));
                    } else {
                        // Still ambiguous: slide the window so old geometry does not dominate.
                        let keep = buf
                            .iter()
                            .position(|m| m.0 >= t_s - 2.0 * self.cfg.init_s)
                            .unwrap_or(0);
                        buf.drain(..keep);
                    }
                }
            }
            Phase::Tracking(tr) => {
                if tr.window.back().is_some_and(|m| m.0 > t_s) {
                    return;
                }
                self.used += 1;
                tr.window.push_back((t_s, sensor_m, range_m));
            }
        }
    }

    /// Fits the newest window and returns the estimate at `t_s` (None before the first fix).
    pub fn estimate(&mut self, t_s: f64) -> Option<TargetEstimate> {
        let Phase::Tracking(tr) = &mut self.phase else {
            return None;
        };
        if t_s > tr.t_s {
            // Two pursuers: the mirror image through the line joining them is the rival.
            let line = match self.latest.iter().flatten().collect::<Vec<_>>()[..] {
                [a, b] => Some((*a, *b)),
                _ => None,
            };
            let (capped, maneuver, flipped) = solve(tr, t_s, &self.cfg, &self.room, line);
            self.capped += capped;
            self.flips += u64::from(flipped);
            self.maneuvers += u64::from(maneuver);
            if tr
                .bad_since_s
                .is_some_and(|b| t_s - b > self.cfg.lost_after_s)
            {
                // Lost: search again, from the newest second of ranges on.
                let recent: Vec<(f64, Vec3, f64)> = tr
                    .window
                    .iter()
                    .copied()
                    .filter(|m| m.0 >= t_s - 1.0)
                    .collect();
                self.losses += 1;
                self.next_fix_s = f64::NEG_INFINITY;
                self.phase = Phase::Collecting(recent);
                return None;
            }
        }
        let dt = t_s - tr.t_s;
        let x = &tr.x;
        Some(TargetEstimate {
            t_s,
            position_m: Vec3::new(x[0] + x[3] * dt, x[1] + x[4] * dt, x[2] + x[5] * dt),
            velocity_m_s: Vec3::new(x[3], x[4], x[5]),
            bias_m: x[6],
            sigma_position_m: Vec3::new(
                tr.cov[0][0].sqrt(),
                tr.cov[1][1].sqrt(),
                tr.cov[2][2].sqrt(),
            ),
            maneuvering: t_s < tr.maneuver_until_s,
        })
    }
}

fn cost(p: Vec3, ms: &[(f64, Vec3, f64)]) -> f64 {
    ms.iter()
        .map(|(_, q, r)| ((p - *q).norm() - r).powi(2))
        .sum()
}

/// The ranges with the calibrated bias taken off.
fn unbiased(ms: &[(f64, Vec3, f64)], bias_m: f64) -> Vec<(f64, Vec3, f64)> {
    ms.iter().map(|&(t, q, r)| (t, q, r - bias_m)).collect()
}

/// Gauss-Newton on a static position; returns it with its covariance (unit range variance).
fn refine(mut p: Vec3, ms: &[(f64, Vec3, f64)]) -> (Vec3, [[f64; 3]; 3]) {
    let mut cov = [[0.0; 3]; 3];
    for _ in 0..15 {
        let mut a = [[0.0; 3]; 3];
        let mut g = [0.0; 3];
        for (_, q, r) in ms {
            let d = p - *q;
            let n = d.norm().max(1e-6);
            let j = [d.x / n, d.y / n, d.z / n];
            let e = r - n;
            for i in 0..3 {
                g[i] += j[i] * e;
                for k in 0..3 {
                    a[i][k] += j[i] * j[k];
                }
            }
        }
        let Some(inv) = inverse3(&a) else { break };
        cov = inv;
        let step: Vec<f64> = (0..3)
            .map(|i| (0..3).map(|k| inv[i][k] * g[k]).sum())
            .collect();
        // Damped: a step longer than 0.5 m is shortened, so the search never jumps across rooms.
        let mut s = Vec3::new(step[0], step[1], step[2]);
        if s.norm() > 0.5 {
            s = s.scale(0.5 / s.norm());
        }
        p = p + s;
        if s.norm() < 1e-5 {
            break;
        }
    }
    (p, cov)
}

fn inverse3(a: &[[f64; 3]; 3]) -> Option<[[f64; 3]; 3]> {
    let det = a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0]);
    if det.abs() < 1e-12 {
        return None;
    }
    let c = |i: usize, j: usize| {
        let (r0, r1) = ((i + 1) % 3, (i + 2) % 3);
        let (c0, c1) = ((j + 1) % 3, (j + 2) % 3);
        a[r0][c0] * a[r1][c1] - a[r0][c1] * a[r1][c0]
    };
    let mut inv = [[0.0; 3]; 3];
    for (i, row) in inv.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = c(j, i) / det;
        }
    }
    Some(inv)
}

/// The best static fit of `ms` in the room, if it beats every rival more than 0.5 m away.
fn initial_fix(ms: &[(f64, Vec3, f64)], cfg: &EstimatorConfig, room: &Geofence) -> Option<Track> {
    let step = cfg.search_step_m.max(0.05);
    let count = |lo: f64, hi: f64| ((hi - lo) / step).floor().max(0.0) as usize + 1;
    let (nx, ny, nz) = (
        count(room.min_m[0], room.max_m[0]),
        count(room.min_m[1], room.max_m[1]),
        count(0.0, room.max_m[2]),
    );
    let mut grid: Vec<(f64, Vec3)> = Vec::with_capacity(nx * ny * nz);
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                let p = Vec3::new(
                    room.min_m[0] + i as f64 * step,
                    room.min_m[1] + j as f64 * step,
                    k as f64 * step,
                );
                grid.push((cost(p, ms), p));
            }
        }
    }
    grid.sort_by(|a, b| a.0.total_cmp(&b.0));
    // Refine the best few distinct basins.
    let mut fits: Vec<(f64, Vec3, [[f64; 3]; 3])> = Vec::new();
    for (_, p0) in grid.iter().take(400) {
        if fits.iter().any(|(_, p, _)| (*p - *p0).norm() < 0.6) {
            continue;
        }
        let (p, cov) = refine(*p0, ms);
        fits.push((cost(p, ms), p, cov));
        if fits.len() == 6 {
            break;
        }
    }
    fits.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (best_cost, best, cov) = *fits.first()?;
    let sigma2 = cfg.range_noise_m.powi(2);
    // A rival whose cost is within a chi-square margin of the best is a real alternative.
    let margin = 25.0 * sigma2;
    if fits
        .iter()
        .skip(1)
        .any(|(c, p, _)| (*p - best).norm() > 0.5 && *c - best_cost < margin)
    {
        return None;
    }
    if !room.contains(Vec3::new(best.x, best.y, best.z.max(room.min_m[2]))) && best.z >= 0.0 {
        return None;
    }
    let last_t = ms.last().map_or(0.0, |m| m.0);
    let mut c = [[0.0; N]; N];
    for i in 0..3 {
        for k in 0..3 {
            c[i][k] = sigma2 * cov[i][k];
        }
    }
    Some(Track {
        t_s: last_t,
        x: [
            best.x,
            best.y,
            best.z.max(0.0),
            0.0,
            0.0,
            0.0,
            cfg.range_bias_m,
        ],
        cov: c,
        window: VecDeque::new(),
        maneuver_until_s: f64::NEG_INFINITY,
        floor_s: f64::NEG_INFINITY,
        bad_since_s: None,
        fixed_s: last_t,
    })
}

/// Solves `a x = b` for a symmetric positive definite `a` (Cholesky); None if it is not.
fn cholesky_solve(a: &Mat, b: &[f64; N]) -> Option<[f64; N]> {
    let mut l = [[0.0; N]; N];
    for i in 0..N {
        for j in 0..=i {
            let s: f64 = a[i][j] - (0..j).map(|k| l[i][k] * l[j][k]).sum::<f64>();
            if i == j {
                if s <= 0.0 {
                    return None;
                }
                l[i][i] = s.sqrt();
            } else {
                l[i][j] = s / l[j][j];
            }
        }
    }
    let mut y = [0.0; N];
    for i in 0..N {
        y[i] = (b[i] - (0..i).map(|k| l[i][k] * y[k]).sum::<f64>()) / l[i][i];
    }
    let mut x = [0.0; N];
    for i in (0..N).rev() {
        x[i] = (y[i] - (i + 1..N).map(|k| l[k][i] * x[k]).sum::<f64>()) / l[i][i];
    }
    Some(x)
}

fn inverse(a: &Mat) -> Option<Mat> {
    let mut inv = [[0.0; N]; N];
    for c in 0..N {
        let mut e = [0.0; N];
        e[c] = 1.0;
        let col = cholesky_solve(a, &e)?;
        for r in 0..N {
            inv[r][c] = col[r];
        }
    }
    Some(inv)
}

/// Gauss-Newton on the window from `x`, with the prior `(prior, weights)`. Returns the
/// solution, its information matrix, the total cost and how many ranges were down-weighted.
fn fit(
    mut x: [f64; N],
    prior: &[f64; N],
    weights: &[f64; N],
    ms: &[(f64, Vec3, f64)],
    t_s: f64,
    cfg: &EstimatorConfig,
    iterations: usize,
) -> ([f64; N], Mat, f64, u64) {
    let sigma2 = cfg.range_noise_m.powi(2);
    let k = 3.0 * cfg.range_noise_m;
    let mut a = [[0.0; N]; N];
    let mut capped = 0;
    let mut cost = 0.0;
    for it in 0..=iterations {
        a = [[0.0; N]; N];
        let mut g = [0.0; N];
        cost = 0.0;
        for i in 0..N {
            a[i][i] = weights[i];
            g[i] = weights[i] * (prior[i] - x[i]);
            cost += weights[i] * (prior[i] - x[i]).powi(2);
        }
        capped = 0;
        for &(tm, q, r) in ms {
            let age = tm - t_s;
            let d = Vec3::new(x[0] + x[3] * age, x[1] + x[4] * age, x[2] + x[5] * age) - q;
            let n = d.norm().max(0.05);
            let res = r - n - x[6];
            let u = [d.x / n, d.y / n, d.z / n];
            let j = [u[0], u[1], u[2], u[0] * age, u[1] * age, u[2] * age, 1.0];
            // Huber: beyond three standard deviations a residual counts linearly.
            let w = if res.abs() > k {
                capped += 1;
                cost += (2.0 * k * res.abs() - k * k) / sigma2;
                k / res.abs() / sigma2
            } else {
                cost += res * res / sigma2;
                1.0 / sigma2
            };
            for i in 0..N {
                g[i] += w * j[i] * res;
                for c in 0..N {
                    a[i][c] += w * j[i] * j[c];
                }
            }
        }
        if it == iterations {
            break;
        }
        let Some(step) = cholesky_solve(&a, &g) else {
            break;
        };
        let len = (step[0].powi(2) + step[1].powi(2) + step[2].powi(2)).sqrt();
        let scale = if len > 0.5 { 0.5 / len } else { 1.0 };
        for i in 0..N {
            x[i] += scale * step[i];
        }
    }
    (x, a, cost, capped)
}

/// One moving-horizon fit at `t_s`. Returns (ranges down-weighted, manoeuvre newly detected,
/// switched to the mirror image through `pair`'s line).
fn solve(
    tr: &mut Track,
    t_s: f64,
    cfg: &EstimatorConfig,
    room: &Geofence,
    pair: Option<(Vec3, Vec3)>,
) -> (u64, bool, bool) {
    let maneuvering = t_s < tr.maneuver_until_s;
    let window = if maneuvering {
        cfg.maneuver_window_s
    } else {
        cfg.window_s
    };
    while tr.window.front().is_some_and(|m| m.0 < t_s - cfg.window_s) {
        tr.window.pop_front();
    }
    let from = (t_s - window).max(if maneuvering {
        f64::NEG_INFINITY
    } else {
        tr.floor_s
    });
    let ms: Vec<(f64, Vec3, f64)> = tr.window.iter().copied().filter(|m| m.0 >= from).collect();
    // The prior: the previous solution carried to t_s.
    let dt = t_s - tr.t_s;
    let mut prior = tr.x;
    for i in 0..3 {
        prior[i] += prior[i + 3] * dt;
    }
    // A manoeuvre frees the horizontal velocity; dashes are horizontal, so not the vertical.
    let mut weights = [0.0; N];
    for i in 0..2 {
        let v_sigma = if maneuvering {
            10.0 * cfg.prior_velocity_m_s
        } else {
            cfg.prior_velocity_m_s
        };
        weights[i] = 1.0 / cfg.prior_position_m.powi(2);
        weights[i + 3] = 1.0 / v_sigma.powi(2);
    }
    // A fresh fix's height may be off by decimetres: it settles freely before it is held.
    let settled = t_s - tr.fixed_s > cfg.height_settle_s;
    weights[2] = 1.0
        / if settled {
            cfg.prior_height_m
        } else {
            cfg.prior_position_m
        }
        .powi(2);
    weights[5] = 1.0
        / if settled {
            cfg.prior_vertical_velocity_m_s
        } else {
            cfg.prior_velocity_m_s
        }
        .powi(2);
    // The bias is calibrated: held where it is.
    weights[6] = 1e12;
    // The two velocity priors (previous, and zero) combine into one.
    let still = 1.0 / cfg.still_prior_m_s.powi(2);
    for i in 3..6 {
        prior[i] *= weights[i] / (weights[i] + still);
        weights[i] += still;
    }
    let (mut x, mut a, mut cost, capped) = fit(prior, &prior, &weights, &ms, t_s, cfg, 3);
    // A fit far worse than the noise means the solution sits in the wrong basin: after a dash
    // across the line through two pursuers both ranges grow alike, and only a search finds on
    // which side the target went (the pursuers' own motion since then decides it).
    if ms.len() >= 10 && cost / ms.len() as f64 > cfg.maneuver_residual.powi(2) {
        let mut best: Option<(f64, [f64; N])> = None;
        let step = 0.25;
        for i in -8i32..=8 {
            for j in -8i32..=8 {
                // Each place as a still target and as one moving as now: a still target on
                // the wrong side of two pursuers looks like one moving along their line.
                for still in [false, true] {
                    let mut c = x;
                    c[0] += i as f64 * step;
                    c[1] += j as f64 * step;
                    if still {
                        c[3] = 0.0;
                        c[4] = 0.0;
                    }
                    let (_, _, cc, _) = fit(c, &prior, &weights, &ms, t_s, cfg, 0);
                    if best.is_none_or(|b| cc < b.0) {
                        best = Some((cc, c));
                    }
                }
            }
        }
        if let Some((_, c)) = best {
            let (cx, ca, cc, _) = fit(c, &prior, &weights, &ms, t_s, cfg, 4);
            if cc < cost {
                (x, a, cost) = (cx, ca, cc);
            }
        }
    }
    // Two pursuers cannot tell, for a while, a target on one side of their line from its mirror
    // image moving along the line. The mirror hypothesis (the solution and its prior reflected
    // through the line, moving as reflected or still) is fitted too and kept if it explains the
    // window better: the prior, itself a guess of one side, must not decide.
    let mut flipped = false;
    if let (Some((p0, p1)), true) = (pair, ms.len() >= 10) {
        let d = Vec3::new(p1.x - p0.x, p1.y - p0.y, 0.0);
        if d.norm() > 0.3 {
            let u = d.scale(1.0 / d.norm());
            let n = Vec3::new(-u.y, u.x, 0.0);
            let reflect = |v: &[f64; N]| {
                let (off, vn) = (
                    (v[0] - p0.x) * n.x + (v[1] - p0.y) * n.y,
                    v[3] * n.x + v[4] * n.y,
                );
                let mut m = *v;
                m[0] -= 2.0 * off * n.x;
                m[1] -= 2.0 * off * n.y;
                m[3] -= 2.0 * vn * n.x;
                m[4] -= 2.0 * vn * n.y;
                m
            };
            let off = (x[0] - p0.x) * n.x + (x[1] - p0.y) * n.y;
            if off.abs() > 0.05 {
                let mirrored_prior = reflect(&prior);
                let moving = reflect(&x);
                let mut still = moving;
                still[3] = 0.0;
                still[4] = 0.0;
                let mut best: Option<([f64; N], Mat, f64)> = None;
                for c in [moving, still] {
                    let (cx, ca, cc, _) = fit(c, &mirrored_prior, &weights, &ms, t_s, cfg, 3);
                    if cc < best.as_ref().map_or(cost - 4.0, |b| b.2) {
                        best = Some((cx, ca, cc));
                    }
                }
                if let Some((cx, ca, cc)) = best {
                    (x, a, cost) = (cx, ca, cc);
                    flipped = true;
                }
            }
        }
    }
    let explained = ms.len() < 10 || cost / (ms.len() as f64) <= cfg.maneuver_residual.powi(2);
    tr.bad_since_s = if explained {
        None
    } else {
        tr.bad_since_s.or(Some(t_s))
    };
    // The target is in the room (a mirror image beyond a wall is not) and flies no faster than
    // a drone can.
    x[0] = x[0].clamp(room.min_m[0], room.max_m[0]);
    x[1] = x[1].clamp(room.min_m[1], room.max_m[1]);
    x[2] = x[2].clamp(0.0, room.max_m[2]);
    let v = (x[3].powi(2) + x[4].powi(2) + x[5].powi(2)).sqrt();
    if v > cfg.max_speed_m_s {
        for xi in &mut x[3..6] {
            *xi *= cfg.max_speed_m_s / v;
        }
    }
    // Is the newest half second explained? If not, the target manoeuvres.
    let recent: Vec<f64> = ms
        .iter()
        .filter(|m| m.0 >= t_s - 0.5)
        .map(|&(tm, q, r)| {
            let age = tm - t_s;
            let p = Vec3::new(x[0] + x[3] * age, x[1] + x[4] * age, x[2] + x[5] * age);
            (r - (p - q).norm() - x[6]) / cfg.range_noise_m
        })
        .collect();
    let mut detected = false;
    if recent.len() >= 5 {
        let rms = (recent.iter().map(|e| e * e).sum::<f64>() / recent.len() as f64).sqrt();
        if rms > cfg.maneuver_residual {
            detected = !maneuvering;
            tr.maneuver_until_s = t_s + cfg.maneuver_hold_s;
            tr.floor_s = t_s - 0.5 * cfg.maneuver_window_s;
        }
    }
    tr.x = x;
    tr.t_s = t_s;
    if let Some(c) = inverse(&a) {
        tr.cov = c;
    }
    (capped, detected, flipped)
}

#[cfg(test)]
mod tests {
    use super::*;
    use faults::Rng;

    fn room() -> Geofence {
        Geofence {
            min_m: [-3.0, -3.0, 0.3],
            max_m: [3.0, 3.0, 2.5],
        }
    }

    /// Two sensors circling a still target on opposite sides, 0.3 m above it, oscillating
    /// vertically in phase.
    fn circling(t: f64, k: usize, centre: Vec3) -> Vec3 {
        let a = 0.4 * t + std::f64::consts::PI * k as f64;
        let z = centre.z + 0.3 + 0.25 * (1.6 * t).sin();
        Vec3::new(centre.x + 1.2 * a.cos(), centre.y + 1.2 * a.sin(), z)
    }

    /// Ranges from `sensors` pursuers circling `target`, with `bias`, for `seconds`.
    fn track_still(
        sensors: usize,
        bias: f64,
        cfg: EstimatorConfig,
        seconds: f64,
    ) -> TargetEstimate {
        let target = Vec3::new(0.7, -0.4, 1.3);
        let mut e = TargetEstimator::new(cfg, room(), sensors);
        let mut rng = Rng::new(5);
        let mut t = 0.0;
        while t < seconds {
            for k in 0..sensors {
                let a = 0.4 * t + 2.0 * std::f64::consts::PI * k as f64 / sensors as f64;
                let q = Vec3::new(
                    target.x + 1.2 * a.cos(),
                    target.y + 1.2 * a.sin(),
                    target.z + 0.3 + 0.25 * (1.6 * t).sin(),
                );
                e.add_range(t, k, q, (target - q).norm() + bias + 0.05 * rng.gaussian());
            }
            e.estimate(t);
            t += 0.05;
        }
        let est = e.estimate(t).expect("tracking");
        assert!((est.position_m - target).norm() < 0.06, "{est:?}");
        // Across both lines of sight only the circling observes the target: the least certain part.
        assert!(est.velocity_m_s.norm() < 0.05, "{est:?}");
        est
    }

    #[test]
    fn finds_and_tracks_a_still_target_from_two_circling_sensors() {
        track_still(2, 0.0, EstimatorConfig::default(), 30.0);
    }

    #[test]
    fn takes_a_calibrated_bias_off_the_ranges() {
        let est = track_still(
            3,
            0.1,
            EstimatorConfig {
                range_bias_m: 0.1,
                ..Default::default()
            },
            30.0,
        );
        assert!((est.bias_m - 0.1).abs() < 1e-6, "{est:?}");
    }

    #[test]
    fn sensors_in_one_plane_never_commit_to_a_mirror_image() {
        // No vertical motion: the target and its mirror through the sensors' plane z = 1 explain
        // the ranges equally, so no fix is made.
        let target = Vec3::new(0.5, 0.0, 1.5);
        let mut e = TargetEstimator::new(EstimatorConfig::default(), room(), 2);
        let mut t = 0.0;
        while t < 10.0 {
            for k in 0..2 {
                let mut q = circling(t, k, target);
                q.z = 1.0;
                e.add_range(t, k, q, (target - q).norm());
            }
            t += 0.05;
        }
        assert!(!e.is_tracking());
    }

    #[test]
    fn follows_a_dash() {
        let mut e = TargetEstimator::new(EstimatorConfig::default(), room(), 3);
        let mut rng = Rng::new(9);
        let start = Vec3::new(0.0, 0.0, 1.2);
        let pos = |t: f64| {
            if t < 10.0 {
                start
            } else {
                start + Vec3::new((t - 10.0).min(1.5), 0.0, 0.0)
            }
        };
        let mut t = 0.0;
        let mut worst_after: f64 = 0.0;
        while t < 16.0 {
            for k in 0..3 {
                let a = 0.4 * t + 2.094 * k as f64;
                let c = pos(t);
                let q = Vec3::new(
                    c.x + 1.2 * a.cos(),
                    c.y + 1.2 * a.sin(),
                    1.5 + 0.25 * (1.6 * t).sin(),
                );
                e.add_range(t, k, q, (pos(t) - q).norm() + 0.05 * rng.gaussian());
            }
            let est = e.estimate(t);
            if t > 13.0 {
                worst_after = worst_after.max((est.expect("tracking").position_m - pos(t)).norm());
            }
            t += 0.05;
        }
        assert!(worst_after < 0.15, "{worst_after}");
    }
}
