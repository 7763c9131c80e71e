//! Writes the initial seed corpora under `fuzz/corpus/<target>/` (run once; the fuzzers
//! then grow them). `cargo run --manifest-path fuzz/Cargo.toml -p trackletmapper-fuzz-checks --example seeds`
use std::fs;
use std::path::Path;

use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::wire::{
    encode_frame, Request, RequestFrame, Response, ResponseFrame, MAX_FRAME, PROTOCOL_VERSION,
};
use trackletmapper_fuzz_checks::smoke::SplitMix64;

fn frame<T: serde::Serialize>(m: &T) -> Vec<u8> {
    let mut b = [0u8; MAX_FRAME];
    let n = encode_frame(m, &mut b).expect("fits");
    b[..n].to_vec()
}

fn main() {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("../corpus");
    let mut rng = SplitMix64::new(42);
    for (name, _) in trackletmapper_fuzz_checks::TARGETS {
        let dir = root.join(name);
        fs::create_dir_all(&dir).expect("mkdir");
        for (i, len) in [0usize, 8, 32, 128, 512].into_iter().enumerate() {
            let bytes: Vec<u8> = (0..len).map(|_| rng.next_u64() as u8).collect();
            fs::write(dir.join(format!("random-{i}")), bytes).expect("write");
        }
    }
    let hello = RequestFrame {
        seq: 1,
        request: Request::Hello {
            version: PROTOCOL_VERSION,
            capabilities: 0xF,
        },
    };
    let plan = RequestFrame {
        seq: 2,
        request: Request::Plan {
            start: Some(CellCoord::new(0, 0)),
            goal: CellCoord::new(5, 3),
        },
    };
    let ack = ResponseFrame {
        ack: Some(1),
        response: Response::Ack,
    };
    for name in ["wire_frame", "wire_message"] {
        let dir = root.join(name);
        fs::write(dir.join("hello-frame"), frame(&hello)).expect("write");
        fs::write(dir.join("plan-frame"), frame(&plan)).expect("write");
        fs::write(dir.join("ack-frame"), frame(&ack)).expect("write");
        let mut two = frame(&hello);
        two.extend_from_slice(&[0x13, 0x37, 0, 0]);
        two.extend(frame(&plan));
        fs::write(dir.join("garbage-between"), two).expect("write");
    }
    let mut fw = frame(&hello);
    fw.extend(frame(&plan));
    fs::write(root.join("firmware").join("hello-plan-stream"), fw).expect("write");
    host_seeds(&root);
}

/// Seeds of the host-parser targets from the repository's own fixtures (outside writers'
/// bags, nav2's test map, KITTI files) and from the host's writers.
fn host_seeds(root: &Path) {
    let fixtures = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../host/tests/fixtures");
    let read = |rel: &str| fs::read(fixtures.join(rel)).unwrap_or_else(|e| panic!("{rel}: {e}"));
    let put = |target: &str, name: &str, prefix: &[u8], bytes: &[u8]| {
        let mut data = prefix.to_vec();
        data.extend_from_slice(bytes);
        fs::write(root.join(target).join(name), data).expect("write seed");
    };
    // bag_file: the pick byte chooses the extension; the storage is recognised by content.
    for (pick, name, rel) in [
        (0u8, "mcap", "bag/city/city.mcap"),
        (0, "mcap-lz4", "bag/formats/mcap-lz4-chunks.mcap"),
        (1, "sqlite3", "bag/formats/sqlite3/sqlite3.db3"),
        (2, "ros1-lz4", "bag/formats/ros1-lz4.bag"),
        (2, "ros1-bz2", "bag/formats/ros1-bz2.bag"),
        (
            3,
            "sqlite3-zstd",
            "bag/formats/sqlite3-zstd-file/sqlite3-zstd-file.db3.zstd",
        ),
    ] {
        put("bag_file", name, &[pick], &read(rel));
    }
    // bag_message (raw mode, an even first byte): the first message of every topic of a
    // CDR and a ROS 1 bag.
    for (kind, rel) in [
        ("cdr", "bag/formats/sqlite3"),
        ("ros1", "bag/formats/ros1-plain.bag"),
        ("cdr-city", "bag/city"),
    ] {
        let bag = trackletmapper::import::bag::Bag::open(&fixtures.join(rel)).expect("fixture bag");
        for t in &bag.topics {
            if let Some(m) = bag.raw_messages(&t.topic).next() {
                let name = format!("{kind}{}", t.topic.replace('/', "-"));
                put("bag_message", &name, &[0], m);
            }
        }
    }
    // map_server: (yaml length / 4) then the YAML (padded to a multiple of 4), then the image.
    for (name, yaml, image) in [
        (
            "nav2-png",
            "plan/map_server/nav2/testmap_png.yaml",
            "plan/map_server/nav2/testmap.png",
        ),
        (
            "nav2-bmp",
            "plan/map_server/nav2/testmap_bmp.yaml",
            "plan/map_server/nav2/testmap.bmp",
        ),
        (
            "nav2-pgm",
            "plan/map_server/nav2/testmap_pgm.yaml",
            "plan/map_server/nav2/testmap.pgm",
        ),
        (
            "nav2-jpg",
            "plan/map_server/nav2/testmap_jpg.yaml",
            "plan/map_server/nav2/testmap.jpg",
        ),
        (
            "ascii-scale",
            "plan/map_server/pgm_ascii_scale_pos.yaml",
            "plan/map_server/pgm_ascii_scale_pos.pgm",
        ),
        (
            "rgba-raw",
            "plan/map_server/png_rgba_raw_pos.yaml",
            "plan/map_server/png_rgba_raw_pos.png",
        ),
    ] {
        let mut y = read(yaml);
        while y.len() % 4 != 0 {
            y.push(b'\n');
        }
        let words = u8::try_from(y.len() / 4).expect("a short YAML");
        y.extend(read(image));
        put("map_server", name, &[words], &y);
    }
    // ply: a two-triangle mesh from the host's writer.
    let mesh = trackletmapper::mesh::SemanticMesh {
        positions: vec![
            [0.0, 0.0, 0.0],
            [1.0, 0.0, 0.1],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.2],
        ],
        probabilities: vec![[0.7, 0.1, 0.1, 0.1]; 4],
        faces: vec![[0, 1, 2], [1, 3, 2]],
    };
    let tmp = std::env::temp_dir().join("trackletmapper-seed-mesh.ply");
    trackletmapper::mesh::write_ply(&tmp, &mesh).expect("write the seed mesh");
    put(
        "ply",
        "two-triangles",
        &[],
        &fs::read(&tmp).expect("read the seed mesh"),
    );
    // recording_text: one valid file per reader (the pick byte's value mod 6).
    let source = "bag/formats/source";
    put(
        "recording_text",
        "calibration",
        &[0],
        &read(&format!("{source}/calibration.toml")),
    );
    put(
        "recording_text",
        "poses",
        &[1],
        &read(&format!("{source}/poses.txt")),
    );
    put(
        "recording_text",
        "timestamps",
        &[2],
        &read(&format!("{source}/lidar/timestamps.txt")),
    );
    put(
        "recording_text",
        "det",
        &[3],
        b"0,-1,10.5,20.0,30.0,60.0,0.9,1,-1,-1\n1,-1,11.0,20.5,30.0,60.0,0.8,3,-1,-1\n",
    );
    put(
        "recording_text",
        "scan",
        &[4],
        &read(&format!("{source}/lidar/scans/000000.bin")),
    );
    put(
        "recording_text",
        "world",
        &[5],
        &read("bag/formats/world.toml"),
    );
    // kitti: the pick byte's value mod 5 names the reader.
    let drive = "kitti/2011_09_26";
    put(
        "kitti",
        "oxts",
        &[0],
        &read(&format!(
            "{drive}/2011_09_26_drive_0001_sync/oxts/data/0000000000.txt"
        )),
    );
    put(
        "kitti",
        "calib-cam",
        &[1],
        &read(&format!("{drive}/calib_cam_to_cam.txt")),
    );
    put(
        "kitti",
        "timestamps",
        &[2],
        &read(&format!(
            "{drive}/2011_09_26_drive_0001_sync/oxts/timestamps.txt"
        )),
    );
    put(
        "kitti",
        "labels",
        &[3],
        &read("kitti/tracking/label_02/0000.txt"),
    );
    put(
        "kitti",
        "calib-velo",
        &[4],
        &read(&format!("{drive}/calib_velo_to_cam.txt")),
    );
    // map_files: a small map's cells and sums, and a usage grid with its members.
    {
        use trackletmapper::map::{observe::CellSample, store, sums::MapSums, tiles::TiledMap};
        use trackletmapper_core::grid::GridConfig;
        let mut m = TiledMap::new(0.2, GridConfig::DEFAULT);
        for i in 0..40 {
            m.fuse(&CellSample {
                cell: CellCoord::new(i % 7 - 3, i / 7),
                probabilities: [0.1, 0.2, 0.6, 0.1],
                height_m: 0.01 * f64::from(i),
                pixels: 2,
            });
        }
        put("map_files", "cells", &[0], &store::to_bytes(&m));
        put("map_files", "sums", &[1], &MapSums::of_shard(&m).to_bytes());
        put(
            "map_files",
            "usage",
            &[2],
            b"# trackletmapper usage grid v2\n# cell_size_m 0.2\n# member 2 /data/runs/a\n# member 0 /data/runs/b\n# x y ego pedestrian vehicle parked first_s last_s\n-12 40 1 0 2 0 3.2 118.4\n3 41 0 1 0 0 1.5 2.25\n",
        );
    }
}
