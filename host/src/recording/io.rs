//! Binary and image files of a recording: timestamps, PNGs, depth PNGs, LiDAR `.bin`s.

use std::fmt::Write as _;
use std::path::Path;

use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{GrayImage, ImageBuffer, Luma, RgbImage};

use super::{parse_f64, RecordingError, Result};
use crate::fsutil::write_atomic;

/// One LiDAR return in the LiDAR frame; intensity in [0, 1] (KITTI convention).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LidarPoint {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub intensity: f32,
}

/// Reads `timestamps.txt`: one finite f64 per line (`#` comments), strictly increasing.
pub fn read_timestamps(path: &Path) -> Result<Vec<f64>> {
    let text = super::read_text(path)?;
    parse_timestamps(path, &text)
}

pub fn parse_timestamps(path: &Path, text: &str) -> Result<Vec<f64>> {
    let mut out: Vec<f64> = Vec::new();
    for (lineno, line) in super::data_lines(text) {
        let t = parse_f64(path, lineno, 1, "timestamp", line)?;
        if let Some(&prev) = out.last() {
            if !(t > prev) {
                return Err(RecordingError::format(
                    path,
                    format!("line {lineno}"),
                    format!("a timestamp greater than the previous one ({prev})"),
                    line.to_string(),
                ));
            }
        }
        out.push(t);
    }
    Ok(out)
}

pub fn write_timestamps(path: &Path, times: &[f64]) -> Result<()> {
    let mut s = String::with_capacity(times.len() * 16);
    for t in times {
        let _ = writeln!(s, "{t:.6}");
    }
    crate::fsutil::write_bytes_atomic(path, s.as_bytes())?;
    Ok(())
}

fn check_size(path: &Path, w: u32, h: u32, width: u32, height: u32) -> Result<()> {
    if (w, h) != (width, height) {
        return Err(RecordingError::format(
            path,
            "image size",
            format!("{width}x{height} (calibration)"),
            format!("{w}x{h}"),
        ));
    }
    Ok(())
}

/// Decodes the PNG at `path`, checks it is `width×height`, and hands the image to `pick`,
/// which returns its pixels if the colour type is the one the caller reads; otherwise the
/// error names `expected` and the colour type found.
fn read_png<T>(
    path: &Path,
    width: u32,
    height: u32,
    expected: &str,
    pick: impl FnOnce(image::DynamicImage) -> std::result::Result<T, image::DynamicImage>,
) -> Result<T> {
    let bytes = std::fs::read(path).map_err(|e| RecordingError::io(path, e))?;
    let img =
        image::load_from_memory_with_format(&bytes, image::ImageFormat::Png).map_err(|e| {
            RecordingError::format(path, "PNG data", "a valid PNG image", e.to_string())
        })?;
    check_size(path, img.width(), img.height(), width, height)?;
    pick(img).map_err(|other| {
        RecordingError::format(
            path,
            "PNG colour type",
            expected,
            format!("{:?}", other.color()),
        )
    })
}

pub fn read_rgb(path: &Path, width: u32, height: u32) -> Result<RgbImage> {
    read_png(path, width, height, "8-bit RGB", |img| match img {
        image::DynamicImage::ImageRgb8(i) => Ok(i),
        other => Err(other),
    })
}

pub fn read_gray8(path: &Path, width: u32, height: u32) -> Result<GrayImage> {
    read_png(
        path,
        width,
        height,
        "8-bit grayscale (train ids)",
        |img| match img {
            image::DynamicImage::ImageLuma8(i) => Ok(i),
            other => Err(other),
        },
    )
}

/// Depth PNG: 16-bit grayscale, millimetres, 0 = no depth. Returns metres.
pub fn read_depth_png(path: &Path, width: u32, height: u32) -> Result<Vec<f32>> {
    read_png(
        path,
        width,
        height,
        "16-bit grayscale (depth in mm)",
        |img| match img {
            image::DynamicImage::ImageLuma16(i) => Ok(i
                .as_raw()
                .iter()
                .map(|&mm| mm as f32 / super::DEPTH_SCALE_MM)
                .collect()),
            other => Err(other),
        },
    )
}

fn encoder<W: std::io::Write>(w: W) -> PngEncoder<W> {
    PngEncoder::new_with_quality(w, CompressionType::Fast, FilterType::Adaptive)
}

fn io_err(e: image::ImageError) -> std::io::Error {
    std::io::Error::other(e.to_string())
}

/// Writes `img` as a PNG atomically, with the one encoder set-up every PNG we write uses.
fn write_png_image<P, C>(path: &Path, img: &ImageBuffer<P, C>) -> Result<()>
where
    P: image::PixelWithColorType,
    [P::Subpixel]: image::EncodableLayout,
    C: std::ops::Deref<Target = [P::Subpixel]>,
{
    write_atomic(path, |w| img.write_with_encoder(encoder(w)).map_err(io_err))?;
    Ok(())
}

pub fn write_png_rgb(path: &Path, img: &RgbImage) -> Result<()> {
    write_png_image(path, img)
}

pub fn write_png_gray8(path: &Path, img: &GrayImage) -> Result<()> {
    write_png_image(path, img)
}

/// Writes depth in metres as 16-bit millimetres (rounded; 0 for none, NaN, ≤ 0 or > 65.535 m).
pub fn write_depth_png(path: &Path, width: u32, height: u32, depth_m: &[f32]) -> Result<()> {
    let mm: Vec<u16> = depth_m
        .iter()
        .map(|&d| {
            let v = (d * super::DEPTH_SCALE_MM).round();
            if v.is_finite() && (1.0..=65535.0).contains(&v) {
                v as u16
            } else {
                0
            }
        })
        .collect();
    let img: ImageBuffer<Luma<u16>, Vec<u16>> = ImageBuffer::from_raw(width, height, mm)
        .ok_or_else(|| {
            RecordingError::format(
                path,
                "depth buffer",
                format!("{} values", width as usize * height as usize),
                format!("{}", depth_m.len()),
            )
        })?;
    write_png_image(path, &img)
}

/// Reads a KITTI-style scan: little-endian float32 quadruples x, y, z, intensity.
pub fn read_lidar_bin(path: &Path) -> Result<Vec<LidarPoint>> {
    let bytes = std::fs::read(path).map_err(|e| RecordingError::io(path, e))?;
    parse_lidar_bin(path, &bytes)
}

pub fn parse_lidar_bin(path: &Path, bytes: &[u8]) -> Result<Vec<LidarPoint>> {
    if !bytes.len().is_multiple_of(16) {
        return Err(RecordingError::format(
            path,
            format!("byte {}", bytes.len() - bytes.len() % 16),
            "a whole number of 16-byte points (float32 x, y, z, intensity)",
            format!("{} bytes ({} left over)", bytes.len(), bytes.len() % 16),
        ));
    }
    let mut out = Vec::with_capacity(bytes.len() / 16);
    for (i, chunk) in bytes.chunks_exact(16).enumerate() {
        let f = |k: usize| -> f32 {
            let mut b = [0u8; 4];
            if let Some(s) = chunk.get(k * 4..k * 4 + 4) {
                b.copy_from_slice(s);
            }
            f32::from_le_bytes(b)
        };
        let p = LidarPoint {
            x: f(0),
            y: f(1),
            z: f(2),
            intensity: f(3),
        };
        if !(p.x.is_finite() && p.y.is_finite() && p.z.is_finite() && p.intensity.is_finite()) {
            return Err(RecordingError::format(
                path,
                format!("point {i} (byte {})", i * 16),
                "finite float32 values",
                format!("{p:?}"),
            ));
        }
        out.push(p);
    }
    Ok(out)
}

pub fn lidar_bin_bytes(points: &[LidarPoint]) -> Vec<u8> {
    let mut bytes = Vec::with_capacity(points.len() * 16);
    for p in points {
        for v in [p.x, p.y, p.z, p.intensity] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    bytes
}

pub fn write_lidar_bin(path: &Path, points: &[LidarPoint]) -> Result<()> {
    crate::fsutil::write_bytes_atomic(path, &lidar_bin_bytes(points))?;
    Ok(())
}
