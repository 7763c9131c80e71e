//! `trackletmapper eval REC [--model M.onnx…] [--predictions DIR…] [--labels DIR…] [--tracks
//! FILE…] [--map DIR…] [--routes ROUTES.json… [--routes-map MAP]] [--out DIR]`: how good a
//! stage's outputs are, against the recording's ground truth (`gt/`) — the only stage that
//! reads it — or a user's label directory (`--gt`).

use std::path::PathBuf;

use anyhow::{bail, Context};
use serde_json::json;

use trackletmapper::eval::bev::{bev_quality, table_h};
use trackletmapper::eval::images::{
    image_iou, iou_table, write_confusion, GroundTruth, ImageEval, Predictions,
};
use trackletmapper::eval::labels::label_quality;
use trackletmapper::eval::routes::{render_route_safety, route_safety};
use trackletmapper::map::export;
use trackletmapper::plan::route::PlanReport;
use trackletmapper::recording::{read_mot, write_png, BevMap, Detection, MotClass, Recording};
use trackletmapper::segment::infer::{parse_class_map, Segmenter};
use trackletmapper::track::metrics::{evaluate, MetricsConfig, TrackingMetrics};

use super::common::CommonArgs;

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
    /// Recording to grade against: its gt/ (or --gt for image IoU).
    #[arg(value_name = "REC")]
    pub recording: PathBuf,
    /// ONNX models whose predictions to grade: image IoU per class and mean, confusion
    /// matrix (each with its MODEL.json sidecar if it has one).
    #[arg(long, num_args = 1..)]
    pub model: Vec<PathBuf>,
    /// For models with K ≠ 4 outputs: K comma-separated train ids (255 drop).
    #[arg(long)]
    pub class_map: Option<String>,
    /// Directories of train-id PNGs to grade as predictions (image IoU), relative to the
    /// recording or absolute, e.g. segmentation/labels or annotation/d1.
    #[arg(long, num_args = 1..)]
    pub predictions: Vec<PathBuf>,
    /// Ground truth for image IoU: a Cityscapes-style train-id directory (labels/ or flat,
    /// {frame:06}.png) instead of the recording's gt/labels.
    #[arg(long)]
    pub gt: Option<PathBuf>,
    /// Grade every n-th frame for image IoU.
    #[arg(long, default_value_t = 1)]
    pub stride: usize,
    /// Label datasets to grade (relative to the recording, or absolute), e.g. annotation/d0:
    /// precision, recall and share per class and per annotation source.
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
    /// routes.json files of `trackletmapper plan` to grade against gt/bev.png: the share of
    /// each route's length on true road (crossings excluded), on obstacles, and on cells
    /// the planning map had not observed (that map is the one routes.json records as
    /// map.source); with --out, a picture routes-NAME.png.
    #[arg(long, num_args = 1..)]
    pub routes: Vec<PathBuf>,
    /// The map the --routes were planned on, if it is no longer at routes.json's
    /// map.source: a map directory or map_server YAML, of the kind routes.json records
    /// (checked against its recorded size and origin).
    #[arg(long, value_name = "MAP", requires = "routes")]
    pub routes_map: Option<PathBuf>,
    /// Output directory: eval.json, eval.md, the confusion matrices (CSV + PNG) and the
    /// route pictures.
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// `--threads` is also ONNX Runtime's intra-op thread count (0 = its default: all cores).
    #[command(flatten)]
    pub common: CommonArgs,
}

/// A file-name-safe name for a graded thing.
fn stem(p: &std::path::Path) -> String {
    let s: String = p
        .to_string_lossy()
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.' {
                c
            } else {
                '_'
            }
        })
        .collect();
    s.trim_matches('_').to_string()
}

pub fn run(args: EvalArgs) -> anyhow::Result<()> {
    let rec = Recording::open(&args.recording)?;
    let images = !args.model.is_empty() || !args.predictions.is_empty();
    if !images
        && args.labels.is_empty()
        && args.tracks.is_empty()
        && args.map.is_empty()
        && args.routes.is_empty()
    {
        bail!("nothing to evaluate: pass --model M.onnx, --predictions DIR, --labels DIR, --tracks FILE, --map DIR and/or --routes ROUTES.json");
    }
    let needs_gt = !args.labels.is_empty()
        || !args.tracks.is_empty()
        || !args.map.is_empty()
        || !args.routes.is_empty()
        || (images && args.gt.is_none());
    if needs_gt && !rec.has_ground_truth() {
        bail!(
            "{}: has no ground truth (gt/); eval compares against it (for image IoU, --gt DIR takes your own label directory)",
            args.recording.display()
        );
    }
    let resolve = |p: &PathBuf| {
        if p.is_absolute() {
            p.clone()
        } else {
            rec.root.join(p)
        }
    };
    if let Some(out) = &args.out {
        std::fs::create_dir_all(out)
            .with_context(|| format!("{}: cannot create", out.display()))?;
        trackletmapper::fsutil::remove_stale_temps(out)?;
    }
    let mut md = format!("# Evaluation of {}\n\n", args.recording.display());

    let gt = match &args.gt {
        Some(d) => GroundTruth::Dir(resolve(d)),
        None => GroundTruth::Recording,
    };
    let mut image_rows: Vec<(String, ImageEval)> = Vec::new();
    let class_map = args.class_map.as_deref().map(parse_class_map).transpose()?;
    for model in &args.model {
        let mut seg = Segmenter::load(model, None, class_map.clone(), args.common.threads)?;
        let e = image_iou(&rec, Predictions::Model(&mut seg), &gt, args.stride, &|| {})
            .with_context(|| format!("grading model {}", model.display()))?;
        image_rows.push((model.display().to_string(), e));
    }
    for dir in &args.predictions {
        let e = image_iou(
            &rec,
            Predictions::Labels(resolve(dir)),
            &gt,
            args.stride,
            &|| {},
        )
        .with_context(|| format!("grading predictions {}", dir.display()))?;
        image_rows.push((dir.display().to_string(), e));
    }
    let mut image_json = serde_json::Map::new();
    if !image_rows.is_empty() {
        let rows: Vec<(String, &ImageEval)> =
            image_rows.iter().map(|(n, e)| (n.clone(), e)).collect();
        md.push_str(&format!("## Image IoU (%)\n\n{}\n", iou_table(&rows)));
        for (name, e) in &image_rows {
            if let Some(out) = &args.out {
                write_confusion(out, &stem(std::path::Path::new(name)), &e.confusion)?;
            }
            image_json.insert(name.clone(), json!(e));
        }
    }

    let mut report = serde_json::Map::new();
    for dir in &args.labels {
        let path = resolve(dir);
        let q = label_quality(&rec, &path)
            .with_context(|| format!("grading labels {}", path.display()))?;
        md.push_str(&format!(
            "## labels {}\n\n{}\n",
            dir.display(),
            q.markdown()
        ));
        report.insert(dir.display().to_string(), json!(q));
    }
    let mut tracking = serde_json::Map::new();
    if !args.tracks.is_empty() {
        let gt = trackletmapper::eval::truth::tracks(&rec)?;
        for file in &args.tracks {
            let pred = read_mot(&resolve(file))?;
            let mut per_class = serde_json::Map::new();
            md.push_str(&format!("## tracks {}\n\n| class | MOTA % | MOTP (1−IoU) | IDF1 % | ID switches | HOTA % |\n|---|---:|---:|---:|---:|---:|\n", file.display()));
            for (name, class) in [
                ("pedestrian", Some(MotClass::Pedestrian)),
                ("vehicle", Some(MotClass::Car)),
                ("all", None),
            ] {
                let m = evaluate_per_class(&gt, &pred, class);
                md.push_str(&format!(
                    "| {name} | {:.2} | {:.4} | {:.2} | {} | {:.2} |\n",
                    100.0 * m.mota,
                    m.motp,
                    100.0 * m.idf1,
                    m.id_switches,
                    100.0 * m.hota
                ));
                per_class.insert(name.to_string(), json!(m));
            }
            md.push('\n');
            tracking.insert(file.display().to_string(), json!(per_class));
        }
    }
    let mut maps = serde_json::Map::new();
    if !args.map.is_empty() {
        let gt = trackletmapper::eval::truth::bev(&rec)?;
        for dir in &args.map {
            let ids = BevMap::read(
                &dir.join(export::files::BEV_TOML),
                &dir.join(export::files::BEV_TRAIN_IDS),
            )?;
            let q = bev_quality(&ids, &gt);
            md.push_str(&format!(
                "## map {} ({} observed cells, {:.1} % agree with gt/bev.png)\n\n{}\n\n",
                dir.display(),
                q.compared_cells,
                100.0 * q.agreement,
                table_h(&dir.display().to_string(), &q)
            ));
            maps.insert(dir.display().to_string(), json!(q));
        }
    }
    let mut routes = serde_json::Map::new();
    let mut summaries = Vec::new();
    if !args.routes.is_empty() {
        let gt = trackletmapper::eval::truth::bev(&rec)?;
        for file in &args.routes {
            let report = PlanReport::read(file)?;
            let grid = report.planning_grid(file, args.routes_map.as_deref())?;
            let map_used = args
                .routes_map
                .clone()
                .unwrap_or_else(|| report.map.source.clone());
            let observed = |x: f64, y: f64| grid.observed_at(x, y);
            let safety = route_safety(&gt, &observed, &report.routes);
            let summary = format!("routes {}: {}", file.display(), safety.summary());
            md.push_str(&format!(
                "## routes {} (planned on {})\n\n{}\n\n{}\n",
                file.display(),
                map_used.display(),
                safety.summary(),
                safety.markdown()
            ));
            let mut entry = serde_json::Map::new();
            entry.insert("map".into(), json!(map_used));
            if let Some(out) = &args.out {
                let name = format!("routes-{}.png", stem(file));
                let img = render_route_safety(&gt, &observed, &report.routes);
                write_png(&out.join(&name), &img)?;
                entry.insert("picture".into(), json!(name));
            }
            if let serde_json::Value::Object(fields) = json!(safety) {
                entry.extend(fields);
            }
            routes.insert(file.display().to_string(), serde_json::Value::Object(entry));
            summaries.push(summary);
        }
    }
    print!("{md}");
    for s in &summaries {
        println!("{s}");
    }
    if let Some(out) = &args.out {
        let text = serde_json::to_string_pretty(&json!({
            "recording": args.recording,
            "images": image_json,
            "labels": report,
            "tracking": tracking,
            "maps": maps,
            "routes": routes,
        }))?;
        trackletmapper::fsutil::write_bytes_atomic(&out.join("eval.json"), text.as_bytes())?;
        trackletmapper::fsutil::write_bytes_atomic(&out.join("eval.md"), md.as_bytes())?;
    }
    Ok(())
}
