//! End to end: the host client against the map coprocessor, host-native board and
//! Cortex-M4 firmware under QEMU. After the same observations, every plan reply equals
//! the plan the host computes with the core (path, cost, status), and the coprocessor's
//! map equals the host's; under 1 % flipped + 0.5 % dropped bytes in both directions the
//! stream completes with zero corrupted cells and every rejected frame counted.
//!
//! The onboard replay of a recording (segment with the model, back-project with the
//! mapping stage's code, stream) gives the same: plans equal, the board's map equal to the
//! host's, the window equal to the `map` stage's fusion of the same samples, and the same
//! map under faults.
//!
//! The QEMU tests build the firmware ELF with cargo (its own workspace in
//! `firmware_sim/cortex_m4`), start `qemu-system-arm` on a free port, and kill it when done
//! or after a timeout.
#![allow(clippy::unwrap_used, clippy::expect_used, clippy::panic)]

use std::net::{SocketAddr, TcpListener};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

use trackletmapper::annotate::stage::{annotate, AnnotateConfig, NoProgress};
use trackletmapper::coproc::mirror::Mirror;
use trackletmapper::coproc::replay::{compare_window, RecordingReplay, ReplayOptions};
use trackletmapper::coproc::scenario::ScenarioConfig;
use trackletmapper::coproc::{
    plan_and_check, run_session_with_mirror, run_source, CoprocClient, LinkConfig, SessionOptions,
    SessionReport,
};
use trackletmapper::map::tiles::TiledMap;
use trackletmapper::recording::Recording;
use trackletmapper::segment::infer::Segmenter;
use trackletmapper_core::grid::CellCoord;
use trackletmapper_firmware::board::{self, BoardConfig, FaultProxy, Faults};
use trackletmapper_firmware::DefaultCoprocessor;

const FAULTS: Faults = Faults {
    flip: 0.01,
    drop: 0.005,
    dup: 0.0,
};

fn options(stride: usize, radius: i32) -> SessionOptions {
    SessionOptions {
        scenario: ScenarioConfig {
            stride,
            radius,
            ..ScenarioConfig::default()
        },
        plan_every: 15,
        tiles: 6,
        margin: 24,
    }
}

fn session(addr: SocketAddr, link: LinkConfig, opts: &SessionOptions) -> (SessionReport, Mirror) {
    let (r, m, _) = session_client(addr, link, opts);
    (r, m)
}

fn session_client(
    addr: SocketAddr,
    link: LinkConfig,
    opts: &SessionOptions,
) -> (SessionReport, Mirror, CoprocClient) {
    let mut client = CoprocClient::connect(addr, link).expect("connect");
    let mut log = |l: String| eprintln!("  {l}");
    let (r, m) =
        run_session_with_mirror(&mut client, opts, &mut |_, _| {}, &mut log).expect("session");
    (r, m, client)
}

/// Round trip of plan requests (request → summary; path chunks not included) on the map
/// the session left: each must equal the host's plan. Prints min / median / max.
fn plan_latency(client: &mut CoprocClient, mirror: &mut Mirror, label: &str) {
    let o = mirror.grid().origin();
    let mut rtts = Vec::new();
    for i in 0..30 {
        let start = CellCoord::new(o.x + 40 + i % 5, o.y + 40);
        let goal = CellCoord::new(o.x + 90 - i % 7, o.y + 88);
        let check = plan_and_check(client, mirror, start, goal).unwrap();
        assert!(check.equal, "{check:?}");
        rtts.push(check.rtt_us);
    }
    rtts.sort_unstable();
    eprintln!(
        "{label}: plan request round trip over 30 plans: min {} us, median {} us, max {} us",
        rtts[0],
        rtts[rtts.len() / 2],
        rtts[rtts.len() - 1]
    );
}

/// Cell-by-cell equality of the board's map with the host's.
fn assert_same_map(board: &DefaultCoprocessor, mirror: &Mirror) {
    let a: Vec<_> = board.grid().cells().collect();
    let b: Vec<_> = mirror.grid().cells().collect();
    assert_eq!(a.len(), b.len());
    let differing = a.iter().zip(&b).filter(|(x, y)| x != y).count();
    assert_eq!(differing, 0, "{differing} cells differ");
}

fn assert_report(r: &SessionReport) {
    assert!(r.plans.len() >= 2, "expected several plans");
    for p in &r.plans {
        assert!(p.equal, "plan differs: {p:?}");
        assert_eq!(p.status, "Found", "{p:?}");
        assert!(p.len > 10);
    }
    assert!(r.map_equal, "digest differs: {r:?}");
    assert!(r.tiles_equal && r.tiles_checked > 0);
    assert!(r.digest_observed > 500);
    // Exactly once: every observation fused once, no more, no fewer.
    assert_eq!(r.coproc_stats.cells_fused as usize, r.observations);
    assert_eq!(r.coproc_stats.cells_outside, 0);
}

#[test]
fn host_native_board_plans_equal_host() {
    let b = board::spawn(BoardConfig::default(), 1).unwrap();
    let (report, mut mirror, mut client) =
        session_client(b.addr, LinkConfig::default(), &options(3, 8));
    assert_report(&report);
    plan_latency(&mut client, &mut mirror, "host-native board at 921600 baud");
    drop(client);
    // No faults: nothing is rejected (a retransmission after a timeout on this loaded
    // machine is answered from the cache and counted as a duplicate, never re-applied).
    assert_eq!(report.coproc_frames_rejected, 0);
    assert!(u64::from(report.coproc_duplicates) <= report.link.retransmissions);
    let (core, _) = b.join().unwrap();
    assert_same_map(&core, &mirror);
    eprintln!(
        "host-native: {} frames, {} observations, {} ms, plan rtts {:?} us",
        report.frames,
        report.observations,
        report.elapsed_ms,
        report.plans.iter().map(|p| p.rtt_us).collect::<Vec<_>>()
    );
}

#[test]
fn host_native_board_survives_faults_with_zero_corrupted_cells() {
    // Fault-free reference run on its own board.
    let clean = board::spawn(BoardConfig::default(), 1).unwrap();
    let opts = options(4, 8);
    let (clean_report, _) = session(clean.addr, LinkConfig::default(), &opts);
    let (clean_core, _) = clean.join().unwrap();

    let config = BoardConfig {
        to_firmware: FAULTS,
        to_host: FAULTS,
        seed: 0xFA17,
        ..BoardConfig::default()
    };
    let faulty = board::spawn(config, 1).unwrap();
    // The line's rate is known here, so retransmissions follow the line (the QEMU tests
    // cover the timer without it).
    let link = LinkConfig {
        timeout: Duration::from_millis(40),
        baud: Some(config.baud),
        ..LinkConfig::default()
    };
    let (report, mirror) = session(faulty.addr, link, &opts);
    let (core, board_report) = faulty.join().unwrap();
    assert_report(&report);
    // Same map as without faults, cell by cell, and as the host's.
    assert_same_map(&core, &mirror);
    let a: Vec<_> = core.grid().cells().collect();
    let b: Vec<_> = clean_core.grid().cells().collect();
    assert!(a == b, "faulty map differs from the fault-free map");
    assert_eq!(report.digest_coproc, clean_report.digest_coproc);
    // Faults happened and were handled.
    let f = board_report.faults;
    assert!(f.flipped > 0 && f.dropped > 0, "{f:?}");
    let s = report.coproc_stats;
    assert!(s.frames_rejected > 0);
    assert_eq!(
        s.frames_rejected,
        s.rejected_crc + s.rejected_cobs + s.rejected_oversize + s.rejected_undecodable
    );
    // Every NAK the host received was a frame the firmware rejected and counted.
    assert!(u64::from(s.frames_rejected) >= report.link.naks);
    assert!(report.link.retransmissions > 0);
    assert!(
        s.duplicates > 0,
        "retries of applied requests must be answered from cache"
    );
    eprintln!(
        "faulty: injected {f:?}; firmware rejected {} (crc {}, framing {}, oversize {}), {} duplicates; link {:?}; {} ms",
        s.frames_rejected, s.rejected_crc, s.rejected_cobs, s.rejected_oversize, s.duplicates,
        report.link, report.elapsed_ms
    );
}

// ---------------------------------------------------------------------------------------
// QEMU Cortex-M4

fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// Builds the Cortex-M4 firmware once per test process; returns the ELF path.
fn firmware_elf() -> PathBuf {
    static ELF: OnceLock<PathBuf> = OnceLock::new();
    ELF.get_or_init(|| {
        let root = workspace_root();
        let target_dir = std::env::var_os("CARGO_TARGET_DIR")
            .map(PathBuf::from)
            .unwrap_or_else(|| root.join("target"))
            .join("cortex_m4");
        let dir = root.join("firmware_sim/cortex_m4");
        let status = Command::new(std::env::var("CARGO").unwrap_or_else(|_| "cargo".into()))
            .args(["build", "--release", "--quiet"])
            .arg("--target-dir")
            .arg(&target_dir)
            .current_dir(&dir)
            // Do not inherit the host build's flags/target into the firmware build.
            .env_remove("RUSTFLAGS")
            .env_remove("CARGO_BUILD_TARGET")
            .env_remove("CARGO_ENCODED_RUSTFLAGS")
            .status()
            .expect("running cargo for the Cortex-M4 firmware");
        assert!(status.success(), "building the Cortex-M4 firmware failed");
        let elf = target_dir.join("thumbv7em-none-eabihf/release/trackletmapper-fw");
        assert!(elf.exists(), "{} missing", elf.display());
        elf
    })
    .clone()
}

/// A running QEMU, killed on drop; a watchdog kills it after `limit` regardless.
struct Qemu {
    child: Arc<Mutex<Child>>,
    addr: SocketAddr,
}

impl Qemu {
    fn start(limit: Duration) -> Qemu {
        let elf = firmware_elf();
        let port = {
            let l = TcpListener::bind("127.0.0.1:0").unwrap();
            l.local_addr().unwrap().port()
        };
        let child = Command::new("qemu-system-arm")
            .args(["-cpu", "cortex-m4", "-machine", "mps2-an386", "-nographic"])
            .args(["-monitor", "none", "-serial"])
            .arg(format!("tcp:127.0.0.1:{port},server=on,wait=on,nodelay=on"))
            .arg("-kernel")
            .arg(&elf)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .spawn()
            .expect("qemu-system-arm (installed by scripts/setup.sh)");
        let child = Arc::new(Mutex::new(child));
        let watchdog = Arc::clone(&child);
        std::thread::spawn(move || {
            let t0 = Instant::now();
            while t0.elapsed() < limit {
                std::thread::sleep(Duration::from_millis(200));
                if let Ok(mut c) = watchdog.lock() {
                    if !matches!(c.try_wait(), Ok(None)) {
                        return;
                    }
                }
            }
            if let Ok(mut c) = watchdog.lock() {
                eprintln!("QEMU watchdog: killing QEMU after {limit:?}");
                let _ = c.kill();
            }
        });
        Qemu {
            child,
            addr: SocketAddr::from(([127, 0, 0, 1], port)),
        }
    }
}

impl Drop for Qemu {
    fn drop(&mut self) {
        if let Ok(mut c) = self.child.lock() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

/// QEMU receives about one byte per main-loop wakeup; allow for it.
fn qemu_link() -> LinkConfig {
    LinkConfig {
        timeout: Duration::from_millis(250),
        plan_timeout: Duration::from_secs(5),
        ..LinkConfig::default()
    }
}

#[test]
fn qemu_cortex_m4_plans_equal_host() {
    let qemu = Qemu::start(Duration::from_secs(240));
    let (report, mut mirror, mut client) = session_client(qemu.addr, qemu_link(), &options(4, 8));
    assert_report(&report);
    plan_latency(
        &mut client,
        &mut mirror,
        "QEMU mps2-an386 (unthrottled UART)",
    );
    let (used, size) = report
        .stack
        .expect("the Cortex-M4 firmware reports its stack");
    assert!(used > 0 && used < size, "stack {used} of {size}");
    eprintln!(
        "qemu: {} frames, {} observations, {} ms, stack peak {used} of {size} bytes, plan rtts {:?} us; link {:?}",
        report.frames,
        report.observations,
        report.elapsed_ms,
        report.plans.iter().map(|p| p.rtt_us).collect::<Vec<_>>(),
        report.link
    );
}

#[test]
fn qemu_cortex_m4_survives_faults_with_zero_corrupted_cells() {
    let qemu = Qemu::start(Duration::from_secs(300));
    let proxy = FaultProxy::spawn(qemu.addr, FAULTS, FAULTS, 0xC0FFEE).unwrap();
    let opts = options(6, 7);
    let (report, mirror) = session(proxy.addr, qemu_link(), &opts);
    assert_report(&report);
    // The firmware's map equals the host's fault-free computation (digest + tiles above);
    // the fault-free host map is the mirror, which saw each observation exactly once.
    assert_eq!(report.digest_coproc, mirror.digest(&mirror.window()).crc);
    let s = report.coproc_stats;
    assert!(s.frames_rejected > 0);
    assert!(u64::from(s.frames_rejected) >= report.link.naks);
    assert!(report.link.retransmissions > 0);
    let f = proxy.counts();
    assert!(f.flipped > 0 && f.dropped > 0, "{f:?}");
    eprintln!(
        "qemu faulty: injected {f:?}; firmware rejected {}, {} duplicates; link {:?}; {} ms",
        s.frames_rejected, s.duplicates, report.link, report.elapsed_ms
    );
}

// ---------------------------------------------------------------------------------------
// Onboard replay of a recording (segment → back-project → stream), small world

/// The small world's eval run, synthesised and annotated once.
fn replay_recording() -> &'static Path {
    static DIR: OnceLock<tempfile::TempDir> = OnceLock::new();
    DIR.get_or_init(|| {
        let dir = tempfile::tempdir().unwrap();
        let world = trackletmapper::synth::world::World::parse(
            Path::new("worlds/small.toml"),
            trackletmapper::synth::world::SMALL_WORLD,
        )
        .unwrap();
        trackletmapper::synth::synthesize(&world, dir.path(), &|| {}).unwrap();
        let rec = Recording::open(dir.path().join("eval")).unwrap();
        let cfg = AnnotateConfig {
            overlay_every: 0,
            rule: trackletmapper::annotate::traffic::Rule::Paper,
            ..AnnotateConfig::default()
        };
        annotate(&rec, &rec.root.join("annotation"), &cfg, &NoProgress).unwrap();
        dir
    })
    .path()
}

/// The committed fixture model (5 outputs, mapped onto our 4 classes).
fn replay_model() -> Segmenter {
    let model = workspace_root().join("host/tests/fixtures/segment/model.onnx");
    Segmenter::load(&model, None, Some(vec![0, 1, 2, 3, 255]), 1).unwrap()
}

fn replay_options() -> SessionOptions {
    SessionOptions {
        plan_every: 4,
        tiles: 6,
        ..SessionOptions::default()
    }
}

fn replay(addr: SocketAddr, link: LinkConfig) -> (SessionReport, Mirror, TiledMap) {
    let rec = Recording::open(replay_recording().join("eval")).unwrap();
    let mut source = RecordingReplay::new(&rec, replay_model(), &ReplayOptions::default()).unwrap();
    let mut client = CoprocClient::connect(addr, link).expect("connect");
    let mut log = |l: String| eprintln!("  {l}");
    let (report, mirror) = run_source(
        &mut client,
        &replay_options(),
        &mut source,
        &mut |_, _| {},
        &mut log,
    )
    .expect("replay");
    (report, mirror, source.host_map)
}

/// The coprocessor's window (through the mirror, which equals it) against the `map`
/// stage's fusion of the same samples, over every cell the window holds.
fn assert_window_equals_host_map(mirror: &Mirror, host: &TiledMap) {
    let (compared, differing) = compare_window(mirror, host);
    assert_eq!(differing, 0, "{differing} of {compared} cells differ");
    assert!(compared > 500, "only {compared} observed cells");
}

#[test]
fn replay_of_a_recording_on_the_host_native_board_equals_the_host_map() {
    let b = board::spawn(BoardConfig::default(), 1).unwrap();
    let (report, mirror, host_map) = replay(b.addr, LinkConfig::default());
    let (core, _) = b.join().unwrap();
    assert!(report.plans.len() >= 2);
    assert!(report.plans.iter().all(|p| p.equal), "{:?}", report.plans);
    assert!(report.map_equal && report.tiles_equal);
    assert_eq!(
        report.coproc_stats.cells_fused as usize,
        report.observations
    );
    assert_same_map(&core, &mirror);
    assert_window_equals_host_map(&mirror, &host_map);
    assert_eq!(report.frame_timings.len(), report.frames);
    eprintln!("replay (host-native): {:?}", report.latency);

    // The same replay through 1 % flipped + 0.5 % dropped bytes both ways: same map.
    let config = BoardConfig {
        to_firmware: FAULTS,
        to_host: FAULTS,
        seed: 0x5EED,
        ..BoardConfig::default()
    };
    let faulty = board::spawn(config, 1).unwrap();
    // The line's rate is known here, so retransmissions follow the line (the QEMU tests
    // cover the timer without it).
    let link = LinkConfig {
        timeout: Duration::from_millis(40),
        baud: Some(config.baud),
        ..LinkConfig::default()
    };
    let (faulty_report, faulty_mirror, _) = replay(faulty.addr, link);
    let (faulty_core, board_report) = faulty.join().unwrap();
    assert!(board_report.faults.flipped > 0 && board_report.faults.dropped > 0);
    assert!(faulty_report.plans.iter().all(|p| p.equal));
    assert_same_map(&faulty_core, &faulty_mirror);
    let a: Vec<_> = faulty_core.grid().cells().collect();
    let b: Vec<_> = core.grid().cells().collect();
    assert!(
        a == b,
        "the map under faults differs from the fault-free one"
    );
}

#[test]
fn replay_of_a_recording_under_qemu_has_the_host_digest() {
    let qemu = Qemu::start(Duration::from_secs(240));
    let (report, mirror, host_map) = replay(qemu.addr, qemu_link());
    assert!(report.plans.iter().all(|p| p.equal), "{:?}", report.plans);
    assert!(report.map_equal && report.tiles_equal, "{report:?}");
    assert_eq!(report.digest_coproc, mirror.digest(&mirror.window()).crc);
    assert_window_equals_host_map(&mirror, &host_map);
    eprintln!("replay (QEMU): {:?}", report.latency);
}
