//! Target `detect`: the detector's output decoding (`detect::decode_nms`) on tensors of any
//! shape and any values (NaN, ±inf, huge), as a foreign or broken model may return.
//!
//! Properties: no panic; at most `max_det` boxes, highest score first, every score finite
//! and above the threshold, every box finite; no two kept boxes of one class overlap by
//! more than the IoU threshold; every box's anchor exists.

use arbitrary::Unstructured;
use trackletmapper::detect::{decode_nms, iou, ClassMap, PostprocessOptions};

pub fn check(data: &[u8]) {
    let mut u = Unstructured::new(data);
    let (Ok(classes), Ok(anchors), Ok(score), Ok(iou_t), Ok(max_det)) = (
        u.int_in_range(0usize..=6),
        u.int_in_range(0usize..=40),
        u.arbitrary::<f32>(),
        u.arbitrary::<f32>(),
        u.int_in_range(0usize..=50),
    ) else {
        return;
    };
    // The output may be shorter or longer than (4 + classes) × anchors.
    let output: Vec<f32> = std::iter::from_fn(|| u.arbitrary::<f32>().ok())
        .take(2000)
        .collect();
    let opts = PostprocessOptions {
        score_threshold: f64::from(score),
        iou_threshold: f64::from(iou_t),
        max_det,
        class_map: ClassMap::coco(),
    };
    let boxes = decode_nms(&output, classes, anchors, &opts);
    assert!(boxes.len() <= max_det);
    for b in &boxes {
        assert!(b.anchor < anchors && b.model_class < classes.max(1));
        assert!(
            b.score.is_finite() && b.score > opts.score_threshold,
            "{b:?}"
        );
        assert!(b.xyxy.iter().all(|v| v.is_finite()), "{b:?}");
    }
    assert!(boxes.windows(2).all(|w| w[0].score >= w[1].score));
    for (i, a) in boxes.iter().enumerate() {
        for b in &boxes[i + 1..] {
            if a.model_class == b.model_class && opts.iou_threshold.is_finite() {
                assert!(iou(&a.xyxy, &b.xyxy) <= opts.iou_threshold, "{a:?} {b:?}");
            }
        }
    }
}
