//! Live camera topics: a participant of its own that subscribes to a camera driver's pictures,
//! camera_info, IMU and `/tf_static`, and hands each message on as the CDR bytes a bag would
//! hold (so one reader decodes both). Pictures, camera_info and IMU with rclcpp's sensor-data
//! QoS (best effort matches any publisher); `/tf_static` reliable and transient-local, as tf2
//! publishes it, so a latched transform sent before we joined still arrives.

use crate::msg::{CameraInfo, CompressedImage, Image, Imu, TfMessage};
use crate::record::cdr_payload;
use crate::{create, RosError};
use futures::StreamExt;
use ros2_client::{ros2, ros2::policy, Node};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

pub use bag::live::Carries;

/// Hears one message: its topic and CDR bytes (with the encapsulation header).
pub type OnMessage = Box<dyn FnMut(&str, Vec<u8>) + Send>;

/// A running listener; dropping it stops it.
pub struct Listener {
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for Listener {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

fn sensor_qos() -> ros2::QosPolicies {
    ros2::QosPolicyBuilder::new()
        .history(policy::History::KeepLast { depth: 10 })
        .reliability(policy::Reliability::BestEffort)
        .durability(policy::Durability::Volatile)
        .build()
}

type Heard = Arc<std::sync::Mutex<OnMessage>>;

fn subscribe<M>(
    node: &mut Node,
    topic: &str,
    qos: &ros2::QosPolicies,
    heard: Heard,
) -> Result<futures::future::LocalBoxFuture<'static, ()>, RosError>
where
    M: crate::msg::RosMessage + serde::de::DeserializeOwned + Send + 'static,
{
    let t = crate::topic::<M>(node, topic, qos)?;
    let sub = node
        .create_subscription::<M>(&t, Some(qos.clone()))
        .map_err(create)?;
    let topic = topic.to_string();
    Ok(Box::pin(async move {
        let stream = sub.async_stream();
        futures::pin_mut!(stream);
        while let Some(r) = stream.next().await {
            // A sample that does not decode as its type is dropped here, as rclcpp does.
            let Ok((m, _)) = r else { continue };
            if let Ok(bytes) = cdr_payload(&m) {
                if let Ok(mut f) = heard.lock() {
                    f(&topic, bytes);
                }
            }
        }
    }))
}

impl Listener {
    /// Joins the domain and subscribes to `topics`; every message goes to `on_message`, on the
    /// listener's thread (keep it quick).
    pub fn start(
        domain: &crate::Domain,
        topics: &[(String, Carries)],
        on_message: OnMessage,
    ) -> Result<Listener, RosError> {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        let (started_tx, started_rx) = std::sync::mpsc::channel();
        let domain = domain.clone();
        let topics = topics.to_vec();
        // DDS entities and their streams are not Send: all of them live on this thread.
        let thread = std::thread::Builder::new()
            .name("ros2-listen".into())
            .spawn(move || {
                let setup = || -> Result<_, RosError> {
                    let mut node = crate::join(&domain, None, "airswarm_mapper")?;
                    let heard: Heard = Arc::new(std::sync::Mutex::new(on_message));
                    let mut work = Vec::new();
                    for (topic, carries) in &topics {
                        let (n, h) = (&mut node, heard.clone());
                        work.push(match carries {
                            Carries::Image => subscribe::<Image>(n, topic, &sensor_qos(), h)?,
                            Carries::CompressedImage => {
                                subscribe::<CompressedImage>(n, topic, &sensor_qos(), h)?
                            }
                            Carries::CameraInfo => {
                                subscribe::<CameraInfo>(n, topic, &sensor_qos(), h)?
                            }
                            Carries::Imu => subscribe::<Imu>(n, topic, &sensor_qos(), h)?,
                            Carries::TfStatic => {
                                subscribe::<TfMessage>(n, topic, &crate::latched(100), h)?
                            }
                        });
                    }
                    let spinner = node.spinner().map_err(create)?;
                    Ok((node, work, spinner))
                };
                let (node, work, spinner) = match setup() {
                    Ok(s) => {
                        let _ = started_tx.send(Ok(()));
                        s
                    }
                    Err(e) => {
                        let _ = started_tx.send(Err(e));
                        return;
                    }
                };
                let _node = node;
                smol::block_on(async {
                    let _spin = smol::spawn(async move {
                        let _ = spinner.spin().await;
                    });
                    let all = futures::future::join_all(work);
                    let stopped = async {
                        while !flag.load(Ordering::Relaxed) {
                            smol::Timer::after(Duration::from_millis(50)).await;
                        }
                    };
                    futures::pin_mut!(all);
                    futures::pin_mut!(stopped);
                    futures::future::select(all, stopped).await;
                });
            })
            .map_err(create)?;
        started_rx
            .recv()
            .map_err(|_| RosError::Create("the listener thread stopped".into()))??;
        Ok(Listener {
            stop,
            thread: Some(thread),
        })
    }
}
