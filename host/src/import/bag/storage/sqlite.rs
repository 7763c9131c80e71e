//! rosbag2 SQLite storage (`*.db3`, ROS 2's default through Humble), read with `rusqlite`
//! over a bundled SQLite, so no system library or ROS installation is needed.
//!
//! The schema rosbag2 writes (every version since Foxy): `topics(id, name, type,
//! serialization_format, …)` and `messages(id, topic_id, timestamp, data)`; later versions
//! add tables (`schema`, `metadata`) and columns that are not needed here. The database is
//! opened from memory, read-only, so a bag that came zstd-compressed needs no temporary
//! file and nothing is ever written beside the user's bag (no `-journal`, `-shm`).

use std::collections::BTreeMap;
use std::path::Path;

use rusqlite::Connection;

use super::{count_message, Contents, RawMessage};
use crate::import::bag::{normalise_type, TopicInfo};
use crate::import::{ImportError, Result};

pub(super) const MAGIC: &[u8] = b"SQLite format 3\0";

pub(super) fn read(file: &Path, bytes: Vec<u8>) -> Result<Contents> {
    let fail = |what: &str, e: rusqlite::Error| {
        ImportError::input(file.display().to_string(), format!("{what}: {e}"))
    };
    let mut db = Connection::open_in_memory().map_err(|e| fail("opening SQLite", e))?;
    db.deserialize_read_exact(rusqlite::MAIN_DB, bytes.as_slice(), bytes.len(), true)
        .map_err(|e| fail("not a readable SQLite database", e))?;
    drop(bytes);
    let tables: Vec<String> = db
        .prepare("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")
        .and_then(|mut s| s.query_map([], |r| r.get(0))?.collect())
        .map_err(|e| fail("not a readable SQLite database", e))?;
    if !["topics", "messages"]
        .iter()
        .all(|t| tables.iter().any(|k| k == t))
    {
        return Err(ImportError::input(
            file.display().to_string(),
            format!(
                "expected a rosbag2 SQLite bag (tables topics and messages), found tables: {}",
                if tables.is_empty() {
                    "none".to_string()
                } else {
                    tables.join(", ")
                }
            ),
        ));
    }

    let mut by_id: BTreeMap<i64, TopicInfo> = BTreeMap::new();
    {
        let mut s = db
            .prepare("SELECT id, name, type, serialization_format FROM topics")
            .map_err(|e| fail("table topics", e))?;
        let rows = s
            .query_map([], |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    TopicInfo {
                        topic: r.get(1)?,
                        msgtype: normalise_type(&r.get::<_, String>(2)?),
                        encoding: r.get(3)?,
                        count: 0,
                    },
                ))
            })
            .map_err(|e| fail("table topics", e))?;
        for row in rows {
            let (id, info) = row.map_err(|e| fail("table topics", e))?;
            by_id.insert(id, info);
        }
    }

    let mut out = Contents::default();
    let mut s = db
        .prepare("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id")
        .map_err(|e| fail("table messages", e))?;
    let mut rows = s.query([]).map_err(|e| fail("table messages", e))?;
    while let Some(row) = rows.next().map_err(|e| fail("table messages", e))? {
        let topic_id: i64 = row.get(0).map_err(|e| fail("messages.topic_id", e))?;
        let timestamp: i64 = row.get(1).map_err(|e| fail("messages.timestamp", e))?;
        let data: Vec<u8> = row.get(2).map_err(|e| fail("messages.data", e))?;
        let info = by_id.get(&topic_id).ok_or_else(|| {
            ImportError::input(
                format!("{}: table messages", file.display()),
                format!("a message of topic_id {topic_id}, which table topics does not list"),
            )
        })?;
        count_message(&mut out.topics, &info.topic, || info.clone());
        out.messages.push(RawMessage {
            topic: info.topic.clone(),
            log_time: u64::try_from(timestamp).unwrap_or(0),
            data,
        });
    }
    Ok(out)
}
