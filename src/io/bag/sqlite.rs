//! One sqlite3 storage file (rosbag2's `.db3`, Humble's default): the `topics` table, and a
//! topic's rows of `messages` in time order, read in pages (keyset on timestamp and id), so
//! that neither the file nor a query's result is ever held whole.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use rusqlite::{Connection, OpenFlags};

use super::{BagError, BagMessage, TopicInfo};

fn storage(path: &Path, why: impl std::fmt::Display) -> BagError {
    BagError::Storage { path: path.to_path_buf(), why: why.to_string() }
}

fn connect(path: &Path) -> Result<Connection, BagError> {
    let c = Connection::open_with_flags(path, OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX)
        .map_err(|e| storage(path, format!("not a sqlite3 database ({e})")))?;
    // A file that is not a database fails at its first query, not at open.
    c.query_row("SELECT count(*) FROM sqlite_master", [], |_| Ok(()))
        .map_err(|e| storage(path, format!("not a sqlite3 database ({e})")))?;
    Ok(c)
}

/// The topics of one `.db3` file.
pub(super) fn topics(path: &Path) -> Result<Vec<TopicInfo>, BagError> {
    let c = connect(path)?;
    let mut q = c
        .prepare("SELECT name, type, serialization_format FROM topics ORDER BY id")
        .map_err(|e| storage(path, format!("no rosbag2 topics table ({e})")))?;
    let rows = q
        .query_map([], |r| Ok((r.get::<_, String>(0)?, r.get::<_, String>(1)?, r.get::<_, String>(2)?)))
        .map_err(|e| storage(path, e))?;
    let mut out = Vec::new();
    for r in rows {
        let (name, type_name, format) = r.map_err(|e| storage(path, e))?;
        if format == "cdr" {
            out.push(TopicInfo { name, type_name, count: None });
        }
    }
    Ok(out)
}

/// Rows read per query.
const PAGE: i64 = 16;

pub(super) struct SqliteMessages {
    path: PathBuf,
    conn: Connection,
    /// None: the topic is not in this file.
    topic_id: Option<i64>,
    /// The last row read: (timestamp, id).
    after: (i64, i64),
    page: VecDeque<BagMessage>,
    done: bool,
}

impl SqliteMessages {
    pub fn open(path: &Path, topic: &str) -> Result<Self, BagError> {
        let conn = connect(path)?;
        let topic_id = match conn.query_row("SELECT id FROM topics WHERE name = ?1", [topic], |r| r.get(0)) {
            Ok(id) => Some(id),
            Err(rusqlite::Error::QueryReturnedNoRows) => None,
            Err(e) => return Err(storage(path, format!("no rosbag2 topics table ({e})"))),
        };
        Ok(Self {
            path: path.to_path_buf(),
            conn,
            topic_id,
            after: (i64::MIN, i64::MIN),
            page: VecDeque::new(),
            done: topic_id.is_none(),
        })
    }

    fn fill(&mut self) -> Result<(), BagError> {
        let Some(id) = self.topic_id else { return Ok(()) };
        let mut q = self
            .conn
            .prepare_cached(
                "SELECT id, timestamp, data FROM messages WHERE topic_id = ?1 AND (timestamp > ?2 OR (timestamp = ?2 AND id > ?3)) ORDER BY timestamp, id LIMIT ?4",
            )
            .map_err(|e| storage(&self.path, format!("no rosbag2 messages table ({e})")))?;
        let rows = q
            .query_map(rusqlite::params![id, self.after.0, self.after.1, PAGE], |r| {
                Ok((r.get::<_, i64>(0)?, r.get::<_, i64>(1)?, r.get::<_, Vec<u8>>(2)?))
            })
            .map_err(|e| storage(&self.path, e))?;
        let mut n = 0;
        for r in rows {
            let (row, t, data) = r.map_err(|e| storage(&self.path, format!("a message row does not read ({e})")))?;
            self.after = (t, row);
            self.page.push_back(BagMessage { log_time_ns: t.max(0) as u64, data });
            n += 1;
        }
        self.done = n < PAGE;
        Ok(())
    }
}

impl Iterator for SqliteMessages {
    type Item = Result<BagMessage, BagError>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.page.is_empty() && !self.done {
            if let Err(e) = self.fill() {
                self.done = true;
                return Some(Err(e));
            }
        }
        self.page.pop_front().map(Ok)
    }
}
