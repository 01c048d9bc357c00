//! Stereo and RGB-D pairs matched by header stamp as the messages come, from a bag or live
//! topics: each tracked picture takes the nearest partner within a tolerance once a later
//! partner shows none can be nearer (or the stream ends). Memory stays bounded when a
//! partner topic falls silent.

use std::collections::VecDeque;

/// Hardware-synchronised stereo carries one stamp on both pictures (realsense, EuRoC); 2 ms
/// leaves room for drivers that stamp each camera on its own.
pub const STEREO_TOLERANCE_NS: i64 = 2_000_000;
/// Colour and depth: TUM's associate.py pairs within 20 ms (realsense's aligned depth shares the
/// colour's stamp).
pub const RGBD_TOLERANCE_NS: i64 = 20_000_000;

/// At most this many pictures wait for a partner; the oldest is decided without one.
const MAX_WAITING: usize = 32;

/// A message with its header stamp.
#[derive(Debug, Clone)]
pub struct Stamped {
    /// Header stamp (nanoseconds).
    pub stamp_ns: i64,
    /// The message (CDR).
    pub data: Vec<u8>,
}

/// What became of a tracked picture.
#[derive(Debug, Clone)]
pub enum Paired {
    /// Paired with the partner nearest in stamp within the tolerance.
    Both {
        /// The index given with the tracked picture.
        index: usize,
        /// The tracked picture.
        first: Stamped,
        /// Its partner.
        second: Stamped,
    },
    /// No partner within the tolerance.
    Alone {
        /// The index given with the tracked picture.
        index: usize,
        /// The tracked picture.
        first: Stamped,
    },
}

/// Matches tracked pictures to partners (right pictures or depth) by header stamp.
#[derive(Debug)]
pub struct Pairer {
    tolerance_ns: i64,
    waiting: VecDeque<(usize, Stamped)>,
    partners: VecDeque<Stamped>,
    newest_partner_ns: i64,
    newest_first_ns: i64,
}

impl Pairer {
    /// A pairer that takes partners within `tolerance_ns` (nanoseconds) of a picture's stamp.
    pub fn new(tolerance_ns: i64) -> Pairer {
        Pairer {
            tolerance_ns,
            waiting: VecDeque::new(),
            partners: VecDeque::new(),
            newest_partner_ns: i64::MIN,
            newest_first_ns: i64::MIN,
        }
    }

    /// A tracked picture to pair.
    pub fn first(&mut self, index: usize, stamp_ns: i64, data: Vec<u8>) {
        self.passed(stamp_ns);
        self.waiting.push_back((index, Stamped { stamp_ns, data }));
    }

    /// A tracked picture not selected: only its stamp counts, to let old partners go.
    pub fn passed(&mut self, stamp_ns: i64) {
        self.newest_first_ns = self.newest_first_ns.max(stamp_ns);
    }

    /// A partner picture (right or depth).
    pub fn second(&mut self, stamp_ns: i64, data: Vec<u8>) {
        self.newest_partner_ns = self.newest_partner_ns.max(stamp_ns);
        self.partners.push_back(Stamped { stamp_ns, data });
    }

    /// The pictures decided: all of them when `flush` (the stream ended).
    pub fn ready(&mut self, flush: bool) -> Vec<Paired> {
        let mut out = Vec::new();
        while let Some((_, front)) = self.waiting.front() {
            let decided = flush
                || self.newest_partner_ns > front.stamp_ns.saturating_add(self.tolerance_ns)
                || self.waiting.len() > MAX_WAITING;
            if !decided {
                break;
            }
            let Some((index, first)) = self.waiting.pop_front() else {
                break;
            };
            let nearest = self
                .partners
                .iter()
                .enumerate()
                .filter(|(_, p)| (p.stamp_ns - first.stamp_ns).abs() <= self.tolerance_ns)
                .min_by_key(|(_, p)| (p.stamp_ns - first.stamp_ns).abs())
                .map(|(i, _)| i);
            out.push(match nearest {
                Some(i) => Paired::Both {
                    index,
                    second: self.partners[i].clone(),
                    first,
                },
                None => Paired::Alone { index, first },
            });
        }
        // Partners too old for any picture still to come or waiting.
        let oldest_needed = self
            .waiting
            .front()
            .map_or(self.newest_first_ns, |(_, f)| {
                f.stamp_ns.min(self.newest_first_ns)
            })
            .saturating_sub(self.tolerance_ns);
        while self
            .partners
            .front()
            .is_some_and(|p| p.stamp_ns < oldest_needed)
            || self.partners.len() > 4 * MAX_WAITING
        {
            self.partners.pop_front();
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn indices(p: &[Paired]) -> Vec<(usize, Option<i64>)> {
        p.iter()
            .map(|p| match p {
                Paired::Both { index, second, .. } => (*index, Some(second.stamp_ns)),
                Paired::Alone { index, .. } => (*index, None),
            })
            .collect()
    }

    #[test]
    fn pairs_the_nearest_partner_once_none_nearer_can_come() {
        let ms = 1_000_000;
        let mut p = Pairer::new(RGBD_TOLERANCE_NS);
        p.first(0, 100 * ms, vec![]);
        p.second(95 * ms, vec![]);
        assert!(p.ready(false).is_empty(), "a nearer depth may still come");
        p.second(103 * ms, vec![]);
        p.first(1, 133 * ms, vec![]);
        p.second(125 * ms, vec![]);
        let r = p.ready(false);
        assert_eq!(indices(&r), vec![(0, Some(103 * ms))]);
        p.first(2, 300 * ms, vec![]);
        let r = p.ready(true);
        assert_eq!(indices(&r), vec![(1, Some(125 * ms)), (2, None)]);
    }

    #[test]
    fn a_silent_partner_topic_does_not_hold_pictures_forever() {
        let mut p = Pairer::new(STEREO_TOLERANCE_NS);
        let mut decided = 0;
        for i in 0..1000 {
            p.first(i, i as i64 * 50_000_000, vec![0; 10]);
            decided += p.ready(false).len();
        }
        assert!(p.waiting.len() <= MAX_WAITING + 1);
        assert_eq!(decided + p.ready(true).len(), 1000);
        for i in 0..10_000 {
            p.second(i * 1000, vec![]);
        }
        p.ready(false);
        assert!(p.partners.len() <= 4 * MAX_WAITING);
    }
}
