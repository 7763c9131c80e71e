//! # Stage runner: completion markers, wall time and peak memory
//!
//! Each stage has a name and a key (for a CLI stage, its argument list; otherwise the
//! values it depends on). After the stage succeeds, `OUT/stages/<name>.json` is written
//! atomically with the key, the wall time and the peak RSS. A rerun skips a stage whose
//! marker holds the same key — but only up to the first stage that has to run: once one
//! stage runs again, every later stage runs too, because its inputs may have changed. A
//! stage that is cut off leaves no marker, so it is redone (stages resume on their own
//! where they can: training from its checkpoint, mapping from its shards).
//!
//! Peak memory per stage: the kernel's high-water mark `VmHWM` of this process
//! (`/proc/self/status`), reset before each stage by writing `5` to `/proc/self/clear_refs`
//! (Linux ≥ 4.0). Where the reset is refused, the figure is the process's peak so far and
//! the marker says so (`peak_rss_scope: "process"`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::DemoError;

/// What a completed stage left behind (`OUT/stages/<name>.json`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageMarker {
    pub name: String,
    pub key: String,
    /// Wall time of the run that completed it, s (to the millisecond).
    pub seconds: f64,
    /// Peak resident set size during the stage, MiB.
    pub peak_rss_mib: f64,
    /// `"stage"` (high-water mark reset before the stage) or `"process"`.
    pub peak_rss_scope: String,
    /// Unix time of completion.
    pub finished_unix: u64,
}

/// One stage of this run: its marker and whether it ran now or was skipped.
#[derive(Clone, Debug, Serialize)]
pub struct StageRecord {
    pub marker: StageMarker,
    pub skipped: bool,
}

/// Runs stages in order with markers under `OUT/stages/`.
pub struct StageRunner {
    dir: PathBuf,
    total: usize,
    done: usize,
    /// Set once a stage ran: every later stage runs too.
    invalidated: bool,
    pub records: Vec<StageRecord>,
    /// Peak RSS of the whole process (MiB), over every stage so far.
    pub process_peak_rss_mib: f64,
}

/// `VmHWM` of this process in MiB, if the kernel reports it.
pub fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// Resets the high-water mark to the current RSS; `false` where the kernel refuses.
fn reset_peak_rss() -> bool {
    std::fs::write("/proc/self/clear_refs", b"5").is_ok()
}

impl StageRunner {
    pub fn new(out: &Path, total: usize) -> Result<StageRunner, DemoError> {
        let dir = out.join("stages");
        std::fs::create_dir_all(&dir).map_err(|e| DemoError::file(&dir, e))?;
        Ok(StageRunner {
            dir,
            total,
            done: 0,
            invalidated: false,
            records: Vec::new(),
            process_peak_rss_mib: 0.0,
        })
    }

    pub fn marker_path(&self, name: &str) -> PathBuf {
        self.dir.join(format!("{name}.json"))
    }

    /// True once a stage of this run has run (not been skipped): later stages' inputs may
    /// have changed, so their own partial state (a training checkpoint) is stale.
    pub fn upstream_ran(&self) -> bool {
        self.invalidated
    }

    /// Whether `name` with `key` would be skipped now.
    pub fn would_skip(&self, name: &str, key: &str) -> bool {
        !self.invalidated && self.complete(name, key).is_some()
    }

    /// The marker of `name` if it is complete with `key`.
    pub fn complete(&self, name: &str, key: &str) -> Option<StageMarker> {
        let text = std::fs::read_to_string(self.marker_path(name)).ok()?;
        let marker: StageMarker = serde_json::from_str(&text).ok()?;
        (marker.key == key).then_some(marker)
    }

    /// Runs stage `name` (or skips it, see the module doc), printing `[i/n] name`.
    pub fn run<E>(
        &mut self,
        name: &str,
        key: &str,
        work: impl FnOnce() -> Result<(), E>,
    ) -> Result<(), E>
    where
        E: From<DemoError>,
    {
        self.done += 1;
        let head = format!("[{}/{}] {name}", self.done, self.total);
        if !self.invalidated {
            if let Some(marker) = self.complete(name, key) {
                println!(
                    "{head}: complete ({:.1} s earlier), skipped",
                    marker.seconds
                );
                self.records.push(StageRecord {
                    marker,
                    skipped: true,
                });
                return Ok(());
            }
        }
        self.invalidated = true;
        println!("{head}");
        let before = peak_rss_mib().unwrap_or(0.0);
        self.process_peak_rss_mib = self.process_peak_rss_mib.max(before);
        let scope = if reset_peak_rss() { "stage" } else { "process" };
        let start = Instant::now();
        work()?;
        // Milliseconds: a short decimal reads back from the marker bit for bit, so a rerun
        // that skips every stage reports the same figures (totals included).
        let seconds = (start.elapsed().as_secs_f64() * 1000.0).round() / 1000.0;
        let peak = peak_rss_mib().unwrap_or(0.0);
        self.process_peak_rss_mib = self.process_peak_rss_mib.max(peak);
        let marker = StageMarker {
            name: name.to_string(),
            key: key.to_string(),
            seconds,
            peak_rss_mib: peak,
            peak_rss_scope: scope.to_string(),
            finished_unix: std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_secs()),
        };
        let path = self.marker_path(name);
        let json = serde_json::to_vec_pretty(&marker)
            .map_err(|e| DemoError::file(&path, format!("serialising the marker: {e}")))?;
        crate::fsutil::write_bytes_atomic(&path, &json).map_err(DemoError::from)?;
        println!("{head}: done in {seconds:.1} s, peak RSS {peak:.0} MiB");
        self.records.push(StageRecord {
            marker,
            skipped: false,
        });
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn skips_a_complete_prefix_and_redoes_from_the_first_incomplete_stage() {
        let dir = tempfile::tempdir().unwrap();
        let ran = std::cell::RefCell::new(Vec::new());
        let pass = |runner: &mut StageRunner, keys: [&str; 3]| {
            for (name, key) in ["a", "b", "c"].into_iter().zip(keys) {
                runner
                    .run(name, key, || {
                        ran.borrow_mut().push(name.to_string());
                        Ok::<(), DemoError>(())
                    })
                    .unwrap();
            }
        };
        pass(
            &mut StageRunner::new(dir.path(), 3).unwrap(),
            ["1", "1", "1"],
        );
        assert_eq!(*ran.borrow(), ["a", "b", "c"]);
        ran.borrow_mut().clear();
        pass(
            &mut StageRunner::new(dir.path(), 3).unwrap(),
            ["1", "1", "1"],
        );
        assert!(ran.borrow().is_empty(), "all complete: {:?}", ran.borrow());
        // b's key changes: b and everything after it run again, a does not.
        pass(
            &mut StageRunner::new(dir.path(), 3).unwrap(),
            ["1", "2", "1"],
        );
        assert_eq!(*ran.borrow(), ["b", "c"]);
        ran.borrow_mut().clear();
        // A deleted marker is redone (and what follows).
        std::fs::remove_file(dir.path().join("stages/c.json")).unwrap();
        pass(
            &mut StageRunner::new(dir.path(), 3).unwrap(),
            ["1", "2", "1"],
        );
        assert_eq!(*ran.borrow(), ["c"]);
    }

    #[test]
    fn a_failed_stage_leaves_no_marker() {
        let dir = tempfile::tempdir().unwrap();
        let mut runner = StageRunner::new(dir.path(), 1).unwrap();
        let r = runner.run("x", "k", || Err(DemoError::Other("boom".into())));
        assert!(r.is_err());
        assert!(!runner.marker_path("x").exists());
    }

    #[test]
    fn peak_rss_is_read_from_proc() {
        let peak = peak_rss_mib().unwrap();
        assert!(peak > 0.0 && peak < 1.0e6, "{peak}");
    }
}
