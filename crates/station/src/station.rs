//! A swarm opened from its configuration file with everything `airswarm run` gives it: each
//! drone's driver and position controller, its pose source (a simulator's truth, a tracker's
//! datagrams, or its own video relocalized against a map), video, the dashboard and ROS 2.

use crate::dashboard::{DashboardSetup, DashboardViews};
use crate::ros::{RosSession, RosSetup};
use crate::vision::VisionRig;
use crate::StationError;
use control::PoseSource;
use flight::{Flight, FlightConfig};
use livereloc::LiveReloc;
use std::collections::HashMap;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::Arc;
use tokio::net::UdpSocket;

/// Where the drones' poses come from; the first one set is flown on.
#[derive(Debug, Clone, Default)]
pub struct PoseInputs {
    /// Poll a simulator's truth endpoint (`airswarm sim --truth`).
    pub truth: Option<SocketAddr>,
    /// Take poses from a tracker's JSON datagrams arriving here.
    pub tracker: Option<SocketAddr>,
    /// Relocalize each drone's video against this prior map (needs video).
    pub map: Option<PathBuf>,
    /// How the map turns pictures into poses.
    pub estimator: reloc::Estimator,
    /// Relocalize on worker hosts over ROS 2 (`--workers ros`) instead of here: how the
    /// station joins their domain.
    pub workers: Option<livereloc::DdsSetup>,
    /// Poll a simulator's truth only to show it beside the flown pose.
    pub truth_view: Option<SocketAddr>,
}

/// Everything a station is opened with beside the configuration.
#[derive(Debug, Clone)]
pub struct StationOptions {
    /// The pose sources.
    pub poses: PoseInputs,
    /// Receive and decode every drone's video (and send `streamon` on connect).
    pub video: bool,
    /// The drones' camera calibration file (camera_info YAML) for the map and ROS
    /// `camera_info`; default: the Tello's, scaled to the stream.
    pub camera: Option<PathBuf>,
    /// Peak speed of letters and trajectories.
    pub speed_m_s: f64,
    /// ROS 2 and recording.
    pub ros: RosSetup,
    /// The dashboard (`None`: not served).
    pub dashboard: Option<DashboardSetup>,
}

impl Default for StationOptions {
    fn default() -> Self {
        StationOptions {
            poses: PoseInputs::default(),
            video: false,
            camera: None,
            speed_m_s: 0.3,
            ros: RosSetup::default(),
            dashboard: Some(DashboardSetup::default()),
        }
    }
}

/// A running station: the swarm flown through [`Station::flight`].
pub struct Station {
    /// Every drone's control loop; missions and front ends fly the swarm through it.
    pub flight: Arc<Flight>,
    /// The drivers behind it.
    pub swarm: swarm::mixed::MixedSwarm,
    /// Each drone's video receiver, by id (with video).
    pub receivers: Vec<(String, Arc<video::receiver::Receiver>)>,
    /// The relocalization (with a map).
    pub vision: Option<VisionRig>,
    speed_m_s: f64,
    ros: Option<RosSession>,
    dashboard: Option<dashboard::Dashboard>,
    tasks: Vec<tokio::task::JoinHandle<()>>,
}

impl Station {
    /// Opens every drone of `cfg` and starts what `opts` asks for; sends nothing to the drones
    /// yet ([`Station::connect`] does). Progress is said through `say`.
    pub async fn open(
        cfg: &config::SwarmConfig,
        opts: &StationOptions,
        say: &mut dyn FnMut(String),
    ) -> Result<Station, StationError> {
        let p = &opts.poses;
        if p.map.is_some() && !opts.video {
            return Err(StationError::Options(
                "a map needs the drones' video".into(),
            ));
        }
        if p.truth.is_none() && p.tracker.is_none() && p.map.is_none() {
            say("note: no pose source (truth, tracker or map): take-off and land work, position control does not".into());
        }
        let swarm = swarm::mixed::MixedSwarm::open(
            &cfg.station,
            &cfg.drones,
            &cfg.anafis,
            &cfg.order,
            driver::LinkOptions::default(),
        )
        .await?;
        let (feed, sources) = swarm::pose::PoseFeed::new(&cfg.order);
        let pilots: Vec<(Arc<dyn drone::Drone>, Arc<dyn PoseSource>)> =
            swarm.drones().iter().cloned().zip(sources).collect();
        let by_address: HashMap<String, String> = swarm
            .drones()
            .iter()
            .map(|d| (d.address(), d.id().to_string()))
            .collect();
        let rate_hz = cfg.control.rate_hz;
        let mut tasks = Vec::new();
        let mut truth_view = Vec::new();
        if let Some(addr) = p.truth_view {
            let (truth_feed, truths) = swarm::pose::PoseFeed::new(&cfg.order);
            let poll = swarm::pose::poll_truth(addr, by_address.clone(), truth_feed, rate_hz);
            tasks.push(tokio::spawn(async move {
                let _ = poll.await;
            }));
            truth_view = cfg.order.iter().cloned().zip(truths).collect();
        }
        if let Some(addr) = p.truth {
            let poll = swarm::pose::poll_truth(addr, by_address, feed.clone(), rate_hz);
            tasks.push(tokio::spawn(async move {
                let _ = poll.await;
            }));
        }
        if let Some(addr) = p.tracker {
            let sock = UdpSocket::bind(addr)
                .await
                .map_err(|source| StationError::Bind { addr, source })?;
            tasks.push(tokio::spawn(swarm::pose::listen_tracker(
                sock,
                feed.clone(),
            )));
        }
        let flight = Arc::new(Flight::new(
            pilots,
            FlightConfig {
                controller: cfg.control.clone(),
                safety: cfg.safety.clone(),
            },
        ));
        let decoding = match (&p.map, &p.workers) {
            (Some(_), Some(_)) => video::receiver::Decoding::Relay,
            _ => video::receiver::Decoding::Here,
        };
        let receivers = if opts.video {
            crate::vision::open_receivers(cfg, decoding).await?
        } else {
            Vec::new()
        };
        let camera = opts
            .camera
            .as_deref()
            .map(camera::Camera::load)
            .transpose()?;
        let vision = match &p.map {
            Some(map) => {
                let rig = match &p.workers {
                    Some(dds) => {
                        let o =
                            livereloc::dispatch::DispatchOptions::for_map_file(map, dds.clone())?;
                        say(format!(
                            "relaying {} drones' video to relocalization workers on ROS 2 {} (map {})",
                            receivers.len(),
                            dds.domain.describe(),
                            map.display()
                        ));
                        VisionRig::remote(&receivers, &feed, false, o)?
                    }
                    None => {
                        let live = LiveReloc::load(map, camera.clone(), p.estimator)?;
                        VisionRig::start(&live, &receivers, &feed, false)
                    }
                };
                say(format!(
                    "relocalizing {} drones against {}",
                    rig.stats.len(),
                    map.display()
                ));
                Some(rig)
            }
            None => None,
        };
        let dashboard = match &opts.dashboard {
            Some(setup) => {
                let views = DashboardViews {
                    pose_source: pose_source_name(p).into(),
                    speed_m_s: opts.speed_m_s,
                    video: receivers.clone(),
                    pose_stats: vision.as_ref().map_or(Vec::new(), |v| v.stats.clone()),
                    truth: truth_view,
                    workers: vision.as_ref().and_then(|v| v.worker_rows()),
                };
                crate::dashboard::serve(setup, flight.clone(), views, say).await
            }
            None => None,
        };
        let specs = cfg
            .names()
            .into_iter()
            .map(|(id, name)| ros::RosDrone {
                video: receivers
                    .iter()
                    .find(|(r, _)| *r == id)
                    .map(|(_, rx)| rx.watch()),
                id,
                name,
                camera: camera.clone().unwrap_or_else(camera::Camera::tello),
            })
            .collect();
        let ros = RosSession::start(&opts.ros, flight.clone(), specs, say)?;
        Ok(Station {
            flight,
            swarm,
            receivers,
            vision,
            speed_m_s: opts.speed_m_s,
            ros,
            dashboard,
            tasks,
        })
    }

    /// Connects every drone and, with video, starts each stream; says how each went.
    pub async fn connect(&self, say: &mut dyn FnMut(String)) {
        let flight = &self.flight;
        let connected = flight.connect(&flight.ids()).await;
        swarm::command::report(&connected, &mut |l| say(l));
        for (id, rx) in &self.receivers {
            let r = match flight.drone(id) {
                Some(d) => d.start_video().await.map_err(|e| e.to_string()),
                None => Err("no such drone".into()),
            };
            say(match r {
                Ok(drone::VideoSource::Rtsp { url }) => format!("{id}: video on {url}"),
                Ok(_) => format!("{id}: video on {}", rx.addr),
                Err(e) => format!("{id}: streamon FAILED: {e}"),
            });
        }
    }

    /// The swarm command language's runner over this station's flight (`takeoff all`,
    /// `letter all NTU`, ...).
    pub fn mission(&self) -> swarm::Mission {
        swarm::Mission::new(self.flight.clone(), self.speed_m_s)
    }

    /// The dashboard's address, if it is served.
    pub fn dashboard_url(&self) -> Option<String> {
        self.dashboard.as_ref().map(|d| d.url())
    }

    /// Lands what `mission` left airborne, stops ROS and the recording, and says what every
    /// link, stream and relocalizer did.
    pub async fn finish(
        self,
        mission: &swarm::Mission,
        say: &mut dyn FnMut(String),
    ) -> Result<(), StationError> {
        let flight = &self.flight;
        // Never leave drones hovering when the commands run out or one fails.
        if !mission.airborne().is_empty() {
            let ids = mission.airborne().to_vec();
            say(format!("landing {}", ids.join(", ")));
            swarm::command::report(&flight.land(&ids).await, &mut |l| say(l));
        }
        for e in flight.events() {
            say(format!(
                "event {:.2} s {}: {}",
                e.t_s,
                e.drones.join(","),
                e.what
            ));
        }
        if let Some(ros) = self.ros {
            ros.finish(say)?;
        }
        for (id, rx) in &self.receivers {
            let v = rx.stats();
            say(format!(
                "{id}: video {} pictures decoded, {} lost, {:.1} fps now, decoding {:.1} ms on average",
                v.frames,
                v.frames_lost(),
                v.fps,
                v.decode_ms_mean
            ));
        }
        if let Some(v) = &self.vision {
            v.report(say);
        }
        for t in &self.tasks {
            t.abort();
        }
        Ok(())
    }
}

/// What the flown poses are, for people to read.
fn pose_source_name(p: &PoseInputs) -> &'static str {
    match (&p.truth, &p.tracker, &p.map) {
        (Some(_), _, _) => "simulator truth",
        (None, Some(_), _) => "tracker datagrams",
        (None, None, Some(_)) => "relocalization",
        (None, None, None) => "none",
    }
}
