//! Our ByteTrack against the ORIGINAL ByteTrack code (ifzhang/ByteTrack d1bf019,
//! `yolox/tracker/*.py` unmodified, run by `scripts/reference/bytetrack_original.py`
//! with its lap / cython_bbox imports replaced by exact scipy / continuous-IoU stand-ins).
//!
//! Fixture `host/tests/fixtures/bytetrack/`: `det.txt` = frames 1–200 of the default
//! world's train run (565 detections, pedestrians and cars), `original_tracks.txt` =
//! the original's output at 5 fps (track_thresh 0.5, match_thresh 0.8, buffer 30), made by
//!
//! ```text
//! git -C BYTETRACK archive HEAD yolox/tracker | tar -x -C SRC
//! python scripts/reference/bytetrack_original.py --src SRC --frame-rate 5 \
//!     host/tests/fixtures/bytetrack/det.txt host/tests/fixtures/bytetrack/original_tracks.txt
//! ```
//!
//! Both renumber ids 1, 2, … in order of first output, so the claim is strong: the same
//! rows, the same ids, boxes within 1e-5 px (the fixture's 6 decimals), the same scores.
use trackletmapper::recording::Detection;
use trackletmapper::track::bytetrack::{
    track, track_with_camera_motion, BoxOutput, ByteTrackConfig,
};

fn parse(text: &str) -> Vec<Detection> {
    text.lines()
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let f: Vec<f64> = l.split(',').map(|v| v.trim().parse().unwrap()).collect();
            Detection {
                frame: f[0] as u32,
                id: f[1] as i64,
                left: f[2],
                top: f[3],
                width: f[4],
                height: f[5],
                confidence: f[6],
                class: f[7] as i32,
                visibility: f[8],
            }
        })
        .collect()
}

fn fixture(name: &str) -> Vec<Detection> {
    let path = format!(
        "{}/tests/fixtures/bytetrack/{name}",
        env!("CARGO_MANIFEST_DIR")
    );
    parse(&std::fs::read_to_string(&path).unwrap())
}

#[test]
fn identical_to_the_original_bytetrack() {
    let dets = fixture("det.txt");
    let want = fixture("original_tracks.txt");
    let got = track(&dets, &ByteTrackConfig::for_frame_rate(5.0)).unwrap();
    assert_eq!(got.len(), want.len());
    let mut worst = 0.0f64;
    for (g, w) in got.iter().zip(&want) {
        assert_eq!(
            (g.frame, g.id, g.class),
            (w.frame, w.id, w.class),
            "{g:?} vs {w:?}"
        );
        assert!((g.confidence - w.confidence).abs() < 1e-9, "{g:?} vs {w:?}");
        for (a, b) in [
            (g.left, w.left),
            (g.top, w.top),
            (g.width, w.width),
            (g.height, w.height),
        ] {
            worst = worst.max((a - b).abs());
        }
    }
    assert!(worst < 1e-5, "largest box difference {worst} px");
    // Sanity: the fixture exercises both classes, re-found tracks and several ids.
    assert!(want.iter().any(|d| d.class == 3) && want.iter().any(|d| d.class == 1));
    assert!(want.iter().map(|d| d.id).max().unwrap() >= 20);
}

#[test]
fn detection_boxes_are_the_matched_detections() {
    let dets = fixture("det.txt");
    let cfg = ByteTrackConfig {
        box_output: BoxOutput::Detection,
        ..ByteTrackConfig::for_frame_rate(5.0)
    };
    let filtered = track(&dets, &ByteTrackConfig::for_frame_rate(5.0)).unwrap();
    let got = track(&dets, &cfg).unwrap();
    assert_eq!(
        got.len(),
        filtered.len(),
        "the box choice changes no association"
    );
    for (g, f) in got.iter().zip(&filtered) {
        assert_eq!((g.frame, g.id), (f.frame, f.id));
        let same = dets.iter().any(|d| {
            d.frame == g.frame
                && d.class == g.class
                && d.confidence == g.confidence
                && [d.left, d.top, d.width, d.height] == [g.left, g.top, g.width, g.height]
        });
        assert!(same, "{g:?} is no detection of its frame");
    }
}

/// The camera-motion entry point with identity homographies is the published path, so it
/// too equals the original code row for row.
#[test]
fn identity_camera_motion_is_the_original_bytetrack() {
    let dets = fixture("det.txt");
    let cfg = ByteTrackConfig::for_frame_rate(5.0);
    let last = dets.iter().map(|d| d.frame).max().unwrap() as usize;
    let ident = vec![nalgebra::Matrix3::identity(); last];
    let got = track_with_camera_motion(&dets, &cfg, &ident).unwrap();
    assert_eq!(got, track(&dets, &cfg).unwrap());
    assert_eq!(got.len(), fixture("original_tracks.txt").len());
}
