//! `import bag` on every storage a robot's recorder writes, against an outside writer: one
//! synthetic recording (`tests/fixtures/bag/formats/source/`, a run of the tiny world
//! beside it) written by `rosbags` as ROS 1 bags (plain, bz2, lz4 chunks), rosbag2 SQLite
//! (plain, zstd per file, zstd per message) and rosbag2 MCAP (zstd chunks, zstd per
//! message), and by the `mcap` package as one MCAP file with lz4 chunks —
//! `scripts/reference/make_bag_formats_fixture.py`. Each must import equal to
//! the source: images and scans bit-exact, poses, times and calibration to 1e-9. Broken
//! bags fail naming the file (and topic) and what was expected, with nothing left under
//! the output's name.

use std::path::{Path, PathBuf};

use trackletmapper::import::bag::{import_bag, Bag, BagImportOptions};
use trackletmapper::recording::Recording;

fn fixtures() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/bag/formats")
}

/// Every bag of the fixture, with the `source` name its import writes to `meta.toml`.
const BAGS: [(&str, &str); 9] = [
    ("ros1-plain.bag", "ros1-bag"),
    ("ros1-bz2.bag", "ros1-bag"),
    ("ros1-lz4.bag", "ros1-bag"),
    ("sqlite3", "rosbag2-sqlite3"),
    ("sqlite3-zstd-file", "rosbag2-sqlite3"),
    ("sqlite3-zstd-message", "rosbag2-sqlite3"),
    ("mcap-zstd-chunks", "rosbag2-mcap"),
    ("mcap-zstd-message", "rosbag2-mcap"),
    ("mcap-lz4-chunks.mcap", "rosbag2-mcap"),
];

fn import(bag: &Path, opts: &BagImportOptions) -> (tempfile::TempDir, PathBuf, Result<(), String>) {
    let tmp = tempfile::tempdir().expect("tmp");
    let out = tmp.path().join("rec");
    let result = Bag::open(bag)
        .and_then(|b| import_bag(&b, &out, opts, &indicatif::ProgressBar::hidden()))
        .map(|_| ())
        .map_err(|e| e.to_string());
    (tmp, out, result)
}

fn assert_close(a: f64, b: f64, what: &str) {
    assert!((a - b).abs() <= 1e-9, "{what}: {a} vs {b}");
}

fn assert_same_recording(got: &Recording, want: &Recording, bag: &str) {
    let (g, w) = (&got.calibration, &want.calibration);
    assert_eq!(
        (g.camera.width, g.camera.height),
        (w.camera.width, w.camera.height),
        "{bag}"
    );
    for (a, b) in [
        (g.camera.fx, w.camera.fx),
        (g.camera.fy, w.camera.fy),
        (g.camera.cx, w.camera.cx),
        (g.camera.cy, w.camera.cy),
        (g.camera.rate_hz, w.camera.rate_hz),
        (g.robot_base_width_m, w.robot_base_width_m),
    ] {
        assert_close(a, b, &format!("{bag}: intrinsics"));
    }
    assert_eq!(
        g.camera.distortion, w.camera.distortion,
        "{bag}: distortion"
    );
    for (a, b, what) in [
        (&g.base_from_camera, &w.base_from_camera, "base_from_camera"),
        (&g.base_from_lidar, &w.base_from_lidar, "base_from_lidar"),
    ] {
        let diff = (a.to_homogeneous() - b.to_homogeneous()).abs().max();
        assert!(diff < 1e-9, "{bag}: {what} differs by {diff}");
    }

    assert_eq!(got.poses.len(), want.poses.len(), "{bag}: poses");
    for (a, b) in got.poses.poses().iter().zip(want.poses.poses()) {
        assert_close(a.t, b.t, &format!("{bag}: pose time"));
        let diff = (a.pose.to_homogeneous() - b.pose.to_homogeneous())
            .abs()
            .max();
        assert!(diff < 1e-9, "{bag}: pose at {} differs by {diff}", a.t);
    }
    assert_eq!(got.camera_times.len(), want.camera_times.len(), "{bag}");
    assert_eq!(got.lidar_times.len(), want.lidar_times.len(), "{bag}");
    for (a, b) in got.camera_times.iter().zip(&want.camera_times) {
        assert_close(*a, *b, &format!("{bag}: camera time"));
    }
    for (a, b) in got.lidar_times.iter().zip(&want.lidar_times) {
        assert_close(*a, *b, &format!("{bag}: lidar time"));
    }
    for i in 0..want.camera_times.len() {
        assert_eq!(
            got.image(i).expect("image").as_raw(),
            want.image(i).expect("image").as_raw(),
            "{bag}: image {i}"
        );
    }
    for i in 0..want.lidar_times.len() {
        assert_eq!(
            got.scan(i).expect("scan"),
            want.scan(i).expect("scan"),
            "{bag}: scan {i}"
        );
    }
}

#[test]
fn every_storage_imports_equal_to_the_source_run() {
    let source = Recording::open(fixtures().join("source")).expect("source recording");
    for (bag, storage) in BAGS {
        let (_tmp, out, result) = import(&fixtures().join(bag), &BagImportOptions::default());
        result.unwrap_or_else(|e| panic!("{bag}: {e}"));
        let got = Recording::open(&out).expect("reads back");
        assert_same_recording(&got, &source, bag);
        let meta = std::fs::read_to_string(out.join("meta.toml")).expect("meta");
        assert!(
            meta.contains(&format!("source = \"{storage}\"")),
            "{bag}: {meta}"
        );
        assert!(
            meta.contains("epoch_t0 = 1700000000.000000000"),
            "{bag}: {meta}"
        );
    }
}

#[test]
fn compressed_images_and_pose_stamped_import_equal_too() {
    // The same frames as the recording's PNG files in CompressedImage, the same poses as
    // PoseStamped: in ROS 1 and ROS 2 serialisation alike.
    let source = Recording::open(fixtures().join("source")).expect("source recording");
    let opts = BagImportOptions {
        image_topic: Some("/camera/compressed".into()),
        pose_topic: Some("/pose".into()),
        ..BagImportOptions::default()
    };
    for (bag, _) in BAGS {
        let (_tmp, out, result) = import(&fixtures().join(bag), &opts);
        result.unwrap_or_else(|e| panic!("{bag}: {e}"));
        assert_same_recording(&Recording::open(&out).expect("reads back"), &source, bag);
    }
}

#[test]
fn a_storage_file_given_alone_reads_like_its_directory() {
    // The message-compressed .db3 needs its directory's metadata.yaml to be decoded; the
    // file-compressed one is recognised by its zstd frame.
    let source = Recording::open(fixtures().join("source")).expect("source recording");
    for file in [
        "sqlite3/sqlite3.db3",
        "sqlite3-zstd-message/sqlite3-zstd-message.db3",
        "sqlite3-zstd-file/sqlite3-zstd-file.db3.zstd",
        "mcap-zstd-message/mcap-zstd-message.mcap",
    ] {
        let (_tmp, out, result) = import(&fixtures().join(file), &BagImportOptions::default());
        result.unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_same_recording(&Recording::open(&out).expect("reads back"), &source, file);
    }
}

#[test]
fn topic_listing_is_the_same_in_every_storage() {
    let reference = Bag::open(&fixtures().join("mcap-zstd-chunks"))
        .expect("bag")
        .topics;
    assert_eq!(reference.len(), 7);
    for (bag, _) in BAGS {
        let topics = Bag::open(&fixtures().join(bag)).expect("bag").topics;
        let strip = |t: &[trackletmapper::import::bag::TopicInfo]| {
            t.iter()
                .map(|t| (t.topic.clone(), t.msgtype.clone(), t.count))
                .collect::<Vec<_>>()
        };
        assert_eq!(strip(&topics), strip(&reference), "{bag}");
        let encoding = if bag.starts_with("ros1") {
            "ros1"
        } else {
            "cdr"
        };
        assert!(topics.iter().all(|t| t.encoding == encoding), "{bag}");
    }
}

/// The error of a failing import, after checking that nothing was left under the output
/// name or beside it.
fn import_error(bag: &Path, opts: &BagImportOptions) -> String {
    let (tmp, out, result) = import(bag, opts);
    let err = result.expect_err("import must fail");
    assert!(!out.exists(), "nothing under the output name: {err}");
    let left: Vec<_> = std::fs::read_dir(tmp.path()).expect("dir").collect();
    assert!(left.is_empty(), "no temporary left: {left:?}");
    err
}

#[test]
fn another_message_type_on_the_chosen_topic_is_refused() {
    for bag in ["ros1-lz4.bag", "sqlite3"] {
        let path = fixtures().join(bag);
        let opts = BagImportOptions {
            image_topic: Some("/odom".into()),
            ..BagImportOptions::default()
        };
        let err = import_error(&path, &opts);
        assert!(
            err.contains(&path.display().to_string())
                && err.contains("topic /odom")
                && err.contains("expected sensor_msgs/msg/CompressedImage")
                && err.contains("found nav_msgs/msg/Odometry"),
            "{err}"
        );
    }
}

fn copy_of(tmp: &tempfile::TempDir, name: &str, bytes: &[u8]) -> PathBuf {
    let path = tmp.path().join(name);
    std::fs::write(&path, bytes).expect("write");
    path
}

/// Byte offset of the bag header's `index_pos` value in a ROS 1 bag.
fn index_pos_offset(bag: &[u8]) -> usize {
    let key = b"index_pos=";
    bag.windows(key.len())
        .position(|w| w == key)
        .expect("index_pos field")
        + key.len()
}

#[test]
fn an_unindexed_ros1_bag_says_to_reindex() {
    let tmp = tempfile::tempdir().expect("tmp");
    let mut bytes = std::fs::read(fixtures().join("ros1-bz2.bag")).expect("bag");
    let at = index_pos_offset(&bytes);
    bytes[at..at + 8].copy_from_slice(&0u64.to_le_bytes());
    let bag = copy_of(&tmp, "unindexed.bag", &bytes);
    let err = import_error(&bag, &BagImportOptions::default());
    assert!(
        err.contains("unindexed.bag")
            && err.contains("unindexed ROS 1 bag")
            && err.contains("rosbag reindex"),
        "{err}"
    );
}

#[test]
fn a_truncated_ros1_bag_is_refused_at_every_cut() {
    let tmp = tempfile::tempdir().expect("tmp");
    let bytes = std::fs::read(fixtures().join("ros1-lz4.bag")).expect("bag");
    for cut in [
        5,
        20,
        100,
        bytes.len() / 3,
        bytes.len() / 2,
        bytes.len() - 10,
    ] {
        let bag = copy_of(&tmp, "cut.bag", &bytes[..cut]);
        let err = import_error(&bag, &BagImportOptions::default());
        assert!(
            err.contains("cut.bag")
                && (err.contains("truncated")
                    || err.contains(
                        "expected an MCAP file, a rosbag2 SQLite database or a ROS 1 bag"
                    )),
            "cut at {cut}: {err}"
        );
    }
}

#[test]
fn a_sqlite_file_that_is_not_a_bag_is_refused() {
    let tmp = tempfile::tempdir().expect("tmp");
    let path = tmp.path().join("notes.db3");
    let db = rusqlite::Connection::open(&path).expect("sqlite");
    db.execute_batch("CREATE TABLE notes (id INTEGER PRIMARY KEY, text TEXT); INSERT INTO notes (text) VALUES ('hello');")
        .expect("create");
    drop(db);
    let err = import_error(&path, &BagImportOptions::default());
    assert!(
        err.contains("notes.db3")
            && err.contains(
                "expected a rosbag2 SQLite bag (tables topics and messages), found tables: notes"
            ),
        "{err}"
    );
}

#[test]
fn a_message_compressed_bag_without_its_compression_is_refused() {
    // metadata.yaml says `compression_mode: message`, but the messages are plain CDR.
    let tmp = tempfile::tempdir().expect("tmp");
    let dir = tmp.path().join("bag");
    std::fs::create_dir(&dir).expect("dir");
    let src = fixtures().join("sqlite3");
    std::fs::copy(src.join("sqlite3.db3"), dir.join("sqlite3.db3")).expect("copy");
    let meta = std::fs::read_to_string(src.join("metadata.yaml"))
        .expect("metadata")
        .replace("compression_format: ''", "compression_format: zstd")
        .replace("compression_mode: ''", "compression_mode: message");
    assert!(meta.contains("compression_mode: message"), "{meta}");
    std::fs::write(dir.join("metadata.yaml"), meta).expect("write");
    let err = import_error(&dir, &BagImportOptions::default());
    assert!(
        err.contains("topic /")
            && err.contains("expected a zstd-compressed message (compression_mode: message)"),
        "{err}"
    );
}
