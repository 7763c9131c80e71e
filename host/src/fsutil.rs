//! Crash-safe file output: every stage writes through these helpers so that no partially
//! written file is ever left under its final name (write to a temp file in the same
//! directory, fsync, then rename over the target).

use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// An I/O error together with the path it concerns.
#[derive(Debug, thiserror::Error)]
#[error("{path}: {source}")]
pub struct PathError {
    pub path: PathBuf,
    #[source]
    pub source: io::Error,
}

impl PathError {
    pub fn new(path: impl Into<PathBuf>, source: io::Error) -> Self {
        PathError {
            path: path.into(),
            source,
        }
    }
}

/// A file being written under a temp name (`.tmp-NAME-XXXXXX`, NAME its final file name)
/// beside its final `path`: renamed over `path` by [`AtomicFile::commit`], removed if
/// dropped without it. For writers that need the file itself (seekable, owned);
/// [`write_atomic`] is the closure form. A writer killed before either leaves the temp;
/// [`remove_stale_temps`] (a directory a stage owns) or [`remove_stale_temps_of`] (one
/// file) clears it on the rerun.
pub struct AtomicFile {
    tmp: tempfile::NamedTempFile,
    path: PathBuf,
}

impl AtomicFile {
    pub fn create(path: &Path) -> Result<AtomicFile, PathError> {
        let dir = match path.parent() {
            Some(parent) if !parent.as_os_str().is_empty() => parent,
            _ => Path::new("."),
        };
        fs::create_dir_all(dir).map_err(|e| PathError::new(dir, e))?;
        let tmp = tempfile::Builder::new()
            .prefix(&temp_prefix(path))
            .tempfile_in(dir)
            .map_err(|e| PathError::new(dir, e))?;
        Ok(AtomicFile {
            tmp,
            path: path.to_path_buf(),
        })
    }

    pub fn file(&self) -> &fs::File {
        self.tmp.as_file()
    }

    pub fn file_mut(&mut self) -> &mut fs::File {
        self.tmp.as_file_mut()
    }

    /// Syncs the written file and renames it over the final path.
    pub fn commit(self) -> Result<(), PathError> {
        let path = &self.path;
        // Temp files are created 0600; outputs are for people and later stages to read, so
        // give them the mode an ordinary file gets under the usual umask 022.
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt;
            self.file()
                .set_permissions(fs::Permissions::from_mode(0o644))
                .map_err(|e| PathError::new(path, e))?;
        }
        self.file()
            .sync_all()
            .map_err(|e| PathError::new(path, e))?;
        self.tmp
            .persist(path)
            .map_err(|e| PathError::new(path, e.error))?;
        Ok(())
    }
}

/// `.tmp-NAME-` for a final path whose file name is NAME (cut to 200 bytes at a character
/// boundary, so the temp name stays within the usual 255-byte limit).
fn temp_prefix(path: &Path) -> String {
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let mut cut = name.len().min(200);
    while !name.is_char_boundary(cut) {
        cut -= 1;
    }
    format!(".tmp-{}-", &name[..cut])
}

/// Writes `path` atomically: the closure writes into a temp file beside it, which is
/// synced and renamed over `path` only if the closure succeeds.
pub fn write_atomic<F>(path: &Path, write: F) -> Result<(), PathError>
where
    F: FnOnce(&mut dyn Write) -> io::Result<()>,
{
    let mut target = AtomicFile::create(path)?;
    {
        let mut buffered = io::BufWriter::new(target.file_mut());
        write(&mut buffered).map_err(|e| PathError::new(path, e))?;
        buffered.flush().map_err(|e| PathError::new(path, e))?;
    }
    target.commit()
}

/// Writes `bytes` to `path` atomically.
pub fn write_bytes_atomic(path: &Path, bytes: &[u8]) -> Result<(), PathError> {
    write_atomic(path, |w| w.write_all(bytes))
}

/// Removes the temp files (`.tmp-*`, see [`write_atomic`]) that a killed writer left
/// anywhere under `root`, and returns how many. A stage calls this on the directory it
/// owns before it (re)writes it, so a rerun after SIGKILL leaves nothing behind. A
/// missing `root` is not an error.
pub fn remove_stale_temps(root: &Path) -> Result<usize, PathError> {
    let mut removed = 0;
    let mut stack = vec![root.to_path_buf()];
    while let Some(dir) = stack.pop() {
        let entries = match fs::read_dir(&dir) {
            Ok(entries) => entries,
            Err(e) if e.kind() == io::ErrorKind::NotFound => continue,
            Err(e) => return Err(PathError::new(dir, e)),
        };
        for entry in entries {
            let entry = entry.map_err(|e| PathError::new(&dir, e))?;
            let path = entry.path();
            let kind = entry.file_type().map_err(|e| PathError::new(&path, e))?;
            if kind.is_dir() {
                stack.push(path);
            } else if kind.is_file() && entry.file_name().to_string_lossy().starts_with(".tmp-") {
                fs::remove_file(&path).map_err(|e| PathError::new(&path, e))?;
                removed += 1;
            }
        }
    }
    Ok(removed)
}

/// Removes the temp files a killed writer of `path` left beside it (`.tmp-NAME-*`, see
/// [`AtomicFile`]), and returns how many: for a stage that writes one file into a
/// directory it does not own (`detect --out FILE`), where [`remove_stale_temps`] would
/// reach too far. Other files' temps are left alone.
pub fn remove_stale_temps_of(path: &Path) -> Result<usize, PathError> {
    let dir = match path.parent() {
        Some(parent) if !parent.as_os_str().is_empty() => parent,
        _ => Path::new("."),
    };
    let prefix = temp_prefix(path);
    let entries = match fs::read_dir(dir) {
        Ok(entries) => entries,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(0),
        Err(e) => return Err(PathError::new(dir, e)),
    };
    let mut removed = 0;
    for entry in entries {
        let entry = entry.map_err(|e| PathError::new(dir, e))?;
        let name = entry.file_name();
        // The random part is 6 characters: `.tmp-a.txt-XXXXXX` is a temp of `a.txt`, not of
        // `a`, whose prefix `.tmp-a-` it does not share.
        let stale = name
            .to_str()
            .and_then(|n| n.strip_prefix(prefix.as_str()))
            .is_some_and(|rest| rest.len() == 6);
        if stale && entry.file_type().is_ok_and(|t| t.is_file()) {
            let p = entry.path();
            fs::remove_file(&p).map_err(|e| PathError::new(&p, e))?;
            removed += 1;
        }
    }
    Ok(removed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn stale_temps_are_removed_and_outputs_kept() {
        let dir = tempfile::tempdir().expect("tempdir");
        let sub = dir.path().join("a/b");
        fs::create_dir_all(&sub).expect("mkdir");
        write_bytes_atomic(&sub.join("keep.png"), b"x").expect("write");
        fs::write(sub.join(".tmp-abc"), b"partial").expect("write temp");
        fs::write(dir.path().join(".tmp-def"), b"partial").expect("write temp");
        assert_eq!(remove_stale_temps(dir.path()).expect("clean"), 2);
        assert!(sub.join("keep.png").is_file());
        assert!(!sub.join(".tmp-abc").exists());
        assert_eq!(
            remove_stale_temps(&dir.path().join("missing")).expect("clean"),
            0
        );
    }

    #[test]
    fn a_files_stale_temps_are_removed_and_no_others() {
        let dir = tempfile::tempdir().expect("tempdir");
        let target = dir.path().join("det.txt");
        let mut killed = AtomicFile::create(&target).expect("create");
        killed.file_mut().write_all(b"partial").expect("write");
        // What SIGKILL leaves: the temp file, never committed or dropped.
        let (_, temp) = killed.tmp.keep().expect("keep");
        let name = temp
            .file_name()
            .expect("name")
            .to_string_lossy()
            .into_owned();
        assert!(name.starts_with(".tmp-det.txt-"), "{name}");
        for other in [
            ".tmp-det-abcdef",
            ".tmp-det.txt.bak-abcdef",
            ".tmp-x-abcdef",
        ] {
            fs::write(dir.path().join(other), b"other").expect("write");
        }
        assert_eq!(remove_stale_temps_of(&target).expect("clean"), 1);
        assert!(!temp.exists());
        assert_eq!(fs::read_dir(dir.path()).expect("list").count(), 3);
        assert_eq!(
            remove_stale_temps_of(&dir.path().join("missing/x.txt")).expect("clean"),
            0
        );
    }

    #[cfg(unix)]
    #[test]
    fn written_files_are_readable_by_others() {
        use std::os::unix::fs::PermissionsExt;
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("out.txt");
        write_bytes_atomic(&path, b"x").expect("write");
        let mode = fs::metadata(&path).expect("metadata").permissions().mode();
        assert_eq!(mode & 0o777, 0o644);
    }

    #[test]
    fn failed_write_leaves_previous_file_intact() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("out.txt");
        write_bytes_atomic(&path, b"first").expect("first write");
        let result = write_atomic(&path, |w| {
            w.write_all(b"partial")?;
            Err(io::Error::other("interrupted"))
        });
        assert!(result.is_err());
        assert_eq!(fs::read(&path).expect("read"), b"first");
        let leftovers: Vec<_> = fs::read_dir(dir.path())
            .expect("read_dir")
            .filter_map(Result::ok)
            .filter(|e| e.file_name() != "out.txt")
            .collect();
        assert!(
            leftovers.is_empty(),
            "temp files left behind: {leftovers:?}"
        );
    }
}
