//! # Onboard replay through the host-native coprocessor, in process
//!
//! The simulated board (`trackletmapper_firmware::board`, the firmware loop over a UART
//! simulated on TCP with 921,600-baud pacing) serves one connection on a loopback port on
//! a thread of its own; the replay is the `coproc --recording` one
//! ([`RecordingReplay`]), limited to the first frames of the recording. In process rather
//! than spawning `trackletmapper-board`: no binary to find beside ours, no port race (the
//! listener is bound before the client connects), and the board's thread ends with the
//! connection.

use std::net::TcpListener;
use std::path::Path;

use serde::Serialize;
use trackletmapper_core::grid::CellCoord;
use trackletmapper_core::wire::CellObservation;
use trackletmapper_firmware::board::{serve, BoardConfig};

use super::DemoError;
use crate::coproc::replay::{compare_window, RecordingReplay, ReplayOptions};
use crate::coproc::scenario::Frame;
use crate::coproc::{
    run_source, CoprocClient, CoprocError, FrameSource, LinkConfig, SessionOptions, SessionReport,
};
use crate::recording::Recording;
use crate::segment::infer::Segmenter;

/// The first `limit` frames of another source.
struct FirstFrames<'s, S: FrameSource> {
    inner: &'s mut S,
    limit: usize,
}

impl<S: FrameSource> FrameSource for FirstFrames<'_, S> {
    fn frame_count(&self) -> usize {
        self.inner.frame_count().min(self.limit)
    }
    fn frame(&mut self, i: usize) -> Result<Frame, CoprocError> {
        self.inner.frame(i)
    }
    fn goal(&self, i: usize, robot: CellCoord, origin: CellCoord) -> CellCoord {
        self.inner.goal(i, robot, origin)
    }
    fn streamed(&mut self, observations: &[CellObservation]) {
        self.inner.streamed(observations)
    }
}

/// The replay's figures (`OUT/replay/replay.json`).
#[derive(Clone, Debug, Serialize)]
pub struct ReplaySummary {
    pub recording: String,
    pub model: String,
    pub frames: usize,
    pub plans: usize,
    pub plans_equal: usize,
    pub map_equal: bool,
    pub tiles_equal: bool,
    pub digest_coproc: u32,
    pub digest_host: u32,
    /// Window cells compared with the host's global fusion of the streamed frames, and
    /// how many differ.
    pub window_cells_compared: usize,
    pub window_cells_differing: usize,
    pub frames_per_second: f64,
    pub bytes_sent: u64,
    pub bytes_received: u64,
    pub retransmissions: u64,
    pub all_equal: bool,
    pub session: SessionReport,
}

fn err(e: impl std::fmt::Display) -> DemoError {
    DemoError::Other(format!("onboard replay: {e}"))
}

/// Replays the first `frames` camera frames of `recording` (annotated) with `model`
/// through a board on a loopback thread. `progress(done, total)` per frame.
pub fn replay(
    recording: &Path,
    model: &Path,
    frames: usize,
    progress: &mut dyn FnMut(usize, usize),
) -> Result<ReplaySummary, DemoError> {
    let listener = TcpListener::bind(("127.0.0.1", 0)).map_err(err)?;
    let addr = listener.local_addr().map_err(err)?;
    let board_config = BoardConfig::default();
    let baud = board_config.baud;
    let board = std::thread::spawn(move || serve(listener, board_config, Some(1)));
    let rec = Recording::open(recording).map_err(err)?;
    let seg = Segmenter::load(model, None, None, 0).map_err(err)?;
    let mut source = RecordingReplay::new(&rec, seg, &ReplayOptions::default()).map_err(err)?;
    let options = SessionOptions::default();
    let mut log = |_line: String| {};
    let (report, compared, differing) = {
        let link = LinkConfig {
            baud: Some(baud),
            ..LinkConfig::default()
        };
        let mut client = CoprocClient::connect(addr, link).map_err(err)?;
        let mut limited = FirstFrames {
            inner: &mut source,
            limit: frames,
        };
        let (report, mirror) =
            run_source(&mut client, &options, &mut limited, progress, &mut log).map_err(err)?;
        let (compared, differing) = compare_window(&mirror, &source.host_map);
        (report, compared, differing)
        // The client drops here, closing the connection: the board's loop ends.
    };
    match board.join() {
        Ok(Ok(_)) => {}
        Ok(Err(e)) => return Err(err(format!("board: {e}"))),
        Err(_) => return Err(err("the board thread panicked")),
    }
    let l = &report.link;
    Ok(ReplaySummary {
        recording: recording.display().to_string(),
        model: model.display().to_string(),
        frames: report.frames,
        plans: report.plans.len(),
        plans_equal: report.plans.iter().filter(|p| p.equal).count(),
        map_equal: report.map_equal,
        tiles_equal: report.tiles_equal,
        digest_coproc: report.digest_coproc,
        digest_host: report.digest_host,
        window_cells_compared: compared,
        window_cells_differing: differing,
        frames_per_second: report.latency.frames_per_second,
        bytes_sent: l.bytes_sent,
        bytes_received: l.bytes_received,
        retransmissions: l.retransmissions,
        all_equal: report.all_equal() && differing == 0,
        session: report,
    })
}
