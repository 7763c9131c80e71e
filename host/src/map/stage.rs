//! The `map` stage: predictions of every frame of every recording → one global map.
//!
//! Per recording: load the annotation stage's ground map, then in batches of frames run
//! the pixel source (the ONNX model, or a label directory for ablations), and per frame
//! (in parallel) compute the LiDAR obstacle mask ([`frame_geometry`], the annotation
//! stage's code) and the cell samples ([`observe_frame`]); fuse the frames in time order
//! into that recording's shard. The map is the exact merge of the shards
//! ([`super::sums`]): the same whatever the order or grouping, so per-recording maps
//! reduced by any tree of `merge-maps` equal one `map` over all the recordings.
//!
//! Resume: after each recording its shard is written and the manifest `map.toml` records
//! the shard's key — a digest of the recording's path, the pixel source (model bytes) and
//! the fusion settings (not the costmap or mesh ones, which only change exports). A rerun
//! reuses every shard whose key still matches and rebuilds the rest, so an interrupted run
//! restarts at the recording it was working on and a changed model or fusion setting
//! never mixes into an old map. Every file is written atomically.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use trackletmapper_core::grid::GridConfig;

use super::export::{self, CostmapConfig};
use super::observe::{
    labels_over, observe_frame, one_hot, FrameObservations, ObserveConfig, PixelCounts,
    PixelProbabilities, PixelRays,
};
use super::store;
use super::sums::MapSums;
use super::tiles::TiledMap;
use super::MapError;
use crate::annotate::ground::GroundMap;
use crate::annotate::lidar::{frame_lidar, world_from_camera};
use crate::annotate::obstacles::{frame_geometry, ObstacleConfig};
use crate::annotate::stage::Progress;
use crate::mesh::ply::write_ply;
use crate::mesh::smooth::TaubinParams;
use crate::mesh::triangulate::{triangulate, GridFrame, MeshCell};
use crate::mesh::SemanticMesh;
use crate::recording::{layout, Recording};
use crate::segment::dataset::{label_frame_path, read_label_png};
use crate::segment::infer::Segmenter;

/// File names inside a map directory (the rasters are in [`export::files`]).
pub mod files {
    pub const MANIFEST: &str = "map.toml";
    pub const CELLS: &str = "cells.bin";
    /// The exact sums of the shards ([`super::super::sums`]), which `merge-maps` merges.
    pub const SUMS: &str = "sums.bin";
    pub const SUMMARY: &str = "map.json";
    pub const MESH: &str = "mesh.ply";
    pub const SHARDS: &str = "shards";
}

/// Format version of the map directory.
pub const FORMAT_VERSION: u32 = 1;

/// Everything the stage can be told.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapConfig {
    /// Map cell size (metres).
    pub cell_size_m: f64,
    /// Clamp bounds of the per-class evidence, 1/16 nat (the core's `GridConfig`).
    pub clamp: (i8, i8),
    pub observe: ObserveConfig,
    /// Skip pixels the LiDAR obstacle mask marks (they are not ground).
    pub mask_obstacles: bool,
    /// `None`: [`ObstacleConfig::for_focal_length`] of the recording's camera.
    pub obstacles: Option<ObstacleConfig>,
    pub costmap: CostmapConfig,
    /// Smoothing of the semantic mesh (Taubin λ, μ, iterations).
    pub mesh: TaubinParams,
    /// Frames per model batch.
    pub batch: usize,
}

impl Default for MapConfig {
    fn default() -> Self {
        let g = GridConfig::DEFAULT;
        MapConfig {
            cell_size_m: 0.2,
            clamp: (g.clamp_min(), g.clamp_max()),
            observe: ObserveConfig::default(),
            mask_obstacles: true,
            obstacles: None,
            costmap: CostmapConfig::default(),
            mesh: TaubinParams::default(),
            batch: 8,
        }
    }
}

impl MapConfig {
    fn grid(&self) -> Result<GridConfig, MapError> {
        if !(self.cell_size_m.is_finite() && self.cell_size_m > 0.0) {
            return Err(MapError::Config(format!(
                "cell_size_m: expected a positive number of metres, found {}",
                self.cell_size_m
            )));
        }
        if !(self.observe.max_range_m.is_finite() && self.observe.max_range_m > 0.0) {
            return Err(MapError::Config(format!(
                "observe.max_range_m: expected a positive number, found {}",
                self.observe.max_range_m
            )));
        }
        GridConfig::new(self.clamp.0, self.clamp.1).map_err(|_| {
            MapError::Config(format!(
                "clamp: expected (min <= 0, max >= 0), found {:?}",
                self.clamp
            ))
        })
    }
}

/// An ONNX segmentation model (ours or a user's, through `ort`).
#[derive(Clone, Debug)]
pub struct ModelSource {
    pub model: PathBuf,
    pub sidecar: Option<PathBuf>,
    pub class_map: Option<Vec<u8>>,
    pub threads: usize,
}

/// Where the per-pixel class probabilities come from: a model, label images, or both.
#[derive(Clone, Debug, Default)]
pub struct PixelSource {
    pub model: Option<ModelSource>,
    /// Label images (one-hot), relative to each recording: a label dataset such as
    /// `annotation/d0`, or `gt` — the **oracle ablation** that isolates back-projection
    /// and fusion from the model (the only way ground truth reaches this stage). With a
    /// model, a labelled pixel takes its label instead of the prediction; alone, the
    /// unlabelled (255) pixels are skipped.
    pub labels: Option<PathBuf>,
}

impl PixelSource {
    pub fn model(model: ModelSource) -> PixelSource {
        PixelSource {
            model: Some(model),
            labels: None,
        }
    }

    pub fn labels(dir: impl Into<PathBuf>) -> PixelSource {
        PixelSource {
            model: None,
            labels: Some(dir.into()),
        }
    }
}

/// The manifest `map.toml`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    pub format_version: u32,
    pub cell_size_m: f64,
    pub clamp: (i8, i8),
    /// The pixel source, for people (`model.onnx` or a label directory).
    pub source: String,
    pub recordings: Vec<ShardEntry>,
    /// True once the merged map and every export are written.
    pub complete: bool,
}

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardEntry {
    pub recording: PathBuf,
    /// Relative to the map directory.
    pub shard: PathBuf,
    /// Resume key (hex digest of recording, source and configuration).
    pub key: String,
    /// What the recording gave when the shard was built, reported again in `map.json`
    /// when a rerun reuses the shard, so a resumed map's summary equals an uninterrupted
    /// one's. Absent in manifests of earlier versions (then reported as zeros).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub counts: Option<ShardCounts>,
}

/// What a recording's shard counted: kept with the shard in `map.toml`, so a resumed
/// run's `map.json` equals an uninterrupted run's.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ShardCounts {
    pub frames: usize,
    pub frames_without_pose: usize,
    /// Frames without a LiDAR scan nearby: fused without the obstacle mask.
    pub frames_without_lidar: usize,
    pub pixels: PixelCounts,
    /// Cell observations fused.
    pub observations: u64,
}

/// What one recording gave (in `map.json`: the counts' fields sit beside `recording`).
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct RecordingSummary {
    pub recording: PathBuf,
    #[serde(flatten)]
    pub counts: ShardCounts,
    pub cells: usize,
    /// False when the shard was reused from an earlier run.
    pub built: bool,
    pub seconds: f64,
    /// Time spent in the pixel source (model inference or label reading).
    pub seconds_source: f64,
}

impl RecordingSummary {
    /// The summary of a recording whose shard was built by an earlier run.
    fn reused(recording: PathBuf, counts: ShardCounts, cells: usize) -> RecordingSummary {
        RecordingSummary {
            recording,
            counts,
            cells,
            built: false,
            seconds: 0.0,
            seconds_source: 0.0,
        }
    }
}

/// `map.json`.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct MapSummary {
    pub recordings: Vec<RecordingSummary>,
    pub cells: usize,
    pub tiles: usize,
    pub mesh_vertices: usize,
    pub mesh_faces: usize,
    pub seconds: f64,
    /// Back-projection + fusion throughput of the recordings built in this run (the model
    /// excluded): fused pixels and cell observations per second of wall time.
    pub fused_pixels_per_second: f64,
    pub cell_observations_per_second: f64,
    pub config: MapConfig,
}

/// FNV-1a, 64 bit: a stable digest for resume keys (not for security).
fn fnv1a(mut h: u64, bytes: &[u8]) -> u64 {
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

fn source_digest(source: &PixelSource) -> Result<(String, u64), MapError> {
    const SEED: u64 = 0xcbf2_9ce4_8422_2325;
    let mut h = SEED;
    let mut names = Vec::new();
    if let Some(m) = &source.model {
        let bytes = std::fs::read(&m.model)
            .map_err(|e| MapError::invalid(&m.model, format!("cannot read the model: {e}")))?;
        h = fnv1a(h, &bytes);
        let side = m
            .sidecar
            .clone()
            .unwrap_or_else(|| crate::segment::ModelSidecar::path_for(&m.model));
        if let Ok(s) = std::fs::read(&side) {
            h = fnv1a(h, &sidecar_inference_part(s));
        }
        h = fnv1a(h, format!("{:?}", m.class_map).as_bytes());
        names.push(m.model.display().to_string());
    }
    if let Some(dir) = &source.labels {
        h = fnv1a(h, dir.to_string_lossy().as_bytes());
        names.push(format!("labels:{}", dir.display()));
    }
    if names.is_empty() {
        return Err(MapError::Config(
            "no pixel source: give a model and/or labels".into(),
        ));
    }
    Ok((names.join(" + "), h))
}

/// What of a model sidecar changes the model's pixels (input size, normalisation, classes,
/// …): all but its `training` and `metrics` record, whose timings differ between two
/// trainings of the same weights. A sidecar that is not JSON counts byte for byte.
fn sidecar_inference_part(bytes: Vec<u8>) -> Vec<u8> {
    match serde_json::from_slice::<serde_json::Value>(&bytes) {
        Ok(serde_json::Value::Object(mut fields)) => {
            fields.remove("training");
            fields.remove("metrics");
            serde_json::to_vec(&fields).unwrap_or(bytes)
        }
        _ => bytes,
    }
}

fn read_manifest(out: &Path) -> Result<Option<Manifest>, MapError> {
    let path = out.join(files::MANIFEST);
    if !path.is_file() {
        return Ok(None);
    }
    let text = std::fs::read_to_string(&path)
        .map_err(|e| MapError::invalid(&path, format!("cannot read: {e}")))?;
    let m: Manifest = toml::from_str(&text).map_err(|e| {
        MapError::invalid(
            &path,
            format!(
                "{}: expected a map manifest written by `trackletmapper map` ({})",
                crate::recording::calib_toml_location(&text, &e),
                e.message()
            ),
        )
    })?;
    Ok(Some(m))
}

fn write_manifest(out: &Path, m: &Manifest) -> Result<(), MapError> {
    let text = toml::to_string(m)
        .map_err(|e| MapError::invalid(out.join(files::MANIFEST), e.to_string()))?;
    let text = format!("# TrackletMapper map directory (docs/FORMAT.md \"Map directory\")\n{text}");
    crate::fsutil::write_bytes_atomic(&out.join(files::MANIFEST), text.as_bytes())?;
    Ok(())
}

/// Reads a finished map directory: its manifest and merged cells.
pub fn read_map(dir: &Path) -> Result<(Manifest, TiledMap), MapError> {
    let Some(m) = read_manifest(dir)? else {
        return Err(MapError::invalid(
            dir,
            "not a map directory (no map.toml): build one with `trackletmapper map`",
        ));
    };
    if m.format_version != FORMAT_VERSION {
        return Err(MapError::invalid(
            dir.join(files::MANIFEST),
            format!(
                "field format_version: expected {FORMAT_VERSION}, found {}",
                m.format_version
            ),
        ));
    }
    if !m.complete {
        return Err(MapError::invalid(
            dir.join(files::MANIFEST),
            "field complete: expected true, found false: the map is incomplete (an interrupted `trackletmapper map`): run it again to finish",
        ));
    }
    let map = store::read(&dir.join(files::CELLS))?;
    Ok((m, map))
}

/// Builds (or resumes) the map of `recordings` into `out` (module doc).
pub fn build_map(
    recordings: &[PathBuf],
    source: &PixelSource,
    out: &Path,
    cfg: &MapConfig,
    progress: &dyn Progress,
) -> Result<MapSummary, MapError> {
    let start = Instant::now();
    let grid = cfg.grid()?;
    if recordings.is_empty() {
        return Err(MapError::Config("no recordings to map".into()));
    }
    std::fs::create_dir_all(out.join(files::SHARDS))
        .map_err(|e| MapError::invalid(out, format!("cannot create the map directory: {e}")))?;
    crate::fsutil::remove_stale_temps(out)?;
    let previous = read_manifest(out)?;
    if let Some(p) = &previous {
        if p.cell_size_m != cfg.cell_size_m || p.clamp != cfg.clamp {
            return Err(MapError::invalid(
                out,
                format!(
                    "this map directory holds a map with cell size {} m and clamp {:?}; this run uses {} m and {:?}: choose another --out (maps of different cell sizes do not merge)",
                    p.cell_size_m, p.clamp, cfg.cell_size_m, cfg.clamp
                ),
            ));
        }
    }
    let (source_name, source_key) = source_digest(source)?;
    // Only what changes a shard's cells goes into its key: a new costmap or mesh setting
    // re-exports the map without re-fusing it.
    let cfg_json = serde_json::to_string(&(
        cfg.cell_size_m,
        cfg.clamp,
        &cfg.observe,
        cfg.mask_obstacles,
        &cfg.obstacles,
    ))
    .unwrap_or_default();
    let mut segmenter = match &source.model {
        Some(m) => Some(Segmenter::load(
            &m.model,
            m.sidecar.as_deref(),
            m.class_map.clone(),
            m.threads,
        )?),
        None => None,
    };

    let mut manifest = Manifest {
        format_version: FORMAT_VERSION,
        cell_size_m: cfg.cell_size_m,
        clamp: cfg.clamp,
        source: source_name,
        recordings: Vec::new(),
        complete: false,
    };
    let mut sums = MapSums::new(cfg.cell_size_m, grid);
    let mut summaries = Vec::new();
    let mut built_time = 0.0;
    let (mut built_pixels, mut built_obs) = (0u64, 0u64);
    for (r, rec_path) in recordings.iter().enumerate() {
        let canonical = rec_path.canonicalize().unwrap_or_else(|_| rec_path.clone());
        let name: String = canonical
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_else(|| "recording".into())
            .chars()
            .map(|c| {
                if c.is_ascii_alphanumeric() || c == '-' || c == '_' {
                    c
                } else {
                    '_'
                }
            })
            .collect();
        let shard = PathBuf::from(files::SHARDS).join(format!("{r:03}-{name}.bin"));
        let mut h = fnv1a(source_key, canonical.to_string_lossy().as_bytes());
        h = fnv1a(h, cfg_json.as_bytes());
        let key = format!("{h:016x}");
        let reusable = previous.as_ref().is_some_and(|p| {
            p.recordings
                .iter()
                .any(|e| e.shard == shard && e.key == key)
        }) && out.join(&shard).is_file();
        let t0 = Instant::now();
        let (shard_map, summary) = if reusable {
            let m = store::read(&out.join(&shard))?;
            let counts = previous
                .as_ref()
                .and_then(|p| p.recordings.iter().find(|e| e.shard == shard))
                .and_then(|e| e.counts.clone())
                .unwrap_or_default();
            let summary = RecordingSummary::reused(rec_path.clone(), counts, m.observed_count());
            (m, summary)
        } else {
            let rec = Recording::open(rec_path)?;
            let (m, mut s) = map_recording(&rec, segmenter.as_mut(), source, cfg, grid, progress)?;
            store::write(&out.join(&shard), &m)?;
            s.seconds = t0.elapsed().as_secs_f64();
            built_time += s.seconds - s.seconds_source;
            built_pixels += s.counts.pixels.fused;
            built_obs += s.counts.observations;
            (m, s)
        };
        manifest.recordings.push(ShardEntry {
            recording: rec_path.clone(),
            shard,
            key,
            counts: Some(summary.counts.clone()),
        });
        write_manifest(out, &manifest)?;
        sums.merge(&MapSums::of_shard(&shard_map))?;
        summaries.push(summary);
    }

    let rate = |n: u64| {
        if built_time > 0.0 {
            n as f64 / built_time
        } else {
            0.0
        }
    };
    let throughput = (rate(built_pixels), rate(built_obs));
    finish(out, &sums, manifest, summaries, cfg, start, throughput)
}

/// Writes the merged cells, every export and the mesh, then `map.json` and the manifest
/// marked complete (last, so an interrupted run is never taken for a finished one).
fn finish(
    out: &Path,
    sums: &MapSums,
    mut manifest: Manifest,
    recordings: Vec<RecordingSummary>,
    cfg: &MapConfig,
    start: Instant,
    (fused_pixels_per_second, cell_observations_per_second): (f64, f64),
) -> Result<MapSummary, MapError> {
    let map = &sums.to_map();
    sums.write(&out.join(files::SUMS))?;
    store::write(&out.join(files::CELLS), map)?;
    export::write_rasters(out, map, &cfg.costmap)?;
    let mesh = semantic_mesh(map, &cfg.mesh)?;
    write_ply(&out.join(files::MESH), &mesh)?;
    let summary = MapSummary {
        recordings,
        cells: map.observed_count(),
        tiles: map.tile_count(),
        mesh_vertices: mesh.positions.len(),
        mesh_faces: mesh.faces.len(),
        seconds: start.elapsed().as_secs_f64(),
        fused_pixels_per_second,
        cell_observations_per_second,
        config: cfg.clone(),
    };
    let json = serde_json::to_string_pretty(&summary)
        .map_err(|e| MapError::invalid(out.join(files::SUMMARY), e.to_string()))?;
    crate::fsutil::write_bytes_atomic(&out.join(files::SUMMARY), json.as_bytes())?;
    manifest.complete = true;
    write_manifest(out, &manifest)?;
    Ok(summary)
}

/// Merges finished map directories — shards built separately, e.g. on other machines —
/// into `out` by their exact sums (`sums.bin`, [`super::sums`]): the result equals one
/// `map` run over all their recordings, in any order and grouping. Each input's merged
/// cells become one shard of `out`.
pub fn merge_maps(inputs: &[PathBuf], out: &Path, cfg: &MapConfig) -> Result<MapSummary, MapError> {
    let start = Instant::now();
    let grid = cfg.grid()?;
    if inputs.is_empty() {
        return Err(MapError::Config("no maps to merge".into()));
    }
    std::fs::create_dir_all(out.join(files::SHARDS))
        .map_err(|e| MapError::invalid(out, format!("cannot create the map directory: {e}")))?;
    crate::fsutil::remove_stale_temps(out)?;
    let mut merged = MapSums::new(cfg.cell_size_m, grid);
    let mut manifest = Manifest {
        format_version: FORMAT_VERSION,
        cell_size_m: cfg.cell_size_m,
        clamp: cfg.clamp,
        source: String::new(),
        recordings: Vec::new(),
        complete: false,
    };
    let mut summaries = Vec::new();
    for (i, dir) in inputs.iter().enumerate() {
        let (m, map) = read_map(dir)?;
        let sums_path = dir.join(files::SUMS);
        if !sums_path.is_file() {
            return Err(MapError::invalid(
                &sums_path,
                "missing: the map was written before maps kept their exact sums; build it again with `trackletmapper map`",
            ));
        }
        merged
            .merge(&MapSums::read(&sums_path)?)
            .map_err(|e| MapError::invalid(dir, e.to_string()))?;
        let shard = PathBuf::from(files::SHARDS).join(format!("{i:03}-merged.bin"));
        store::write(&out.join(&shard), &map)?;
        let keys: Vec<&str> = m.recordings.iter().map(|e| e.key.as_str()).collect();
        for e in &m.recordings {
            summaries.push(RecordingSummary::reused(
                e.recording.clone(),
                e.counts.clone().unwrap_or_default(),
                0,
            ));
        }
        manifest.recordings.push(ShardEntry {
            recording: dir.clone(),
            shard,
            key: format!("{:016x}", fnv1a(0, keys.join(",").as_bytes())),
            counts: None,
        });
        if manifest.source.is_empty() {
            manifest.source = m.source;
        } else if manifest.source != m.source {
            manifest.source = format!("{} + {}", manifest.source, m.source);
        }
    }
    finish(out, &merged, manifest, summaries, cfg, start, (0.0, 0.0))
}

/// The map's observed cells at their ground heights as a smoothed semantic mesh.
pub fn semantic_mesh(map: &TiledMap, smoothing: &TaubinParams) -> Result<SemanticMesh, MapError> {
    let cells: Vec<MeshCell> = map
        .observed()
        .filter_map(|c| {
            Some(MeshCell {
                cell: c.cell,
                height_m: f64::from(c.height?.0) / 1000.0,
                probabilities: c.state.probabilities()?,
            })
        })
        .collect();
    let frame = GridFrame {
        origin_x: 0.0,
        origin_y: 0.0,
        cell_size: map.cell_size(),
    };
    let mut mesh = triangulate(&cells, &frame)?;
    smoothing.apply(&mut mesh)?;
    Ok(mesh)
}

/// One frame's observations, or why it has none.
pub struct FrameResult {
    pub observations: FrameObservations,
    /// No SLAM pose at the frame's time: nothing observed.
    pub no_pose: bool,
    /// No LiDAR scan near the frame's time: observed without the obstacle mask.
    pub no_lidar: bool,
}

/// Fuses one recording into its own shard.
fn map_recording(
    rec: &Recording,
    mut segmenter: Option<&mut Segmenter>,
    source: &PixelSource,
    cfg: &MapConfig,
    grid: GridConfig,
    progress: &dyn Progress,
) -> Result<(TiledMap, RecordingSummary), MapError> {
    let frames = rec.camera_times.len();
    if frames == 0 {
        return Err(MapError::invalid(
            rec.path(layout::CAMERA_TIMES),
            "the recording has no camera frames: nothing to map",
        ));
    }
    let observer = FrameObserver::new(rec, cfg)?;
    let cam = &rec.calibration.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let label_dir = source.labels.as_ref().map(|d| rec.root.join(d));
    if let Some(d) = &label_dir {
        if !d.is_dir() {
            return Err(MapError::invalid(
                d,
                "no such label directory (give a label dataset such as annotation/d0, relative to each recording)",
            ));
        }
    }

    let mut map = TiledMap::new(cfg.cell_size_m, grid);
    let mut summary = RecordingSummary {
        recording: rec.root.clone(),
        counts: ShardCounts {
            frames,
            ..Default::default()
        },
        built: true,
        ..Default::default()
    };
    progress.step(&format!("map {}", rec.root.display()), frames as u64);
    let batch = segmenter
        .as_ref()
        .map_or(cfg.batch, |s| s.batch_size(cfg.batch))
        .max(1);
    for first in (0..frames).step_by(batch) {
        let ids: Vec<usize> = (first..(first + batch).min(frames)).collect();
        let images = ids
            .par_iter()
            .map(|&i| rec.image(i))
            .collect::<Result<Vec<_>, _>>()?;
        let t_source = Instant::now();
        let labels = match &label_dir {
            Some(dir) => Some(
                ids.par_iter()
                    .map(|&i| read_label_png(&label_frame_path(dir, i), w as u32, h as u32))
                    .collect::<Result<Vec<_>, _>>()?,
            ),
            None => None,
        };
        let predicted = match &mut segmenter {
            Some(seg) => {
                let raw: Vec<&[u8]> = images.iter().map(|im| im.as_raw().as_slice()).collect();
                Some(seg.predict(&raw, w, h)?)
            }
            None => None,
        };
        let probabilities: Vec<Vec<u8>> = match (predicted, labels) {
            (Some(p), None) => p.into_iter().map(|p| p.data).collect(),
            (None, Some(l)) => l.iter().map(|l| one_hot(l)).collect(),
            (Some(p), Some(l)) => p
                .into_iter()
                .zip(&l)
                .map(|(p, l)| labels_over(p.data, l))
                .collect(),
            (None, None) => return Err(MapError::Config("no pixel source".into())),
        };
        summary.seconds_source += t_source.elapsed().as_secs_f64();
        let results = ids
            .par_iter()
            .zip(images.par_iter())
            .zip(probabilities.par_iter())
            .map(|((&i, image), probs)| {
                let r = observer.observe(i, image, probs);
                progress.inc();
                r
            })
            .collect::<Result<Vec<_>, MapError>>()?;
        for r in results {
            let counts = &mut summary.counts;
            counts.frames_without_pose += usize::from(r.no_pose);
            counts.frames_without_lidar += usize::from(r.no_lidar);
            counts.pixels.add(&r.observations.pixel_counts);
            counts.observations += r.observations.cells.len() as u64;
            map.fuse_all(&r.observations.cells);
        }
    }
    summary.cells = map.observed_count();
    Ok((map, summary))
}

/// Everything needed to turn one camera frame of a recording into cell samples: its
/// LiDAR ground map, the pixel rays and the obstacle-mask settings. `map` fuses what it
/// returns; `coproc --recording` streams the same samples to the coprocessor.
pub struct FrameObserver<'a> {
    rec: &'a Recording,
    ground: GroundMap,
    rays: PixelRays,
    obstacles: ObstacleConfig,
    cfg: MapConfig,
}

impl<'a> FrameObserver<'a> {
    /// Reads the recording's ground map (`annotation/ground.toml`).
    pub fn new(rec: &'a Recording, cfg: &MapConfig) -> Result<FrameObserver<'a>, MapError> {
        cfg.grid()?;
        let annotation = rec.root.join(crate::annotate::stage::DEFAULT_DIR);
        if !annotation.join("ground.toml").is_file() {
            return Err(MapError::invalid(
                &annotation,
                "no ground map (ground.toml): run `trackletmapper annotate` on this recording first (mapping back-projects onto its LiDAR ground)",
            ));
        }
        let cam = &rec.calibration.camera;
        Ok(FrameObserver {
            rec,
            ground: GroundMap::read(&annotation)?,
            rays: PixelRays::new(cam),
            obstacles: cfg
                .obstacles
                .clone()
                .unwrap_or_else(|| ObstacleConfig::for_focal_length(cam.fx, cam.fy)),
            cfg: cfg.clone(),
        })
    }

    /// The cell samples of frame `i` from its image and per-pixel probabilities.
    pub fn observe(
        &self,
        i: usize,
        image: &image::RgbImage,
        probabilities: &[u8],
    ) -> Result<FrameResult, MapError> {
        let rec = self.rec;
        let t = rec.camera_times.get(i).copied().unwrap_or(f64::NAN);
        let (Some(world_from_cam), Some(world_from_base)) =
            (world_from_camera(rec, t), rec.world_from_base(t))
        else {
            return Ok(FrameResult {
                observations: FrameObservations::default(),
                no_pose: true,
                no_lidar: false,
            });
        };
        let mut no_lidar = false;
        let mask = if self.cfg.mask_obstacles {
            match frame_lidar(rec, i)? {
                Some(lidar) => Some(
                    frame_geometry(rec, &lidar, &self.ground, Some(image), &self.obstacles)?
                        .obstacle,
                ),
                None => {
                    no_lidar = true;
                    None
                }
            }
        } else {
            None
        };
        let c = world_from_cam.translation.vector;
        let z_below = self
            .ground
            .height_near(c.x, c.y, 2.0)
            .unwrap_or(world_from_base.translation.vector.z);
        let observations = observe_frame(
            &self.rays,
            &world_from_cam,
            z_below,
            &self.ground,
            &PixelProbabilities {
                width: self.rays.width,
                height: self.rays.height,
                data: probabilities,
            },
            mask.as_deref(),
            self.cfg.cell_size_m,
            &self.cfg.observe,
        );
        Ok(FrameResult {
            observations,
            no_pose: false,
            no_lidar,
        })
    }
}
