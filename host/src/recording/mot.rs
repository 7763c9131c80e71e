//! MOTChallenge text files: detections (`det.txt`) and ground-truth tracks (`gt.txt`).
//!
//! One box per line, comma-separated:
//! `frame, id, bb_left, bb_top, bb_width, bb_height, conf, class, visibility`.
//! `frame` is the 1-based camera frame index (frame 1 is `camera/images/000000.png`),
//! `id` is −1 for detections and the track id in ground truth, `conf` is the detector
//! score (ground truth: 1 = consider, 0 = ignore), the 8th column carries the class id as
//! MOT17/MOT20 ground truth does (1 pedestrian, 3 car), the 9th the visible fraction.
//! Readers accept 8 to 10 columns (a 10th, as in MOT `det.txt`'s x/y/z, is ignored).

use std::fmt::Write as _;
use std::path::Path;

use super::{parse_f64, parse_field, RecordingError, Result};

/// Class ids in the 8th column (MOT17 ground-truth numbering).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum MotClass {
    Pedestrian = 1,
    Car = 3,
}

impl MotClass {
    pub fn id(self) -> i32 {
        self as i32
    }
    pub fn from_id(id: i32) -> Option<MotClass> {
        match id {
            1 => Some(MotClass::Pedestrian),
            3 => Some(MotClass::Car),
            _ => None,
        }
    }
}

/// One box of a MOT file.
#[derive(Clone, Debug, PartialEq)]
pub struct Detection {
    /// 1-based camera frame index.
    pub frame: u32,
    /// Track id (−1 for detections).
    pub id: i64,
    pub left: f64,
    pub top: f64,
    pub width: f64,
    pub height: f64,
    pub confidence: f64,
    pub class: i32,
    pub visibility: f64,
}

pub fn to_text(dets: &[Detection]) -> String {
    let mut s = String::with_capacity(dets.len() * 48);
    for d in dets {
        let _ = writeln!(
            s,
            "{},{},{:.2},{:.2},{:.2},{:.2},{:.4},{},{:.3}",
            d.frame, d.id, d.left, d.top, d.width, d.height, d.confidence, d.class, d.visibility
        );
    }
    s
}

pub fn write_mot(path: &Path, dets: &[Detection]) -> Result<()> {
    crate::fsutil::write_bytes_atomic(path, to_text(dets).as_bytes())?;
    Ok(())
}

pub fn read_mot(path: &Path) -> Result<Vec<Detection>> {
    let text = super::read_text(path)?;
    parse_mot(path, &text)
}

pub fn parse_mot(path: &Path, text: &str) -> Result<Vec<Detection>> {
    let mut out = Vec::new();
    for (lineno, line) in super::data_lines(text) {
        let f: Vec<&str> = line.split(',').collect();
        if !(8..=10).contains(&f.len()) {
            return Err(RecordingError::format(
                path,
                format!("line {lineno}"),
                "8 to 10 comma-separated columns: frame,id,bb_left,bb_top,bb_width,bb_height,conf,class[,visibility[,z]]",
                format!("{} columns", f.len()),
            ));
        }
        let get = |k: usize| f.get(k).copied().unwrap_or("");
        let frame: u32 = parse_field(path, lineno, 1, "frame", get(0))?;
        if frame == 0 {
            return Err(RecordingError::format(
                path,
                format!("line {lineno}, column 1 (frame)"),
                "a 1-based frame number",
                "0",
            ));
        }
        let id: i64 = parse_field(path, lineno, 2, "id", get(1))?;
        let left = parse_f64(path, lineno, 3, "bb_left", get(2))?;
        let top = parse_f64(path, lineno, 4, "bb_top", get(3))?;
        let width = parse_f64(path, lineno, 5, "bb_width", get(4))?;
        let height = parse_f64(path, lineno, 6, "bb_height", get(5))?;
        for (col, name, v) in [(5, "bb_width", width), (6, "bb_height", height)] {
            if v < 0.0 {
                return Err(RecordingError::format(
                    path,
                    format!("line {lineno}, column {col} ({name})"),
                    "a non-negative size",
                    format!("{v}"),
                ));
            }
        }
        let confidence = parse_f64(path, lineno, 7, "conf", get(6))?;
        let class: i32 = parse_field(path, lineno, 8, "class", get(7))?;
        let visibility = if f.len() >= 9 {
            parse_f64(path, lineno, 9, "visibility", get(8))?
        } else {
            1.0
        };
        out.push(Detection {
            frame,
            id,
            left,
            top,
            width,
            height,
            confidence,
            class,
            visibility,
        });
    }
    Ok(out)
}
