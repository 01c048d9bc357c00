//! A Tello's recording as `airswarm run --video --record` writes it (MCAP, or any rosbag2 with
//! the same topics): a drone's pictures (`<name>/image_raw`, sensor_msgs/Image or
//! CompressedImage), their `camera_info`, and its state (`<name>/flight_data`,
//! tello_msgs/FlightData, whose `raw` is the state string the drone sent). Read for monocular
//! SLAM: one stream of gray pictures and the state strings, stamped on the recording's clock.

use crate::storage::Storage;
use crate::{cdr, is_rectified, BagError, ImageDecoder, COMPRESSED_IMAGE, IMAGE};
use camera::Camera;
use dataset::{FrameSpec, GrayImage};
use std::path::{Path, PathBuf};
use std::sync::Arc;

/// ROS 2 type name of tello_ros's state message.
pub const FLIGHT_DATA: &str = "tello_msgs/msg/FlightData";

/// The drone's state topic beside a picture topic (`/tello1/image_raw[/compressed]` ->
/// `/tello1/flight_data`).
fn state_topic_of(image_topic: &str) -> String {
    let base = image_topic
        .strip_suffix("/compressed")
        .unwrap_or(image_topic);
    match base.rsplit_once('/') {
        Some((ns, _)) => format!("{ns}/flight_data"),
        None => "flight_data".into(),
    }
}

/// An opened Tello recording: one drone's picture and state topics.
#[derive(Debug, Clone)]
pub struct TelloBag {
    /// The recording as opened.
    pub path: PathBuf,
    storage: Storage,
    /// The drone's picture topic read.
    pub image_topic: String,
    /// Its state topic (`flight_data` beside the pictures).
    pub state_topic: String,
    decoder: ImageDecoder,
    /// The pictures' camera (from their camera_info).
    pub camera: Camera,
    /// Messages on the picture topic.
    pub pictures: u64,
    /// Every state string and its header stamp (s), in recording order.
    pub states: Vec<(f64, String)>,
    /// State messages that did not decode.
    pub unreadable_states: usize,
    /// The other drones' picture topics the recording holds (choose one with `image`).
    pub others: Vec<String>,
}

/// One picture read.
#[derive(Debug, Clone)]
pub struct TelloPicture {
    /// Position among the picture topic's messages (what a [`FrameSpec`] selects by).
    pub index: usize,
    /// Its header stamp (seconds).
    pub stamp_s: f64,
    /// The picture, gray.
    pub image: GrayImage,
}

/// Opens a Tello recording; `image` chooses the drone's picture topic (default: the first with
/// a `flight_data` beside it).
pub fn open(path: &Path, image: Option<&str>) -> Result<TelloBag, BagError> {
    let storage = Storage::open(path)?;
    let bad = |what: String| BagError::Bag {
        path: path.display().to_string(),
        what,
    };
    let candidates: Vec<String> = storage
        .topics
        .iter()
        .filter(|t| t.type_name == IMAGE || t.type_name == COMPRESSED_IMAGE)
        .filter(|t| storage.type_of(&state_topic_of(&t.name)) == Some(FLIGHT_DATA))
        .map(|t| t.name.clone())
        .collect();
    let image_topic = match image {
        Some(t) if candidates.iter().any(|c| c == t) => t.to_string(),
        Some(t) => {
            return Err(bad(format!(
            "{t} is no Tello's picture topic with a flight_data beside it (the recording has {})",
            if candidates.is_empty() {
                "none".into()
            } else {
                candidates.join(", ")
            }
        )))
        }
        None => candidates.first().cloned().ok_or_else(|| {
            bad(format!(
                "no Tello's pictures with its flight_data ({FLIGHT_DATA}) beside them; topics: {}",
                storage
                    .topics
                    .iter()
                    .map(|t| format!("{} ({})", t.name, t.type_name))
                    .collect::<Vec<_>>()
                    .join(", ")
            ))
        })?,
    };
    let state_topic = state_topic_of(&image_topic);
    let info = crate::info_of(&storage, path, &image_topic)?;
    let lens = crate::lens::Rectifier::new(&info, &image_topic, is_rectified(&image_topic))
        .map_err(|e| BagError::Topic {
            path: path.display().to_string(),
            topic: crate::camera_info_topic(&image_topic),
            what: e,
        })?;
    let decoder = ImageDecoder {
        topic: image_topic.clone(),
        compressed: storage.type_of(&image_topic) == Some(COMPRESSED_IMAGE),
        lens: Some(Arc::new(lens.clone())),
        depth_encoding: None,
        size: (info.width, info.height),
    };
    let mut states = Vec::new();
    let mut unreadable_states = 0;
    storage.read(&[state_topic.as_str()], &mut |m| {
        match cdr::flight_data_raw(m.data) {
            Ok((h, raw)) => states.push((h.stamp_s(), raw)),
            Err(_) => unreadable_states += 1,
        }
        Ok(true)
    })?;
    let pictures = storage
        .topics
        .iter()
        .find(|t| t.name == image_topic)
        .map_or(0, |t| t.count);
    let others = candidates
        .into_iter()
        .filter(|c| *c != image_topic)
        .collect();
    Ok(TelloBag {
        path: path.to_path_buf(),
        storage,
        image_topic,
        state_topic,
        decoder,
        camera: lens.camera,
        pictures,
        states,
        unreadable_states,
        others,
    })
}

impl TelloBag {
    /// The chosen pictures in recording order, read and decoded on a thread of its own a few
    /// ahead; a picture that does not decode ends the stream with its error.
    pub fn pictures(
        &self,
        spec: &FrameSpec,
    ) -> impl Iterator<Item = Result<TelloPicture, BagError>> {
        let (tx, rx) = std::sync::mpsc::sync_channel(4);
        let storage = self.storage.clone();
        let decoder = self.decoder.clone();
        let topic = self.image_topic.clone();
        let path = self.path.display().to_string();
        let spec = spec.clone();
        std::thread::spawn(move || {
            let mut index = 0usize;
            let result = storage.read(&[topic.as_str()], &mut |m| {
                let i = index;
                index += 1;
                if !spec.contains(i) {
                    return Ok(true);
                }
                let picture = decoder
                    .stamp_ns(m.data)
                    .and_then(|stamp_ns| {
                        Ok(TelloPicture {
                            index: i,
                            stamp_s: stamp_ns as f64 * 1e-9,
                            image: decoder.gray(m.data)?,
                        })
                    })
                    .map_err(|what| BagError::Topic {
                        path: path.clone(),
                        topic: topic.clone(),
                        what: format!("picture {i}: {what}"),
                    });
                let stop = picture.is_err();
                Ok(tx.send(picture).is_ok() && !stop)
            });
            if let Err(e) = result {
                let _ = tx.send(Err(e));
            }
        });
        rx.into_iter()
    }
}
