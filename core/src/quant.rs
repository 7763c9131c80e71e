//! Wire quantisation of class probabilities and its log-odds meaning.
//!
//! A segmentation model's per-cell class probability `p` travels from the host to the map
//! coprocessor as one `u8` *code* per class, and both sides fuse the same codes with the
//! same integer arithmetic, so the host's tiled map and the coprocessor's rolling map are
//! bit-identical.
//!
//! # Design: codes are uniform in log-odds, not in probability
//!
//! The paper's update (`h_{t+1} = h_t + (l_t − h_0)`, `l = log(p/(1−p))`, `h_0` the
//! log-odds of the uniform distribution `1/K`, i.e. `h_0 = ln(1/(K−1))`) only ever needs
//! the *evidence* `e = l − h_0` of an observation. A code therefore **is** a fixed-point
//! evidence value: code `q` means `e = (q − 128) / 16` nats
//! ([`LOGODDS_SCALE`] = 16 units per nat, [`CODE_NEUTRAL`] = 128 means "no evidence",
//! `p = 1/K`). The log-odds lookup table of a code is the identity (`q − 128`,
//! [`evidence_of_code`]), so fusion on the coprocessor is `K` saturating `i8` additions and
//! has no rounding error at all: the grid stores `h − h_0` in the same 1/16-nat units.
//!
//! The probability a code stands for is `p(q) = σ(h_0 + (q − 128)/16)
//! = 1 / (1 + (K−1)·e^{−(q−128)/16})`, which is never 0 or 1: for `K = 4` it spans
//! `p(0) = 1.1·10⁻⁴ … p(255) = 0.99893`, with `p(128) = 0.25`. Quantising a probability
//! rounds its evidence to the nearest 1/16 nat (error ≤ 1/32 nat inside that range;
//! probabilities beyond it saturate at code 0 or 255). Logit-uniform codes are finer than
//! linear `p·255` codes near 0 and 1, where log-odds fusion is most sensitive, and coarser
//! near `p = 0.5` (a step of 1/16 nat is `Δp ≤ 0.016` there).
//!
//! # Tables, host == firmware
//!
//! Quantisation ([`quantize`]) is a binary search in a `const` table of 255 `f32`
//! thresholds (the probabilities halfway, in log-odds, between adjacent codes);
//! dequantisation ([`probability`]) reads a `const` table of 256 `f32` values. Both tables
//! are computed **at compile time** by `const fn`s (an `f64` exponential evaluated by the
//! compiler, see `const_exp`), per class count `K`, so host and Cortex-M4 use the very same
//! bits and no `libm` call is involved.
//!
//! # Usage
//!
//! ```
//! use trackletmapper_core::quant::{self, CODE_NEUTRAL};
//! // Host: a model's softmax output for one map cell (4 classes) → wire codes.
//! let codes = quant::quantize_distribution::<4>(&[0.05, 0.80, 0.10, 0.05]);
//! assert!(codes[1] > CODE_NEUTRAL && codes[0] < CODE_NEUTRAL);
//! // Either side: what the codes mean.
//! let p_road = quant::probability::<4>(codes[1]);
//! assert!((p_road - 0.80).abs() < 0.01);
//! assert_eq!(quant::evidence_of_code(CODE_NEUTRAL), 0);
//! ```

/// Fixed-point units of log-odds evidence per nat (the grid and the wire use the same
/// units: one unit is 1/16 nat).
pub const LOGODDS_SCALE: i32 = 16;

/// The code that carries no evidence (`p = 1/K`).
pub const CODE_NEUTRAL: u8 = 128;

/// Evidence `e = l − h_0` of a wire code, in 1/16-nat units (`−128 ..= 127`).
#[inline]
pub const fn evidence_of_code(code: u8) -> i8 {
    (code ^ 0x80) as i8
}

/// The wire code of an evidence value in 1/16-nat units (inverse of [`evidence_of_code`]).
#[inline]
pub const fn code_of_evidence(evidence: i8) -> u8 {
    (evidence as u8) ^ 0x80
}

/// `e^x` evaluated in a `const` context (range reduction by ln 2, Taylor series of the
/// remainder, exact scaling by a power of two). Relative error below 1e-14 for |x| ≤ 40;
/// only used to build the tables below at compile time.
pub const fn const_exp(x: f64) -> f64 {
    const LN2: f64 = core::f64::consts::LN_2;
    if x.is_nan() {
        return x;
    }
    if x > 709.0 {
        return f64::INFINITY;
    }
    if x < -708.0 {
        return 0.0;
    }
    // x = k ln2 + r, |r| <= ln2 / 2
    let kf = x / LN2;
    let k = if kf >= 0.0 {
        (kf + 0.5) as i64
    } else {
        (kf - 0.5) as i64
    };
    let r = x - (k as f64) * LN2;
    // Taylor series of e^r, |r| <= 0.347: 20 terms are far below f64 epsilon.
    let mut term = 1.0f64;
    let mut sum = 1.0f64;
    let mut n = 1u32;
    while n <= 24 {
        term = term * r / (n as f64);
        sum += term;
        n += 1;
    }
    // Multiply by 2^k in two halves so that each factor is a normal number.
    let k1 = k / 2;
    let k2 = k - k1;
    let f1 = f64::from_bits(((k1 + 1023) as u64) << 52);
    let f2 = f64::from_bits(((k2 + 1023) as u64) << 52);
    sum * f1 * f2
}

/// `σ(h_0 + t) = 1 / (1 + (K−1)·e^{−t})` in a const context.
const fn prob_of_evidence_nats(k: usize, t: f64) -> f64 {
    1.0 / (1.0 + ((k as f64) - 1.0) * const_exp(-t))
}

/// The compile-time tables of one class count `K`.
pub struct Tables<const K: usize>;

impl<const K: usize> Tables<K> {
    const VALID: () = assert!(K >= 2, "a class distribution needs at least two classes");

    /// `PROBABILITY[q]`: the probability code `q` stands for, rounded to `f32`.
    pub const PROBABILITY: [f32; 256] = {
        let () = Self::VALID;
        let mut t = [0.0f32; 256];
        let mut q = 0usize;
        while q < 256 {
            let nats = ((q as f64) - 128.0) / (LOGODDS_SCALE as f64);
            t[q] = prob_of_evidence_nats(K, nats) as f32;
            q += 1;
        }
        t
    };

    /// `THRESHOLD[i]`: probabilities at or above it quantise to a code `> i`
    /// (the probability halfway in log-odds between codes `i` and `i + 1`).
    pub const THRESHOLD: [f32; 255] = {
        let () = Self::VALID;
        let mut t = [0.0f32; 255];
        let mut i = 0usize;
        while i < 255 {
            let nats = ((i as f64) - 127.5) / (LOGODDS_SCALE as f64);
            t[i] = prob_of_evidence_nats(K, nats) as f32;
            i += 1;
        }
        t
    };
}

/// Quantises a probability of one of `K` classes to its wire code: the code whose evidence
/// is nearest (in log-odds) to `ln(p/(1−p)) − ln(1/(K−1))`. Values below `p(0)` give 0,
/// above `p(255)` give 255 (including `p ≤ 0`, `p ≥ 1` and ±∞); NaN gives the neutral
/// code. Total and panic-free; identical on every target (pure `f32` comparisons).
pub fn quantize<const K: usize>(p: f32) -> u8 {
    if p.is_nan() {
        return CODE_NEUTRAL;
    }
    let table = &Tables::<K>::THRESHOLD;
    // Number of thresholds <= p (the table is strictly increasing).
    let mut lo = 0usize;
    let mut hi = table.len();
    while lo < hi {
        let mid = lo + (hi - lo) / 2;
        let below = match table.get(mid) {
            Some(&t) => t <= p,
            None => false,
        };
        if below {
            lo = mid + 1;
        } else {
            hi = mid;
        }
    }
    // lo <= 255
    lo as u8
}

/// Quantises a whole distribution (each class independently, as the paper's per-class
/// log-odds do). The input need not sum to one.
pub fn quantize_distribution<const K: usize>(p: &[f32; K]) -> [u8; K] {
    let mut out = [CODE_NEUTRAL; K];
    for (o, &pk) in out.iter_mut().zip(p.iter()) {
        *o = quantize::<K>(pk);
    }
    out
}

/// The probability a code stands for (`f32`, from the compile-time table).
#[inline]
pub fn probability<const K: usize>(code: u8) -> f32 {
    let table = &Tables::<K>::PROBABILITY;
    table[code as usize]
}

/// The probability a code stands for, in `f64` (host-side references and tests).
pub fn probability_f64<const K: usize>(code: u8) -> f64 {
    let () = Tables::<K>::VALID;
    let nats = f64::from(evidence_of_code(code)) / f64::from(LOGODDS_SCALE);
    1.0 / (1.0 + ((K as f64) - 1.0) * libm::exp(-nats))
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::expect_used)]
mod tests {
    use super::*;

    #[test]
    fn const_exp_matches_libm() {
        let mut x = -40.0f64;
        while x < 40.0 {
            let a = const_exp(x);
            let b = libm::exp(x);
            assert!(((a - b) / b).abs() < 1e-14, "x={x} {a} {b}");
            x += 0.0371;
        }
        assert_eq!(const_exp(0.0), 1.0);
    }

    #[test]
    fn codes_round_trip_and_never_reach_0_or_1() {
        for q in 0..=255u8 {
            assert_eq!(code_of_evidence(evidence_of_code(q)), q);
            let p = probability::<4>(q);
            assert!(p > 0.0 && p < 1.0);
            assert_eq!(quantize::<4>(p), q, "code {q} p {p}");
            assert_eq!(quantize::<2>(probability::<2>(q)), q);
        }
        assert_eq!(evidence_of_code(CODE_NEUTRAL), 0);
        assert!((probability::<4>(CODE_NEUTRAL) - 0.25).abs() < 1e-7);
        assert!((probability::<2>(CODE_NEUTRAL) - 0.5).abs() < 1e-7);
        assert_eq!(quantize::<4>(0.0), 0);
        assert_eq!(quantize::<4>(-1.0), 0);
        assert_eq!(quantize::<4>(1.0), 255);
        assert_eq!(quantize::<4>(f32::INFINITY), 255);
        assert_eq!(quantize::<4>(f32::NAN), CODE_NEUTRAL);
    }

    #[test]
    fn quantisation_error_is_at_most_half_a_step_in_log_odds() {
        let h0 = libm::log(1.0 / 3.0);
        let mut p = 2e-4f32;
        while p < 0.998 {
            let q = quantize::<4>(p);
            let pf = f64::from(p);
            let e = (libm::log(pf / (1.0 - pf)) - h0) * 16.0;
            let err = (e - f64::from(evidence_of_code(q))).abs();
            assert!(err <= 0.5 + 1e-4, "p {p} code {q} e {e}");
            p += 1.3e-4;
        }
    }
}
