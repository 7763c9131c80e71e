//! `trackletmapper coproc`: stream the built-in scenario, or replay a recording as the
//! robot would live, to a map coprocessor and check every answer.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{bail, Context};
use clap::Args;
use trackletmapper::coproc::replay::{compare_window, RecordingReplay, ReplayOptions};
use trackletmapper::coproc::scenario::ScenarioConfig;
use trackletmapper::coproc::{run_session, run_source, CoprocClient, LinkConfig, SessionOptions};
use trackletmapper::recording::Recording;
use trackletmapper::segment::infer::{parse_class_map, Segmenter};

use super::common::CommonArgs;

/// Stream observations to a map coprocessor, request plans, check every answer.
///
/// Start a board first: the host-native one (`cargo run -p trackletmapper-firmware
/// --features std --bin trackletmapper-board -- --port 7878`) or the Cortex-M4 firmware
/// under QEMU (`qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic -monitor
/// none -serial tcp:127.0.0.1:7878,server=on,wait=on,nodelay=on -kernel FW`). By default the
/// built-in scripted street scene (road, sidewalks, zebra crossing, obstacles) is observed
/// along a robot path and streamed frame by frame; with `REC --model M.onnx`
/// an annotated recording is replayed as the robot would live (segment each frame,
/// back-project onto the LiDAR ground, stream with the robot's pose, plan to where the
/// robot will be). Every plan and the final map are recomputed on the host with the core
/// and must be identical.
#[derive(Debug, Args)]
pub struct CoprocArgs {
    /// Address of the coprocessor's UART bridge.
    #[arg(long, value_name = "HOST:PORT")]
    connect: SocketAddr,
    /// Cells of robot travel between frames (more = fewer frames).
    #[arg(long, default_value_t = 2)]
    stride: usize,
    /// Observation radius in cells (0.2 m cells).
    #[arg(long, default_value_t = 10)]
    radius: i32,
    /// Scenario seed (observation noise).
    #[arg(long, default_value_t = 7)]
    seed: u64,
    /// Plan every N frames (0: only after the last frame).
    #[arg(long, default_value_t = 40)]
    plan_every: usize,
    /// Answer timeout before a retransmission, in milliseconds.
    #[arg(long, default_value_t = 60)]
    timeout_ms: u64,
    /// Timeout for plan requests, in milliseconds.
    #[arg(long, default_value_t = 3000)]
    plan_timeout_ms: u64,
    /// The UART's rate in baud, if known (the host-native board's `--baud`; not for QEMU,
    /// whose UART has no rate): retransmissions then follow the line instead of a timeout.
    #[arg(long)]
    baud: Option<u32>,
    /// Write the session report as JSON here (atomically).
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
    /// Replay this recording instead of the built-in scenario: per camera frame segment
    /// (--model), back-project onto its LiDAR ground (annotated first), stream.
    #[arg(value_name = "REC", requires = "model")]
    recording: Option<PathBuf>,
    /// The recording's former spelling `--recording REC` (scripts and docs use it).
    #[arg(
        long = "recording",
        value_name = "REC",
        hide = true,
        conflicts_with = "recording",
        requires = "model"
    )]
    recording_flag: Option<PathBuf>,
    /// ONNX segmentation model for REC.
    #[arg(long)]
    model: Option<PathBuf>,
    /// For a model with K ≠ 4 outputs: K comma-separated train ids (255 drop).
    #[arg(long)]
    class_map: Option<String>,
    /// Replay: plan to the robot's cell this many frames ahead.
    #[arg(long, default_value_t = 25)]
    goal_ahead: usize,
    #[command(flatten)]
    pub common: CommonArgs,
}

pub fn run(args: CoprocArgs) -> anyhow::Result<()> {
    let config = LinkConfig {
        timeout: Duration::from_millis(args.timeout_ms),
        plan_timeout: Duration::from_millis(args.plan_timeout_ms),
        baud: args.baud,
        ..LinkConfig::default()
    };
    let mut client = CoprocClient::connect(args.connect, config)
        .with_context(|| format!("connecting to {}", args.connect))?;
    let options = SessionOptions {
        scenario: ScenarioConfig {
            stride: args.stride,
            radius: args.radius,
            seed: args.seed,
            ..ScenarioConfig::default()
        },
        plan_every: args.plan_every,
        ..SessionOptions::default()
    };
    let bar = args.common.bar(0, "coproc");
    bar.set_message("frames streamed");
    let report = {
        let bar_p = bar.clone();
        let mut progress = move |done: usize, total: usize| {
            bar_p.set_length(total as u64);
            bar_p.set_position(done as u64);
        };
        let bar_l = bar.clone();
        let mut log = move |line: String| {
            if bar_l.is_hidden() {
                println!("{line}");
            } else {
                bar_l.println(line);
            }
        };
        match (
            args.recording.as_ref().or(args.recording_flag.as_ref()),
            &args.model,
        ) {
            (Some(path), Some(model)) => {
                let rec = Recording::open(path)?;
                let class_map = args.class_map.as_deref().map(parse_class_map).transpose()?;
                let seg = Segmenter::load(model, None, class_map, args.common.threads)?;
                let replay_options = ReplayOptions {
                    goal_ahead: args.goal_ahead,
                    ..ReplayOptions::default()
                };
                let mut source = RecordingReplay::new(&rec, seg, &replay_options)?;
                let (report, mirror) =
                    run_source(&mut client, &options, &mut source, &mut progress, &mut log)?;
                let (compared, differing) = compare_window(&mirror, &source.host_map);
                log(format!(
                    "window vs the map stage's fusion of the same frames: {compared} observed cells compared, {differing} differ"
                ));
                if differing > 0 {
                    bail!("{differing} cells of the coprocessor's window differ from the host's fused map");
                }
                report
            }
            _ => run_session(&mut client, &options, &mut progress, &mut log)?,
        }
    };
    bar.finish_and_clear();
    let l = report.link;
    println!(
        "streamed {} frames, {} observations in {} cell chunks in {:.2} s",
        report.frames,
        report.observations,
        report.chunks,
        report.elapsed_ms as f64 / 1000.0
    );
    println!(
        "link: {} requests, {} frames sent ({} retransmissions, {} of them fast: {} timeouts, {} NAKs, {} corrupted answers), {} stale answers, {} bytes sent, {} received, chunks of {} bytes",
        l.requests, l.frames_sent, l.retransmissions, l.fast_retransmissions, l.timeouts, l.naks,
        l.rx_rejected, l.stale, l.bytes_sent, l.bytes_received, l.chunk_capacity
    );
    if let Some(b) = report.busy {
        let ns_per_tick = 1e9 / f64::from(b.tick_hz);
        println!(
            "coprocessor busy {:.1} ms of its clock ({} ticks at {} Hz) for {} cells: {:.0} ns a cell (under QEMU -icount shift=0: instructions a cell)",
            b.ticks as f64 * ns_per_tick / 1e6,
            b.ticks,
            b.tick_hz,
            b.cells,
            b.ticks as f64 * ns_per_tick / f64::from(b.cells.max(1))
        );
    }
    let t = report.latency;
    println!(
        "per frame: source (segment + back-project) {:.2} ms mean / {:.2} p95, link {:.2} ms mean / {:.2} p95 -> {:.1} frames/s; {:.0} bytes = {:.2} ms at 921,600 baud",
        t.source_ms_mean, t.source_ms_p95, t.link_ms_mean, t.link_ms_p95, t.frames_per_second,
        t.wire_bytes_mean, t.wire_ms_at_921600_mean
    );
    if let Some(path) = &args.json {
        let json = serde_json::to_vec_pretty(&report).context("serialising the report")?;
        trackletmapper::fsutil::write_bytes_atomic(path, &json)
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if !report.all_equal() {
        bail!("the coprocessor's map or plans differ from the host's (see above)");
    }
    println!("all plans and the map are identical to the host's computation");
    Ok(())
}
