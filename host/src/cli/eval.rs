//! `trackletmapper eval REC --labels DIR…`: how good a stage's outputs are, against the
//! recording's ground truth (`gt/`) — the only stage that reads it.

use std::path::PathBuf;

use anyhow::{bail, Context};
use serde_json::json;

use trackletmapper::eval::bev::{bev_quality, table_h};
use trackletmapper::eval::labels::label_quality;
use trackletmapper::map::export;
use trackletmapper::recording::{read_mot, BevMap, Detection, MotClass, Recording};
use trackletmapper::track::metrics::{evaluate, MetricsConfig, TrackingMetrics};

/// Tracking metrics of one class, or of all (`None`) with boxes of different classes never
/// matched: each class's frames are moved to a range of their own, so the per-frame
/// matching never sees two classes together while ids and counts pool.
fn evaluate_per_class(
    gt: &[Detection],
    pred: &[Detection],
    class: Option<MotClass>,
) -> TrackingMetrics {
    let span = gt.iter().chain(pred).map(|d| d.frame).max().unwrap_or(0);
    let select = |rows: &[Detection]| -> Vec<Detection> {
        rows.iter()
            .filter(|d| class.is_none_or(|c| d.class == c.id()))
            .map(|d| Detection {
                frame: d.frame + span * (d.class.max(0) as u32),
                ..d.clone()
            })
            .collect()
    };
    evaluate(&select(gt), &select(pred), &MetricsConfig::default())
}

#[derive(Debug, clap::Args)]
pub struct EvalArgs {
    /// Recording with ground truth (gt/).
    pub recording: PathBuf,
    /// Label datasets to grade (relative to the recording, or absolute), e.g. annotation/d0.
    #[arg(long, num_args = 1..)]
    pub labels: Vec<PathBuf>,
    /// MOT track files to grade against gt/tracks.txt (relative to the recording, or
    /// absolute), per class, e.g. annotation/tracks.txt.
    #[arg(long, num_args = 1..)]
    pub tracks: Vec<PathBuf>,
    /// Map directories (`trackletmapper map`) to grade against gt/bev.png: per-class IoU,
    /// precision and recall over the observed cells (the paper's Table H).
    #[arg(long, num_args = 1..)]
    pub map: Vec<PathBuf>,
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
    if args.labels.is_empty() && args.tracks.is_empty() && args.map.is_empty() {
        bail!("nothing to evaluate: pass --labels DIR, --tracks FILE and/or --map DIR");
    }
    let resolve = |p: &PathBuf| {
        if p.is_absolute() {
            p.clone()
        } else {
            rec.root.join(p)
        }
    };
    let mut report = serde_json::Map::new();
    for dir in &args.labels {
        let path = resolve(dir);
        let q = label_quality(&rec, &path)
            .with_context(|| format!("grading labels {}", path.display()))?;
        println!("## labels {}\n\n{}", dir.display(), q.markdown());
        report.insert(dir.display().to_string(), json!(q));
    }
    let mut tracking = serde_json::Map::new();
    if !args.tracks.is_empty() {
        let gt = rec.gt_tracks()?;
        for file in &args.tracks {
            let pred = read_mot(&resolve(file))?;
            let mut per_class = serde_json::Map::new();
            println!("## tracks {}\n\n| class | MOTA % | MOTP (1−IoU) | IDF1 % | ID switches | HOTA % |\n|---|---:|---:|---:|---:|---:|", file.display());
            for (name, class) in [
                ("pedestrian", Some(MotClass::Pedestrian)),
                ("vehicle", Some(MotClass::Car)),
                ("all", None),
            ] {
                let m = evaluate_per_class(&gt, &pred, class);
                println!(
                    "| {name} | {:.2} | {:.4} | {:.2} | {} | {:.2} |",
                    100.0 * m.mota,
                    m.motp,
                    100.0 * m.idf1,
                    m.id_switches,
                    100.0 * m.hota
                );
                per_class.insert(name.to_string(), json!(m));
            }
            println!();
            tracking.insert(file.display().to_string(), json!(per_class));
        }
    }
    let mut maps = serde_json::Map::new();
    if !args.map.is_empty() {
        let gt = rec.gt_bev()?;
        for dir in &args.map {
            let ids = BevMap::read(
                &dir.join(export::files::BEV_TOML),
                &dir.join(export::files::BEV_TRAIN_IDS),
            )?;
            let q = bev_quality(&ids, &gt);
            println!(
                "## map {} ({} observed cells, {:.1} % agree with gt/bev.png)\n\n{}\n",
                dir.display(),
                q.compared_cells,
                100.0 * q.agreement,
                table_h(&dir.display().to_string(), &q)
            );
            maps.insert(dir.display().to_string(), json!(q));
        }
    }
    if let Some(out) = &args.out {
        let text = serde_json::to_string_pretty(
            &json!({ "labels": report, "tracking": tracking, "maps": maps }),
        )?;
        trackletmapper::fsutil::write_bytes_atomic(out, text.as_bytes())?;
    }
    Ok(())
}
