//! Simulated drones in virtual time: the [`DroneModel`]s of a [`crate::Fleet`] without sockets,
//! advanced by the caller. Commands are typed, and reach each drone as the same wire text a
//! socket would carry; replies are parsed and collected per drone. Faults are not applied here
//! (they belong to the link, which this mode has none of).

use crate::model::{DroneModel, DroneSpec, Outgoing, Truth};
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use tello::{Command, Reply};

/// Physics step, as the socket fleet's 20 ms tick.
const STEP_S: f64 = 0.02;

/// Drones advanced in virtual time by the caller, all heard from one client.
pub struct Lockstep {
    models: Vec<DroneModel>,
    replies: Vec<Vec<Reply>>,
    now_s: f64,
    /// The one client every drone hears from.
    client: SocketAddr,
}

impl Lockstep {
    /// One drone per spec, at time 0.
    pub fn new(specs: Vec<DroneSpec>) -> Lockstep {
        let n = specs.len();
        Lockstep {
            models: specs.into_iter().map(DroneModel::new).collect(),
            replies: vec![Vec::new(); n],
            now_s: 0.0,
            client: SocketAddr::new(IpAddr::V4(Ipv4Addr::LOCALHOST), 8889),
        }
    }

    /// How many drones.
    pub fn len(&self) -> usize {
        self.models.len()
    }

    /// True with no drones.
    pub fn is_empty(&self) -> bool {
        self.models.is_empty()
    }

    /// Virtual time now, s.
    pub fn now_s(&self) -> f64 {
        self.now_s
    }

    /// Delivers `command` to drone `index` now. An index out of range is ignored.
    pub fn send(&mut self, index: usize, command: &Command) {
        let (now, client) = (self.now_s, self.client);
        if let Some(m) = self.models.get_mut(index) {
            let out = m.on_datagram(now, client, command.to_string().as_bytes());
            collect(&mut self.replies[index], out);
        }
    }

    /// Advances every drone by `dt_s` in steps of at most 20 ms.
    pub fn advance(&mut self, dt_s: f64) {
        let end = self.now_s + dt_s.max(0.0);
        while self.now_s < end - 1e-12 {
            self.now_s = (self.now_s + STEP_S).min(end);
            for (k, m) in self.models.iter_mut().enumerate() {
                collect(&mut self.replies[k], m.step(self.now_s));
            }
        }
    }

    /// Replies drone `index` sent since the last call.
    pub fn take_replies(&mut self, index: usize) -> Vec<Reply> {
        self.replies
            .get_mut(index)
            .map(std::mem::take)
            .unwrap_or_default()
    }

    /// Drone `index`'s true pose and condition now.
    pub fn truth(&self, index: usize) -> Option<Truth> {
        self.models.get(index).map(|m| m.truth(self.now_s))
    }

    /// Sends `command` to the drones listed, then `takeoff`, and advances until all of them
    /// answer it (or `timeout_s` of virtual time passes). Returns the replies in order.
    pub fn take_off(&mut self, drones: &[usize], timeout_s: f64) -> Vec<Option<Reply>> {
        for &k in drones {
            self.send(k, &Command::Command);
            self.take_replies(k);
            self.send(k, &Command::Takeoff);
        }
        let mut answer: Vec<Option<Reply>> = vec![None; drones.len()];
        let end = self.now_s + timeout_s;
        while answer.iter().any(Option::is_none) && self.now_s < end {
            self.advance(0.1);
            for (a, &k) in answer.iter_mut().zip(drones) {
                if a.is_none() {
                    *a = self.take_replies(k).pop();
                }
            }
        }
        answer
    }
}

/// The replies among a drone's datagrams (the model only ever writes readable ones).
fn collect(into: &mut Vec<Reply>, out: Vec<Outgoing>) {
    into.extend(
        out.into_iter()
            .filter(|o| !o.is_state)
            .filter_map(|o| Reply::parse(&o.bytes).ok()),
    );
}

#[cfg(test)]
mod tests {
    use super::*;
    use tello::Sdk;

    #[test]
    fn takes_off_flies_rc_and_answers_in_virtual_time() {
        let ideal = |k| DroneSpec {
            dynamics: crate::Dynamics::ideal(),
            ..DroneSpec::new(k, Sdk::V2_0, 1)
        };
        let mut f = Lockstep::new((0..2).map(ideal).collect());
        let r = f.take_off(&[0, 1], 20.0);
        assert_eq!(r, vec![Some(Reply::Ok), Some(Reply::Ok)]);
        let z = f.truth(0).map(|t| t.z_m).unwrap_or(0.0);
        assert!((z - 0.8).abs() < 0.05, "{z}");
        // Full forward stick for 2 s: about 1 m/s after the 0.25 s lag.
        let x0 = f.truth(1).map(|t| t.x_m).unwrap_or(0.0);
        for _ in 0..20 {
            f.send(
                1,
                &Command::Rc {
                    left_right: 0,
                    forward_back: 100,
                    up_down: 0,
                    yaw: 0,
                },
            );
            f.advance(0.1);
        }
        let x1 = f.truth(1).map(|t| t.x_m).unwrap_or(0.0);
        assert!((x1 - x0 - 1.75).abs() < 0.1, "{}", x1 - x0);
        assert_eq!(
            f.take_replies(1),
            Vec::<Reply>::new(),
            "rc is never answered"
        );
    }
}
