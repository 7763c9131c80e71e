//! # KITTI readers
//!
//! * [`raw`] — KITTI raw drives (`YYYY_MM_DD/` with `calib_cam_to_cam.txt`,
//!   `calib_velo_to_cam.txt`, `calib_imu_to_velo.txt`, and a `*_drive_NNNN_sync/` folder
//!   with `oxts/`, `velodyne_points/`, `image_02/`). OXTS GPS/IMU packets become
//!   `world_from_base` poses exactly as the KITTI devkit's `convertOxtsToPose.m` does:
//!   Mercator projection with scale `cos(lat₀)` of the first packet, rotation
//!   `Rz(yaw)·Ry(pitch)·Rx(roll)`, then re-centred at the first frame — in f64, so the
//!   f32 core never sees georeferenced magnitudes. The base frame is the IMU frame
//!   (x forward, y left, z up, as REP-103).
//! * [`tracking`] — the KITTI tracking benchmark layout (`label_02/SSSS.txt`,
//!   `calib/SSSS.txt`), labels grouped into tracklets.
//!
//! Every parse error names the file, the line and the field.
//!
//! Owns: parsing KITTI's files. Must not: write recordings (that is
//! `crate::import::kitti`).

#![allow(clippy::neg_cmp_op_on_partial_ord)]

pub mod raw;
pub mod tracking;

use std::path::{Path, PathBuf};

use crate::recording::RecordingError;

pub type Result<T> = std::result::Result<T, RecordingError>;

/// Reads a KITTI `key: v1 v2 …` calibration file into (key, values) pairs. Keys may or may
/// not end in a colon (the tracking benchmark writes `R_rect` and `Tr_velo_cam` without).
/// Lines whose values are not numbers (`calib_time: 09-Jan-2012 13:57:47`) keep an empty
/// value list.
pub fn read_key_values(path: &Path) -> Result<Vec<(String, Vec<f64>, usize)>> {
    let text = crate::recording::read_text(path)?;
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let (key, rest) = match line.split_once(char::is_whitespace) {
            Some((k, r)) => (k, r),
            None => (line, ""),
        };
        let key = key.trim_end_matches(':').to_string();
        let parsed: std::result::Result<Vec<f64>, _> =
            rest.split_whitespace().map(str::parse::<f64>).collect();
        out.push((key, parsed.unwrap_or_default(), n + 1));
    }
    Ok(out)
}

/// The values of `key`, checked to have `n` entries.
pub fn values(
    path: &Path,
    kv: &[(String, Vec<f64>, usize)],
    key: &str,
    n: usize,
) -> Result<Vec<f64>> {
    let Some((_, v, line)) = kv.iter().find(|(k, _, _)| k == key) else {
        return Err(RecordingError::Format {
            path: path.to_path_buf(),
            location: format!("field {key}"),
            expected: format!("a line `{key}: ` with {n} numbers"),
            found: "no such line".into(),
        });
    };
    if v.len() != n || v.iter().any(|x| !x.is_finite()) {
        let found = if v.is_empty() {
            "no numbers (or a value that is not a number)".to_string()
        } else if v.len() != n {
            format!("{} numbers", v.len())
        } else {
            format!("{v:?}")
        };
        return Err(RecordingError::Format {
            path: path.to_path_buf(),
            location: format!("line {line} ({key})"),
            expected: format!("{n} finite numbers"),
            found,
        });
    }
    Ok(v.clone())
}

/// Parses a KITTI timestamp `YYYY-MM-DD HH:MM:SS.fffffffff` into seconds since the Unix
/// epoch (UTC, f64).
pub fn parse_timestamp(path: &Path, line: usize, text: &str) -> Result<f64> {
    let bad = || RecordingError::Format {
        path: path.to_path_buf(),
        location: format!("line {line}"),
        expected: "a timestamp YYYY-MM-DD HH:MM:SS.fffffffff".into(),
        found: format!("{text:?}"),
    };
    let (date, time) = text.trim().split_once(' ').ok_or_else(bad)?;
    let d: Vec<i64> = date
        .split('-')
        .map(|s| s.parse::<i64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| bad())?;
    let (hms, frac) = time.split_once('.').unwrap_or((time, "0"));
    let t: Vec<i64> = hms
        .split(':')
        .map(|s| s.parse::<i64>())
        .collect::<std::result::Result<_, _>>()
        .map_err(|_| bad())?;
    let ([y, m, dd], [hh, mm, ss]) = (
        <[i64; 3]>::try_from(d).map_err(|_| bad())?,
        <[i64; 3]>::try_from(t).map_err(|_| bad())?,
    );
    if !(1..=12).contains(&m)
        || !(1..=31).contains(&dd)
        || !(0..24).contains(&hh)
        || !(0..60).contains(&mm)
        || !(0..61).contains(&ss)
        || !frac.chars().all(|c| c.is_ascii_digit())
    {
        return Err(bad());
    }
    let frac_s: f64 = format!("0.{frac}").parse().map_err(|_| bad())?;
    // Days from the civil date (Howard Hinnant's algorithm).
    let (yy, mm2) = if m <= 2 { (y - 1, m + 9) } else { (y, m - 3) };
    let era = yy.div_euclid(400);
    let yoe = yy - era * 400;
    let doy = (153 * mm2 + 2) / 5 + dd - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    let days = era * 146_097 + doe - 719_468;
    Ok((days * 86_400 + hh * 3600 + mm * 60 + ss) as f64 + frac_s)
}

/// Reads a `timestamps.txt` of KITTI timestamps.
pub fn read_timestamps(path: &Path) -> Result<Vec<f64>> {
    let text = crate::recording::read_text(path)?;
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(n, l)| parse_timestamp(path, n + 1, l))
        .collect()
}

pub(crate) fn join(a: &Path, b: &str) -> PathBuf {
    a.join(b)
}

#[cfg(test)]
mod tests;
