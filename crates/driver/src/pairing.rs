//! Pairing replies with commands when the wire has no sequence numbers.
//!
//! The drone answers commands in order, but replies can be lost, late or duplicated, and
//! `forced stop` arrives out of band. DJITelloPy takes the oldest unread reply as the answer,
//! so one late reply shifts every later pairing by one. Here instead:
//! - a reply must fit the command: a read (`battery?`) takes a value or an error, a control or
//!   set command an acknowledgement; anything else is stale and dropped (counted);
//! - a command that timed out leaves an *orphan*, the reply it may still get; an orphan
//!   absorbs the next fitting reply until it expires, and no new command is sent while one is
//!   alive (the driver waits), so a late reply is never taken for the next command's;
//! - a `stop` sent during a motion takes the next acknowledgement, and the motion ends as
//!   cancelled; `forced stop` answers nothing else.
//!
//! Pure logic: times come in as `Instant`s and results go out through oneshot channels.

use std::collections::VecDeque;
use std::time::Instant;
use tello::Reply;
use tokio::sync::oneshot;

/// Which replies a command can get.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Expect {
    /// `ok`, `error ...`, `out of range`, `unknown command`.
    Ack,
    /// A value, or an error / unknown command.
    Value,
}

impl Expect {
    /// Whether `reply` can answer a command expecting this (`forced stop` answers none).
    pub fn fits(self, reply: &Reply) -> bool {
        !matches!(
            (self, reply),
            (_, Reply::ForcedStop)
                | (Expect::Ack, Reply::Value(_))
                | (
                    Expect::Value,
                    Reply::Ok | Reply::OutOfRange | Reply::ExtOk(_)
                )
        )
    }
}

/// How the outstanding command ended.
#[derive(Debug, Clone, PartialEq)]
pub enum Answer {
    /// The reply paired with the command.
    Reply(Reply),
    /// The motion was cancelled by `stop` (its `forced stop`, or the stop's own `ok`).
    Cancelled,
}

struct Current {
    expect: Expect,
    is_motion: bool,
    tx: oneshot::Sender<Answer>,
}

#[derive(Debug, Clone, Copy)]
struct Orphan {
    expect: Expect,
    expires: Instant,
}

/// Counters kept by the pairing.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PairingCounts {
    /// Replies handed to the command (or `stop`) they answer.
    pub replies: u64,
    /// Replies that fit no outstanding command, dropped.
    pub stale: u64,
    /// Late replies taken by an orphan, so they answer nothing.
    pub late_absorbed: u64,
    /// Datagrams that did not parse as a reply.
    pub malformed: u64,
    /// `forced stop` notices received.
    pub forced_stops: u64,
}

/// One drone's pairing of replies with commands: the outstanding command, a pending `stop`
/// and the orphans of commands that gave up.
#[derive(Default)]
pub struct Pairing {
    current: Option<Current>,
    stop: Option<oneshot::Sender<Answer>>,
    orphans: VecDeque<Orphan>,
    /// What the pairing has seen so far.
    pub counts: PairingCounts,
}

impl Pairing {
    /// Registers the command about to be sent.
    pub fn begin(&mut self, expect: Expect, is_motion: bool) -> oneshot::Receiver<Answer> {
        let (tx, rx) = oneshot::channel();
        self.current = Some(Current {
            expect,
            is_motion,
            tx,
        });
        rx
    }

    /// True while a motion command awaits its reply (a `stop` may then be sent alongside).
    pub fn motion_pending(&self) -> bool {
        self.current
            .as_ref()
            .is_some_and(|c| c.is_motion && !c.tx.is_closed())
    }

    /// Registers a `stop` sent while a motion is pending.
    pub fn begin_stop(&mut self) -> oneshot::Receiver<Answer> {
        let (tx, rx) = oneshot::channel();
        self.stop = Some(tx);
        rx
    }

    /// The outstanding command gave up waiting: its reply may still come until `expires`.
    pub fn abandon(&mut self, expires: Instant) {
        if let Some(c) = self.current.take() {
            self.orphans.push_back(Orphan {
                expect: c.expect,
                expires,
            });
        }
    }

    /// `n` more replies to an answered command may still come (it was sent `n + 1` times).
    pub fn expect_late(&mut self, expect: Expect, n: u32, expires: Instant) {
        for _ in 0..n {
            self.orphans.push_back(Orphan { expect, expires });
        }
    }

    /// A stop that gave up waiting.
    pub fn abandon_stop(&mut self, expires: Instant) {
        if self.stop.take().is_some() {
            self.orphans.push_back(Orphan {
                expect: Expect::Ack,
                expires,
            });
        }
    }

    /// When the last live orphan expires, if any is alive at `now`.
    pub fn orphans_until(&mut self, now: Instant) -> Option<Instant> {
        self.orphans.retain(|o| o.expires > now);
        self.orphans.iter().map(|o| o.expires).max()
    }

    /// One datagram from the drone.
    pub fn on_datagram(&mut self, bytes: &[u8], now: Instant) {
        let reply = match Reply::parse(bytes) {
            Ok(r) => r,
            Err(_) => {
                self.counts.malformed += 1;
                return;
            }
        };
        self.orphans.retain(|o| o.expires > now);
        if reply == Reply::ForcedStop {
            self.counts.forced_stops += 1;
            if self.current.as_ref().is_some_and(|c| c.is_motion) {
                if let Some(c) = self.current.take() {
                    let _ = c.tx.send(Answer::Cancelled);
                }
            }
            return;
        }
        if self.stop.is_some() && Expect::Ack.fits(&reply) {
            if let Some(s) = self.stop.take() {
                self.counts.replies += 1;
                let _ = s.send(Answer::Reply(reply.clone()));
            }
            // The stopped motion will not answer; without its `forced stop` it ends here.
            if reply.is_success() && self.current.as_ref().is_some_and(|c| c.is_motion) {
                if let Some(c) = self.current.take() {
                    let _ = c.tx.send(Answer::Cancelled);
                }
            }
            return;
        }
        if let Some(i) = self.orphans.iter().position(|o| o.expect.fits(&reply)) {
            self.orphans.remove(i);
            self.counts.late_absorbed += 1;
            return;
        }
        match self.current.take() {
            Some(c) if c.expect.fits(&reply) && !c.tx.is_closed() => {
                self.counts.replies += 1;
                let _ = c.tx.send(Answer::Reply(reply));
            }
            other => {
                self.current = other;
                self.counts.stale += 1;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    fn got(rx: &mut oneshot::Receiver<Answer>) -> Option<Answer> {
        rx.try_recv().ok()
    }

    #[test]
    fn a_late_reply_is_never_taken_for_the_next_command() {
        let now = Instant::now();
        let mut p = Pairing::default();
        // `speed 50` times out; its `ok` arrives only after we moved on.
        let _rx = p.begin(Expect::Ack, false);
        p.abandon(now + Duration::from_secs(2));
        assert!(
            p.orphans_until(now).is_some(),
            "the driver waits before the next command"
        );
        p.on_datagram(b"ok", now + Duration::from_millis(500));
        assert_eq!(p.orphans_until(now + Duration::from_millis(500)), None);
        let mut rx = p.begin(Expect::Ack, true);
        p.on_datagram(b"error Not joystick", now + Duration::from_millis(600));
        assert_eq!(
            got(&mut rx),
            Some(Answer::Reply(Reply::Error(tello::ErrorReason::NotJoystick)))
        );
        assert_eq!(p.counts.late_absorbed, 1);
    }

    #[test]
    fn replies_of_the_wrong_kind_are_stale() {
        let now = Instant::now();
        let mut p = Pairing::default();
        let mut rx = p.begin(Expect::Value, false);
        p.on_datagram(b"ok", now);
        assert_eq!(got(&mut rx), None);
        p.on_datagram(b"87", now);
        assert_eq!(got(&mut rx), Some(Answer::Reply(Reply::Value("87".into()))));
        // A duplicate of the value arrives during the next (ack) command: dropped.
        let mut rx = p.begin(Expect::Ack, false);
        p.on_datagram(b"87", now);
        assert_eq!(got(&mut rx), None);
        p.on_datagram(b"\xff\xfe", now);
        p.on_datagram(b"ok", now);
        assert_eq!(got(&mut rx), Some(Answer::Reply(Reply::Ok)));
        assert_eq!(
            p.counts,
            PairingCounts {
                replies: 2,
                stale: 2,
                late_absorbed: 0,
                malformed: 1,
                forced_stops: 0
            }
        );
        // Nothing outstanding: a stray ok is stale.
        p.on_datagram(b"ok", now);
        assert_eq!(p.counts.stale, 3);
    }

    #[test]
    fn stop_cancels_the_pending_motion_in_either_order() {
        for forced_first in [true, false] {
            let now = Instant::now();
            let mut p = Pairing::default();
            let mut motion = p.begin(Expect::Ack, true);
            assert!(p.motion_pending());
            let mut stop = p.begin_stop();
            if forced_first {
                p.on_datagram(b"forced stop", now);
                p.on_datagram(b"ok", now);
            } else {
                p.on_datagram(b"ok", now);
                p.on_datagram(b"forced stop", now);
            }
            assert_eq!(got(&mut motion), Some(Answer::Cancelled));
            assert_eq!(got(&mut stop), Some(Answer::Reply(Reply::Ok)));
            assert_eq!(p.counts.forced_stops, 1);
        }
    }

    #[test]
    fn orphans_expire() {
        let now = Instant::now();
        let mut p = Pairing::default();
        let _rx = p.begin(Expect::Ack, true);
        p.abandon(now + Duration::from_secs(1));
        assert!(p.orphans_until(now + Duration::from_millis(999)).is_some());
        assert!(p.orphans_until(now + Duration::from_secs(1)).is_none());
        let mut rx = p.begin(Expect::Ack, false);
        p.on_datagram(b"ok", now + Duration::from_secs(2));
        assert_eq!(got(&mut rx), Some(Answer::Reply(Reply::Ok)));
    }
}
