//! rosbag2's two storage plugins read as one stream of messages: MCAP files (read as a stream,
//! never whole into memory; zstd and lz4 chunks) and sqlite3 `.db3` files (`topics` and
//! `messages` tables), and the bag folder whose `metadata.yaml` lists them.

use crate::BagError;
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader};
use std::collections::HashMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// A topic as the bag records it.
#[derive(Debug, Clone, PartialEq)]
pub struct TopicInfo {
    /// The topic name.
    pub name: String,
    /// `sensor_msgs/msg/Image`.
    pub type_name: String,
    /// Messages recorded on it.
    pub count: u64,
}

/// One recorded message.
pub struct StoredMessage<'a> {
    /// The topic it was recorded on.
    pub topic: &'a str,
    /// When the recorder received it (ns since the epoch).
    pub log_time_ns: u64,
    /// The serialized message (CDR).
    pub data: &'a [u8],
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Plugin {
    Mcap,
    Sqlite,
}

#[derive(Debug, Clone)]
struct StorageFile {
    path: PathBuf,
    plugin: Plugin,
}

/// A message kept while the bag was opened (see [`keeps`]).
#[derive(Debug, Clone)]
pub struct Kept {
    /// The topic it was recorded on.
    pub topic: String,
    /// When the recorder received it (ns since the epoch).
    pub log_time_ns: u64,
    /// The serialized message (CDR).
    pub data: Vec<u8>,
}

/// What opening keeps, so that choosing topics needs no second pass: every `/tf_static` and
/// IMU message (small), each topic's first camera_info, and each picture topic's first message
/// (to tell its encoding and size).
pub fn keeps(type_name: &str, topic: &str, seen_before: u64) -> bool {
    match type_name {
        "tf2_msgs/msg/TFMessage" => topic == "/tf_static",
        "sensor_msgs/msg/Imu" => true,
        "sensor_msgs/msg/CameraInfo"
        | "sensor_msgs/msg/Image"
        | "sensor_msgs/msg/CompressedImage" => seen_before == 0,
        _ => false,
    }
}

/// The files of a bag, in recording order, its topics and the messages [`keeps`] keeps.
#[derive(Debug, Clone)]
pub struct Storage {
    files: Vec<StorageFile>,
    /// Every topic of the bag, sorted by name.
    pub topics: Vec<TopicInfo>,
    /// The messages [`keeps`] keeps, in reading order.
    pub kept: Vec<Kept>,
}

fn bad(path: &Path, what: impl std::fmt::Display) -> BagError {
    BagError::Bag {
        path: path.display().to_string(),
        what: what.to_string(),
    }
}

fn plugin_of(path: &Path) -> Option<Plugin> {
    match path.extension()?.to_str()? {
        "mcap" => Some(Plugin::Mcap),
        "db3" => Some(Plugin::Sqlite),
        _ => None,
    }
}

#[derive(serde::Deserialize)]
struct Metadata {
    rosbag2_bagfile_information: Information,
}

#[derive(serde::Deserialize)]
struct Information {
    #[serde(default)]
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    compression_format: String,
}

fn files_of(path: &Path) -> Result<Vec<StorageFile>, BagError> {
    if path.is_file() {
        let plugin = plugin_of(path).ok_or_else(|| {
            bad(
                path,
                "not a bag: give a rosbag2 folder, an .mcap or a .db3 file",
            )
        })?;
        return Ok(vec![StorageFile {
            path: path.to_path_buf(),
            plugin,
        }]);
    }
    if !path.is_dir() {
        return Err(bad(path, "no such file or folder"));
    }
    let meta = path.join("metadata.yaml");
    let listed: Vec<PathBuf> = if meta.is_file() {
        let text = std::fs::read_to_string(&meta).map_err(|e| bad(&meta, e))?;
        let m: Metadata = serde_yaml::from_str(&text).map_err(|e| bad(&meta, e))?;
        let info = m.rosbag2_bagfile_information;
        if !info.compression_format.is_empty() {
            return Err(bad(
                &meta,
                format!(
                    "the bag's files are {}-compressed as a whole: `ros2 bag convert` it to an uncompressed bag (MCAP's own chunk compression is read)",
                    info.compression_format
                ),
            ));
        }
        if !matches!(info.storage_identifier.as_str(), "mcap" | "sqlite3" | "") {
            return Err(bad(
                &meta,
                format!(
                    "storage {:?}: only mcap and sqlite3 are read",
                    info.storage_identifier
                ),
            ));
        }
        info.relative_file_paths
            .iter()
            .map(|f| path.join(f))
            .collect()
    } else {
        // A folder a recorder left without its metadata (killed): its files in name order.
        let mut found: Vec<PathBuf> = std::fs::read_dir(path)
            .map_err(|e| bad(path, e))?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| plugin_of(p).is_some())
            .collect();
        found.sort();
        found
    };
    if listed.is_empty() {
        return Err(bad(path, "the bag folder holds no .mcap or .db3 file"));
    }
    listed
        .into_iter()
        .map(|p| {
            let plugin = plugin_of(&p).ok_or_else(|| bad(&p, "not an .mcap or .db3 file"))?;
            if !p.is_file() {
                return Err(bad(&p, "listed in metadata.yaml but missing"));
            }
            Ok(StorageFile { path: p, plugin })
        })
        .collect()
}

impl Storage {
    /// Opens a bag folder or a single file and counts its topics' messages.
    pub fn open(path: &Path) -> Result<Storage, BagError> {
        let files = files_of(path)?;
        let mut topics: Vec<TopicInfo> = Vec::new();
        let mut kept = Vec::new();
        for f in &files {
            let found = match f.plugin {
                Plugin::Mcap => mcap_topics(&f.path, &topics, &mut kept)?,
                Plugin::Sqlite => sqlite_topics(&f.path, &topics, &mut kept)?,
            };
            for t in found {
                match topics.iter_mut().find(|k| k.name == t.name) {
                    Some(k) if k.type_name != t.type_name => {
                        return Err(bad(
                            &f.path,
                            format!(
                                "topic {} changes type from {} to {}",
                                t.name, k.type_name, t.type_name
                            ),
                        ))
                    }
                    Some(k) => k.count += t.count,
                    None => topics.push(t),
                }
            }
        }
        topics.sort_by(|a, b| a.name.cmp(&b.name));
        Ok(Storage {
            files,
            topics,
            kept,
        })
    }

    /// The message type of `topic`, if the bag has it.
    pub fn type_of(&self, topic: &str) -> Option<&str> {
        self.topics
            .iter()
            .find(|t| t.name == topic)
            .map(|t| t.type_name.as_str())
    }

    /// Every message of `topics`, file by file in recording order (within a file: MCAP's
    /// order, which rosbag2 writes in arrival order; sqlite by timestamp). `each` may stop the
    /// read early by returning `Ok(false)`.
    pub fn read(
        &self,
        topics: &[&str],
        each: &mut dyn FnMut(StoredMessage<'_>) -> Result<bool, BagError>,
    ) -> Result<(), BagError> {
        for f in &self.files {
            let go_on = match f.plugin {
                Plugin::Mcap => mcap_read(&f.path, topics, each)?,
                Plugin::Sqlite => sqlite_read(&f.path, topics, each)?,
            };
            if !go_on {
                break;
            }
        }
        Ok(())
    }
}

/// Walks an MCAP file's records as they come, chunks decompressed; `each` hears the channels
/// (`Some`) and messages, and returns false to stop.
fn mcap_walk(
    path: &Path,
    each: &mut dyn FnMut(mcap::records::Record<'_>) -> Result<bool, BagError>,
) -> Result<bool, BagError> {
    let mut file = std::fs::File::open(path).map_err(|e| bad(path, e))?;
    let mut reader = LinearReader::new();
    let corrupt = |e: mcap::McapError| bad(path, format!("truncated or corrupt MCAP: {e}"));
    while let Some(event) = reader.next_event() {
        match event.map_err(corrupt)? {
            LinearReadEvent::ReadRequest(need) => {
                let n = file.read(reader.insert(need)).map_err(|e| bad(path, e))?;
                reader.notify_read(n);
            }
            LinearReadEvent::Record { opcode, data } => {
                let record = mcap::parse_record(opcode, data).map_err(corrupt)?;
                if !each(record)? {
                    return Ok(false);
                }
            }
        }
    }
    Ok(true)
}

/// How many messages of `topic` earlier files held.
fn earlier(before: &[TopicInfo], topic: &str) -> u64 {
    before
        .iter()
        .find(|t| t.name == topic)
        .map_or(0, |t| t.count)
}

fn mcap_topics(
    path: &Path,
    before: &[TopicInfo],
    kept: &mut Vec<Kept>,
) -> Result<Vec<TopicInfo>, BagError> {
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, TopicInfo> = HashMap::new();
    let mut orphans = 0u64;
    mcap_walk(path, &mut |record| {
        use mcap::records::Record;
        match record {
            Record::Schema { header, .. } => {
                schemas.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                if c.message_encoding != "cdr" {
                    return Err(bad(
                        path,
                        format!(
                            "topic {} is {}-encoded, not CDR as ROS 2 records",
                            c.topic, c.message_encoding
                        ),
                    ));
                }
                let type_name = schemas.get(&c.schema_id).cloned().unwrap_or_default();
                channels.entry(c.id).or_insert(TopicInfo {
                    name: c.topic,
                    type_name,
                    count: 0,
                });
            }
            Record::Message { header, data } => match channels.get_mut(&header.channel_id) {
                Some(t) => {
                    if keeps(&t.type_name, &t.name, t.count + earlier(before, &t.name)) {
                        kept.push(Kept {
                            topic: t.name.clone(),
                            log_time_ns: header.log_time,
                            data: data.into_owned(),
                        });
                    }
                    t.count += 1;
                }
                None => orphans += 1,
            },
            _ => {}
        }
        Ok(true)
    })?;
    if orphans > 0 {
        return Err(bad(
            path,
            format!("{orphans} messages on channels the file never declares"),
        ));
    }
    Ok(channels.into_values().collect())
}

fn mcap_read(
    path: &Path,
    topics: &[&str],
    each: &mut dyn FnMut(StoredMessage<'_>) -> Result<bool, BagError>,
) -> Result<bool, BagError> {
    let mut wanted: HashMap<u16, String> = HashMap::new();
    mcap_walk(path, &mut |record| {
        use mcap::records::Record;
        match record {
            Record::Channel(c) if topics.contains(&c.topic.as_str()) => {
                wanted.insert(c.id, c.topic);
            }
            Record::Message { header, data } => {
                if let Some(topic) = wanted.get(&header.channel_id) {
                    return each(StoredMessage {
                        topic,
                        log_time_ns: header.log_time,
                        data: &data,
                    });
                }
            }
            _ => {}
        }
        Ok(true)
    })
}

fn sqlite_open(path: &Path) -> Result<rusqlite::Connection, BagError> {
    rusqlite::Connection::open_with_flags(path, rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY)
        .map_err(|e| bad(path, format!("not an sqlite3 bag: {e}")))
}

fn sqlite_error(path: &Path) -> impl Fn(rusqlite::Error) -> BagError + '_ {
    move |e| bad(path, format!("not a rosbag2 sqlite3 file: {e}"))
}

fn sqlite_topics(
    path: &Path,
    before: &[TopicInfo],
    kept: &mut Vec<Kept>,
) -> Result<Vec<TopicInfo>, BagError> {
    let db = sqlite_open(path)?;
    let e = sqlite_error(path);
    let mut q = db
        .prepare(
            "SELECT t.id, t.name, t.type, t.serialization_format, \
             (SELECT COUNT(*) FROM messages m WHERE m.topic_id = t.id) FROM topics t",
        )
        .map_err(&e)?;
    let rows = q
        .query_map([], |r| {
            Ok((
                r.get::<_, i64>(0)?,
                r.get::<_, String>(1)?,
                r.get::<_, String>(2)?,
                r.get::<_, String>(3)?,
                r.get::<_, i64>(4)?,
            ))
        })
        .map_err(&e)?;
    let mut out = Vec::new();
    let mut ids = Vec::new();
    for row in rows {
        let (id, name, type_name, format, count) = row.map_err(&e)?;
        if format != "cdr" {
            return Err(bad(
                path,
                format!("topic {name} is {format}-encoded, not CDR"),
            ));
        }
        ids.push((id, name.clone(), type_name.clone()));
        out.push(TopicInfo {
            name,
            type_name,
            count: count.max(0) as u64,
        });
    }
    for (id, name, type_name) in ids {
        let first_only = !keeps(&type_name, &name, 1);
        if !keeps(&type_name, &name, earlier(before, &name)) {
            continue;
        }
        let mut q = db
            .prepare(&format!(
                "SELECT timestamp, data FROM messages WHERE topic_id = ?1 ORDER BY timestamp, id{}",
                if first_only { " LIMIT 1" } else { "" }
            ))
            .map_err(&e)?;
        let rows = q
            .query_map([id], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, Vec<u8>>(1)?)))
            .map_err(&e)?;
        for row in rows {
            let (stamp, data) = row.map_err(&e)?;
            kept.push(Kept {
                topic: name.clone(),
                log_time_ns: stamp.max(0) as u64,
                data,
            });
        }
    }
    Ok(out)
}

fn sqlite_read(
    path: &Path,
    topics: &[&str],
    each: &mut dyn FnMut(StoredMessage<'_>) -> Result<bool, BagError>,
) -> Result<bool, BagError> {
    let db = sqlite_open(path)?;
    let e = sqlite_error(path);
    let mut ids: HashMap<i64, String> = HashMap::new();
    {
        let mut q = db.prepare("SELECT id, name FROM topics").map_err(&e)?;
        let rows = q
            .query_map([], |r| Ok((r.get::<_, i64>(0)?, r.get::<_, String>(1)?)))
            .map_err(&e)?;
        for row in rows {
            let (id, name) = row.map_err(&e)?;
            if topics.contains(&name.as_str()) {
                ids.insert(id, name);
            }
        }
    }
    if ids.is_empty() {
        return Ok(true);
    }
    let list: Vec<String> = ids.keys().map(|k| k.to_string()).collect();
    let mut q = db
        .prepare(&format!(
            "SELECT topic_id, timestamp, data FROM messages WHERE topic_id IN ({}) ORDER BY timestamp, id",
            list.join(",")
        ))
        .map_err(&e)?;
    let mut rows = q.query([]).map_err(&e)?;
    while let Some(row) = rows.next().map_err(&e)? {
        let id: i64 = row.get(0).map_err(&e)?;
        let stamp: i64 = row.get(1).map_err(&e)?;
        let data = row
            .get_ref(2)
            .map_err(&e)?
            .as_blob()
            .map_err(|x| e(x.into()))?;
        let topic = ids.get(&id).map(String::as_str).unwrap_or_default();
        if !each(StoredMessage {
            topic,
            log_time_ns: stamp.max(0) as u64,
            data,
        })? {
            return Ok(false);
        }
    }
    Ok(true)
}
