//! `trackletmapper eval REC --labels DIR…`: how good a stage's outputs are, against the
//! recording's ground truth (`gt/`) — the only stage that reads it.

use std::path::PathBuf;

use anyhow::{bail, Context};
use serde_json::json;

use trackletmapper::eval::labels::label_quality;
use trackletmapper::recording::Recording;

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Recording with ground truth (gt/).
    pub recording: PathBuf,
    /// Label datasets to grade (relative to the recording, or absolute), e.g. annotation/d0.
    #[arg(long, num_args = 1..)]
    pub labels: Vec<PathBuf>,
    /// Write the figures as JSON (default: print only).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let rec = Recording::open(&args.recording)?;
    if !rec.has_ground_truth() {
        bail!(
            "{}: has no ground truth (gt/); eval compares against it",
            args.recording.display()
        );
    }
    if args.labels.is_empty() {
        bail!("nothing to evaluate: pass --labels DIR");
    }
    let mut report = serde_json::Map::new();
    for dir in &args.labels {
        let path = if dir.is_absolute() {
            dir.clone()
        } else {
            rec.root.join(dir)
        };
        let q = label_quality(&rec, &path)
            .with_context(|| format!("grading labels {}", path.display()))?;
        println!("## labels {}\n\n{}", dir.display(), q.markdown());
        report.insert(dir.display().to_string(), json!(q));
    }
    if let Some(out) = &args.out {
        let text = serde_json::to_string_pretty(&json!({ "labels": report }))?;
        trackletmapper::fsutil::write_bytes_atomic(out, text.as_bytes())?;
    }
    Ok(())
}
