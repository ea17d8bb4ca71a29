//! A rosbag2 in MCAP, as `ros2 bag record` writes one from Iron on: a folder holding
//! `NAME_0.mcap` (profile `ros2`, each topic's `.msg` definition as a `ros2msg` schema, CDR
//! messages) and `metadata.yaml` (version 5, which Humble and every later distribution read),
//! the latter written once the MCAP is closed, so that a folder with a metadata.yaml holds a
//! whole recording.

use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::Serialize;

use super::BagError;
use crate::io::ros2::msg::{to_cdr, RosType};

/// The QoS a topic is offered with, as rosbag2 stores it (a YAML list of profiles): reliable,
/// volatile, keep last 10, as the node's command topic; durations 0: the middleware's default.
const OFFERED_QOS: &str = "- history: 1\n  depth: 10\n  reliability: 1\n  durability: 2\n  deadline:\n    sec: 0\n    nsec: 0\n  lifespan:\n    sec: 0\n    nsec: 0\n  liveliness: 1\n  liveliness_lease_duration:\n    sec: 0\n    nsec: 0\n  avoid_ros_namespace_conventions: false\n";

/// A topic added to a [`BagWriter`].
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BagTopic(usize);

struct TopicEntry {
    name: String,
    type_name: String,
    channel: u16,
    count: u64,
}

/// An MCAP rosbag2 being written.
pub struct BagWriter {
    dir: PathBuf,
    file_name: String,
    mcap: Option<mcap::Writer<BufWriter<File>>>,
    topics: Vec<TopicEntry>,
    span_ns: Option<(u64, u64)>,
}

fn fail(path: &Path, why: impl std::fmt::Display) -> BagError {
    BagError::Write { path: path.to_path_buf(), why: why.to_string() }
}

impl BagWriter {
    /// Creates the bag folder `dir` (it must not exist, as with `ros2 bag record -o`: a
    /// recording is never written over) and its MCAP file.
    pub fn create(dir: &Path) -> Result<Self, BagError> {
        if dir.exists() {
            return Err(fail(dir, "is there already; a bag is written into a new folder"));
        }
        let name = dir
            .file_name()
            .and_then(|n| n.to_str())
            .filter(|n| !n.is_empty())
            .ok_or_else(|| fail(dir, "needs a folder name"))?
            .to_string();
        std::fs::create_dir_all(dir).map_err(|e| fail(dir, e))?;
        let file_name = format!("{name}_0.mcap");
        let path = dir.join(&file_name);
        let file = File::create(&path).map_err(|e| fail(&path, e))?;
        let options = mcap::WriteOptions::new()
            .profile("ros2")
            .library(format!("vservo {}", env!("CARGO_PKG_VERSION")))
            .compression(None);
        let mcap = options.create(BufWriter::with_capacity(1 << 20, file)).map_err(|e| fail(&path, e))?;
        Ok(Self { dir: dir.to_path_buf(), file_name, mcap: Some(mcap), topics: Vec::new(), span_ns: None })
    }

    fn path(&self) -> PathBuf {
        self.dir.join(&self.file_name)
    }

    /// Adds a topic of type `T`.
    pub fn topic<T: RosType>(&mut self, name: &str) -> Result<BagTopic, BagError> {
        let path = self.path();
        let w = self.mcap.as_mut().ok_or_else(|| fail(&path, "already finished"))?;
        let type_name = T::type_name();
        let schema = w.add_schema(&type_name, "ros2msg", T::DEFINITION.as_bytes()).map_err(|e| fail(&path, e))?;
        let metadata = BTreeMap::from([("offered_qos_profiles".to_string(), OFFERED_QOS.to_string())]);
        let channel = w.add_channel(schema, name, "cdr", &metadata).map_err(|e| fail(&path, e))?;
        self.topics.push(TopicEntry { name: name.to_string(), type_name, channel, count: 0 });
        Ok(BagTopic(self.topics.len() - 1))
    }

    /// Writes one message, logged at `log_time_ns` (nanoseconds since the epoch).
    pub fn write<T: Serialize>(&mut self, topic: BagTopic, log_time_ns: u64, msg: &T) -> Result<(), BagError> {
        let path = self.path();
        let w = self.mcap.as_mut().ok_or_else(|| fail(&path, "already finished"))?;
        let t = &mut self.topics[topic.0];
        let header = mcap::records::MessageHeader {
            channel_id: t.channel,
            sequence: t.count as u32,
            log_time: log_time_ns,
            publish_time: log_time_ns,
        };
        w.write_to_known_channel(&header, &to_cdr(msg)).map_err(|e| fail(&path, e))?;
        t.count += 1;
        self.span_ns = Some(match self.span_ns {
            None => (log_time_ns, log_time_ns),
            Some((a, b)) => (a.min(log_time_ns), b.max(log_time_ns)),
        });
        Ok(())
    }

    /// Messages written so far.
    pub fn count(&self) -> u64 {
        self.topics.iter().map(|t| t.count).sum()
    }

    /// Closes the MCAP (its summary and footer) and writes `metadata.yaml` beside it.
    pub fn finish(mut self) -> Result<PathBuf, BagError> {
        let path = self.path();
        let mut w = self.mcap.take().ok_or_else(|| fail(&path, "already finished"))?;
        w.finish().map_err(|e| fail(&path, e))?;
        let mut file = w.into_inner();
        file.flush().map_err(|e| fail(&path, e))?;
        file.get_ref().sync_all().map_err(|e| fail(&path, e))?;
        drop(file);
        let (start, end) = self.span_ns.unwrap_or((0, 0));
        let count = self.count();
        let span = |n| Duration { nanoseconds: n };
        let info = MetadataFile {
            rosbag2_bagfile_information: Information {
                version: 5,
                storage_identifier: "mcap",
                duration: span(end - start),
                starting_time: Start { nanoseconds_since_epoch: start },
                message_count: count,
                topics_with_message_count: self
                    .topics
                    .iter()
                    .map(|t| TopicCount {
                        topic_metadata: TopicMetadata {
                            name: t.name.clone(),
                            type_name: t.type_name.clone(),
                            serialization_format: "cdr",
                            offered_qos_profiles: OFFERED_QOS,
                        },
                        message_count: t.count,
                    })
                    .collect(),
                compression_format: "",
                compression_mode: "",
                relative_file_paths: vec![self.file_name.clone()],
                files: vec![FileEntry {
                    path: self.file_name.clone(),
                    starting_time: Start { nanoseconds_since_epoch: start },
                    duration: span(end - start),
                    message_count: count,
                }],
            },
        };
        let yaml = serde_yaml_ng::to_string(&info).map_err(|e| fail(&self.dir, e))?;
        let meta = self.dir.join("metadata.yaml");
        let partial = self.dir.join(".metadata.yaml.partial");
        std::fs::write(&partial, yaml).and_then(|_| std::fs::rename(&partial, &meta)).map_err(|e| fail(&meta, e))?;
        Ok(self.dir.clone())
    }
}

#[derive(Serialize)]
struct MetadataFile {
    rosbag2_bagfile_information: Information,
}

#[derive(Serialize)]
struct Information {
    version: u32,
    storage_identifier: &'static str,
    duration: Duration,
    starting_time: Start,
    message_count: u64,
    topics_with_message_count: Vec<TopicCount>,
    compression_format: &'static str,
    compression_mode: &'static str,
    relative_file_paths: Vec<String>,
    files: Vec<FileEntry>,
}

#[derive(Serialize)]
struct Duration {
    nanoseconds: u64,
}

#[derive(Serialize)]
struct Start {
    nanoseconds_since_epoch: u64,
}

#[derive(Serialize)]
struct TopicCount {
    topic_metadata: TopicMetadata,
    message_count: u64,
}

#[derive(Serialize)]
struct TopicMetadata {
    name: String,
    #[serde(rename = "type")]
    type_name: String,
    serialization_format: &'static str,
    offered_qos_profiles: &'static str,
}

#[derive(Serialize)]
struct FileEntry {
    path: String,
    starting_time: Start,
    duration: Duration,
    message_count: u64,
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::bag::{Bag, Storage};
    use crate::io::ros2::msg::{from_cdr, Header, StringMsg, Time, TwistStamped};

    #[test]
    fn a_bag_written_reads_back_through_the_reader_with_its_topics_and_order() {
        let dir = std::env::temp_dir().join(format!("vservo-bagw-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let out = dir.join("run");
        let mut w = BagWriter::create(&out).unwrap();
        let tw = w.topic::<TwistStamped>("/servo_node/delta_twist_cmds").unwrap();
        let rec = w.topic::<StringMsg>("/vservo/record").unwrap();
        for k in 0..5u64 {
            let t = TwistStamped {
                header: Header { stamp: Time { sec: 100, nanosec: k as u32 }, frame_id: "cam".into() },
                ..Default::default()
            };
            w.write(tw, 1_000 + k, &t).unwrap();
            w.write(rec, 1_000 + k, &StringMsg { data: format!("{{\"frame\":{k}}}") }).unwrap();
        }
        assert!(BagWriter::create(&out).is_err(), "an existing folder is never written over");
        w.finish().unwrap();
        let bag = Bag::open(&out).unwrap();
        assert_eq!(bag.storage, Storage::Mcap);
        assert_eq!(bag.topics.len(), 2);
        assert_eq!(bag.topic("/vservo/record").unwrap().count, Some(5));
        let got: Vec<u32> = bag
            .messages("/servo_node/delta_twist_cmds")
            .map(|m| from_cdr::<TwistStamped>(&m.unwrap().data).unwrap().header.stamp.nanosec)
            .collect();
        assert_eq!(got, vec![0, 1, 2, 3, 4]);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
