//! Bag storages: every container a robot's recorder writes, read into one list of messages.
//!
//! | storage | reader | messages |
//! |---|---|---|
//! | rosbag2, MCAP (`*.mcap`; chunks plain, zstd or lz4) | [`mcap`] (the `mcap` crate) | CDR |
//! | rosbag2, SQLite (`*.db3`) | [`sqlite`] (`rusqlite`, SQLite bundled) | CDR |
//! | ROS 1 bag format 2.0 (`*.bag`; chunks plain, bz2 or lz4) | [`ros1`] (the `rosbag` crate) | ROS 1 |
//!
//! A rosbag2 directory's `metadata.yaml` names the storage, the files in order and the
//! compression: `compression_mode: file` means each storage file is one zstd frame
//! (`*.db3.zstd`, `*.mcap.zstd`), `message` that each message's bytes are. The storage of a
//! file is recognised by its first bytes, not its name, so a renamed file still reads; a
//! file given alone inside a rosbag2 directory takes its compression from the directory's
//! `metadata.yaml`. The whole bag is read into memory (the importer needs every topic, and
//! sorts by time across files).

mod mcap;
mod ros1;
mod sqlite;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::TopicInfo;
use crate::import::{ImportError, Result};

/// One message as read from the bag.
pub(super) struct RawMessage {
    pub topic: String,
    pub log_time: u64,
    pub data: Vec<u8>,
}

/// The storage formats read.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StorageFormat {
    Rosbag2Mcap,
    Rosbag2Sqlite3,
    Ros1,
}

impl StorageFormat {
    /// The name written to an imported recording's `meta.toml` (`source = …`).
    pub fn name(self) -> &'static str {
        match self {
            StorageFormat::Rosbag2Mcap => "rosbag2-mcap",
            StorageFormat::Rosbag2Sqlite3 => "rosbag2-sqlite3",
            StorageFormat::Ros1 => "ros1-bag",
        }
    }
}

/// What one storage file holds: its topics (counted) and messages, in file order.
#[derive(Default)]
pub(super) struct Contents {
    pub topics: Vec<TopicInfo>,
    pub messages: Vec<RawMessage>,
}

impl Contents {
    /// Adds `other`'s messages, merging topic counts (a split bag repeats its topics).
    fn append(&mut self, other: Contents) {
        for t in other.topics {
            match self.topics.iter_mut().find(|k| k.topic == t.topic) {
                Some(known) => known.count += t.count,
                None => self.topics.push(t),
            }
        }
        self.messages.extend(other.messages);
    }
}

/// A bag's storage, read: the format, its topics (sorted by name) and its messages (sorted
/// by log time, stable: messages of equal time keep file order).
pub(super) struct Read {
    pub format: StorageFormat,
    pub topics: Vec<TopicInfo>,
    pub messages: Vec<RawMessage>,
}

/// `metadata.yaml` of a rosbag2 directory: the fields that say how to read it.
#[derive(Debug, Default, serde::Deserialize)]
struct Metadata {
    rosbag2_bagfile_information: BagfileInformation,
}

#[derive(Debug, Default, serde::Deserialize)]
struct BagfileInformation {
    #[serde(default)]
    storage_identifier: String,
    #[serde(default)]
    relative_file_paths: Vec<String>,
    #[serde(default)]
    compression_format: String,
    #[serde(default)]
    compression_mode: String,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Compression {
    None,
    /// Each storage file is one zstd stream.
    File,
    /// Each message's bytes are one zstd stream.
    Message,
}

fn read_metadata(path: &Path) -> Result<BagfileInformation> {
    let text = std::fs::read_to_string(path).map_err(|e| crate::fsutil::PathError::new(path, e))?;
    let meta: Metadata = serde_saphyr::from_str(&text).map_err(|e| {
        ImportError::input(
            path.display().to_string(),
            format!("expected a rosbag2 metadata.yaml (rosbag2_bagfile_information): {e}"),
        )
    })?;
    Ok(meta.rosbag2_bagfile_information)
}

fn compression(path: &Path, info: &BagfileInformation) -> Result<Compression> {
    let mode = match info.compression_mode.to_ascii_lowercase().as_str() {
        "" | "none" => return Ok(Compression::None),
        "file" => Compression::File,
        "message" => Compression::Message,
        other => {
            return Err(ImportError::input(
                format!("{}: field compression_mode", path.display()),
                format!("expected file, message or none, found {other:?}"),
            ))
        }
    };
    if !info.compression_format.eq_ignore_ascii_case("zstd") {
        return Err(ImportError::input(
            format!("{}: field compression_format", path.display()),
            format!(
                "expected zstd (the only format rosbag2 ships), found {:?}",
                info.compression_format
            ),
        ));
    }
    Ok(mode)
}

const BAG_EXTENSIONS: [&str; 5] = ["mcap", "db3", "bag", "zstd", "zst"];

/// The storage files of `path` and how they are compressed.
fn files_of(path: &Path) -> Result<(Vec<PathBuf>, Compression)> {
    if path.is_file() {
        // A file inside a rosbag2 directory: that directory's metadata says how to read it.
        let meta = path
            .parent()
            .map(|d| d.join("metadata.yaml"))
            .filter(|m| m.is_file());
        let compression = match meta {
            Some(m) => {
                let info = read_metadata(&m)?;
                let listed = info
                    .relative_file_paths
                    .iter()
                    .any(|f| Path::new(f).file_name() == path.file_name());
                if listed {
                    compression(&m, &info)?
                } else {
                    Compression::None
                }
            }
            None => Compression::None,
        };
        return Ok((vec![path.to_path_buf()], compression));
    }
    let meta_path = path.join("metadata.yaml");
    if meta_path.is_file() {
        let info = read_metadata(&meta_path)?;
        let compression = compression(&meta_path, &info)?;
        if !info.relative_file_paths.is_empty() {
            let files: Vec<PathBuf> = info
                .relative_file_paths
                .iter()
                .map(|f| path.join(f))
                .collect();
            if let Some(missing) = files.iter().find(|f| !f.is_file()) {
                return Err(ImportError::input(
                    format!("{}: field relative_file_paths", meta_path.display()),
                    format!("lists {}, which does not exist", missing.display()),
                ));
            }
            return Ok((files, compression));
        }
        return Ok((bag_files_in(path, &info.storage_identifier)?, compression));
    }
    Ok((bag_files_in(path, "")?, Compression::None))
}

fn bag_files_in(dir: &Path, storage: &str) -> Result<Vec<PathBuf>> {
    let entries = std::fs::read_dir(dir).map_err(|e| crate::fsutil::PathError::new(dir, e))?;
    let mut files: Vec<PathBuf> = entries
        .filter_map(std::result::Result::ok)
        .map(|e| e.path())
        .filter(|p| {
            p.extension()
                .and_then(|x| x.to_str())
                .is_some_and(|x| BAG_EXTENSIONS.contains(&x))
        })
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(ImportError::input(
            dir.display().to_string(),
            format!(
                "expected a rosbag2 directory (metadata.yaml with .mcap or .db3 files{}) or a bag file (.mcap, .db3, ROS 1 .bag)",
                if storage.is_empty() { String::new() } else { format!("; its storage is {storage}") }
            ),
        ));
    }
    Ok(files)
}

const ZSTD_MAGIC: [u8; 4] = [0x28, 0xb5, 0x2f, 0xfd];

/// zstd output may be this many times its input (real bags compress 2–10×; the bound stops
/// a "zstd bomb" before it fills memory) …
pub const MAX_ZSTD_RATIO: usize = 1024;
/// … and never more than 64 GiB.
pub const MAX_ZSTD_BYTES: usize = 64 << 30;

/// Decompresses one zstd stream, refusing output past the bounds above.
fn unzstd(compressed: &[u8]) -> std::io::Result<Vec<u8>> {
    use std::io::Read;
    let limit = compressed
        .len()
        .saturating_mul(MAX_ZSTD_RATIO)
        .min(MAX_ZSTD_BYTES);
    let mut out = Vec::new();
    zstd::stream::read::Decoder::new(compressed)?
        .take(limit as u64 + 1)
        .read_to_end(&mut out)?;
    if out.len() > limit {
        return Err(std::io::Error::other(format!(
            "decompresses to more than {MAX_ZSTD_RATIO} times its {} bytes",
            compressed.len()
        )));
    }
    Ok(out)
}

/// Reads the bag at `path`: a rosbag2 directory, or one storage file.
pub(super) fn read(path: &Path) -> Result<Read> {
    let (files, compression) = files_of(path)?;
    let mut format = None;
    let mut all = Contents::default();
    for file in &files {
        let (this_format, contents) = read_file(file, compression)?;
        if format.is_some_and(|f| f != this_format) {
            return Err(ImportError::input(
                file.display().to_string(),
                format!(
                    "a {} file in a bag whose other files are {}",
                    this_format.name(),
                    format.map_or("", StorageFormat::name)
                ),
            ));
        }
        format = Some(this_format);
        all.append(contents);
    }
    if compression == Compression::Message {
        let mut index_on_topic: BTreeMap<String, usize> = BTreeMap::new();
        for m in &mut all.messages {
            let i = index_on_topic.entry(m.topic.clone()).or_default();
            *i += 1;
            m.data = unzstd(&m.data).map_err(|e| {
                ImportError::input(
                    format!(
                        "{}: topic {}, message {} (in file order)",
                        path.display(),
                        m.topic,
                        *i - 1
                    ),
                    format!("expected a zstd-compressed message (compression_mode: message): {e}"),
                )
            })?;
        }
    }
    all.messages.sort_by_key(|m| m.log_time);
    all.topics.sort_by(|a, b| a.topic.cmp(&b.topic));
    Ok(Read {
        format: format.unwrap_or(StorageFormat::Rosbag2Mcap),
        topics: all.topics,
        messages: all.messages,
    })
}

/// One storage file, recognised by its first bytes (after zstd decompression when the
/// bag says so or the file is a zstd frame, e.g. a `*.db3.zstd` given alone).
fn read_file(file: &Path, compression: Compression) -> Result<(StorageFormat, Contents)> {
    let io = |e| crate::fsutil::PathError::new(file, e);
    let mut head = [0u8; 16];
    let n = std::fs::File::open(file)
        .and_then(|mut f| std::io::Read::read(&mut f, &mut head))
        .map_err(io)?;
    let head = &head[..n];
    if compression != Compression::File && head.starts_with(ros1::MAGIC) {
        return Ok((StorageFormat::Ros1, ros1::read(file)?));
    }
    let mut bytes = std::fs::read(file).map_err(io)?;
    if compression == Compression::File || bytes.starts_with(&ZSTD_MAGIC) {
        bytes = unzstd(&bytes).map_err(|e| {
            ImportError::input(
                file.display().to_string(),
                format!("expected a zstd-compressed bag file (compression_mode: file): {e}"),
            )
        })?;
    }
    if bytes.starts_with(mcap::MAGIC) {
        Ok((StorageFormat::Rosbag2Mcap, mcap::read(file, &bytes)?))
    } else if bytes.starts_with(sqlite::MAGIC) {
        Ok((StorageFormat::Rosbag2Sqlite3, sqlite::read(file, bytes)?))
    } else {
        let what = if bytes.starts_with(ros1::MAGIC) {
            "a compressed ROS 1 bag (decompress it first: ROS 1 compresses chunks, not files)"
                .to_string()
        } else {
            let start: String = bytes
                .iter()
                .take(16)
                .map(|&b| if b.is_ascii_graphic() { b as char } else { '.' })
                .collect();
            format!("a file starting {start:?}")
        };
        Err(ImportError::input(
            file.display().to_string(),
            format!(
                "expected an MCAP file, a rosbag2 SQLite database or a ROS 1 bag (format 2.0), found {what}"
            ),
        ))
    }
}

/// Counts one message of `topic` in `topics`, adding the topic on first sight.
fn count_message(topics: &mut Vec<TopicInfo>, topic: &str, info: impl FnOnce() -> TopicInfo) {
    match topics.iter_mut().find(|t| t.topic == topic) {
        Some(t) => t.count += 1,
        None => {
            let mut t = info();
            t.count = 1;
            topics.push(t);
        }
    }
}
