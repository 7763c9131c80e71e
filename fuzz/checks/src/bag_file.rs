//! Target `bag_file`: `import::bag::Bag::open` on one storage file of arbitrary bytes —
//! MCAP (the `mcap` crate), rosbag2 SQLite (`rusqlite`), ROS 1 (the `rosbag` crate behind
//! our header check) or a zstd frame of any of them, recognised by its first bytes — then
//! the import's topic defaults ([`choose_defaults`], which decodes the odometry).
//!
//! Properties: no panic; an error names the file; a bag that opens counts every message
//! in exactly one topic. The first byte picks the file name's extension (the storage is
//! recognised by content, so the name must not matter); the seeds are the committed
//! fixture bags. The file goes to a fresh temporary directory (tmpfs where there is one).

use std::path::PathBuf;

use trackletmapper::import::bag::{choose_defaults, Bag, BagImportOptions};

fn scratch() -> PathBuf {
    let shm = PathBuf::from("/dev/shm");
    if shm.is_dir() {
        shm
    } else {
        std::env::temp_dir()
    }
}

pub fn check(data: &[u8]) {
    let Some((&pick, bytes)) = data.split_first() else {
        return;
    };
    let ext = ["mcap", "db3", "bag", "db3.zstd"][usize::from(pick) % 4];
    let dir = tempfile::tempdir_in(scratch()).expect("a scratch directory");
    let path = dir.path().join(format!("fuzz.{ext}"));
    std::fs::write(&path, bytes).expect("write the input");
    match Bag::open(&path) {
        Ok(bag) => {
            let counted: usize = bag.topics.iter().map(|t| t.count).sum();
            assert_eq!(counted, bag.message_count());
            if let Err(e) = choose_defaults(&bag, &BagImportOptions::default()) {
                assert!(e.to_string().contains("fuzz."), "{e}");
            }
        }
        Err(e) => assert!(
            e.to_string().contains("fuzz."),
            "an error names the file: {e}"
        ),
    }
}
