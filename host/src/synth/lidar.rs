//! The rotating multi-beam LiDAR: `beams` lasers spread over the vertical field of view,
//! one column of shots per azimuth step, ray-cast against the same ground and objects as
//! the camera. Objects are binned by the azimuth interval they subtend (1° sectors), so a
//! ray tests only the objects in its sector. Scans are de-skewed (every shot from the pose
//! at the scan timestamp), as a SLAM front end delivers them. Range noise, dropouts,
//! intensity from the surface reflectivity and the incidence angle.

use nalgebra::{Isometry3, Vector3};

use super::city::City;
use super::noise::{hash01, mix};
use super::scene::{Object, V3};
use super::texture::ground_reflectivity;
use super::trace::{trace_ground, trace_objects};
use super::world::LidarConfig;
use crate::recording::LidarPoint;

const SECTORS: usize = 360;

pub fn scan(
    city: &City,
    cfg: &LidarConfig,
    objects: &[Object],
    world_from_lidar: &Isometry3<f64>,
    seed: u64,
) -> Vec<LidarPoint> {
    let lidar_from_world = world_from_lidar.inverse();
    let range = cfg.max_range_m as f32;
    let mut sectors: Vec<Vec<u32>> = vec![Vec::new(); SECTORS];
    for (k, obj) in objects.iter().enumerate() {
        let corners = obj.corners();
        let mut angles = [0.0f64; 8];
        let mut mind = f64::MAX;
        for (a, c) in angles.iter_mut().zip(corners.iter()) {
            let p = lidar_from_world * nalgebra::Point3::new(c.x as f64, c.y as f64, c.z as f64);
            *a = p.y.atan2(p.x);
            mind = mind.min((p.x * p.x + p.y * p.y).sqrt());
        }
        let centre = lidar_from_world
            * nalgebra::Point3::new(
                0.5 * (obj.lo.x + obj.hi.x) as f64,
                0.5 * (obj.lo.y + obj.hi.y) as f64,
                0.0,
            );
        let ac = centre.y.atan2(centre.x);
        let inside = {
            let o = world_from_lidar.translation.vector;
            (o.x as f32) >= obj.lo.x
                && (o.x as f32) <= obj.hi.x
                && (o.y as f32) >= obj.lo.y
                && (o.y as f32) <= obj.hi.y
        };
        if mind > cfg.max_range_m + 30.0 && !inside {
            continue;
        }
        let (mut lo, mut hi) = (0.0f64, 0.0f64);
        for a in angles {
            let mut dlt = a - ac;
            while dlt > std::f64::consts::PI {
                dlt -= std::f64::consts::TAU;
            }
            while dlt < -std::f64::consts::PI {
                dlt += std::f64::consts::TAU;
            }
            lo = lo.min(dlt);
            hi = hi.max(dlt);
        }
        if inside || hi - lo > std::f64::consts::PI {
            for s in sectors.iter_mut() {
                s.push(k as u32);
            }
            continue;
        }
        let s0 = ((ac + lo).to_degrees() - 1.0).floor() as i64;
        let s1 = ((ac + hi).to_degrees() + 1.0).ceil() as i64;
        for s in s0..=s1 {
            if let Some(l) = sectors.get_mut(s.rem_euclid(SECTORS as i64) as usize) {
                l.push(k as u32);
            }
        }
    }
    let rot = world_from_lidar.rotation.to_rotation_matrix();
    let o64 = world_from_lidar.translation.vector;
    let o = V3::new(o64.x as f32, o64.y as f32, o64.z as f32);
    let n_az = (360.0 / cfg.azimuth_step_deg).round() as usize;
    let beams = cfg.beams.max(1) as usize;
    let seed32 = (mix(&[seed]) & 0xFFFF_FFFF) as u32;
    let mut points = Vec::with_capacity(n_az * beams / 2);
    for b in 0..beams {
        let el = if beams == 1 {
            cfg.min_elevation_deg
        } else {
            cfg.min_elevation_deg
                + (cfg.max_elevation_deg - cfg.min_elevation_deg) * b as f64 / (beams - 1) as f64
        }
        .to_radians();
        for a in 0..n_az {
            let az = (a as f64 * cfg.azimuth_step_deg).to_radians();
            let shot = (b * n_az + a) as i32;
            if hash01(shot, 1, seed32) < cfg.dropout as f32 {
                continue;
            }
            let dl = Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), el.sin());
            let dw = rot * dl;
            let d = V3::new(dw.x as f32, dw.y as f32, dw.z as f32);
            let sector = ((az.to_degrees().floor() as usize) % SECTORS).min(SECTORS - 1);
            let g = trace_ground(
                city,
                [o64.x, o64.y, o64.z],
                [dw.x, dw.y, dw.z],
                range as f64,
            );
            let tg = g.map_or(range, |g| g.t as f32);
            let hit = sectors
                .get(sector)
                .and_then(|l| trace_objects(objects, l, &o, &d, tg));
            let (t, refl, cos_i) = match (hit, g) {
                (Some((h, obj)), _) => (h.t, obj.material.reflectivity(), h.normal.dot(&d).abs()),
                (None, Some(g)) => {
                    let ci = match g.face {
                        Some((nx, ny)) => (nx * dw.x + ny * dw.y).abs() as f32,
                        None => dw.z.abs() as f32,
                    };
                    (
                        g.t as f32,
                        ground_reflectivity(city, &g.ground, g.x, g.y),
                        ci,
                    )
                }
                (None, None) => continue,
            };
            if !(t > 0.3 && t < range) {
                continue;
            }
            // Gaussian-ish range noise from three hashes (deterministic per shot).
            let nz = (hash01(shot, 2, seed32) + hash01(shot, 3, seed32) + hash01(shot, 4, seed32)
                - 1.5)
                * 2.0;
            let r = t + nz * cfg.range_noise_m as f32;
            let intensity = (refl * (0.4 + 0.6 * cos_i) + 0.03 * (hash01(shot, 5, seed32) - 0.5))
                .clamp(0.0, 1.0);
            points.push(LidarPoint {
                x: (dl.x as f32) * r,
                y: (dl.y as f32) * r,
                z: (dl.z as f32) * r,
                intensity,
            });
        }
    }
    points
}
