//! Per-frame labels: footprints of the ego path and the 3D tracklets, obstacles on top.
//!
//! As the paper (§3.1, supplement B): the robot drives on pedestrian surfaces, so its own
//! footprint (the base width, half on each side of the path) is labelled **Pedestrian** —
//! not with the true class of the ground it crosses; pedestrian tracklets (0.5 m wide)
//! also mark Pedestrian, vehicle tracklets (2 m wide) Road, and a pixel marked by both a
//! walker (ego or pedestrian) and a vehicle is Crossing. Obstacles (dense LiDAR structure
//! above the ground, and every pixel inside a tracked box) win over everything. The
//! resolution is the core's ([`resolve_train_ids`]), the same code the coprocessor uses.
//!
//! Each frame gets the footprints of the poses whose time lies in a window around the
//! frame's time ([`LabelConfig::window_past_s`], [`LabelConfig::window_future_s`]): a
//! wider window labels more of the image but carries more SLAM drift and more ground that
//! the camera sees only from afar. Footprints are painted by the core's [`Annotator`] and
//! occlusion-tested against the frame's dense *LiDAR* depth (a wall in front of a
//! trajectory keeps its pixels; the paper paints through walls). Where the LiDAR has no
//! depth the footprint is painted untested.
//!
//! Geometry is handed to the f32 core relative to the camera position, so f32 keeps
//! millimetres in a city kilometres across.

use nalgebra::{Isometry3, Translation3, Vector3};
use serde::{Deserialize, Serialize};

use trackletmapper_core::camera::PinholeCamera;
use trackletmapper_core::footprint::{
    resolve_train_ids, Annotator, DepthImage, FlagImage, GroundPose, Occlusion, SourceFlags,
};
use trackletmapper_core::obstacle::{fill_boxes, PixelBox};

use super::tracklets::Tracklet3d;
use super::AnnotateError;
use crate::recording::{layout, MotClass, Recording};

/// Which label set to produce.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// Ego footprint + obstacles: the paper's "Ego" row.
    Ego,
    /// Ego + tracklet footprints + obstacles: the paper's D0.
    D0,
}

impl Variant {
    pub const ALL: [Variant; 2] = [Variant::Ego, Variant::D0];

    pub fn name(self) -> &'static str {
        match self {
            Variant::Ego => "ego",
            Variant::D0 => "d0",
        }
    }
}

impl std::str::FromStr for Variant {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "ego" => Ok(Variant::Ego),
            "d0" => Ok(Variant::D0),
            other => Err(format!("expected ego or d0, found {other:?}")),
        }
    }
}

impl std::fmt::Display for Variant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// Footprint and obstacle parameters (paper defaults where the paper has one).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LabelConfig {
    /// Poses up to this long before the frame's time are painted (seconds).
    pub window_past_s: f64,
    /// Poses up to this long after the frame's time are painted (seconds).
    pub window_future_s: f64,
    /// The ego path is sampled from the SLAM poses at this interval (seconds): SLAM runs at
    /// 1 Hz, and straight quads between 1 Hz poses would cut the corners of a turn.
    pub ego_sample_s: f64,
    /// Pedestrian footprint half-width (paper: 0.25 m, a 0.5 m wide path).
    pub pedestrian_half_width_m: f64,
    /// Vehicle footprint half-width (paper: 1.0 m, a 2 m wide path).
    pub vehicle_half_width_m: f64,
    /// A tracklet is split where consecutive points are farther apart than this in time
    /// (seconds) — the agent left the view and came back; bridging would paint a straight
    /// chord across whatever lies between.
    pub max_tracklet_gap_s: f64,
    /// Footprints up to this long before or after the frame's time (seconds) mark Crossing
    /// where a walker's and a vehicle's footprint meet, but nowhere else (0 = off). A
    /// crossing is where walkers and vehicles both pass, at whatever times; painted in
    /// full, footprints seen long before or after would paint Road over crossings that no
    /// walker used in the narrow window (and Pedestrian over those no vehicle used).
    pub crossing_window_s: f64,
    /// Footprints farther than this from the camera are not painted (metres).
    pub paint_range_m: f64,
    /// Test footprints against the LiDAR depth (off only for the ablation).
    pub occlusion_test: bool,
    /// How far behind the measured depth a footprint may lie and still be labelled.
    pub occlusion_absolute_m: f32,
    pub occlusion_relative: f32,
    /// Paint every tracked box as obstacle (supplement C) ...
    pub box_obstacles: bool,
    /// ... except its pixels whose LiDAR height above the ground is at most this (m): the
    /// ground around and under the object that the box also holds.
    pub box_ground_height_m: f32,
}

impl Default for LabelConfig {
    fn default() -> Self {
        let occlusion = Occlusion::default();
        LabelConfig {
            window_past_s: 10.0,
            window_future_s: 20.0,
            ego_sample_s: 0.2,
            pedestrian_half_width_m: 0.25,
            vehicle_half_width_m: 1.0,
            max_tracklet_gap_s: 1.5,
            crossing_window_s: 60.0,
            paint_range_m: 60.0,
            occlusion_test: true,
            occlusion_absolute_m: occlusion.absolute_m,
            occlusion_relative: occlusion.relative,
            box_obstacles: true,
            box_ground_height_m: trackletmapper_core::obstacle::DEFAULT_OBSTACLE_HEIGHT_M,
        }
    }
}

/// Bit set in [`FrameLabels::flags`] (beside the core's [`SourceFlags`]) on obstacle pixels
/// that only a tracked box, not the LiDAR mask, marked. The core's resolution ignores it.
pub const BOX_OBSTACLE_BIT: u8 = 16;

/// A pose on a trajectory: time, ground position (world frame) and heading.
#[derive(Clone, Copy, Debug, PartialEq)]
struct TimedPose {
    t: f64,
    x: f64,
    y: f64,
    z: f64,
    yaw: f64,
}

/// One trajectory to paint.
#[derive(Clone, Debug)]
struct Path {
    flags: SourceFlags,
    half_width: f32,
    poses: Vec<TimedPose>,
}

/// Pixels per source in one frame (a pixel can count for several sources).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SourcePixels {
    pub ego: u64,
    pub pedestrian: u64,
    pub vehicle: u64,
    /// Obstacle from the LiDAR mask.
    pub lidar_obstacle: u64,
    /// Obstacle from tracked boxes.
    pub box_obstacle: u64,
}

impl SourcePixels {
    pub fn add(&mut self, o: &SourcePixels) {
        self.ego += o.ego;
        self.pedestrian += o.pedestrian;
        self.vehicle += o.vehicle;
        self.lidar_obstacle += o.lidar_obstacle;
        self.box_obstacle += o.box_obstacle;
    }
}

/// One frame's labels.
#[derive(Clone, Debug)]
pub struct FrameLabels {
    /// Train ids (255 = unknown), row-major.
    pub train_ids: Vec<u8>,
    /// Source bits per pixel ([`SourceFlags`]: 1 ego, 2 pedestrian, 4 vehicle, 8 obstacle;
    /// plus [`BOX_OBSTACLE_BIT`] where only a tracked box made the obstacle).
    pub flags: Vec<u8>,
    pub sources: SourcePixels,
    /// Footprint pixels hidden by a nearer LiDAR surface.
    pub occluded: u64,
}

/// The sensor-side inputs of one frame.
pub struct FrameInputs<'a> {
    /// Camera time.
    pub t: f64,
    pub world_from_camera: Isometry3<f64>,
    /// Dense LiDAR depth (optical z, metres; NaN = unknown), camera size.
    pub depth: &'a [f32],
    /// Dense LiDAR obstacle mask, camera size.
    pub obstacle: &'a [bool],
    /// Dense height of the seen surface above the ground (metres; NaN = unknown).
    pub height_above_ground: &'a [f32],
    /// Tracked boxes of this frame: `[left, top, right, bottom]` in pixel-edge coordinates.
    pub boxes: &'a [[f64; 4]],
}

/// Paints the labels of a recording's frames.
pub struct Painter {
    camera: PinholeCamera,
    width: usize,
    height: usize,
    ego: Path,
    tracklets: Vec<Path>,
    cfg: LabelConfig,
}

impl Painter {
    /// The ego path from the recording's SLAM poses and calibration; the tracklets' paths.
    pub fn new(
        rec: &Recording,
        tracklets: &[Tracklet3d],
        cfg: &LabelConfig,
    ) -> Result<Painter, AnnotateError> {
        let camera = rec.calibration.pinhole().map_err(|e| {
            AnnotateError::invalid(
                rec.path(layout::CALIBRATION),
                format!("camera intrinsics unusable for footprints: {e:?}"),
            )
        })?;
        let width_m = rec.calibration.robot_base_width_m;
        if !(width_m > 0.0 && width_m.is_finite()) {
            return Err(AnnotateError::invalid(
                rec.path(layout::CALIBRATION),
                format!("field robot_base_width_m: expected a positive width in metres, found {width_m}"),
            ));
        }
        let ego = Path {
            flags: SourceFlags::EGO,
            half_width: (width_m / 2.0) as f32,
            poses: ego_poses(rec, cfg.ego_sample_s.max(0.01)),
        };
        let mut paths = Vec::new();
        for tr in tracklets {
            let (flags, half_width) = match tr.class {
                MotClass::Pedestrian => (SourceFlags::PEDESTRIAN, cfg.pedestrian_half_width_m),
                MotClass::Car => (SourceFlags::VEHICLE, cfg.vehicle_half_width_m),
            };
            let mut piece: Vec<TimedPose> = Vec::new();
            for p in &tr.points {
                if piece
                    .last()
                    .is_some_and(|q| p.t - q.t > cfg.max_tracklet_gap_s)
                {
                    paths.push(Path {
                        flags,
                        half_width: half_width as f32,
                        poses: std::mem::take(&mut piece),
                    });
                }
                piece.push(TimedPose {
                    t: p.t,
                    x: p.x,
                    y: p.y,
                    z: p.z,
                    yaw: p.yaw,
                });
            }
            paths.push(Path {
                flags,
                half_width: half_width as f32,
                poses: piece,
            });
        }
        paths.retain(|p| p.poses.len() >= 2);
        let cam = &rec.calibration.camera;
        Ok(Painter {
            camera,
            width: cam.width as usize,
            height: cam.height as usize,
            ego,
            tracklets: paths,
            cfg: cfg.clone(),
        })
    }

    /// Errors unless the frame inputs have the camera's size.
    fn check_inputs(&self, input: &FrameInputs<'_>) -> Result<(), AnnotateError> {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        if input.depth.len() != n
            || input.obstacle.len() != n
            || input.height_above_ground.len() != n
        {
            return Err(AnnotateError::invalid(
                "annotate",
                format!(
                    "frame inputs of {} depth and {} obstacle pixels for a {w}×{h} camera",
                    input.depth.len(),
                    input.obstacle.len()
                ),
            ));
        }
        Ok(())
    }

    /// The labels of one frame for `variant`.
    pub fn paint(
        &self,
        input: &FrameInputs<'_>,
        variant: Variant,
    ) -> Result<FrameLabels, AnnotateError> {
        self.check_inputs(input)?;
        let (w, h) = (self.width, self.height);
        let n = w * h;
        let core_err = |what: &str, e: trackletmapper_core::footprint::FootprintError| {
            AnnotateError::invalid("annotate", format!("{what}: {e:?}"))
        };
        let eye = input.world_from_camera.translation.vector;
        let local_from_camera =
            Isometry3::from_parts(Translation3::identity(), input.world_from_camera.rotation);
        let camera_from_local: Isometry3<f32> = local_from_camera.inverse().cast();
        let annotator = Annotator::new(&self.camera, &camera_from_local)
            .map_err(|e| core_err("camera pose", e))?;
        let depth = DepthImage::new(w, h, input.depth).map_err(|e| core_err("depth", e))?;
        let occlusion = Occlusion {
            absolute_m: self.cfg.occlusion_absolute_m,
            relative: self.cfg.occlusion_relative,
        };
        let depth_test = self.cfg.occlusion_test.then_some((&depth, &occlusion));

        let mut flags = vec![0u8; n];
        let mut occluded = 0u64;
        {
            let mut image = FlagImage::new(w, h, &mut flags).map_err(|e| core_err("image", e))?;
            let walkers_and_vehicles: Box<dyn Iterator<Item = &Path>> = match variant {
                Variant::Ego => Box::new(std::iter::once(&self.ego)),
                Variant::D0 => Box::new(std::iter::once(&self.ego).chain(&self.tracklets)),
            };
            let window = (
                input.t - self.cfg.window_past_s,
                input.t + self.cfg.window_future_s,
            );
            occluded += self.paint_paths(
                &annotator,
                walkers_and_vehicles,
                window,
                eye,
                depth_test,
                &mut image,
            )?;
            if variant == Variant::D0 && self.cfg.crossing_window_s > 0.0 {
                // Walkers and vehicles from the wider crossing window: where both passed
                // (at whatever times) is a crossing; elsewhere the wide window adds nothing.
                let wide = (
                    input.t - self.cfg.crossing_window_s,
                    input.t + self.cfg.crossing_window_s,
                );
                let mut wide_flags = vec![0u8; n];
                let mut wide_image =
                    FlagImage::new(w, h, &mut wide_flags).map_err(|e| core_err("image", e))?;
                self.paint_paths(
                    &annotator,
                    std::iter::once(&self.ego).chain(&self.tracklets),
                    wide,
                    eye,
                    depth_test,
                    &mut wide_image,
                )?;
                let walker = SourceFlags::EGO.0 | SourceFlags::PEDESTRIAN.0;
                let vehicle = SourceFlags::VEHICLE.0;
                for (f, v) in image.data_mut().iter_mut().zip(wide_flags) {
                    if (*f | v) & walker != 0 && (*f | v) & vehicle != 0 {
                        *f |= v;
                    }
                }
            }
        }
        self.finish(flags, occluded, input)
    }

    /// The labels of one frame from footprint flags made elsewhere (the area rule,
    /// [`super::traffic`]): obstacles on top exactly as [`paint`](Self::paint) puts them,
    /// then the core's resolution.
    pub fn paint_with_flags(
        &self,
        input: &FrameInputs<'_>,
        flags: Vec<u8>,
        occluded: u64,
    ) -> Result<FrameLabels, AnnotateError> {
        self.check_inputs(input)?;
        if flags.len() != self.width * self.height {
            return Err(AnnotateError::invalid(
                "annotate",
                format!(
                    "{} footprint flags for a {}×{} camera",
                    flags.len(),
                    self.width,
                    self.height
                ),
            ));
        }
        self.finish(flags, occluded, input)
    }

    /// Obstacles (LiDAR mask, then tracked boxes) over the footprint `flags`, the source
    /// tallies and the train ids.
    fn finish(
        &self,
        mut flags: Vec<u8>,
        occluded: u64,
        input: &FrameInputs<'_>,
    ) -> Result<FrameLabels, AnnotateError> {
        let (w, h) = (self.width, self.height);
        let n = w * h;
        let core_err = |what: &str, e: trackletmapper_core::footprint::FootprintError| {
            AnnotateError::invalid("annotate", format!("{what}: {e:?}"))
        };
        let mut sources = SourcePixels::default();
        {
            let mut image = FlagImage::new(w, h, &mut flags).map_err(|e| core_err("image", e))?;
            for (f, &o) in image.data_mut().iter_mut().zip(input.obstacle) {
                if o {
                    *f |= SourceFlags::OBSTACLE.0;
                    sources.lidar_obstacle += 1;
                }
            }
            if self.cfg.box_obstacles {
                let boxes: Vec<PixelBox> = input
                    .boxes
                    .iter()
                    // Pixel centres inside the box; the core clamps to the image.
                    .map(|b| PixelBox {
                        x0: b[0] as f32,
                        y0: b[1] as f32,
                        x1: b[2] as f32,
                        y1: b[3] as f32,
                    })
                    .collect();
                let mut in_box = vec![0u8; n];
                let mut box_image =
                    FlagImage::new(w, h, &mut in_box).map_err(|e| core_err("image", e))?;
                fill_boxes(&boxes, &mut box_image);
                // A box also holds the ground around the object: where the LiDAR measured
                // ground (height known and below the obstacle threshold) it stays ground.
                for ((f, &b), &z) in image
                    .data_mut()
                    .iter_mut()
                    .zip(&in_box)
                    .zip(input.height_above_ground)
                {
                    let lidar_ground = z <= self.cfg.box_ground_height_m;
                    if b != 0 && *f & SourceFlags::OBSTACLE.0 == 0 && !lidar_ground {
                        *f |= SourceFlags::OBSTACLE.0 | BOX_OBSTACLE_BIT;
                        sources.box_obstacle += 1;
                    }
                }
            }
        }
        for &f in &flags {
            sources.ego += (f & SourceFlags::EGO.0 != 0) as u64;
            sources.pedestrian += (f & SourceFlags::PEDESTRIAN.0 != 0) as u64;
            sources.vehicle += (f & SourceFlags::VEHICLE.0 != 0) as u64;
        }
        let mut train_ids = vec![0u8; n];
        resolve_train_ids(&flags, &mut train_ids).map_err(|e| core_err("resolve", e))?;
        Ok(FrameLabels {
            train_ids,
            flags,
            sources,
            occluded,
        })
    }
}

impl Painter {
    /// Paints the poses of `paths` inside the time `window` and within painting range of
    /// the camera at `eye` (world frame); returns the pixels the depth test hid.
    fn paint_paths<'p>(
        &self,
        annotator: &Annotator,
        paths: impl IntoIterator<Item = &'p Path>,
        (t0, t1): (f64, f64),
        eye: Vector3<f64>,
        depth_test: Option<(&DepthImage<'_>, &Occlusion)>,
        image: &mut FlagImage<'_>,
    ) -> Result<u64, AnnotateError> {
        let mut occluded = 0u64;
        let mut run: Vec<GroundPose> = Vec::new();
        for path in paths {
            let first = path.poses.partition_point(|p| p.t < t0);
            let window = path.poses[first..].iter().take_while(|p| p.t <= t1);
            run.clear();
            // Each maximal run of poses within range is one track (a run of one paints nothing).
            for p in window.map(Some).chain(std::iter::once(None)) {
                if let Some(p) = p {
                    let d = Vector3::new(p.x - eye.x, p.y - eye.y, p.z - eye.z);
                    if d.xy().norm() <= self.cfg.paint_range_m {
                        run.push(GroundPose::new(
                            d.x as f32,
                            d.y as f32,
                            d.z as f32,
                            p.yaw as f32,
                        ));
                        continue;
                    }
                }
                if run.len() >= 2 {
                    let st = annotator
                        .paint_track(&run, path.half_width, path.flags, image, depth_test)
                        .map_err(|e| {
                            AnnotateError::invalid("annotate", format!("footprint: {e:?}"))
                        })?;
                    occluded += st.occluded as u64;
                }
                run.clear();
            }
        }
        Ok(occluded)
    }
}

/// The robot's ground path of [`ego_poses`] for the area traffic map
/// ([`super::traffic::run_shard`]), sampled every [`LabelConfig::ego_sample_s`].
pub fn ego_path(rec: &Recording, cfg: &LabelConfig) -> Vec<super::traffic::PathPose> {
    ego_poses(rec, cfg.ego_sample_s.max(0.01))
        .into_iter()
        .map(|p| super::traffic::PathPose {
            t: p.t,
            x: p.x,
            y: p.y,
            yaw: p.yaw,
        })
        .collect()
}

/// The robot's ground path: the SLAM poses sampled every `step` seconds, base origin on the
/// ground, heading from the base's x axis.
fn ego_poses(rec: &Recording, step: f64) -> Vec<TimedPose> {
    let Some((t0, t1)) = rec.poses.time_range() else {
        return Vec::new();
    };
    let n = ((t1 - t0) / step).floor() as usize;
    (0..=n)
        .map(|k| t0 + k as f64 * step)
        .chain(std::iter::once(t1))
        .filter_map(|t| {
            let pose = rec.poses.interpolate(t)?;
            let forward = pose.rotation * Vector3::x();
            let p = pose.translation.vector;
            Some(TimedPose {
                t,
                x: p.x,
                y: p.y,
                z: p.z,
                yaw: forward.y.atan2(forward.x),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::annotate::tracklets::TrackletPoint;
    use crate::recording::{Calibration, CameraIntrinsics, PoseTrack, StampedPose};
    use nalgebra::UnitQuaternion;
    use trackletmapper_core::classes::{SurfaceClass, UNKNOWN_ID};

    const W: u32 = 64;
    const H: u32 = 48;

    /// A robot at the origin heading +x, its camera 1.5 m up looking 30° down; it drives
    /// 1 m/s along +x for 20 s.
    fn recording() -> Recording {
        let down = UnitQuaternion::from_euler_angles(0.0, 30f64.to_radians(), 0.0);
        let optical = UnitQuaternion::from_euler_angles(
            -std::f64::consts::FRAC_PI_2,
            0.0,
            -std::f64::consts::FRAC_PI_2,
        );
        let calibration = Calibration {
            camera: CameraIntrinsics {
                width: W,
                height: H,
                fx: 40.0,
                fy: 40.0,
                cx: 31.5,
                cy: 23.5,
                distortion: [0.0; 5],
                rate_hz: 5.0,
            },
            base_from_camera: Isometry3::from_parts(
                Translation3::new(0.0, 0.0, 1.5),
                down * optical,
            ),
            base_from_lidar: Isometry3::translation(0.0, 0.0, 1.8),
            robot_base_width_m: 0.6,
            lidar: None,
        };
        let poses = PoseTrack::new(
            (0..=20)
                .map(|k| StampedPose {
                    t: k as f64,
                    pose: Isometry3::translation(k as f64, 0.0, 0.0),
                })
                .collect(),
        )
        .expect("poses");
        Recording {
            root: "test".into(),
            calibration,
            camera_times: vec![0.0],
            lidar_times: vec![],
            poses,
        }
    }

    /// A straight tracklet from `(x0, y0)` to `(x1, y1)` over the times `t0..t1`.
    fn tracklet(
        class: MotClass,
        (x0, y0): (f64, f64),
        (x1, y1): (f64, f64),
        (t0, t1): (f64, f64),
    ) -> Tracklet3d {
        let yaw = (y1 - y0).atan2(x1 - x0);
        Tracklet3d {
            id: 1,
            class,
            points: (0..=10)
                .map(|k| {
                    let s = k as f64 / 10.0;
                    TrackletPoint {
                        frame: 1,
                        t: t0 + s * (t1 - t0),
                        x: x0 + s * (x1 - x0),
                        y: y0 + s * (y1 - y0),
                        z: 0.0,
                        yaw,
                        depth_m: 5.0,
                        lidar_points: 5,
                    }
                })
                .collect(),
        }
    }

    fn paint(
        rec: &Recording,
        tracklets: &[Tracklet3d],
        variant: Variant,
        obstacle_px: Option<usize>,
    ) -> FrameLabels {
        let painter = Painter::new(rec, tracklets, &LabelConfig::default()).expect("painter");
        let n = (W * H) as usize;
        let mut obstacle = vec![false; n];
        if let Some(p) = obstacle_px {
            obstacle[p] = true;
        }
        let input = FrameInputs {
            t: 0.0,
            world_from_camera: crate::annotate::lidar::world_from_camera(rec, 0.0).expect("pose"),
            depth: &vec![f32::NAN; n],
            obstacle: &obstacle,
            height_above_ground: &vec![f32::NAN; n],
            boxes: &[],
        };
        painter.paint(&input, variant).expect("paint")
    }

    fn count(l: &FrameLabels, c: SurfaceClass) -> usize {
        l.train_ids.iter().filter(|&&id| id == c.train_id()).count()
    }

    #[test]
    fn ego_is_pedestrian_vehicles_road_and_both_crossing() {
        let rec = recording();
        let ego = paint(&rec, &[], Variant::Ego, None);
        assert!(
            count(&ego, SurfaceClass::Pedestrian) > 20,
            "the ego path ahead is Pedestrian"
        );
        assert_eq!(
            count(&ego, SurfaceClass::Road) + count(&ego, SurfaceClass::Crossing),
            0
        );

        // A car crossing the robot's path 5 m ahead, during the frame's window.
        let car = tracklet(MotClass::Car, (5.0, -6.0), (5.0, 6.0), (0.0, 4.0));
        let d0 = paint(&rec, std::slice::from_ref(&car), Variant::D0, None);
        assert!(
            count(&d0, SurfaceClass::Crossing) > 5,
            "ego ∩ vehicle is Crossing"
        );
        assert!(count(&d0, SurfaceClass::Road) > 20, "vehicle alone is Road");
        // The ego variant ignores tracklets.
        let ego_too = paint(&rec, std::slice::from_ref(&car), Variant::Ego, None);
        assert_eq!(ego_too.train_ids, ego.train_ids);

        // The same car 40 s later: outside the narrow window, inside the crossing window —
        // it marks Crossing under the ego footprint and paints no Road.
        let late = tracklet(MotClass::Car, (5.0, -6.0), (5.0, 6.0), (40.0, 44.0));
        let d0_late = paint(&rec, &[late], Variant::D0, None);
        assert!(count(&d0_late, SurfaceClass::Crossing) > 5);
        assert_eq!(count(&d0_late, SurfaceClass::Road), 0);

        // Obstacles win over every footprint.
        let p = d0
            .train_ids
            .iter()
            .position(|&id| id == SurfaceClass::Crossing.train_id())
            .expect("a crossing pixel");
        let with_obstacle = paint(&rec, &[car], Variant::D0, Some(p));
        assert_eq!(
            with_obstacle.train_ids[p],
            SurfaceClass::Obstacle.train_id()
        );
        assert!(
            with_obstacle
                .train_ids
                .iter()
                .filter(|&&id| id == UNKNOWN_ID)
                .count()
                > 0
        );
    }

    #[test]
    fn boxes_mark_obstacle_except_where_the_lidar_saw_ground() {
        let rec = recording();
        let painter = Painter::new(&rec, &[], &LabelConfig::default()).expect("painter");
        let n = (W * H) as usize;
        // LiDAR ground (height 0) in the left half of the image, unknown elsewhere.
        let height: Vec<f32> = (0..n)
            .map(|p| if p % (W as usize) < 32 { 0.0 } else { f32::NAN })
            .collect();
        let input = FrameInputs {
            t: 0.0,
            world_from_camera: crate::annotate::lidar::world_from_camera(&rec, 0.0).expect("pose"),
            depth: &vec![f32::NAN; n],
            obstacle: &vec![false; n],
            height_above_ground: &height,
            // Pixel centres 20..=43 × 5..=14.
            boxes: &[[19.5, 4.5, 43.5, 14.5]],
        };
        let l = painter.paint(&input, Variant::D0).expect("paint");
        let obstacle = SurfaceClass::Obstacle.train_id();
        for y in 0..H as usize {
            for x in 0..W as usize {
                let inside = (20..=43).contains(&x) && (5..=14).contains(&y);
                let want = inside && x >= 32;
                assert_eq!(
                    l.train_ids[y * W as usize + x] == obstacle,
                    want,
                    "pixel ({x}, {y})"
                );
            }
        }
        assert_eq!(l.sources.box_obstacle, 12 * 10);
    }
}
