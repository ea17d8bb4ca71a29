//! rosbag2 recordings, the way ROS 2 labs keep camera data: a bag folder (`metadata.yaml`
//! beside one or several `.mcap` or `.db3` files, in the order the yaml lists them), or a
//! single `.mcap` or `.db3` file. Read: [`Bag`] (its topics, a topic's messages in order),
//! [`BagSource`] (an image topic as a frame source); written: [`BagWriter`] (MCAP, with its
//! `metadata.yaml`). Messages are CDR with the serde types of `io::ros2::msg`, the very ones
//! the live node sends and receives.
//!
//! Storage through maintained crates: `mcap` (the MCAP format's own Rust library, streaming
//! with its sans-io reader, chunk CRCs checked) and `rusqlite` (sqlite3, Humble's default);
//! `metadata.yaml` through `serde_yaml_ng`.

use std::path::{Path, PathBuf};

mod mcap_file;
mod metadata;
mod source;
mod sqlite;
mod writer;

pub use source::{camera_info_topic_of, BagSource, ImageKind};
pub use writer::{BagTopic, BagWriter};

/// A bag's storage plugin, as `metadata.yaml`'s `storage_identifier` names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Storage {
    Mcap,
    Sqlite3,
}

impl Storage {
    pub fn name(self) -> &'static str {
        match self {
            Storage::Mcap => "mcap",
            Storage::Sqlite3 => "sqlite3",
        }
    }
    fn of_file(p: &Path) -> Option<Self> {
        match p.extension()?.to_str()? {
            "mcap" => Some(Storage::Mcap),
            "db3" => Some(Storage::Sqlite3),
            _ => None,
        }
    }
}

/// What reading or writing a bag can fail on, each a one-line reason.
#[derive(Debug, thiserror::Error)]
pub enum BagError {
    #[error("{0}: no such file or folder")]
    Missing(PathBuf),
    #[error("{path}: not a rosbag2 recording: {why}")]
    NotABag { path: PathBuf, why: String },
    #[error("{path}: {why}")]
    Metadata { path: PathBuf, why: String },
    /// A storage file that cannot be read: truncated, a corrupt chunk, not sqlite.
    #[error("{path}: {why}")]
    Storage { path: PathBuf, why: String },
    #[error("{bag}: no image topic (sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage); its topics: {topics}")]
    NoImageTopic { bag: PathBuf, topics: String },
    #[error("{bag}: {count} image topics, pick one with --bag-topic: {topics}")]
    SeveralImageTopics { bag: PathBuf, count: usize, topics: String },
    #[error("{bag}: no topic {topic}; its topics: {topics}")]
    NoSuchTopic { bag: PathBuf, topic: String, topics: String },
    #[error(
        "{bag}: topic {topic} is {type_name}, not an image (sensor_msgs/msg/Image or sensor_msgs/msg/CompressedImage)"
    )]
    NotAnImageTopic { bag: PathBuf, topic: String, type_name: String },
    #[error("{bag}: topic {topic} holds no messages")]
    EmptyTopic { bag: PathBuf, topic: String },
    /// The topic's messages cannot be used (the first one's encoding, CDR that does not decode).
    #[error("{bag}: {topic}: {why}")]
    Unreadable { bag: PathBuf, topic: String, why: String },
    #[error("{path}: {why}")]
    Write { path: PathBuf, why: String },
}

/// One topic of a bag.
#[derive(Clone, Debug, PartialEq)]
pub struct TopicInfo {
    pub name: String,
    /// "pkg/msg/Name".
    pub type_name: String,
    /// Messages on it, where the bag says (its metadata or its MCAP statistics).
    pub count: Option<u64>,
}

/// One stored message: the time the recorder logged it and its CDR bytes.
#[derive(Clone, Debug)]
pub struct BagMessage {
    pub log_time_ns: u64,
    pub data: Vec<u8>,
}

/// An opened recording.
#[derive(Clone, Debug)]
pub struct Bag {
    pub path: PathBuf,
    pub storage: Storage,
    /// The storage files, in order.
    pub files: Vec<PathBuf>,
    pub topics: Vec<TopicInfo>,
}

/// Whether `path` is meant as a bag (so that a broken one is said as a bag, not as a folder
/// with no images): a folder with `metadata.yaml` or with `.mcap`/`.db3` files, or such a file.
pub fn looks_like_bag(path: &Path) -> bool {
    if path.is_file() {
        return Storage::of_file(path).is_some();
    }
    if path.join("metadata.yaml").is_file() {
        return true;
    }
    std::fs::read_dir(path)
        .map(|rd| rd.filter_map(|e| e.ok()).any(|e| Storage::of_file(&e.path()).is_some()))
        .unwrap_or(false)
}

/// "pkg/msg/Name" for "pkg/Name" too (how some tools write a type).
fn normal_type(t: &str) -> String {
    match t.split('/').collect::<Vec<_>>()[..] {
        [pkg, name] => format!("{pkg}/msg/{name}"),
        _ => t.to_string(),
    }
}

impl Bag {
    /// Opens a bag folder or a single storage file: its files found and checked (an MCAP's
    /// footer and summary read), its topics listed.
    pub fn open(path: &Path) -> Result<Self, BagError> {
        if !path.exists() {
            return Err(BagError::Missing(path.to_path_buf()));
        }
        let (storage, files, counts) = if path.is_file() {
            let storage = Storage::of_file(path).ok_or_else(|| BagError::NotABag {
                path: path.to_path_buf(),
                why: "a bag is a folder with metadata.yaml, or one .mcap or .db3 file".into(),
            })?;
            (storage, vec![path.to_path_buf()], Vec::new())
        } else {
            let m = metadata::read(path)?;
            (m.storage, m.files, m.counts)
        };
        let mut topics: Vec<TopicInfo> = Vec::new();
        for f in &files {
            let found = match storage {
                Storage::Mcap => mcap_file::topics(f)?,
                Storage::Sqlite3 => sqlite::topics(f)?,
            };
            for t in found {
                match topics.iter_mut().find(|k| k.name == t.name) {
                    Some(k) => {
                        k.count = match (k.count, t.count) {
                            (Some(a), Some(b)) => Some(a + b),
                            _ => None,
                        }
                    }
                    None => topics.push(t),
                }
            }
        }
        for t in &mut topics {
            t.type_name = normal_type(&t.type_name);
            if let Some((_, n)) = counts.iter().find(|(name, _)| *name == t.name) {
                t.count = Some(*n);
            }
        }
        Ok(Self { path: path.to_path_buf(), storage, files, topics })
    }

    /// The topics as "name (type)", for messages.
    pub fn topic_list(&self) -> String {
        if self.topics.is_empty() {
            return "none".into();
        }
        self.topics.iter().map(|t| format!("{} ({})", t.name, t.type_name)).collect::<Vec<_>>().join(", ")
    }

    pub fn topic(&self, name: &str) -> Option<&TopicInfo> {
        let want = if name.starts_with('/') { name.to_string() } else { format!("/{name}") };
        self.topics.iter().find(|t| t.name == want || t.name == name)
    }

    /// The image topic to read: `want`, or the only one of an image type.
    pub fn image_topic(&self, want: Option<&str>) -> Result<(&TopicInfo, ImageKind), BagError> {
        let bag = self.path.clone();
        if let Some(w) = want {
            let t = self.topic(w).ok_or_else(|| BagError::NoSuchTopic {
                bag: bag.clone(),
                topic: w.to_string(),
                topics: self.topic_list(),
            })?;
            let kind = ImageKind::of_type(&t.type_name).ok_or_else(|| BagError::NotAnImageTopic {
                bag,
                topic: t.name.clone(),
                type_name: t.type_name.clone(),
            })?;
            return Ok((t, kind));
        }
        let images: Vec<(&TopicInfo, ImageKind)> =
            self.topics.iter().filter_map(|t| ImageKind::of_type(&t.type_name).map(|k| (t, k))).collect();
        match images.len() {
            0 => Err(BagError::NoImageTopic { bag, topics: self.topic_list() }),
            1 => Ok(images[0]),
            n => Err(BagError::SeveralImageTopics {
                bag,
                count: n,
                topics: images.iter().map(|(t, _)| t.name.as_str()).collect::<Vec<_>>().join(", "),
            }),
        }
    }

    /// A topic's messages in the bag's order (file by file, each in its own order: log time).
    pub fn messages(&self, topic: &str) -> Messages {
        let name = self.topic(topic).map_or(topic.to_string(), |t| t.name.clone());
        Messages { files: self.files.clone().into(), storage: self.storage, topic: name, current: None }
    }
}

/// The messages of one topic over a bag's files.
pub struct Messages {
    files: std::collections::VecDeque<PathBuf>,
    storage: Storage,
    topic: String,
    current: Option<Box<dyn Iterator<Item = Result<BagMessage, BagError>> + Send>>,
}

impl Iterator for Messages {
    type Item = Result<BagMessage, BagError>;
    fn next(&mut self) -> Option<Self::Item> {
        loop {
            if let Some(it) = &mut self.current {
                match it.next() {
                    Some(Err(e)) => {
                        // A broken file ends the topic: nothing after it is read.
                        self.files.clear();
                        self.current = None;
                        return Some(Err(e));
                    }
                    Some(m) => return Some(m),
                    None => self.current = None,
                }
            }
            let f = self.files.pop_front()?;
            let opened: Result<Box<dyn Iterator<Item = _> + Send>, BagError> = match self.storage {
                Storage::Mcap => mcap_file::McapMessages::open(&f, &self.topic).map(|m| Box::new(m) as _),
                Storage::Sqlite3 => sqlite::SqliteMessages::open(&f, &self.topic).map(|m| Box::new(m) as _),
            };
            match opened {
                Ok(it) => self.current = Some(it),
                Err(e) => {
                    self.files.clear();
                    return Some(Err(e));
                }
            }
        }
    }
}
