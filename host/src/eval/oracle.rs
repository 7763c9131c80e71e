//! # Oracle labels: the *shape* of D0 painted with ground-truth classes (an ablation)
//!
//! `train --labels oracle-d0` / `oracle-ego`: what D0 would be with perfect tracks, depth
//! and classes — an upper bound for the annotation stage, never a default. The
//! ground-truth train id is kept only on pixels that (a) the core's footprint rasterizer
//! ([`trackletmapper_core::footprint`]) covers with the footprint of the ego trajectory
//! (half the robot base width, the whole run) or of an agent trajectory (pedestrian
//! 0.25 m, vehicle 1.0 m half-width, the ground-truth poses while the agent is visible in
//! the camera), occlusion-tested against the ground-truth depth, or (b) `oracle-d0` only:
//! are obstacle pixels hit by a LiDAR point (3×3 patch) or inside a detection box.
//!
//! `oracle-d0-paper` paints the same perfect footprints but classes them by the paper's
//! rule instead of the ground truth (ego and pedestrian → Pedestrian, vehicle → Road, both →
//! Crossing, through the core's [`resolve_in_place`]): what the rule itself costs, apart
//! from detection, tracking, depth and obstacle errors.
//!
//! This module reads `gt/` by design; it lives under `eval` because nothing but
//! ablations and evaluation may.

use std::collections::{BTreeMap, HashMap};

use nalgebra::{Isometry3, Point3, Vector3};

use trackletmapper_core::camera::PinholeCamera;
use trackletmapper_core::classes::{SurfaceClass, UNKNOWN_ID};
use trackletmapper_core::footprint::{
    resolve_in_place, Annotator, DepthImage, FlagImage, FootprintError, GroundPose, Occlusion,
    SourceFlags,
};

use crate::annotate::lidar::nearest;
use crate::recording::{layout, MotClass, Recording};
use crate::segment::dataset::{label_stats, FrameLabels, LabelStats};
use crate::segment::SegmentError;

/// Which oracle.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OracleVariant {
    /// Ego and agent footprints plus obstacles.
    D0,
    /// As [`OracleVariant::D0`], but the footprints classed by the paper's rule, not the
    /// ground truth (obstacles stay ground truth).
    D0PaperClasses,
    /// The ego footprint only.
    Ego,
}

impl OracleVariant {
    pub const ALL: [OracleVariant; 3] = [
        OracleVariant::D0,
        OracleVariant::D0PaperClasses,
        OracleVariant::Ego,
    ];

    /// The `--labels` name.
    pub fn name(self) -> &'static str {
        match self {
            OracleVariant::D0 => "oracle-d0",
            OracleVariant::D0PaperClasses => "oracle-d0-paper",
            OracleVariant::Ego => "oracle-ego",
        }
    }

    /// Whether agent footprints and obstacles are painted (not only the ego path).
    fn with_agents(self) -> bool {
        self != OracleVariant::Ego
    }
}

/// One trajectory in the world frame (f64): ground positions with headings, painted with
/// `flags` and dilated by `half_width`.
#[derive(Debug)]
struct Track {
    flags: SourceFlags,
    half_width: f32,
    /// `[x, y, z, yaw]` per pose.
    poses: Vec<[f64; 4]>,
}

/// Footprints farther than this from the camera are not painted (beyond the depth range of
/// 65 m, and they would only be culled after projection).
const PAINT_RANGE_M: f64 = 80.0;

/// Agents move < 3 m between camera frames; a bigger jump is a re-entry into view, and the
/// trajectory is split there instead of bridging the gap with a footprint.
const REENTRY_GAP_M: f64 = 3.0;

/// Builds oracle labels for the frames of one recording from its ground truth.
pub struct OracleLabeler<'r> {
    rec: &'r Recording,
    variant: OracleVariant,
    camera: PinholeCamera,
    tracks: Vec<Track>,
    world_from_base: crate::recording::PoseTrack,
    detections_by_frame: HashMap<u32, Vec<[f64; 4]>>,
}

impl<'r> OracleLabeler<'r> {
    pub fn new(rec: &'r Recording, variant: OracleVariant) -> Result<Self, SegmentError> {
        let camera = rec.calibration.pinhole().map_err(|e| {
            SegmentError::Dataset(format!(
                "{}: camera intrinsics unusable for footprints: {e:?}",
                rec.root.join(layout::CALIBRATION).display()
            ))
        })?;
        // Ground-truth poses (drift-free) match the ground-truth depth; fall back to SLAM.
        let world_from_base = if rec.path(layout::GT_POSES).is_file() {
            super::truth::poses(rec)?
        } else {
            rec.poses.clone()
        };
        let ego_poses = world_from_base
            .poses()
            .iter()
            .map(|p| {
                let t = p.pose.translation.vector;
                let forward = p.pose.rotation * Vector3::x();
                [t.x, t.y, t.z, forward.y.atan2(forward.x)]
            })
            .collect();
        let mut tracks = vec![Track {
            flags: SourceFlags::EGO,
            half_width: (rec.calibration.robot_base_width_m / 2.0) as f32,
            poses: ego_poses,
        }];

        let mut detections_by_frame: HashMap<u32, Vec<[f64; 4]>> = HashMap::new();
        if variant.with_agents() {
            tracks.extend(agent_tracks(rec)?);
            if rec.path(layout::DETECTIONS).is_file() {
                for d in rec.detections()? {
                    detections_by_frame.entry(d.frame).or_default().push([
                        d.left,
                        d.top,
                        d.left + d.width,
                        d.top + d.height,
                    ]);
                }
            }
        }
        Ok(OracleLabeler {
            rec,
            variant,
            camera,
            tracks,
            world_from_base,
            detections_by_frame,
        })
    }

    /// Paints every track's footprint into `flags` (one byte per pixel) with the core's
    /// annotator, occlusion-tested against the ground-truth depth (metres, ≤ 0 = none).
    /// Coordinates are taken relative to the camera position so that f32 keeps
    /// millimetres even in a city kilometres across.
    fn paint_footprints(
        &self,
        world_from_camera: &Isometry3<f64>,
        depth: &[f32],
        flags: &mut [u8],
    ) -> Result<(), SegmentError> {
        let (w, h) = (self.camera.width as usize, self.camera.height as usize);
        let fail = |what: &str, e: FootprintError| {
            SegmentError::Dataset(format!("{}: {what}: {e:?}", self.rec.root.display()))
        };
        let eye = world_from_camera.translation.vector;
        let local_from_camera = Isometry3::from_parts(
            nalgebra::Translation3::identity(),
            world_from_camera.rotation,
        );
        let camera_from_local: Isometry3<f32> = local_from_camera.inverse().cast();
        let annotator =
            Annotator::new(&self.camera, &camera_from_local).map_err(|e| fail("camera pose", e))?;
        let depth = DepthImage::new(w, h, depth).map_err(|e| fail("depth image", e))?;
        let mut image = FlagImage::new(w, h, flags).map_err(|e| fail("label image", e))?;
        let occlusion = Occlusion::default();
        let mut run: Vec<GroundPose> = Vec::new();
        for track in &self.tracks {
            run.clear();
            // Paint each maximal run of poses within range (a run of one pose paints nothing).
            for p in track.poses.iter().chain(std::iter::once(&[f64::NAN; 4])) {
                let (dx, dy, dz) = (p[0] - eye.x, p[1] - eye.y, p[2] - eye.z);
                if (dx * dx + dy * dy).sqrt() <= PAINT_RANGE_M {
                    run.push(GroundPose::new(
                        dx as f32,
                        dy as f32,
                        dz as f32,
                        p[3] as f32,
                    ));
                    continue;
                }
                if run.len() >= 2 {
                    annotator
                        .paint_track(
                            &run,
                            track.half_width,
                            track.flags,
                            &mut image,
                            Some((&depth, &occlusion)),
                        )
                        .map_err(|e| fail("footprint", e))?;
                }
                run.clear();
            }
        }
        Ok(())
    }

    /// The oracle needs the recording's ground truth: an error naming what is missing.
    pub fn require(rec: &'r Recording, variant: OracleVariant) -> Result<Self, SegmentError> {
        let why = format!(
            "--labels {} paints ground-truth footprints and classes",
            variant.name()
        );
        super::truth::TruthLabels::require(rec, &why)?;
        Self::new(rec, variant)
    }

    /// Labels of camera frame `i` at full resolution, given its ground truth.
    pub fn labels(&self, i: usize, gt: &[u8]) -> Result<(Vec<u8>, LabelStats), SegmentError> {
        let rec = self.rec;
        let cam = &rec.calibration.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let t = *rec.camera_times.get(i).ok_or_else(|| {
            SegmentError::Dataset(format!("{}: no camera frame {i}", rec.root.display()))
        })?;
        let Some(world_from_base) = self.world_from_base.interpolate_clamped(t) else {
            return Ok((vec![UNKNOWN_ID; w * h], LabelStats::default()));
        };
        let world_from_camera: Isometry3<f64> = world_from_base * rec.calibration.base_from_camera;
        let mut flags = vec![0u8; w * h];
        self.paint_footprints(
            &world_from_camera,
            &super::truth::depth(rec, i)?,
            &mut flags,
        )?;
        // The footprint flags become the labels in place: resolved by the paper's rule, or
        // the ground-truth class wherever a footprint was painted.
        let mut out = flags;
        if self.variant == OracleVariant::D0PaperClasses {
            resolve_in_place(&mut out);
        } else {
            for (slot, &g) in out.iter_mut().zip(gt) {
                *slot = if *slot != 0 { g } else { UNKNOWN_ID };
            }
        }
        if self.variant.with_agents() {
            let obstacle = SurfaceClass::Obstacle.train_id();
            let mark = |u: i64, v: i64, out: &mut [u8]| {
                if u >= 0 && v >= 0 && (u as usize) < w && (v as usize) < h {
                    let p = v as usize * w + u as usize;
                    if gt[p] == obstacle {
                        out[p] = obstacle;
                    }
                }
            };
            // LiDAR: the scan nearest in time, moved through the world to this camera pose.
            if let Some(s) = nearest(&rec.lidar_times, t) {
                let ts = rec.lidar_times[s];
                if let Some(wfb_scan) = self.world_from_base.interpolate_clamped(ts) {
                    let camera_from_lidar =
                        world_from_camera.inverse() * wfb_scan * rec.calibration.base_from_lidar;
                    for pt in rec.scan(s)? {
                        let pc =
                            camera_from_lidar * Point3::new(pt.x as f64, pt.y as f64, pt.z as f64);
                        if let Some((u, v)) = cam.project(&Vector3::new(pc.x, pc.y, pc.z)) {
                            // Points far outside the image (grazing rays) would not fit i64.
                            if !(-2.0..w as f64 + 2.0).contains(&u)
                                || !(-2.0..h as f64 + 2.0).contains(&v)
                            {
                                continue;
                            }
                            let (u, v) = (u.round() as i64, v.round() as i64);
                            for dv in -1..=1 {
                                for du in -1..=1 {
                                    mark(u + du, v + dv, &mut out);
                                }
                            }
                        }
                    }
                }
            }
            if let Some(boxes) = self.detections_by_frame.get(&(i as u32 + 1)) {
                for b in boxes {
                    let (u0, v0) = (b[0].floor().max(0.0) as i64, b[1].floor().max(0.0) as i64);
                    let (u1, v1) = (
                        b[2].ceil().min(w as f64) as i64,
                        b[3].ceil().min(h as f64) as i64,
                    );
                    for v in v0..v1 {
                        for u in u0..u1 {
                            mark(u, v, &mut out);
                        }
                    }
                }
            }
        }
        let stats = label_stats(&out, Some(gt));
        Ok((out, stats))
    }
}

/// The ground-truth agent trajectories, kept only while the agent is visible in the camera
/// (in the ground-truth tracks then), as a tracker would see them; split at re-entries.
fn agent_tracks(rec: &Recording) -> Result<Vec<Track>, SegmentError> {
    let visible: std::collections::HashSet<(i64, u32)> = if rec.path(layout::GT_TRACKS).is_file() {
        super::truth::tracks(rec)?
            .iter()
            .map(|d| (d.id, d.frame))
            .collect()
    } else {
        Default::default()
    };
    let frame_of_time = |t: f64| -> Option<u32> {
        let times = &rec.camera_times;
        let i = times.partition_point(|&c| c < t - 1e-6);
        times
            .get(i)
            .filter(|&&c| (c - t).abs() < 1e-3)
            .map(|_| i as u32 + 1)
    };
    let mut paths: BTreeMap<i64, (i32, Vec<[f64; 4]>)> = BTreeMap::new();
    for a in super::truth::agents(rec)? {
        let seen =
            visible.is_empty() || frame_of_time(a.t).is_some_and(|f| visible.contains(&(a.id, f)));
        if seen {
            paths
                .entry(a.id)
                .or_insert((a.class, Vec::new()))
                .1
                .push([a.x, a.y, a.z, a.yaw]);
        }
    }
    let mut tracks = Vec::new();
    for (class, poses) in paths.into_values() {
        let (flags, half_width) = match MotClass::from_id(class) {
            Some(MotClass::Pedestrian) => (SourceFlags::PEDESTRIAN, 0.25),
            _ => (SourceFlags::VEHICLE, 1.0),
        };
        let mut piece: Vec<[f64; 4]> = Vec::new();
        for p in poses {
            if let Some(q) = piece.last() {
                if (p[0] - q[0]).hypot(p[1] - q[1]) > REENTRY_GAP_M {
                    tracks.push(Track {
                        flags,
                        half_width,
                        poses: std::mem::take(&mut piece),
                    });
                }
            }
            piece.push(p);
        }
        tracks.push(Track {
            flags,
            half_width,
            poses: piece,
        });
    }
    Ok(tracks)
}

impl FrameLabels for OracleLabeler<'_> {
    fn frame_labels(&self, i: usize) -> Result<Vec<u8>, SegmentError> {
        let gt = super::truth::labels(self.rec, i)?.into_raw();
        Ok(self.labels(i, &gt)?.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    /// How far (on the ground plane) `p` lies outside the footprint quad between poses `a`
    /// and `b` (`[x, y, z, yaw]`, dilated by `half_width` across each pose's heading); 0 inside.
    /// Even-odd test and edge distances in f64, independent of the core's projection.
    fn quad_excess(p: &Point3<f64>, a: &[f64; 4], b: &[f64; 4], half_width: f64) -> f64 {
        let corner = |q: &[f64; 4], side: f64| {
            let (s, c) = q[3].sin_cos();
            (q[0] - side * half_width * s, q[1] + side * half_width * c)
        };
        let quad = [
            corner(a, -1.0),
            corner(b, -1.0),
            corner(b, 1.0),
            corner(a, 1.0),
        ];
        let (mut inside, mut dist) = (false, f64::INFINITY);
        for k in 0..4 {
            let ((x0, y0), (x1, y1)) = (quad[k], quad[(k + 1) % 4]);
            if (y0 > p.y) != (y1 > p.y) && p.x < x0 + (p.y - y0) / (y1 - y0) * (x1 - x0) {
                inside = !inside;
            }
            let (dx, dy) = (x1 - x0, y1 - y0);
            let len2 = dx * dx + dy * dy;
            let t = if len2 > 0.0 {
                (((p.x - x0) * dx + (p.y - y0) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            dist = dist.min((p.x - x0 - t * dx).hypot(p.y - y0 - t * dy));
        }
        if inside {
            0.0
        } else {
            dist
        }
    }

    /// The rasterized footprints against an independent reference: every pixel is
    /// back-projected with the ground-truth depth and tested against the footprint quads
    /// directly on the ground (no projection, clipping or rasterization involved).
    #[test]
    fn footprints_match_back_projected_ground_truth() {
        let mut world = crate::synth::world::World::parse(
            Path::new("worlds/small.toml"),
            crate::synth::world::SMALL_WORLD,
        )
        .expect("small world");
        for (r, f) in world.runs.iter_mut().zip([24, 2]) {
            r.camera_frames = f;
        }
        let dir = tempfile::tempdir().expect("tmp");
        crate::synth::synthesize(&world, dir.path(), &|| {}).expect("synth");
        let rec = Recording::open(dir.path().join("train")).expect("recording");
        let labeler = OracleLabeler::new(&rec, OracleVariant::D0).expect("labeler");
        let paper = OracleLabeler::new(&rec, OracleVariant::D0PaperClasses).expect("labeler");
        let cam = &rec.calibration.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        // Every trajectory segment, hashed by the 1 m cells its buffer touches.
        let mut cells: HashMap<(i64, i64), Vec<(usize, usize)>> = HashMap::new();
        for (ti, tr) in labeler.tracks.iter().enumerate() {
            let r = tr.half_width as f64;
            for (si, s) in tr.poses.windows(2).enumerate() {
                let (x0, x1) = (s[0][0].min(s[1][0]) - r, s[0][0].max(s[1][0]) + r);
                let (y0, y1) = (s[0][1].min(s[1][1]) - r, s[0][1].max(s[1][1]) + r);
                for cx in x0.floor() as i64..=x1.floor() as i64 {
                    for cy in y0.floor() as i64..=y1.floor() as i64 {
                        cells.entry((cx, cy)).or_default().push((ti, si));
                    }
                }
            }
        }
        let (mut flagged, mut flagged_near, mut inside, mut inside_flagged) = (0, 0, 0, 0);
        let mut per_source = [0usize; 3];
        let mut rule_differs = 0usize;
        for i in 0..rec.camera_times.len() {
            let world_from_camera = labeler
                .world_from_base
                .interpolate_clamped(rec.camera_times[i])
                .expect("pose")
                * rec.calibration.base_from_camera;
            let depth = rec.gt_depth(i).expect("depth");
            let mut flags = vec![0u8; w * h];
            labeler
                .paint_footprints(&world_from_camera, &depth, &mut flags)
                .expect("paint");
            let gt = rec.gt_labels(i).expect("gt").into_raw();
            let (labels, stats) = labeler.labels(i, &gt).expect("labels");
            assert_eq!(stats.wrong, 0, "labels are ground-truth classes");
            // The paper's classes differ only on footprints: there the rule, unless an
            // obstacle (ground truth, like the other oracle's) was marked on top.
            let (by_rule, _) = paper.labels(i, &gt).expect("labels");
            let obstacle = SurfaceClass::Obstacle.train_id();
            for p in 0..w * h {
                let mut rule = [flags[p]];
                resolve_in_place(&mut rule);
                let want = if flags[p] == 0 { labels[p] } else { rule[0] };
                rule_differs += (by_rule[p] != labels[p]) as usize;
                assert!(
                    by_rule[p] == want || (by_rule[p] == obstacle && labels[p] == obstacle),
                    "pixel {p}: flags {} -> {}, not {want}",
                    flags[p],
                    by_rule[p]
                );
            }
            for p in 0..w * h {
                let d = depth[p] as f64;
                if d <= 0.0 {
                    continue;
                }
                let (x, y) = cam.unproject_normalised((p % w) as f64, (p / w) as f64);
                let pw = world_from_camera * Point3::new(x * d, y * d, d);
                // How far outside the nearest footprint quad near this height (0 = inside).
                let mut excess = f64::INFINITY;
                let key = (pw.x.floor() as i64, pw.y.floor() as i64);
                for &(ti, si) in cells.get(&key).into_iter().flatten() {
                    let tr = &labeler.tracks[ti];
                    let (a, b) = (&tr.poses[si], &tr.poses[si + 1]);
                    if (pw.z - (a[2] + b[2]) / 2.0).abs() <= 0.3 {
                        excess = excess.min(quad_excess(&pw, a, b, tr.half_width as f64));
                    }
                }
                if flags[p] != 0 {
                    flagged += 1;
                    assert_eq!(labels[p], gt[p], "a footprint pixel keeps its ground truth");
                    for (k, f) in [
                        SourceFlags::EGO,
                        SourceFlags::PEDESTRIAN,
                        SourceFlags::VEHICLE,
                    ]
                    .into_iter()
                    .enumerate()
                    {
                        per_source[k] += SourceFlags(flags[p]).intersects(f) as usize;
                    }
                    // A pixel spans a few cm on the ground here, and a quad's far edge may
                    // lie on a curb step the band test measures from below.
                    if excess <= 0.1 {
                        flagged_near += 1;
                    }
                }
                if excess == 0.0 {
                    inside += 1;
                    inside_flagged += (flags[p] != 0) as usize;
                }
            }
        }
        let precision = flagged_near as f64 / flagged.max(1) as f64;
        let recall = inside_flagged as f64 / inside.max(1) as f64;
        eprintln!(
            "footprints: {flagged} pixels painted (ego, pedestrian, vehicle: {per_source:?}), \
             {:.2} % within 0.1 m of a footprint quad; {:.2} % of {inside} pixels inside a \
             quad painted; {rule_differs} pixels classed otherwise by the paper's rule",
            100.0 * precision,
            100.0 * recall
        );
        // (The small world's one car seen in these frames stays far behind buildings.)
        assert!(
            per_source[0] > 1000 && per_source[1] > 1000,
            "ego and pedestrian footprints paint: {per_source:?}"
        );
        assert!(
            rule_differs > 0,
            "the paper's rule classes some footprint pixel unlike the ground truth"
        );
        assert!(precision >= 0.98, "precision {precision}");
        assert!(recall >= 0.95, "recall {recall}");
    }
}
