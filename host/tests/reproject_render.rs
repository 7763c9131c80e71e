//! The reprojection renderer against exact ray casting, and its edge cases.
//!
//! Reference: `scripts/reference/render_trimesh.py fixture host/tests/fixtures/render`
//! casts one ray per pixel centre (undistorted with OpenCV, started at the near plane) into
//! a hilly mesh with class regions and gaps, ~1 km from the world origin, with trimesh +
//! Embree, from four poses (robot-like, high oblique, 8 cm above the ground with the near
//! plane cutting the ground, and from below the surface). The renderer must agree except on
//! silhouette and class edges.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::Deserialize;
use trackletmapper::mesh::SemanticMesh;
use trackletmapper::recording::CameraIntrinsics;
use trackletmapper::reproject::render::{
    render, LabelMode, RenderError, RenderMesh, RenderOptions, RenderTarget, NO_LABEL,
};

#[derive(Deserialize)]
struct Pose {
    rotation_xyzw: [f64; 4],
    translation: [f64; 3],
}

#[derive(Deserialize)]
struct Scene {
    near_m: f64,
    camera: CameraIntrinsics,
    poses: Vec<Pose>,
    positions: Vec<[f64; 3]>,
    probabilities: Vec<[f32; 4]>,
    faces: Vec<[u32; 3]>,
}

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/render")
}

fn isometry(p: &Pose) -> Isometry3<f64> {
    let [x, y, z, w] = p.rotation_xyzw;
    Isometry3::from_parts(
        Translation3::new(p.translation[0], p.translation[1], p.translation[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
    )
}

/// Agreement of one rendered frame with the reference.
#[derive(Debug, Default, Clone, Copy)]
struct Agreement {
    pixels: usize,
    coverage_same: usize,
    both: usize,
    class_same: usize,
    depth_close: usize,
}

impl Agreement {
    fn add(&mut self, o: Agreement) {
        self.pixels += o.pixels;
        self.coverage_same += o.coverage_same;
        self.both += o.both;
        self.class_same += o.class_same;
        self.depth_close += o.depth_close;
    }
    fn coverage(&self) -> f64 {
        self.coverage_same as f64 / self.pixels as f64
    }
    fn class(&self) -> f64 {
        self.class_same as f64 / self.both as f64
    }
    fn depth(&self) -> f64 {
        self.depth_close as f64 / self.both as f64
    }
}

fn compare(target: &RenderTarget, labels: &[u8], depth: &[f32]) -> Agreement {
    let mut a = Agreement {
        pixels: labels.len(),
        ..Agreement::default()
    };
    for i in 0..labels.len() {
        let ours = target.labels[i] != NO_LABEL;
        let theirs = labels[i] != NO_LABEL;
        assert_eq!(
            ours,
            target.depth[i].is_finite(),
            "label and depth disagree"
        );
        if ours == theirs {
            a.coverage_same += 1;
        }
        if ours && theirs {
            a.both += 1;
            if target.labels[i] == labels[i] {
                a.class_same += 1;
            }
            if (target.depth[i] - depth[i]).abs() <= 0.005 * depth[i] {
                a.depth_close += 1;
            }
        }
    }
    a
}

fn read_f32(path: &Path) -> Vec<f32> {
    std::fs::read(path)
        .unwrap()
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect()
}

fn load_scene() -> Scene {
    let text = std::fs::read_to_string(fixtures().join("scene.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

fn scene_mesh(scene: &Scene) -> SemanticMesh {
    SemanticMesh {
        positions: scene.positions.clone(),
        probabilities: scene.probabilities.clone(),
        faces: scene.faces.clone(),
    }
}

fn agreement_with_reference(mode: LabelMode, chunk_m: f64) -> Vec<Agreement> {
    let scene = load_scene();
    let mesh = RenderMesh::new(&scene_mesh(&scene), chunk_m);
    assert_eq!(mesh.triangle_count(), scene.faces.len());
    assert_eq!(mesh.skipped_faces(), 0);
    let opts = RenderOptions {
        near_m: scene.near_m,
        max_range_m: f64::INFINITY,
        label_mode: mode,
    };
    let mut target = RenderTarget::new();
    let mut out = Vec::new();
    for (i, pose) in scene.poses.iter().enumerate() {
        let stats = render(&mesh, &scene.camera, &isometry(pose), &opts, &mut target).unwrap();
        let labels = std::fs::read(fixtures().join(format!("pose{i}_labels.u8"))).unwrap();
        let depth = read_f32(&fixtures().join(format!("pose{i}_depth.f32")));
        assert_eq!(labels.len(), target.labels.len());
        let a = compare(&target, &labels, &depth);
        println!(
            "{mode:?} chunk {chunk_m} m, pose {i}: coverage {:.4}, class {:.4}, depth {:.4} ({} px both, {:?})",
            a.coverage(),
            a.class(),
            a.depth(),
            a.both,
            stats
        );
        out.push(a);
    }
    out
}

#[test]
fn matches_ray_casting_reference() {
    // Measured per pose (160x120, k1 = -0.1): coverage >= 0.9997, class >= 0.9996, depth
    // within 0.5 % >= 0.9991; all poses 0.9999 / 0.99985 / 0.99985. Thresholds just under.
    for chunk_m in [4.0, 8.0, 1000.0] {
        let per_pose = agreement_with_reference(LabelMode::Interpolated, chunk_m);
        let mut total = Agreement::default();
        for a in &per_pose {
            assert!(a.coverage() >= 0.999, "coverage {a:?}");
            assert!(a.class() >= 0.999, "class {a:?}");
            assert!(a.depth() >= 0.998, "depth {a:?}");
            total.add(*a);
        }
        println!(
            "all poses: coverage {:.5}, class {:.5}, depth {:.5}",
            total.coverage(),
            total.class(),
            total.depth()
        );
        assert!(total.coverage() >= 0.9995);
        assert!(total.class() >= 0.9995);
        assert!(total.depth() >= 0.9995);
    }
}

#[test]
fn nearest_vertex_labels_are_coarser_than_interpolation() {
    let interpolated = agreement_with_reference(LabelMode::Interpolated, 8.0);
    let nearest = agreement_with_reference(LabelMode::NearestVertex, 8.0);
    let sum = |v: &[Agreement]| v.iter().map(|a| a.class_same).sum::<usize>();
    assert!(sum(&interpolated) > sum(&nearest));
}

// ---- edge cases -------------------------------------------------------------------------

fn camera(distortion: [f64; 5]) -> CameraIntrinsics {
    CameraIntrinsics {
        width: 80,
        height: 60,
        fx: 60.0,
        fy: 60.0,
        cx: 39.5,
        cy: 29.5,
        distortion,
        rate_hz: 5.0,
    }
}

fn one_hot(k: usize) -> [f32; 4] {
    let mut p = [0.0; 4];
    p[k] = 1.0;
    p
}

/// Triangles given in the camera optical frame (rendered with the identity pose).
fn mesh_of(triangles: &[([[f64; 3]; 3], usize)]) -> SemanticMesh {
    SemanticMesh::from_triangles(triangles)
}

const DISTORTED: [f64; 5] = [-0.1, 0.02, 0.001, 0.0, 0.0];

fn draw(mesh: &SemanticMesh, pose: &Isometry3<f64>) -> RenderTarget {
    draw_with(mesh, pose, &camera(DISTORTED))
}

fn draw_with(mesh: &SemanticMesh, pose: &Isometry3<f64>, cam: &CameraIntrinsics) -> RenderTarget {
    let mut target = RenderTarget::new();
    render(
        &RenderMesh::new(mesh, 8.0),
        cam,
        pose,
        &RenderOptions::default(),
        &mut target,
    )
    .unwrap();
    target
}

#[test]
fn empty_mesh_renders_nothing() {
    let t = draw(&SemanticMesh::default(), &Isometry3::identity());
    assert_eq!(t.labels.len(), 80 * 60);
    assert!(t.labels.iter().all(|&l| l == NO_LABEL));
    assert!(t.depth.iter().all(|d| *d == f32::INFINITY));
}

#[test]
fn triangle_behind_the_camera_is_not_drawn() {
    let behind = mesh_of(&[([[-1.0, -1.0, -2.0], [1.0, -1.0, -2.0], [0.0, 1.0, -2.0]], 1)]);
    let t = draw(&behind, &Isometry3::identity());
    assert!(t.labels.iter().all(|&l| l == NO_LABEL));
    // The same triangle in front is drawn (the test can fail).
    let front = mesh_of(&[([[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]], 1)]);
    assert!(draw(&front, &Isometry3::identity()).labels.contains(&1));
}

#[test]
fn triangle_crossing_the_near_plane_is_clipped_not_exploded() {
    // A ground-like triangle 1 m below the camera from 3 m behind to 5 m ahead. Clipped at
    // z = 0.1 it covers only rows below its image at z = 0.1..5: every covered pixel lies
    // on the ray hitting the plane y = 1 in front, and nothing appears above the horizon.
    // No distortion here: the clipped polygon spans the whole image, and with a lens the
    // screen-space depth interpolation across such a huge triangle is itself approximate.
    let tri = [[-8.0, 1.0, -3.0], [8.0, 1.0, -3.0], [0.0, 1.0, 5.0]];
    let cam = camera([0.0; 5]);
    let t = draw_with(&mesh_of(&[(tri, 2)]), &Isometry3::identity(), &cam);
    let mut covered = 0;
    for v in 0..60u32 {
        for u in 0..80u32 {
            let i = (v * 80 + u) as usize;
            if t.labels[i] == NO_LABEL {
                continue;
            }
            covered += 1;
            assert_eq!(t.labels[i], 2);
            let (x, y) = cam.unproject_normalised(f64::from(u), f64::from(v));
            assert!(y > 0.0, "pixel {u},{v} above the horizon");
            // Exact depth of the plane y = 1 along this pixel's ray: z = 1 / y.
            let z = 1.0 / y;
            let d = f64::from(t.depth[i]);
            assert!(
                (0.1 - 1e-6..=5.0 + 1e-3).contains(&d),
                "pixel {u},{v} depth {d}"
            );
            assert!(
                (d - z).abs() < 1e-4 * z,
                "pixel {u},{v} depth {d} vs {z} (x {x})"
            );
        }
    }
    // Bottom rows: the plane at y = 1 reaches z ≤ 2 there, well inside the triangle.
    assert!(covered > 500, "covered {covered}");
    assert!((0..80).all(|u| t.labels[(59 * 80 + u) as usize] == 2));
}

#[test]
fn the_nearer_of_two_overlapping_triangles_wins() {
    let near = ([[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]], 3);
    let far = ([[-4.0, -4.0, 4.0], [4.0, -4.0, 4.0], [0.0, 4.0, 4.0]], 1);
    for order in [[near, far], [far, near]] {
        let t = draw(&mesh_of(&order), &Isometry3::identity());
        let centre = 30 * 80 + 40;
        assert_eq!(t.labels[centre], 3);
        assert!((t.depth[centre] - 2.0).abs() < 1e-4);
        assert!(
            t.labels.contains(&1),
            "the far triangle shows around the near one"
        );
    }
}

#[test]
fn both_orientations_are_drawn() {
    let ccw = [[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]];
    let cw = [ccw[0], ccw[2], ccw[1]];
    let a = draw(&mesh_of(&[(ccw, 0)]), &Isometry3::identity());
    let b = draw(&mesh_of(&[(cw, 0)]), &Isometry3::identity());
    assert!(a.labels.contains(&0));
    assert_eq!(a.labels, b.labels);
}

#[test]
fn non_finite_pose_is_an_error_and_draws_nothing() {
    let front = mesh_of(&[([[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]], 1)]);
    let mesh = RenderMesh::new(&front, 8.0);
    let cam = camera([0.0; 5]);
    let mut target = RenderTarget::new();
    // A frame drawn before: the failing call must leave nothing of it.
    render(
        &mesh,
        &cam,
        &Isometry3::identity(),
        &RenderOptions::default(),
        &mut target,
    )
    .unwrap();
    assert!(target.labels.contains(&1));
    let nan_translation = Isometry3::from_parts(
        Translation3::new(f64::NAN, 0.0, 0.0),
        UnitQuaternion::identity(),
    );
    let nan_rotation = Isometry3::from_parts(
        Translation3::new(0.0, 0.0, 0.0),
        UnitQuaternion::new_unchecked(Quaternion::new(f64::NAN, 0.0, 0.0, 0.0)),
    );
    for pose in [nan_translation, nan_rotation] {
        let err = render(&mesh, &cam, &pose, &RenderOptions::default(), &mut target);
        assert!(
            matches!(err, Err(RenderError::NonFinitePose { .. })),
            "{err:?}"
        );
        assert!(target.labels.iter().all(|&l| l == NO_LABEL));
    }
    // Bad options and intrinsics are errors too, with the field named.
    let bad_near = RenderOptions {
        near_m: f64::NAN,
        ..RenderOptions::default()
    };
    let err = render(&mesh, &cam, &Isometry3::identity(), &bad_near, &mut target).unwrap_err();
    assert!(err.to_string().contains("near_m"), "{err}");
    let mut folding = cam.clone();
    folding.distortion = [-0.6, 0.0, 0.0, 0.0, 0.0];
    let err = render(
        &mesh,
        &folding,
        &Isometry3::identity(),
        &RenderOptions::default(),
        &mut target,
    )
    .unwrap_err();
    assert!(err.to_string().contains("distortion"), "{err}");
}

#[test]
fn bad_faces_and_vertices_are_skipped() {
    let mut m = mesh_of(&[([[-1.0, -1.0, 2.0], [1.0, -1.0, 2.0], [0.0, 1.0, 2.0]], 1)]);
    m.faces.push([0, 1, 99]);
    m.positions.push([f64::NAN, 0.0, 1.0]);
    m.probabilities.push(one_hot(0));
    m.faces.push([0, 1, 3]);
    let rm = RenderMesh::new(&m, f64::NAN);
    assert_eq!(rm.triangle_count(), 1);
    assert_eq!(rm.skipped_faces(), 2);
    assert!(draw(&m, &Isometry3::identity()).labels.contains(&1));
}
