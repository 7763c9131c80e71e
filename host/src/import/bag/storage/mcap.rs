//! MCAP storage (rosbag2's default since Iron, and any MCAP with ROS messages), read with
//! the `mcap` crate; chunks may be plain, zstd- or lz4-compressed.

use std::path::Path;

use super::{count_message, Contents, RawMessage};
use crate::import::bag::{normalise_type, TopicInfo};
use crate::import::{ImportError, Result};

pub(super) const MAGIC: &[u8] = mcap::MAGIC;

pub(super) fn read(file: &Path, bytes: &[u8]) -> Result<Contents> {
    let stream = mcap::MessageStream::new(bytes).map_err(|e| {
        ImportError::input(
            file.display().to_string(),
            format!("not a readable MCAP file: {e}"),
        )
    })?;
    let mut out = Contents::default();
    for (n, m) in stream.enumerate() {
        let m = m.map_err(|e| {
            ImportError::input(
                file.display().to_string(),
                format!("truncated or corrupt MCAP after {n} messages: {e}"),
            )
        })?;
        let ch = &m.channel;
        count_message(&mut out.topics, &ch.topic, || TopicInfo {
            topic: ch.topic.clone(),
            msgtype: ch
                .schema
                .as_ref()
                .map_or_else(|| "(no schema)".to_string(), |s| normalise_type(&s.name)),
            encoding: ch.message_encoding.clone(),
            count: 0,
        });
        out.messages.push(RawMessage {
            topic: ch.topic.clone(),
            log_time: m.log_time,
            data: m.data.into_owned(),
        });
    }
    Ok(out)
}
