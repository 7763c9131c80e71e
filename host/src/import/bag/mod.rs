//! `import bag`: a robot's bag → our recording format, without ROS.
//!
//! Storages ([`storage`]): a rosbag2 directory (`metadata.yaml` + `*.mcap` or `*.db3`,
//! plain or zstd-compressed per file or per message), one `.mcap` or `.db3` file, or a
//! ROS 1 `.bag` (chunks plain, bz2 or lz4). Messages are CDR (ROS 2) or ROS 1 serialised and
//! are decoded by [`decode`] (hand-written: seven message types in two packed layouts do
//! not justify an IDL compiler). What is taken from where:
//!
//! * camera: `sensor_msgs/Image` (rgb8, bgr8, mono8; row padding honoured) or
//!   `sensor_msgs/CompressedImage` (JPEG / PNG), intrinsics from the first
//!   `sensor_msgs/CameraInfo` (plumb_bob, or no distortion), times from the headers;
//! * LiDAR: `sensor_msgs/PointCloud2` with float32 `x`, `y`, `z` and optionally
//!   `intensity` (0 without it), any point step, field order and endianness; points with
//!   a non-finite coordinate (organised clouds' holes) are dropped;
//! * poses: `nav_msgs/Odometry` or `geometry_msgs/PoseStamped` as `world_from_base` (the
//!   odometry frame is the world);
//! * extrinsics: `base_from_camera` (the image's header frame, the optical frame by ROS
//!   convention, REP-103 / REP-105) and `base_from_lidar` from the tf tree: `/tf_static`,
//!   or the first `/tf` message of an edge for bags that publish sensor frames there.
//!
//! All times are seconds since the first pose stamp (the epoch value goes to `meta.toml`),
//! computed from integer nanoseconds so that no precision is lost to the epoch's size.
//! Topics and the base frame have defaults chosen from the bag ([`choose_defaults`],
//! printed by `--list`). Errors name the topic, the message index on that topic and the
//! field.

pub mod decode;
pub mod storage;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::Isometry3;
use rayon::prelude::*;

use self::decode::{MessageReader, Serialization};
use self::storage::{RawMessage, StorageFormat};
use super::{write_recording_dir, ImportError, ImportSummary, Result};
use crate::recording::{Calibration, CameraIntrinsics, PoseTrack, StampedPose};

/// What the bag holds, per topic.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct TopicInfo {
    pub topic: String,
    /// ROS type, normalised to `pkg/msg/Type`.
    pub msgtype: String,
    pub encoding: String,
    pub count: usize,
}

/// A bag read into memory: topics and their messages in log-time order.
pub struct Bag {
    pub path: PathBuf,
    pub format: StorageFormat,
    pub topics: Vec<TopicInfo>,
    messages: Vec<RawMessage>,
}

/// `pkg/Type` (ROS 1, ROS 2 short form) → `pkg/msg/Type`.
pub(crate) fn normalise_type(name: &str) -> String {
    match name.split('/').collect::<Vec<_>>().as_slice() {
        [pkg, ty] => format!("{pkg}/msg/{ty}"),
        _ => name.to_string(),
    }
}

impl Bag {
    /// Reads the bag at `path` (a rosbag2 directory or a `.mcap`, `.db3` or `.bag` file).
    pub fn open(path: &Path) -> Result<Bag> {
        let read = storage::read(path)?;
        Ok(Bag {
            path: path.to_path_buf(),
            format: read.format,
            topics: read.topics,
            messages: read.messages,
        })
    }

    /// The serialised bytes of `topic`'s messages, in log-time order.
    pub fn raw_messages<'a>(&'a self, topic: &'a str) -> impl Iterator<Item = &'a [u8]> + 'a {
        self.messages
            .iter()
            .filter(move |m| m.topic == topic)
            .map(|m| m.data.as_slice())
    }

    /// How many messages the bag holds (the sum of the topics' counts).
    pub fn message_count(&self) -> usize {
        self.messages.len()
    }

    fn topic(&self, topic: &str) -> Result<&TopicInfo> {
        self.topics
            .iter()
            .find(|t| t.topic == topic)
            .ok_or_else(|| {
                ImportError::input(
                    format!("{}: topic {topic}", self.path.display()),
                    format!(
                        "no such topic in the bag (topics: {})",
                        self.topics
                            .iter()
                            .map(|t| t.topic.as_str())
                            .collect::<Vec<_>>()
                            .join(", ")
                    ),
                )
            })
    }

    /// The messages of `topic` (which must have one of `types`, CDR or ROS 1 serialised),
    /// each decoded by `decode`; errors name the topic, the message index and the field.
    fn decode<T>(
        &self,
        topic: &str,
        types: &[&str],
        decode: impl Fn(&mut MessageReader) -> std::result::Result<T, String> + Sync,
    ) -> Result<Vec<T>>
    where
        T: Send,
    {
        let info = self.topic(topic)?;
        let loc = |i: Option<usize>| match i {
            Some(i) => format!("{}: topic {topic}, message {i}", self.path.display()),
            None => format!("{}: topic {topic}", self.path.display()),
        };
        if !types.contains(&info.msgtype.as_str()) {
            return Err(ImportError::input(
                loc(None),
                format!("expected {}, found {}", types.join(" or "), info.msgtype),
            ));
        }
        let serialization = Serialization::from_name(&info.encoding).ok_or_else(|| {
            ImportError::input(
                loc(None),
                format!(
                    "expected CDR or ROS 1 message encoding, found {:?}",
                    info.encoding
                ),
            )
        })?;
        // Decoded in parallel: a topic's messages are independent (images are most of it).
        let on_topic: Vec<&RawMessage> =
            self.messages.iter().filter(|m| m.topic == topic).collect();
        on_topic
            .par_iter()
            .enumerate()
            .map(|(i, m)| {
                let mut c = MessageReader::new(&m.data, serialization)
                    .map_err(|e| ImportError::input(loc(Some(i)), e.to_string()))?;
                decode(&mut c).map_err(|e| ImportError::input(loc(Some(i)), e))
            })
            .collect()
    }

    fn first_of(&self, types: &[&str]) -> Option<String> {
        self.topics
            .iter()
            .find(|t| types.contains(&t.msgtype.as_str()))
            .map(|t| t.topic.clone())
    }
}

const IMAGE: &str = "sensor_msgs/msg/Image";
const COMPRESSED: &str = "sensor_msgs/msg/CompressedImage";
const CAMERA_INFO: &str = "sensor_msgs/msg/CameraInfo";
const CLOUD: &str = "sensor_msgs/msg/PointCloud2";
/// `tf2_msgs/TFMessage`, and ROS 1's older `tf/tfMessage` (the same layout).
const TF: [&str; 2] = ["tf2_msgs/msg/TFMessage", "tf/msg/tfMessage"];
const ODOMETRY: &str = "nav_msgs/msg/Odometry";
const POSE_STAMPED: &str = "geometry_msgs/msg/PoseStamped";

/// Topics and frames for an import; `None` = the default from [`choose_defaults`].
#[derive(Clone, Debug, Default)]
pub struct BagImportOptions {
    pub image_topic: Option<String>,
    pub camera_info_topic: Option<String>,
    pub cloud_topic: Option<String>,
    pub pose_topic: Option<String>,
    pub base_frame: Option<String>,
    /// Robot base width (metres; default 0.6).
    pub base_width_m: Option<f64>,
    pub force: bool,
}

/// The resolved choices.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct BagChoices {
    pub image_topic: Option<String>,
    pub camera_info_topic: Option<String>,
    pub cloud_topic: Option<String>,
    pub pose_topic: Option<String>,
    pub base_frame: String,
}

/// Defaults: the first image topic (raw before compressed), the CameraInfo topic in the
/// image's namespace (else the first), the first PointCloud2, the first Odometry (else
/// PoseStamped), and the base frame = the odometry's child frame (else `base_link`).
pub fn choose_defaults(bag: &Bag, opts: &BagImportOptions) -> Result<BagChoices> {
    let image_topic = opts
        .image_topic
        .clone()
        .or_else(|| bag.first_of(&[IMAGE]))
        .or_else(|| bag.first_of(&[COMPRESSED]));
    let camera_info_topic = opts.camera_info_topic.clone().or_else(|| {
        let ns = image_topic
            .as_deref()
            .and_then(|t| t.rsplit_once('/'))
            .map(|(ns, _)| format!("{ns}/"));
        bag.topics
            .iter()
            .filter(|t| t.msgtype == CAMERA_INFO)
            .find(|t| ns.as_deref().is_some_and(|ns| t.topic.starts_with(ns)))
            .map(|t| t.topic.clone())
            .or_else(|| bag.first_of(&[CAMERA_INFO]))
    });
    let cloud_topic = opts.cloud_topic.clone().or_else(|| bag.first_of(&[CLOUD]));
    let pose_topic = opts
        .pose_topic
        .clone()
        .or_else(|| bag.first_of(&[ODOMETRY]))
        .or_else(|| bag.first_of(&[POSE_STAMPED]));
    let base_frame = match &opts.base_frame {
        Some(f) => f.clone(),
        None => match &pose_topic {
            Some(t) if bag.topic(t).is_ok_and(|i| i.msgtype == ODOMETRY) => bag
                .decode(t, &[ODOMETRY], |c| {
                    decode::odometry(c).map_err(|e| e.to_string())
                })?
                .first()
                .map_or_else(|| "base_link".to_string(), |(_, child, _)| child.clone()),
            _ => "base_link".to_string(),
        },
    };
    Ok(BagChoices {
        image_topic,
        camera_info_topic,
        cloud_topic,
        pose_topic,
        base_frame,
    })
}

/// The tf tree: `parent_from_child` per child frame.
pub struct TfTree {
    edges: BTreeMap<String, (String, Isometry3<f64>)>,
}

impl TfTree {
    /// From every `/tf_static` transform, then `/tf` edges not already known (first one).
    pub fn from_bag(bag: &Bag) -> Result<TfTree> {
        let mut edges = BTreeMap::new();
        for topic in ["/tf_static", "/tf"] {
            if bag.topic(topic).is_err() {
                continue;
            }
            for list in bag.decode(topic, &TF, |c| {
                decode::tf_message(c).map_err(|e| e.to_string())
            })? {
                for t in list {
                    let known = edges.contains_key(&t.child_frame_id);
                    if topic == "/tf_static" || !known {
                        edges.insert(
                            t.child_frame_id.clone(),
                            (t.header.frame_id.clone(), t.parent_from_child),
                        );
                    }
                }
            }
        }
        Ok(TfTree { edges })
    }

    /// `root_from_frame` and the root's name.
    fn to_root(&self, frame: &str) -> (String, Isometry3<f64>) {
        let mut pose = Isometry3::identity();
        let mut at = frame.to_string();
        for _ in 0..64 {
            match self.edges.get(&at) {
                Some((parent, parent_from_child)) => {
                    pose = parent_from_child * pose;
                    at = parent.clone();
                }
                None => break,
            }
        }
        (at, pose)
    }

    /// `base_from_frame`, or an error saying where each chain ends.
    pub fn lookup(&self, base: &str, frame: &str) -> std::result::Result<Isometry3<f64>, String> {
        let (root_a, root_from_base) = self.to_root(base);
        let (root_b, root_from_frame) = self.to_root(frame);
        if root_a != root_b {
            let known: Vec<&str> = self
                .edges
                .iter()
                .flat_map(|(c, (p, _))| [c.as_str(), p.as_str()])
                .collect::<std::collections::BTreeSet<_>>()
                .into_iter()
                .collect();
            return Err(format!(
                "no tf between {base} and {frame}: {base}'s chain ends at {root_a}, {frame}'s at {root_b} (frames in /tf_static and /tf: {})",
                known.join(", ")
            ));
        }
        Ok(root_from_base.inverse() * root_from_frame)
    }
}

/// Sorts stamped items and checks the stamps strictly increase.
fn by_stamp<T>(bag: &Bag, topic: &str, mut items: Vec<(i64, T)>) -> Result<Vec<(i64, T)>> {
    items.sort_by_key(|a| a.0);
    if let Some(i) = items.windows(2).position(|w| w[1].0 <= w[0].0) {
        return Err(ImportError::input(
            format!("{}: topic {topic}", bag.path.display()),
            format!(
                "two messages share the header stamp {} (sorted position {i})",
                epoch_seconds(items[i].0)
            ),
        ));
    }
    Ok(items)
}

/// Nanoseconds since the epoch as exact decimal seconds.
fn epoch_seconds(ns: i64) -> String {
    let sign = if ns < 0 { "-" } else { "" };
    let abs = ns.unsigned_abs();
    format!("{sign}{}.{:09}", abs / 1_000_000_000, abs % 1_000_000_000)
}

/// Seconds from `t0_ns` to `ns`, exact to the nanosecond for any recording shorter than
/// about 100 days (the f64 mantissa).
fn seconds_since(t0_ns: i64, ns: i64) -> f64 {
    (ns - t0_ns) as f64 * 1e-9
}

fn need(bag: &Bag, what: &str, topic: Option<String>, flag: &str) -> Result<String> {
    topic.ok_or_else(|| {
        ImportError::input(
            bag.path.display().to_string(),
            format!("no {what} topic in the bag; name one with {flag} (see --list)"),
        )
    })
}

/// Imports `bag` into a new recording at `out`.
pub fn import_bag(
    bag: &Bag,
    out: &Path,
    opts: &BagImportOptions,
    bar: &indicatif::ProgressBar,
) -> Result<ImportSummary> {
    let ch = choose_defaults(bag, opts)?;
    let image_topic = need(bag, "image", ch.image_topic.clone(), "--image-topic")?;
    let info_topic = need(
        bag,
        "CameraInfo",
        ch.camera_info_topic.clone(),
        "--camera-info-topic",
    )?;
    let cloud_topic = need(bag, "PointCloud2", ch.cloud_topic.clone(), "--cloud-topic")?;
    let pose_topic = need(
        bag,
        "Odometry/PoseStamped",
        ch.pose_topic.clone(),
        "--pose-topic",
    )?;
    let tf = TfTree::from_bag(bag)?;
    let base = ch.base_frame.clone();

    // Poses: world_from_base, composing the child frame's offset if the child is not the base.
    let pose_type = bag.topic(&pose_topic)?.msgtype.clone();
    let raw_poses: Vec<(i64, String, Isometry3<f64>)> = if pose_type == ODOMETRY {
        bag.decode(&pose_topic, &[ODOMETRY], |c| {
            decode::odometry(c)
                .map(|(h, child, p)| (h.stamp_ns, child, p))
                .map_err(|e| e.to_string())
        })?
    } else {
        bag.decode(&pose_topic, &[POSE_STAMPED], |c| {
            decode::pose_stamped(c)
                .map(|(h, p)| (h.stamp_ns, base.clone(), p))
                .map_err(|e| e.to_string())
        })?
    };
    let mut stamped = Vec::with_capacity(raw_poses.len());
    for (t, child, world_from_child) in raw_poses {
        let child_from_base = if child == base {
            Isometry3::identity()
        } else {
            tf.lookup(&child, &base).map_err(|e| {
                ImportError::input(format!("{}: topic {pose_topic}", bag.path.display()), e)
            })?
        };
        stamped.push((t, world_from_child * child_from_base));
    }
    let stamped = by_stamp(bag, &pose_topic, stamped)?;
    let t0 = stamped.first().map(|p| p.0).ok_or_else(|| {
        ImportError::input(
            format!("{}: topic {pose_topic}", bag.path.display()),
            "no poses",
        )
    })?;
    let poses = PoseTrack::new(
        stamped
            .iter()
            .map(|&(t, pose)| StampedPose {
                t: seconds_since(t0, t),
                pose,
            })
            .collect(),
    )
    .map_err(|e| ImportError::input(format!("{}: topic {pose_topic}", bag.path.display()), e))?;

    // Camera intrinsics.
    let infos = bag.decode(&info_topic, &[CAMERA_INFO], |c| {
        decode::camera_info(c).map_err(|e| e.to_string())
    })?;
    let info = infos.first().ok_or_else(|| {
        ImportError::input(
            format!("{}: topic {info_topic}", bag.path.display()),
            "no CameraInfo message",
        )
    })?;
    let info_loc = format!("{}: topic {info_topic}, message 0", bag.path.display());
    let distortion = match (info.distortion_model.as_str(), info.d.as_slice()) {
        (_, []) => [0.0; 5],
        (_, d) if d.iter().all(|&v| v == 0.0) => [0.0; 5],
        ("plumb_bob", [k1, k2, p1, p2, k3]) => [*k1, *k2, *p1, *p2, *k3],
        (model, d) => {
            return Err(ImportError::input(
                info_loc,
                format!("field distortion_model: expected plumb_bob with 5 coefficients, found {model:?} with {}", d.len()),
            ))
        }
    };
    let k = info.k;
    let camera = CameraIntrinsics {
        width: info.width,
        height: info.height,
        fx: k[0],
        fy: k[4],
        cx: k[2],
        cy: k[5],
        distortion,
        rate_hz: 1.0,
    };

    // Images.
    let image_type = bag.topic(&image_topic)?.msgtype.clone();
    let images: Vec<(i64, String, image::RgbImage)> = if image_type == IMAGE {
        bag.decode(&image_topic, &[IMAGE], |c| {
            let img = decode::image(c).map_err(|e| e.to_string())?;
            Ok((
                img.header.stamp_ns,
                img.header.frame_id.clone(),
                img.to_rgb()?,
            ))
        })?
    } else {
        bag.decode(&image_topic, &[COMPRESSED], |c| {
            let img = decode::compressed_image(c).map_err(|e| e.to_string())?;
            let decoded = image::load_from_memory(img.data).map_err(|e| {
                format!(
                    "field data: expected a JPEG or PNG image (format {:?}): {e}",
                    img.format
                )
            })?;
            Ok((
                img.header.stamp_ns,
                img.header.frame_id.clone(),
                decoded.to_rgb8(),
            ))
        })?
    };
    for (i, (_, _, img)) in images.iter().enumerate() {
        if (img.width(), img.height()) != (camera.width, camera.height) {
            return Err(ImportError::input(
                format!("{}: topic {image_topic}, message {i}", bag.path.display()),
                format!(
                    "image is {}x{}, CameraInfo on {info_topic} says {}x{}",
                    img.width(),
                    img.height(),
                    camera.width,
                    camera.height
                ),
            ));
        }
    }
    let camera_frame = images
        .first()
        .map(|i| i.1.clone())
        .unwrap_or_else(|| info.header.frame_id.clone());
    let images = by_stamp(
        bag,
        &image_topic,
        images.into_iter().map(|(t, _, img)| (t, img)).collect(),
    )?;

    // Clouds.
    let clouds = bag.decode(&cloud_topic, &[CLOUD], |c| {
        let cloud = decode::point_cloud2(c).map_err(|e| e.to_string())?;
        Ok((
            cloud.header.stamp_ns,
            cloud.header.frame_id.clone(),
            cloud.points()?,
        ))
    })?;
    let lidar_frame = clouds.first().map(|c| c.1.clone()).unwrap_or_default();
    let clouds = by_stamp(
        bag,
        &cloud_topic,
        clouds.into_iter().map(|(t, _, p)| (t, p)).collect(),
    )?;

    let extrinsic = |frame: &str, topic: &str| {
        tf.lookup(&base, frame)
            .map_err(|e| ImportError::input(format!("{}: topic {topic}", bag.path.display()), e))
    };
    let mut camera = camera;
    if images.len() >= 2 {
        let span_ns = images.last().map_or(0, |l| l.0) - images.first().map_or(0, |f| f.0);
        camera.rate_hz = (images.len() - 1) as f64 * 1e9 / span_ns.max(1) as f64;
    }
    let calibration = Calibration {
        camera,
        base_from_camera: extrinsic(&camera_frame, &image_topic)?,
        base_from_lidar: extrinsic(&lidar_frame, &cloud_topic)?,
        robot_base_width_m: opts.base_width_m.unwrap_or(0.6),
        lidar: None,
    };
    let camera_times: Vec<f64> = images.iter().map(|i| seconds_since(t0, i.0)).collect();
    let lidar_times: Vec<f64> = clouds.iter().map(|c| seconds_since(t0, c.0)).collect();
    bar.set_length((images.len() + clouds.len()) as u64);
    write_recording_dir(out, opts.force, |w| {
        w.calibration(&calibration)?;
        w.poses(&poses)?;
        w.camera_times(&camera_times)?;
        w.lidar_times(&lidar_times)?;
        // PNG encoding is the import's largest cost: one file per task, in parallel.
        images
            .par_iter()
            .enumerate()
            .try_for_each(|(i, (_, img))| {
                w.image(i, img)?;
                bar.inc(1);
                Ok::<_, ImportError>(())
            })?;
        clouds
            .par_iter()
            .enumerate()
            .try_for_each(|(i, (_, pts))| {
                w.scan(i, pts)?;
                bar.inc(1);
                Ok::<_, ImportError>(())
            })?;
        let meta = format!(
            "source = {:?}\nbag = {:?}\nepoch_t0 = {}\nimage_topic = {image_topic:?}\ncamera_info_topic = {info_topic:?}\ncloud_topic = {cloud_topic:?}\npose_topic = {pose_topic:?}\nbase_frame = {base:?}\ncamera_frame = {camera_frame:?}\nlidar_frame = {lidar_frame:?}\ngenerator = \"trackletmapper import bag {}\"\n",
            bag.format.name(),
            bag.path.display().to_string(),
            epoch_seconds(t0),
            env!("CARGO_PKG_VERSION")
        );
        crate::fsutil::write_bytes_atomic(&w.root.join("meta.toml"), meta.as_bytes())?;
        Ok(())
    })?;
    Ok(ImportSummary {
        camera_frames: images.len(),
        lidar_scans: clouds.len(),
        poses: poses.len(),
        detections: 0,
        out: out.to_path_buf(),
    })
}
