//! Costmap smoothing against `scipy.ndimage.gaussian_filter` (mode "reflect", the given
//! truncate), fixture from `scripts/reference/gaussian_scipy.py`.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use trackletmapper_core::costmap::{filter_in_place, smooth_in_place, GaussianKernel};

#[derive(serde::Deserialize)]
struct Case {
    width: usize,
    height: usize,
    sigma: f32,
    truncate: f32,
    mode: String,
    input: Vec<u8>,
    scipy: Vec<f64>,
}

#[derive(serde::Deserialize)]
struct Doc {
    cases: Vec<Case>,
}

fn cases() -> Vec<Case> {
    let text = include_str!("fixtures/gaussian_scipy.json");
    let doc: Doc = serde_json::from_str(text).unwrap();
    assert!(doc.cases.len() >= 8);
    doc.cases
}

#[test]
fn blur_matches_scipy_within_one_cost_unit() {
    let mut worst = 0.0f64;
    for case in cases() {
        assert_eq!(case.mode, "reflect");
        let kernel = GaussianKernel::new(case.sigma, case.truncate).unwrap();
        let mut cells = case.input.clone();
        let mut ring = vec![0u16; (2 * kernel.radius() + 1) * case.width];
        let mut acc = vec![0u32; case.width];
        filter_in_place(
            &mut cells,
            case.width,
            case.height,
            &kernel,
            &mut ring,
            &mut acc,
            false,
        )
        .unwrap();
        for (i, (&ours, &reference)) in cells.iter().zip(case.scipy.iter()).enumerate() {
            let err = (f64::from(ours) - reference).abs();
            worst = worst.max(err);
            assert!(
                err <= 1.0,
                "{}x{} sigma {} cell {i}: ours {ours}, scipy {reference}",
                case.width,
                case.height,
                case.sigma
            );
            // Stronger: the integer pipeline rounds to nearest within its 0.05 budget.
            assert!(err <= 0.55, "cell {i}: ours {ours}, scipy {reference}");
        }
    }
    println!("max |ours - scipy| = {worst:.4} cost units");
}

#[test]
fn smoothing_is_blur_then_restore_lethal_then_clamp() {
    for case in cases() {
        let kernel = GaussianKernel::new(case.sigma, case.truncate).unwrap();
        let mut ring = vec![0u16; (2 * kernel.radius() + 1) * case.width];
        let mut acc = vec![0u32; case.width];
        let mut blurred = case.input.clone();
        filter_in_place(
            &mut blurred,
            case.width,
            case.height,
            &kernel,
            &mut ring,
            &mut acc,
            false,
        )
        .unwrap();
        let mut smoothed = case.input.clone();
        smooth_in_place(
            &mut smoothed,
            case.width,
            case.height,
            &kernel,
            &mut ring,
            &mut acc,
        )
        .unwrap();
        for i in 0..smoothed.len() {
            let raw = case.input[i];
            let expect = if raw >= 253 { raw } else { blurred[i].min(252) };
            assert_eq!(smoothed[i], expect);
            let reference = case.scipy[i];
            if raw < 253 {
                assert!((f64::from(smoothed[i]) - reference.min(252.0)).abs() <= 1.0);
            }
        }
    }
}
