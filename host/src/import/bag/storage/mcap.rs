//! MCAP storage (rosbag2's default since Iron, and any MCAP with ROS messages), read with
//! the `mcap` crate's sans-io linear reader; chunks may be plain, zstd- or lz4-compressed.
//!
//! Why not `mcap::MessageStream`: it sets no record-length limit, so a chunk whose records
//! claim an absurd length makes it reserve that much (found by the `bag_file` fuzz target:
//! an 8 EB allocation from a 60 KB file). The linear reader with
//! [`record_length_limit`](mcap::sans_io::LinearReaderOptions::with_record_length_limit)
//! refuses any record longer than [`MAX_RECORD_PER_FILE_BYTE`] × the file's size (capped
//! at [`MAX_RECORD_BYTES`]) before allocating; schemas and channels are wired to messages
//! here, as `MessageStream` does. mcap 0.24 also looped forever on an lz4 chunk that stops
//! making progress (0.26 reports it); both inputs are `fuzz/corpus/bag_file/regression-*`.

use std::collections::HashMap;
use std::path::Path;

use mcap::records::{op, Record};
use mcap::sans_io::{LinearReadEvent, LinearReader, LinearReaderOptions};

use super::{count_message, Contents, RawMessage};
use crate::import::bag::{normalise_type, TopicInfo};
use crate::import::{ImportError, Result};

pub(super) const MAGIC: &[u8] = mcap::MAGIC;

/// A record (inside a chunk: decompressed) may be this many times the file's size: zstd
/// and lz4 rarely pass 100:1 on sensor data; an image of one colour can reach ~1000:1.
pub const MAX_RECORD_PER_FILE_BYTE: usize = 1024;
/// And never more than 512 MiB (a 12-megapixel RGB image is 36 MB).
pub const MAX_RECORD_BYTES: usize = 512 << 20;

pub(super) fn read(file: &Path, bytes: &[u8]) -> Result<Contents> {
    let corrupt = |n: usize, e: &dyn std::fmt::Display| {
        ImportError::input(
            file.display().to_string(),
            format!("truncated or corrupt MCAP after {n} messages: {e}"),
        )
    };
    let limit = bytes
        .len()
        .saturating_mul(MAX_RECORD_PER_FILE_BYTE)
        .min(MAX_RECORD_BYTES);
    let mut reader = LinearReader::new_with_options(
        LinearReaderOptions::default()
            .with_record_length_limit(limit)
            .with_validate_chunk_crcs(true)
            .with_emit_chunks(false),
    );
    // schema id → (name); channel id → (topic, type, encoding)
    let mut schemas: HashMap<u16, String> = HashMap::new();
    let mut channels: HashMap<u16, (String, String, String)> = HashMap::new();
    let mut out = Contents::default();
    let mut remaining = bytes;
    while let Some(event) = reader.next_event() {
        let n = out.messages.len();
        match event.map_err(|e| corrupt(n, &e))? {
            LinearReadEvent::ReadRequest(need) => {
                let len = need.min(remaining.len());
                reader
                    .insert(len)
                    .copy_from_slice(remaining.get(..len).unwrap_or(&[]));
                reader.notify_read(len);
                remaining = remaining.get(len..).unwrap_or(&[]);
            }
            LinearReadEvent::Record { data, opcode } => {
                // Only the three records an import needs are parsed: the others (attachments,
                // metadata, indexes, statistics) are skipped unread — the crate's parser of
                // an attachment slices by its header unchecked (fuzz target `bag_file`).
                if ![op::SCHEMA, op::CHANNEL, op::MESSAGE].contains(&opcode) {
                    continue;
                }
                match mcap::parse_record(opcode, data).map_err(|e| corrupt(n, &e))? {
                    Record::Schema { header, .. } => {
                        schemas.insert(header.id, header.name);
                    }
                    Record::Channel(ch) => {
                        let msgtype = schemas
                            .get(&ch.schema_id)
                            .map_or_else(|| "(no schema)".to_string(), |s| normalise_type(s));
                        channels.insert(ch.id, (ch.topic, msgtype, ch.message_encoding));
                    }
                    Record::Message { header, data } => {
                        let (topic, msgtype, encoding) =
                            channels.get(&header.channel_id).ok_or_else(|| {
                                corrupt(
                                    n,
                                    &format!(
                                        "a message on channel {}, which no channel record declares",
                                        header.channel_id
                                    ),
                                )
                            })?;
                        count_message(&mut out.topics, topic, || TopicInfo {
                            topic: topic.clone(),
                            msgtype: msgtype.clone(),
                            encoding: encoding.clone(),
                            count: 0,
                        });
                        out.messages.push(RawMessage {
                            topic: topic.clone(),
                            log_time: header.log_time,
                            data: data.into_owned(),
                        });
                    }
                    _ => {}
                }
            }
        }
    }
    Ok(out)
}
