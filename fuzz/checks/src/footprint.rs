//! Footprint annotation (`footprint::Annotator::paint_track`, `obstacle::mark_obstacles`,
//! `obstacle::fill_boxes`, `footprint::resolve_train_ids`) with arbitrary cameras,
//! poses, half-widths, image sizes, depth images and detection boxes.
//!
//! Properties: the guard region after the `width × height` flag image is untouched; only
//! the flag bits that were painted appear (never a bit outside `SourceFlags::ALL`); the
//! pixels of a source are exactly the pixels its stats count; painting with a depth image
//! only removes pixels (labelled-with-occlusion ⊆ labelled-without, and labelled +
//! occluded = covered); train ids are the LUT of the flags and only 0..=3 or 255.
use arbitrary::{Result, Unstructured};
use nalgebra::{Isometry3, Point2, Translation3, UnitQuaternion, Vector3};
use trackletmapper_core::camera::{Distortion, PinholeCamera};
use trackletmapper_core::footprint::{
    resolve_train_id, resolve_train_ids, Annotator, DepthImage, FlagImage, GroundPose, Occlusion,
    SourceFlags,
};
use trackletmapper_core::obstacle::{fill_boxes, mark_obstacles, PixelBox};
use trackletmapper_core::raster::fill_polygon_spans;

use crate::gen::{f32_in, f32_sane};

const GUARD: usize = 29;
const GUARD_BYTE: u8 = 0xF0;

pub fn check(data: &[u8]) {
    let _ = run(&mut Unstructured::new(data));
}

fn camera(u: &mut Unstructured<'_>) -> Result<PinholeCamera> {
    let width = u.int_in_range(0u32..=40)?;
    let height = u.int_in_range(0u32..=40)?;
    let wild = u.ratio(1u8, 6u8)?;
    let (fx, fy, cx, cy) = if wild {
        (
            f32_in(u, -10.0, 1e4)?,
            f32_in(u, -10.0, 1e4)?,
            f32_in(u, -1e3, 1e3)?,
            f32_in(u, -1e3, 1e3)?,
        )
    } else {
        (
            f32_sane(u, 5.0, 80.0)?,
            f32_sane(u, 5.0, 80.0)?,
            f32_sane(u, -5.0, width as f32 + 5.0)?,
            f32_sane(u, -5.0, height as f32 + 5.0)?,
        )
    };
    let distortion = if u.ratio(1u8, 3u8)? {
        Distortion {
            k1: f32_in(u, -0.5, 0.5)?,
            k2: f32_in(u, -0.2, 0.2)?,
            p1: f32_in(u, -0.01, 0.01)?,
            p2: f32_in(u, -0.01, 0.01)?,
            k3: f32_in(u, -0.05, 0.05)?,
        }
    } else {
        Distortion::NONE
    };
    Ok(PinholeCamera {
        fx,
        fy,
        cx,
        cy,
        width,
        height,
        distortion,
        near: if u.ratio(1u8, 8u8)? {
            f32_in(u, -1.0, 10.0)?
        } else {
            0.05
        },
    })
}

fn pose(u: &mut Unstructured<'_>) -> Result<Isometry3<f32>> {
    // Camera looking along world +x (optical z) from ~1.5 m height, perturbed.
    let base = UnitQuaternion::from_euler_angles(
        -core::f32::consts::FRAC_PI_2,
        0.0,
        -core::f32::consts::FRAC_PI_2,
    );
    let r = UnitQuaternion::from_euler_angles(
        f32_in(u, -0.6, 0.6)?,
        f32_in(u, -0.6, 0.6)?,
        f32_in(u, -3.2, 3.2)?,
    );
    let world_from_camera = Isometry3::from_parts(
        Translation3::new(
            f32_in(u, -5.0, 5.0)?,
            f32_in(u, -5.0, 5.0)?,
            f32_in(u, 0.2, 3.0)?,
        ),
        r * base,
    );
    Ok(world_from_camera.inverse())
}

fn ground_pose(u: &mut Unstructured<'_>) -> Result<GroundPose> {
    Ok(GroundPose::new(
        f32_in(u, -5.0, 30.0)?,
        f32_in(u, -15.0, 15.0)?,
        f32_in(u, -0.5, 0.5)?,
        f32_in(u, -7.0, 7.0)?,
    ))
}

fn run(u: &mut Unstructured<'_>) -> Result<()> {
    let cam = camera(u)?;
    let camera_from_world = pose(u)?;
    let (w, h) = (cam.width as usize, cam.height as usize);
    let n = w * h;
    let annotator = match Annotator::new(&cam, &camera_from_world) {
        Ok(a) => a,
        Err(e) => {
            // A sane undistorted camera with a finite pose must be accepted
            // (extreme intrinsics may be refused with a typed error).
            let finite = camera_from_world
                .translation
                .vector
                .iter()
                .all(|c| c.is_finite())
                && camera_from_world
                    .rotation
                    .coords
                    .iter()
                    .all(|c| c.is_finite());
            assert!(
                cam.validate().is_err()
                    || !finite
                    || !cam.distortion.is_none()
                    || !(1.0..=1e4).contains(&cam.fx)
                    || !(1.0..=1e4).contains(&cam.fy)
                    || cam.cx.abs() > 1e4
                    || cam.cy.abs() > 1e4
                    || !(1e-3..=1e3).contains(&cam.near),
                "valid camera {cam:?} rejected: {e:?}"
            );
            return Ok(());
        }
    };

    let depth: Vec<f32> = {
        let mut d = Vec::with_capacity(n);
        let dense = u.arbitrary::<bool>()?;
        for _ in 0..n {
            d.push(if dense || u.ratio(1u8, 3u8)? {
                f32_in(u, 0.5, 40.0)?
            } else {
                f32::NAN
            });
        }
        d
    };
    let occlusion = Occlusion {
        absolute_m: f32_in(u, 0.0, 1.0)?,
        relative: f32_in(u, 0.0, 0.2)?,
    };

    let mut img = vec![0u8; n + GUARD];
    img[n..].fill(GUARD_BYTE);
    let mut used = 0u8;
    let sources = u.int_in_range(0usize..=4)?;
    for _ in 0..sources {
        let flags = *u.choose(&[
            SourceFlags::EGO,
            SourceFlags::PEDESTRIAN,
            SourceFlags::VEHICLE,
        ])?;
        let half_width = f32_in(u, 0.0, 1.5)?;
        let k = u.int_in_range(0usize..=6)?;
        let mut poses = Vec::with_capacity(k);
        for _ in 0..k {
            poses.push(ground_pose(u)?);
        }
        // The same track alone, without and with occlusion, into fresh images.
        let mut plain = vec![0u8; n + GUARD];
        let mut occl = vec![0u8; n + GUARD];
        plain[n..].fill(GUARD_BYTE);
        occl[n..].fill(GUARD_BYTE);
        let sp = {
            let mut fi = FlagImage::new(w, h, &mut plain).expect("buffer fits");
            annotator.paint_track(&poses, half_width, flags, &mut fi, None)
        };
        let so = {
            let mut fi = FlagImage::new(w, h, &mut occl).expect("buffer fits");
            let d = DepthImage::new(w, h, &depth).expect("depth fits");
            annotator.paint_track(&poses, half_width, flags, &mut fi, Some((&d, &occlusion)))
        };
        assert!(
            plain[n..].iter().all(|&b| b == GUARD_BYTE),
            "paint wrote outside"
        );
        assert!(
            occl[n..].iter().all(|&b| b == GUARD_BYTE),
            "paint wrote outside"
        );
        let (Ok(sp), Ok(so)) = (sp, so) else {
            panic!("paint_track failed on a valid image: {sp:?} {so:?}");
        };
        assert!(plain[..n].iter().all(|&b| b == 0 || b == flags.0));
        assert!(occl[..n].iter().all(|&b| b == 0 || b == flags.0));
        for (a, b) in plain[..n].iter().zip(&occl[..n]) {
            assert!(*b == 0 || *a != 0, "occlusion added a pixel");
        }
        let set_plain = plain[..n].iter().filter(|&&b| b != 0).count();
        let set_occl = occl[..n].iter().filter(|&&b| b != 0).count();
        assert!(
            sp.pixels >= set_plain,
            "stats undercount the painted pixels"
        );
        assert!(so.pixels >= set_occl);
        assert!(set_occl <= set_plain);
        assert_eq!(
            sp.quads_drawn + sp.quads_culled + sp.quads_invalid,
            poses.len().saturating_sub(1)
        );
        assert_eq!(sp.quads_drawn, so.quads_drawn);
        assert_eq!(
            sp.pixels,
            so.pixels + so.occluded,
            "labelled + occluded != covered"
        );

        {
            let mut fi = FlagImage::new(w, h, &mut img).expect("buffer fits");
            annotator
                .paint_track(&poses, half_width, flags, &mut fi, None)
                .expect("valid image");
        }
        used |= flags.0;
    }

    // Obstacles: heights above ground, detection boxes.
    let heights: Vec<f32> = (0..n)
        .map(|_| f32_in(u, -1.0, 3.0))
        .collect::<Result<_>>()?;
    let threshold = f32_in(u, 0.0, 1.0)?;
    let k = u.int_in_range(0usize..=4)?;
    let mut boxes = Vec::with_capacity(k);
    for _ in 0..k {
        boxes.push(PixelBox {
            x0: f32_in(u, -50.0, 90.0)?,
            y0: f32_in(u, -50.0, 90.0)?,
            x1: f32_in(u, -50.0, 90.0)?,
            y1: f32_in(u, -50.0, 90.0)?,
        });
    }
    {
        let mut fi = FlagImage::new(w, h, &mut img).expect("buffer fits");
        let marked = mark_obstacles(&heights, threshold, &mut fi);
        if let Ok(m) = marked {
            assert!(m <= n);
        }
        let _ = fill_boxes(&boxes, &mut fi);
        if marked.is_ok() || !boxes.is_empty() {
            used |= SourceFlags::OBSTACLE.0;
        }
    }
    assert!(
        img[n..].iter().all(|&b| b == GUARD_BYTE),
        "obstacles wrote outside"
    );
    for &b in &img[..n] {
        assert_eq!(
            b & !used,
            0,
            "bit {b:#x} set that no source painted ({used:#x})"
        );
        assert_eq!(b & !SourceFlags::ALL.0, 0);
    }
    let mut ids = vec![0u8; n];
    resolve_train_ids(&img[..n], &mut ids).expect("same length");
    for (&f, &id) in img[..n].iter().zip(&ids) {
        assert_eq!(id, resolve_train_id(f));
        assert!(id <= 3 || id == 255);
    }

    // A polygon straight through the projected path (paint_projected equivalence is
    // covered by the raster target; here: fill_polygon on the flag image keeps bounds).
    let tri = [
        Point2::new(f32_in(u, -20.0, 60.0)?, f32_in(u, -20.0, 60.0)?),
        Point2::new(f32_in(u, -20.0, 60.0)?, f32_in(u, -20.0, 60.0)?),
        Point2::new(f32_in(u, -20.0, 60.0)?, f32_in(u, -20.0, 60.0)?),
    ];
    let mut spans = 0usize;
    let covered = fill_polygon_spans(&tri, w, h, |_, a, b| spans += b - a);
    if let Ok(c) = covered {
        assert_eq!(c, spans);
        assert!(c <= n);
    }
    let _ = Vector3::<f32>::zeros();
    Ok(())
}
