//! Runs our ByteTrack on a recording's `detections/det.txt` and writes MOT track rows.
//!
//! `cargo run -p trackletmapper --example track_mot -- REC OUT.txt [REPEATS] [filtered|detection]`
//!
//! The last argument picks [`BoxOutput`] (default `filtered`, the reference's).
//!
//! The frame rate comes from the camera's `rate_hz` in `calibration.toml`. Prints the
//! tracker's frames/s (tracking only, file I/O excluded; the best of REPEATS runs) so
//! `scripts/bench-track.sh` can compare it with the Python reference.
use std::time::Instant;

use anyhow::{Context, Result};
use std::fmt::Write as _;

use trackletmapper::recording::Recording;
use trackletmapper::track::bytetrack::{track, BoxOutput, ByteTrackConfig};

fn main() -> Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let (rec_dir, out) = match (args.get(1), args.get(2)) {
        (Some(r), Some(o)) => (r, o),
        _ => anyhow::bail!("usage: track_mot REC OUT.txt [REPEATS] [filtered|detection]"),
    };
    let repeats: usize = args
        .get(3)
        .map(|s| s.parse())
        .transpose()?
        .unwrap_or(1)
        .max(1);
    let rec = Recording::open(rec_dir)?;
    let dets = rec.detections()?;
    let box_output = match args.get(4).map(String::as_str) {
        None | Some("filtered") => BoxOutput::Filtered,
        Some("detection") => BoxOutput::Detection,
        Some(other) => anyhow::bail!("box output {other:?}: expected filtered or detection"),
    };
    let cfg = ByteTrackConfig {
        box_output,
        ..ByteTrackConfig::for_frame_rate(rec.calibration.camera.rate_hz)
    };
    let frames = dets.iter().map(|d| d.frame).max().unwrap_or(0);
    let mut best = f64::INFINITY;
    let mut tracks = Vec::new();
    for _ in 0..repeats {
        let t0 = Instant::now();
        tracks = track(&dets, &cfg).with_context(|| format!("{rec_dir}: detections/det.txt"))?;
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
