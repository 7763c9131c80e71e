//! The `annotate` stage: runs tracking, ground, tracklets and labels over one recording
//! and writes the label datasets (layout in the module doc of [`crate::annotate`]).
//!
//! Order: ByteTrack on `det.txt` → ground map from every scan → 3D tracklets → per frame
//! (in parallel) the LiDAR geometry and the labels of every variant. Every file is written
//! atomically, and each step's output is a pure function of the recording and the
//! configuration, so a rerun after an interruption (or a crash) rewrites the same bytes:
//! rerunning is resuming. `stats.json`, written last, marks a variant as complete.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use trackletmapper_core::classes::{SurfaceClass, NUM_CLASSES};

use super::ground::{GroundConfig, GroundMap};
use super::labels::{FrameInputs, FrameLabels, LabelConfig, Painter, SourcePixels, Variant};
use super::lidar::{frame_lidar, world_from_camera};
use super::obstacles::{frame_geometry, ObstacleConfig};
use super::tracklets::{lift_tracks, write_tracklets, LiftStats, Tracklet3d, TrackletConfig};
use super::traffic::{
    merge_area, run_shard, AreaLabeller, Evidence, Rule, ShardStats, TrafficConfig, UsageGrid,
    UsageSummary,
};
use super::AnnotateError;
use crate::recording::{layout, write_png_gray8, Detection, Recording};
use crate::track::bytetrack::{
    camera_motion_homographies, track_with_camera_motion, ByteTrackConfig,
};

/// Output file names, relative to the annotation directory.
pub mod files {
    pub const TRACKS: &str = "tracks.txt";
    pub const TRACKLETS: &str = "tracklets3d.txt";
    pub const STATS: &str = "stats.json";
    /// `--rule area`: the first step's summary, read by the labelling step.
    pub const PREPARED: &str = "prepared.json";

    /// `VARIANT/labels/{i:06}.png` etc.
    pub fn frame(variant: &str, kind: &str, i: usize) -> String {
        format!("{variant}/{kind}/{i:06}.png")
    }
}

/// Default annotation directory of a recording.
pub const DEFAULT_DIR: &str = "annotation";

/// Everything the stage can be told.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnnotateConfig {
    pub variants: Vec<Variant>,
    /// `None`: [`ByteTrackConfig::for_camera`] at the rate of the camera timestamps.
    pub bytetrack: Option<ByteTrackConfig>,
    pub ground: GroundConfig,
    /// `None`: [`ObstacleConfig::for_focal_length`] of the recording's camera.
    pub obstacles: Option<ObstacleConfig>,
    pub tracklets: TrackletConfig,
    pub labels: LabelConfig,
    /// How footprints become labels: `paper` (the paper's image-space rule) or `area`
    /// (the area traffic map, [`super::traffic`]).
    pub rule: Rule,
    /// The usage grid and the area rule's thresholds.
    pub traffic: TrafficConfig,
    /// Write a colour overlay for every n-th frame (0 = none).
    pub overlay_every: usize,
}

impl Default for AnnotateConfig {
    fn default() -> Self {
        AnnotateConfig {
            variants: vec![Variant::D0],
            bytetrack: None,
            ground: GroundConfig::default(),
            obstacles: None,
            tracklets: TrackletConfig::default(),
            labels: LabelConfig::default(),
            rule: Rule::default(),
            traffic: TrafficConfig::default(),
            overlay_every: 10,
        }
    }
}

/// Labelled share of pixels per class (train-id order) and per source.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Shares {
    pub labelled: f64,
    pub obstacle: f64,
    pub road: f64,
    pub pedestrian: f64,
    pub crossing: f64,
    pub source_ego: f64,
    pub source_pedestrian: f64,
    pub source_vehicle: f64,
    pub source_lidar_obstacle: f64,
    pub source_box_obstacle: f64,
}

/// `stats.json` of one variant.
#[derive(Clone, Debug, Serialize)]
pub struct VariantStats {
    pub variant: Variant,
    /// The labelling rule (also in `config.rule`).
    pub rule: Rule,
    pub recording: PathBuf,
    pub frames: usize,
    /// Frames with no SLAM pose at their time: written all unknown.
    pub frames_without_pose: usize,
    /// Frames with no LiDAR scan within 0.2 s: no obstacles, footprints not occlusion-tested.
    pub frames_without_lidar: usize,
    pub pixels: u64,
    pub labelled_pixels: u64,
    pub class_pixels: [u64; NUM_CLASSES],
    pub source_pixels: SourcePixels,
    /// Footprint pixels hidden by a nearer LiDAR surface.
    pub occluded_footprint_pixels: u64,
    pub shares: Shares,
    pub tracks: TrackSummary,
    pub tracklets: LiftStats,
    /// Only with `--rule area`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub traffic: Option<TrafficStats>,
    pub timings_s: Timings,
    pub frames_per_second: f64,
    pub config: AnnotateConfig,
}

/// `stats.json`'s `traffic` object (`--rule area`).
#[derive(Clone, Debug, Serialize)]
pub struct TrafficStats {
    /// The recordings whose runs make the area's usage grid.
    pub area_recordings: Vec<PathBuf>,
    /// This recording's own contribution.
    pub shard: ShardStats,
    pub shard_cells: UsageSummary,
    /// The merged grid of the area, at the thresholds of `config.traffic`.
    pub area_cells: UsageSummary,
    /// Area recordings that had no tracklets (their ego path still counts): a documented
    /// skip, not an error.
    pub recordings_without_tracklets: usize,
    /// Vehicle-only cells made Crossing by `traffic.crossing_grow_m`.
    pub grown_crossing_cells: usize,
    /// Walker-only cells made Crossing by the carriageway cue (`traffic.road_level_m`).
    pub road_level_crossing_cells: usize,
    /// Cells without evidence made Road, and Crossing, by the carriageway region cue
    /// (`traffic.road_region_m`).
    pub road_region_cells: usize,
    pub crossing_region_cells: usize,
    /// Ground pixels (not obstacle, ray on the LiDAR ground within range, not occluded)
    /// whose cell had no evidence: left unknown.
    pub no_evidence_pixels: u64,
}

#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrackSummary {
    /// The tracker's configuration as run.
    pub config: ByteTrackConfig,
    pub detections: usize,
    pub tracked_boxes: usize,
    pub tracks: usize,
}

#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Timings {
    pub tracking: f64,
    pub ground: f64,
    pub tracklets: f64,
    /// The run's usage shard (`--rule area`; the merge of the area is not included).
    #[serde(default)]
    pub traffic: f64,
    pub labels: f64,
    pub total: f64,
}

/// How the stage reports progress (the CLI shows a bar; tests pass [`NoProgress`]).
pub trait Progress: Sync {
    /// A new step with `len` units of work.
    fn step(&self, name: &str, len: u64);
    fn inc(&self);
}

pub struct NoProgress;
impl Progress for NoProgress {
    fn step(&self, _: &str, _: u64) {}
    fn inc(&self) {}
}

impl Progress for indicatif::ProgressBar {
    fn step(&self, name: &str, len: u64) {
        self.set_message(name.to_string());
        self.set_length(len);
        self.set_position(0);
    }
    fn inc(&self) {
        indicatif::ProgressBar::inc(self, 1);
    }
}

/// Per-frame tallies, summed over frames.
#[derive(Default)]
struct Tally {
    pixels: u64,
    labelled: u64,
    classes: [u64; NUM_CLASSES],
    sources: SourcePixels,
    occluded: u64,
    no_evidence: u64,
    without_pose: usize,
    without_lidar: usize,
}

impl Tally {
    fn add_frame(&mut self, l: &FrameLabels) {
        self.pixels += l.train_ids.len() as u64;
        for &id in &l.train_ids {
            if let Some(c) = self.classes.get_mut(id as usize) {
                *c += 1;
                self.labelled += 1;
            }
        }
        self.sources.add(&l.sources);
        self.occluded += l.occluded;
    }

    fn merge(&mut self, o: &Tally) {
        self.pixels += o.pixels;
        self.labelled += o.labelled;
        for (a, b) in self.classes.iter_mut().zip(o.classes) {
            *a += b;
        }
        self.sources.add(&o.sources);
        self.occluded += o.occluded;
        self.no_evidence += o.no_evidence;
        self.without_pose += o.without_pose;
        self.without_lidar += o.without_lidar;
    }
}

/// Annotates `rec` into `out` (see the module doc of [`crate::annotate`]); returns the
/// stats of each variant, also written as `out/VARIANT/stats.json`. Under `--rule area`
/// the recording is its own area (for several runs of one area: [`annotate_area`]).
pub fn annotate(
    rec: &Recording,
    out: &Path,
    cfg: &AnnotateConfig,
    progress: &dyn Progress,
) -> Result<Vec<VariantStats>, AnnotateError> {
    let mut all = annotate_area(&[(rec, out)], cfg, progress)?;
    Ok(all.pop().unwrap_or_default())
}

/// Annotates several recordings (`(recording, output directory)`). Under the paper's rule
/// each is labelled alone, one after the other. Under `--rule area` they are runs of one
/// area: [`annotate_shards`] runs steps 1–3 and the usage shard ([`super::traffic`]) of
/// every recording, the shards are merged into the area's grid (an error names a
/// recording of another area, or one with no usage), then [`label_area`] labels every
/// recording from it. The fleet runs the same two steps as separate tasks, with the merge
/// in between as a tree (`trackletmapper merge-traffic`), and gets the same bytes: the
/// labelling step reads steps 1–3 back from their files here too. Returns each
/// recording's variant stats, in the order given.
pub fn annotate_area(
    runs: &[(&Recording, &Path)],
    cfg: &AnnotateConfig,
    progress: &dyn Progress,
) -> Result<Vec<Vec<VariantStats>>, AnnotateError> {
    if cfg.rule == Rule::Paper {
        return runs
            .iter()
            .map(|&(rec, out)| {
                let started = Instant::now();
                let prepared = prepare(rec, out, cfg, progress)?;
                label(rec, out, cfg, &prepared, None, started, progress)
            })
            .collect();
    }
    let shards = annotate_shards(runs, cfg, progress)?;
    let named: Vec<(&Path, &UsageGrid)> = runs
        .iter()
        .zip(&shards)
        .map(|(&(rec, _), g)| (rec.root.as_path(), g))
        .collect();
    let area = merge_area(&named, cfg.traffic.cell_size_m, cfg.traffic.max_area_gap_m)?;
    // The shards are in the area's grid now (and in their files).
    drop(named);
    drop(shards);
    label_area(runs, &area, cfg, progress)
}

/// `--rule area`, first step (`annotate --shard-only`): steps 1–3 of every recording
/// alone, its usage shard (`traffic/shard.txt`) and `prepared.json`, which the labelling
/// step reads and which, written last, marks the step complete. Returns the shards.
pub fn annotate_shards(
    runs: &[(&Recording, &Path)],
    cfg: &AnnotateConfig,
    progress: &dyn Progress,
) -> Result<Vec<UsageGrid>, AnnotateError> {
    if cfg.rule != Rule::Area {
        return Err(AnnotateError::invalid(
            "annotate",
            "usage shards are made under --rule area only",
        ));
    }
    let mut shards = Vec::new();
    for &(rec, out) in runs {
        let mut p = prepare(rec, out, cfg, progress)?;
        let t = Instant::now();
        let ego = super::labels::ego_path(rec, &cfg.labels);
        let (shard, shard_stats) = run_shard(
            rec,
            &ego,
            &p.tracklets,
            cfg.labels.pedestrian_half_width_m,
            cfg.labels.vehicle_half_width_m,
            cfg.labels.max_tracklet_gap_s,
            &cfg.traffic,
        )?;
        crate::fsutil::write_bytes_atomic(
            &out.join(super::traffic::files::SHARD_TXT),
            shard.to_text().as_bytes(),
        )?;
        p.timings.traffic = t.elapsed().as_secs_f64();
        let file = PreparedFile {
            tracks: p.track_summary,
            tracklets: p.lift_stats,
            shard: shard_stats,
            timings_s: p.timings,
            config: prepare_config(cfg),
        };
        let json = serde_json::to_string_pretty(&file)
            .map_err(|e| AnnotateError::invalid(out.join(files::PREPARED), e.to_string()))?;
        crate::fsutil::write_bytes_atomic(&out.join(files::PREPARED), json.as_bytes())?;
        shards.push(shard);
    }
    Ok(shards)
}

/// `--rule area`, second step (`annotate --area-usage FILE`): labels every recording, each
/// a member of `area` with its first step done, from the area's merged grid (written to
/// each output's `traffic/`).
pub fn label_area(
    runs: &[(&Recording, &Path)],
    area: &UsageGrid,
    cfg: &AnnotateConfig,
    progress: &dyn Progress,
) -> Result<Vec<Vec<VariantStats>>, AnnotateError> {
    let members: Vec<PathBuf> = area.members().iter().map(|m| m.recording.clone()).collect();
    let without_tracklets = area.members().iter().filter(|m| m.tracklets == 0).count();
    let area_cells = area.summary(&cfg.traffic);
    let ego_evidence = Evidence::new(area, &cfg.traffic, true, None);
    let mut all = Vec::new();
    for &(rec, out) in runs {
        if !area.has_member(&rec.root) {
            return Err(AnnotateError::invalid(
                &rec.root,
                format!(
                    "--rule area: the recording is not one of the area's runs ({}); merge its traffic/shard.txt into the area's usage grid first",
                    members
                        .iter()
                        .map(|p| p.display().to_string())
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ));
        }
        let started = Instant::now();
        let (p, shard_stats, shard_cells) = load_prepared(out, cfg)?;
        area.write_area(out, &cfg.traffic)?;
        // The carriageway cue reads this run's LiDAR ground.
        let evidence = Evidence::new(area, &cfg.traffic, false, Some(&p.ground));
        crate::recording::write_png(
            &out.join(super::traffic::files::EVIDENCE_PNG),
            &evidence.image(area),
        )?;
        let (grown, road_level) = (evidence.grown_cells, evidence.road_level_cells);
        let (road_region, crossing_region) =
            (evidence.road_region_cells, evidence.crossing_region_cells);
        let ctx = AreaContext {
            evidence,
            ego_evidence: ego_evidence.clone(),
            labeller: AreaLabeller::new(rec, &cfg.traffic),
            stats: TrafficStats {
                area_recordings: members.clone(),
                shard: shard_stats,
                shard_cells,
                area_cells,
                recordings_without_tracklets: without_tracklets,
                grown_crossing_cells: grown,
                road_level_crossing_cells: road_level,
                road_region_cells: road_region,
                crossing_region_cells: crossing_region,
                no_evidence_pixels: 0,
            },
        };
        // The run's first step counts in its total.
        let started = started
            .checked_sub(std::time::Duration::from_secs_f64(p.prep_s))
            .unwrap_or(started);
        all.push(label(rec, out, cfg, &p, Some(&ctx), started, progress)?);
    }
    Ok(all)
}

/// `prepared.json`: what the labelling step needs of the first one besides its files.
#[derive(Serialize, Deserialize)]
struct PreparedFile {
    tracks: TrackSummary,
    tracklets: LiftStats,
    shard: ShardStats,
    timings_s: Timings,
    /// The configuration the first step ran with ([`prepare_config`]).
    config: AnnotateConfig,
}

/// The parts of `cfg` the first step reads: what the labelling step must be run with too.
fn prepare_config(cfg: &AnnotateConfig) -> AnnotateConfig {
    AnnotateConfig {
        variants: Vec::new(),
        obstacles: None,
        overlay_every: 0,
        ..cfg.clone()
    }
}

/// Reads back what [`annotate_shards`] wrote into `out` (of its usage shard, the summary).
fn load_prepared(
    out: &Path,
    cfg: &AnnotateConfig,
) -> Result<(Prepared, ShardStats, UsageSummary), AnnotateError> {
    let path = out.join(files::PREPARED);
    let bytes = std::fs::read(&path).map_err(|e| {
        AnnotateError::invalid(
            &path,
            format!("cannot read it ({e}): run `trackletmapper annotate --shard-only` on the recording first"),
        )
    })?;
    let file: PreparedFile = serde_json::from_slice(&bytes).map_err(|e| {
        AnnotateError::invalid(&path, format!("expected the first step's summary: {e}"))
    })?;
    if file.config != prepare_config(cfg) {
        return Err(AnnotateError::invalid(
            &path,
            "the first step (--shard-only) ran with another configuration than this one: run both with the same --config",
        ));
    }
    let shard_path = out.join(super::traffic::files::SHARD_TXT);
    let shard_text = std::fs::read_to_string(&shard_path)
        .map_err(|e| crate::fsutil::PathError::new(&shard_path, e))?;
    let shard = UsageGrid::parse(&shard_path, &shard_text)?;
    let t = &file.timings_s;
    let prepared = Prepared {
        tracks: crate::recording::read_mot(&out.join(files::TRACKS))?,
        track_summary: file.tracks,
        ground: GroundMap::read(out)?,
        tracklets: super::tracklets::read_tracklets(&out.join(files::TRACKLETS))?,
        lift_stats: file.tracklets,
        prep_s: t.tracking + t.ground + t.tracklets + t.traffic,
        timings: file.timings_s,
    };
    Ok((prepared, file.shard, shard.summary(&cfg.traffic)))
}

/// What the area rule's labelling shares.
struct AreaContext {
    evidence: Evidence,
    ego_evidence: Evidence,
    labeller: AreaLabeller,
    stats: TrafficStats,
}

/// Steps 1–3 of one recording: tracks, ground, 3D tracklets (written to `out`).
struct Prepared {
    tracks: Vec<Detection>,
    track_summary: TrackSummary,
    ground: GroundMap,
    tracklets: Vec<Tracklet3d>,
    lift_stats: LiftStats,
    timings: Timings,
    /// Seconds spent before labelling.
    prep_s: f64,
}

fn prepare(
    rec: &Recording,
    out: &Path,
    cfg: &AnnotateConfig,
    progress: &dyn Progress,
) -> Result<Prepared, AnnotateError> {
    crate::fsutil::remove_stale_temps(out)?;
    let mut timings = Timings::default();

    // 1. Tracking.
    progress.step("tracking", 1);
    let t = Instant::now();
    let det_path = rec.path(layout::DETECTIONS);
    let detections: Vec<Detection> = if det_path.is_file() {
        rec.detections()?
    } else if cfg.variants.contains(&Variant::D0) {
        return Err(AnnotateError::invalid(
            det_path,
            "missing: the d0 labels need detections (a MOTChallenge det.txt from a detector, docs/FORMAT.md); or use --variant ego",
        ));
    } else {
        Vec::new()
    };
    let bytetrack = cfg.bytetrack.clone().unwrap_or_else(|| {
        ByteTrackConfig::for_camera(camera_rate(&rec.camera_times).unwrap_or(5.0))
    });
    // The robot turns: compensate the camera's rotation between frames (SLAM poses).
    let world_from_cameras: Vec<_> = rec
        .camera_times
        .iter()
        .map(|&t| world_from_camera(rec, t))
        .collect();
    let homographies = camera_motion_homographies(&rec.calibration.camera, &world_from_cameras);
    let tracks = track_with_camera_motion(&detections, &bytetrack, &homographies)
        .map_err(|e| AnnotateError::invalid(&det_path, e.to_string()))?;
    crate::recording::write_mot(&out.join(files::TRACKS), &tracks)?;
    let track_summary = TrackSummary {
        config: bytetrack,
        detections: detections.len(),
        tracked_boxes: tracks.len(),
        tracks: {
            let mut ids: Vec<i64> = tracks.iter().map(|d| d.id).collect();
            ids.sort_unstable();
            ids.dedup();
            ids.len()
        },
    };
    progress.inc();
    timings.tracking = t.elapsed().as_secs_f64();

    // 2. Ground.
    progress.step("ground", rec.lidar_times.len() as u64);
    let t = Instant::now();
    let ground = GroundMap::estimate(rec, &cfg.ground, &|| progress.inc())?;
    ground.write(out)?;
    timings.ground = t.elapsed().as_secs_f64();

    // 3. 3D tracklets.
    progress.step("tracklets", rec.camera_times.len() as u64);
    let t = Instant::now();
    let ground_at = |x: f64, y: f64| ground.height_at(x, y);
    let (tracklets, lift_stats) =
        lift_tracks(rec, &tracks, &ground_at, &cfg.tracklets, &|| progress.inc())?;
    write_tracklets(&out.join(files::TRACKLETS), &tracklets)?;
    timings.tracklets = t.elapsed().as_secs_f64();

    Ok(Prepared {
        tracks,
        track_summary,
        ground,
        tracklets,
        lift_stats,
        timings,
        prep_s: 0.0,
    })
}

/// Step 4: the labels of every frame and variant, and `stats.json`.
fn label(
    rec: &Recording,
    out: &Path,
    cfg: &AnnotateConfig,
    prepared: &Prepared,
    area: Option<&AreaContext>,
    started: Instant,
    progress: &dyn Progress,
) -> Result<Vec<VariantStats>, AnnotateError> {
    let Prepared {
        tracks,
        track_summary,
        ground,
        tracklets,
        lift_stats,
        timings,
        ..
    } = prepared;
    let mut timings = timings.clone();
    // 4. Labels, per frame in parallel.
    progress.step("labels", rec.camera_times.len() as u64);
    let t = Instant::now();
    let painter = Painter::new(rec, tracklets, &cfg.labels)?;
    let cam = &rec.calibration.camera;
    let obstacles = cfg
        .obstacles
        .clone()
        .unwrap_or_else(|| ObstacleConfig::for_focal_length(cam.fx, cam.fy));
    let frame_ctx = FrameContext {
        rec,
        out,
        cfg,
        obstacles: &obstacles,
        ground,
        painter: &painter,
        area,
    };
    let mut boxes_by_frame: Vec<Vec<[f64; 4]>> = vec![Vec::new(); rec.camera_times.len()];
    for d in tracks {
        if let Some(b) = (d.frame as usize)
            .checked_sub(1)
            .and_then(|i| boxes_by_frame.get_mut(i))
        {
            b.push([d.left, d.top, d.left + d.width, d.top + d.height]);
        }
    }
    let empty = || -> Result<Vec<Tally>, AnnotateError> {
        Ok(cfg.variants.iter().map(|_| Tally::default()).collect())
    };
    // Reduced as the frames come (nothing kept per frame: memory does not grow with the
    // run); rayon combines neighbouring ranges left to right, so the error reported is the
    // first frame's that failed.
    let tallies = (0..rec.camera_times.len())
        .into_par_iter()
        .map(|i| {
            let r = label_frame(&frame_ctx, &boxes_by_frame[i], i);
            progress.inc();
            r
        })
        .reduce(empty, |left, right| match (left, right) {
            (Ok(mut totals), Ok(frame)) => {
                for (total, f) in totals.iter_mut().zip(&frame) {
                    total.merge(f);
                }
                Ok(totals)
            }
            (Err(e), _) | (Ok(_), Err(e)) => Err(e),
        })?;
    timings.labels = t.elapsed().as_secs_f64();
    timings.total = started.elapsed().as_secs_f64();

    let frames = rec.camera_times.len();
    let mut all = Vec::new();
    for (&variant, tally) in cfg.variants.iter().zip(tallies) {
        let share = |n: u64| n as f64 / tally.pixels.max(1) as f64;
        let class = |c: SurfaceClass| share(tally.classes[c.train_id() as usize]);
        let stats = VariantStats {
            variant,
            rule: cfg.rule,
            recording: rec.root.clone(),
            frames,
            frames_without_pose: tally.without_pose,
            frames_without_lidar: tally.without_lidar,
            pixels: tally.pixels,
            labelled_pixels: tally.labelled,
            class_pixels: tally.classes,
            source_pixels: tally.sources,
            occluded_footprint_pixels: tally.occluded,
            shares: Shares {
                labelled: share(tally.labelled),
                obstacle: class(SurfaceClass::Obstacle),
                road: class(SurfaceClass::Road),
                pedestrian: class(SurfaceClass::Pedestrian),
                crossing: class(SurfaceClass::Crossing),
                source_ego: share(tally.sources.ego),
                source_pedestrian: share(tally.sources.pedestrian),
                source_vehicle: share(tally.sources.vehicle),
                source_lidar_obstacle: share(tally.sources.lidar_obstacle),
                source_box_obstacle: share(tally.sources.box_obstacle),
            },
            tracks: track_summary.clone(),
            tracklets: lift_stats.clone(),
            traffic: area.map(|a| TrafficStats {
                no_evidence_pixels: tally.no_evidence,
                ..a.stats.clone()
            }),
            timings_s: timings.clone(),
            frames_per_second: frames as f64 / timings.total.max(1e-9),
            config: cfg.clone(),
        };
        let json = serde_json::to_string_pretty(&stats)
            .map_err(|e| AnnotateError::invalid(out, format!("stats.json: {e}")))?;
        crate::fsutil::write_bytes_atomic(
            &out.join(variant.name()).join(files::STATS),
            json.as_bytes(),
        )?;
        all.push(stats);
    }
    Ok(all)
}

/// Labels camera frame `i` for every variant and writes its PNGs; one tally per variant.
/// What every frame's labelling shares.
struct FrameContext<'a> {
    rec: &'a Recording,
    out: &'a Path,
    cfg: &'a AnnotateConfig,
    obstacles: &'a ObstacleConfig,
    ground: &'a GroundMap,
    painter: &'a Painter,
    area: Option<&'a AreaContext>,
}

fn label_frame(
    ctx: &FrameContext<'_>,
    boxes: &[[f64; 4]],
    i: usize,
) -> Result<Vec<Tally>, AnnotateError> {
    let FrameContext {
        rec,
        out,
        cfg,
        obstacles,
        ground,
        painter,
        area,
    } = *ctx;
    let cam = &rec.calibration.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let t = rec.camera_times[i];
    let mut tallies: Vec<Tally> = cfg.variants.iter().map(|_| Tally::default()).collect();
    let overlay = cfg.overlay_every > 0 && i.is_multiple_of(cfg.overlay_every);
    let rgb = if overlay || obstacles.sky_fill {
        Some(rec.image(i)?)
    } else {
        None
    };
    let labels: Vec<FrameLabels> = match world_from_camera(rec, t) {
        None => {
            for tally in &mut tallies {
                tally.without_pose += 1;
            }
            let unknown = FrameLabels {
                train_ids: vec![trackletmapper_core::classes::UNKNOWN_ID; w * h],
                flags: vec![0; w * h],
                sources: SourcePixels::default(),
                occluded: 0,
            };
            vec![unknown; cfg.variants.len()]
        }
        Some(world_from_camera) => {
            let geometry = match frame_lidar(rec, i)? {
                Some(lidar) => Some(frame_geometry(
                    rec,
                    &lidar,
                    ground,
                    // The camera image tells sky from structure above the LiDAR's reach.
                    rgb.as_ref().filter(|_| obstacles.sky_fill),
                    obstacles,
                )?),
                None => {
                    for tally in &mut tallies {
                        tally.without_lidar += 1;
                    }
                    None
                }
            };
            let no_depth = vec![f32::NAN; w * h];
            let no_obstacle = vec![false; w * h];
            let input = FrameInputs {
                t,
                world_from_camera,
                depth: geometry.as_ref().map_or(&no_depth, |g| &g.depth),
                obstacle: geometry.as_ref().map_or(&no_obstacle, |g| &g.obstacle),
                height_above_ground: geometry
                    .as_ref()
                    .map_or(&no_depth, |g| &g.height_above_ground),
                boxes,
            };
            match area {
                None => cfg
                    .variants
                    .iter()
                    .map(|&v| painter.paint(&input, v))
                    .collect::<Result<_, _>>()?,
                Some(area) => {
                    let c = world_from_camera.translation.vector;
                    let z_below = ground.height_near(c.x, c.y, 2.0).unwrap_or_else(|| {
                        rec.poses
                            .interpolate(t)
                            .map_or(c.z - 1.5, |p| p.translation.vector.z)
                    });
                    let occlusion = cfg.labels.occlusion_test.then_some((
                        cfg.labels.occlusion_absolute_m,
                        cfg.labels.occlusion_relative,
                    ));
                    let mut out = Vec::new();
                    for (&v, tally) in cfg.variants.iter().zip(&mut tallies) {
                        let evidence = if v == Variant::Ego {
                            &area.ego_evidence
                        } else {
                            &area.evidence
                        };
                        let f = area.labeller.frame_flags(
                            evidence,
                            ground,
                            &world_from_camera,
                            z_below,
                            input.obstacle,
                            input.depth,
                            occlusion,
                        );
                        tally.no_evidence += f.no_evidence;
                        out.push(painter.paint_with_flags(&input, f.flags, f.occluded)?);
                    }
                    out
                }
            }
        }
    };
    for ((&variant, l), tally) in cfg.variants.iter().zip(&labels).zip(&mut tallies) {
        let v = variant.name();
        write_png_gray8(
            &out.join(files::frame(v, "labels", i)),
            &gray(w, h, l.train_ids.clone())?,
        )?;
        write_png_gray8(
            &out.join(files::frame(v, "sources", i)),
            &gray(w, h, l.flags.clone())?,
        )?;
        let colour: Vec<u8> = l
            .train_ids
            .iter()
            .flat_map(|&id| trackletmapper_core::classes::train_id_colour(id))
            .collect();
        crate::recording::write_png(
            &out.join(files::frame(v, "color", i)),
            &rgb_image(w, h, colour)?,
        )?;
        if let Some(img) = rgb.as_ref().filter(|_| overlay) {
            let blended = crate::segment::infer::overlay(img.as_raw(), &l.train_ids);
            crate::recording::write_png(
                &out.join(files::frame(v, "overlays", i)),
                &rgb_image(w, h, blended)?,
            )?;
        }
        tally.add_frame(l);
    }
    Ok(tallies)
}

/// Frames per second from the median interval of the camera timestamps.
fn camera_rate(times: &[f64]) -> Option<f64> {
    let mut dt: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    dt.sort_by(f64::total_cmp);
    let median = *dt.get(dt.len() / 2)?;
    (median > 0.0).then(|| 1.0 / median)
}

fn gray(w: usize, h: usize, data: Vec<u8>) -> Result<image::GrayImage, AnnotateError> {
    image::GrayImage::from_raw(w as u32, h as u32, data)
        .ok_or_else(|| AnnotateError::invalid("annotate", "label image of the wrong size"))
}

fn rgb_image(w: usize, h: usize, data: Vec<u8>) -> Result<image::RgbImage, AnnotateError> {
    image::RgbImage::from_raw(w as u32, h as u32, data)
        .ok_or_else(|| AnnotateError::invalid("annotate", "colour image of the wrong size"))
}
