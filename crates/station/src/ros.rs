//! ROS 2 and MCAP recording for a running swarm, as `run` and `demo` start them: the options a
//! front end fills in, and the session that ends with what it published and recorded.

use crate::StationError;
use flight::Flight;
use std::path::PathBuf;
use std::sync::Arc;

/// What to start: the DDS node, a recording of every topic, both or neither.
#[derive(Debug, Clone)]
pub struct RosSetup {
    /// Expose every drone on ROS 2 under `/<name>/` (DDS on the wire).
    pub dds: bool,
    /// The ROS domain, its interfaces and security.
    pub domain: ros::Domain,
    /// How services travel on DDS (which RMW's convention).
    pub services: ros::ServiceMapping,
    /// Payload bytes per DDS fragment.
    pub fragment_bytes: usize,
    /// Record every topic to this MCAP file, with or without DDS.
    pub record: Option<PathBuf>,
}

impl Default for RosSetup {
    fn default() -> Self {
        RosSetup {
            dds: false,
            domain: ros::Domain::default(),
            services: ros::ServiceMapping::Cyclone,
            fragment_bytes: 16000,
            record: None,
        }
    }
}

/// A running ROS interface and its recording.
pub struct RosSession {
    interface: ros::RosInterface,
    recorder: Option<Arc<ros::record::Recorder>>,
}

impl RosSession {
    /// Starts what `setup` asks for (`None` when it asks for nothing) and says where through
    /// `say`.
    pub fn start(
        setup: &RosSetup,
        flight: Arc<Flight>,
        drones: Vec<ros::RosDrone>,
        say: &mut dyn FnMut(String),
    ) -> Result<Option<RosSession>, StationError> {
        if !setup.dds && setup.record.is_none() {
            return Ok(None);
        }
        let recorder = match &setup.record {
            Some(path) => Some(Arc::new(ros::record::Recorder::create(path)?)),
            None => None,
        };
        let listing = drones
            .iter()
            .map(|d| format!("/{}", d.name))
            .collect::<Vec<_>>()
            .join(", ");
        let options = ros::RosOptions {
            domain: setup.domain.clone(),
            dds: setup.dds,
            services: setup.services,
            fragment_bytes: setup.fragment_bytes,
            record: recorder.clone(),
            ..Default::default()
        };
        let interface =
            ros::RosInterface::start(flight, drones, options, tokio::runtime::Handle::current())?;
        if setup.dds {
            say(format!("ROS 2 on {}: {listing}", setup.domain.describe()));
        }
        if let Some(path) = &setup.record {
            say(format!("recording {listing} to {}", path.display()));
        }
        Ok(Some(RosSession {
            interface,
            recorder,
        }))
    }

    /// Stops ROS and closes the recording, saying what each carried.
    pub fn finish(self, say: &mut dyn FnMut(String)) -> Result<(), StationError> {
        let counts = self.interface.counts();
        drop(self.interface);
        let listed = |m: &std::collections::HashMap<String, u64>| {
            let mut v: Vec<_> = m.iter().map(|(t, n)| format!("{t} {n}")).collect();
            v.sort();
            v
        };
        say(format!(
            "ros: published {}",
            listed(&counts.published).join(", ")
        ));
        let inbound = listed(&counts.received);
        say(format!(
            "ros: received {}; {} publications refused",
            if inbound.is_empty() {
                "nothing".to_string()
            } else {
                inbound.join(", ")
            },
            counts.publish_errors
        ));
        if let Some(r) = self.recorder {
            let s = r.finish()?;
            let n: u64 = s.messages.values().sum();
            say(format!(
                "recorded {n} messages on {} topics ({:.1} MB) to {}",
                s.messages.len(),
                s.bytes as f64 / 1e6,
                r.path().display()
            ));
        }
        Ok(())
    }
}
