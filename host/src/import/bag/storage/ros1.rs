//! ROS 1 bags (format 2.0, chunks plain, bz2 or lz4), read with the `rosbag` crate.
//!
//! Why the crate: it is the maintained Rust reader of the format (records, chunk
//! decompression, connection headers) and maps the file instead of copying it. It slices
//! the file at the bag header's `index_pos` without checking it, which would panic on the
//! two broken bags users actually have — a recording that was never closed (`index_pos`
//! 0: "unindexed") and a truncated copy (`index_pos` past the end) — so [`check_header`]
//! reads that header first and turns both into an error that says what to do.
//!
//! Connections are taken from the index section and from inside the chunks (a bag may
//! carry them in either); message times are the record's `time` (receipt time), the
//! header stamps inside the messages are what the importer uses.

use std::collections::BTreeMap;
use std::io::Read;
use std::path::Path;

use rosbag::{ChunkRecord, IndexRecord, MessageRecord, RosBag};

use super::{count_message, Contents, RawMessage};
use crate::import::bag::{normalise_type, TopicInfo};
use crate::import::{ImportError, Result};

pub(super) const MAGIC: &[u8] = b"#ROSBAG V2.0\n";

/// The bag header record's `index_pos`, checked against the file: where the chunk section
/// ends and the index begins.
fn check_header(file: &Path) -> Result<()> {
    let bad = |reason: String| ImportError::input(file.display().to_string(), reason);
    let len = std::fs::metadata(file)
        .map_err(|e| crate::fsutil::PathError::new(file, e))?
        .len();
    let mut head = Vec::new();
    std::fs::File::open(file)
        .and_then(|f| f.take(64 * 1024).read_to_end(&mut head))
        .map_err(|e| crate::fsutil::PathError::new(file, e))?;
    let u32_at = |at: usize| -> Option<usize> {
        let b = head.get(at..at + 4)?;
        Some(u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize)
    };
    let truncated =
        || bad("truncated ROS 1 bag: the file ends inside its bag header record".into());
    let header_len = u32_at(MAGIC.len()).ok_or_else(truncated)?;
    let fields_start = MAGIC.len() + 4;
    let fields = head
        .get(fields_start..fields_start + header_len)
        .ok_or_else(truncated)?;
    let data_len = u32_at(fields_start + header_len).ok_or_else(truncated)?;
    let chunks_start = (fields_start + header_len + 4 + data_len) as u64;

    let mut index_pos = None;
    let mut at = 0;
    while at + 4 <= fields.len() {
        let n = u32::from_le_bytes([fields[at], fields[at + 1], fields[at + 2], fields[at + 3]])
            as usize;
        let Some(field) = fields.get(at + 4..at + 4 + n) else {
            break;
        };
        if let Some(v) = field.strip_prefix(b"index_pos=") {
            if let Ok(b) = <[u8; 8]>::try_from(v) {
                index_pos = Some(u64::from_le_bytes(b));
            }
        }
        at += 4 + n;
    }
    let index_pos = index_pos
        .ok_or_else(|| bad("the bag header record has no 8-byte index_pos field".into()))?;
    if index_pos == 0 {
        return Err(bad(
            "unindexed ROS 1 bag (index_pos 0: the recording was not closed); rebuild its index with `rosbag reindex`".into(),
        ));
    }
    if index_pos < chunks_start || index_pos > len {
        return Err(bad(format!(
            "truncated or corrupt ROS 1 bag: its index is said to start at byte {index_pos}, the file has {len} bytes (chunks start at {chunks_start})"
        )));
    }
    check_chunks(file, chunks_start, index_pos)
}

/// A chunk may claim at most this many decompressed bytes per compressed byte (bz2 and lz4
/// stay far below on sensor data) …
pub const MAX_CHUNK_RATIO: u64 = 1024;
/// … and at most 1 GiB (rosbag's default chunk is 768 KB).
pub const MAX_CHUNK_BYTES: u64 = 1 << 30;

/// Walks the chunk section's record headers (seeking over the data) and refuses a record
/// that runs past the index or a chunk whose `size` field would make the reader allocate
/// more than the bounds above: the crate reserves `size` bytes before decompressing.
fn check_chunks(file: &Path, start: u64, end: u64) -> Result<()> {
    use std::io::{BufReader, Seek, SeekFrom};
    let io = |e| crate::fsutil::PathError::new(file, e);
    let bad = |at: u64, reason: String| {
        ImportError::input(
            file.display().to_string(),
            format!("truncated or corrupt ROS 1 bag: the record at byte {at} {reason}"),
        )
    };
    let mut f = BufReader::new(std::fs::File::open(file).map_err(io)?);
    f.seek(SeekFrom::Start(start)).map_err(io)?;
    let mut at = start;
    let mut word = [0u8; 4];
    while at < end {
        if at + 4 > end {
            return Err(bad(at, "ends inside its header length".into()));
        }
        f.read_exact(&mut word).map_err(io)?;
        let header_len = u64::from(u32::from_le_bytes(word));
        if at + 8 + header_len > end {
            return Err(bad(
                at,
                format!("has a {header_len}-byte header past the chunk section's end at {end}"),
            ));
        }
        let mut header = vec![0u8; header_len as usize];
        f.read_exact(&mut header).map_err(io)?;
        f.read_exact(&mut word).map_err(io)?;
        let data_len = u64::from(u32::from_le_bytes(word));
        if at + 8 + header_len + data_len > end {
            return Err(bad(
                at,
                format!("has {data_len} data bytes past the chunk section's end at {end}"),
            ));
        }
        let (mut chunk, mut size) = (false, None);
        let mut k = 0;
        while k + 4 <= header.len() {
            let n = u32::from_le_bytes([header[k], header[k + 1], header[k + 2], header[k + 3]])
                as usize;
            let Some(field) = header.get(k + 4..k + 4 + n) else {
                break;
            };
            if field == b"op=\x05" {
                chunk = true;
            } else if let Some(v) = field.strip_prefix(b"size=") {
                size = <[u8; 4]>::try_from(v)
                    .ok()
                    .map(|b| u64::from(u32::from_le_bytes(b)));
            }
            k += 4 + n;
        }
        if let (true, Some(size)) = (chunk, size) {
            let limit = data_len
                .saturating_mul(MAX_CHUNK_RATIO)
                .min(MAX_CHUNK_BYTES);
            if size > limit.max(data_len) {
                return Err(bad(at, format!("is a chunk of {data_len} bytes claiming {size} decompressed bytes (at most {limit})")));
            }
        }
        f.seek_relative(data_len as i64).map_err(io)?;
        at += 8 + header_len + data_len;
    }
    Ok(())
}

/// Connection id → (topic, message type).
type Connections = BTreeMap<u32, (String, String)>;

fn add_connection(connections: &mut Connections, c: &rosbag::record_types::Connection) {
    let topic = if c.topic.is_empty() {
        c.storage_topic
    } else {
        c.topic
    };
    connections
        .entry(c.id)
        .or_insert_with(|| (topic.to_string(), normalise_type(c.tp)));
}

pub(super) fn read(file: &Path) -> Result<Contents> {
    check_header(file)?;
    let fail = |what: &str, e: &dyn std::fmt::Display| {
        ImportError::input(
            file.display().to_string(),
            format!(
                "truncated or corrupt ROS 1 bag: {what}: {}",
                e.to_string().trim_start_matches("rosbag::Error: ")
            ),
        )
    };
    let bag = RosBag::new(file).map_err(|e| fail("bag header", &e))?;
    let mut connections = Connections::new();
    for record in bag.index_records() {
        if let IndexRecord::Connection(c) = record.map_err(|e| fail("index section", &e))? {
            add_connection(&mut connections, &c);
        }
    }
    let mut out = Contents::default();
    for (n, record) in bag.chunk_records().enumerate() {
        let record = record.map_err(|e| fail(&format!("chunk record {n}"), &e))?;
        let ChunkRecord::Chunk(chunk) = record else {
            continue;
        };
        for message in chunk.messages() {
            match message.map_err(|e| fail(&format!("chunk record {n}"), &e))? {
                MessageRecord::Connection(c) => add_connection(&mut connections, &c),
                MessageRecord::MessageData(m) => {
                    let (topic, msgtype) = connections.get(&m.conn_id).ok_or_else(|| {
                        fail(
                            &format!("chunk record {n}"),
                            &format!(
                                "a message on connection {}, which the bag never declares",
                                m.conn_id
                            ),
                        )
                    })?;
                    count_message(&mut out.topics, topic, || TopicInfo {
                        topic: topic.clone(),
                        msgtype: msgtype.clone(),
                        encoding: "ros1".into(),
                        count: 0,
                    });
                    out.messages.push(RawMessage {
                        topic: topic.clone(),
                        log_time: m.time,
                        data: m.data.to_vec(),
                    });
                }
            }
        }
    }
    Ok(out)
}
