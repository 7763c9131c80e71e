//! Hand-written decoding of the message types a robot bag needs, in both serialisations
//! a bag may hold:
//!
//! * **CDR** (XCDR1, as ROS 2's rmw writes it): a 4-byte encapsulation header (`00 01`
//!   little-, `00 00` big-endian), then primitives aligned to their size relative to the
//!   byte after that header; strings are a u32 length (with the NUL) and bytes.
//! * **ROS 1** serialisation: little-endian, packed (no alignment, no header); strings are
//!   a u32 length and bytes without a NUL; `std_msgs/Header` starts with a `uint32 seq`
//!   and times are two u32 (sec, nsec).
//!
//! Both share sequences as a u32 count, and the message layouts below are the same field
//! order in ROS 1 and ROS 2 (CameraInfo's `D`/`K` are ROS 2's `d`/`k`). Every read names
//! the field it reads, so a truncated or foreign message fails with
//! "field fields\[1\].offset: needs 4 bytes at offset 96, message has 98".

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

use crate::recording::LidarPoint;

/// A decoding failure: the field and what went wrong.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodeError {
    pub field: String,
    pub reason: String,
}

impl std::fmt::Display for DecodeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "field {}: {}", self.field, self.reason)
    }
}

pub type Result<T> = std::result::Result<T, DecodeError>;

fn err(field: &str, reason: impl Into<String>) -> DecodeError {
    DecodeError {
        field: field.to_string(),
        reason: reason.into(),
    }
}

/// How a topic's messages are serialised.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Serialization {
    Cdr,
    Ros1,
}

impl Serialization {
    /// From a bag's encoding name (`cdr` in rosbag2 and MCAP, `ros1` in MCAP and ROS 1 bags).
    pub fn from_name(name: &str) -> Option<Serialization> {
        match name {
            "cdr" => Some(Serialization::Cdr),
            "ros1" => Some(Serialization::Ros1),
            _ => None,
        }
    }
}

/// A cursor over one message body.
pub struct MessageReader<'a> {
    body: &'a [u8],
    pos: usize,
    little_endian: bool,
    /// CDR aligns primitives to their size and has a 4-byte header before `body`; ROS 1
    /// packs them and has none.
    serialization: Serialization,
}

impl<'a> MessageReader<'a> {
    pub fn new(data: &'a [u8], serialization: Serialization) -> Result<MessageReader<'a>> {
        match serialization {
            Serialization::Cdr => MessageReader::cdr(data),
            Serialization::Ros1 => Ok(MessageReader {
                body: data,
                pos: 0,
                little_endian: true,
                serialization,
            }),
        }
    }

    fn cdr(data: &'a [u8]) -> Result<MessageReader<'a>> {
        let (little_endian, body) = match data {
            [0, 1, _, _, body @ ..] => (true, body),
            [0, 0, _, _, body @ ..] => (false, body),
            [a, b, _, _, ..] => {
                return Err(err(
                    "(encapsulation)",
                    format!("expected plain CDR (00 00 or 00 01), found {a:02x} {b:02x}"),
                ))
            }
            _ => {
                return Err(err(
                    "(encapsulation)",
                    format!(
                        "expected a 4-byte CDR header, message has {} bytes",
                        data.len()
                    ),
                ))
            }
        };
        Ok(MessageReader {
            body,
            pos: 0,
            little_endian,
            serialization: Serialization::Cdr,
        })
    }

    pub fn serialization(&self) -> Serialization {
        self.serialization
    }

    /// Offset of `body` in the message, for error messages (the CDR header's 4 bytes).
    fn header_len(&self) -> usize {
        match self.serialization {
            Serialization::Cdr => 4,
            Serialization::Ros1 => 0,
        }
    }

    fn take<const N: usize>(&mut self, field: &str) -> Result<[u8; N]> {
        if self.serialization == Serialization::Cdr {
            self.pos = self.pos.div_ceil(N) * N;
        }
        let bytes = self.body.get(self.pos..self.pos + N).ok_or_else(|| {
            err(
                field,
                format!(
                    "needs {N} bytes at offset {}, message has {}",
                    self.pos + self.header_len(),
                    self.body.len() + self.header_len()
                ),
            )
        })?;
        let mut out = [0u8; N];
        out.copy_from_slice(bytes);
        if !self.little_endian {
            out.reverse();
        }
        self.pos += N;
        Ok(out)
    }

    pub fn u8(&mut self, field: &str) -> Result<u8> {
        Ok(self.take::<1>(field)?[0])
    }
    pub fn bool(&mut self, field: &str) -> Result<bool> {
        Ok(self.u8(field)? != 0)
    }
    pub fn u32(&mut self, field: &str) -> Result<u32> {
        Ok(u32::from_le_bytes(self.take::<4>(field)?))
    }
    pub fn i32(&mut self, field: &str) -> Result<i32> {
        Ok(i32::from_le_bytes(self.take::<4>(field)?))
    }
    pub fn f32(&mut self, field: &str) -> Result<f32> {
        Ok(f32::from_le_bytes(self.take::<4>(field)?))
    }
    pub fn f64(&mut self, field: &str) -> Result<f64> {
        Ok(f64::from_le_bytes(self.take::<8>(field)?))
    }

    /// A `uint8[]` (or a string's bytes): u32 count, then the bytes, unaligned.
    pub fn bytes(&mut self, field: &str) -> Result<&'a [u8]> {
        let n = self.u32(field)? as usize;
        let out = self.body.get(self.pos..self.pos + n).ok_or_else(|| {
            err(
                field,
                format!(
                    "declares {n} bytes at offset {}, message has {} left",
                    self.pos + self.header_len(),
                    self.body.len().saturating_sub(self.pos)
                ),
            )
        })?;
        self.pos += n;
        Ok(out)
    }

    pub fn string(&mut self, field: &str) -> Result<String> {
        let raw = self.bytes(field)?;
        let raw = raw.strip_suffix(&[0]).unwrap_or(raw);
        String::from_utf8(raw.to_vec()).map_err(|_| err(field, "expected UTF-8 text"))
    }

    pub fn f64_array<const N: usize>(&mut self, field: &str) -> Result<[f64; N]> {
        let mut out = [0.0; N];
        for (i, v) in out.iter_mut().enumerate() {
            *v = self.f64(&format!("{field}[{i}]"))?;
        }
        Ok(out)
    }

    pub fn f64_seq(&mut self, field: &str) -> Result<Vec<f64>> {
        let n = self.u32(field)? as usize;
        if n > self.body.len() {
            return Err(err(
                field,
                format!("declares {n} values, message is shorter"),
            ));
        }
        (0..n).map(|i| self.f64(&format!("{field}[{i}]"))).collect()
    }

    /// A sequence count, checked against the bytes left (each element ≥ `min_size` bytes).
    pub fn count(&mut self, field: &str, min_size: usize) -> Result<usize> {
        let n = self.u32(field)? as usize;
        if n.saturating_mul(min_size) > self.body.len().saturating_sub(self.pos) {
            return Err(err(
                field,
                format!("declares {n} elements, message is shorter"),
            ));
        }
        Ok(n)
    }
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, PartialEq)]
pub struct Header {
    /// Nanoseconds since the epoch: integer, so that differences of stamps are exact.
    pub stamp_ns: i64,
    pub frame_id: String,
}

pub fn header(c: &mut MessageReader, field: &str) -> Result<Header> {
    let stamp_ns = match c.serialization() {
        Serialization::Cdr => {
            let sec = c.i32(&format!("{field}.stamp.sec"))?;
            let nanosec = c.u32(&format!("{field}.stamp.nanosec"))?;
            i64::from(sec) * 1_000_000_000 + i64::from(nanosec)
        }
        Serialization::Ros1 => {
            c.u32(&format!("{field}.seq"))?;
            let sec = c.u32(&format!("{field}.stamp.secs"))?;
            let nsec = c.u32(&format!("{field}.stamp.nsecs"))?;
            i64::from(sec) * 1_000_000_000 + i64::from(nsec)
        }
    };
    let frame_id = c.string(&format!("{field}.frame_id"))?;
    Ok(Header { stamp_ns, frame_id })
}

/// `geometry_msgs/Point`/`Vector3` then `Quaternion` (x, y, z, w), as an isometry.
pub fn pose(c: &mut MessageReader, field: &str) -> Result<Isometry3<f64>> {
    let t = c.f64_array::<3>(&format!("{field}.position"))?;
    let [x, y, z, w] = c.f64_array::<4>(&format!("{field}.orientation"))?;
    let norm = (x * x + y * y + z * z + w * w).sqrt();
    if !(norm.is_finite() && (norm - 1.0).abs() < 1e-3) || t.iter().any(|v| !v.is_finite()) {
        return Err(err(
            field,
            format!("expected a finite position and a unit quaternion, found {t:?}, [{x}, {y}, {z}, {w}]"),
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z)),
    ))
}

/// `sensor_msgs/Image`.
pub struct Image<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub encoding: String,
    pub step: u32,
    pub data: &'a [u8],
}

// The decoders below read the fields in message order as struct fields, which Rust
// evaluates in the order written.
pub fn image<'a>(c: &mut MessageReader<'a>) -> Result<Image<'a>> {
    Ok(Image {
        header: header(c, "header")?,
        height: c.u32("height")?,
        width: c.u32("width")?,
        encoding: c.string("encoding")?,
        step: {
            // `is_bigendian` comes first; 8-bit encodings do not depend on it.
            c.u8("is_bigendian")?;
            c.u32("step")?
        },
        data: c.bytes("data")?,
    })
}

/// `sensor_msgs/CompressedImage`.
pub struct CompressedImage<'a> {
    pub header: Header,
    pub format: String,
    pub data: &'a [u8],
}

pub fn compressed_image<'a>(c: &mut MessageReader<'a>) -> Result<CompressedImage<'a>> {
    Ok(CompressedImage {
        header: header(c, "header")?,
        format: c.string("format")?,
        data: c.bytes("data")?,
    })
}

/// `sensor_msgs/CameraInfo` (the fields the pinhole model needs).
#[derive(Clone, Debug, PartialEq)]
pub struct CameraInfo {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub distortion_model: String,
    pub d: Vec<f64>,
    pub k: [f64; 9],
}

pub fn camera_info(c: &mut MessageReader) -> Result<CameraInfo> {
    Ok(CameraInfo {
        header: header(c, "header")?,
        height: c.u32("height")?,
        width: c.u32("width")?,
        distortion_model: c.string("distortion_model")?,
        d: c.f64_seq("d")?,
        k: c.f64_array::<9>("k")?,
    })
}

/// `sensor_msgs/PointField`.
#[derive(Clone, Debug, PartialEq)]
pub struct PointField {
    pub name: String,
    pub offset: u32,
    pub datatype: u8,
    pub count: u32,
}

/// `sensor_msgs/PointField` datatype FLOAT32.
pub const FLOAT32: u8 = 7;

/// `sensor_msgs/PointCloud2`.
pub struct PointCloud2<'a> {
    pub header: Header,
    pub height: u32,
    pub width: u32,
    pub fields: Vec<PointField>,
    pub is_bigendian: bool,
    pub point_step: u32,
    pub row_step: u32,
    pub data: &'a [u8],
}

pub fn point_cloud2<'a>(c: &mut MessageReader<'a>) -> Result<PointCloud2<'a>> {
    let header = header(c, "header")?;
    let height = c.u32("height")?;
    let width = c.u32("width")?;
    let n = c.count("fields", 13)?;
    let mut fields = Vec::with_capacity(n);
    for i in 0..n {
        fields.push(PointField {
            name: c.string(&format!("fields[{i}].name"))?,
            offset: c.u32(&format!("fields[{i}].offset"))?,
            datatype: c.u8(&format!("fields[{i}].datatype"))?,
            count: c.u32(&format!("fields[{i}].count"))?,
        });
    }
    let is_bigendian = c.bool("is_bigendian")?;
    let point_step = c.u32("point_step")?;
    let row_step = c.u32("row_step")?;
    let data = c.bytes("data")?;
    Ok(PointCloud2 {
        header,
        height,
        width,
        fields,
        is_bigendian,
        point_step,
        row_step,
        data,
    })
}

/// One `geometry_msgs/TransformStamped`: `parent_from_child`.
#[derive(Clone, Debug, PartialEq)]
pub struct Transform {
    pub header: Header,
    pub child_frame_id: String,
    pub parent_from_child: Isometry3<f64>,
}

/// `tf2_msgs/TFMessage`.
pub fn tf_message(c: &mut MessageReader) -> Result<Vec<Transform>> {
    let n = c.count("transforms", 40)?;
    (0..n)
        .map(|i| {
            let f = format!("transforms[{i}]");
            Ok(Transform {
                header: header(c, &format!("{f}.header"))?,
                child_frame_id: c.string(&format!("{f}.child_frame_id"))?,
                parent_from_child: pose(c, &format!("{f}.transform"))?,
            })
        })
        .collect()
}

/// `nav_msgs/Odometry` (pose only): header, child frame, `header.frame_id ← child` pose.
pub fn odometry(c: &mut MessageReader) -> Result<(Header, String, Isometry3<f64>)> {
    let header = header(c, "header")?;
    let child = c.string("child_frame_id")?;
    let pose = pose(c, "pose.pose")?;
    Ok((header, child, pose))
}

/// `geometry_msgs/PoseStamped`.
pub fn pose_stamped(c: &mut MessageReader) -> Result<(Header, Isometry3<f64>)> {
    let header = header(c, "header")?;
    let pose = pose(c, "pose")?;
    Ok((header, pose))
}

impl Image<'_> {
    /// The image as RGB8 (rgb8, bgr8, mono8 / 8UC1; `step` honoured); errors name the field.
    pub fn to_rgb(&self) -> std::result::Result<image::RgbImage, String> {
        let img = self;
        let (w, h) = (img.width as usize, img.height as usize);
        let channels = match img.encoding.as_str() {
            "rgb8" | "bgr8" => 3,
            "mono8" | "8UC1" => 1,
            other => {
                return Err(format!(
                    "field encoding: expected rgb8, bgr8 or mono8, found {other:?}"
                ))
            }
        };
        let step = img.step as usize;
        if w == 0 || h == 0 {
            return Err(format!("fields width, height: an empty image ({w}×{h})"));
        }
        // Checked: the header's sizes must not wrap into a small "needed" size.
        let needed = step
            .checked_mul(h - 1)
            .and_then(|n| n.checked_add(w * channels));
        if step < w * channels || needed.is_none_or(|n| img.data.len() < n) {
            return Err(format!(
                "field data: expected {h} rows of step {step} (≥ {} bytes), found {} bytes",
                w * channels,
                img.data.len()
            ));
        }
        let mut out = Vec::with_capacity(w * h * 3);
        for y in 0..h {
            let row = img
                .data
                .get(y * step..y * step + w * channels)
                .unwrap_or(&[]);
            match img.encoding.as_str() {
                "rgb8" => out.extend_from_slice(row),
                "bgr8" => row
                    .chunks_exact(3)
                    .for_each(|p| out.extend([p[2], p[1], p[0]])),
                _ => row.iter().for_each(|&v| out.extend([v, v, v])),
            }
        }
        image::RgbImage::from_raw(img.width, img.height, out)
            .ok_or_else(|| "field data: image buffer size".to_string())
    }
}

impl PointCloud2<'_> {
    /// The cloud's points (float32 x, y, z, optional intensity; any layout and endianness),
    /// non-finite points dropped; errors name the field.
    pub fn points(&self) -> std::result::Result<Vec<LidarPoint>, String> {
        let c = self;
        let field = |name: &str| c.fields.iter().find(|f| f.name == name);
        let mut offsets = [0usize; 4];
        for (k, name) in ["x", "y", "z", "intensity"].iter().enumerate() {
            match field(name) {
            Some(f) if f.datatype == FLOAT32 && f.count <= 1 => offsets[k] = f.offset as usize,
            Some(f) => {
                return Err(format!(
                    "field fields[{name}]: expected one float32 (datatype 7), found datatype {} count {}",
                    f.datatype, f.count
                ))
            }
            None if k == 3 => offsets[k] = usize::MAX,
            None => {
                return Err(format!(
                    "field fields: no {name:?} field (the cloud has {})",
                    c.fields.iter().map(|f| f.name.as_str()).collect::<Vec<_>>().join(", ")
                ))
            }
        }
        }
        let (step, row_step) = (c.point_step as usize, c.row_step as usize);
        let max_off = offsets
            .iter()
            .filter(|&&o| o != usize::MAX)
            .max()
            .copied()
            .unwrap_or(0);
        if step < max_off + 4 {
            return Err(format!(
                "field point_step: {step} is smaller than field offset {max_off} + 4"
            ));
        }
        let (w, h) = (c.width as usize, c.height as usize);
        if h > 1 && row_step < w * step {
            // Rows would overlap: a header that repeats the same bytes h times.
            return Err(format!(
                "field row_step: {row_step} is smaller than width {w} × point_step {step}"
            ));
        }
        // Checked: the header's sizes must not wrap into a small "needed" size, so the
        // points are bounded by the message's bytes.
        if w == 0 || h == 0 {
            return Ok(Vec::new());
        }
        let needed = row_step
            .checked_mul(h - 1)
            .and_then(|n| n.checked_add(w * step));
        match needed {
            Some(n) if c.data.len() >= n => {}
            _ => {
                return Err(format!(
                    "field data: {h}×{w} points of step {step} (row step {row_step}) need {}, found {} bytes",
                    needed.map_or_else(|| "more than 2^64 bytes".to_string(), |n| format!("{n} bytes")),
                    c.data.len()
                ))
            }
        }
        let read = |at: usize| -> f32 {
            let mut b = [0u8; 4];
            if let Some(s) = c.data.get(at..at + 4) {
                b.copy_from_slice(s);
            }
            if c.is_bigendian {
                f32::from_be_bytes(b)
            } else {
                f32::from_le_bytes(b)
            }
        };
        let mut out = Vec::with_capacity(w * h);
        for r in 0..h {
            for col in 0..w {
                let base = r * row_step + col * step;
                let p = LidarPoint {
                    x: read(base + offsets[0]),
                    y: read(base + offsets[1]),
                    z: read(base + offsets[2]),
                    intensity: if offsets[3] == usize::MAX {
                        0.0
                    } else {
                        read(base + offsets[3])
                    },
                };
                if p.x.is_finite() && p.y.is_finite() && p.z.is_finite() && p.intensity.is_finite()
                {
                    out.push(p);
                }
            }
        }
        Ok(out)
    }
}
