//! Recording to MCAP as rosbag2 does: profile `ros2`, one `ros2msg` schema per type, one `cdr`
//! channel per topic (with its offered QoS), each message the exact CDR bytes a DDS peer
//! receives (encapsulation header included). A writer thread does the file I/O, so a slow disk
//! never stalls publication; nothing queued is dropped, and `finish` reports what was written.

use crate::msg::RosMessage;
use crate::schema;
use std::collections::{BTreeMap, HashMap};
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::mpsc;
use std::sync::Mutex;
use std::thread::JoinHandle;

/// Why a recording failed.
#[derive(Debug, thiserror::Error)]
pub enum RecordError {
    /// The file (or its writer thread) could not be created.
    #[error("{path}: {source}")]
    Create {
        /// The recording's path.
        path: String,
        /// The underlying I/O error.
        source: std::io::Error,
    },
    /// The MCAP writer failed (or its thread panicked).
    #[error("{path}: writing MCAP: {what}")]
    Write {
        /// The recording's path.
        path: String,
        /// What went wrong.
        what: String,
    },
    /// A message could not be encoded as CDR.
    #[error("serialising a {type_name} for the recording: {what}")]
    Serialize {
        /// Its ROS type name.
        type_name: String,
        /// What went wrong.
        what: String,
    },
}

/// The CDR little-endian encapsulation header (XCDR1, no options), as on the wire.
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// `M` as the bytes of its DDS payload.
pub fn cdr_payload<M: RosMessage>(m: &M) -> Result<Vec<u8>, RecordError> {
    // Straight after the header, in one buffer: an image is 2 MB. CDR aligns relative to the
    // start of the body, which the serializer counts from zero.
    let mut out = Vec::with_capacity(1024);
    out.extend_from_slice(&CDR_LE);
    cdr_encoding::to_writer::<M, byteorder::LittleEndian, _>(&mut out, m).map_err(|e| {
        RecordError::Serialize {
            type_name: schema::type_name::<M>(),
            what: e.to_string(),
        }
    })?;
    Ok(out)
}

/// A topic's QoS as rosbag2 writes `offered_qos_profiles` (its enum values: reliability 1
/// reliable / 2 best effort; durability 2 volatile; history 1 keep last).
#[derive(Debug, Clone, Copy)]
pub struct QosProfile {
    /// Reliable; false: best effort.
    pub reliable: bool,
    /// History depth (keep last).
    pub depth: u32,
}

impl QosProfile {
    fn yaml(&self) -> String {
        let never = "\n    sec: 2147483647\n    nsec: 4294967295";
        format!(
            "- history: 1\n  depth: {}\n  reliability: {}\n  durability: 2\n  deadline:{never}\n  lifespan:{never}\n  liveliness: 1\n  liveliness_lease_duration:{never}\n  avoid_ros_namespace_conventions: false",
            self.depth,
            if self.reliable { 1 } else { 2 }
        )
    }
}

enum Job {
    Channel {
        key: u16,
        topic: String,
        schema_name: String,
        schema: String,
        qos: QosProfile,
    },
    Message {
        key: u16,
        log_ns: u64,
        publish_ns: u64,
        bytes: Vec<u8>,
    },
}

/// A channel of the recording, for [`Recorder::write`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel(u16);

/// What a finished recording holds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RecordSummary {
    /// Messages written, by topic.
    pub messages: BTreeMap<String, u64>,
    /// Bytes of message payload written (CDR, headers included).
    pub bytes: u64,
}

struct Output {
    summary: RecordSummary,
    error: Option<RecordError>,
}

/// An MCAP recording being written.
pub struct Recorder {
    path: PathBuf,
    tx: Mutex<Option<mpsc::Sender<Job>>>,
    thread: Mutex<Option<JoinHandle<Output>>>,
    keys: Mutex<HashMap<String, u16>>,
}

impl Recorder {
    /// Creates (or truncates) `path` and starts the writer.
    pub fn create(path: &Path) -> Result<Recorder, RecordError> {
        let file = std::fs::File::create(path).map_err(|source| RecordError::Create {
            path: path.display().to_string(),
            source,
        })?;
        let shown = path.display().to_string();
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(concat!("airswarm ", env!("CARGO_PKG_VERSION")))
            .compression(None);
        let writer = options
            .create(BufWriter::with_capacity(1 << 20, file))
            .map_err(|e| RecordError::Write {
                path: shown.clone(),
                what: e.to_string(),
            })?;
        let (tx, rx) = mpsc::channel::<Job>();
        let thread = std::thread::Builder::new()
            .name("mcap".into())
            .spawn(move || write_all(writer, rx, shown))
            .map_err(|source| RecordError::Create {
                path: path.display().to_string(),
                source,
            })?;
        Ok(Recorder {
            path: path.to_path_buf(),
            tx: Mutex::new(Some(tx)),
            thread: Mutex::new(Some(thread)),
            keys: Mutex::new(HashMap::new()),
        })
    }

    /// The file it writes.
    pub fn path(&self) -> &Path {
        &self.path
    }

    fn send(&self, job: Job) {
        if let Ok(g) = self.tx.lock() {
            if let Some(tx) = g.as_ref() {
                let _ = tx.send(job);
            }
        }
    }

    /// The channel for `topic` carrying `M` (created on first use).
    pub fn channel<M: RosMessage>(&self, topic: &str, qos: QosProfile) -> Channel {
        let Ok(mut keys) = self.keys.lock() else {
            return Channel(u16::MAX);
        };
        if let Some(k) = keys.get(topic) {
            return Channel(*k);
        }
        let key = keys.len() as u16;
        keys.insert(topic.to_string(), key);
        self.send(Job::Channel {
            key,
            topic: topic.to_string(),
            schema_name: schema::type_name::<M>(),
            schema: schema::of::<M>(),
            qos,
        });
        Channel(key)
    }

    /// Queues one message; `publish_ns` is its header stamp (or the log time when it has none).
    pub fn write<M: RosMessage>(
        &self,
        channel: Channel,
        m: &M,
        log_ns: u64,
        publish_ns: u64,
    ) -> Result<(), RecordError> {
        let bytes = cdr_payload(m)?;
        self.send(Job::Message {
            key: channel.0,
            log_ns,
            publish_ns,
            bytes,
        });
        Ok(())
    }

    /// Writes what is queued, the summary and the footer; later writes are ignored.
    pub fn finish(&self) -> Result<RecordSummary, RecordError> {
        if let Ok(mut g) = self.tx.lock() {
            g.take();
        }
        let thread = self.thread.lock().ok().and_then(|mut g| g.take());
        let Some(thread) = thread else {
            return Ok(RecordSummary::default());
        };
        let out = thread.join().map_err(|_| RecordError::Write {
            path: self.path.display().to_string(),
            what: "the writer thread panicked".into(),
        })?;
        match out.error {
            Some(e) => Err(e),
            None => Ok(out.summary),
        }
    }
}

impl Drop for Recorder {
    fn drop(&mut self) {
        let _ = self.finish();
    }
}

fn write_all(
    mut writer: mcap::Writer<BufWriter<std::fs::File>>,
    rx: mpsc::Receiver<Job>,
    path: String,
) -> Output {
    let mut out = Output {
        summary: RecordSummary::default(),
        error: None,
    };
    let fail = |what: String| RecordError::Write {
        path: path.clone(),
        what,
    };
    let mut channels: HashMap<u16, (u16, String)> = HashMap::new();
    let mut sequence: HashMap<u16, u32> = HashMap::new();
    while let Ok(job) = rx.recv() {
        if out.error.is_some() {
            continue; // drain, so senders never block; the first error is reported
        }
        let r = match job {
            Job::Channel {
                key,
                topic,
                schema_name,
                schema,
                qos,
            } => writer
                .add_schema(&schema_name, "ros2msg", schema.as_bytes())
                .and_then(|sid| {
                    let meta = BTreeMap::from([("offered_qos_profiles".to_string(), qos.yaml())]);
                    let id = writer.add_channel(sid, &topic, "cdr", &meta)?;
                    channels.insert(key, (id, topic));
                    Ok(())
                }),
            Job::Message {
                key,
                log_ns,
                publish_ns,
                bytes,
            } => match channels.get(&key) {
                None => Ok(()),
                Some((id, topic)) => {
                    let seq = sequence.entry(key).or_default();
                    *seq += 1;
                    let header = mcap::records::MessageHeader {
                        channel_id: *id,
                        sequence: *seq,
                        log_time: log_ns,
                        publish_time: publish_ns,
                    };
                    let r = writer.write_to_known_channel(&header, &bytes);
                    if r.is_ok() {
                        *out.summary.messages.entry(topic.clone()).or_default() += 1;
                        out.summary.bytes += bytes.len() as u64;
                    }
                    r
                }
            },
        };
        if let Err(e) = r {
            out.error = Some(fail(e.to_string()));
        }
    }
    if out.error.is_none() {
        if let Err(e) = writer.finish() {
            out.error = Some(fail(e.to_string()));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg;

    #[test]
    fn writes_a_file_mcap_reads_back_with_schemas_and_counts() {
        let dir = std::env::temp_dir().join(format!("airswarm-record-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.mcap");
        let r = Recorder::create(&path).unwrap();
        let qos = QosProfile {
            reliable: true,
            depth: 10,
        };
        let ch = r.channel::<msg::Twist>("/tello1/cmd_vel", qos);
        assert_eq!(r.channel::<msg::Twist>("/tello1/cmd_vel", qos), ch);
        for k in 0..5 {
            let t = msg::Twist {
                linear: msg::Vector3 {
                    x: k as f64,
                    y: 0.0,
                    z: 0.0,
                },
                ..Default::default()
            };
            r.write(ch, &t, 1_000 + k, 1_000 + k).unwrap();
        }
        let s = r.finish().unwrap();
        assert_eq!(s.messages["/tello1/cmd_vel"], 5);
        let data = std::fs::read(&path).unwrap();
        let mut n = 0;
        for m in mcap::MessageStream::new(&data).unwrap() {
            let m = m.unwrap();
            assert_eq!(m.channel.topic, "/tello1/cmd_vel");
            assert_eq!(m.channel.message_encoding, "cdr");
            let schema = m.channel.schema.as_ref().unwrap();
            assert_eq!(
                (schema.name.as_str(), schema.encoding.as_str()),
                ("geometry_msgs/msg/Twist", "ros2msg")
            );
            assert!(String::from_utf8_lossy(&schema.data).contains("MSG: geometry_msgs/Vector3"));
            assert_eq!(&m.data[..4], &CDR_LE);
            let (t, _) =
                cdr_encoding::from_bytes::<msg::Twist, byteorder::LittleEndian>(&m.data[4..])
                    .unwrap();
            assert_eq!(t.linear.x, n as f64);
            n += 1;
        }
        assert_eq!(n, 5);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn payloads_align_as_dds_payloads_do() {
        // Time (8 bytes), a 6-byte string (4 + 6 + NUL), then doubles aligned to 8 after the body's
        // start.
        let m = msg::PoseStamped {
            header: msg::Header {
                stamp: msg::Time { sec: 7, nanosec: 9 },
                frame_id: "world".into(),
            },
            pose: msg::Pose {
                position: msg::Vector3 {
                    x: 1.5,
                    y: 0.0,
                    z: 0.0,
                },
                ..Default::default()
            },
        };
        let p = cdr_payload(&m).unwrap();
        assert_eq!(&p[..4], &CDR_LE);
        assert_eq!(&p[4 + 8..4 + 12], &6u32.to_le_bytes());
        assert_eq!(
            &p[4 + 24..4 + 32],
            &1.5f64.to_le_bytes(),
            "x at body offset 24 (18 rounded up to 8)"
        );
        let (back, _) =
            cdr_encoding::from_bytes::<msg::PoseStamped, byteorder::LittleEndian>(&p[4..]).unwrap();
        assert_eq!(back, m);
    }

    #[test]
    fn an_unwritable_path_is_an_error_naming_it() {
        let e = Recorder::create(Path::new("/nonexistent-dir/x.mcap"))
            .err()
            .expect("refused");
        assert!(e.to_string().contains("/nonexistent-dir/x.mcap"), "{e}");
    }
}
