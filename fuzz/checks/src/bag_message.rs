//! Target `bag_message`: the host's bag message decoders (`import::bag::decode`), CDR
//! (both endiannesses) and ROS 1.
//!
//! Two kinds of input, chosen by the first byte:
//!
//! * **raw bytes** decoded as every message type in every serialisation: no panic, and what
//!   a decode yields is bounded by the message (an image's RGB is at most 3 bytes per input
//!   byte, a cloud's points at most one per 4 input bytes), whatever its header claims;
//! * **a structured message** (Image, CompressedImage, CameraInfo, PointCloud2, TFMessage,
//!   Odometry, PoseStamped with arbitrary fields) written by the independent encoder below
//!   ([`Enc`]: CDR alignment relative to the encapsulation header, or ROS 1's packed layout
//!   with `Header.seq`), then decoded: every field equals what was written, an rgb8 / bgr8 /
//!   mono8 image converts to the reference RGB, and a float32 cloud to the reference points.

use arbitrary::{Arbitrary, Unstructured};
use trackletmapper::import::bag::decode::{self, MessageReader, Serialization};

/// An independent writer of the two serialisations.
struct Enc {
    out: Vec<u8>,
    /// `Some(little_endian)` for CDR, `None` for ROS 1.
    cdr: Option<bool>,
}

impl Enc {
    fn new(cdr: Option<bool>) -> Enc {
        let out = match cdr {
            Some(true) => vec![0, 1, 0, 0],
            Some(false) => vec![0, 0, 0, 0],
            None => Vec::new(),
        };
        Enc { out, cdr }
    }
    fn prim<const N: usize>(&mut self, le: [u8; N]) {
        if let Some(little) = self.cdr {
            while !(self.out.len() - 4).is_multiple_of(N) {
                self.out.push(0);
            }
            let mut b = le;
            if !little {
                b.reverse();
            }
            self.out.extend_from_slice(&b);
        } else {
            self.out.extend_from_slice(&le);
        }
    }
    fn u8(&mut self, v: u8) {
        self.out.push(v);
    }
    fn u32(&mut self, v: u32) {
        self.prim(v.to_le_bytes());
    }
    fn i32(&mut self, v: i32) {
        self.prim(v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.prim(v.to_le_bytes());
    }
    fn bytes(&mut self, b: &[u8]) {
        self.u32(b.len() as u32);
        self.out.extend_from_slice(b);
    }
    /// CDR strings carry their NUL in the length; ROS 1 strings do not.
    fn string(&mut self, s: &str) {
        if self.cdr.is_some() {
            self.u32(s.len() as u32 + 1);
            self.out.extend_from_slice(s.as_bytes());
            self.out.push(0);
        } else {
            self.bytes(s.as_bytes());
        }
    }
    fn header(&mut self, h: &Header) {
        if self.cdr.is_some() {
            self.i32(h.sec(true) as i32);
        } else {
            self.u32(h.seq);
            self.u32(h.sec);
        }
        self.u32(h.nanosec % 1_000_000_000);
        self.string(&h.frame.0);
    }
    fn pose(&mut self, p: &Pose) {
        for v in p.position.iter().chain(&p.quat) {
            self.f64(*v);
        }
    }
}

#[derive(Debug, Clone, Arbitrary)]
struct Header {
    seq: u32,
    /// CDR stamps are `int32` seconds: the encoder keeps the value below 2³¹.
    sec: u32,
    nanosec: u32,
    frame: Name,
}

impl Header {
    fn sec(&self, cdr: bool) -> u32 {
        if cdr {
            self.sec & 0x7fff_ffff
        } else {
            self.sec
        }
    }
    fn stamp_ns(&self, cdr: bool) -> i64 {
        i64::from(self.sec(cdr)) * 1_000_000_000 + i64::from(self.nanosec % 1_000_000_000)
    }
}

/// A frame or topic-like name: ASCII without NUL, as ROS names are.
#[derive(Debug, Clone)]
struct Name(String);

impl<'a> Arbitrary<'a> for Name {
    fn arbitrary(u: &mut Unstructured<'a>) -> arbitrary::Result<Self> {
        let n = u.int_in_range(0..=12)?;
        let s = (0..n)
            .map(|_| Ok(char::from(u.int_in_range(b'!'..=b'~')?)))
            .collect::<arbitrary::Result<String>>()?;
        Ok(Name(s))
    }
}

#[derive(Debug, Clone)]
struct Pose {
    position: [f64; 3],
    /// Unit quaternion x, y, z, w.
    quat: [f64; 4],
}

impl<'a> Arbitrary<'a> for Pose {
    fn arbitrary(u: &mut Unstructured<'a>) -> arbitrary::Result<Self> {
        let mut finite = || -> arbitrary::Result<f64> {
            let v = f64::from(u.arbitrary::<i32>()?) / 1024.0;
            Ok(v)
        };
        let position = [finite()?, finite()?, finite()?];
        let mut q = [finite()?, finite()?, finite()?, finite()?];
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if norm < 1e-6 {
            q = [0.0, 0.0, 0.0, 1.0];
        } else {
            q.iter_mut().for_each(|v| *v /= norm);
        }
        Ok(Pose { position, quat: q })
    }
}

#[derive(Debug, Arbitrary)]
enum Message {
    Image {
        header: Header,
        width: u8,
        height: u8,
        encoding: u8,
        pad: u8,
        seed: u64,
    },
    Compressed {
        header: Header,
        format: Name,
        data: Vec<u8>,
    },
    CameraInfo {
        header: Header,
        width: u32,
        height: u32,
        model: Name,
        d: Vec<i16>,
        k: [i16; 9],
    },
    Cloud {
        header: Header,
        width: u8,
        height: u8,
        /// Permutation seed of the x, y, z, intensity offsets.
        order: u8,
        pad: u8,
        big_endian: bool,
        intensity: bool,
        values: Vec<f32>,
    },
    Tf {
        transforms: Vec<(Header, Name, Pose)>,
    },
    Odometry {
        header: Header,
        child: Name,
        pose: Pose,
    },
    PoseStamped {
        header: Header,
        pose: Pose,
    },
}

const ENCODINGS: [(&str, usize); 3] = [("rgb8", 3), ("bgr8", 3), ("mono8", 1)];

fn pixels(seed: u64, n: usize) -> Vec<u8> {
    let mut rng = crate::smoke::SplitMix64::new(seed);
    (0..n).map(|_| rng.next_u64() as u8).collect()
}

fn reader(bytes: &[u8], cdr: Option<bool>) -> MessageReader<'_> {
    let ser = if cdr.is_some() {
        Serialization::Cdr
    } else {
        Serialization::Ros1
    };
    MessageReader::new(bytes, ser).expect("a header the encoder wrote")
}

fn check_header(got: &decode::Header, want: &Header, cdr: bool) {
    assert_eq!(got.stamp_ns, want.stamp_ns(cdr));
    assert_eq!(got.frame_id, want.frame.0);
}

fn check_pose(got: &nalgebra::Isometry3<f64>, want: &Pose) {
    let t = got.translation.vector;
    assert_eq!([t.x, t.y, t.z], want.position);
    let q = got.rotation.quaternion();
    let [x, y, z, w] = want.quat;
    let same = (q.i - x).abs() < 1e-9
        && (q.j - y).abs() < 1e-9
        && (q.k - z).abs() < 1e-9
        && (q.w - w).abs() < 1e-9;
    assert!(same, "{q:?} vs {:?}", want.quat);
}

/// Writes `m`, decodes it, and checks every field.
fn round_trip(m: &Message, cdr: Option<bool>) {
    let mut e = Enc::new(cdr);
    let is_cdr = cdr.is_some();
    match m {
        Message::Image {
            header,
            width,
            height,
            encoding,
            pad,
            seed,
        } => {
            let (name, channels) = ENCODINGS[*encoding as usize % ENCODINGS.len()];
            let (w, h) = (usize::from(*width % 24), usize::from(*height % 24));
            let step = w * channels + usize::from(*pad % 8);
            let data = pixels(*seed, step * h);
            e.header(header);
            e.u32(h as u32);
            e.u32(w as u32);
            e.string(name);
            e.u8(0);
            e.u32(step as u32);
            e.bytes(&data);
            let got = decode::image(&mut reader(&e.out, cdr)).expect("decodes");
            check_header(&got.header, header, is_cdr);
            assert_eq!(
                (got.width, got.height, got.step),
                (w as u32, h as u32, step as u32)
            );
            assert_eq!((got.encoding.as_str(), got.data), (name, &data[..]));
            match got.to_rgb() {
                Ok(rgb) => {
                    let mut want = Vec::with_capacity(w * h * 3);
                    for y in 0..h {
                        for x in 0..w {
                            let p = &data[y * step + x * channels..][..channels];
                            want.extend(match name {
                                "rgb8" => [p[0], p[1], p[2]],
                                "bgr8" => [p[2], p[1], p[0]],
                                _ => [p[0], p[0], p[0]],
                            });
                        }
                    }
                    assert_eq!(rgb.into_raw(), want);
                }
                Err(e) => assert!(w == 0 || h == 0, "{e}"),
            }
        }
        Message::Compressed {
            header,
            format,
            data,
        } => {
            e.header(header);
            e.string(&format.0);
            e.bytes(data);
            let got = decode::compressed_image(&mut reader(&e.out, cdr)).expect("decodes");
            check_header(&got.header, header, is_cdr);
            assert_eq!(
                (got.format.as_str(), got.data),
                (format.0.as_str(), &data[..])
            );
        }
        Message::CameraInfo {
            header,
            width,
            height,
            model,
            d,
            k,
        } => {
            e.header(header);
            e.u32(*height);
            e.u32(*width);
            e.string(&model.0);
            e.u32(d.len() as u32);
            d.iter().for_each(|v| e.f64(f64::from(*v)));
            k.iter().for_each(|v| e.f64(f64::from(*v)));
            let got = decode::camera_info(&mut reader(&e.out, cdr)).expect("decodes");
            check_header(&got.header, header, is_cdr);
            assert_eq!((got.width, got.height), (*width, *height));
            assert_eq!(got.distortion_model, model.0);
            assert_eq!(got.d, d.iter().map(|v| f64::from(*v)).collect::<Vec<_>>());
            assert_eq!(got.k, k.map(f64::from));
        }
        Message::Cloud {
            header,
            width,
            height,
            order,
            pad,
            big_endian,
            intensity,
            values,
        } => {
            let names = ["x", "y", "z", "intensity"];
            let n_fields = if *intensity { 4 } else { 3 };
            // A permutation of the field slots, then padding after the last field.
            let mut slots = [0usize, 1, 2, 3];
            let mut o = usize::from(*order);
            for i in (1..4).rev() {
                slots.swap(i, o % (i + 1));
                o /= i + 1;
            }
            let offset = |field: usize| 4 * slots[field] as u32;
            let step = 16 + u32::from(*pad % 8);
            let (w, h) = (u32::from(*width % 8), u32::from(*height % 4));
            let count = (w * h) as usize;
            let value = |i: usize| values.get(i % values.len().max(1)).copied().unwrap_or(0.0);
            let mut data = vec![0u8; (step * w * h) as usize];
            for p in 0..count {
                for f in 0..n_fields {
                    let v = value(p * 4 + f);
                    let b = if *big_endian {
                        v.to_be_bytes()
                    } else {
                        v.to_le_bytes()
                    };
                    let at = p * step as usize + offset(f) as usize;
                    data[at..at + 4].copy_from_slice(&b);
                }
            }
            e.header(header);
            e.u32(h);
            e.u32(w);
            e.u32(n_fields as u32);
            for (f, name) in names.iter().enumerate().take(n_fields) {
                e.string(name);
                e.u32(offset(f));
                e.u8(decode::FLOAT32);
                e.u32(1);
            }
            e.u8(u8::from(*big_endian));
            e.u32(step);
            e.u32(step * w);
            e.bytes(&data);
            let got = decode::point_cloud2(&mut reader(&e.out, cdr)).expect("decodes");
            check_header(&got.header, header, is_cdr);
            assert_eq!((got.width, got.height, got.point_step), (w, h, step));
            let points = got.points().expect("a float32 cloud converts");
            let want: Vec<[f32; 4]> = (0..count)
                .map(|p| {
                    let i = if *intensity { value(p * 4 + 3) } else { 0.0 };
                    [value(p * 4), value(p * 4 + 1), value(p * 4 + 2), i]
                })
                .filter(|q| q.iter().all(|v| v.is_finite()))
                .collect();
            let got: Vec<[u32; 4]> = points
                .iter()
                .map(|q| [q.x, q.y, q.z, q.intensity].map(f32::to_bits))
                .collect();
            assert_eq!(
                got,
                want.iter().map(|q| q.map(f32::to_bits)).collect::<Vec<_>>()
            );
        }
        Message::Tf { transforms } => {
            e.u32(transforms.len() as u32);
            for (h, child, pose) in transforms {
                e.header(h);
                e.string(&child.0);
                e.pose(pose);
            }
            let got = decode::tf_message(&mut reader(&e.out, cdr)).expect("decodes");
            assert_eq!(got.len(), transforms.len());
            for (g, (h, child, pose)) in got.iter().zip(transforms) {
                check_header(&g.header, h, is_cdr);
                assert_eq!(g.child_frame_id, child.0);
                check_pose(&g.parent_from_child, pose);
            }
        }
        Message::Odometry {
            header,
            child,
            pose,
        } => {
            e.header(header);
            e.string(&child.0);
            e.pose(pose);
            (0..36 + 6 + 36).for_each(|_| e.f64(0.0)); // covariance, twist, its covariance
            let (h, c, p) = decode::odometry(&mut reader(&e.out, cdr)).expect("decodes");
            check_header(&h, header, is_cdr);
            assert_eq!(c, child.0);
            check_pose(&p, pose);
        }
        Message::PoseStamped { header, pose } => {
            e.header(header);
            e.pose(pose);
            let (h, p) = decode::pose_stamped(&mut reader(&e.out, cdr)).expect("decodes");
            check_header(&h, header, is_cdr);
            check_pose(&p, pose);
        }
    }
}

/// Raw bytes as every message in every serialisation: no panic, output bounded by input.
fn decode_raw(bytes: &[u8]) {
    for ser in [Serialization::Cdr, Serialization::Ros1] {
        if MessageReader::new(bytes, ser).is_err() {
            continue;
        }
        let r = || MessageReader::new(bytes, ser).expect("opened above");
        if let Ok(img) = decode::image(&mut r()) {
            if let Ok(rgb) = img.to_rgb() {
                assert!(rgb.as_raw().len() <= 3 * bytes.len());
            }
        }
        let _ = decode::compressed_image(&mut r());
        let _ = decode::camera_info(&mut r());
        if let Ok(cloud) = decode::point_cloud2(&mut r()) {
            if let Ok(points) = cloud.points() {
                assert!(points.len() * 4 <= bytes.len());
            }
        }
        let _ = decode::tf_message(&mut r());
        let _ = decode::odometry(&mut r());
        let _ = decode::pose_stamped(&mut r());
    }
}

pub fn check(data: &[u8]) {
    let Some((&mode, rest)) = data.split_first() else {
        return;
    };
    if mode & 1 == 0 {
        decode_raw(rest);
        return;
    }
    let mut u = Unstructured::new(rest);
    let Ok(message) = Message::arbitrary(&mut u) else {
        return;
    };
    let cdr = match mode >> 1 & 3 {
        0 => None,
        1 => Some(false),
        _ => Some(true),
    };
    round_trip(&message, cdr);
}
