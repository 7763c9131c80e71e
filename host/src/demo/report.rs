//! # The report: figures, `report.json`, `report.md`, `report.html`
//!
//! [`collect`] reads what the stages wrote — the `eval` stage's `eval.json` files, the plan's
//! `routes.json`, the replay's `replay.json`, the pictures' index, the stage markers — into
//! one [`Figures`] value (`report.json`, what the end-to-end test reads). [`markdown`] turns
//! it into the report, and [`super::html`] into its HTML twin. Nothing here measures anew:
//! the report shows what the stages measured, so a reader can rerun any stage and compare;
//! a figure over several runs pools the counts the stages wrote for each (the models'
//! confusion matrices, the label datasets' pixel counts).
//!
//! The paper's own figures (Table 1 and the labelled-pixel shares) are constants taken
//! from the paper's source (`trackletmapper.tex`: Table `tab:results`, and the
//! "53 % / 70 % / 87 %" of its appendix); a test checks them against that file where it
//! is present.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use serde_json::Value;

use super::config::DemoConfig;
use super::stages::StageRecord;
use super::DemoError;
use crate::segment::metrics::Confusion;

/// The paper's Table 1 rows we reproduce: IoU % of Road, Pedestrian, Crossing, Obstacle, mean
/// (Zürn et al., CoRL 2022, Table 1, rows "Ego", "Ego + Tracklets", "Map Reprojection").
pub const PAPER_TABLE1: [(&str, [f64; 5]); 3] = [
    ("Ego", [0.0, 37.3, 0.0, 85.8, 30.8]),
    ("Ego + Tracklets", [35.9, 67.5, 43.4, 88.3, 58.8]),
    ("Map Reprojection", [38.4, 69.2, 48.2, 85.9, 60.4]),
];
/// The paper's labelled-pixel shares of ego, ego + tracklets (D0) and the map (D1), %
/// (supplementary material, "On the Fraction of Annotated Pixels").
pub const PAPER_SHARES: [f64; 3] = [53.0, 70.0, 87.0];
/// The three models / label datasets, in the paper's order.
pub const MODELS: [&str; 3] = ["ego", "d0", "d1"];
/// The label datasets of a held-out run (no D1: the map is built from the training runs).
pub const HELDOUT_LABELS: [&str; 2] = ["ego", "d0"];
/// Table 1 and Table H column order (the paper's): train ids of Road, Pedestrian, Crossing,
/// Obstacle.
pub const PAPER_CLASS_ORDER: [usize; 4] = [1, 2, 3, 0];
pub const CLASS_NAMES: [&str; 4] = ["obstacle", "road", "pedestrian", "crossing"];

/// Where everything of a demo run lives, relative to `OUT`, and which of the world's runs
/// train (`split = "train"`) and which are held out (`split = "eval"`).
#[derive(Clone, Debug)]
pub struct Layout {
    pub out: PathBuf,
    pub train_runs: Vec<String>,
    pub eval_runs: Vec<String>,
}

impl Layout {
    /// The layout of `world`'s demo under `out`; the world needs a run of each split.
    pub fn new(out: &Path, world: &crate::synth::World) -> Result<Layout, DemoError> {
        let of_split = |split: &str| -> Vec<String> {
            world
                .runs
                .iter()
                .filter(|r| r.split == split)
                .map(|r| r.name.clone())
                .collect()
        };
        let layout = Layout {
            out: out.to_path_buf(),
            train_runs: of_split("train"),
            eval_runs: of_split("eval"),
        };
        if layout.train_runs.is_empty() || layout.eval_runs.is_empty() {
            return Err(DemoError::Other(format!(
                "world {:?}: the demo needs runs with split = \"train\" and with split = \"eval\", found {:?}",
                world.name,
                world
                    .runs
                    .iter()
                    .map(|r| format!("{} ({})", r.name, r.split))
                    .collect::<Vec<_>>()
            )));
        }
        Ok(layout)
    }
    pub fn data(&self) -> PathBuf {
        self.out.join("data")
    }
    pub fn run(&self, name: &str) -> PathBuf {
        self.data().join(name)
    }
    /// The training runs' recordings.
    pub fn train_recordings(&self) -> Vec<PathBuf> {
        self.train_runs.iter().map(|r| self.run(r)).collect()
    }
    /// The held-out runs' recordings.
    pub fn eval_recordings(&self) -> Vec<PathBuf> {
        self.eval_runs.iter().map(|r| self.run(r)).collect()
    }
    /// The first training run (sample pictures, Table H's ground-truth map).
    pub fn train_run(&self) -> PathBuf {
        self.run(self.train_runs.first().map_or("train", |s| s.as_str()))
    }
    /// The first held-out run (sample pictures, the onboard replay).
    pub fn eval_run(&self) -> PathBuf {
        self.run(self.eval_runs.first().map_or("eval", |s| s.as_str()))
    }
    /// `eval --out` of a held-out run (models, labels, tracks).
    pub fn heldout_eval_dir(&self, run: &str) -> PathBuf {
        self.eval_dir(&format!("heldout/{run}"))
    }
    /// `eval --out` of a training run (labels; Table H on the first).
    pub fn train_eval_dir(&self, run: &str) -> PathBuf {
        self.eval_dir(&format!("train/{run}"))
    }
    pub fn model(&self, name: &str) -> PathBuf {
        self.out.join(format!("models/{name}.onnx"))
    }
    pub fn map(&self, name: &str) -> PathBuf {
        self.out.join(format!("maps/{name}"))
    }
    pub fn eval_dir(&self, name: &str) -> PathBuf {
        self.out.join(format!("eval/{name}"))
    }
    pub fn plan_dir(&self) -> PathBuf {
        self.out.join("plan")
    }
    pub fn replay_json(&self) -> PathBuf {
        self.out.join("replay/replay.json")
    }
    pub fn pictures_dir(&self) -> PathBuf {
        self.out.join("pictures")
    }
    pub fn synth_json(&self) -> PathBuf {
        self.out.join("data/synth.json")
    }
}

/// One synthesised run (from `synth`'s summary).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunInfo {
    pub name: String,
    pub split: String,
    pub camera_frames: usize,
    pub lidar_scans: usize,
    pub detections: usize,
    pub gt_boxes: usize,
    pub distance_m: f64,
}

/// A picture of the report: path relative to OUT and its caption.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Picture {
    pub path: String,
    pub caption: String,
}

/// Per-class IoU (train-id order, fractions) and mean of one model on the held-out run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct ModelRow {
    pub model: String,
    pub iou: [Option<f64>; 4],
    pub miou: Option<f64>,
    pub frames: usize,
}

/// Precision / recall / share of one label dataset (fractions).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LabelRow {
    pub labels: String,
    pub share: f64,
    pub precision: [Option<f64>; 4],
    pub recall: [Option<f64>; 4],
}

/// Table H of one map (fractions, train-id order).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MapRow {
    pub map: String,
    pub iou: [f64; 4],
    pub precision: [f64; 4],
    pub recall: [f64; 4],
    pub compared_cells: u64,
    pub agreement: f64,
}

/// Image IoU of the three models on one held-out run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunModelRows {
    pub run: String,
    pub models: Vec<ModelRow>,
}

/// The label datasets of one run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RunLabelRows {
    pub run: String,
    pub split: String,
    pub labels: Vec<LabelRow>,
}

/// Tracking metrics of one class on one run (fractions; MOTP is 1 − IoU).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct TrackRow {
    pub run: String,
    pub class: String,
    pub mota: f64,
    pub motp: f64,
    pub idf1: f64,
    pub hota: f64,
    pub id_switches: u64,
}

/// One planned route.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RouteRow {
    pub start: [f64; 2],
    pub goal: [f64; 2],
    pub status: String,
    pub length_m: f64,
    pub straight_m: f64,
    pub cost: u64,
    pub expansions: u32,
}

/// Where the planned routes ran, against the true map (fractions of their total length).
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct RouteSafetyRow {
    pub length_m: f64,
    /// On true road outside crossings.
    pub road: f64,
    pub obstacle: f64,
    pub crossing: f64,
    /// On cells the D1 map had not observed.
    pub unobserved: f64,
    /// The picture of the routes over the true map, relative to OUT.
    pub picture: String,
}

/// One goal of the issue, measured.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Goal {
    pub goal: String,
    pub measured: String,
    pub pass: bool,
}

/// One stage's time and memory.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StageRow {
    pub name: String,
    pub seconds: f64,
    pub peak_rss_mib: f64,
    pub skipped_this_run: bool,
}

/// Everything the report shows (`report.json`).
#[derive(Clone, Debug, Serialize)]
pub struct Figures {
    pub profile: String,
    pub world: String,
    pub runs: Vec<RunInfo>,
    /// Image IoU on the held-out runs (their pixels pooled): ego, d0, d1.
    pub table1: Vec<ModelRow>,
    /// The same per held-out run.
    pub table1_per_run: Vec<RunModelRows>,
    /// Label datasets of the training runs (their pixels pooled): ego, d0, d1.
    pub labels: Vec<LabelRow>,
    /// Every run's label datasets (held-out runs: ego and d0).
    pub labels_per_run: Vec<RunLabelRows>,
    /// Table H: the map built with the D0 model, then with the D1 model.
    pub table_h: Vec<MapRow>,
    /// Tracks of each held-out run: pedestrian, vehicle, all.
    pub tracking: Vec<TrackRow>,
    pub routes: Vec<RouteRow>,
    /// The routes against the true map (`eval --routes`), length-weighted over all.
    pub route_safety: RouteSafetyRow,
    pub replay: Value,
    pub stages: Vec<StageRow>,
    /// Sum of the stages' wall times (as they were completed).
    pub total_seconds: f64,
    /// Largest per-stage peak RSS.
    pub peak_rss_mib: f64,
    /// Build time handed over by scripts/demo.sh (`--build-seconds`).
    pub build_seconds: Option<f64>,
    pub pictures: Vec<Picture>,
    pub goals: Vec<Goal>,
}

fn read_json(path: &Path) -> Result<Value, DemoError> {
    let text = std::fs::read_to_string(path).map_err(|e| DemoError::file(path, e))?;
    serde_json::from_str(&text).map_err(|e| DemoError::file(path, format!("not JSON: {e}")))
}

/// `v[key]` or an error naming the file and the key.
fn field<'v>(v: &'v Value, key: &str, file: &Path) -> Result<&'v Value, DemoError> {
    v.get(key)
        .ok_or_else(|| DemoError::file(file, format!("expected the field {key:?}")))
}

fn num(v: &Value, key: &str, file: &Path) -> Result<f64, DemoError> {
    field(v, key, file)?
        .as_f64()
        .ok_or_else(|| DemoError::file(file, format!("{key:?}: expected a number")))
}

/// The key `eval` used for a graded path: the path as it was passed.
pub fn eval_key(p: &Path) -> String {
    p.display().to_string()
}

/// The confusion counts `eval` wrote for `model` (`images[model].confusion`).
fn model_confusion(
    images: &Value,
    model: &Path,
    file: &Path,
) -> Result<(Confusion, usize), DemoError> {
    let e = field(images, &eval_key(model), file)?;
    let confusion: Confusion = serde_json::from_value(field(e, "confusion", file)?.clone())
        .map_err(|err| DemoError::file(file, format!("confusion of {}: {err}", model.display())))?;
    Ok((
        confusion,
        field(e, "frames", file)?.as_u64().unwrap_or(0) as usize,
    ))
}

fn model_row(name: &str, confusion: &Confusion, frames: usize) -> ModelRow {
    ModelRow {
        model: name.to_string(),
        iou: confusion.iou(),
        miou: confusion.miou(),
        frames,
    }
}

/// Pixel counts of one label dataset on one run, as `eval --labels` wrote them.
#[derive(Clone, Copy, Default)]
struct LabelCounts {
    pixels: u64,
    labelled: u64,
    /// Per class: labelled, correct, ground truth.
    classes: [[u64; 3]; 4],
}

impl LabelCounts {
    fn read(labels: &Value, name: &str, file: &Path) -> Result<LabelCounts, DemoError> {
        let key = format!("annotation/{name}");
        let q = field(labels, &key, file)?;
        let count = |v: &Value, k: &str| -> Result<u64, DemoError> {
            field(v, k, file)?
                .as_u64()
                .ok_or_else(|| DemoError::file(file, format!("{key}: {k:?}: expected a count")))
        };
        let mut c = LabelCounts {
            pixels: count(q, "pixels")?,
            labelled: count(q, "labelled")?,
            classes: [[0; 3]; 4],
        };
        if let Some(classes) = field(q, "classes", file)?.as_array() {
            for (slot, v) in c.classes.iter_mut().zip(classes) {
                *slot = [
                    count(v, "labelled")?,
                    count(v, "correct")?,
                    count(v, "ground_truth")?,
                ];
            }
        }
        Ok(c)
    }

    fn add(&mut self, o: &LabelCounts) {
        self.pixels += o.pixels;
        self.labelled += o.labelled;
        for (a, b) in self.classes.iter_mut().zip(&o.classes) {
            for (x, y) in a.iter_mut().zip(b) {
                *x += y;
            }
        }
    }

    fn row(&self, name: &str) -> LabelRow {
        let ratio = |a: u64, b: u64| (b > 0).then(|| a as f64 / b as f64);
        let mut row = LabelRow {
            labels: name.to_string(),
            share: ratio(self.labelled, self.pixels).unwrap_or(0.0),
            precision: [None; 4],
            recall: [None; 4],
        };
        for (k, [labelled, correct, truth]) in self.classes.iter().enumerate() {
            row.precision[k] = ratio(*correct, *labelled);
            row.recall[k] = ratio(*correct, *truth);
        }
        row
    }
}

fn map_row(maps: &Value, name: &str, dir: &Path, file: &Path) -> Result<MapRow, DemoError> {
    let q = field(maps, &eval_key(dir), file)?;
    let mut row = MapRow {
        map: name.to_string(),
        iou: [0.0; 4],
        precision: [0.0; 4],
        recall: [0.0; 4],
        compared_cells: field(q, "compared_cells", file)?.as_u64().unwrap_or(0),
        agreement: num(q, "agreement", file)?,
    };
    if let Some(classes) = field(q, "classes", file)?.as_array() {
        for (k, c) in classes.iter().enumerate().take(4) {
            row.iou[k] = num(c, "iou", file)?;
            row.precision[k] = num(c, "precision", file)?;
            row.recall[k] = num(c, "recall", file)?;
        }
    }
    Ok(row)
}

/// Reads every stage's outputs into the figures (module doc).
pub fn collect(
    layout: &Layout,
    config: &DemoConfig,
    world: &str,
    records: &[StageRecord],
    build_seconds: Option<f64>,
) -> Result<Figures, DemoError> {
    let runs: Vec<RunInfo> = {
        let p = layout.synth_json();
        serde_json::from_value(read_json(&p)?)
            .map_err(|e| DemoError::file(&p, format!("run summaries: {e}")))?
    };
    // Held-out runs: the models' confusion counts pooled over their frames, each run's
    // tracks, and their ego / D0 labels.
    let mut pooled = vec![(Confusion::new(), 0usize); MODELS.len()];
    let mut table1_per_run = Vec::new();
    let mut tracking = Vec::new();
    let mut labels_per_run = Vec::new();
    for run in &layout.eval_runs {
        let held = layout.heldout_eval_dir(run).join("eval.json");
        let held_v = read_json(&held)?;
        let images = field(&held_v, "images", &held)?;
        let mut models = Vec::new();
        for (m, (sum, frames)) in MODELS.iter().zip(pooled.iter_mut()) {
            let (c, n) = model_confusion(images, &layout.model(m), &held)?;
            sum.merge(&c);
            *frames += n;
            models.push(model_row(m, &c, n));
        }
        table1_per_run.push(RunModelRows {
            run: run.clone(),
            models,
        });
        let tracks = field(&held_v, "tracking", &held)?;
        let per_class = field(tracks, "annotation/tracks.txt", &held)?;
        for class in ["pedestrian", "vehicle", "all"] {
            let m = field(per_class, class, &held)?;
            tracking.push(TrackRow {
                run: run.clone(),
                class: class.to_string(),
                mota: num(m, "mota", &held)?,
                motp: num(m, "motp", &held)?,
                idf1: num(m, "idf1", &held)?,
                hota: num(m, "hota", &held)?,
                id_switches: field(m, "id_switches", &held)?.as_u64().unwrap_or(0),
            });
        }
        let labels_v = field(&held_v, "labels", &held)?;
        let labels = HELDOUT_LABELS
            .iter()
            .map(|m| Ok(LabelCounts::read(labels_v, m, &held)?.row(m)))
            .collect::<Result<Vec<_>, DemoError>>()?;
        labels_per_run.push(RunLabelRows {
            run: run.clone(),
            split: "eval".into(),
            labels,
        });
    }
    let table1 = MODELS
        .iter()
        .zip(&pooled)
        .map(|(m, (c, n))| model_row(m, c, *n))
        .collect();
    // Training runs: every label dataset, pooled and per run; Table H on the first.
    let mut pooled_labels = [LabelCounts::default(); 3];
    let mut train_runs = Vec::new();
    for run in &layout.train_runs {
        let file = layout.train_eval_dir(run).join("eval.json");
        let v = read_json(&file)?;
        let labels_v = field(&v, "labels", &file)?;
        let mut rows = Vec::new();
        for (m, sum) in MODELS.iter().zip(pooled_labels.iter_mut()) {
            let c = LabelCounts::read(labels_v, m, &file)?;
            sum.add(&c);
            rows.push(c.row(m));
        }
        labels_per_run.push(RunLabelRows {
            run: run.clone(),
            split: "train".into(),
            labels: rows,
        });
        train_runs.push((file, v));
    }
    let labels = MODELS
        .iter()
        .zip(&pooled_labels)
        .map(|(m, c)| c.row(m))
        .collect();
    let Some((train, train_v)) = train_runs.first() else {
        return Err(DemoError::Other("the demo has no training run".into()));
    };
    let mut table_h = vec![map_row(
        field(train_v, "maps", train)?,
        "d0",
        &layout.map("d0"),
        train,
    )?];
    let d1 = layout.eval_dir("map-d1").join("eval.json");
    let d1_v = read_json(&d1)?;
    table_h.push(map_row(
        field(&d1_v, "maps", &d1)?,
        "d1",
        &layout.map("d1"),
        &d1,
    )?);

    let routes_path = layout.plan_dir().join("routes.json");
    let routes_v = read_json(&routes_path)?;
    let routes: Vec<crate::plan::route::Route> =
        serde_json::from_value(field(&routes_v, "routes", &routes_path)?.clone())
            .map_err(|e| DemoError::file(&routes_path, format!("routes: {e}")))?;
    let routes: Vec<RouteRow> = routes
        .iter()
        .map(|r| RouteRow {
            start: r.start,
            goal: r.goal,
            status: format!("{:?}", r.status).to_lowercase(),
            length_m: r.length_m,
            straight_m: ((r.goal[0] - r.start[0]).powi(2) + (r.goal[1] - r.start[1]).powi(2))
                .sqrt(),
            cost: r.cost,
            expansions: r.expansions,
        })
        .collect();
    let safety_file = layout.eval_dir("routes").join("eval.json");
    let safety_v = read_json(&safety_file)?;
    let key = eval_key(&layout.plan_dir().join("routes.json"));
    let entry = field(
        field(&safety_v, "routes", &safety_file)?,
        &key,
        &safety_file,
    )?;
    let total = field(entry, "total", &safety_file)?;
    let route_safety = RouteSafetyRow {
        length_m: num(total, "length_m", &safety_file)?,
        road: num(total, "road", &safety_file)?,
        obstacle: num(total, "obstacle", &safety_file)?,
        crossing: num(total, "crossing", &safety_file)?,
        unobserved: num(total, "unobserved", &safety_file)?,
        picture: format!(
            "eval/routes/{}",
            field(entry, "picture", &safety_file)?
                .as_str()
                .unwrap_or_default()
        ),
    };
    let replay = read_json(&layout.replay_json())?;
    let pictures: Vec<Picture> = {
        let p = layout.pictures_dir().join("pictures.json");
        serde_json::from_value(read_json(&p)?)
            .map_err(|e| DemoError::file(&p, format!("picture list: {e}")))?
    };
    let stages: Vec<StageRow> = records
        .iter()
        .map(|r| StageRow {
            name: r.marker.name.clone(),
            seconds: r.marker.seconds,
            peak_rss_mib: r.marker.peak_rss_mib,
            skipped_this_run: r.skipped,
        })
        .collect();
    let total_seconds = stages.iter().map(|s| s.seconds).sum();
    let peak_rss_mib = stages.iter().map(|s| s.peak_rss_mib).fold(0.0, f64::max);
    let mut figures = Figures {
        profile: config.profile.clone(),
        world: world.to_string(),
        runs,
        table1,
        table1_per_run,
        labels,
        labels_per_run,
        table_h,
        tracking,
        routes,
        route_safety,
        replay,
        stages,
        total_seconds,
        peak_rss_mib,
        build_seconds,
        pictures,
        goals: Vec::new(),
    };
    figures.goals = goals(&figures);
    Ok(figures)
}

fn pct(v: Option<f64>) -> String {
    v.map_or("–".to_string(), |v| format!("{:.1}", 100.0 * v))
}

/// The issue's "What it must show", each measured.
pub fn goals(f: &Figures) -> Vec<Goal> {
    let miou = |k: usize| f.table1.get(k).and_then(|r| r.miou).unwrap_or(0.0);
    let (ego, d0, d1) = (miou(0), miou(1), miou(2));
    let mut g = vec![
        Goal {
            goal: "mIoU(ego) < mIoU(D0) < mIoU(D1) on the held-out runs".into(),
            measured: format!("{} < {} < {}", pct(Some(ego)), pct(Some(d0)), pct(Some(d1))),
            pass: ego < d0 && d0 < d1,
        },
        Goal {
            goal: "mIoU(D1) ≥ 75 % and ≥ mIoU(D0) + 2".into(),
            measured: format!("{} % (D0 {:+.1})", pct(Some(d1)), 100.0 * (d1 - d0)),
            pass: d1 >= 0.75 && d1 >= d0 + 0.02,
        },
    ];
    if let Some(m) = f.table_h.first() {
        let ground = [1usize, 2, 3];
        let worst = ground
            .iter()
            .map(|&k| m.precision[k])
            .fold(f64::INFINITY, f64::min);
        g.push(Goal {
            goal: "BEV precision ≥ 90 % per ground class (map of the D0 model, Table H)".into(),
            measured: ground
                .iter()
                .map(|&k| format!("{} {:.1}", CLASS_NAMES[k], 100.0 * m.precision[k]))
                .collect::<Vec<_>>()
                .join(", "),
            pass: worst >= 0.90,
        });
    }
    if let Some(l) = f.labels.get(2) {
        g.push(Goal {
            goal: "D1 labels ≥ 85 % of pixels".into(),
            measured: format!("{:.1} %", 100.0 * l.share),
            pass: l.share >= 0.85,
        });
    }
    let (limit_min, what) = if f.profile == "quick" {
        (5.0, "demo --quick ≤ 5 minutes")
    } else {
        (25.0, "the full demo ≤ 25 minutes wall")
    };
    g.push(Goal {
        goal: format!("{what} (sum of the stages' wall times)"),
        measured: format!("{:.1} min", f.total_seconds / 60.0),
        pass: f.total_seconds <= limit_min * 60.0,
    });
    g.push(Goal {
        goal: "peak RSS ≤ 4 GiB (largest stage)".into(),
        measured: format!("{:.0} MiB", f.peak_rss_mib),
        pass: f.peak_rss_mib <= 4096.0,
    });
    let ok_routes = f.routes.iter().filter(|r| r.status == "ok").count();
    g.push(Goal {
        goal: "every planned route found".into(),
        measured: format!("{ok_routes} of {}", f.routes.len()),
        pass: !f.routes.is_empty() && ok_routes == f.routes.len(),
    });
    let rs = &f.route_safety;
    g.push(Goal {
        goal: "routes: ≤ 1 % of their length on true road outside crossings, 0 % on obstacles"
            .into(),
        measured: format!(
            "{:.2} % on road, {:.2} % on obstacles, of {:.0} m",
            100.0 * rs.road,
            100.0 * rs.obstacle,
            rs.length_m
        ),
        pass: rs.length_m > 0.0 && rs.road <= 0.01 && rs.obstacle == 0.0,
    });
    let all_equal = f
        .replay
        .get("all_equal")
        .and_then(Value::as_bool)
        .unwrap_or(false);
    g.push(Goal {
        goal: "onboard replay: coprocessor plans and map identical to the host's".into(),
        measured: format!(
            "{} of {} plans equal, map digest {}",
            f.replay
                .get("plans_equal")
                .and_then(Value::as_u64)
                .unwrap_or(0),
            f.replay.get("plans").and_then(Value::as_u64).unwrap_or(0),
            if f.replay
                .get("map_equal")
                .and_then(Value::as_bool)
                .unwrap_or(false)
            {
                "equal"
            } else {
                "differs"
            }
        ),
        pass: all_equal,
    });
    g
}

fn mark(pass: bool) -> &'static str {
    if pass {
        "✓"
    } else {
        "✗"
    }
}

/// The report in Markdown (pictures linked relative to OUT).
pub fn markdown(f: &Figures, commands: &[(String, String)]) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# TrackletMapper demo report\n");
    let _ = writeln!(
        md,
        "Profile `{}`, world `{}`. Every figure below was measured by this run's stages; `report.json` holds them all.\n",
        f.profile, f.world
    );
    let _ = writeln!(md, "## At a glance\n");
    for g in &f.goals {
        let _ = writeln!(md, "- {} {} — **{}**", mark(g.pass), g.goal, g.measured);
    }
    let _ = writeln!(md, "\n## Runs\n\n| run | split | camera frames | LiDAR scans | detections | GT boxes | path (m) |\n|---|---|---:|---:|---:|---:|---:|");
    for r in &f.runs {
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {:.0} |",
            r.name, r.split, r.camera_frames, r.lidar_scans, r.detections, r.gt_boxes, r.distance_m
        );
    }
    let _ = writeln!(md, "\n## Table 1: image IoU on the held-out runs (%)\n");
    let _ = writeln!(md, "Ours (trained on the training runs' labels, graded against the held-out runs' ground truth, their pixels pooled) beside the paper's (Freiburg Pedestrian Scenes).\n");
    let _ = writeln!(md, "| annotation source | | road | pedestrian | crossing | obstacle | mean |\n|---|---|---:|---:|---:|---:|---:|");
    for (row, (paper_name, paper)) in f.table1.iter().zip(PAPER_TABLE1) {
        let ours: Vec<String> = PAPER_CLASS_ORDER.iter().map(|&k| pct(row.iou[k])).collect();
        let _ = writeln!(
            md,
            "| {paper_name} ({}) | ours | {} | {} |",
            row.model,
            ours.join(" | "),
            pct(row.miou)
        );
        let p: Vec<String> = paper.iter().map(|v| format!("{v:.1}")).collect();
        let _ = writeln!(md, "| | paper | {} |", p.join(" | "));
    }
    if f.table1_per_run.len() > 1 {
        let _ = writeln!(
            md,
            "\nPer held-out run, mIoU ego / D0 / D1: {}.",
            f.table1_per_run
                .iter()
                .map(|r| format!(
                    "{} {}",
                    r.run,
                    r.models
                        .iter()
                        .map(|m| pct(m.miou))
                        .collect::<Vec<_>>()
                        .join(" / ")
                ))
                .collect::<Vec<_>>()
                .join("; ")
        );
    }
    let _ = writeln!(
        md,
        "\n## Labelled pixels and label quality (training runs, pooled)\n"
    );
    let _ = writeln!(md, "| labels | labelled pixels | paper | precision road / pedestrian / crossing / obstacle | recall road / pedestrian / crossing / obstacle |\n|---|---:|---:|---|---|");
    for (l, paper) in f.labels.iter().zip(PAPER_SHARES) {
        let p: Vec<String> = PAPER_CLASS_ORDER
            .iter()
            .map(|&k| pct(l.precision[k]))
            .collect();
        let r: Vec<String> = PAPER_CLASS_ORDER
            .iter()
            .map(|&k| pct(l.recall[k]))
            .collect();
        let _ = writeln!(
            md,
            "| {} | {:.1} % | {paper:.0} % | {} | {} |",
            l.labels,
            100.0 * l.share,
            p.join(" / "),
            r.join(" / ")
        );
    }
    let _ = writeln!(
        md,
        "\nPer run (precision and recall road / pedestrian / crossing / obstacle, %):\n"
    );
    let _ = writeln!(md, "| run | split | labels | labelled pixels | precision | recall |\n|---|---|---|---:|---|---|");
    for r in &f.labels_per_run {
        for l in &r.labels {
            let p: Vec<String> = PAPER_CLASS_ORDER
                .iter()
                .map(|&k| pct(l.precision[k]))
                .collect();
            let q: Vec<String> = PAPER_CLASS_ORDER
                .iter()
                .map(|&k| pct(l.recall[k]))
                .collect();
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.1} % | {} | {} |",
                r.run,
                r.split,
                l.labels,
                100.0 * l.share,
                p.join(" / "),
                q.join(" / ")
            );
        }
    }
    let _ = writeln!(
        md,
        "\n## Table H: BEV map against the ground-truth map (%)\n"
    );
    let _ = writeln!(md, "Over the observed cells (IoU and recall are limited by what the robot saw, as in the paper; precision is the meaningful figure).\n");
    let _ = writeln!(
        md,
        "| map | metric | road | pedestrian | crossing | obstacle |\n|---|---|---:|---:|---:|---:|"
    );
    for m in &f.table_h {
        for (metric, v) in [
            ("IoU", &m.iou),
            ("precision", &m.precision),
            ("recall", &m.recall),
        ] {
            let cells: Vec<String> = PAPER_CLASS_ORDER
                .iter()
                .map(|&k| format!("{:.1}", 100.0 * v[k]))
                .collect();
            let _ = writeln!(md, "| {} | {metric} | {} |", m.map, cells.join(" | "));
        }
        let _ = writeln!(
            md,
            "| {} | cells compared / agree | {} | {:.1} % | | |",
            m.map,
            m.compared_cells,
            100.0 * m.agreement
        );
    }
    let _ = writeln!(
        md,
        "\n## Tracking (held-out runs, ByteTrack on the detections)\n"
    );
    let _ = writeln!(md, "| run | class | MOTA % | MOTP (1 − IoU) | IDF1 % | HOTA % | ID switches |\n|---|---|---:|---:|---:|---:|---:|");
    for t in &f.tracking {
        let _ = writeln!(
            md,
            "| {} | {} | {:.1} | {:.3} | {:.1} | {:.1} | {} |",
            t.run,
            t.class,
            100.0 * t.mota,
            t.motp,
            100.0 * t.idf1,
            100.0 * t.hota,
            t.id_switches
        );
    }
    let _ = writeln!(md, "\n## Routes on the map of the D1 model\n");
    let _ = writeln!(md, "| start (m) | goal (m) | status | length (m) | straight line (m) | cost | expansions |\n|---|---|---|---:|---:|---:|---:|");
    for r in &f.routes {
        let _ = writeln!(
            md,
            "| {:.1}, {:.1} | {:.1}, {:.1} | {} | {:.1} | {:.1} | {} | {} |",
            r.start[0],
            r.start[1],
            r.goal[0],
            r.goal[1],
            r.status,
            r.length_m,
            r.straight_m,
            r.cost,
            r.expansions
        );
    }
    let rs = &f.route_safety;
    let _ = writeln!(
        md,
        "\nAgainst the true map (`gt/bev.png`), of the routes' {:.0} m: {:.2} % on road outside crossings, {:.2} % on obstacles, {:.1} % on crossings, {:.1} % on cells the map had not observed.\n\n![route safety]({})",
        rs.length_m,
        100.0 * rs.road,
        100.0 * rs.obstacle,
        100.0 * rs.crossing,
        100.0 * rs.unobserved,
        rs.picture
    );
    let _ = writeln!(md, "\n## Onboard replay (host-native coprocessor board)\n");
    let g = |k: &str| f.replay.get(k).cloned().unwrap_or(Value::Null);
    let _ = writeln!(md, "| frames | plans equal | map digest (coproc / host) | window cells differing | frames/s | bytes sent / received | retransmissions |\n|---:|---:|---|---:|---:|---|---:|");
    let _ = writeln!(
        md,
        "| {} | {} of {} | {:#010x} / {:#010x} | {} of {} | {:.1} | {} / {} | {} |",
        g("frames"),
        g("plans_equal"),
        g("plans"),
        g("digest_coproc").as_u64().unwrap_or(0),
        g("digest_host").as_u64().unwrap_or(0),
        g("window_cells_differing"),
        g("window_cells_compared"),
        g("frames_per_second").as_f64().unwrap_or(0.0),
        g("bytes_sent"),
        g("bytes_received"),
        g("retransmissions")
    );
    let _ = writeln!(md, "\n## Pictures\n");
    for p in &f.pictures {
        let alt = p.path.rsplit('/').next().unwrap_or(&p.path);
        let _ = writeln!(md, "{}\n\n![{alt}]({})\n", p.caption, p.path);
    }
    let _ = writeln!(md, "## Stage times and peak memory\n");
    let _ = writeln!(
        md,
        "| stage | wall (s) | peak RSS (MiB) | this run |\n|---|---:|---:|---|"
    );
    for s in &f.stages {
        let _ = writeln!(
            md,
            "| {} | {:.1} | {:.0} | {} |",
            s.name,
            s.seconds,
            s.peak_rss_mib,
            if s.skipped_this_run {
                "complete, skipped"
            } else {
                "ran"
            }
        );
    }
    let _ = writeln!(
        md,
        "| **total** | **{:.1}** | **{:.0}** (largest) | |",
        f.total_seconds, f.peak_rss_mib
    );
    if let Some(b) = f.build_seconds {
        let _ = writeln!(md, "\nRelease build (scripts/demo.sh): {b:.0} s.");
    }
    if !commands.is_empty() {
        let _ = writeln!(md, "\n## Each stage as a command\n\nTo run a stage on your own recording, replace the paths:\n\n```");
        for (name, cmd) in commands {
            let _ = writeln!(md, "# {name}\n{cmd}");
        }
        let _ = writeln!(md, "```");
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::world::{World, DEFAULT_WORLD, SMALL_WORLD};

    #[test]
    fn the_layout_trains_on_the_train_split_and_holds_out_the_eval_split() {
        let world = World::parse(Path::new("default.toml"), DEFAULT_WORLD).expect("world");
        let l = Layout::new(Path::new("out"), &world).expect("layout");
        assert_eq!(l.train_runs.len(), 6);
        assert_eq!(l.eval_runs, ["eval-1", "eval-2"]);
        assert_eq!(l.train_run(), Path::new("out/data/train-1"));
        assert_eq!(
            l.heldout_eval_dir("eval-2"),
            Path::new("out/eval/heldout/eval-2")
        );
        let mut small = World::parse(Path::new("small.toml"), SMALL_WORLD).expect("small");
        for r in &mut small.runs {
            r.split = "train".into();
        }
        let e = Layout::new(Path::new("out"), &small)
            .unwrap_err()
            .to_string();
        assert!(e.contains("split = \"eval\""), "{e}");
    }

    #[test]
    fn label_counts_pool_into_precision_recall_and_share() {
        let run = |labelled: u64, correct: u64, truth: u64| {
            serde_json::json!({"annotation/d0": {
            "pixels": 100, "labelled": labelled,
            "classes": [
                {"labelled": labelled, "correct": correct, "ground_truth": truth},
                {"labelled": 0, "correct": 0, "ground_truth": 5},
                {"labelled": 0, "correct": 0, "ground_truth": 0},
                {"labelled": 0, "correct": 0, "ground_truth": 0}
            ]}})
        };
        let file = Path::new("eval.json");
        let mut sum = LabelCounts::default();
        for v in [run(10, 5, 20), run(30, 30, 40)] {
            sum.add(&LabelCounts::read(&v, "d0", file).expect("counts"));
        }
        let row = sum.row("d0");
        assert!((row.share - 0.2).abs() < 1e-12);
        assert_eq!(row.precision[0], Some(35.0 / 40.0));
        assert_eq!(row.recall[0], Some(35.0 / 60.0));
        assert_eq!(row.precision[1], None, "nothing labelled: undefined");
        assert_eq!(row.recall[1], Some(0.0));
        let bad = serde_json::json!({"annotation/d0": {"pixels": 1}});
        let e = LabelCounts::read(&bad, "d0", file)
            .err()
            .expect("missing field")
            .to_string();
        assert!(e.contains("eval.json") && e.contains("labelled"), "{e}");
    }
}
