//! Seeded, deterministic impairment of a datagram stream, for testing against bad Wi-Fi.
//!
//! A [`FaultProfile`] says how one direction of a link misbehaves (loss, delay, jitter,
//! duplication, outage windows). An [`Impairment`] applies it: for each datagram,
//! [`Impairment::fate`] returns the delays of the copies to deliver (none: dropped). The same seed
//! gives the same fates. It knows nothing of sockets or of what the datagrams mean; the simulator
//! and the bridge own the sending.

#![warn(missing_docs)]

use serde::Deserialize;
use std::time::Duration;

/// How one direction of a link misbehaves. All fields default to a perfect link.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultProfile {
    /// Probability that a datagram is lost, 0..=1.
    pub loss: f64,
    /// Base one-way delay added to every datagram.
    pub delay_ms: f64,
    /// Uniform jitter: each delay is drawn from `delay_ms +/- jitter_ms` (never below zero).
    pub jitter_ms: f64,
    /// Probability that a delivered datagram arrives twice (the copy with its own delay).
    pub duplicate: f64,
    /// Windows, from the start of the link, in which every datagram is lost.
    pub outages: Vec<Outage>,
    /// A repeating outage: `outage_s` of silence at the end of every `outage_every_s`.
    pub outage_every_s: Option<f64>,
    /// Length of each repeating outage, s (0: none).
    pub outage_s: f64,
    /// Probability that a datagram is held back an extra `reorder_ms`, so later ones overtake it.
    pub reorder: f64,
    /// The extra delay, ms, of a datagram held back by `reorder`.
    pub reorder_ms: f64,
}

/// A window in which the link is down, times from the start of the link.
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Outage {
    /// When the outage begins, s.
    pub start_s: f64,
    /// How long it lasts, s.
    pub duration_s: f64,
}

impl FaultProfile {
    /// Whether this is the default, perfect link (nothing to impair).
    pub fn is_perfect(&self) -> bool {
        *self == FaultProfile::default()
    }

    /// Checks that probabilities lie in 0..=1 and times are non-negative.
    pub fn validate(&self) -> Result<(), String> {
        for (name, p) in [
            ("loss", self.loss),
            ("duplicate", self.duplicate),
            ("reorder", self.reorder),
        ] {
            if !(0.0..=1.0).contains(&p) {
                return Err(format!("{name} = {p} must lie in 0..=1"));
            }
        }
        for (name, t) in [
            ("delay_ms", self.delay_ms),
            ("jitter_ms", self.jitter_ms),
            ("outage_s", self.outage_s),
            ("reorder_ms", self.reorder_ms),
        ] {
            if !(t >= 0.0 && t.is_finite()) {
                return Err(format!("{name} = {t} must be a non-negative number"));
            }
        }
        if let Some(every) = self.outage_every_s {
            if every.partial_cmp(&self.outage_s) != Some(std::cmp::Ordering::Greater) {
                return Err(format!(
                    "outage_every_s = {every} must exceed outage_s = {}",
                    self.outage_s
                ));
            }
        }
        for o in &self.outages {
            if !(o.start_s >= 0.0 && o.duration_s >= 0.0) {
                return Err(format!(
                    "outage {o:?} must have non-negative start_s and duration_s"
                ));
            }
        }
        Ok(())
    }

    /// Whether the link is down `t_s` after it started.
    pub fn in_outage(&self, t_s: f64) -> bool {
        if self
            .outages
            .iter()
            .any(|o| t_s >= o.start_s && t_s < o.start_s + o.duration_s)
        {
            return true;
        }
        match self.outage_every_s {
            Some(every) if self.outage_s > 0.0 => t_s % every >= every - self.outage_s,
            _ => false,
        }
    }
}

/// SplitMix64: tiny, fast and good enough to draw fates reproducibly.
#[derive(Debug, Clone)]
pub struct Rng(u64);

impl Rng {
    /// A generator whose sequence is fixed by `seed`.
    pub fn new(seed: u64) -> Rng {
        Rng(seed ^ 0x9E37_79B9_7F4A_7C15)
    }
    /// The next 64 random bits.
    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [0, 1).
    pub fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }
    /// Uniform in [-1, 1).
    pub fn signed(&mut self) -> f64 {
        self.unit() * 2.0 - 1.0
    }
    /// Standard normal (Box-Muller; `1 - u` keeps the logarithm finite).
    pub fn gaussian(&mut self) -> f64 {
        let (u1, u2) = (1.0 - self.unit(), self.unit());
        (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
    }
}

/// What happens to one datagram.
#[derive(Debug, Clone, PartialEq)]
pub enum Fate {
    /// Lost: nothing is delivered.
    Drop,
    /// Deliver one copy per delay.
    Deliver(Vec<Duration>),
}

/// One direction of a link under a [`FaultProfile`].
#[derive(Debug, Clone)]
pub struct Impairment {
    profile: FaultProfile,
    rng: Rng,
    dropped: u64,
    duplicated: u64,
}

impl Impairment {
    /// A link under `profile`, its fates drawn from `seed` (the same seed, the same fates).
    pub fn new(profile: FaultProfile, seed: u64) -> Impairment {
        Impairment {
            profile,
            rng: Rng::new(seed),
            dropped: 0,
            duplicated: 0,
        }
    }

    /// The profile it applies.
    pub fn profile(&self) -> &FaultProfile {
        &self.profile
    }

    /// The fate of a datagram sent `elapsed_s` after the link started.
    pub fn fate(&mut self, elapsed_s: f64) -> Fate {
        let p = &self.profile;
        // Draw every random number for every datagram, so that one fate does not shift the next.
        let (r_loss, r_dup, r_j1, r_j2) = (
            self.rng.unit(),
            self.rng.unit(),
            self.rng.signed(),
            self.rng.signed(),
        );
        let r_reorder = self.rng.unit();
        if p.in_outage(elapsed_s) || r_loss < p.loss {
            self.dropped += 1;
            return Fate::Drop;
        }
        let extra = if r_reorder < p.reorder {
            p.reorder_ms
        } else {
            0.0
        };
        let delay = |r: f64| {
            Duration::from_secs_f64(((p.delay_ms + r * p.jitter_ms).max(0.0) + extra) / 1000.0)
        };
        let mut copies = vec![delay(r_j1)];
        if r_dup < p.duplicate {
            self.duplicated += 1;
            copies.push(delay(r_j2));
        }
        Fate::Deliver(copies)
    }

    /// Datagrams dropped so far (loss and outages).
    pub fn dropped(&self) -> u64 {
        self.dropped
    }
    /// Datagrams delivered twice so far.
    pub fn duplicated(&self) -> u64 {
        self.duplicated
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn perfect_link_delivers_everything_at_once() {
        let mut i = Impairment::new(FaultProfile::default(), 1);
        for k in 0..1000 {
            assert_eq!(i.fate(k as f64), Fate::Deliver(vec![Duration::ZERO]));
        }
    }

    #[test]
    fn loss_and_duplication_rates_match_the_profile() {
        let p = FaultProfile {
            loss: 0.2,
            duplicate: 0.1,
            delay_ms: 50.0,
            jitter_ms: 30.0,
            ..Default::default()
        };
        let mut i = Impairment::new(p, 7);
        let (mut lost, mut dup) = (0, 0);
        for _ in 0..100_000 {
            match i.fate(0.0) {
                Fate::Drop => lost += 1,
                Fate::Deliver(c) => {
                    for d in &c {
                        let ms = d.as_secs_f64() * 1000.0;
                        assert!((20.0..=80.0).contains(&ms), "{ms}");
                    }
                    if c.len() == 2 {
                        dup += 1
                    }
                }
            }
        }
        assert!((lost as f64 / 1e5 - 0.2).abs() < 0.01, "{lost}");
        assert!((dup as f64 / 8e4 - 0.1).abs() < 0.01, "{dup}");
    }

    #[test]
    fn same_seed_same_fates_and_outages_drop_everything() {
        let p = FaultProfile {
            loss: 0.3,
            outages: vec![Outage {
                start_s: 1.0,
                duration_s: 2.0,
            }],
            outage_every_s: Some(10.0),
            outage_s: 1.0,
            ..Default::default()
        };
        let run = |seed| {
            let mut i = Impairment::new(p.clone(), seed);
            (0..200).map(|k| i.fate(k as f64 * 0.1)).collect::<Vec<_>>()
        };
        assert_eq!(run(3), run(3));
        assert_ne!(run(3), run(4));
        let fates = run(3);
        for (k, f) in fates.iter().enumerate().take(30).skip(10) {
            assert_eq!(*f, Fate::Drop, "t = {}", k as f64 * 0.1);
        }
        for (k, f) in fates.iter().enumerate().take(100).skip(90) {
            assert_eq!(*f, Fate::Drop, "periodic outage at t = {}", k as f64 * 0.1);
        }
        assert!(FaultProfile {
            loss: 1.5,
            ..Default::default()
        }
        .validate()
        .is_err());
        let mut held = Impairment::new(
            FaultProfile {
                reorder: 0.5,
                reorder_ms: 100.0,
                ..Default::default()
            },
            9,
        );
        let late = (0..1000)
            .filter(|_| held.fate(0.0) == Fate::Deliver(vec![Duration::from_millis(100)]))
            .count();
        assert!((400..600).contains(&late), "{late}");
    }
}
