//! Pose sources: a shared slot any producer writes, and a stream that degrades a perfect pose the
//! way a real tracker would (rate, noise, latency, dropouts), seeded.

use control::{PoseSample, PoseSource};
use faults::Rng;
use geometry::Pose;
use std::collections::VecDeque;
use std::time::Duration;
use tokio::sync::watch;
use tokio::task::JoinHandle;

/// The newest pose some producer published.
#[derive(Clone)]
pub struct SharedPose(watch::Receiver<Option<PoseSample>>);

impl SharedPose {
    /// A slot and the sender that fills it.
    pub fn channel() -> (watch::Sender<Option<PoseSample>>, SharedPose) {
        let (tx, rx) = watch::channel(None);
        (tx, SharedPose(rx))
    }
}

impl PoseSource for SharedPose {
    fn latest(&self) -> Option<PoseSample> {
        *self.0.borrow()
    }
}

/// How a pose stream differs from the truth.
#[derive(Debug, Clone, PartialEq)]
pub struct StreamOptions {
    /// Measurements per second.
    pub rate_hz: f64,
    /// Standard deviation of position noise per axis.
    pub noise_m: f64,
    /// Standard deviation of heading noise, degrees.
    pub noise_yaw_deg: f64,
    /// Time from measurement to delivery.
    pub latency_s: f64,
    /// Probability that a measurement never arrives.
    pub dropout: f64,
    /// Seed of the noise and dropout generator.
    pub seed: u64,
}

impl Default for StreamOptions {
    fn default() -> Self {
        StreamOptions {
            rate_hz: 30.0,
            noise_m: 0.01,
            noise_yaw_deg: 0.5,
            latency_s: 0.0,
            dropout: 0.0,
            seed: 0,
        }
    }
}

/// Samples `truth` at `rate_hz` and publishes degraded poses, stamped with their measurement time.
pub fn degraded<F>(truth: F, opts: StreamOptions) -> (SharedPose, JoinHandle<()>)
where
    F: Fn() -> Option<Pose> + Send + 'static,
{
    let (tx, source) = SharedPose::channel();
    let task = tokio::spawn(async move {
        let mut rng = Rng::new(opts.seed);
        let mut tick = tokio::time::interval(Duration::from_secs_f64(1.0 / opts.rate_hz.max(0.1)));
        tick.set_missed_tick_behavior(tokio::time::MissedTickBehavior::Skip);
        let latency = Duration::from_secs_f64(opts.latency_s.max(0.0));
        let mut in_flight: VecDeque<PoseSample> = VecDeque::new();
        loop {
            tick.tick().await;
            // Tokio's clock (the real one, unless a test pauses it).
            let now = tokio::time::Instant::now().into_std();
            if let Some(p) = truth() {
                let dropped = rng.unit() < opts.dropout;
                let noisy = Pose::new(
                    p.position_m.x + opts.noise_m * rng.gaussian(),
                    p.position_m.y + opts.noise_m * rng.gaussian(),
                    p.position_m.z + opts.noise_m * rng.gaussian(),
                    p.yaw_rad + opts.noise_yaw_deg.to_radians() * rng.gaussian(),
                );
                if !dropped {
                    in_flight.push_back(PoseSample {
                        pose: noisy,
                        measured: now,
                    });
                }
            }
            while in_flight
                .front()
                .is_some_and(|s| s.measured + latency <= now)
            {
                let s = in_flight.pop_front();
                if tx.send(s).is_err() {
                    return;
                }
            }
        }
    });
    (source, task)
}

#[cfg(test)]
mod tests {
    use super::*;

    // On tokio's paused clock: the stream's timing is what it asks for, whatever the load.
    #[tokio::test(start_paused = true)]
    async fn the_stream_has_the_asked_rate_noise_latency_and_dropouts() {
        let opts = StreamOptions {
            rate_hz: 50.0,
            noise_m: 0.01,
            latency_s: 0.1,
            dropout: 0.2,
            ..Default::default()
        };
        let (src, task) = degraded(|| Some(Pose::new(1.0, 2.0, 3.0, 0.0)), opts);
        let mut seen = Vec::new();
        let start = tokio::time::Instant::now();
        let mut last = None;
        while start.elapsed() < Duration::from_secs(2) {
            tokio::time::sleep(Duration::from_millis(5)).await;
            if let Some(s) = src.latest() {
                if last != Some(s.measured) {
                    last = Some(s.measured);
                    let now = tokio::time::Instant::now().into_std();
                    seen.push((s, now.duration_since(s.measured).as_secs_f64()));
                }
            }
        }
        task.abort();
        // 2 s at 50 Hz less 0.1 s of latency, 20 % dropped: about 76.
        assert!((55..=95).contains(&seen.len()), "{}", seen.len());
        let ages: Vec<f64> = seen.iter().map(|(_, a)| *a).collect();
        assert!(ages.iter().all(|a| *a >= 0.099 && *a < 0.2), "{ages:?}");
        let n = seen.len() as f64;
        let mean_x = seen.iter().map(|(s, _)| s.pose.position_m.x).sum::<f64>() / n;
        let sd_x = (seen
            .iter()
            .map(|(s, _)| (s.pose.position_m.x - mean_x).powi(2))
            .sum::<f64>()
            / n)
            .sqrt();
        assert!(
            (mean_x - 1.0).abs() < 0.005 && (0.006..0.015).contains(&sd_x),
            "{mean_x} {sd_x}"
        );
    }
}
