//! ByteTrack's Kalman filter: constant velocity on `(cx, cy, a, h)` in image pixels.
//!
//! The state is `x = (cx, cy, a, h, vcx, vcy, va, vh)` — box centre, aspect ratio
//! `a = w / h`, height, and their per-frame velocities; the measurement is the first four.
//! This is the filter of DeepSORT that ByteTrack reuses (`yolox/tracker/kalman_filter.py`),
//! with its *height-relative* noise: every position/height standard deviation is
//! `h / 20` (`STD_WEIGHT_POSITION`), every velocity one `h / 160` (`STD_WEIGHT_VELOCITY`),
//! and the aspect ratio gets fixed ones (1e-2 / 1e-5 process, 1e-1 measurement). Scaling by
//! `h` makes the filter behave the same for a near and a far pedestrian; the fixed aspect
//! noise keeps a box's shape stiff. The time step is one *frame* (not seconds), as in the
//! reference: the frame rate only enters ByteTrack through the lost-track buffer.
//!
//! [`predict_steps`] generalises one step to `dt` of the reference's 30 fps frames (a
//! 5 Hz camera frame is `dt = 6`): `F(dt)` moves the box by `dt` velocities and the
//! process noise grows linearly with `dt` (`Q(dt) = dt · Q`, the random-walk scaling of
//! ByteTrack's per-frame noise). With it the velocity stays in pixels per 30 fps frame
//! and the filter's trust in its own motion model is that of the 30 fps tuning, instead
//! of treating a 0.2 s gap as if it were 1/30 s. `dt = 1` is exactly [`predict`].
//!
//! The update solves with a Cholesky factor of the innovation covariance, as the reference
//! does (`scipy.linalg.cho_factor`), and subtracts `K S Kᵀ` from the covariance (not the
//! Joseph form), so the numbers follow the reference's to rounding. Mahalanobis gating is
//! not offered: ByteTrack gates on IoU only.

use nalgebra::{SMatrix, SVector};

/// Standard deviation of position and height per unit of box height.
pub const STD_WEIGHT_POSITION: f64 = 1.0 / 20.0;
/// Standard deviation of velocities per unit of box height.
pub const STD_WEIGHT_VELOCITY: f64 = 1.0 / 160.0;

pub type State = SVector<f64, 8>;
pub type Covariance = SMatrix<f64, 8, 8>;
/// A measurement `(cx, cy, a, h)`.
pub type Measurement = SVector<f64, 4>;

/// One track's Gaussian state estimate.
#[derive(Clone, Debug, PartialEq)]
pub struct KalmanState {
    pub mean: State,
    pub covariance: Covariance,
}

/// `(left, top, width, height)` → `(cx, cy, w / h, h)`.
pub fn xyah_from_tlwh(tlwh: [f64; 4]) -> Measurement {
    let [l, t, w, h] = tlwh;
    Measurement::new(l + w / 2.0, t + h / 2.0, w / h, h)
}

/// The state's box as `(left, top, width, height)` (ByteTrack's `STrack.tlwh`).
pub fn tlwh_from_state(mean: &State) -> [f64; 4] {
    let w = mean[2] * mean[3];
    let h = mean[3];
    [mean[0] - w / 2.0, mean[1] - h / 2.0, w, h]
}

fn diag_of_squares<const N: usize>(std: [f64; N]) -> SMatrix<f64, N, N> {
    SMatrix::<f64, N, N>::from_diagonal(&SVector::<f64, N>::from_fn(|i, _| std[i] * std[i]))
}

/// A new track from an unassociated measurement: zero velocity, wide velocity variance.
pub fn initiate(measurement: &Measurement) -> KalmanState {
    let h = measurement[3];
    let (p, v) = (STD_WEIGHT_POSITION * h, STD_WEIGHT_VELOCITY * h);
    let std = [
        2.0 * p,
        2.0 * p,
        1e-2,
        2.0 * p,
        10.0 * v,
        10.0 * v,
        1e-5,
        10.0 * v,
    ];
    let mut mean = State::zeros();
    mean.fixed_rows_mut::<4>(0).copy_from(measurement);
    KalmanState {
        mean,
        covariance: diag_of_squares(std),
    }
}

/// One frame ahead: `x ← F x`, `P ← F P Fᵀ + Q(h)` with `F = [[I, I], [0, I]]`.
pub fn predict(state: &KalmanState) -> KalmanState {
    predict_steps(state, 1.0)
}

/// `dt` reference frames ahead: `F = [[I, dt·I], [0, I]]`, `P ← F P Fᵀ + dt · Q(h)`.
pub fn predict_steps(state: &KalmanState, dt: f64) -> KalmanState {
    let h = state.mean[3];
    let (p, v) = (STD_WEIGHT_POSITION * h, STD_WEIGHT_VELOCITY * h);
    let motion_cov = diag_of_squares([p, p, 1e-2, p, v, v, 1e-5, v]) * dt;
    let motion = motion_matrix(dt);
    KalmanState {
        mean: motion * state.mean,
        covariance: motion * state.covariance * motion.transpose() + motion_cov,
    }
}

fn motion_matrix(dt: f64) -> Covariance {
    let mut f = Covariance::identity();
    for i in 0..4 {
        f[(i, 4 + i)] = dt;
    }
    f
}

/// Corrects `state` with `measurement`. `None` when the innovation covariance is not
/// positive definite (a box of zero height): the caller keeps the predicted state.
pub fn update(state: &KalmanState, measurement: &Measurement) -> Option<KalmanState> {
    let h = state.mean[3];
    let p = STD_WEIGHT_POSITION * h;
    let measurement_cov = diag_of_squares([p, p, 1e-1, p]);
    // H selects the first four state components, so H P Hᵀ and P Hᵀ are blocks of P.
    let projected_mean: Measurement = state.mean.fixed_rows::<4>(0).into_owned();
    let projected_cov: SMatrix<f64, 4, 4> =
        state.covariance.fixed_view::<4, 4>(0, 0).into_owned() + measurement_cov;
    let cov_ht: SMatrix<f64, 8, 4> = state.covariance.fixed_view::<8, 4>(0, 0).into_owned();
    let chol = projected_cov.cholesky()?;
    // K = P Hᵀ S⁻¹, solved as S Kᵀ = H P (S is symmetric).
    let kalman_gain: SMatrix<f64, 8, 4> = chol.solve(&cov_ht.transpose()).transpose();
    let innovation = measurement - projected_mean;
    let mean = state.mean + kalman_gain * innovation;
    let covariance = state.covariance - kalman_gain * projected_cov * kalman_gain.transpose();
    if mean.iter().all(|v| v.is_finite()) {
        Some(KalmanState { mean, covariance })
    } else {
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 40×100 box centred at (100, 200), checked against hand-derived values: after
    /// `initiate` and one `predict` every cross-term between (cx, cy, a, h) is zero, so
    /// the gain on `cx` and `vcx` is scalar.
    #[test]
    fn matches_reference_filter_on_one_step() {
        let m = xyah_from_tlwh([80.0, 150.0, 40.0, 100.0]);
        let s0 = initiate(&m);
        assert!((s0.covariance[(0, 0)] - 100.0).abs() < 1e-12); // (2·100/20)²
        assert!((s0.covariance[(4, 4)] - (10.0 * 100.0 / 160.0f64).powi(2)).abs() < 1e-12);
        let s1 = predict(&s0);
        // P00 = (2p)² + (10v)² + p² with p = 5, v = 0.625.
        assert!((s1.covariance[(0, 0)] - (100.0 + 39.0625 + 25.0)).abs() < 1e-9);
        assert!((s1.covariance[(0, 4)] - 39.0625).abs() < 1e-9);
        let z = Measurement::new(104.0, 203.0, 0.41, 102.0);
        let s2 = update(&s1, &z).unwrap();
        // Scalar Kalman gain on cx: P00 / (P00 + p²) with the 4×4 block diagonal.
        let g = 164.0625 / (164.0625 + 25.0);
        assert!((s2.mean[0] - (100.0 + g * 4.0)).abs() < 1e-9);
        let gv = 39.0625 / (164.0625 + 25.0);
        assert!((s2.mean[4] - gv * 4.0).abs() < 1e-9);
        let back = tlwh_from_state(&s2.mean);
        assert!((back[2] - s2.mean[2] * s2.mean[3]).abs() < 1e-12);
    }

    /// `predict_steps(dt)` against an independent computation: the mean moves `dt`
    /// velocities, and the variance of `cx` grows by `dt²·Pvv + 2·dt·Pxv + dt·q`.
    #[test]
    fn multi_step_prediction_scales_motion_and_noise() {
        let mut s = initiate(&xyah_from_tlwh([80.0, 150.0, 40.0, 100.0]));
        s.mean[4] = 3.0; // vcx, px per reference frame
        s.covariance[(0, 4)] = 2.0;
        s.covariance[(4, 0)] = 2.0;
        assert_eq!(predict_steps(&s, 1.0), predict(&s));
        let dt = 6.0;
        let s6 = predict_steps(&s, dt);
        assert!((s6.mean[0] - (100.0 + dt * 3.0)).abs() < 1e-12);
        let (p00, p04, p44) = (s.covariance[(0, 0)], 2.0, s.covariance[(4, 4)]);
        let q = (100.0f64 / 20.0).powi(2);
        let want = p00 + 2.0 * dt * p04 + dt * dt * p44 + dt * q;
        assert!((s6.covariance[(0, 0)] - want).abs() < 1e-9);
        let qv = (100.0f64 / 160.0).powi(2);
        assert!((s6.covariance[(4, 4)] - (p44 + dt * qv)).abs() < 1e-12);
    }

    #[test]
    fn zero_height_update_is_refused() {
        let s = initiate(&Measurement::new(0.0, 0.0, 1.0, 0.0));
        assert!(update(&s, &Measurement::new(1.0, 1.0, 1.0, 0.0)).is_none());
    }
}
