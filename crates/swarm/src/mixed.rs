//! Every drone of a swarm opened as a [`drone::Drone`], Tellos and Anafis alike, in the
//! configuration's order: what `airswarm run` and the simulated rig fly. It takes the driver's
//! entries (a configuration file's `station`, `drones`, `anafis` and `order`), not the file.

use crate::SwarmError;
use driver::AnafiConfig;
use driver::{DroneConfig, StationAddress};
use drone::Drone;
use std::sync::Arc;

/// The opened drones and the links behind them.
pub struct MixedSwarm {
    /// The Tellos' shared station sockets (none when the file has no Tello).
    pub tellos: Option<driver::Swarm>,
    /// Each Anafi's link, in the order of the `anafis` given to [`MixedSwarm::open`].
    pub anafis: Vec<driver::Anafi>,
    drones: Vec<Arc<dyn Drone>>,
}

impl MixedSwarm {
    /// Binds each family's sockets; sends nothing. `order` lists every id of `tellos` and
    /// `anafis` in the order [`MixedSwarm::drones`] returns them.
    pub async fn open(
        station: &StationAddress,
        tellos: &[DroneConfig],
        anafis: &[AnafiConfig],
        order: &[String],
        opts: driver::LinkOptions,
    ) -> Result<MixedSwarm, SwarmError> {
        let tellos = if tellos.is_empty() {
            None
        } else {
            Some(driver::Swarm::open(station, tellos, opts).await?)
        };
        let mut opened = Vec::new();
        for a in anafis {
            opened.push(driver::Anafi::open(a.clone()).await?);
        }
        let anafis = opened;
        let mut drones: Vec<Arc<dyn Drone>> = Vec::new();
        for id in order {
            let tello = tellos
                .as_ref()
                .and_then(|s| s.drones().iter().find(|d| d.id() == id));
            if let Some(t) = tello {
                drones.push(Arc::new(t.clone()));
            } else if let Some(a) = anafis.iter().find(|a| a.config().id == *id) {
                drones.push(Arc::new(a.clone()));
            } else {
                return Err(SwarmError::Failed(format!(
                    "drone {id:?} is in the file's order but was not opened"
                )));
            }
        }
        Ok(MixedSwarm {
            tellos,
            anafis,
            drones,
        })
    }

    /// Every drone, in the file's order.
    pub fn drones(&self) -> &[Arc<dyn Drone>] {
        &self.drones
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use drone::Family;

    #[tokio::test]
    async fn opens_tellos_and_anafis_in_the_files_order() {
        let cfg = config::SwarmConfig::parse(
            "[station]\nbind = \"127.0.79.100\"\ncommand_port = 47991\n\
             [[drone]]\nid = \"a1\"\nkind = \"anafi\"\naddress = \"127.0.79.1\"\n\
             [[drone]]\nid = \"t1\"\naddress = \"127.0.79.2\"\nstate_port = 47990\n",
            "mixed.toml",
        )
        .unwrap();
        let m = MixedSwarm::open(
            &cfg.station,
            &cfg.drones,
            &cfg.anafis,
            &cfg.order,
            driver::LinkOptions::default(),
        )
        .await
        .unwrap();
        let seen: Vec<(String, Family)> = m
            .drones()
            .iter()
            .map(|d| (d.id().to_string(), d.family()))
            .collect();
        assert_eq!(
            seen,
            [
                ("a1".to_string(), Family::Anafi),
                ("t1".to_string(), Family::Tello)
            ]
        );
        assert_eq!(m.anafis.len(), 1);
        assert!(m.tellos.is_some());
    }
}
