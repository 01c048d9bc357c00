//! The fit: for each axis a grid over dead time, time constant and deadband, with the two gain
//! coefficients by least squares at each point (the response is linear in them), scored by the
//! squared error of the simulated against the logged response over every log at once.

use crate::telemetry::{Log, TelemetryRow};
use crate::{AxisResponse, HoverNoise, IdentifyError, Response, TiltResponse};
use geometry::{tello_velocity_in_body, wrap_deg};

/// Below this height the drone is on the ground (a Tello's ToF reads 0.1 m there).
const AIRBORNE_M: f64 = 0.2;
/// An axis is identifiable from a log with at least this many samples of stick on it.
const MIN_EXCITED: usize = 30;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Axis {
    Forward,
    Lateral,
    Yaw,
}

impl Axis {
    fn stick(self) -> usize {
        match self {
            Axis::Forward => 1,
            Axis::Lateral => 0,
            Axis::Yaw => 3,
        }
    }

    fn name(self) -> &'static str {
        match self {
            Axis::Forward => "forward",
            Axis::Lateral => "lateral",
            Axis::Yaw => "yaw",
        }
    }
}

/// How well a model explains one log: R^2 of each response (None where the log does not move
/// that stick enough to tell).
#[derive(Debug, Clone, PartialEq)]
pub struct FitQuality {
    /// The log's name.
    pub log: String,
    /// Rows that count: airborne, with sticks being sent (the first and last left out).
    pub samples: usize,
    /// R^2 of the forward velocity.
    pub forward: Option<f64>,
    /// R^2 of the rightward velocity.
    pub lateral: Option<f64>,
    /// R^2 of the yaw rate.
    pub yaw: Option<f64>,
    /// R^2 of the pitch against the forward stick.
    pub pitch: Option<f64>,
    /// R^2 of the roll against the right stick.
    pub roll: Option<f64>,
}

/// The model and how well it explains each log it was fitted on.
#[derive(Debug, Clone)]
pub struct Identified {
    /// The fitted model.
    pub response: Response,
    /// How well it explains each log, in the order the logs were given.
    pub quality: Vec<FitQuality>,
}

/// One log's signals for the fit.
struct Signals {
    t: Vec<f64>,
    /// Sticks the drone got (zero where the app was not sending).
    rc: Vec<[f64; 4]>,
    /// Body forward and right velocity (m/s), yaw rate clockwise (deg/s).
    forward: Vec<f64>,
    lateral: Vec<f64>,
    yaw_rate: Vec<f64>,
    pitch: Vec<f64>,
    roll: Vec<f64>,
    tof: Vec<f64>,
    /// Rows that count: airborne, sticks being sent, a yaw rate defined.
    used: Vec<bool>,
}

impl Signals {
    fn of(log: &Log) -> Signals {
        let r: &[TelemetryRow] = &log.rows;
        let n = r.len();
        let body =
            |row: &TelemetryRow| tello_velocity_in_body([row.v_m_s[0], row.v_m_s[1]], row.yaw_deg);
        let yaw_rate = (0..n)
            .map(|k| {
                if k == 0 || k + 1 == n {
                    0.0
                } else {
                    wrap_deg(r[k + 1].yaw_deg - r[k - 1].yaw_deg) / (r[k + 1].t_s - r[k - 1].t_s)
                }
            })
            .collect();
        Signals {
            t: r.iter().map(|x| x.t_s).collect(),
            rc: r
                .iter()
                .map(|x| if x.sticks_sent { x.rc } else { [0.0; 4] })
                .collect(),
            forward: r.iter().map(|x| body(x)[0]).collect(),
            lateral: r.iter().map(|x| body(x)[1]).collect(),
            yaw_rate,
            pitch: r.iter().map(|x| x.pitch_deg).collect(),
            roll: r.iter().map(|x| x.roll_deg).collect(),
            tof: r.iter().map(|x| x.tof_m).collect(),
            used: (0..n)
                .map(|k| k > 0 && k + 1 < n && r[k].sticks_sent && r[k].tof_m > AIRBORNE_M)
                .collect(),
        }
    }

    fn output(&self, axis: Axis) -> &[f64] {
        match axis {
            Axis::Forward => &self.forward,
            Axis::Lateral => &self.lateral,
            Axis::Yaw => &self.yaw_rate,
        }
    }

    /// Stick `i` in effect `delay_s` before each row (held between rows; zero before the log).
    fn delayed(&self, i: usize, delay_s: f64) -> Vec<f64> {
        let mut j = 0usize;
        let mut out = Vec::with_capacity(self.t.len());
        for &t in &self.t {
            let at = t - delay_s + 1e-9;
            while j + 1 < self.t.len() && self.t[j + 1] <= at {
                j += 1;
            }
            out.push(if self.t[j] <= at { self.rc[j][i] } else { 0.0 });
        }
        out
    }

    fn excited(&self, i: usize, deadband: f64) -> usize {
        (0..self.t.len())
            .filter(|&k| self.used[k] && self.rc[k][i].abs() > deadband.max(1.0))
            .count()
    }
}

/// A first-order lag of `input` (sampled at `t`, held between samples), starting at rest.
fn lag(t: &[f64], input: &[f64], tau_s: f64) -> Vec<f64> {
    let mut out = vec![0.0; t.len()];
    for k in 1..t.len() {
        let a = 1.0 - (-(t[k] - t[k - 1]) / tau_s).exp();
        out[k] = out[k - 1] + a * (input[k - 1] - out[k - 1]);
    }
    out
}

/// The response of `axis` to its delayed stick, simulated over a log.
fn simulate(s: &Signals, stick: usize, m: &AxisResponse) -> Vec<f64> {
    let u: Vec<f64> = s
        .delayed(stick, m.delay_s)
        .into_iter()
        .map(|u| m.steady(u))
        .collect();
    lag(&s.t, &u, m.tau_s)
}

fn r2(y: &[f64], yhat: &[f64], used: &[bool]) -> f64 {
    let pts: Vec<(f64, f64)> = y
        .iter()
        .zip(yhat)
        .zip(used)
        .filter(|(_, u)| **u)
        .map(|((a, b), _)| (*a, *b))
        .collect();
    r_squared(&pts)
}

/// R^2 of predictions against what was measured, from (measured, predicted) pairs: the share of
/// the measured variance the prediction explains (NaN when there is none to explain).
pub fn r_squared(pairs: &[(f64, f64)]) -> f64 {
    let mean = pairs.iter().map(|p| p.0).sum::<f64>() / pairs.len().max(1) as f64;
    let tot: f64 = pairs.iter().map(|p| (p.0 - mean).powi(2)).sum();
    let res: f64 = pairs.iter().map(|p| (p.0 - p.1).powi(2)).sum();
    if tot > 0.0 {
        1.0 - res / tot
    } else {
        f64::NAN
    }
}

/// One log's part of a two-term least squares: the logged `y`, the two regressors `p` and `q`,
/// and the rows that count.
type Part<'a> = (&'a [f64], Vec<f64>, Vec<f64>, &'a [bool]);

/// Least squares of `y ~ a * p + b * q` over the used rows of every log; the coefficients and
/// the residual sum.
fn two_term(parts: &[Part]) -> Option<([f64; 2], f64)> {
    let (mut pp, mut pq, mut qq, mut py, mut qy, mut yy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for (y, p, q, used) in parts {
        for k in 0..y.len() {
            if used[k] {
                pp += p[k] * p[k];
                pq += p[k] * q[k];
                qq += q[k] * q[k];
                py += p[k] * y[k];
                qy += q[k] * y[k];
                yy += y[k] * y[k];
            }
        }
    }
    let det = pp * qq - pq * pq;
    if det.abs() <= 1e-12 * (pp * qq).max(1e-300) {
        return None;
    }
    let a = (py * qq - qy * pq) / det;
    let b = (qy * pp - py * pq) / det;
    let sse = yy - 2.0 * (a * py + b * qy) + a * a * pp + 2.0 * a * b * pq + b * b * qq;
    Some(([a, b], sse))
}

fn grid(from: f64, to: f64, step: f64) -> impl Iterator<Item = f64> {
    let n = ((to - from) / step).round() as usize;
    (0..=n).map(move |k| from + step * k as f64)
}

fn fit_axis(signals: &[Signals], axis: Axis) -> Result<AxisResponse, IdentifyError> {
    let i = axis.stick();
    let logs: Vec<&Signals> = signals
        .iter()
        .filter(|s| s.excited(i, 0.0) >= MIN_EXCITED)
        .collect();
    if logs.is_empty() {
        return Err(IdentifyError::Model(format!(
            "no log moves the {} stick enough to identify it",
            axis.name()
        )));
    }
    let mut best: Option<(f64, AxisResponse)> = None;
    for delay_s in grid(0.0, 1.2, 0.1) {
        let delayed: Vec<Vec<f64>> = logs.iter().map(|s| s.delayed(i, delay_s)).collect();
        for deadband in grid(0.0, 8.0, 1.0) {
            // The two gain terms of the steady response, before the lag.
            let basis: Vec<(Vec<f64>, Vec<f64>)> = delayed
                .iter()
                .map(|u| {
                    let p: Vec<f64> = u
                        .iter()
                        .map(|u| u.signum() * (u.abs() - deadband).max(0.0))
                        .collect();
                    let q: Vec<f64> = p.iter().zip(u).map(|(p, u)| p * u.abs()).collect();
                    (p, q)
                })
                .collect();
            for tau_s in grid(0.05, 1.5, 0.05) {
                let parts: Vec<Part> = logs
                    .iter()
                    .zip(&basis)
                    .map(|(s, (p, q))| {
                        (
                            s.output(axis),
                            lag(&s.t, p, tau_s),
                            lag(&s.t, q, tau_s),
                            s.used.as_slice(),
                        )
                    })
                    .collect();
                let Some((gain, sse)) = two_term(&parts) else {
                    continue;
                };
                let m = AxisResponse {
                    delay_s,
                    tau_s,
                    deadband,
                    gain,
                };
                // A gain curve that turns over within the stick's range is not a drone's.
                let monotone =
                    (1..=10).all(|k| m.steady(10.0 * k as f64) >= m.steady(10.0 * (k - 1) as f64));
                if monotone && best.as_ref().is_none_or(|(b, _)| sse < *b) {
                    best = Some((sse, m));
                }
            }
        }
    }
    best.map(|(_, m)| m).ok_or_else(|| {
        IdentifyError::Model(format!("the {} response could not be fitted", axis.name()))
    })
}

/// `angle ~ k * u(t - d) + c`; the best `d` and `k`.
fn fit_tilt(
    signals: &[Signals],
    stick: usize,
    angle: fn(&Signals) -> &[f64],
) -> Option<TiltResponse> {
    let logs: Vec<&Signals> = signals
        .iter()
        .filter(|s| s.excited(stick, 0.0) >= MIN_EXCITED)
        .collect();
    let mut best: Option<(f64, TiltResponse)> = None;
    for delay_s in grid(0.0, 1.0, 0.1) {
        let ones: Vec<Vec<f64>> = logs.iter().map(|s| vec![1.0; s.t.len()]).collect();
        let parts: Vec<Part> = logs
            .iter()
            .zip(ones)
            .map(|(s, one)| (angle(s), s.delayed(stick, delay_s), one, s.used.as_slice()))
            .collect();
        if let Some(([k, _], sse)) = two_term(&parts) {
            if best.as_ref().is_none_or(|(b, _)| sse < *b) {
                best = Some((
                    sse,
                    TiltResponse {
                        delay_s,
                        deg_per_unit: k,
                    },
                ));
            }
        }
    }
    best.map(|(_, t)| t)
}

fn tilt_r2(s: &Signals, stick: usize, angle: &[f64], t: &TiltResponse) -> Option<f64> {
    if s.excited(stick, 0.0) < MIN_EXCITED {
        return None;
    }
    let u = s.delayed(stick, t.delay_s);
    let used = &s.used;
    // The trim (the angle at zero stick) is the log's own.
    let (n, sum) = (0..u.len())
        .filter(|&k| used[k])
        .fold((0.0, 0.0), |(n, a), k| {
            (n + 1.0, a + angle[k] - t.deg_per_unit * u[k])
        });
    let trim = sum / f64::max(n, 1.0);
    let pred: Vec<f64> = u.iter().map(|u| trim + t.deg_per_unit * u).collect();
    Some(r2(angle, &pred, used))
}

fn hover(signals: &[Signals]) -> HoverNoise {
    let (mut dev, mut means, mut tof2) = (Vec::new(), Vec::new(), Vec::new());
    for s in signals {
        // Rows with every stick at zero for the 2 s before: the drone is left to itself.
        let quiet: Vec<bool> = (0..s.t.len())
            .map(|k| {
                s.used[k]
                    && (0..=k)
                        .rev()
                        .take_while(|&j| s.t[k] - s.t[j] <= 2.0)
                        .all(|j| s.rc[j].iter().all(|u| *u == 0.0) && s.used[j])
            })
            .collect();
        for k in 0..s.t.len() {
            if !quiet[k] {
                continue;
            }
            let window: Vec<usize> = (0..s.t.len())
                .filter(|&j| quiet[j] && (s.t[j] - s.t[k]).abs() <= 2.5)
                .collect();
            if window.len() < 20 {
                continue;
            }
            for v in [&s.forward, &s.lateral] {
                let m = window.iter().map(|&j| v[j]).sum::<f64>() / window.len() as f64;
                dev.push(v[k] - m);
                means.push(m.abs());
            }
            if k >= 2 && quiet[k - 1] && quiet[k - 2] {
                tof2.push(s.tof[k] - 2.0 * s.tof[k - 1] + s.tof[k - 2]);
            }
        }
    }
    let rms = |v: &[f64]| (v.iter().map(|x| x * x).sum::<f64>() / v.len().max(1) as f64).sqrt();
    means.sort_by(f64::total_cmp);
    HoverNoise {
        velocity_std_m_s: rms(&dev),
        drift_m_s: means
            .get((means.len() as f64 * 0.95) as usize)
            .copied()
            .unwrap_or(0.0),
        // A white noise's second difference has six times its variance.
        tof_std_m: rms(&tof2) / 6f64.sqrt(),
    }
}

/// Fits every axis on all `logs` at once.
pub fn identify(logs: &[Log]) -> Result<Identified, IdentifyError> {
    let signals: Vec<Signals> = logs.iter().map(Signals::of).collect();
    let zero = TiltResponse {
        delay_s: 0.0,
        deg_per_unit: 0.0,
    };
    let response = Response {
        from: logs.iter().map(|l| l.name.clone()).collect(),
        forward: fit_axis(&signals, Axis::Forward)?,
        lateral: fit_axis(&signals, Axis::Lateral)?,
        yaw: fit_axis(&signals, Axis::Yaw)?,
        vertical: Response::ASSUMED_VERTICAL,
        pitch: fit_tilt(&signals, Axis::Forward.stick(), |s| &s.pitch).unwrap_or(zero),
        roll: fit_tilt(&signals, Axis::Lateral.stick(), |s| &s.roll).unwrap_or(zero),
        hover: hover(&signals),
    };
    let quality = logs
        .iter()
        .zip(&signals)
        .map(|(l, s)| quality(&response, &l.name, s))
        .collect();
    Ok(Identified { response, quality })
}

/// How well `response` explains a log (one it was not fitted on, for a fair score).
pub fn evaluate(response: &Response, log: &Log) -> FitQuality {
    quality(response, &log.name, &Signals::of(log))
}

fn quality(m: &Response, name: &str, s: &Signals) -> FitQuality {
    let axis = |a: Axis, r: &AxisResponse| {
        (s.excited(a.stick(), r.deadband) >= MIN_EXCITED)
            .then(|| r2(s.output(a), &simulate(s, a.stick(), r), &s.used))
    };
    FitQuality {
        log: name.to_string(),
        samples: s.used.iter().filter(|u| **u).count(),
        forward: axis(Axis::Forward, &m.forward),
        lateral: axis(Axis::Lateral, &m.lateral),
        yaw: axis(Axis::Yaw, &m.yaw),
        pitch: tilt_r2(s, Axis::Forward.stick(), &s.pitch, &m.pitch),
        roll: tilt_r2(s, Axis::Lateral.stick(), &s.roll, &m.roll),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A seeded stream of numbers in [0, 1).
    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64
    }

    /// A log flown by a drone with known responses: sticks held for 1-3 s at random values on
    /// every axis, the state sampled at 10 Hz (with jitter), and a little noise.
    fn synthetic(truth: &Response, seconds: f64, seed: u64) -> Log {
        let mut seed = seed;
        let dt_sim = 0.01;
        let (mut t, mut next_change) = (0.0, 0.0);
        let mut rc = [0.0f64; 4];
        let mut hist: Vec<(f64, [f64; 4])> = Vec::new();
        let (mut vf, mut vl, mut wr, mut yaw) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut next_sample = 0.0;
        let mut rows = Vec::new();
        let delayed = |hist: &[(f64, [f64; 4])], t: f64, d: f64, i: usize| {
            hist.iter()
                .rev()
                .find(|(th, _)| *th <= t - d)
                .map_or(0.0, |h| h.1[i])
        };
        while t < seconds {
            if t >= next_change {
                for (i, r) in rc.iter_mut().enumerate() {
                    let on = lcg(&mut seed) < 0.7;
                    *r = if on && i != 2 {
                        (lcg(&mut seed) * 200.0 - 100.0).round()
                    } else {
                        0.0
                    };
                }
                next_change = t + 1.0 + 2.0 * lcg(&mut seed);
            }
            hist.push((t, rc));
            let step =
                |x: f64, target: f64, tau: f64| x + (1.0 - (-dt_sim / tau).exp()) * (target - x);
            vf = step(
                vf,
                truth
                    .forward
                    .steady(delayed(&hist, t, truth.forward.delay_s, 1)),
                truth.forward.tau_s,
            );
            vl = step(
                vl,
                truth
                    .lateral
                    .steady(delayed(&hist, t, truth.lateral.delay_s, 0)),
                truth.lateral.tau_s,
            );
            wr = step(
                wr,
                truth.yaw.steady(delayed(&hist, t, truth.yaw.delay_s, 3)),
                truth.yaw.tau_s,
            );
            yaw = wrap_deg(yaw + wr * dt_sim);
            if t >= next_sample {
                let noise = |seed: &mut u64| (lcg(seed) - 0.5) * 0.02;
                let (f, l) = (vf + noise(&mut seed), vl + noise(&mut seed));
                rows.push(TelemetryRow {
                    t_s: t,
                    sticks_sent: true,
                    rc,
                    pitch_deg: truth.pitch.deg_per_unit * delayed(&hist, t, truth.pitch.delay_s, 1),
                    roll_deg: truth.roll.deg_per_unit * delayed(&hist, t, truth.roll.delay_s, 0),
                    yaw_deg: yaw,
                    v_m_s: {
                        let [x, y] = geometry::tello_velocity_from_body([f, l], yaw);
                        [x, y, 0.0]
                    },
                    tof_m: 1.0,
                });
                next_sample = t + 0.095 + 0.01 * lcg(&mut seed);
            }
            t += dt_sim;
        }
        Log {
            name: format!("synthetic-{seed}"),
            rows,
        }
    }

    fn known() -> Response {
        Response {
            from: vec![],
            forward: AxisResponse {
                delay_s: 0.5,
                tau_s: 0.6,
                deadband: 0.0,
                gain: [0.008, 0.00012],
            },
            lateral: AxisResponse {
                delay_s: 0.4,
                tau_s: 0.8,
                deadband: 2.0,
                gain: [0.012, 0.0],
            },
            yaw: AxisResponse {
                delay_s: 0.2,
                tau_s: 0.25,
                deadband: 3.0,
                gain: [0.3, 0.004],
            },
            vertical: Response::ASSUMED_VERTICAL,
            pitch: TiltResponse {
                delay_s: 0.2,
                deg_per_unit: -0.09,
            },
            roll: TiltResponse {
                delay_s: 0.2,
                deg_per_unit: 0.08,
            },
            hover: HoverNoise {
                velocity_std_m_s: 0.0,
                drift_m_s: 0.0,
                tof_std_m: 0.0,
            },
        }
    }

    #[test]
    fn recovers_known_constants_from_a_synthetic_flight() {
        let truth = known();
        let log = synthetic(&truth, 300.0, 7);
        let got = identify(std::slice::from_ref(&log)).unwrap();
        let m = &got.response;
        for (name, a, b) in [
            ("forward", &m.forward, &truth.forward),
            ("lateral", &m.lateral, &truth.lateral),
            ("yaw", &m.yaw, &truth.yaw),
        ] {
            // Delays on the 0.1 s grid; a time constant within a grid step or two; the gain
            // curve within 5 % of full scale over the stick's range.
            assert!((a.delay_s - b.delay_s).abs() <= 0.1 + 1e-9, "{name}: {a:?}");
            assert!((a.tau_s - b.tau_s).abs() <= 0.1 + 1e-9, "{name}: {a:?}");
            let full = b.steady(100.0);
            for u in [10.0, 25.0, 50.0, 100.0] {
                assert!(
                    (a.steady(u) - b.steady(u)).abs() <= 0.05 * full,
                    "{name} at {u}: {a:?}"
                );
            }
        }
        assert!(
            (m.pitch.deg_per_unit - -0.09).abs() < 0.005 && (m.pitch.delay_s - 0.2).abs() < 0.11,
            "{:?}",
            m.pitch
        );
        let q = &got.quality[0];
        assert!(
            q.forward.unwrap() > 0.95 && q.lateral.unwrap() > 0.95 && q.yaw.unwrap() > 0.9,
            "{q:?}"
        );
        // And on a flight it was not fitted on.
        let other = evaluate(m, &synthetic(&truth, 120.0, 99));
        assert!(
            other.forward.unwrap() > 0.95 && other.yaw.unwrap() > 0.9,
            "{other:?}"
        );
    }

    #[test]
    fn a_log_that_never_moves_a_stick_cannot_identify_it() {
        let mut log = synthetic(&known(), 60.0, 3);
        for r in &mut log.rows {
            r.rc[0] = 0.0;
        }
        let e = identify(&[log]).unwrap_err().to_string();
        assert!(e.contains("lateral"), "{e}");
    }

    #[test]
    fn the_model_round_trips_through_its_file() {
        let m = known();
        assert_eq!(Response::from_toml(&m.to_toml().unwrap()).unwrap(), m);
        assert!(Response::from_toml("forward = 3").is_err());
    }
}
