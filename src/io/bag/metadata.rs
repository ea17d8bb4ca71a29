//! A bag folder's `metadata.yaml` (rosbag2's `rosbag2_bagfile_information`): which storage,
//! which files in which order, how many messages each topic has. Read with serde; the fields
//! vservo does not need (durations, QoS profiles, type hashes) are passed over, so every
//! version rosbag2 has written so far reads.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::{BagError, Storage};

#[derive(Deserialize)]
struct File {
    rosbag2_bagfile_information: Information,
}

#[derive(Deserialize)]
struct Information {
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    topics_with_message_count: Vec<TopicCount>,
    #[serde(default)]
    compression_format: String,
    #[serde(default)]
    compression_mode: String,
}

#[derive(Deserialize)]
struct TopicCount {
    topic_metadata: TopicMetadata,
    message_count: u64,
}

#[derive(Deserialize)]
struct TopicMetadata {
    name: String,
}

/// What a folder's metadata says.
pub(super) struct Metadata {
    pub storage: Storage,
    pub files: Vec<PathBuf>,
    /// Messages per topic.
    pub counts: Vec<(String, u64)>,
}

pub(super) fn read(dir: &Path) -> Result<Metadata, BagError> {
    let path = dir.join("metadata.yaml");
    if !path.is_file() {
        let storage_files: Vec<String> = std::fs::read_dir(dir)
            .map(|rd| {
                rd.filter_map(|e| e.ok())
                    .filter(|e| Storage::of_file(&e.path()).is_some())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        let why = match storage_files.first() {
            Some(f) => format!(
                "it holds {f} but no metadata.yaml, which says the files' order (pass one .mcap or .db3 file to read it alone, or `ros2 bag reindex` the folder)"
            ),
            None => "no metadata.yaml".to_string(),
        };
        return Err(BagError::NotABag { path: dir.to_path_buf(), why });
    }
    let bad = |why: String| BagError::Metadata { path: path.clone(), why };
    let text = std::fs::read_to_string(&path).map_err(|e| bad(e.to_string()))?;
    let file: File = serde_yaml_ng::from_str(&text)
        .map_err(|e| bad(format!("not rosbag2 metadata ({})", e.to_string().lines().next().unwrap_or_default())))?;
    let info = file.rosbag2_bagfile_information;
    let storage = match info.storage_identifier.as_str() {
        "mcap" => Storage::Mcap,
        "sqlite3" => Storage::Sqlite3,
        other => return Err(bad(format!("storage {other:?} is not one vservo reads (mcap, sqlite3)"))),
    };
    let mode = info.compression_mode.to_ascii_uppercase();
    if !(info.compression_format.is_empty() || mode.is_empty() || mode == "NONE") {
        return Err(bad(format!(
            "compressed with {} per {} (rosbag2's own compression): decompress it first (`ros2 bag convert`); MCAP's chunk compression is read as it is",
            info.compression_format,
            mode.to_lowercase()
        )));
    }
    if info.relative_file_paths.is_empty() {
        return Err(bad("relative_file_paths lists no storage file".into()));
    }
    let mut files = Vec::new();
    for rel in &info.relative_file_paths {
        // Older rosbag2 wrote the paths with the bag folder's name in front.
        let here = dir.join(rel);
        let beside = dir.parent().map(|p| p.join(rel));
        let found = if here.is_file() { Some(here) } else { beside.filter(|p| p.is_file()) };
        let f = found.ok_or_else(|| bad(format!("lists {rel}, which is not there")))?;
        if Storage::of_file(&f) != Some(storage) {
            return Err(bad(format!("lists {rel}, which is not a {} file", storage.name())));
        }
        files.push(f);
    }
    let counts = info.topics_with_message_count.into_iter().map(|t| (t.topic_metadata.name, t.message_count)).collect();
    Ok(Metadata { storage, files, counts })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bag(name: &str, yaml: &str, files: &[&str]) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("vservo-meta-{}-{name}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("metadata.yaml"), yaml).unwrap();
        for f in files {
            std::fs::write(dir.join(f), b"").unwrap();
        }
        dir
    }

    const HUMBLE: &str = "rosbag2_bagfile_information:
  version: 5
  storage_identifier: sqlite3
  duration:
    nanoseconds: 2000000000
  starting_time:
    nanoseconds_since_epoch: 1700000000000000000
  message_count: 4
  topics_with_message_count:
    - topic_metadata:
        name: /camera/image_raw
        type: sensor_msgs/msg/Image
        serialization_format: cdr
        offered_qos_profiles: \"- history: 3\\n  depth: 0\\n\"
      message_count: 3
    - topic_metadata:
        name: /chatter
        type: std_msgs/msg/String
        serialization_format: cdr
        offered_qos_profiles: ''
      message_count: 1
  compression_format: ''
  compression_mode: ''
  relative_file_paths:
    - run_0.db3
    - run_1.db3
  files:
    - path: run_0.db3
      starting_time:
        nanoseconds_since_epoch: 1700000000000000000
      duration:
        nanoseconds: 1000000000
      message_count: 2
";

    #[test]
    fn humble_metadata_reads_its_files_in_order_and_its_counts() {
        let dir = bag("humble", HUMBLE, &["run_0.db3", "run_1.db3"]);
        let m = read(&dir).unwrap();
        assert_eq!(m.storage, Storage::Sqlite3);
        assert_eq!(m.files, vec![dir.join("run_0.db3"), dir.join("run_1.db3")]);
        assert_eq!(m.counts, vec![("/camera/image_raw".to_string(), 3), ("/chatter".to_string(), 1)]);
        let _ = std::fs::remove_dir_all(dir);
    }

    #[test]
    fn faults_of_the_metadata_are_said_in_one_line() {
        let gone = bag("gone", HUMBLE, &["run_0.db3"]);
        let e = read(&gone).err().unwrap().to_string();
        assert!(e.contains("lists run_1.db3, which is not there"), "{e}");
        let broken = bag("broken", "rosbag2_bagfile_information: [this is not", &[]);
        let e = read(&broken).err().unwrap().to_string();
        assert!(e.contains("not rosbag2 metadata") && !e.contains('\n'), "{e}");
        let zipped = bag(
            "zipped",
            &HUMBLE
                .replace("compression_format: ''", "compression_format: zstd")
                .replace("compression_mode: ''", "compression_mode: FILE"),
            &["run_0.db3", "run_1.db3"],
        );
        let e = read(&zipped).err().unwrap().to_string();
        assert!(e.contains("zstd per file") && e.contains("ros2 bag convert"), "{e}");
        let other = bag("other", &HUMBLE.replace("sqlite3", "rosbag_v2"), &[]);
        assert!(read(&other).err().unwrap().to_string().contains("\"rosbag_v2\""));
        let bare = std::env::temp_dir().join(format!("vservo-meta-{}-bare", std::process::id()));
        std::fs::create_dir_all(&bare).unwrap();
        std::fs::write(bare.join("x_0.mcap"), b"").unwrap();
        let e = read(&bare).err().unwrap().to_string();
        assert!(e.contains("x_0.mcap but no metadata.yaml"), "{e}");
        for d in [gone, broken, zipped, other, bare] {
            let _ = std::fs::remove_dir_all(d);
        }
    }
}
