//! Live camera topics as a sequence: messages heard (as CDR bytes, from whatever subscribes)
//! set the cameras up once their camera_info and first pictures have come, then pair by stamp
//! and wait for the consumer in a bounded queue ([`DEFAULT_QUEUE`] pairs unless told); a pair that
//! finds the queue full is dropped and counted (the SLAM was busy), never queued without bound. IMU messages are kept
//! for levelling.

use crate::pair::{Paired, Pairer, Stamped, RGBD_TOLERANCE_NS, STEREO_TOLERANCE_NS};
use crate::{camera_info_topic, cdr, setup, Heard, Setup, TopicChoice, Topics};
use std::collections::HashMap;
use std::sync::mpsc::{Receiver, SyncSender, TrySendError};
use std::sync::{Arc, Mutex};
use std::time::Instant;

/// Pairs waiting for the consumer: a live camera's newest pictures matter more than a backlog.
pub const DEFAULT_QUEUE: usize = 2;

/// What a topic carries, for the subscriber.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Carries {
    /// `sensor_msgs/Image`.
    Image,
    /// `sensor_msgs/CompressedImage` (a `/compressed` or `/compressedDepth` topic).
    CompressedImage,
    /// `sensor_msgs/CameraInfo`.
    CameraInfo,
    /// `sensor_msgs/Imu`.
    Imu,
    /// `tf2_msgs/TFMessage` on `/tf_static` (a latched topic: subscribe transient-local).
    TfStatic,
}

fn picture_kind(topic: &str) -> Carries {
    if topic.ends_with("/compressed") || topic.ends_with("/compressedDepth") {
        Carries::CompressedImage
    } else {
        Carries::Image
    }
}

/// The topics to subscribe to for `topics` (and `imu`): the pictures, the camera_info beside
/// each tracked camera, the IMU and `/tf_static`.
pub fn subscriptions(topics: &Topics, imu: Option<&str>) -> Vec<(String, Carries)> {
    let (a, b) = match topics {
        Topics::Stereo { left, right } => (left, right),
        Topics::Rgbd { rgb, depth } => (rgb, depth),
    };
    let mut out = vec![
        (a.clone(), picture_kind(a)),
        (b.clone(), picture_kind(b)),
        (camera_info_topic(a), Carries::CameraInfo),
        ("/tf_static".to_string(), Carries::TfStatic),
    ];
    if matches!(topics, Topics::Stereo { .. }) {
        out.push((camera_info_topic(b), Carries::CameraInfo));
    }
    if let Some(i) = imu {
        out.push((i.to_string(), Carries::Imu));
    }
    out
}

/// A stereo pair or colour-and-depth pair as heard, not yet decoded.
#[derive(Debug, Clone)]
pub struct RawPair {
    /// Position of the tracked picture among those paired since the set-up (from 0).
    pub index: usize,
    /// The tracked picture's header stamp (seconds).
    pub stamp_s: f64,
    /// The tracked picture's message (CDR).
    pub first: Vec<u8>,
    /// Its partner's message (CDR): the right picture or the depth.
    pub second: Vec<u8>,
}

/// Counts of what was heard.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct LiveCounts {
    /// Tracked pictures heard (before and after set-up).
    pub pictures: u64,
    /// Dropped before the cameras were set up (no camera_info yet).
    pub before_setup: u64,
    /// Pairs made (queued, or handed on at the end).
    pub paired: u64,
    /// Pairs dropped because the consumer was busy (the queue was full).
    pub dropped_busy: u64,
    /// Pictures with no partner within the tolerance.
    pub unpaired: u64,
    /// IMU messages heard.
    pub imu: u64,
    /// Messages that did not decode.
    pub bad: u64,
}

#[derive(Default)]
struct State {
    setup: Option<Setup>,
    last_error: Option<String>,
    infos: HashMap<String, cdr::CameraInfoRead>,
    samples: HashMap<String, Vec<u8>>,
    transforms: Vec<cdr::TransformRead>,
    imu: Vec<cdr::ImuRead>,
    counts: LiveCounts,
    last_heard: Option<Instant>,
    ended: Option<&'static str>,
}

/// The live sequence: feed it with [`Live::hear`], read pairs from the receiver it made.
#[derive(Clone)]
pub struct Live {
    topics: Topics,
    imu: Option<String>,
    choice: TopicChoice,
    state: Arc<Mutex<State>>,
    pairer: Arc<Mutex<(Pairer, usize)>>,
    tx: SyncSender<RawPair>,
}

impl Live {
    /// A live sequence for `topics` (and `imu`), and the receiver its pairs come out of; at most
    /// `queue` pairs (at least 1) wait there.
    pub fn new(
        topics: Topics,
        imu: Option<String>,
        choice: TopicChoice,
        queue: usize,
    ) -> (Live, Receiver<RawPair>) {
        let (tx, rx) = std::sync::mpsc::sync_channel(queue.max(1));
        let tolerance = match topics {
            Topics::Stereo { .. } => STEREO_TOLERANCE_NS,
            Topics::Rgbd { .. } => RGBD_TOLERANCE_NS,
        };
        (
            Live {
                topics,
                imu,
                choice,
                state: Arc::new(Mutex::new(State::default())),
                pairer: Arc::new(Mutex::new((Pairer::new(tolerance), 0))),
                tx,
            },
            rx,
        )
    }

    fn names(&self) -> (&str, &str) {
        match &self.topics {
            Topics::Stereo { left, right } => (left, right),
            Topics::Rgbd { rgb, depth } => (rgb, depth),
        }
    }

    /// One message heard on `topic`.
    pub fn hear(&self, topic: &str, data: Vec<u8>) {
        let (first, second) = {
            let (a, b) = self.names();
            (a.to_string(), b.to_string())
        };
        let Ok(mut st) = self.state.lock() else {
            return;
        };
        st.last_heard = Some(Instant::now());
        if topic == "/tf_static" {
            match cdr::tf_message(&data) {
                Ok(t) => st.transforms.extend(t),
                Err(_) => st.counts.bad += 1,
            }
            return;
        }
        if Some(topic) == self.imu.as_deref() {
            match cdr::imu(&data) {
                Ok(m) => {
                    st.imu.push(m);
                    st.counts.imu += 1;
                }
                Err(_) => st.counts.bad += 1,
            }
            return;
        }
        if topic.ends_with("/camera_info") {
            if !st.infos.contains_key(topic) {
                match cdr::camera_info(&data) {
                    Ok(i) => {
                        st.infos.insert(topic.to_string(), i);
                    }
                    Err(_) => st.counts.bad += 1,
                }
            }
            return;
        }
        if topic != first && topic != second {
            return;
        }
        let is_first = topic == first;
        if is_first {
            st.counts.pictures += 1;
        }
        if st.setup.is_none() {
            // The newest picture of each topic waits for the set-up, and is paired once it is
            // done; older ones are dropped and counted.
            if is_first && st.samples.contains_key(topic) {
                st.counts.before_setup += 1;
            }
            st.samples.insert(topic.to_string(), data);
            self.try_setup(&mut st);
            if st.setup.is_some() {
                let (a, b) = (
                    st.samples.get(&first).cloned(),
                    st.samples.get(&second).cloned(),
                );
                for (is_a, d) in [(true, a), (false, b)] {
                    if let Some(d) = d {
                        self.pair(&mut st, is_a, d);
                    }
                }
            }
            return;
        }
        self.pair(&mut st, is_first, data);
    }

    /// Pairs one picture of the set-up streams and queues what pairing decided.
    fn pair(&self, st: &mut State, is_first: bool, data: Vec<u8>) {
        let Some(s) = &st.setup else { return };
        let decoder = if is_first { &s.first } else { &s.second };
        let Ok(stamp) = decoder.stamp_ns(&data) else {
            st.counts.bad += 1;
            return;
        };
        let Ok(mut p) = self.pairer.lock() else {
            return;
        };
        let (pairer, next_index) = &mut *p;
        if is_first {
            pairer.first(*next_index, stamp, data);
            *next_index += 1;
        } else {
            pairer.second(stamp, data);
        }
        let decided = pairer.ready(false);
        drop(p);
        self.queue(st, decided);
    }

    fn queue(&self, st: &mut State, decided: Vec<Paired>) {
        for r in decided {
            let Some(pair) = raw_pair(r) else {
                st.counts.unpaired += 1;
                continue;
            };
            match self.tx.try_send(pair) {
                Ok(()) => st.counts.paired += 1,
                Err(TrySendError::Full(_)) => st.counts.dropped_busy += 1,
                Err(TrySendError::Disconnected(_)) => {}
            }
        }
    }

    /// At the end: the pictures still waiting for a partner, decided without waiting more.
    fn flush(&self) -> Vec<RawPair> {
        let decided = match self.pairer.lock() {
            Ok(mut p) => p.0.ready(true),
            Err(_) => return Vec::new(),
        };
        let mut out = Vec::new();
        if let Ok(mut st) = self.state.lock() {
            for r in decided {
                match raw_pair(r) {
                    Some(pair) => {
                        st.counts.paired += 1;
                        out.push(pair);
                    }
                    None => st.counts.unpaired += 1,
                }
            }
        }
        out
    }

    fn try_setup(&self, st: &mut State) {
        let (first, second) = self.names();
        let first_info = st.infos.get(&camera_info_topic(first));
        let second_info = st.infos.get(&camera_info_topic(second));
        let stereo = matches!(self.topics, Topics::Stereo { .. });
        let (Some(first_info), Some(first_sample), Some(second_sample)) =
            (first_info, st.samples.get(first), st.samples.get(second))
        else {
            return;
        };
        if stereo && second_info.is_none() {
            return;
        }
        let heard = Heard {
            topics: &self.topics,
            first_info,
            second_info: if stereo { second_info } else { None },
            compressed: (
                picture_kind(first) == Carries::CompressedImage,
                picture_kind(second) == Carries::CompressedImage,
            ),
            first_sample: Some(first_sample),
            second_sample: Some(second_sample),
            transforms: &st.transforms,
            imu: self.imu.as_deref().map(|t| (t, st.imu.as_slice())),
        };
        match setup(&heard, &self.choice) {
            Ok(s) => st.setup = Some(s),
            Err(e) => {
                st.last_error = Some(match e.topic {
                    Some(t) => format!("topic {t}: {}", e.what),
                    None => e.what,
                })
            }
        }
    }

    /// The cameras, once camera_info and a first picture of each topic have come; else the
    /// last reason they could not be set up (if any).
    pub fn setup(&self) -> Result<Option<Setup>, String> {
        let st = self.state.lock().map_err(|_| "poisoned".to_string())?;
        match (&st.setup, &st.last_error) {
            (Some(s), _) => Ok(Some(s.clone())),
            (None, Some(e)) => Err(e.clone()),
            (None, None) => Ok(None),
        }
    }

    /// What has been heard so far, and which camera_info topics arrived.
    pub fn heard(&self) -> (LiveCounts, Vec<String>) {
        match self.state.lock() {
            Ok(st) => (st.counts.clone(), st.infos.keys().cloned().collect()),
            Err(_) => (LiveCounts::default(), Vec::new()),
        }
    }

    fn end(&self, why: Option<&'static str>) {
        if let Ok(mut st) = self.state.lock() {
            st.ended = why;
        }
    }

    /// Why the frames ended, once they have.
    pub fn ended(&self) -> Option<&'static str> {
        self.state.lock().ok().and_then(|s| s.ended)
    }

    /// When the last message of any topic arrived.
    pub fn last_heard(&self) -> Option<Instant> {
        self.state.lock().ok().and_then(|s| s.last_heard)
    }

    /// The IMU messages heard from the `from`-th on, in arrival order, as samples (for
    /// stereo-inertial tracking, which counts and drops those out of order).
    pub fn imu_samples(&self, from: usize) -> Vec<dataset::imu::ImuSample> {
        let Ok(st) = self.state.lock() else {
            return Vec::new();
        };
        st.imu
            .get(from..)
            .unwrap_or_default()
            .iter()
            .map(crate::imu_sample)
            .collect()
    }

    /// The accelerometer from every IMU message heard, set up as at the start (for levelling
    /// at the end), and why it cannot be used if it cannot.
    pub fn accelerometer(&self) -> (Option<crate::Accelerometer>, Option<String>) {
        let Ok(mut st) = self.state.lock() else {
            return (None, None);
        };
        if st.setup.is_none() {
            return (None, None);
        }
        let saved = st.setup.take();
        self.try_setup(&mut st);
        let again = std::mem::replace(&mut st.setup, saved);
        match again {
            Some(s) => (s.accelerometer, s.accelerometer_note),
            None => (None, None),
        }
    }
}

/// When a live run ends: a flag (Ctrl-C), a duration, or topics silent for `idle_s`.
#[derive(Debug, Clone)]
pub struct Until {
    /// Set to stop (from a Ctrl-C handler).
    pub stop: Arc<std::sync::atomic::AtomicBool>,
    /// Stop this long (seconds) after the frames were first asked for.
    pub duration_s: Option<f64>,
    /// Stop once no message of any topic has come for this long (seconds).
    pub idle_s: f64,
}

/// The pairs decoded as the consumer asks for them, until [`Until`] says stop.
pub struct LiveFrames {
    live: Live,
    rx: Receiver<RawPair>,
    setup: Setup,
    until: Until,
    started: Instant,
    /// What the end left waiting for a partner.
    flushed: Option<std::vec::IntoIter<RawPair>>,
}

impl Live {
    /// The pairs from `rx` decoded with `setup` until `until` says stop; then what was queued
    /// and what still waited for a partner.
    pub fn frames(&self, rx: Receiver<RawPair>, setup: Setup, until: Until) -> LiveFrames {
        LiveFrames {
            live: self.clone(),
            rx,
            setup,
            until,
            started: Instant::now(),
            flushed: None,
        }
    }
}

impl Iterator for LiveFrames {
    type Item = crate::BagItem;
    fn next(&mut self) -> Option<Self::Item> {
        use std::sync::atomic::Ordering;
        loop {
            if let Some(rest) = &mut self.flushed {
                let p = rest.next()?;
                if let Some(item) = self.decode(p) {
                    return Some(item);
                }
                continue;
            }
            let reason = if self.until.stop.load(Ordering::Relaxed) {
                Some("stopped (Ctrl-C)")
            } else if self
                .until
                .duration_s
                .is_some_and(|d| self.started.elapsed().as_secs_f64() >= d)
            {
                Some("--duration-s reached")
            } else if self
                .live
                .last_heard()
                .is_some_and(|t| t.elapsed().as_secs_f64() >= self.until.idle_s)
            {
                Some("the topics fell silent (--idle-s)")
            } else {
                None
            };
            if reason.is_some() {
                self.live.end(reason);
                // What was queued, then what still waited for a partner.
                let mut rest: Vec<RawPair> = self.rx.try_iter().collect();
                rest.extend(self.live.flush());
                self.flushed = Some(rest.into_iter());
                continue;
            }
            let p = match self.rx.recv_timeout(std::time::Duration::from_millis(50)) {
                Ok(p) => p,
                Err(std::sync::mpsc::RecvTimeoutError::Timeout) => continue,
                Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                    self.live.end(Some("the listener stopped"));
                    self.flushed = Some(self.live.flush().into_iter());
                    continue;
                }
            };
            if let Some(item) = self.decode(p) {
                return Some(item);
            }
        }
    }
}

impl LiveFrames {
    /// A pair decoded; `None` (counted) when either picture does not decode.
    fn decode(&self, p: RawPair) -> Option<crate::BagItem> {
        let (a, b) = (&self.setup.first, &self.setup.second);
        let second = if b.lens.is_none() {
            b.depth(&p.second).map(crate::Partner::Depth)
        } else {
            b.gray(&p.second).map(crate::Partner::Right)
        };
        // A picture that does not decode is a counted drop: the map goes on.
        let (Ok(image), Ok(second)) = (a.gray(&p.first), second) else {
            if let Ok(mut st) = self.live.state.lock() {
                st.counts.bad += 1;
            }
            return None;
        };
        Some(crate::BagItem::Frame(crate::BagFrame {
            index: p.index,
            stamp_s: p.stamp_s,
            image,
            second,
        }))
    }
}

/// The live topics for a choice: `--left`/`--right`, `--rgb`/`--depth`, else realsense-ros's
/// stereo pair; the IMU `--imu`, else realsense-ros's (harmless when nobody publishes it).
pub fn topics_for(choice: &TopicChoice) -> Result<(Topics, String), String> {
    let imu = choice
        .imu
        .clone()
        .unwrap_or_else(|| crate::realsense::IMU.to_string());
    let topics = match (&choice.left, &choice.right, &choice.rgb, &choice.depth) {
        (Some(l), Some(r), None, None) => Topics::Stereo {
            left: l.clone(),
            right: r.clone(),
        },
        (None, None, Some(c), Some(d)) => Topics::Rgbd {
            rgb: c.clone(),
            depth: d.clone(),
        },
        (None, None, None, None) => Topics::Stereo {
            left: crate::realsense::LEFT.into(),
            right: crate::realsense::RIGHT.into(),
        },
        _ => {
            return Err(
                "give --left and --right (stereo) or --rgb and --depth (RGB-D), both of a pair"
                    .into(),
            )
        }
    };
    Ok((topics, imu))
}

/// A pairing decision as a pair for the consumer; None for a picture left alone.
fn raw_pair(decided: Paired) -> Option<RawPair> {
    match decided {
        Paired::Both {
            index,
            first: Stamped { stamp_ns, data: a },
            second: Stamped { data: b, .. },
        } => Some(RawPair {
            index,
            stamp_s: stamp_ns as f64 * 1e-9,
            first: a,
            second: b,
        }),
        Paired::Alone { .. } => None,
    }
}
