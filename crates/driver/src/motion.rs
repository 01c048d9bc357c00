//! The decision a motion command waits on while its reply has not come: send it (again), or take
//! it as done from the state stream, or keep waiting. A pure state machine over the times of
//! sends and the state samples (what the drone did is read through [`crate::evidence`]); the
//! driver feeds it and does the sending, the waiting and the counting.
//!
//! The rule it keeps: a motion is never performed twice. It is sent again only when the state
//! stream showed, for long enough after the send, that the drone never started it, and never
//! after a silence of the stream long enough to hide the whole motion.

use crate::evidence;
use std::time::{Duration, Instant};
use tello::{Command, State};

/// States this many in a row with no sign of the motion, after the start window, mean the
/// command was lost.
const QUIET_SAMPLES: u32 = 10;
/// States received sooner than this after a send say nothing of it: the drone could not have
/// acted on the command yet.
const REACTION: Duration = Duration::from_millis(150);
/// A gap in the stream matters only if it began this soon after a send; one that began later,
/// after the drone was seen holding still, shows a lost command, not a hidden motion.
const GAP_BEGAN_EARLY: Duration = Duration::from_millis(600);

/// What one state sample told.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Observed {
    /// Nothing decided yet.
    Waiting,
    /// The stream went silent long enough to hide the whole motion: from now on the command is
    /// never sent again (counted by the driver).
    Hidden,
    /// The drone moved and then held still for the settle window: done, though its `ok` was lost.
    Done,
}

/// One motion command's watch.
#[derive(Debug)]
pub struct MotionWatch {
    cmd: Command,
    /// The state before the first send; none when the drone sends no state.
    baseline: Option<State>,
    start_window: Duration,
    settle_window: Duration,
    /// A silence at least this long could hide the whole motion.
    hide_s: f64,
    max_sends: u32,
    sends: u32,
    last_send: Option<Instant>,
    moved: bool,
    quiet: u32,
    still_since: Option<Instant>,
    prev: Option<State>,
    last_seen: Option<Instant>,
    hidden: bool,
}

impl MotionWatch {
    /// `speed_cm_s` is the drone's set speed, or the fastest a Tello moves when it is not known;
    /// `max_sends` counts the first send.
    pub fn new(
        cmd: &Command,
        baseline: Option<State>,
        speed_cm_s: f64,
        max_sends: u32,
    ) -> MotionWatch {
        MotionWatch {
            cmd: cmd.clone(),
            baseline,
            start_window: Duration::from_secs_f64(evidence::start_window_s(cmd)),
            settle_window: Duration::from_secs_f64(evidence::settle_window_s(cmd)),
            hide_s: evidence::shortest_duration_s(cmd, speed_cm_s),
            max_sends: max_sends.max(1),
            sends: 0,
            last_send: None,
            moved: false,
            quiet: 0,
            still_since: None,
            prev: None,
            last_seen: None,
            hidden: false,
        }
    }

    /// Whether the command should be sent now: the first time, or again when the drone has
    /// shown for long enough that it never started it (and no silence could have hidden it).
    pub fn send_due(&self, now: Instant) -> bool {
        match self.last_send {
            None => true,
            Some(last) => {
                !self.moved
                    && !self.hidden
                    && self.quiet >= QUIET_SAMPLES
                    && now.duration_since(last) >= self.start_window
                    && self.sends < self.max_sends
            }
        }
    }

    /// The command was sent at `now`.
    pub fn sent(&mut self, now: Instant) {
        self.sends += 1;
        self.last_send = Some(now);
        self.last_seen = Some(now);
        self.quiet = 0;
    }

    /// How many times the command was sent.
    pub fn sends(&self) -> u32 {
        self.sends
    }

    /// A state sample received at `received`.
    pub fn observe(&mut self, received: Instant, state: &State) -> Observed {
        let (Some(base), Some(last_send)) = (self.baseline.as_ref(), self.last_send) else {
            return Observed::Waiting;
        };
        if received < last_send + REACTION {
            return Observed::Waiting;
        }
        let last_seen = self.last_seen.unwrap_or(last_send);
        let mut told = Observed::Waiting;
        let gap_began_early = last_seen < last_send + GAP_BEGAN_EARLY;
        if received.saturating_duration_since(last_seen).as_secs_f64() >= self.hide_s
            && gap_began_early
            && !self.moved
            && !self.hidden
        {
            self.hidden = true;
            told = Observed::Hidden;
        }
        self.last_seen = Some(received);
        if !self.moved {
            let drifting = self
                .prev
                .as_ref()
                .is_some_and(|p| evidence::creeping(p, state));
            if evidence::started(&self.cmd, base, state) || drifting {
                self.moved = true;
            } else {
                self.quiet += 1;
            }
        } else if self
            .prev
            .as_ref()
            .is_some_and(|p| evidence::still(p, state))
        {
            let since = *self.still_since.get_or_insert(received);
            if received.duration_since(since) >= self.settle_window {
                return Observed::Done;
            }
        } else {
            self.still_since = None;
        }
        self.prev = Some(state.clone());
        told
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tello::Direction;

    fn state(vx: f64, h: f64) -> State {
        let mut s = State::parse(b"pitch:0;roll:0;yaw:0;vgx:0;vgy:0;vgz:0;templ:60;temph:62;tof:10;h:0;bat:90;baro:1.00;time:0;agx:0.00;agy:0.00;agz:-1000.00;").unwrap();
        s.velocity_m_s = [vx, 0.0, 0.0];
        s.height_m = h;
        s
    }

    fn forward() -> Command {
        Command::Move {
            direction: Direction::Forward,
            distance_cm: 100,
        }
    }

    /// `n` samples every 100 ms from `from_ms` after `t0`, with `f(k)` as the state.
    fn feed(
        w: &mut MotionWatch,
        t0: Instant,
        from_ms: u64,
        n: u64,
        f: impl Fn(u64) -> State,
    ) -> Vec<Observed> {
        (0..n)
            .map(|k| w.observe(t0 + Duration::from_millis(from_ms + 100 * k), &f(k)))
            .collect()
    }

    #[test]
    fn the_first_send_is_always_due_and_a_reply_needs_nothing_more() {
        let t0 = Instant::now();
        let mut w = MotionWatch::new(&forward(), Some(state(0.0, 0.8)), 100.0, 3);
        assert!(w.send_due(t0));
        w.sent(t0);
        assert_eq!(w.sends(), 1);
        // Right after the send nothing is due and nothing decided (the reply, if it comes,
        // ends the wait in the driver).
        assert!(!w.send_due(t0 + Duration::from_millis(100)));
        assert_eq!(
            w.observe(t0 + Duration::from_millis(100), &state(0.5, 0.8)),
            Observed::Waiting
        );
    }

    #[test]
    fn a_lost_reply_after_the_motion_was_seen_is_taken_as_done() {
        let t0 = Instant::now();
        let mut w = MotionWatch::new(&forward(), Some(state(0.0, 0.8)), 100.0, 3);
        w.sent(t0);
        // Moving for a second, then still: done once still for the settle window (1.5 s).
        let seen = feed(&mut w, t0, 200, 10, |_| state(0.5, 0.8));
        assert!(seen.iter().all(|o| *o == Observed::Waiting));
        assert!(
            !w.send_due(t0 + Duration::from_secs(5)),
            "a started motion is never sent again"
        );
        let seen = feed(&mut w, t0, 1200, 20, |_| state(0.0, 0.8));
        let done = seen
            .iter()
            .position(|o| *o == Observed::Done)
            .expect("done");
        // Still from 1.2 s on; 1.5 s of stillness later is 2.7 s, sample 15.
        assert_eq!(done, 15, "{seen:?}");
    }

    #[test]
    fn a_command_the_drone_never_started_is_sent_again_up_to_the_limit() {
        let t0 = Instant::now();
        let mut w = MotionWatch::new(&forward(), Some(state(0.0, 0.8)), 100.0, 2);
        w.sent(t0);
        // Hovering: quiet samples, but the start window (1.5 s) has not passed.
        feed(&mut w, t0, 200, 10, |_| state(0.0, 0.8));
        assert!(!w.send_due(t0 + Duration::from_millis(1400)));
        assert!(w.send_due(t0 + Duration::from_millis(1500)));
        w.sent(t0 + Duration::from_millis(1500));
        // Quiet again after the second send: the limit (2 sends) is reached.
        feed(&mut w, t0, 1700, 12, |_| state(0.0, 0.8));
        assert!(!w.send_due(t0 + Duration::from_secs(4)));
        assert_eq!(w.sends(), 2);
    }

    #[test]
    fn samples_too_soon_after_a_send_say_nothing() {
        let t0 = Instant::now();
        let mut w = MotionWatch::new(&forward(), Some(state(0.0, 0.8)), 100.0, 3);
        w.sent(t0);
        // Ten quiet samples, all within 150 ms of the send: they do not count as quiet.
        for k in 0..10 {
            w.observe(t0 + Duration::from_millis(10 * k), &state(0.0, 0.8));
        }
        assert!(!w.send_due(t0 + Duration::from_secs(2)));
    }

    #[test]
    fn a_silent_stream_that_could_hide_the_motion_forbids_sending_again() {
        let t0 = Instant::now();
        // 100 cm at 100 cm/s: a silence of 1 s or more could hide the whole motion.
        let mut w = MotionWatch::new(&forward(), Some(state(0.0, 0.8)), 100.0, 3);
        w.sent(t0);
        assert_eq!(
            w.observe(t0 + Duration::from_millis(1200), &state(0.0, 0.8)),
            Observed::Hidden
        );
        // Quiet for long after: still never sent again, since it may have been done in the gap.
        let seen = feed(&mut w, t0, 1300, 20, |_| state(0.0, 0.8));
        assert!(seen.iter().all(|o| *o == Observed::Waiting));
        assert!(!w.send_due(t0 + Duration::from_secs(10)));
    }

    #[test]
    fn a_gap_after_the_drone_was_seen_holding_still_hides_nothing() {
        let t0 = Instant::now();
        let mut w = MotionWatch::new(&forward(), Some(state(0.0, 0.8)), 100.0, 3);
        w.sent(t0);
        // Seen hovering until 0.9 s (well after the command could have arrived), then a 2 s gap:
        // the command was lost, not hidden.
        feed(&mut w, t0, 200, 8, |_| state(0.0, 0.8));
        assert_eq!(
            w.observe(t0 + Duration::from_millis(2900), &state(0.0, 0.8)),
            Observed::Waiting
        );
        feed(&mut w, t0, 3000, 2, |_| state(0.0, 0.8));
        assert!(w.send_due(t0 + Duration::from_secs(3)));
    }

    #[test]
    fn a_slow_start_below_the_threshold_counts_as_moving() {
        let t0 = Instant::now();
        let mut w = MotionWatch::new(&forward(), Some(state(0.0, 0.8)), 100.0, 3);
        w.sent(t0);
        feed(&mut w, t0, 200, 2, |_| state(0.15, 0.8));
        feed(&mut w, t0, 400, 12, |_| state(0.0, 0.8));
        assert!(
            !w.send_due(t0 + Duration::from_secs(3)),
            "creeping forward twice in a row is a start"
        );
    }

    #[test]
    fn without_a_state_stream_only_the_reply_or_the_deadline_decides() {
        let t0 = Instant::now();
        let mut w = MotionWatch::new(&forward(), None, 100.0, 3);
        w.sent(t0);
        let seen = feed(&mut w, t0, 200, 40, |_| state(0.0, 0.8));
        assert!(seen.iter().all(|o| *o == Observed::Waiting));
        assert!(!w.send_due(t0 + Duration::from_secs(10)));
    }
}
