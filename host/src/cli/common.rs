//! What every stage subcommand shares: `--threads` and `--quiet` ([`CommonArgs`], flattened
//! into each stage's arguments), the worker pool they size, the one progress-bar style, and
//! reading a stage's TOML configuration file.
//!
//! Kept in one place so the stages cannot drift apart: a user learns `--threads 2 --quiet`
//! once and it means the same everywhere (for the ONNX Runtime stages `--threads` also sets
//! the intra-op threads, which is where their work runs), and scripts that parse the bars'
//! absence under `--quiet` see the same behaviour from every stage.

use std::path::Path;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};
use serde::de::DeserializeOwned;

/// The options every stage takes. `global`, so that `import kitti … --threads 2` works
/// after the nested subcommand too.
#[derive(Debug, Clone, Copy, Default, clap::Args)]
pub struct CommonArgs {
    /// Worker threads (0 = all cores). For the ONNX Runtime stages (detect, segment, eval,
    /// coproc REC, map --model) also the model's intra-op threads.
    #[arg(long, default_value_t = 0, global = true, value_name = "N")]
    pub threads: usize,
    /// No progress bars (errors and the final summary still print).
    #[arg(long, global = true)]
    pub quiet: bool,
}

impl CommonArgs {
    /// Runs `stage` on a pool of `--threads` workers (the global pool, all cores, for 0),
    /// so every rayon loop of the stage uses the count the user asked for.
    pub fn install<T: Send>(
        &self,
        stage: impl FnOnce() -> anyhow::Result<T> + Send,
    ) -> anyhow::Result<T> {
        if self.threads == 0 {
            return stage();
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(self.threads)
            .build()
            .context("building the thread pool")?;
        pool.install(stage)
    }

    /// The progress bar of a stage step: `what` in front, the step's name (set by the
    /// library through `Progress::step`, or by the caller) behind. Hidden under `--quiet`.
    pub fn bar(&self, len: u64, what: &str) -> ProgressBar {
        if self.quiet {
            return ProgressBar::hidden();
        }
        ProgressBar::new(len)
            .with_style(style())
            .with_prefix(what.to_string())
    }

    /// The arguments that pass these options on to an in-process stage command (`demo`).
    pub fn to_args(self) -> Vec<String> {
        let mut args = vec!["--threads".to_string(), self.threads.to_string()];
        if self.quiet {
            args.push("--quiet".into());
        }
        args
    }
}

fn style() -> ProgressStyle {
    // The template is a constant: it parses (the unit test below), so the fallback is
    // only a guard against a future typo, never a panic.
    ProgressStyle::with_template(TEMPLATE).unwrap_or_else(|_| ProgressStyle::default_bar())
}

const TEMPLATE: &str = "{prefix:>9} {bar:40} {pos}/{len} [{elapsed_precise}<{eta_precise}] {msg}";

/// A stage's TOML configuration: every key optional (the type's serde defaults), an error
/// naming the file, the line and column, and what is wrong.
pub fn read_config<T: DeserializeOwned + Default>(path: Option<&Path>) -> anyhow::Result<T> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("{}: cannot read", path.display()))?;
    toml::from_str::<T>(&text).map_err(|e| {
        anyhow::anyhow!(
            "{}: {}: {}",
            path.display(),
            trackletmapper::recording::calib_toml_location(&text, &e),
            e.message()
        )
    })
}

/// `--out` with one recording, or each recording's own `REC/default_dir`.
pub fn out_per_recording(
    out: Option<&Path>,
    recordings: &[std::path::PathBuf],
    default_dir: &str,
) -> anyhow::Result<Vec<std::path::PathBuf>> {
    if out.is_some() && recordings.len() > 1 {
        anyhow::bail!(
            "--out takes one recording; without it each recording gets REC/{default_dir}"
        );
    }
    Ok(recordings
        .iter()
        .map(|r| out.map_or_else(|| r.join(default_dir), Path::to_path_buf))
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_bar_template_parses() {
        assert!(ProgressStyle::with_template(TEMPLATE).is_ok());
    }

    #[test]
    fn quiet_hides_the_bar() {
        let quiet = CommonArgs {
            threads: 0,
            quiet: true,
        };
        assert!(quiet.bar(3, "x").is_hidden());
    }

    #[test]
    fn threads_size_the_pool() {
        let two = CommonArgs {
            threads: 2,
            quiet: false,
        };
        let n = two.install(|| Ok(rayon::current_num_threads())).unwrap();
        assert_eq!(n, 2);
    }

    #[test]
    fn out_takes_one_recording() {
        let recs = vec!["a".into(), "b".into()];
        assert!(out_per_recording(Some(Path::new("o")), &recs, "annotation").is_err());
        let outs = out_per_recording(None, &recs, "annotation").unwrap();
        assert_eq!(outs[1], Path::new("b/annotation"));
    }
}
