//! Target `recording_text`: the recording's and world's text and binary readers — the
//! calibration TOML, `poses.txt`, `*/timestamps.txt`, MOT `det.txt`, KITTI-style LiDAR
//! `.bin` scans and world files — picked by the first byte.
//!
//! Properties: no panic; every error names the file; and what parses round-trips through
//! its writer: calibration → TOML → the same calibration (extrinsics to 1e-12, the
//! quaternion is renormalised on read), a pose track reads back from its own text within
//! the text's precision, a detection list's text is a fixed point of write∘read, timestamps are finite and strictly increasing, a scan's bytes
//! are exactly what it parsed from, a world serialises to a file that parses to it.

use std::path::Path;

use trackletmapper::recording::{
    lidar_bin_bytes, mot_text, parse_lidar_bin, parse_mot, parse_timestamps, Calibration, PoseTrack,
};
use trackletmapper::synth::World;

use crate::assert_names as names;

pub fn check(data: &[u8]) {
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    let text = String::from_utf8_lossy(bytes);
    match pick % 6 {
        0 => {
            let path = Path::new("fuzz/calibration.toml");
            match Calibration::parse(path, &text) {
                Ok(c) => {
                    let back = Calibration::parse(path, &c.to_toml()).expect("its own TOML parses");
                    assert_eq!(back.camera, c.camera);
                    assert_eq!(back.lidar, c.lidar);
                    assert_eq!(
                        back.robot_base_width_m.to_bits(),
                        c.robot_base_width_m.to_bits()
                    );
                    for (a, b) in [
                        (back.base_from_camera, c.base_from_camera),
                        (back.base_from_lidar, c.base_from_lidar),
                    ] {
                        let d = (a.to_homogeneous() - b.to_homogeneous()).abs().max();
                        assert!(d < 1e-12, "extrinsic moved by {d}");
                    }
                }
                Err(e) => names(e, "calibration.toml"),
            }
        }
        1 => {
            let path = Path::new("fuzz/poses.txt");
            match PoseTrack::parse(path, &text) {
                Ok(track) => {
                    // The text keeps 6 decimals of time and position, 9 of the quaternion.
                    let back =
                        PoseTrack::parse(path, &track.to_text()).expect("its own text parses");
                    assert_eq!(back.len(), track.len());
                    for (a, b) in back.poses().iter().zip(track.poses()) {
                        let scale = 1.0 + b.t.abs().max(b.pose.translation.vector.amax());
                        assert!((a.t - b.t).abs() <= 6e-7 * scale, "{} vs {}", a.t, b.t);
                        let dt = (a.pose.translation.vector - b.pose.translation.vector).amax();
                        assert!(dt <= 6e-7 * scale, "translation moved by {dt}");
                        assert!(a.pose.rotation.angle_to(&b.pose.rotation) < 1e-7);
                    }
                }
                Err(e) => names(e, "poses.txt"),
            }
        }
        2 => {
            let path = Path::new("fuzz/timestamps.txt");
            match parse_timestamps(path, &text) {
                Ok(times) => {
                    assert!(times.iter().all(|t| t.is_finite()));
                    assert!(times.windows(2).all(|w| w[1] > w[0]));
                }
                Err(e) => names(e, "timestamps.txt"),
            }
        }
        3 => {
            let path = Path::new("fuzz/det.txt");
            match parse_mot(path, &text) {
                Ok(dets) => {
                    let once = mot_text(&dets);
                    let twice = mot_text(&parse_mot(path, &once).expect("its own text parses"));
                    assert_eq!(once, twice);
                }
                Err(e) => names(e, "det.txt"),
            }
        }
        4 => {
            let path = Path::new("fuzz/000000.bin");
            match parse_lidar_bin(path, bytes) {
                Ok(points) => assert_eq!(lidar_bin_bytes(&points), bytes),
                Err(e) => names(e, "000000.bin"),
            }
        }
        _ => {
            let path = Path::new("fuzz/world.toml");
            match World::parse(path, &text) {
                Ok(world) => {
                    let written = toml::to_string(&world).expect("a world serialises");
                    let back = World::parse(path, &written).expect("its own file parses");
                    assert_eq!(back, world);
                }
                Err(e) => names(e, "world.toml"),
            }
        }
    }
}
