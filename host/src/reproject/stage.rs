//! The `reproject` stage: the map's mesh into every camera frame of a recording → D1.
//!
//! Per frame (in parallel, one render target per worker): the camera pose from the SLAM
//! poses, the mesh rendered with the z-buffer ([`render`]); pixels the mesh covers take
//! the mesh's class, then the annotation stage's obstacle pixels (its `sources/` images,
//! bit [`SourceFlags::OBSTACLE`]: LiDAR obstacles and tracked boxes) go on top — the map
//! holds only the ground — and pixels of ground the map never observed stay 255.
//!
//! `sources/` of D1 records where each label came from: [`MAP_BIT`] for the mesh, the
//! annotation's obstacle bits copied. Every file is written atomically and each frame is
//! a pure function of its inputs, so a rerun after an interruption rewrites the same
//! bytes; `stats.json`, written last, marks the dataset complete.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Isometry3;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};
use trackletmapper_core::classes::{train_id_colour, SurfaceClass, NUM_CLASSES, UNKNOWN_ID};
use trackletmapper_core::footprint::SourceFlags;

use super::render::{render, LabelMode, RenderMesh, RenderOptions, RenderTarget};
use crate::annotate::labels::BOX_OBSTACLE_BIT;
use crate::annotate::lidar::world_from_camera;
use crate::annotate::stage::{files as annotation_files, Progress};
use crate::map::stage::files as map_files;
use crate::map::MapError;
use crate::recording::{write_png_gray8, Recording};
use crate::segment::dataset::read_label_png;

/// `sources/` bit of pixels labelled by the map's mesh.
pub const MAP_BIT: u8 = 32;

/// Default output directory, relative to the recording.
pub const DEFAULT_DIR: &str = "annotation/d1";

/// Everything the stage can be told.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ReprojectConfig {
    /// Mesh farther than this from the camera is not drawn (metres).
    pub max_range_m: f64,
    /// Near clipping plane (metres).
    pub near_m: f64,
    /// Side of the mesh's culling chunks (metres).
    pub chunk_m: f64,
    /// Label dataset whose `sources/` obstacle bits go on top, relative to the recording
    /// (`None`: no obstacles — the map's classes only).
    pub obstacles_from: Option<PathBuf>,
    /// Write a colour overlay for every n-th frame (0 = none).
    pub overlay_every: usize,
}

impl Default for ReprojectConfig {
    fn default() -> Self {
        ReprojectConfig {
            max_range_m: 50.0,
            near_m: 0.1,
            chunk_m: 8.0,
            obstacles_from: Some(PathBuf::from("annotation/d0")),
            overlay_every: 10,
        }
    }
}

/// `stats.json` of D1.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ReprojectStats {
    pub recording: PathBuf,
    pub map: PathBuf,
    pub frames: usize,
    pub frames_without_pose: usize,
    /// Frames in which the mesh covers no pixel.
    pub frames_without_map: usize,
    pub pixels: u64,
    pub labelled_pixels: u64,
    pub class_pixels: [u64; NUM_CLASSES],
    /// Pixels covered by the mesh (before the obstacles go on top).
    pub map_pixels: u64,
    pub obstacle_pixels: u64,
    /// Labelled share of all pixels.
    pub labelled_share: f64,
    pub seconds: f64,
    pub frames_per_second: f64,
    pub config: ReprojectConfig,
}

#[derive(Default)]
struct Tally {
    pixels: u64,
    labelled: u64,
    classes: [u64; NUM_CLASSES],
    map: u64,
    obstacle: u64,
    without_pose: usize,
    without_map: usize,
}

impl Tally {
    fn merge(mut self, o: Tally) -> Tally {
        self.pixels += o.pixels;
        self.labelled += o.labelled;
        for (a, b) in self.classes.iter_mut().zip(o.classes) {
            *a += b;
        }
        self.map += o.map;
        self.obstacle += o.obstacle;
        self.without_pose += o.without_pose;
        self.without_map += o.without_map;
        self
    }
}

/// Renders the mesh of `map_dir` into every frame of `rec`, writing D1 into `out`.
pub fn reproject(
    rec: &Recording,
    map_dir: &Path,
    out: &Path,
    cfg: &ReprojectConfig,
    progress: &dyn Progress,
) -> Result<ReprojectStats, MapError> {
    let started = Instant::now();
    let frames = rec.camera_times.len();
    if frames == 0 {
        return Err(MapError::invalid(
            rec.path(crate::recording::layout::CAMERA_TIMES),
            "the recording has no camera frames: nothing to reproject",
        ));
    }
    let mesh_path = map_dir.join(map_files::MESH);
    if !mesh_path.is_file() {
        return Err(MapError::invalid(
            map_dir,
            "no mesh.ply: not a finished map directory (build it with `trackletmapper map`)",
        ));
    }
    let mesh = crate::mesh::ply::read_ply(&mesh_path)
        .map_err(|e| MapError::invalid(&mesh_path, e.to_string()))?;
    if !(cfg.chunk_m.is_finite() && cfg.chunk_m > 0.0) {
        return Err(MapError::Config(format!(
            "chunk_m: expected a positive number of metres, found {}",
            cfg.chunk_m
        )));
    }
    let render_mesh = RenderMesh::new(&mesh, cfg.chunk_m);
    let opts = RenderOptions {
        near_m: cfg.near_m,
        max_range_m: cfg.max_range_m,
        label_mode: LabelMode::Interpolated,
    };
    let obstacles_dir = cfg.obstacles_from.as_ref().map(|d| {
        if d.is_absolute() {
            d.clone()
        } else {
            rec.root.join(d)
        }
    });
    if let Some(d) = &obstacles_dir {
        if !d.join("sources").is_dir() {
            return Err(MapError::invalid(
                d,
                "no sources/ directory: the obstacles come from the annotation stage's label dataset (run `trackletmapper annotate`), or set obstacles_from to none",
            ));
        }
    }
    check_poses_near_mesh(rec, &mesh, map_dir, cfg.max_range_m)?;
    for kind in ["labels", "sources", "color", "overlays"] {
        std::fs::create_dir_all(out.join(kind))
            .map_err(|e| MapError::invalid(out.join(kind), format!("cannot create: {e}")))?;
    }
    crate::fsutil::remove_stale_temps(out)?;
    progress.step("reproject", frames as u64);
    let tally = (0..frames)
        .into_par_iter()
        .map_init(RenderTarget::new, |target, i| {
            let r = reproject_frame(
                rec,
                i,
                &render_mesh,
                &opts,
                obstacles_dir.as_deref(),
                out,
                cfg,
                target,
            );
            progress.inc();
            r
        })
        .try_reduce(Tally::default, |a, b| Ok(a.merge(b)))?;
    if tally.without_map + tally.without_pose == frames {
        return Err(MapError::invalid(
            map_dir,
            format!(
                "the map's mesh is not visible from any camera pose of {} (the poses are outside the map, or it is another area's map)",
                rec.root.display()
            ),
        ));
    }
    let seconds = started.elapsed().as_secs_f64();
    let stats = ReprojectStats {
        recording: rec.root.clone(),
        map: map_dir.to_path_buf(),
        frames,
        frames_without_pose: tally.without_pose,
        frames_without_map: tally.without_map,
        pixels: tally.pixels,
        labelled_pixels: tally.labelled,
        class_pixels: tally.classes,
        map_pixels: tally.map,
        obstacle_pixels: tally.obstacle,
        labelled_share: tally.labelled as f64 / tally.pixels.max(1) as f64,
        seconds,
        frames_per_second: frames as f64 / seconds.max(1e-9),
        config: cfg.clone(),
    };
    let json = serde_json::to_string_pretty(&stats)
        .map_err(|e| MapError::invalid(out, format!("stats.json: {e}")))?;
    crate::fsutil::write_bytes_atomic(&out.join(annotation_files::STATS), json.as_bytes())?;
    Ok(stats)
}

/// Refuses, before anything is written, a recording none of whose camera positions comes
/// within `range` of the mesh's bounding box (another area's map, or poses in another
/// frame).
fn check_poses_near_mesh(
    rec: &Recording,
    mesh: &crate::mesh::SemanticMesh,
    map_dir: &Path,
    range: f64,
) -> Result<(), MapError> {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in &mesh.positions {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let near = rec.camera_times.iter().any(|&t| {
        world_from_camera(rec, t).is_some_and(|pose| {
            let c = pose.translation.vector;
            let dx = (lo[0] - c.x).max(c.x - hi[0]).max(0.0);
            let dy = (lo[1] - c.y).max(c.y - hi[1]).max(0.0);
            dx.hypot(dy) <= range
        })
    });
    if near {
        return Ok(());
    }
    Err(MapError::invalid(
        map_dir,
        format!(
            "the map's mesh (x {:.1}…{:.1} m, y {:.1}…{:.1} m) is not visible from any camera pose of {}: its poses are all farther than {range} m from it (another area's map?)",
            lo[0],
            hi[0],
            lo[1],
            hi[1],
            rec.root.display()
        ),
    ))
}

#[allow(clippy::too_many_arguments)]
fn reproject_frame(
    rec: &Recording,
    i: usize,
    mesh: &RenderMesh,
    opts: &RenderOptions,
    obstacles_dir: Option<&Path>,
    out: &Path,
    cfg: &ReprojectConfig,
    target: &mut RenderTarget,
) -> Result<Tally, MapError> {
    let cam = &rec.calibration.camera;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let mut tally = Tally {
        pixels: (w * h) as u64,
        ..Default::default()
    };
    let t = rec.camera_times.get(i).copied().unwrap_or(f64::NAN);
    let camera_from_world: Option<Isometry3<f64>> = world_from_camera(rec, t).map(|p| p.inverse());
    let mut labels = vec![UNKNOWN_ID; w * h];
    let mut sources = vec![0u8; w * h];
    match camera_from_world {
        Some(pose) => {
            render(mesh, cam, &pose, opts, target)
                .map_err(|e| MapError::invalid(rec.root.clone(), format!("frame {i}: {e}")))?;
            for ((l, s), &m) in labels
                .iter_mut()
                .zip(sources.iter_mut())
                .zip(&target.labels)
            {
                if m != UNKNOWN_ID {
                    *l = m;
                    *s = MAP_BIT;
                    tally.map += 1;
                }
            }
            if tally.map == 0 {
                tally.without_map = 1;
            }
        }
        None => tally.without_pose = 1,
    }
    if let Some(dir) = obstacles_dir {
        let path = dir.join("sources").join(format!("{i:06}.png"));
        let bits = read_label_png(&path, w as u32, h as u32)?;
        let obstacle = SourceFlags::OBSTACLE.bits();
        for ((l, s), &b) in labels.iter_mut().zip(sources.iter_mut()).zip(&bits) {
            if b & obstacle != 0 {
                *l = SurfaceClass::Obstacle.train_id();
                *s = (*s & !MAP_BIT) | (b & (obstacle | BOX_OBSTACLE_BIT));
                tally.obstacle += 1;
            }
        }
    }
    for &l in &labels {
        if let Some(c) = tally.classes.get_mut(usize::from(l)) {
            *c += 1;
            tally.labelled += 1;
        }
    }
    let frame = |kind: &str| out.join(kind).join(format!("{i:06}.png"));
    let gray = |data: Vec<u8>| {
        image::GrayImage::from_raw(w as u32, h as u32, data)
            .ok_or_else(|| MapError::invalid(out, "image size mismatch"))
    };
    let colour: Vec<u8> = labels
        .iter()
        .flat_map(|&l| {
            if l == UNKNOWN_ID {
                [0; 3]
            } else {
                train_id_colour(l)
            }
        })
        .collect();
    if cfg.overlay_every > 0 && i.is_multiple_of(cfg.overlay_every) {
        let rgb = rec.image(i)?;
        let blended = crate::segment::infer::overlay(rgb.as_raw(), &labels);
        crate::segment::infer::write_png(
            &frame("overlays"),
            w,
            h,
            image::ExtendedColorType::Rgb8,
            &blended,
        )?;
    }
    crate::segment::infer::write_png(
        &frame("color"),
        w,
        h,
        image::ExtendedColorType::Rgb8,
        &colour,
    )?;
    write_png_gray8(&frame("sources"), &gray(sources)?)?;
    write_png_gray8(&frame("labels"), &gray(labels)?)?;
    Ok(tally)
}
