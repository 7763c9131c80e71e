//! Ray casting shared by the camera and the LiDAR: the ground (two planes — carriageway at
//! z = 0, raised sidewalks at the curb height — with the vertical curb face found by
//! bisection between them) and the scene objects.

use super::city::{City, Ground};
use super::scene::{Hit, Object, V3};

#[derive(Clone, Copy, Debug)]
pub struct GroundHit {
    pub t: f64,
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub ground: Ground,
    /// Horizontal normal of a curb face; `None` on the (horizontal) surface.
    pub face: Option<(f64, f64)>,
}

/// First hit of the ray `o + t·d` (t > 0) with the ground, up to `t_max`.
pub fn trace_ground(city: &City, o: [f64; 3], d: [f64; 3], t_max: f64) -> Option<GroundHit> {
    if d[2] >= -1e-9 {
        return None;
    }
    let h = city.curb_h;
    let at = |t: f64| (o[0] + d[0] * t, o[1] + d[1] * t, o[2] + d[2] * t);
    let t_hi = (h - o[2]) / d[2];
    let t_lo = (0.0 - o[2]) / d[2];
    if t_hi > t_max || t_lo <= 0.0 {
        return None;
    }
    let t_hi = t_hi.max(0.0);
    let (x, y, z) = at(t_hi);
    let g = city.ground_at(x, y);
    if g.raised() && o[2] >= h {
        return Some(GroundHit {
            t: t_hi,
            x,
            y,
            z,
            ground: g,
            face: None,
        });
    }
    let (x, y, z) = at(t_lo);
    let g = city.ground_at(x, y);
    if !g.raised() {
        return (t_lo <= t_max).then_some(GroundHit {
            t: t_lo,
            x,
            y,
            z,
            ground: g,
            face: None,
        });
    }
    // Passed over the carriageway at curb height and reached a raised surface at z = 0:
    // the ray hit a curb face in between. Bisect for the step.
    let (mut a, mut b) = (t_hi, t_lo);
    for _ in 0..18 {
        let m = 0.5 * (a + b);
        let (x, y, _) = at(m);
        if city.ground_at(x, y).raised() {
            b = m;
        } else {
            a = m;
        }
    }
    let (x, y, z) = at(b);
    let n = (d[0] * d[0] + d[1] * d[1]).sqrt().max(1e-12);
    (b <= t_max).then_some(GroundHit {
        t: b,
        x,
        y,
        z,
        ground: city.ground_at(x, y),
        face: Some((-d[0] / n, -d[1] / n)),
    })
}

/// Nearest hit among `candidates` (indices into `objects`) before `t_max`.
#[inline]
pub fn trace_objects<'a>(
    objects: &'a [Object],
    candidates: &[u32],
    o: &V3,
    d: &V3,
    t_max: f32,
) -> Option<(Hit, &'a Object)> {
    let mut best: Option<(Hit, &Object)> = None;
    let mut limit = t_max;
    for &k in candidates {
        if let Some(obj) = objects.get(k as usize) {
            if let Some(h) = obj.intersect(o, d, 1e-3, limit) {
                limit = h.t;
                best = Some((h, obj));
            }
        }
    }
    best
}
