//! Recording one run: sensor clocks, robot poses (true and SLAM-like), rendering of every
//! camera frame and LiDAR scan in parallel (rayon; each output depends only on the world,
//! the run seed and its index, so the files are byte-identical whatever the thread count),
//! detector model, ground truth, pictures.

use std::path::Path;

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};
use rayon::prelude::*;

use super::agents::{Agent, AgentKind, Traffic};
use super::city::City;
use super::noise::{mix, Draws, Rng};
use super::render::{render, silhouette_pixels, CameraModel, Lighting, ShadowMap};
use super::scene::Object;
use super::world::{RunConfig, StreamScheme, World};
use super::SynthError;
use crate::recording::{
    AgentState, BevMap, Calibration, CameraIntrinsics, Detection, LidarInfo, PoseTrack,
    RecordingWriter, StampedPose,
};

/// Camera calibration for a world.
pub fn calibration(world: &World) -> Calibration {
    let c = &world.camera;
    let fx = (c.width as f64 * 0.5) / (c.hfov_deg.to_radians() * 0.5).tan();
    let camera = CameraIntrinsics {
        width: c.width,
        height: c.height,
        fx,
        fy: fx,
        cx: (c.width as f64 - 1.0) * 0.5,
        cy: (c.height as f64 - 1.0) * 0.5,
        distortion: c.distortion,
        rate_hz: c.rate_hz,
    };
    // Optical axes in the base frame: x_opt = −y_base, y_opt = −z_base, z_opt = x_base; then
    // pitch the optical axis down about the base y axis.
    let r0 = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
    let pitch = Rotation3::from_axis_angle(&nalgebra::Vector3::y_axis(), c.pitch_deg.to_radians());
    let rot = pitch * Rotation3::from_matrix_unchecked(r0);
    let base_from_camera = Isometry3::from_parts(
        Translation3::new(c.position_m[0], c.position_m[1], c.position_m[2]),
        UnitQuaternion::from_rotation_matrix(&rot),
    );
    let l = &world.lidar;
    Calibration {
        camera,
        base_from_camera,
        base_from_lidar: Isometry3::translation(l.position_m[0], l.position_m[1], l.position_m[2]),
        robot_base_width_m: world.robot.base_width_m,
        lidar: Some(LidarInfo {
            beams: l.beams,
            rate_hz: l.rate_hz,
            min_elevation_deg: l.min_elevation_deg,
            max_elevation_deg: l.max_elevation_deg,
            max_range_m: l.max_range_m,
        }),
    }
}

/// Sensor clocks of a run: camera, LiDAR, SLAM poses, ground-truth poses.
pub struct Clocks {
    pub camera: Vec<f64>,
    pub lidar: Vec<f64>,
    pub slam: Vec<f64>,
    pub gt: Vec<f64>,
}

pub fn clocks(world: &World, run: &RunConfig) -> Clocks {
    let camera: Vec<f64> = (0..run.camera_frames)
        .map(|k| k as f64 / world.camera.rate_hz)
        .collect();
    let t_end = camera.last().copied().unwrap_or(0.0);
    let lidar: Vec<f64> = (0..)
        .map(|k| 0.037 + k as f64 / world.lidar.rate_hz)
        .take_while(|&t| t <= t_end)
        .collect();
    let n_slam = (t_end * world.slam.rate_hz).ceil() as usize + 1;
    let slam: Vec<f64> = (0..=n_slam)
        .map(|k| k as f64 / world.slam.rate_hz)
        .collect();
    let t_last = slam.last().copied().unwrap_or(t_end);
    let gt: Vec<f64> = (0..=(t_last * 50.0).round() as usize)
        .map(|k| k as f64 / 50.0)
        .collect();
    Clocks {
        camera,
        lidar,
        slam,
        gt,
    }
}

impl Clocks {
    /// Length of the run's traffic and route (seconds): its last SLAM pose.
    pub fn duration(&self) -> f64 {
        self.slam.last().copied().unwrap_or(0.0)
    }
}

/// [`Clocks::duration`] of a run.
pub fn duration(world: &World, run: &RunConfig) -> f64 {
    clocks(world, run).duration()
}

/// True `world_from_base` of the robot at `t`.
pub fn robot_pose(city: &City, traffic: &Traffic, t: f64) -> Isometry3<f64> {
    let (x, y, yaw) = traffic.robot.state(t);
    // Average the ground height over the wheelbase so the curb step is a short ramp.
    let (c, s) = (yaw.cos(), yaw.sin());
    let z = [-0.3, -0.15, 0.0, 0.15, 0.3]
        .iter()
        .map(|d| city.height_at(x + c * d, y + s * d))
        .sum::<f64>()
        / 5.0;
    Isometry3::from_parts(
        Translation3::new(x, y, z),
        UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
    )
}

/// SLAM-like error: smooth, bounded drift in x, y and yaw.
fn slam_error(world: &World, seed: u64) -> impl Fn(f64) -> (f64, f64, f64) {
    let mut rng = Rng::new(mix(&[seed, 0x51A3]));
    let terms: Vec<[f64; 6]> = (0..3)
        .map(|_| {
            [
                rng.range(0.01, 0.03),
                rng.range(0.0, 6.3),
                rng.range(0.01, 0.03),
                rng.range(0.0, 6.3),
                rng.range(0.01, 0.03),
                rng.range(0.0, 6.3),
            ]
        })
        .collect();
    let (am, ay) = (world.slam.drift_m, world.slam.drift_yaw_deg.to_radians());
    move |t: f64| {
        let mut e = (0.0, 0.0, 0.0);
        for w in &terms {
            e.0 += (w[0] * std::f64::consts::TAU * t / 10.0 + w[1]).sin();
            e.1 += (w[2] * std::f64::consts::TAU * t / 10.0 + w[3]).sin();
            e.2 += (w[4] * std::f64::consts::TAU * t / 10.0 + w[5]).sin();
        }
        (e.0 * am / 3.0, e.1 * am / 3.0, e.2 * ay / 3.0)
    }
}

fn gather_objects(
    city: &City,
    statics: &[Object],
    agents: &[Agent],
    t: f64,
    eye: (f64, f64),
    range: f64,
    skip_near: f64,
) -> Vec<Object> {
    let mut out: Vec<Object> = statics
        .iter()
        .filter(|o| {
            let dx = (eye.0 - (o.lo.x as f64).max(eye.0.min(o.hi.x as f64))).abs();
            let dy = (eye.1 - (o.lo.y as f64).max(eye.1.min(o.hi.y as f64))).abs();
            dx * dx + dy * dy < range * range
        })
        .copied()
        .collect();
    for a in agents {
        let (x, y, _, _) = a.state(city, t);
        let d2 = (x - eye.0).powi(2) + (y - eye.1).powi(2);
        if d2 < range * range && d2 > skip_near * skip_near {
            a.objects(city, t, &mut out);
        }
    }
    out
}

/// Per-frame outputs kept in memory for the text files.
struct FrameOut {
    gt: Vec<Detection>,
    det: Vec<Detection>,
    agents: Vec<AgentState>,
    class_pixels: [u64; 5],
}

/// What a run produced.
#[derive(Clone, Debug, Default)]
pub struct RunSummary {
    pub name: String,
    pub split: String,
    pub camera_frames: usize,
    pub lidar_scans: usize,
    pub lidar_points: usize,
    pub detections: usize,
    pub gt_boxes: usize,
    pub distance_m: f64,
    /// Pixel share of obstacle, road, pedestrian, crossing, unknown.
    pub class_share: [f64; 5],
    pub pictures: Vec<String>,
    pub bev_picture: String,
    /// Traffic densities and the route's overlap with the runs it avoids.
    pub traffic: super::agents::TrafficStats,
}

fn agent_box_corners(a: &Agent, x: f64, y: f64, z: f64, yaw: f64) -> [nalgebra::Point3<f64>; 8] {
    let (c, s) = (yaw.cos(), yaw.sin());
    let (hl, hw) = (a.length * 0.5, a.width * 0.5);
    let mut out = [nalgebra::Point3::origin(); 8];
    let mut k = 0;
    for &(lx, ly) in &[(-hl, -hw), (hl, -hw), (hl, hw), (-hl, hw)] {
        for &zz in &[z, z + a.height] {
            if let Some(p) = out.get_mut(k) {
                *p = nalgebra::Point3::new(x + c * lx - s * ly, y + s * lx + c * ly, zz);
            }
            k += 1;
        }
    }
    out
}

#[allow(clippy::too_many_arguments)]
fn frame_ground_truth(
    world: &World,
    city: &City,
    model: &CameraModel,
    traffic: &Traffic,
    objects: &[Object],
    frame: &super::render::Frame,
    world_from_camera: &Isometry3<f64>,
    t: f64,
    k: usize,
    robot_xy: (f64, f64),
    draws: &mut Draws,
) -> (Vec<Detection>, Vec<Detection>, Vec<AgentState>) {
    let intr = &model.intr;
    let (w, h) = (intr.width as f64, intr.height as f64);
    let camera_from_world = world_from_camera.inverse();
    let mut gt = Vec::new();
    let mut det = Vec::new();
    let mut states = Vec::new();
    let dc = &world.detector;
    for a in &traffic.agents {
        let (x, y, z, yaw) = a.state(city, t);
        let dist = ((x - robot_xy.0).powi(2) + (y - robot_xy.1).powi(2)).sqrt();
        if dist > 60.0 {
            continue;
        }
        states.push(AgentState {
            t,
            id: a.id as i64,
            class: a.kind.mot_class(),
            x,
            y,
            z,
            yaw,
            length: a.length,
            width: a.width,
            height: a.height,
        });
        let mut uv = Vec::with_capacity(8);
        let mut behind = false;
        for p in agent_box_corners(a, x, y, z, yaw) {
            let pc = camera_from_world * p;
            match intr.project(&pc.coords) {
                Some(q) if pc.z > 0.3 => uv.push(q),
                _ => behind = true,
            }
        }
        if behind {
            continue;
        }
        let (u0, v0, u1, v1) = uv
            .iter()
            .fold((f64::MAX, f64::MAX, f64::MIN, f64::MIN), |b, q| {
                (b.0.min(q.0), b.1.min(q.1), b.2.max(q.0), b.3.max(q.1))
            });
        let (cu0, cv0, cu1, cv1) = (u0.max(-0.5), v0.max(-0.5), u1.min(w - 0.5), v1.min(h - 0.5));
        if cu1 - cu0 < 1.0 || cv1 - cv0 < 1.0 {
            continue;
        }
        let rect = (
            (cu0 + 0.5).floor().max(0.0) as usize,
            (cv0 + 0.5).floor().max(0.0) as usize,
            ((cu1 + 0.5).ceil() as usize).min(w as usize),
            ((cv1 + 0.5).ceil() as usize).min(h as usize),
        );
        let mut visible = 0usize;
        for v in rect.1..rect.3 {
            for u in rect.0..rect.2 {
                if frame.instance.get(v * intr.width as usize + u) == Some(&a.id) {
                    visible += 1;
                }
            }
        }
        if visible == 0 {
            continue;
        }
        let own: Vec<&Object> = objects.iter().filter(|o| o.instance == a.id).collect();
        let full = silhouette_pixels(model, &own, world_from_camera, rect).max(visible);
        let vis = visible as f64 / full as f64;
        let (bw, bh) = (cu1 - cu0, cv1 - cv0);
        let class = a.kind.mot_class();
        gt.push(Detection {
            frame: k as u32 + 1,
            id: a.id as i64,
            left: cu0,
            top: cv0,
            width: bw,
            height: bh,
            confidence: 1.0,
            class,
            visibility: vis,
        });
        if vis < dc.min_visibility || bh < dc.min_height_px {
            continue;
        }
        let p_miss =
            (dc.miss_rate + 0.35 * (1.0 - vis) + if bh < 25.0 { 0.1 } else { 0.0 }).min(0.95);
        // The detector's draws for this agent in this frame (a stream of its own unless the
        // world shares streams).
        let rng = draws.stream(&[u64::from(a.id)]);
        if rng.chance(p_miss) {
            continue;
        }
        let n = dc.box_noise;
        let (mcx, mcy) = (
            cu0 + bw * 0.5 + rng.normal() * n * bw,
            cv0 + bh * 0.5 + rng.normal() * n * bh,
        );
        let nw = (bw * (1.0 + rng.normal() * n)).max(2.0);
        let nh = (bh * (1.0 + rng.normal() * n)).max(2.0);
        let conf = (0.5 + 0.45 * vis - if bh < 25.0 { 0.12 } else { 0.0 } + rng.normal() * 0.08)
            .clamp(0.05, 0.99);
        det.push(Detection {
            frame: k as u32 + 1,
            id: -1,
            left: mcx - nw * 0.5,
            top: mcy - nh * 0.5,
            width: nw,
            height: nh,
            confidence: conf,
            class,
            visibility: -1.0,
        });
    }
    let rng = draws.stream(&[u64::MAX]);
    for _ in 0..rng.poisson(dc.false_positives_per_frame) {
        let ped = rng.chance(0.6);
        let bh = rng.range(15.0, h * 0.4);
        let bw = if ped {
            bh * rng.range(0.3, 0.5)
        } else {
            bh * rng.range(1.2, 2.2)
        };
        let left = rng.range(0.0, (w - bw).max(1.0));
        let top = rng.range(h * 0.2, (h - bh).max(h * 0.2 + 1.0));
        det.push(Detection {
            frame: k as u32 + 1,
            id: -1,
            left,
            top,
            width: bw,
            height: bh,
            confidence: rng.range(0.08, 0.5),
            class: if ped { 1 } else { 3 },
            visibility: -1.0,
        });
    }
    (gt, det, states)
}

/// The BEV ground-truth raster of the city.
pub fn bev_map(city: &City, cell: f64) -> BevMap {
    let b = city.bounds;
    let width = ((b.x1 - b.x0) / cell).floor() as u32;
    let height = ((b.y1 - b.y0) / cell).floor() as u32;
    let cells: Vec<u8> = (0..height)
        .into_par_iter()
        .flat_map_iter(|row| {
            (0..width).map(move |col| {
                let x = b.x0 + (col as f64 + 0.5) * cell;
                let y = b.y0 + ((height - 1 - row) as f64 + 0.5) * cell;
                city.ground_at(x, y).train_id()
            })
        })
        .collect();
    BevMap {
        origin_x: b.x0,
        origin_y: b.y0,
        cell_size: cell,
        width,
        height,
        cells,
    }
}

/// Records one run into `dir`; `tick` is called once per camera frame and LiDAR scan.
#[allow(clippy::too_many_arguments)]
pub fn record_run(
    world: &World,
    city: &City,
    statics: &[Object],
    bev: &BevMap,
    run: &RunConfig,
    dir: &Path,
    tick: &(dyn Fn() + Sync),
) -> Result<RunSummary, SynthError> {
    let run_seed = mix(&[world.seed, run.seed]);
    let calib = calibration(world);
    let clk = clocks(world, run);
    let traffic = super::agents::generate(city, world, run, clk.duration());
    let mut lrng = Rng::new(mix(&[run_seed, 0x116]));
    let light = Lighting::random(&mut lrng, run.light.unwrap_or(world.light));
    let shadows = ShadowMap::build(city, statics, &light);
    let model = CameraModel::new(&calib.camera);
    let writer = RecordingWriter::new(dir);

    writer.calibration(&calib)?;
    writer.camera_times(&clk.camera)?;
    writer.lidar_times(&clk.lidar)?;
    let err = slam_error(world, run_seed);
    let slam: Vec<StampedPose> = clk
        .slam
        .iter()
        .map(|&t| {
            let p = robot_pose(city, &traffic, t);
            let (ex, ey, eyaw) = err(t);
            let r = UnitQuaternion::from_euler_angles(0.0, 0.0, eyaw) * p.rotation;
            StampedPose {
                t,
                pose: Isometry3::from_parts(
                    Translation3::new(p.translation.x + ex, p.translation.y + ey, p.translation.z),
                    r,
                ),
            }
        })
        .collect();
    let gt_poses: Vec<StampedPose> = clk
        .gt
        .iter()
        .map(|&t| StampedPose {
            t,
            pose: robot_pose(city, &traffic, t),
        })
        .collect();
    let to_track = |v: Vec<StampedPose>| PoseTrack::new(v).map_err(SynthError::Internal);
    writer.poses(&to_track(slam)?)?;
    writer.gt_poses(&to_track(gt_poses.clone())?)?;
    writer.gt_bev(bev)?;

    let range = world.camera.max_range_m;
    let frames: Vec<FrameOut> = clk
        .camera
        .par_iter()
        .enumerate()
        .map(|(k, &t)| -> Result<FrameOut, SynthError> {
            let wfb = robot_pose(city, &traffic, t);
            let wfc = wfb * calib.base_from_camera;
            let eye = (wfc.translation.x, wfc.translation.y);
            let objects = gather_objects(city, statics, &traffic.agents, t, eye, range, 0.7);
            let fseed = (mix(&[run_seed, k as u64, 0xF0]) & 0xFFFF_FFFF) as u32;
            let mut l = light.clone();
            let mut frng = Rng::new(mix(&[run_seed, k as u64, 0xD7]));
            l.exposure *= frng.range(0.95, 1.05) as f32;
            let mut detector = match world.streams {
                StreamScheme::Shared => Draws::shared(frng),
                StreamScheme::Independent => Draws::independent(mix(&[run_seed, k as u64, 0xDE7])),
            };
            let frame = render(
                city,
                &model,
                &objects,
                &shadows,
                &l,
                &wfc,
                range as f32,
                fseed,
            );
            let (gt, det, agents) = frame_ground_truth(
                world,
                city,
                &model,
                &traffic,
                &objects,
                &frame,
                &wfc,
                t,
                k,
                (wfb.translation.x, wfb.translation.y),
                &mut detector,
            );
            let (w, h) = (calib.camera.width, calib.camera.height);
            let rgb = image::RgbImage::from_raw(w, h, frame.rgb)
                .ok_or_else(|| SynthError::Internal("frame size".into()))?;
            let mut class_pixels = [0u64; 5];
            for &l in &frame.labels {
                if let Some(c) = class_pixels.get_mut((l as usize).min(4)) {
                    *c += 1;
                }
            }
            let labels = image::GrayImage::from_raw(w, h, frame.labels)
                .ok_or_else(|| SynthError::Internal("frame size".into()))?;
            writer.image(k, &rgb)?;
            writer.gt_labels(k, &labels)?;
            writer.gt_depth(k, w, h, &frame.depth)?;
            tick();
            Ok(FrameOut {
                gt,
                det,
                agents,
                class_pixels,
            })
        })
        .collect::<Result<Vec<_>, _>>()?;

    let points: Vec<usize> = clk
        .lidar
        .par_iter()
        .enumerate()
        .map(|(k, &t)| -> Result<usize, SynthError> {
            let wfb = robot_pose(city, &traffic, t);
            let wfl = wfb * calib.base_from_lidar;
            let eye = (wfl.translation.x, wfl.translation.y);
            let objects = gather_objects(
                city,
                statics,
                &traffic.agents,
                t,
                eye,
                world.lidar.max_range_m + 5.0,
                0.5,
            );
            let pts = super::lidar::scan(
                city,
                &world.lidar,
                &objects,
                &wfl,
                mix(&[run_seed, k as u64, 0x11D]),
            );
            writer.scan(k, &pts)?;
            tick();
            Ok(pts.len())
        })
        .collect::<Result<Vec<_>, _>>()?;

    let mut gt = Vec::new();
    let mut det = Vec::new();
    let mut agents = Vec::new();
    let mut class_pixels = [0u64; 5];
    for f in frames {
        gt.extend(f.gt);
        det.extend(f.det);
        agents.extend(f.agents);
        for (a, b) in class_pixels.iter_mut().zip(f.class_pixels) {
            *a += b;
        }
    }
    writer.detections(&det)?;
    writer.gt_tracks(&gt)?;
    writer.gt_agents(&agents)?;
    let total: u64 = class_pixels.iter().sum::<u64>().max(1);
    let mut distance = 0.0;
    for w in gt_poses.windows(2) {
        if let [a, b] = w {
            distance += (b.pose.translation.vector - a.pose.translation.vector).norm();
        }
    }
    let meta = format!(
        "world = {:?}\nrun = {:?}\nsplit = {:?}\nworld_seed = {}\nrun_seed = {}\ncamera_frames = {}\nlidar_scans = {}\ngenerator = \"trackletmapper synth {}\"\n",
        world.name, run.name, run.split, world.seed, run.seed, clk.camera.len(), clk.lidar.len(), env!("CARGO_PKG_VERSION")
    );
    crate::fsutil::write_bytes_atomic(&dir.join("meta.toml"), meta.as_bytes())?;
    let mut summary = RunSummary {
        name: run.name.clone(),
        split: run.split.clone(),
        camera_frames: clk.camera.len(),
        lidar_scans: clk.lidar.len(),
        lidar_points: points.iter().sum(),
        detections: det.len(),
        gt_boxes: gt.len(),
        distance_m: distance,
        class_share: [0.0; 5],
        pictures: Vec::new(),
        bev_picture: String::new(),
        traffic: traffic.stats.clone(),
    };
    for (s, c) in summary.class_share.iter_mut().zip(class_pixels) {
        *s = c as f64 / total as f64;
    }
    let traj: Vec<(f64, f64)> = gt_poses
        .iter()
        .map(|p| (p.pose.translation.x, p.pose.translation.y))
        .collect();
    let (pics, bev_pic) = super::pictures::write(dir, &calib, clk.camera.len(), bev, &traj)?;
    summary.pictures = pics;
    summary.bev_picture = bev_pic;
    let _ = AgentKind::Pedestrian;
    Ok(summary)
}
