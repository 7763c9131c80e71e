//! # coproc — the map-coprocessor client
//!
//! Streams semantic ground observations to a map coprocessor (the host-native board of
//! `trackletmapper-firmware` or the Cortex-M4 firmware under QEMU) over the core's wire
//! protocol, asks it for plans, and checks every answer against the host's own
//! computation with the core ([`mirror::Mirror`]): same map (region digest), same path,
//! same cost.
//!
//! * [`client`]: the link (TCP): a selective-repeat window for the map stream, stop-and-wait
//!   for control requests, exactly-once delivery, chunk sizing, counters.
//! * [`scenario`]: the built-in scripted street scene.
//! * [`replay`]: a recording replayed as the robot would live — segment, back-project (the
//!   mapping stage's code), stream.
//! * [`mirror`]: the host-side reference computation.
//! * [`run_source`]: the whole exchange for any [`FrameSource`], as `trackletmapper coproc`
//!   runs it ([`run_session`]: the built-in scenario).
//!
//! Owns: the host side of the wire protocol and the checks of every answer. Must not:
//! compute map or plan results its own way — the mirror calls the core, the same code the
//! board runs.

pub mod client;
pub mod mirror;
pub mod replay;
pub mod scenario;

use std::time::Instant;

use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::wire::profile::{CLASSES, MAP_H, MAP_W};
use trackletmapper_core::wire::{
    apply_move, CellEncoder, CellObservation, PlanStatus, Region, Request, Response, Stats,
    TileRequest, MAX_PATH_CHUNK, MAX_TILE_CELLS,
};

use client::response_name;
pub use client::{CoprocClient, CoprocError, LinkConfig, LinkStats};
use mirror::Mirror;
use scenario::{Frame, ScenarioConfig};

/// Where a session's frames come from: the built-in scenario or a recording replay.
pub trait FrameSource {
    /// Number of frames.
    fn frame_count(&self) -> usize;
    /// Frame `i`, computed when it is streamed (a replay segments and back-projects here,
    /// so its time is part of the per-frame latency).
    fn frame(&mut self, i: usize) -> Result<Frame, CoprocError>;
    /// The goal of a plan requested after frame `i` (robot at `robot`, window at `origin`).
    fn goal(&self, i: usize, robot: CellCoord, origin: CellCoord) -> CellCoord;
    /// Told which of a frame's observations were streamed (those inside the window).
    fn streamed(&mut self, _observations: &[CellObservation]) {}
}

/// The built-in scenario as a [`FrameSource`].
struct ScenarioFrames(Vec<Frame>);

impl FrameSource for ScenarioFrames {
    fn frame_count(&self) -> usize {
        self.0.len()
    }
    fn frame(&mut self, i: usize) -> Result<Frame, CoprocError> {
        self.0
            .get(i)
            .cloned()
            .ok_or(CoprocError::Source(format!("no scenario frame {i}")))
    }
    fn goal(&self, _: usize, robot: CellCoord, origin: CellCoord) -> CellCoord {
        goal_for(robot, origin)
    }
}

/// Time and link traffic of one streamed frame.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct FrameTiming {
    /// Producing the frame's observations (segmentation + back-projection for a replay).
    pub source_us: u64,
    /// Streaming it: pose and observation batches, acknowledged.
    pub link_us: u64,
    /// Bytes on the wire both ways for it.
    pub wire_bytes: u64,
}

/// The per-frame latency of a session.
#[derive(Clone, Copy, Debug, Default, serde::Serialize)]
pub struct LatencySummary {
    pub source_ms_mean: f64,
    pub source_ms_p95: f64,
    pub link_ms_mean: f64,
    pub link_ms_p95: f64,
    pub total_ms_mean: f64,
    pub total_ms_p95: f64,
    /// Frames per second of source + link (1 / mean total).
    pub frames_per_second: f64,
    pub wire_bytes_mean: f64,
    /// What a frame's bytes take on a UART at 921,600 baud (8N1: 10 bits per byte).
    pub wire_ms_at_921600_mean: f64,
}

impl LatencySummary {
    pub fn of(frames: &[FrameTiming]) -> LatencySummary {
        if frames.is_empty() {
            return LatencySummary::default();
        }
        let stats = |f: &dyn Fn(&FrameTiming) -> u64| {
            let mut v: Vec<u64> = frames.iter().map(f).collect();
            v.sort_unstable();
            let mean = v.iter().sum::<u64>() as f64 / v.len() as f64 / 1000.0;
            let p95 = v[((v.len() - 1) as f64 * 0.95).round() as usize] as f64 / 1000.0;
            (mean, p95)
        };
        let (source_ms_mean, source_ms_p95) = stats(&|t| t.source_us);
        let (link_ms_mean, link_ms_p95) = stats(&|t| t.link_us);
        let (total_ms_mean, total_ms_p95) = stats(&|t| t.source_us + t.link_us);
        let wire_bytes_mean =
            frames.iter().map(|t| t.wire_bytes).sum::<u64>() as f64 / frames.len() as f64;
        LatencySummary {
            source_ms_mean,
            source_ms_p95,
            link_ms_mean,
            link_ms_p95,
            total_ms_mean,
            total_ms_p95,
            frames_per_second: if total_ms_mean > 0.0 {
                1000.0 / total_ms_mean
            } else {
                0.0
            },
            wire_bytes_mean,
            wire_ms_at_921600_mean: wire_bytes_mean * 10.0 / 921_600.0 * 1000.0,
        }
    }
}

/// What a session does.
#[derive(Clone, Copy, Debug)]
pub struct SessionOptions {
    pub scenario: ScenarioConfig,
    /// Plan every this many frames (and after the last one); 0 = only at the end.
    pub plan_every: usize,
    /// Read back this many tiles of observed cells and compare them cell by cell.
    pub tiles: usize,
    /// Window re-centring margin (cells from the centre).
    pub margin: i32,
}

impl Default for SessionOptions {
    fn default() -> Self {
        SessionOptions {
            scenario: ScenarioConfig::default(),
            plan_every: 40,
            tiles: 8,
            margin: 24,
        }
    }
}

/// One plan request, as answered and as recomputed on the host.
#[derive(Clone, Debug, serde::Serialize)]
pub struct PlanCheck {
    pub start: (i32, i32),
    pub goal: (i32, i32),
    pub status: String,
    pub cost: u32,
    pub len: usize,
    pub host_status: String,
    pub host_cost: u32,
    pub host_len: usize,
    /// Path, cost and status identical.
    pub equal: bool,
    /// Plan request round trip (request sent → summary received), microseconds.
    pub rtt_us: u64,
    /// Whole plan including the path chunks, microseconds.
    pub total_us: u64,
}

/// The coprocessor's busy time (handling received bytes and answering), as it reports it.
#[derive(Clone, Copy, Debug, serde::Serialize)]
pub struct BusyTime {
    pub ticks: u64,
    pub tick_hz: u32,
    /// Cells fused over that time.
    pub cells: u32,
}

/// Everything a session observed.
#[derive(Clone, Debug, serde::Serialize)]
pub struct SessionReport {
    pub frames: usize,
    /// Observations streamed (inside the window).
    pub observations: usize,
    /// Observations of cells outside the window at the time, not sent.
    pub observations_outside_window: usize,
    /// Cell chunks sent (v2 `Cells` requests).
    pub chunks: usize,
    pub plans: Vec<PlanCheck>,
    pub digest_coproc: u32,
    pub digest_host: u32,
    pub digest_cells: u32,
    pub digest_observed: u32,
    pub map_equal: bool,
    pub tiles_checked: usize,
    pub tiles_equal: bool,
    pub link: LinkStats,
    #[serde(skip)]
    pub coproc_stats: Stats,
    pub coproc_frames_ok: u32,
    pub coproc_frames_rejected: u32,
    pub coproc_duplicates: u32,
    /// (peak stack bytes, stack size) if the firmware measures it.
    pub stack: Option<(u32, u32)>,
    /// The firmware's time handling bytes, if it has a clock.
    pub busy: Option<BusyTime>,
    pub elapsed_ms: u64,
    pub latency: LatencySummary,
    #[serde(skip)]
    pub frame_timings: Vec<FrameTiming>,
}

impl SessionReport {
    /// True if every check passed (map and every plan equal to the host's).
    pub fn all_equal(&self) -> bool {
        self.map_equal && self.tiles_equal && self.plans.iter().all(|p| p.equal)
    }
}

fn unexpected(request: &'static str, r: &Response) -> CoprocError {
    CoprocError::Unexpected {
        request,
        got: response_name(r),
    }
}

/// A goal for a plan from `robot`: across the road, ahead, clamped into the window.
fn goal_for(robot: CellCoord, origin: CellCoord) -> CellCoord {
    let g = if robot.y < 64 {
        CellCoord::new(robot.x + 24, 80)
    } else {
        CellCoord::new(robot.x - 30, 48)
    };
    CellCoord::new(
        g.x.clamp(origin.x + 1, origin.x + MAP_W as i32 - 2),
        g.y.clamp(origin.y + 1, origin.y + MAP_H as i32 - 2),
    )
}

/// Requests a plan, fetches its path and checks it against the mirror.
pub fn plan_and_check(
    client: &mut CoprocClient,
    mirror: &mut Mirror,
    start: CellCoord,
    goal: CellCoord,
) -> Result<PlanCheck, CoprocError> {
    let t0 = Instant::now();
    let summary = match client.call(Request::Plan {
        start: Some(start),
        goal,
    })? {
        Response::Plan(s) => s,
        r => return Err(unexpected("plan", &r)),
    };
    let rtt = client.last_rtt;
    let mut path = Vec::with_capacity(usize::from(summary.len));
    if summary.status == PlanStatus::Found {
        path.push(summary.start);
        let moves = usize::from(summary.len).saturating_sub(1);
        let mut offset = 0usize;
        while offset < moves {
            let chunk = match client.call(Request::PathChunk {
                plan_id: summary.plan_id,
                offset: offset as u16,
            })? {
                Response::PathChunk(c) => c,
                r => return Err(unexpected("path-chunk", &r)),
            };
            if chunk.moves.is_empty() || usize::from(chunk.offset) != offset {
                return Err(CoprocError::Unexpected {
                    request: "path-chunk",
                    got: "empty or misplaced chunk",
                });
            }
            for &m in &chunk.moves {
                let last = *path.last().unwrap_or(&summary.start);
                match apply_move(last, m) {
                    Some(c) => path.push(c),
                    None => {
                        return Err(CoprocError::Unexpected {
                            request: "path-chunk",
                            got: "invalid move code",
                        })
                    }
                }
            }
            offset += chunk.moves.len().min(MAX_PATH_CHUNK);
        }
    }
    let total = t0.elapsed();
    let host = mirror.plan(start, goal);
    let equal = host.status == summary.status && host.cost == summary.cost && host.path == path;
    Ok(PlanCheck {
        start: (start.x, start.y),
        goal: (goal.x, goal.y),
        status: format!("{:?}", summary.status),
        cost: summary.cost,
        len: path.len(),
        host_status: format!("{:?}", host.status),
        host_cost: host.cost,
        host_len: host.path.len(),
        equal,
        rtt_us: rtt.as_micros() as u64,
        total_us: total.as_micros() as u64,
    })
}

/// Runs the built-in scenario against a connected coprocessor. `progress(done, total)`
/// is called after every frame; `log` receives one line per notable reply.
pub fn run_session(
    client: &mut CoprocClient,
    options: &SessionOptions,
    progress: &mut dyn FnMut(usize, usize),
    log: &mut dyn FnMut(String),
) -> Result<SessionReport, CoprocError> {
    run_session_with_mirror(client, options, progress, log).map(|(report, _)| report)
}

/// [`run_session`], also returning the host's mirror (its map) for direct comparison.
pub fn run_session_with_mirror(
    client: &mut CoprocClient,
    options: &SessionOptions,
    progress: &mut dyn FnMut(usize, usize),
    log: &mut dyn FnMut(String),
) -> Result<(SessionReport, Mirror), CoprocError> {
    let mut source = ScenarioFrames(scenario::frames(&options.scenario));
    run_source(client, options, &mut source, progress, log)
}

/// Streams every frame of `source` to a connected coprocessor (window following the
/// robot, plans every `options.plan_every` frames and after the last, each checked
/// against the host's mirror), then compares the map by digest and tile readback.
/// Returns the report and the host's mirror.
pub fn run_source(
    client: &mut CoprocClient,
    options: &SessionOptions,
    source: &mut dyn FrameSource,
    progress: &mut dyn FnMut(usize, usize),
    log: &mut dyn FnMut(String),
) -> Result<(SessionReport, Mirror), CoprocError> {
    let t0 = Instant::now();
    match client.hello()? {
        Response::Hello {
            version,
            capabilities,
            width,
            height,
            classes,
            max_path,
            window,
            max_chunk,
            ..
        } => log(format!(
            "hello: protocol v{version}, capabilities {capabilities:#08b}, map {width}x{height}x{classes}, paths up to {max_path} cells, window {window} frames, cell chunks up to {max_chunk} bytes"
        )),
        r => return Err(unexpected("hello", &r)),
    }
    let n = source.frame_count();
    if n == 0 {
        return Err(CoprocError::Source("no frames to stream".into()));
    }
    let t_first = Instant::now();
    let mut next = Some(source.frame(0)?);
    let mut first_source_us = t_first.elapsed().as_micros() as u64;
    let first = next.as_ref().map(|f| f.robot).unwrap_or_default();
    let mut origin = CellCoord::new(first.x - MAP_W as i32 / 2, first.y - MAP_H as i32 / 2);
    client.call(Request::Reset)?;
    client.call(Request::SetOrigin { origin })?;
    let mut mirror = Mirror::new(origin);
    let mut report = SessionReport {
        frames: n,
        observations: 0,
        observations_outside_window: 0,
        chunks: 0,
        plans: Vec::new(),
        digest_coproc: 0,
        digest_host: 0,
        digest_cells: 0,
        digest_observed: 0,
        map_equal: false,
        tiles_checked: 0,
        tiles_equal: true,
        link: LinkStats::default(),
        coproc_stats: Stats::default(),
        coproc_frames_ok: 0,
        coproc_frames_rejected: 0,
        coproc_duplicates: 0,
        stack: None,
        busy: None,
        elapsed_ms: 0,
        latency: LatencySummary::default(),
        frame_timings: Vec::with_capacity(n),
    };
    let mut observed_cells: Vec<CellCoord> = Vec::new();
    let mut encoder = Box::new(CellEncoder::<MAP_W, MAP_H, CLASSES>::new());
    for i in 0..n {
        let t_src = Instant::now();
        let frame = match next.take() {
            Some(f) => f,
            None => source.frame(i)?,
        };
        let source_us = std::mem::take(&mut first_source_us) + t_src.elapsed().as_micros() as u64;
        let t_link = Instant::now();
        let bytes_before = {
            let l = client.stats();
            l.bytes_sent + l.bytes_received
        };
        if let Some(o) = scenario::follow(
            origin,
            frame.robot,
            MAP_W as i32,
            MAP_H as i32,
            options.margin,
        ) {
            origin = o;
            client.send(Request::SetOrigin { origin })?;
            mirror.set_origin(origin);
        }
        client.send(Request::Pose {
            cell: frame.robot,
            yaw_mrad: frame.yaw_mrad,
        })?;
        // Cells outside the window would only be counted and dropped by the coprocessor:
        // keep them off the link (a replay's 20 m view reaches beyond the 25.6 m window).
        let in_window: Vec<CellObservation> = frame
            .observations
            .iter()
            .filter(|o| {
                let (dx, dy) = (o.cell.x - origin.x, o.cell.y - origin.y);
                (0..MAP_W as i32).contains(&dx) && (0..MAP_H as i32).contains(&dy)
            })
            .copied()
            .collect();
        report.observations_outside_window += frame.observations.len() - in_window.len();
        source.streamed(&in_window);
        // Row order (fusion of a frame's distinct cells commutes), relative to the window.
        let mut relative: Vec<(u16, u16, [u8; CLASSES])> = in_window
            .iter()
            .map(|o| {
                let (dx, dy) = (o.cell.x - origin.x, o.cell.y - origin.y);
                (dx as u16, dy as u16, o.probs)
            })
            .collect();
        relative.sort_unstable_by_key(|&(x, y, _)| (y, x));
        if relative
            .windows(2)
            .any(|w| (w[0].0, w[0].1) == (w[1].0, w[1].1))
        {
            return Err(CoprocError::Source(format!(
                "frame {i} observes a cell twice (the observer averages each cell once per frame)"
            )));
        }
        let mut chunks = Vec::new();
        encoder
            .encode_frame(&relative, client.chunk_capacity(), |c| chunks.push(c))
            .map_err(|e| CoprocError::Source(format!("coding frame {i}: {e}")))?;
        report.chunks += chunks.len();
        for chunk in chunks {
            client.send(Request::Cells(chunk))?;
        }
        let (fused, _) = mirror.observe(&in_window);
        report.observations += fused as usize;
        if let Some(o) = in_window.last() {
            observed_cells.push(o.cell);
        }
        let bytes_after = {
            let l = client.stats();
            l.bytes_sent + l.bytes_received
        };
        let last = i + 1 == n;
        let plan_now = last || (options.plan_every > 0 && (i + 1) % options.plan_every == 0);
        if plan_now {
            // The frame's stream is applied before the plan; that wait is the frame's.
            client.flush()?;
        }
        report.frame_timings.push(FrameTiming {
            source_us,
            link_us: t_link.elapsed().as_micros() as u64,
            wire_bytes: bytes_after - bytes_before,
        });
        if plan_now {
            let goal = source.goal(i, frame.robot, origin);
            let check = plan_and_check(client, &mut mirror, frame.robot, goal)?;
            log(format!(
                "plan {:?} -> {:?}: {} cost {} len {} | host {} cost {} len {} | {} | rtt {:.2} ms, with path {:.2} ms",
                check.start,
                check.goal,
                check.status,
                check.cost,
                check.len,
                check.host_status,
                check.host_cost,
                check.host_len,
                if check.equal { "EQUAL" } else { "DIFFERENT" },
                check.rtt_us as f64 / 1000.0,
                check.total_us as f64 / 1000.0
            ));
            report.plans.push(check);
        }
        progress(i + 1, n);
    }
    report.latency = LatencySummary::of(&report.frame_timings);
    // Whole-window digest.
    let region: Region = mirror.window();
    match client.call(Request::Digest(region))? {
        Response::Digest {
            crc,
            cells,
            observed,
        } => {
            let host = mirror.digest(&region);
            report.digest_coproc = crc;
            report.digest_host = host.crc;
            report.digest_cells = cells;
            report.digest_observed = observed;
            report.map_equal = crc == host.crc && cells == host.cells && observed == host.observed;
            log(format!(
                "map digest: coprocessor {crc:08x} ({cells} cells, {observed} observed), host {:08x} -> {}",
                host.crc,
                if report.map_equal { "EQUAL" } else { "DIFFERENT" }
            ));
        }
        r => return Err(unexpected("digest", &r)),
    }
    // Tile readback of a few observed cells still in the window.
    let step = (observed_cells.len() / options.tiles.max(1)).max(1);
    for c in observed_cells.iter().step_by(step).take(options.tiles) {
        let t = TileRequest {
            x0: c.x,
            y0: c.y,
            w: 2,
            h: (MAX_TILE_CELLS / 2) as u8,
        };
        let tile = match client.call(Request::Tile(t))? {
            Response::Tile(tile) => tile,
            r => return Err(unexpected("tile", &r)),
        };
        let mut k = 0;
        for dy in 0..i32::from(t.h) {
            for dx in 0..i32::from(t.w) {
                let cell = CellCoord::new(t.x0 + dx, t.y0 + dy);
                let host = mirror.grid().cell(cell).ok();
                let got = tile.cells.get(k).copied().flatten();
                let same = match (host, got) {
                    (Some(h), Some(g)) => h.evidence == g.evidence && h.count == g.count,
                    (None, None) => true,
                    _ => false,
                };
                report.tiles_equal &= same;
                k += 1;
            }
        }
        report.tiles_checked += 1;
    }
    if let Response::Stats(s) = client.call(Request::Stats)? {
        if s.chunks_refused > 0 || s.cells_fused as usize != report.observations {
            return Err(CoprocError::Unexpected {
                request: "stats",
                got: "cell counts that differ from the host's (refused chunks or lost cells)",
            });
        }
        report.coproc_stats = s;
        report.coproc_frames_ok = s.frames_ok;
        report.coproc_frames_rejected = s.frames_rejected;
        report.coproc_duplicates = s.duplicates;
        log(format!(
            "coprocessor stats: {} frames ok, {} rejected (crc {}, framing {}, oversize {}, undecodable {}), {} duplicates, {} cells fused, {} outside, {} plans",
            s.frames_ok, s.frames_rejected, s.rejected_crc, s.rejected_cobs, s.rejected_oversize,
            s.rejected_undecodable, s.duplicates, s.cells_fused, s.cells_outside, s.plans
        ));
    }
    if let Response::Diagnostics {
        stack_used,
        stack_size,
        busy_ticks,
        tick_hz,
        busy_cells,
    } = client.request(Request::Diagnostics)?
    {
        report.stack = Some((stack_used, stack_size));
        log(format!(
            "coprocessor stack: peak {stack_used} of {stack_size} bytes"
        ));
        if tick_hz > 0 {
            report.busy = Some(BusyTime {
                ticks: busy_ticks,
                tick_hz,
                cells: busy_cells,
            });
        }
    }
    report.link = client.stats();
    report.elapsed_ms = t0.elapsed().as_millis() as u64;
    Ok((report, mirror))
}
