//! Link statistics of one drone: what was sent, what came back, how fast, how fresh.

use drone::{Connection, LinkStats};
use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Mutable counters behind [`LinkStats`].
#[derive(Debug, Default)]
pub(crate) struct Counters {
    pub commands: u64,
    pub datagrams_sent: u64,
    pub retries: u64,
    pub timeouts: u64,
    pub rc_sent: u64,
    pub keepalives: u64,
    pub lost_motions_resent: u64,
    pub inferred_completions: u64,
    pub busy_retries: u64,
    pub reconnects: u64,
    pub hidden_motions: u64,
    pub expecting_reply: u64,
    rtts_ms: VecDeque<f64>,
    rtt_sum_ms: f64,
    rtt_n: u64,
    rtt_max_ms: f64,
    pub states: u64,
    pub malformed_states: u64,
    state_times: VecDeque<Instant>,
}

const RTT_WINDOW: usize = 256;

impl Counters {
    pub fn rtt(&mut self, d: Duration) {
        let ms = d.as_secs_f64() * 1000.0;
        if self.rtts_ms.len() == RTT_WINDOW {
            self.rtts_ms.pop_front();
        }
        self.rtts_ms.push_back(ms);
        self.rtt_sum_ms += ms;
        self.rtt_n += 1;
        self.rtt_max_ms = self.rtt_max_ms.max(ms);
    }

    pub fn state(&mut self, at: Instant) {
        self.states += 1;
        self.state_times.push_back(at);
        while self
            .state_times
            .front()
            .is_some_and(|t| at.duration_since(*t) > Duration::from_secs(2))
        {
            self.state_times.pop_front();
        }
    }

    pub fn last_state(&self) -> Option<Instant> {
        self.state_times.back().copied()
    }

    pub fn snapshot(
        &self,
        pairing: crate::pairing::PairingCounts,
        connection: Connection,
        now: Instant,
    ) -> LinkStats {
        let mut rtts: Vec<f64> = self.rtts_ms.iter().copied().collect();
        let rate = match (self.state_times.front(), self.state_times.back()) {
            (Some(a), Some(b)) if self.state_times.len() > 1 && b > a => {
                // Only count a window that is still current.
                if now.duration_since(*b) > Duration::from_secs(2) {
                    0.0
                } else {
                    (self.state_times.len() - 1) as f64 / b.duration_since(*a).as_secs_f64()
                }
            }
            _ => 0.0,
        };
        let answered = pairing.replies as f64;
        LinkStats {
            connection,
            commands: self.commands,
            datagrams_sent: self.datagrams_sent,
            retries: self.retries,
            timeouts: self.timeouts,
            replies: pairing.replies,
            stale_replies: pairing.stale,
            late_replies: pairing.late_absorbed,
            malformed_replies: pairing.malformed,
            forced_stops: pairing.forced_stops,
            rc_sent: self.rc_sent,
            keepalives: self.keepalives,
            lost_motions_resent: self.lost_motions_resent,
            inferred_completions: self.inferred_completions,
            busy_retries: self.busy_retries,
            reconnects: self.reconnects,
            hidden_motions: self.hidden_motions,
            reply_loss: if self.expecting_reply == 0 {
                0.0
            } else {
                (1.0 - answered / self.expecting_reply as f64).max(0.0)
            },
            rtt_last_ms: self.rtts_ms.back().copied(),
            rtt_mean_ms: (self.rtt_n > 0).then(|| self.rtt_sum_ms / self.rtt_n as f64),
            rtt_p50_ms: geometry::stats::median(&mut rtts),
            rtt_max_ms: (self.rtt_n > 0).then_some(self.rtt_max_ms),
            states: self.states,
            malformed_states: self.malformed_states,
            state_rate_hz: rate,
            state_age_ms: self
                .last_state()
                .map(|t| now.duration_since(t).as_secs_f64() * 1000.0),
        }
    }
}
