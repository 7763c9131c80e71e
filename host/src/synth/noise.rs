//! Deterministic randomness: a seeded ChaCha8 stream for generation decisions and
//! stateless integer hashing for textures and per-pixel noise (the same world position
//! always gets the same texture value, on every platform and thread order).

use rand_chacha::ChaCha8Rng;
use rand_core::{RngCore, SeedableRng};

/// Mixes several 64-bit values into one seed (SplitMix64 finaliser chain).
pub fn mix(values: &[u64]) -> u64 {
    let mut h: u64 = 0x9E37_79B9_7F4A_7C15;
    for &v in values {
        h ^= v
            .wrapping_add(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(h << 6)
            .wrapping_add(h >> 2);
        h = splitmix(h);
    }
    h
}

pub fn splitmix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// A seeded random stream with the few distributions the generator needs. The float
/// conversions are written out here (not taken from `rand`) so values stay identical
/// across crate versions.
pub struct Rng(ChaCha8Rng);

impl Rng {
    pub fn new(seed: u64) -> Rng {
        Rng(ChaCha8Rng::seed_from_u64(seed))
    }
    /// Uniform in [0, 1).
    pub fn f64(&mut self) -> f64 {
        (self.0.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.f64()
    }
    /// Uniform integer in [0, n) (n > 0; returns 0 for n = 0).
    pub fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            return 0;
        }
        ((self.f64() * n as f64) as usize).min(n - 1)
    }
    pub fn chance(&mut self, p: f64) -> bool {
        self.f64() < p
    }
    /// Standard normal (Box–Muller).
    pub fn normal(&mut self) -> f64 {
        let u1 = self.f64().max(1e-300);
        let u2 = self.f64();
        (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
    }
    /// Poisson-distributed count (Knuth; fine for small means).
    pub fn poisson(&mut self, mean: f64) -> usize {
        let l = (-mean).exp();
        let mut k = 0;
        let mut p = 1.0;
        loop {
            p *= self.f64();
            if p <= l || k > 1000 {
                return k;
            }
            k += 1;
        }
    }
    pub fn pick<'a, T>(&mut self, items: &'a [T]) -> Option<&'a T> {
        items.get(self.below(items.len()))
    }
}

/// Where a group of draws takes its randomness from.
///
/// `Independent` gives every purpose (and every agent, frame, …) a stream of its own,
/// seeded by a key: adding a vehicle, or drawing one more number for it, leaves every
/// other stream as it was. `Shared` is the scheme of the first worlds, kept so their
/// recordings (and the figures measured on them) can be reproduced byte for byte: one
/// stream that every draw advances, so each draw depends on all the draws before it.
pub struct Draws {
    shared: Option<Rng>,
    seed: u64,
    own: Rng,
}

impl Draws {
    /// One stream for everything, drawn in call order.
    pub fn shared(rng: Rng) -> Draws {
        Draws {
            shared: Some(rng),
            seed: 0,
            own: Rng::new(0),
        }
    }

    /// A fresh stream per key, all derived from `seed`.
    pub fn independent(seed: u64) -> Draws {
        Draws {
            shared: None,
            seed,
            own: Rng::new(seed),
        }
    }

    /// The stream for `key` (ignored when shared: the one stream goes on).
    pub fn stream(&mut self, key: &[u64]) -> &mut Rng {
        match &mut self.shared {
            Some(rng) => rng,
            None => {
                let mut parts = Vec::with_capacity(key.len() + 1);
                parts.push(self.seed);
                parts.extend_from_slice(key);
                self.own = Rng::new(mix(&parts));
                &mut self.own
            }
        }
    }

    pub fn is_shared(&self) -> bool {
        self.shared.is_some()
    }
}

/// 32-bit integer hash of a lattice point and a seed.
#[inline]
pub fn hash3(x: i32, y: i32, seed: u32) -> u32 {
    let mut h = (x as u32).wrapping_mul(0x8DA6_B343)
        ^ (y as u32).wrapping_mul(0xD816_3841)
        ^ seed.wrapping_mul(0xCB1A_B31F);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2C1B_3C6D);
    h ^= h >> 12;
    h = h.wrapping_mul(0x297A_2D39);
    h ^= h >> 15;
    h
}

/// Hash to [0, 1).
#[inline]
pub fn hash01(x: i32, y: i32, seed: u32) -> f32 {
    (hash3(x, y, seed) >> 8) as f32 * (1.0 / 16_777_216.0)
}

/// Smooth value noise in [0, 1) at a point of the plane, lattice spacing 1.
#[inline]
pub fn value_noise(x: f32, y: f32, seed: u32) -> f32 {
    let xf = x.floor();
    let yf = y.floor();
    let (ix, iy) = (xf as i32, yf as i32);
    let (fx, fy) = (x - xf, y - yf);
    let sx = fx * fx * (3.0 - 2.0 * fx);
    let sy = fy * fy * (3.0 - 2.0 * fy);
    let a = hash01(ix, iy, seed);
    let b = hash01(ix + 1, iy, seed);
    let c = hash01(ix, iy + 1, seed);
    let d = hash01(ix + 1, iy + 1, seed);
    let ab = a + (b - a) * sx;
    let cd = c + (d - c) * sx;
    ab + (cd - ab) * sy
}

/// Fractal value noise in about [0, 1) with level of detail: octaves whose wavelength is
/// below twice the pixel `footprint` (metres) fade to their mean, so distant surfaces
/// blur as a real lens and sensor would instead of aliasing.
pub fn fbm(x: f32, y: f32, base_wavelength: f32, octaves: u32, footprint: f32, seed: u32) -> f32 {
    let mut sum = 0.0;
    let mut norm = 0.0;
    let mut amp = 1.0;
    let mut wl = base_wavelength;
    for o in 0..octaves {
        let fade = ((wl / footprint.max(1e-6) - 2.0) * 0.5).clamp(0.0, 1.0);
        let v = if fade > 0.0 {
            0.5 + (value_noise(x / wl, y / wl, seed.wrapping_add(o * 7919)) - 0.5) * fade
        } else {
            0.5
        };
        sum += v * amp;
        norm += amp;
        amp *= 0.5;
        wl *= 0.5;
    }
    sum / norm
}
