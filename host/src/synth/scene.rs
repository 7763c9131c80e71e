//! Scene objects (everything that stands on the ground) and ray casting against them.
//! Shapes are yawed boxes, vertical cylinders and spheres — enough for buildings, walls,
//! poles, trees, benches, cars and pedestrians, and each has an exact, branch-light
//! ray intersection. Geometry is f32 in the (local, metre-scale) world frame.

use nalgebra::Vector3;

pub type V3 = Vector3<f32>;

/// A box standing upright: footprint centre (cx, cy), half extents (hx, hy) in its frame
/// yawed by the angle whose cosine and sine are `cos`, `sin`; from `z0` up to `z1`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct YawedBox {
    pub cx: f32,
    pub cy: f32,
    pub hx: f32,
    pub hy: f32,
    pub z0: f32,
    pub z1: f32,
    pub cos: f32,
    pub sin: f32,
}

impl YawedBox {
    fn bounds(&self) -> (V3, V3) {
        let ex = self.hx * self.cos.abs() + self.hy * self.sin.abs();
        let ey = self.hx * self.sin.abs() + self.hy * self.cos.abs();
        (
            V3::new(self.cx - ex, self.cy - ey, self.z0),
            V3::new(self.cx + ex, self.cy + ey, self.z1),
        )
    }

    /// The four footprint corners in the world frame.
    fn corners(&self) -> Vec<(f64, f64)> {
        [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)]
            .iter()
            .map(|&(a, b)| {
                let (lx, ly) = (a * self.hx, b * self.hy);
                (
                    (self.cx + self.cos * lx - self.sin * ly) as f64,
                    (self.cy + self.sin * lx + self.cos * ly) as f64,
                )
            })
            .collect()
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Shape {
    Box(YawedBox),
    Cylinder {
        cx: f32,
        cy: f32,
        r: f32,
        z0: f32,
        z1: f32,
    },
    Sphere {
        cx: f32,
        cy: f32,
        cz: f32,
        r: f32,
    },
}

/// Where a shape stands on the ground: its outline seen from above and the heights it spans.
/// The shadow map casts these; the bounding box is the outline's extent.
#[derive(Clone, Debug, PartialEq)]
pub struct Footprint {
    /// Outline corners (world x, y): a box's four corners, an octagon round a round shape.
    pub ring: Vec<(f64, f64)>,
    pub z0: f64,
    pub z1: f64,
    /// Whether the shape's underside is off the ground (a canopy, a raised box), so that its
    /// shadow starts at `z0` rather than at the ground.
    pub floating: bool,
}

impl Shape {
    /// Axis-aligned bounding box (min, max).
    pub fn bounds(&self) -> (V3, V3) {
        match *self {
            Shape::Box(b) => b.bounds(),
            Shape::Cylinder { cx, cy, r, z0, z1 } => {
                (V3::new(cx - r, cy - r, z0), V3::new(cx + r, cy + r, z1))
            }
            Shape::Sphere { cx, cy, cz, r } => (
                V3::new(cx - r, cy - r, cz - r),
                V3::new(cx + r, cy + r, cz + r),
            ),
        }
    }

    /// The outline and height span the shadow map casts. A box above 0.3 m counts as
    /// floating; a sphere (a tree crown) always does and spans 0.7 r either side of its centre.
    pub fn footprint(&self) -> Footprint {
        match *self {
            Shape::Box(b) => Footprint {
                ring: b.corners(),
                z0: b.z0 as f64,
                z1: b.z1 as f64,
                floating: b.z0 > 0.3,
            },
            Shape::Cylinder { cx, cy, r, z0, z1 } => Footprint {
                ring: octagon(cx, cy, r),
                z0: z0 as f64,
                z1: z1 as f64,
                floating: false,
            },
            Shape::Sphere { cx, cy, cz, r } => Footprint {
                ring: octagon(cx, cy, r),
                z0: (cz - r * 0.7) as f64,
                z1: (cz + r * 0.7) as f64,
                floating: true,
            },
        }
    }
}

/// Eight points on the circle of radius `r` round (cx, cy), from +x counter-clockwise.
fn octagon(cx: f32, cy: f32, r: f32) -> Vec<(f64, f64)> {
    (0..8)
        .map(|k| {
            let a = k as f64 * std::f64::consts::FRAC_PI_4;
            (
                cx as f64 + r as f64 * a.cos(),
                cy as f64 + r as f64 * a.sin(),
            )
        })
        .collect()
}

/// Surface appearance of an object.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Material {
    Facade {
        colour: [f32; 3],
        window: [f32; 3],
        floor_h: f32,
        bay_w: f32,
        win_frac: f32,
        seed: u32,
    },
    Wall {
        colour: [f32; 3],
        seed: u32,
    },
    Metal {
        colour: [f32; 3],
    },
    Bark,
    Foliage {
        colour: [f32; 3],
        seed: u32,
    },
    Wood,
    CarPaint {
        colour: [f32; 3],
    },
    Glass,
    Clothes {
        top: [f32; 3],
        bottom: [f32; 3],
        split_z: f32,
    },
    Skin {
        colour: [f32; 3],
    },
    Planter,
}

impl Material {
    /// LiDAR reflectivity in [0, 1].
    pub fn reflectivity(&self) -> f32 {
        match self {
            Material::Facade { .. } => 0.35,
            Material::Wall { .. } => 0.3,
            Material::Metal { .. } => 0.6,
            Material::Bark => 0.2,
            Material::Foliage { .. } => 0.15,
            Material::Wood => 0.25,
            Material::CarPaint { .. } => 0.5,
            Material::Glass => 0.05,
            Material::Clothes { .. } => 0.25,
            Material::Skin { .. } => 0.3,
            Material::Planter => 0.3,
        }
    }
}

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Object {
    pub shape: Shape,
    pub material: Material,
    /// 0 for static scenery; the agent id (≥ 1) for pedestrians and vehicles.
    pub instance: u32,
    /// Bounding box min / max.
    pub lo: V3,
    pub hi: V3,
}

#[derive(Clone, Copy, Debug)]
pub struct Hit {
    pub t: f32,
    pub normal: V3,
    /// Hit point in the object's yawed local frame, relative to its footprint centre.
    pub local: V3,
}

impl Object {
    pub fn new(shape: Shape, material: Material, instance: u32) -> Object {
        let (lo, hi) = shape.bounds();
        Object {
            shape,
            material,
            instance,
            lo,
            hi,
        }
    }

    /// An axis-aligned box from two corners.
    pub fn aabox(
        x0: f32,
        y0: f32,
        x1: f32,
        y1: f32,
        z0: f32,
        z1: f32,
        material: Material,
        instance: u32,
    ) -> Object {
        let shape = Shape::Box(YawedBox {
            cx: 0.5 * (x0 + x1),
            cy: 0.5 * (y0 + y1),
            hx: 0.5 * (x1 - x0).abs(),
            hy: 0.5 * (y1 - y0).abs(),
            z0,
            z1,
            cos: 1.0,
            sin: 0.0,
        });
        Object::new(shape, material, instance)
    }

    /// The eight corners of the bounding box.
    pub fn corners(&self) -> [V3; 8] {
        let (l, h) = (self.lo, self.hi);
        [
            V3::new(l.x, l.y, l.z),
            V3::new(h.x, l.y, l.z),
            V3::new(l.x, h.y, l.z),
            V3::new(h.x, h.y, l.z),
            V3::new(l.x, l.y, h.z),
            V3::new(h.x, l.y, h.z),
            V3::new(l.x, h.y, h.z),
            V3::new(h.x, h.y, h.z),
        ]
    }

    /// Nearest intersection with parameter in (t_min, t_max) of the ray o + t·d.
    #[inline]
    pub fn intersect(&self, o: &V3, d: &V3, t_min: f32, t_max: f32) -> Option<Hit> {
        match self.shape {
            Shape::Box(YawedBox {
                cx,
                cy,
                hx,
                hy,
                z0,
                z1,
                cos,
                sin,
            }) => {
                // Into the box frame (rotate by −yaw).
                let px = o.x - cx;
                let py = o.y - cy;
                let lo = V3::new(cos * px + sin * py, -sin * px + cos * py, o.z);
                let ld = V3::new(cos * d.x + sin * d.y, -sin * d.x + cos * d.y, d.z);
                let mut t0 = t_min;
                let mut t1 = t_max;
                let mut axis = 3usize;
                let mut sign = 0.0f32;
                let bounds = [(-hx, hx), (-hy, hy), (z0, z1)];
                for (k, &(bmin, bmax)) in bounds.iter().enumerate() {
                    let (oc, dc) = (lo[k], ld[k]);
                    if dc.abs() < 1e-12 {
                        if oc < bmin || oc > bmax {
                            return None;
                        }
                        continue;
                    }
                    let inv = 1.0 / dc;
                    let (mut ta, mut tb) = ((bmin - oc) * inv, (bmax - oc) * inv);
                    let mut s = -1.0;
                    if ta > tb {
                        std::mem::swap(&mut ta, &mut tb);
                        s = 1.0;
                    }
                    if ta > t0 {
                        t0 = ta;
                        axis = k;
                        sign = s;
                    }
                    if tb < t1 {
                        t1 = tb;
                    }
                    if t0 > t1 {
                        return None;
                    }
                }
                if axis == 3 {
                    return None; // ray starts inside
                }
                let local = lo + ld * t0;
                let mut ln = V3::zeros();
                ln[axis] = sign;
                let normal = V3::new(cos * ln.x - sin * ln.y, sin * ln.x + cos * ln.y, ln.z);
                Some(Hit {
                    t: t0,
                    normal,
                    local: V3::new(local.x, local.y, local.z),
                })
            }
            Shape::Cylinder { cx, cy, r, z0, z1 } => {
                let (px, py) = (o.x - cx, o.y - cy);
                let a = d.x * d.x + d.y * d.y;
                let mut best: Option<Hit> = None;
                if a > 1e-12 {
                    let b = px * d.x + py * d.y;
                    let c = px * px + py * py - r * r;
                    let disc = b * b - a * c;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        if t > t_min && t < t_max {
                            let z = o.z + d.z * t;
                            if z >= z0 && z <= z1 {
                                let (hx, hy) = (px + d.x * t, py + d.y * t);
                                best = Some(Hit {
                                    t,
                                    normal: V3::new(hx / r, hy / r, 0.0),
                                    local: V3::new(hx, hy, z),
                                });
                            }
                        }
                    }
                }
                // Top cap (seen from above).
                if d.z < 0.0 && o.z > z1 {
                    let t = (z1 - o.z) / d.z;
                    if t > t_min && t < t_max && best.is_none_or(|h| t < h.t) {
                        let (hx, hy) = (px + d.x * t, py + d.y * t);
                        if hx * hx + hy * hy <= r * r {
                            best = Some(Hit {
                                t,
                                normal: V3::new(0.0, 0.0, 1.0),
                                local: V3::new(hx, hy, z1),
                            });
                        }
                    }
                }
                best
            }
            Shape::Sphere { cx, cy, cz, r } => {
                let p = V3::new(o.x - cx, o.y - cy, o.z - cz);
                let a = d.dot(d);
                let b = p.dot(d);
                let c = p.dot(&p) - r * r;
                let disc = b * b - a * c;
                if disc < 0.0 || a < 1e-12 {
                    return None;
                }
                let t = (-b - disc.sqrt()) / a;
                if t > t_min && t < t_max {
                    let h = p + d * t;
                    Some(Hit {
                        t,
                        normal: h / r,
                        local: V3::new(h.x, h.y, h.z + cz),
                    })
                } else {
                    None
                }
            }
        }
    }
}
