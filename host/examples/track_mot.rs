//! Runs our ByteTrack on a recording's `detections/det.txt` and writes MOT track rows.
//!
//! `cargo run -p trackletmapper --example track_mot -- REC OUT.txt [REPEATS] [OPTIONS]`
//!
//! Options:
//! * `--preset published|camera` — [`ByteTrackConfig::for_frame_rate`] (ByteTrack's MOT17
//!   values, the default) or [`ByteTrackConfig::for_camera`] (the annotate stage's).
//! * `--config JSON` — fields overriding the preset, e.g. `'{"match_thresh": 0.9}'`.
//! * `--cmc` — camera-motion compensation from the SLAM rotation between frames
//!   ([`track_with_camera_motion`]; sensor data only: calibration + `poses.txt`).
//!
//! The frame rate comes from the camera's `rate_hz` in `calibration.toml`. Prints the
//! tracker's frames/s (tracking only, file I/O and homographies excluded; the best of
//! REPEATS runs) so `scripts/bench-track.sh` can compare it with the Python reference.
use std::time::Instant;

use anyhow::{Context, Result};
use std::fmt::Write as _;

use trackletmapper::annotate::lidar::world_from_camera;
use trackletmapper::recording::Recording;
use trackletmapper::track::bytetrack::{
    camera_motion_homographies, track, track_with_camera_motion, ByteTrackConfig,
};

const USAGE: &str = "usage: track_mot REC OUT.txt [REPEATS] [--preset published|camera] \
                     [--config JSON] [--cmc]";

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (rec_dir, out) = match (args.first(), args.get(1)) {
        (Some(r), Some(o)) => (r, o),
        _ => anyhow::bail!(USAGE),
    };
    let mut rest = args[2..].iter();
    let mut repeats = 1usize;
    let mut preset = "published".to_string();
    let mut overrides: Option<String> = None;
    let mut cmc = false;
    while let Some(a) = rest.next() {
        match a.as_str() {
            "--preset" => preset = rest.next().context(USAGE)?.clone(),
            "--config" => overrides = Some(rest.next().context(USAGE)?.clone()),
            "--cmc" => cmc = true,
            n => repeats = n.parse::<usize>().context(USAGE)?.max(1),
        }
    }
    let rec = Recording::open(rec_dir)?;
    let dets = rec.detections()?;
    let rate = rec.calibration.camera.rate_hz;
    let base = match preset.as_str() {
        "published" => ByteTrackConfig::for_frame_rate(rate),
        "camera" => ByteTrackConfig::for_camera(rate),
        other => anyhow::bail!("preset {other:?}: expected published or camera"),
    };
    let cfg: ByteTrackConfig = match overrides {
        None => base,
        Some(json) => {
            // Merge the given fields over the preset's.
            let mut value = serde_json::to_value(&base)?;
            let given: serde_json::Value = serde_json::from_str(&json).context("--config")?;
            if let (Some(map), Some(given)) = (value.as_object_mut(), given.as_object()) {
                for (k, v) in given {
                    map.insert(k.clone(), v.clone());
                }
            }
            serde_json::from_value(value).context("--config")?
        }
    };
    let homographies = cmc.then(|| {
        let poses: Vec<_> = rec
            .camera_times
            .iter()
            .map(|&t| world_from_camera(&rec, t))
            .collect();
        camera_motion_homographies(&rec.calibration.camera, &poses)
    });
    let frames = dets.iter().map(|d| d.frame).max().unwrap_or(0);
    let mut best = f64::INFINITY;
    let mut tracks = Vec::new();
    for _ in 0..repeats {
        let t0 = Instant::now();
        tracks = match &homographies {
            Some(h) => track_with_camera_motion(&dets, &cfg, h),
            None => track(&dets, &cfg),
        }
        .with_context(|| format!("{rec_dir}: detections/det.txt"))?;
        best = best.min(t0.elapsed().as_secs_f64());
    }
    // MOT rows with 4 decimals (det.txt's 2 would hide sub-pixel differences).
    let mut text = String::new();
    for d in &tracks {
        writeln!(
            text,
            "{},{},{:.4},{:.4},{:.4},{:.4},{:.4},{},-1",
            d.frame, d.id, d.left, d.top, d.width, d.height, d.confidence, d.class
        )?;
    }
    trackletmapper::fsutil::write_bytes_atomic(out.as_ref(), text.as_bytes())?;
    let ids: std::collections::BTreeSet<i64> = tracks.iter().map(|d| d.id).collect();
    println!(
        "ours: {} detections, {frames} frames, {} rows, {} ids, {:.3} ms, {:.0} frames/s",
        dets.len(),
        tracks.len(),
        ids.len(),
        best * 1e3,
        frames as f64 / best
    );
    Ok(())
}
