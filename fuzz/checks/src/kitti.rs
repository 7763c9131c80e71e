//! Target `kitti`: the KITTI readers — raw OXTS packets, `calib_*.txt` key/value files,
//! `timestamps.txt`, tracking labels `label_02/NNNN.txt` and tracking calibration — on
//! arbitrary bytes written to a temporary file (they read paths), picked by the first byte.
//!
//! Properties: no panic, no hang; every error names the file; a parsed OXTS packet
//! re-centred on itself is the identity pose (where finite); tracking labels group into at
//! most as many tracklets as labels.

use trackletmapper::kitti::{raw, read_key_values, read_timestamps, tracking};

pub fn check(data: &[u8]) {
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    let dir = tempfile::tempdir().expect("scratch");
    let name = [
        "0000000000.txt",
        "calib_cam_to_cam.txt",
        "timestamps.txt",
        "0000.txt",
        "calib.txt",
    ][usize::from(pick) % 5];
    let path = dir.path().join(name);
    std::fs::write(&path, bytes).expect("write the input");
    let names = |e: &dyn std::fmt::Display| {
        let e = e.to_string();
        assert!(e.contains(name), "an error names {name}: {e}");
    };
    match pick % 5 {
        0 => match raw::read_oxts(&path) {
            Ok(packet) => {
                // The devkit re-centres on the first packet: it becomes the identity.
                let poses = raw::oxts_to_poses(&[packet]);
                assert_eq!(poses.len(), 1);
                let m = poses[0].to_homogeneous();
                if m.iter().all(|v| v.is_finite()) {
                    let d = (m - nalgebra::Matrix4::identity()).abs().max();
                    assert!(d < 1e-3, "first pose {d} from the identity");
                }
            }
            Err(e) => names(&e),
        },
        1 => {
            if let Err(e) = read_key_values(&path) {
                names(&e);
            }
        }
        2 => match read_timestamps(&path) {
            Ok(times) => assert!(times.iter().all(|t| t.is_finite())),
            Err(e) => names(&e),
        },
        3 => match tracking::read_labels(&path) {
            Ok(labels) => {
                let tracks = tracking::tracklets(&labels);
                assert!(tracks.len() <= labels.len());
            }
            Err(e) => names(&e),
        },
        _ => {
            if let Err(e) = tracking::read_calibration(&path) {
                names(&e);
            }
        }
    }
}
