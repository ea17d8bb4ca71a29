//! One MCAP storage file: its topics from the summary section (read from the file's end, so
//! a file cut short or never closed is found at once), then a topic's messages streamed
//! through the `mcap` crate's sans-io linear reader (constant memory, chunk CRCs checked).

use std::collections::HashSet;
use std::fs::File;
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};

use mcap::records::Record;
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions, SummaryReadEvent, SummaryReader};

use super::{BagError, BagMessage, TopicInfo};

/// The longest record read: 1 GiB (a 16k × 16k RGBA image is 1 GiB).
const MAX_RECORD: usize = 1 << 30;

fn storage(path: &Path, why: impl std::fmt::Display) -> BagError {
    BagError::Storage { path: path.to_path_buf(), why: why.to_string() }
}

/// The file's summary, or why it has none that can be read.
fn summary(path: &Path) -> Result<mcap::Summary, BagError> {
    let mut f = File::open(path).map_err(|e| storage(path, e))?;
    let size = f.metadata().map_err(|e| storage(path, e))?.len();
    let cut = || {
        storage(
            path,
            "the MCAP file ends before its footer: cut short, or its recording never closed (`mcap recover` rewrites what it holds)",
        )
    };
    let mut head = [0u8; 8];
    if f.read_exact(&mut head).is_err() || head != *b"\x89MCAP0\r\n" {
        return Err(storage(path, "not an MCAP file (its first bytes are not MCAP's magic)"));
    }
    let mut reader = SummaryReader::new_with_options(
        mcap::sans_io::SummaryReaderOptions::default().with_file_size(size).with_record_length_limit(MAX_RECORD),
    );
    while let Some(event) = reader.next_event() {
        match event {
            Ok(SummaryReadEvent::ReadRequest(n)) => {
                let k = f.read(reader.insert(n)).map_err(|e| storage(path, e))?;
                reader.notify_read(k);
            }
            Ok(SummaryReadEvent::SeekRequest(to)) => {
                let pos = f.seek(to).map_err(|e| storage(path, e))?;
                reader.notify_seeked(pos);
            }
            Err(mcap::McapError::BadMagic | mcap::McapError::BadFooter | mcap::McapError::UnexpectedEof) => {
                return Err(cut())
            }
            Err(e) => return Err(storage(path, format!("its summary section does not read ({e})"))),
        }
    }
    match reader.finish() {
        Some(s) => Ok(s),
        None => Err(storage(
            path,
            "the MCAP file has no summary section (no list of its channels); `mcap recover` writes one",
        )),
    }
}

/// The topics of one MCAP file.
pub(super) fn topics(path: &Path) -> Result<Vec<TopicInfo>, BagError> {
    let s = summary(path)?;
    let mut ids: Vec<&u16> = s.channels.keys().collect();
    ids.sort();
    let counts = s.stats.as_ref().map(|st| &st.channel_message_counts);
    let mut out: Vec<TopicInfo> = Vec::new();
    for id in ids {
        let c = &s.channels[id];
        if c.message_encoding != "cdr" {
            // Not a ROS 2 message (JSON, protobuf beside it): passed over.
            continue;
        }
        let type_name = c.schema.as_ref().map_or_else(|| "(no schema)".to_string(), |sc| sc.name.clone());
        let count = counts.and_then(|m| m.get(id).copied());
        match out.iter_mut().find(|t| t.name == c.topic) {
            Some(t) => t.count = t.count.zip(count).map(|(a, b)| a + b),
            None => out.push(TopicInfo { name: c.topic.clone(), type_name, count }),
        }
    }
    Ok(out)
}

/// One topic's messages of one MCAP file, in the file's order.
pub(super) struct McapMessages {
    path: PathBuf,
    file: File,
    reader: LinearReader,
    topic: String,
    channels: HashSet<u16>,
    done: bool,
}

impl McapMessages {
    pub fn open(path: &Path, topic: &str) -> Result<Self, BagError> {
        let file = File::open(path).map_err(|e| storage(path, e))?;
        // Each chunk's CRC checked before any record of it is parsed; and no record longer
        // than any image could be, so that a length field a damaged chunk without a CRC
        // holds is never allocated.
        let options = LinearReaderOptions::default()
            .with_validate_chunk_crcs(true)
            .with_prevalidate_chunk_crcs(true)
            .with_record_length_limit(MAX_RECORD);
        Ok(Self {
            path: path.to_path_buf(),
            file,
            reader: LinearReader::new_with_options(options),
            topic: topic.to_string(),
            channels: HashSet::new(),
            done: false,
        })
    }

    fn fail(&mut self, why: String) -> Option<Result<BagMessage, BagError>> {
        self.done = true;
        Some(Err(storage(&self.path, why)))
    }
}

impl Iterator for McapMessages {
    type Item = Result<BagMessage, BagError>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.done {
            return None;
        }
        loop {
            let event = match self.reader.next_event() {
                None => {
                    self.done = true;
                    return None;
                }
                Some(Err(e)) => {
                    let why = match e {
                        mcap::McapError::BadChunkCrc { .. }
                        | mcap::McapError::DecompressionError(_)
                        | mcap::McapError::UnexpectedEoc
                        | mcap::McapError::RecordTooLarge { .. }
                        | mcap::McapError::ChunkTooLarge(_)
                        | mcap::McapError::Parse(_)
                        | mcap::McapError::Io(_) => format!("a corrupt chunk ({e}): the file is damaged"),
                        mcap::McapError::UnexpectedEof => "the file ends in the middle of a record: cut short".into(),
                        e => format!("unreadable ({e})"),
                    };
                    return self.fail(why);
                }
                Some(Ok(ev)) => ev,
            };
            match event {
                LinearReadEvent::ReadRequest(n) => match self.file.read(self.reader.insert(n)) {
                    Ok(k) => self.reader.notify_read(k),
                    Err(e) => return self.fail(e.to_string()),
                },
                LinearReadEvent::Record { opcode, data } => match mcap::parse_record(opcode, data) {
                    Ok(Record::Channel(c)) => {
                        if c.topic == self.topic && c.message_encoding == "cdr" {
                            self.channels.insert(c.id);
                        }
                    }
                    Ok(Record::Message { header, data }) => {
                        if self.channels.contains(&header.channel_id) {
                            return Some(Ok(BagMessage { log_time_ns: header.log_time, data: data.into_owned() }));
                        }
                    }
                    Ok(_) => {}
                    Err(e) => return self.fail(format!("a corrupt record ({e}): the file is damaged")),
                },
            }
        }
    }
}
