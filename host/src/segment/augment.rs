//! Training-time augmentation: what changes between cities, robots and light, applied to one
//! frame with a seeded RNG, so a training run is reproducible.
//!
//! * **Virtual camera** (geometric): the frame as a camera with another roll, pitch, focal
//!   length and height above the ground would have seen it. Roll, pitch and focal length
//!   are exact for every pixel (the homography `K'·R·K⁻¹`). The height change is exact on the
//!   ground plane — what the model must learn to read from another robot — and stretches
//!   what stands on the ground the way the ground homography does; rays above the horizon
//!   keep the rotation-only mapping. Needs the sample's [`SampleCamera`]; without one
//!   (a user's label directory without calibration) only the crop and flip apply.
//! * **Crop** (zoom in) resized back to the training size, and a horizontal **flip**.
//! * **Photometric**: blur (optics, motion), uneven light (a smooth random gain field:
//!   shade, overcast patches, a sunlit far side, so that one surface is not always
//!   brighter than another), exposure (a gamma curve), white balance (red and blue gains),
//!   brightness and contrast, Gaussian sensor noise.
//!
//! Labels follow the geometry with nearest neighbour; pixels the source frame does not
//! cover become unknown (255), so the loss ignores them.

use nalgebra::{Matrix3, Vector3};

use super::config::{AugmentConfig, SplitMix64};
use super::dataset::Sample;
use super::{resize_labels, resize_rgb, round_to_u8};
use crate::recording::Calibration;

/// The pinhole camera of a sample, at the sample's resolution, and where the ground is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SampleCamera {
    pub fx: f64,
    pub fy: f64,
    pub cx: f64,
    pub cy: f64,
    /// Unit normal of the ground (pointing up) in the camera's optical frame.
    pub up: [f64; 3],
    /// Height of the camera above the ground plane (m).
    pub height_m: f64,
}

impl SampleCamera {
    /// The recording's camera scaled to `width × height`, with the ground taken as the
    /// robot base's z = 0 plane. `None` if the camera is not above that plane.
    pub fn from_calibration(calib: &Calibration, width: usize, height: usize) -> Option<Self> {
        let cam = &calib.camera;
        let (sx, sy) = (
            width as f64 / cam.width as f64,
            height as f64 / cam.height as f64,
        );
        let camera_from_base = calib.base_from_camera.inverse();
        let up = camera_from_base.rotation * Vector3::z();
        let height_m = calib.base_from_camera.translation.z;
        (height_m > 0.05 && height_m.is_finite()).then_some(SampleCamera {
            // Pixel centres: u' + 0.5 = (u + 0.5)·s.
            fx: cam.fx * sx,
            fy: cam.fy * sy,
            cx: (cam.cx + 0.5) * sx - 0.5,
            cy: (cam.cy + 0.5) * sy - 0.5,
            up: [up.x, up.y, up.z],
            height_m,
        })
    }
}

/// One draw of the virtual camera, relative to the recorded one.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VirtualCamera {
    pub roll_rad: f64,
    pub pitch_rad: f64,
    /// New focal length / recorded focal length.
    pub focal_scale: f64,
    /// New height above the ground / recorded height.
    pub height_scale: f64,
}

impl VirtualCamera {
    pub const IDENTITY: VirtualCamera = VirtualCamera {
        roll_rad: 0.0,
        pitch_rad: 0.0,
        focal_scale: 1.0,
        height_scale: 1.0,
    };
}

/// One augmented copy of `s` (same size).
pub fn augment(s: &Sample, cfg: &AugmentConfig, rng: &mut SplitMix64) -> (Vec<u8>, Vec<u8>) {
    let (w, h) = (s.width, s.height);
    let mut rgb = s.rgb.clone();
    let mut labels = s.labels.clone();
    if let Some(cam) = &s.camera {
        if cfg.virtual_camera > 0.0 && rng.next_f32() < cfg.virtual_camera {
            let sym = |rng: &mut SplitMix64, a: f32| rng.uniform(-a, a) as f64;
            let v = VirtualCamera {
                roll_rad: sym(rng, cfg.roll_deg).to_radians(),
                pitch_rad: sym(rng, cfg.pitch_deg).to_radians(),
                focal_scale: 1.0 + sym(rng, cfg.focal),
                height_scale: 1.0 + sym(rng, cfg.height),
            };
            (rgb, labels) = warp(&rgb, &labels, w, h, cam, &v);
        }
    }
    if cfg.crop > 0.0 && rng.next_f32() < cfg.crop {
        let scale = rng.uniform(cfg.crop_min_scale.clamp(0.1, 1.0), 1.0);
        let cw = ((w as f32 * scale).round() as usize).clamp(1, w);
        let ch = ((h as f32 * scale).round() as usize).clamp(1, h);
        let x0 = rng.below(w - cw + 1);
        let y0 = rng.below(h - ch + 1);
        let mut crgb = Vec::with_capacity(cw * ch * 3);
        let mut clab = Vec::with_capacity(cw * ch);
        for y in y0..y0 + ch {
            crgb.extend_from_slice(&rgb[(y * w + x0) * 3..(y * w + x0 + cw) * 3]);
            clab.extend_from_slice(&labels[y * w + x0..y * w + x0 + cw]);
        }
        rgb = resize_rgb(&crgb, cw, ch, w, h);
        labels = resize_labels(&clab, cw, ch, w, h);
    }
    if cfg.flip > 0.0 && rng.next_f32() < cfg.flip {
        for y in 0..h {
            labels[y * w..(y + 1) * w].reverse();
            let row = &mut rgb[y * w * 3..(y + 1) * w * 3];
            for x in 0..w / 2 {
                for c in 0..3 {
                    row.swap(x * 3 + c, (w - 1 - x) * 3 + c);
                }
            }
        }
    }
    if cfg.blur > 0.0 && rng.next_f32() < cfg.blur {
        let passes = 1 + rng.below(2);
        for _ in 0..passes {
            binomial_blur(&mut rgb, w, h);
        }
    }
    photometric(&mut rgb, w, h, cfg, rng);
    (rgb, labels)
}

/// Uneven light, exposure, white balance, brightness, contrast and noise, in that order (the
/// order light passes through a scene and a camera's pipeline; noise last, as the sensor
/// adds it).
fn photometric(rgb: &mut [u8], w: usize, h: usize, cfg: &AugmentConfig, rng: &mut SplitMix64) {
    if cfg.shading > 0.0 {
        shade(rgb, w, h, cfg.shading, rng);
    }
    let gamma = if cfg.exposure > 0.0 {
        rng.uniform(-cfg.exposure, cfg.exposure).exp()
    } else {
        1.0
    };
    let (gain_r, gain_b) = if cfg.white_balance > 0.0 {
        let wb = cfg.white_balance;
        (
            rng.uniform(1.0 - wb, 1.0 + wb),
            rng.uniform(1.0 - wb, 1.0 + wb),
        )
    } else {
        (1.0, 1.0)
    };
    if gamma != 1.0 || gain_r != 1.0 || gain_b != 1.0 {
        let mut lut = [[0u8; 256]; 3];
        for (c, gain) in [gain_r, 1.0, gain_b].into_iter().enumerate() {
            for (v, out) in lut[c].iter_mut().enumerate() {
                let x = (v as f32 / 255.0).powf(gamma) * 255.0 * gain;
                *out = x.round().clamp(0.0, 255.0) as u8;
            }
        }
        for px in rgb.chunks_exact_mut(3) {
            for c in 0..3 {
                px[c] = lut[c][px[c] as usize];
            }
        }
    }
    let b = if cfg.brightness > 0.0 {
        rng.uniform(-cfg.brightness, cfg.brightness) * 255.0
    } else {
        0.0
    };
    let k = if cfg.contrast > 0.0 {
        rng.uniform(1.0 - cfg.contrast, 1.0 + cfg.contrast)
    } else {
        1.0
    };
    if b != 0.0 || k != 1.0 {
        let mean = rgb.iter().map(|&v| v as f64).sum::<f64>() as f32 / rgb.len().max(1) as f32;
        for v in rgb.iter_mut() {
            *v = round_to_u8((*v as f32 - mean) * k + mean + b);
        }
    }
    if cfg.noise > 0.0 {
        let sigma = rng.uniform(0.0, cfg.noise) * 255.0;
        for pair in rgb.chunks_mut(2) {
            let (n0, n1) = normal_pair(rng);
            for (v, n) in pair.iter_mut().zip([n0, n1]) {
                *v = round_to_u8(*v as f32 + n * sigma);
            }
        }
    }
}

/// Multiplies the frame by a smooth gain field: `exp(U(−a, a))` drawn at the nodes of a 3×3
/// grid spanning the frame, bilinear in between.
fn shade(rgb: &mut [u8], w: usize, h: usize, amplitude: f32, rng: &mut SplitMix64) {
    const NODES: usize = 3;
    let mut gains = [[0f32; NODES]; NODES];
    for row in &mut gains {
        for g in row.iter_mut() {
            *g = rng.uniform(-amplitude, amplitude).exp();
        }
    }
    // Position of a pixel in grid cells: the first and last pixels sit on the outer nodes.
    let cell = |i: usize, n: usize| {
        let t = i as f32 * (NODES - 1) as f32 / (n.max(2) - 1) as f32;
        let k = (t as usize).min(NODES - 2);
        (k, t - k as f32)
    };
    if w == 0 {
        return;
    }
    let columns: Vec<(usize, f32)> = (0..w).map(|x| cell(x, w)).collect();
    for (y, row) in rgb.chunks_exact_mut(3 * w).take(h).enumerate() {
        let (gy, fy) = cell(y, h);
        for (px, &(gx, fx)) in row.chunks_exact_mut(3).zip(&columns) {
            let top = gains[gy][gx] * (1.0 - fx) + gains[gy][gx + 1] * fx;
            let bottom = gains[gy + 1][gx] * (1.0 - fx) + gains[gy + 1][gx + 1] * fx;
            let gain = top * (1.0 - fy) + bottom * fy;
            for v in px {
                *v = round_to_u8(*v as f32 * gain);
            }
        }
    }
}

/// Two independent standard normals (Box–Muller).
fn normal_pair(rng: &mut SplitMix64) -> (f32, f32) {
    let u1 = rng.next_f32().max(1e-7);
    let u2 = rng.next_f32();
    let r = (-2.0 * u1.ln()).sqrt();
    let t = std::f32::consts::TAU * u2;
    (r * t.cos(), r * t.sin())
}

/// A separable [1 2 1]/4 blur (σ ≈ 0.7 px), edges replicated.
fn binomial_blur(rgb: &mut [u8], w: usize, h: usize) {
    let mut tmp = vec![0u16; rgb.len()];
    for y in 0..h {
        for x in 0..w {
            let (l, r) = (x.saturating_sub(1), (x + 1).min(w - 1));
            for c in 0..3 {
                let at = |xx: usize| rgb[(y * w + xx) * 3 + c] as u16;
                tmp[(y * w + x) * 3 + c] = at(l) + 2 * at(x) + at(r);
            }
        }
    }
    for y in 0..h {
        let (u, d) = (y.saturating_sub(1), (y + 1).min(h - 1));
        for x in 0..w {
            for c in 0..3 {
                let at = |yy: usize| tmp[(yy * w + x) * 3 + c] as u32;
                rgb[(y * w + x) * 3 + c] = ((at(u) + 2 * at(y) + at(d) + 8) / 16) as u8;
            }
        }
    }
}

/// The frame as the virtual camera `v` sees it: for every output pixel, the recorded pixel
/// its ray comes from (see the module doc). Bilinear RGB (edges replicated), nearest labels;
/// labels outside the recorded frame are 255.
pub fn warp(
    rgb: &[u8],
    labels: &[u8],
    w: usize,
    h: usize,
    cam: &SampleCamera,
    v: &VirtualCamera,
) -> (Vec<u8>, Vec<u8>) {
    // new_from_old: roll about the optical axis after pitch about the x axis.
    let (sp, cp) = v.pitch_rad.sin_cos();
    let (sr, cr) = v.roll_rad.sin_cos();
    let pitch = Matrix3::new(1.0, 0.0, 0.0, 0.0, cp, -sp, 0.0, sp, cp);
    let roll = Matrix3::new(cr, -sr, 0.0, sr, cr, 0.0, 0.0, 0.0, 1.0);
    let old_from_new = (roll * pitch).transpose();
    let up = Vector3::from(cam.up);
    let new_height = cam.height_m * v.height_scale;
    // The virtual camera's centre, in the recorded camera's frame.
    let centre = up * (new_height - cam.height_m);
    let (fx, fy) = (cam.fx * v.focal_scale, cam.fy * v.focal_scale);
    let mut out_rgb = vec![0u8; w * h * 3];
    let mut out_labels = vec![255u8; w * h];
    for y in 0..h {
        for x in 0..w {
            let ray = old_from_new
                * Vector3::new((x as f64 - cam.cx) / fx, (y as f64 - cam.cy) / fy, 1.0);
            let down = up.dot(&ray);
            // A ray to the ground meets it at the new height; one above the horizon sees
            // what is far away, where only the direction matters.
            let point = if down < -1e-9 {
                centre + ray * (new_height / -down)
            } else {
                ray
            };
            if point.z <= 1e-9 {
                continue;
            }
            let u = cam.fx * point.x / point.z + cam.cx;
            let vv = cam.fy * point.y / point.z + cam.cy;
            if !(u.is_finite() && vv.is_finite()) {
                continue;
            }
            let o = y * w + x;
            let (ui, vi) = (u.round(), vv.round());
            if ui >= 0.0 && vi >= 0.0 && (ui as usize) < w && (vi as usize) < h {
                out_labels[o] = labels[vi as usize * w + ui as usize];
            }
            let px = bilinear(rgb, w, h, u, vv);
            out_rgb[o * 3..o * 3 + 3].copy_from_slice(&px);
        }
    }
    (out_rgb, out_labels)
}

fn bilinear(rgb: &[u8], w: usize, h: usize, u: f64, v: f64) -> [u8; 3] {
    let u = u.clamp(0.0, (w - 1) as f64);
    let v = v.clamp(0.0, (h - 1) as f64);
    let (x0, y0) = (u.floor() as usize, v.floor() as usize);
    let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
    let (ax, ay) = (u - x0 as f64, v - y0 as f64);
    let mut out = [0u8; 3];
    for (c, o) in out.iter_mut().enumerate() {
        let at = |x: usize, y: usize| rgb[(y * w + x) * 3 + c] as f64;
        let top = at(x0, y0) * (1.0 - ax) + at(x1, y0) * ax;
        let bottom = at(x0, y1) * (1.0 - ax) + at(x1, y1) * ax;
        *o = (top * (1.0 - ay) + bottom * ay).round() as u8;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(w: usize, h: usize) -> Sample {
        Sample {
            width: w,
            height: h,
            rgb: (0..w * h * 3).map(|i| (i % 251) as u8).collect(),
            labels: (0..w * h).map(|i| (i % w < w / 2) as u8).collect(),
            truth: None,
            camera: None,
            origin: "test".into(),
        }
    }

    /// A level camera 1.5 m above the ground, optical frame x right, y down, z forward.
    fn level_camera(w: usize, h: usize) -> SampleCamera {
        SampleCamera {
            fx: w as f64 * 0.6,
            fy: w as f64 * 0.6,
            cx: (w as f64 - 1.0) / 2.0,
            cy: (h as f64 - 1.0) / 2.0,
            up: [0.0, -1.0, 0.0],
            height_m: 1.5,
        }
    }

    #[test]
    fn flip_moves_pixels_and_labels_together() {
        let s = sample(8, 3);
        let cfg = AugmentConfig {
            flip: 1.0,
            ..AugmentConfig::none()
        };
        let (rgb, lab) = augment(&s, &cfg, &mut SplitMix64::new(1));
        for y in 0..3 {
            for x in 0..8 {
                assert_eq!(lab[y * 8 + x], s.labels[y * 8 + 7 - x]);
                for c in 0..3 {
                    assert_eq!(rgb[(y * 8 + x) * 3 + c], s.rgb[(y * 8 + 7 - x) * 3 + c]);
                }
            }
        }
    }

    #[test]
    fn no_augmentation_is_the_identity() {
        let mut s = sample(16, 12);
        s.camera = Some(level_camera(16, 12));
        let (rgb, lab) = augment(&s, &AugmentConfig::none(), &mut SplitMix64::new(3));
        assert_eq!(rgb, s.rgb);
        assert_eq!(lab, s.labels);
    }

    #[test]
    fn the_identity_virtual_camera_changes_nothing() {
        let s = sample(32, 24);
        let cam = level_camera(32, 24);
        let (rgb, lab) = warp(&s.rgb, &s.labels, 32, 24, &cam, &VirtualCamera::IDENTITY);
        assert_eq!(rgb, s.rgb);
        assert_eq!(lab, s.labels);
    }

    /// Where a ground point at (lateral, forward) metres projects in a level camera.
    fn project_ground(cam: &SampleCamera, height: f64, lateral: f64, forward: f64) -> (f64, f64) {
        (
            cam.fx * lateral / forward + cam.cx,
            cam.fy * height / forward + cam.cy,
        )
    }

    #[test]
    fn a_higher_virtual_camera_sees_a_ground_point_where_the_geometry_says() {
        // One labelled ground pixel; the camera raised by 20 %: the pixel must move to
        // where a camera at 1.8 m projects the same ground point.
        let (w, h) = (64, 48);
        let cam = level_camera(w, h);
        let (lateral, forward) = (0.8, 4.0);
        let (u, v) = project_ground(&cam, cam.height_m, lateral, forward);
        let mut labels = vec![0u8; w * h];
        labels[v.round() as usize * w + u.round() as usize] = 3;
        let rgb = vec![0u8; w * h * 3];
        let virt = VirtualCamera {
            height_scale: 1.2,
            ..VirtualCamera::IDENTITY
        };
        let (_, out) = warp(&rgb, &labels, w, h, &cam, &virt);
        let (u2, v2) = project_ground(&cam, cam.height_m * 1.2, lateral, forward);
        let hits: Vec<(usize, usize)> = (0..w * h)
            .filter(|&i| out[i] == 3)
            .map(|i| (i % w, i / w))
            .collect();
        assert!(!hits.is_empty(), "the labelled point vanished");
        for (x, y) in hits {
            assert!(
                (x as f64 - u2).abs() <= 1.5 && (y as f64 - v2).abs() <= 1.5,
                "({x}, {y}) vs expected ({u2:.1}, {v2:.1})"
            );
        }
        // The rows above the horizon map to themselves (far away, only direction matters).
        assert_eq!(out[w * 2..w * 3], labels[w * 2..w * 3]);
    }

    #[test]
    fn pitch_down_moves_the_horizon_up_and_uncovered_pixels_become_unknown() {
        let (w, h) = (40, 30);
        let cam = level_camera(w, h);
        // Row index as label, so the source row of each output pixel is visible.
        let labels: Vec<u8> = (0..w * h).map(|i| (i / w) as u8).collect();
        let rgb = vec![100u8; w * h * 3];
        let virt = VirtualCamera {
            pitch_rad: 5f64.to_radians(),
            ..VirtualCamera::IDENTITY
        };
        let (_, out) = warp(&rgb, &labels, w, h, &cam, &virt);
        // Pitching about x by 5°: the centre pixel shows the recorded row f·tan(5°) away
        // from the centre.
        let shift = (cam.fy * 5f64.to_radians().tan()).round() as i64;
        let centre = out[(h / 2) * w + w / 2] as i64;
        assert_eq!((centre - (h as i64 / 2)).abs(), shift);
        // One edge of the frame is no longer covered by the recording.
        assert!(out.contains(&255));
    }

    #[test]
    fn augmentation_is_deterministic_and_keeps_label_values() {
        let mut s = sample(32, 24);
        s.camera = Some(level_camera(32, 24));
        let cfg = AugmentConfig {
            virtual_camera: 1.0,
            crop: 1.0,
            ..AugmentConfig::default()
        };
        let a = augment(&s, &cfg, &mut SplitMix64::derived(5, 1, 2));
        let b = augment(&s, &cfg, &mut SplitMix64::derived(5, 1, 2));
        assert_eq!(a, b);
        let c = augment(&s, &cfg, &mut SplitMix64::derived(5, 1, 3));
        assert_ne!(a, c);
        assert!(a.1.iter().all(|&l| l <= 1 || l == 255));
        assert_eq!(a.0.len(), s.rgb.len());
    }

    #[test]
    fn photometric_keeps_labels_and_is_seeded() {
        let s = sample(20, 10);
        let cfg = AugmentConfig {
            exposure: 0.3,
            white_balance: 0.1,
            noise: 0.05,
            blur: 1.0,
            ..AugmentConfig::none()
        };
        let a = augment(&s, &cfg, &mut SplitMix64::new(9));
        let b = augment(&s, &cfg, &mut SplitMix64::new(9));
        let c = augment(&s, &cfg, &mut SplitMix64::new(10));
        assert_eq!(a, b);
        assert_ne!(a.0, c.0);
        assert_eq!(a.1, s.labels);
        assert_ne!(a.0, s.rgb);
    }

    #[test]
    fn shading_is_a_smooth_bounded_gain_field() {
        let (w, h) = (40, 30);
        let mut s = sample(w, h);
        s.rgb.fill(100);
        let amplitude = 0.3f32;
        let cfg = AugmentConfig {
            shading: amplitude,
            ..AugmentConfig::none()
        };
        let (rgb, labels) = augment(&s, &cfg, &mut SplitMix64::new(4));
        assert_eq!(labels, s.labels);
        // One gain per pixel, shared by its channels, within exp(±a).
        let gain: Vec<f32> = rgb
            .chunks_exact(3)
            .map(|px| {
                assert!(px[0] == px[1] && px[1] == px[2]);
                px[0] as f32 / 100.0
            })
            .collect();
        let (lo, hi) = ((-amplitude).exp() - 0.01, amplitude.exp() + 0.01);
        assert!(
            gain.iter().all(|g| (lo..=hi).contains(g)),
            "gain outside exp(±a)"
        );
        // Smooth: neighbours differ by at most the widest node-to-node step spread over a
        // cell's (w − 1) / 2 pixels, plus one rounding step of the 8-bit value 100.
        let max_step = (hi - lo) / ((w - 1) as f32 / 2.0) + 0.01;
        for y in 0..h {
            for x in 1..w {
                assert!((gain[y * w + x] - gain[y * w + x - 1]).abs() <= max_step);
            }
        }
        // Not a constant: the field varies across the frame.
        let spread = gain.iter().cloned().fold(f32::MIN, f32::max)
            - gain.iter().cloned().fold(f32::MAX, f32::min);
        assert!(spread > 0.05, "spread {spread}");
    }

    #[test]
    fn camera_from_calibration_scales_intrinsics_and_finds_the_ground() {
        // The default world's robot: 320×240, camera 1.45 m up, pitched down 12°.
        let calib = crate::synth::run::calibration(&crate::synth::world::World::default());
        let cam = SampleCamera::from_calibration(&calib, 160, 120).expect("camera above ground");
        assert!((cam.fx - calib.camera.fx / 2.0).abs() < 1e-9);
        assert!((cam.cx - ((calib.camera.cx + 0.5) / 2.0 - 0.5)).abs() < 1e-9);
        assert!((cam.height_m - 1.45).abs() < 1e-9);
        // Pitched down 12°: up is mostly −y, and tilted towards −z (behind).
        let up = Vector3::from(cam.up);
        assert!((up.norm() - 1.0).abs() < 1e-9);
        assert!(up.y < -0.9, "{up:?}");
        assert!(
            (up.z.abs() - 12f64.to_radians().sin()).abs() < 1e-6,
            "{up:?}"
        );
    }
}
