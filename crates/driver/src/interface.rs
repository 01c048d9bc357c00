//! The Tello as a [`drone::Drone`]: the interface's calls in terms of the SDK, and the driver's
//! errors and state in the interface's types.

use crate::{DriverError, StateSample, Tello};
use drone::{
    Connection, Drone, DroneError, DroneFuture, Family, LinkStats, Telemetry, TelemetrySample,
    VideoSource,
};
use geometry::BodyVelocity;
use std::net::SocketAddr;

impl From<DriverError> for DroneError {
    fn from(e: DriverError) -> DroneError {
        match e {
            DriverError::Timeout {
                drone,
                command,
                attempts,
                waited,
            } => DroneError::Timeout {
                drone,
                command,
                attempts,
                waited,
            },
            DriverError::Refused {
                drone,
                command,
                reply,
            } => DroneError::Refused {
                drone,
                command,
                reply,
            },
            DriverError::Cancelled { command } => DroneError::Cancelled { command },
            other => DroneError::Link(Box::new(other)),
        }
    }
}

impl StateSample {
    /// The state datagram in the interface's terms.
    pub fn telemetry(&self) -> TelemetrySample {
        let s = &self.state;
        TelemetrySample {
            telemetry: Telemetry {
                battery_pct: s.battery_pct,
                height_m: s.height_m,
                roll_deg: f64::from(s.roll_deg),
                pitch_deg: f64::from(s.pitch_deg),
                yaw_deg: f64::from(s.yaw_deg),
                velocity_m_s: s.velocity_m_s,
                range_m: Some(s.tof_m),
                temperature_c: Some([f64::from(s.temp_low_c), f64::from(s.temp_high_c)]),
            },
            received: self.received,
            unix_s: self.unix_s,
            seq: self.seq,
        }
    }
}

impl Tello {
    /// The Tello behind an interface handle, for what only a Tello does (SDK text commands,
    /// mission pads); `None` for another family.
    pub fn of(drone: &dyn Drone) -> Option<&Tello> {
        drone.as_any().downcast_ref::<Tello>()
    }
}

impl Drone for Tello {
    fn id(&self) -> &str {
        Tello::id(self)
    }

    fn family(&self) -> Family {
        Family::Tello
    }

    fn address(&self) -> String {
        self.config().address.to_string()
    }

    fn connect(&self) -> DroneFuture<'_, ()> {
        Box::pin(async move { Ok(Tello::connect(self).await?) })
    }

    fn takeoff(&self) -> DroneFuture<'_, ()> {
        Box::pin(async move { Ok(Tello::takeoff(self).await?) })
    }

    fn land(&self) -> DroneFuture<'_, ()> {
        Box::pin(async move { Ok(Tello::land(self).await?) })
    }

    fn emergency(&self) -> DroneFuture<'_, ()> {
        Box::pin(async move { Ok(Tello::emergency(self).await?) })
    }

    fn set_velocity(&self, v: &BodyVelocity) -> Result<(), DroneError> {
        let [right, forward, up, clockwise] = self.response().sticks_for(v);
        Ok(self.rc(right, forward, up, clockwise)?)
    }

    fn response(&self) -> &identify::Response {
        Tello::response(self)
    }

    fn telemetry(&self) -> Option<TelemetrySample> {
        self.state().map(|s| s.telemetry())
    }

    fn connection(&self) -> Connection {
        Tello::connection(self)
    }

    fn link_stats(&self) -> LinkStats {
        self.stats()
    }

    fn start_video(&self) -> DroneFuture<'_, VideoSource> {
        Box::pin(async move {
            self.execute(&tello::Command::StreamOn).await?;
            // The stream comes to the video port on the station's own address; the driver
            // binds nothing for it (the video crate's receiver does).
            let local = SocketAddr::new(self.station_ip(), self.config().video_port);
            Ok(VideoSource::UdpH264 { local })
        })
    }

    fn tello_sdk(&self) -> Option<&dyn drone::TelloSdk> {
        Some(self)
    }

    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

impl drone::TelloSdk for Tello {
    fn sdk(&self) -> tello::Sdk {
        Tello::sdk(self)
    }

    fn state_string(&self) -> Option<(tello::State, f64)> {
        self.state().map(|s| (s.state, s.unix_s))
    }

    fn send_sdk(&self, cmd: tello::Command) -> DroneFuture<'static, Option<tello::Reply>> {
        let tello = self.clone();
        Box::pin(async move { Ok(tello.send(&cmd).await?) })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{LinkOptions, Swarm};
    use config::{DroneConfig, StationAddress};
    use std::net::UdpSocket;
    use std::sync::Arc;
    use std::time::{Duration, Instant};

    fn drone_at(addr: SocketAddr) -> DroneConfig {
        DroneConfig {
            id: "d1".into(),
            name: "d1".into(),
            address: addr,
            state_port: 0,
            video_port: 11111,
            sdk: tello::Sdk::V2_0,
            camera: None,
        }
    }

    /// A peer that answers `ok` to everything but `rc`, and hands back what it received.
    fn peer(ip: &str) -> (SocketAddr, std::sync::mpsc::Receiver<String>) {
        let sock = UdpSocket::bind(format!("{ip}:0")).unwrap();
        let addr = sock.local_addr().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let mut buf = [0u8; 256];
            while let Ok((n, from)) = sock.recv_from(&mut buf) {
                let text = String::from_utf8_lossy(&buf[..n]).to_string();
                if !text.starts_with("rc ") {
                    let _ = sock.send_to(b"ok", from);
                }
                if tx.send(text).is_err() {
                    break;
                }
            }
        });
        (addr, rx)
    }

    async fn open(ip: &str, peer: SocketAddr) -> Swarm {
        let station = StationAddress {
            bind: ip.parse().unwrap(),
            command_port: 0,
        };
        Swarm::open(&station, &[drone_at(peer)], LinkOptions::default())
            .await
            .unwrap()
    }

    fn next(rx: &std::sync::mpsc::Receiver<String>) -> String {
        rx.recv_timeout(Duration::from_secs(5)).unwrap()
    }

    #[tokio::test]
    async fn a_velocity_setpoint_is_sent_as_the_sticks_of_the_drones_response() {
        let (addr, rx) = peer("127.0.0.71");
        let swarm = open("127.0.0.71", addr).await;
        let tello = swarm.drones()[0].clone();
        let shipped: Arc<dyn Drone> = Arc::new(tello.clone());
        let ideal: Arc<dyn Drone> = Arc::new(tello.with_response(identify::Response::ideal()));
        assert_eq!(shipped.family(), Family::Tello);
        assert_eq!(shipped.address(), addr.to_string());
        assert!(Tello::of(shipped.as_ref()).is_some());

        // 0.5 m/s forward and 30 deg/s to the left (counter-clockwise).
        let v = BodyVelocity {
            body_m_s: geometry::Vec3::new(0.5, 0.0, 0.0),
            yaw_rate_deg_s: 30.0,
        };
        ideal.set_velocity(&v).unwrap();
        // The ideal drone is linear: 1 m/s and 100 deg/s at full stick.
        assert_eq!(next(&rx), "rc 0 50 0 -30");
        // The rc pacer merges setpoints closer than its interval; wait it out.
        std::thread::sleep(Duration::from_millis(30));
        shipped.set_velocity(&v).unwrap();
        let r = identify::Response::tello();
        let want = format!(
            "rc 0 {} 0 {}",
            r.forward.stick_for(0.5).round(),
            r.yaw.stick_for(-30.0).round()
        );
        assert_eq!(next(&rx), want);
        // The fitted Tello needs more stick than the ideal drone for the same speed.
        assert_ne!(want, "rc 0 50 0 -30");
        std::thread::sleep(Duration::from_millis(30));
        shipped.set_velocity(&BodyVelocity::HOVER).unwrap();
        assert_eq!(next(&rx), "rc 0 0 0 0");
    }

    #[tokio::test]
    async fn start_video_sends_streamon_and_names_the_video_port() {
        let (addr, rx) = peer("127.0.0.72");
        let swarm = open("127.0.0.72", addr).await;
        let d: Arc<dyn Drone> = Arc::new(swarm.drones()[0].clone());
        let source = d.start_video().await.unwrap();
        assert_eq!(next(&rx), "streamon");
        assert_eq!(
            source,
            VideoSource::UdpH264 {
                local: "127.0.0.72:11111".parse().unwrap()
            }
        );
        assert_eq!(d.connection(), Connection::Disconnected);
        assert!(d.telemetry().is_none());
    }

    #[test]
    fn driver_errors_keep_their_kind_and_their_words() {
        let timeout = DriverError::Timeout {
            drone: "d1".into(),
            command: "takeoff".into(),
            attempts: 1,
            waited: Duration::from_secs(20),
        };
        let text = timeout.to_string();
        let e = DroneError::from(timeout);
        assert!(
            matches!(e, DroneError::Timeout { attempts: 1, .. }),
            "{e:?}"
        );
        assert_eq!(e.to_string(), text);
        let refused = DriverError::Refused {
            drone: "d1".into(),
            command: "flip l".into(),
            reply: "error No valid imu".into(),
        };
        let text = refused.to_string();
        let e = DroneError::from(refused);
        assert!(matches!(&e, DroneError::Refused { reply, .. } if reply == "error No valid imu"));
        assert_eq!(e.to_string(), text);
        let other = DriverError::UnknownDrone("d9".into());
        let text = other.to_string();
        let e = DroneError::from(other);
        assert!(matches!(e, DroneError::Link(_)));
        assert_eq!(e.to_string(), text);
    }

    #[test]
    fn a_state_datagram_becomes_telemetry_in_si_units() {
        let state = tello::State::parse(
            b"mid:-1;x:0;y:0;z:0;mpry:0,0,0;pitch:1;roll:-2;yaw:30;vgx:5;vgy:0;vgz:-1;templ:60;temph:62;tof:80;h:75;bat:87;baro:12.34;time:9;agx:-4.00;agy:2.00;agz:-999.00;\r\n",
        )
        .unwrap();
        let sample = StateSample {
            state,
            received: Instant::now(),
            unix_s: 1.0e9,
            seq: 7,
        };
        let t = sample.telemetry();
        assert_eq!(t.seq, 7);
        let m = t.telemetry;
        assert_eq!(m.battery_pct, 87);
        assert!((m.height_m - 0.75).abs() < 1e-9 && m.range_m == Some(0.8));
        assert_eq!((m.pitch_deg, m.roll_deg, m.yaw_deg), (1.0, -2.0, 30.0));
        assert!((m.velocity_m_s[0] - 0.5).abs() < 1e-9 && (m.velocity_m_s[2] + 0.1).abs() < 1e-9);
        assert_eq!(m.temperature_c, Some([60.0, 62.0]));
    }
}
