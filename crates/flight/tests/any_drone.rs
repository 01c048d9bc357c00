//! The flight layer flies any [`drone::Drone`]: here a drone of another family that only
//! integrates its velocity setpoints (no sockets, no Tello), flown to a target and landed.

use airswarm_flight::{Flight, FlightConfig};
use control::{PoseSample, PoseSource, Target};
use drone::{
    Connection, Drone, DroneError, DroneFuture, Family, LinkStats, TelemetrySample, VideoSource,
};
use geometry::{BodyVelocity, Pose, Vec3};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Where the fake drone is: it moves at its last setpoint, exactly, with no lag.
struct Body {
    pose: Pose,
    velocity: BodyVelocity,
    at: Instant,
    flying: bool,
    setpoints: u64,
}

impl Body {
    fn advance(&mut self) {
        let now = Instant::now();
        let dt = now.duration_since(self.at).as_secs_f64();
        self.at = now;
        if !self.flying {
            return;
        }
        let v = self.pose.body_to_world(self.velocity.body_m_s);
        let p = self.pose.position_m;
        self.pose = Pose::new(
            p.x + v.x * dt,
            p.y + v.y * dt,
            p.z + v.z * dt,
            self.pose.yaw_rad + self.velocity.yaw_rate_deg_s.to_radians() * dt,
        );
    }
}

struct FakeDrone {
    body: Arc<Mutex<Body>>,
    response: identify::Response,
}

impl Drone for FakeDrone {
    fn id(&self) -> &str {
        "a1"
    }
    fn family(&self) -> Family {
        Family::Anafi
    }
    fn address(&self) -> String {
        "in this test".into()
    }
    fn connect(&self) -> DroneFuture<'_, ()> {
        Box::pin(async { Ok(()) })
    }
    fn takeoff(&self) -> DroneFuture<'_, ()> {
        Box::pin(async {
            let mut b = self.body.lock().unwrap();
            b.advance();
            b.flying = true;
            b.pose.position_m.z = 1.0;
            Ok(())
        })
    }
    fn land(&self) -> DroneFuture<'_, ()> {
        Box::pin(async {
            let mut b = self.body.lock().unwrap();
            b.advance();
            b.flying = false;
            b.pose.position_m.z = 0.0;
            Ok(())
        })
    }
    fn emergency(&self) -> DroneFuture<'_, ()> {
        self.land()
    }
    fn set_velocity(&self, v: &BodyVelocity) -> Result<(), DroneError> {
        let mut b = self.body.lock().unwrap();
        b.advance();
        b.velocity = *v;
        b.setpoints += 1;
        Ok(())
    }
    fn response(&self) -> &identify::Response {
        &self.response
    }
    fn telemetry(&self) -> Option<TelemetrySample> {
        None
    }
    fn connection(&self) -> Connection {
        Connection::Connected
    }
    fn link_stats(&self) -> LinkStats {
        LinkStats {
            connection: Connection::Connected,
            ..LinkStats::default()
        }
    }
    fn start_video(&self) -> DroneFuture<'_, VideoSource> {
        let drone = self.id().to_string();
        Box::pin(async move {
            Err(DroneError::Unsupported {
                drone,
                family: Family::Anafi,
                what: "stream video",
            })
        })
    }
    fn as_any(&self) -> &dyn std::any::Any {
        self
    }
}

/// The fake drone's own pose, as a motion-capture system would give it.
struct Truth(Arc<Mutex<Body>>);

impl PoseSource for Truth {
    fn latest(&self) -> Option<PoseSample> {
        let mut b = self.0.lock().unwrap();
        b.advance();
        Some(PoseSample {
            pose: b.pose,
            measured: Instant::now(),
        })
    }
}

/// A flight of one fake drone on the ground at the origin, posed by what `source` makes of it.
fn flight_of(
    source: impl FnOnce(Arc<Mutex<Body>>) -> Arc<dyn PoseSource>,
) -> (Arc<Mutex<Body>>, Flight) {
    let body = Arc::new(Mutex::new(Body {
        pose: Pose::new(0.0, 0.0, 0.0, 0.0),
        velocity: BodyVelocity::HOVER,
        at: Instant::now(),
        flying: false,
        setpoints: 0,
    }));
    let drone: Arc<dyn Drone> = Arc::new(FakeDrone {
        body: body.clone(),
        response: identify::Response::ideal(),
    });
    let flight = Flight::new(vec![(drone, source(body.clone()))], FlightConfig::default());
    (body, flight)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_drone_of_another_family_is_flown_to_a_target_through_the_interface() {
    let (body, flight) = flight_of(|body| Arc::new(Truth(body)));
    let ids = flight.ids();
    assert!(flight.connect(&ids).await[0].1.is_ok());
    assert!(flight.takeoff(&ids).await[0].1.is_ok());
    let target = Target {
        position_m: Vec3::new(0.6, -0.4, 1.3),
        yaw_deg: 0.0,
    };
    flight
        .go_to("a1", target, 0.05, Duration::from_secs(20))
        .await
        .unwrap();
    let p = body.lock().unwrap().pose.position_m;
    assert!(
        (p.x - 0.6).abs() < 0.05 && (p.y + 0.4).abs() < 0.05 && (p.z - 1.3).abs() < 0.05,
        "{p:?}"
    );
    assert!(body.lock().unwrap().setpoints > 10);
    // What only a Tello does is not there, and says so.
    let d = flight.drone("a1").unwrap();
    let e = d.start_video().await.unwrap_err();
    assert_eq!(e.to_string(), "drone a1 (anafi) cannot stream video");
    assert!(flight.land(&ids).await[0].1.is_ok());
    assert_eq!(body.lock().unwrap().pose.position_m.z, 0.0);
}

/// A pose source that never has a pose (no tracker, no picture localized yet).
struct Nothing;

impl PoseSource for Nothing {
    fn latest(&self) -> Option<PoseSample> {
        None
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_drone_without_a_pose_takes_off_and_lands_but_is_not_flown_to_positions() {
    let (body, flight) = flight_of(|_| Arc::new(Nothing));
    let ids = flight.ids();
    assert!(flight.connect(&ids).await[0].1.is_ok());
    // It took off and hovers on its own: no position control, and the events say why.
    assert!(flight.takeoff(&ids).await[0].1.is_ok());
    assert!(body.lock().unwrap().flying);
    assert_eq!(flight.mode("a1"), Some("off"));
    assert!(
        flight
            .events()
            .iter()
            .any(|e| e.what.contains("took off with no pose")),
        "{:?}",
        flight.events()
    );
    let target = Target {
        position_m: Vec3::new(0.6, 0.0, 1.0),
        yaw_deg: 0.0,
    };
    let e = flight
        .go_to("a1", target, 0.05, Duration::from_secs(1))
        .await
        .unwrap_err();
    assert!(e.to_string().contains("no pose"), "{e}");
    assert!(flight.land(&ids).await[0].1.is_ok());
    assert!(!body.lock().unwrap().flying);
}
