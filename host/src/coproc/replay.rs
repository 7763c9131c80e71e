//! # Onboard replay: a recording streamed to the coprocessor as the robot would, live
//!
//! [`RecordingReplay`] is a [`FrameSource`]: for camera frame `i` it runs the model on the
//! frame's image (batch of one, as live), back-projects the probabilities with the mapping
//! stage's [`FrameObserver`] (the one code path for per-frame cell observations, so the
//! coprocessor's map is the host's map) and hands the session the cell observations (the
//! wire's quantised codes) with the robot's cell and heading from the SLAM pose. The
//! session moves the coprocessor's rolling window with the robot and asks for plans to
//! goals along the route: the robot's own cell [`ReplayOptions::goal_ahead`] frames later
//! (clamped into the window), i.e. "plan to where I will be".
//!
//! Beside streaming, the replay fuses what was streamed (the observations inside the
//! window) into a host [`TiledMap`] — the `map` stage's global fusion, no window — so the
//! coprocessor's rolling window can be checked against it cell by cell
//! ([`compare_window`]).

use trackletmapper_core::grid::{cell_from_metres, CellCoord};
use trackletmapper_core::wire::profile::{MAP_H, MAP_W};
use trackletmapper_core::wire::CellObservation;

use super::scenario::Frame;
use super::{CoprocError, FrameSource};
use crate::map::stage::{FrameObserver, MapConfig};
use crate::map::tiles::TiledMap;
use crate::recording::Recording;
use crate::segment::infer::Segmenter;

/// How a recording is replayed.
#[derive(Clone, Debug)]
pub struct ReplayOptions {
    /// Mapping settings (cell size, observation rules) — the `map` stage's.
    pub map: MapConfig,
    /// Plan goals: the robot's cell this many frames ahead.
    pub goal_ahead: usize,
}

impl Default for ReplayOptions {
    fn default() -> Self {
        ReplayOptions {
            map: MapConfig::default(),
            goal_ahead: 25,
        }
    }
}

/// A recording as a stream of coprocessor frames (module doc).
pub struct RecordingReplay<'a> {
    rec: &'a Recording,
    segmenter: Segmenter,
    observer: FrameObserver<'a>,
    /// Robot cell and heading (mrad) per frame, from the SLAM poses (the last known one
    /// where a frame has no pose).
    robot: Vec<(CellCoord, i16)>,
    goal_ahead: usize,
    /// The streamed observations fused the `map` stage's way.
    pub host_map: TiledMap,
}

fn source_error(e: impl std::fmt::Display) -> CoprocError {
    CoprocError::Source(e.to_string())
}

impl<'a> RecordingReplay<'a> {
    pub fn new(
        rec: &'a Recording,
        segmenter: Segmenter,
        options: &ReplayOptions,
    ) -> Result<RecordingReplay<'a>, CoprocError> {
        let observer = FrameObserver::new(rec, &options.map).map_err(source_error)?;
        let cs = options.map.cell_size_m;
        let mut robot = Vec::with_capacity(rec.camera_times.len());
        let mut last = None;
        for &t in &rec.camera_times {
            if let Some(p) = rec.world_from_base(t) {
                let v = p.translation.vector;
                let cell = match (
                    cell_from_metres(v.x, 0.0, cs),
                    cell_from_metres(v.y, 0.0, cs),
                ) {
                    (Ok(x), Ok(y)) => CellCoord::new(x, y),
                    _ => {
                        return Err(CoprocError::Source(format!(
                            "{}: pose at t = {t} s ({:.1}, {:.1}) m is outside the cell range",
                            rec.root.display(),
                            v.x,
                            v.y
                        )))
                    }
                };
                let (_, _, yaw) = p.rotation.euler_angles();
                last = Some((cell, (yaw * 1000.0).round() as i16));
            }
            robot.push(last);
        }
        let Some(first) = robot.iter().flatten().next().copied() else {
            return Err(CoprocError::Source(format!(
                "{}: the poses cover none of the camera frames",
                rec.root.display()
            )));
        };
        let robot = robot.into_iter().map(|r| r.unwrap_or(first)).collect();
        Ok(RecordingReplay {
            rec,
            segmenter,
            observer,
            robot,
            goal_ahead: options.goal_ahead,
            host_map: TiledMap::new(cs, trackletmapper_core::wire::profile::GRID_CONFIG),
        })
    }
}

/// The coprocessor's window (through the host's mirror of it) against the `map` stage's
/// fusion of the same samples: `(cells compared, cells that differ)` over every cell the
/// window holds. A cell differs only if it left the window and came back (the window
/// forgot it, the global map did not).
pub fn compare_window(mirror: &super::mirror::Mirror, host: &TiledMap) -> (usize, usize) {
    let (mut compared, mut differing) = (0, 0);
    for (cell, state) in mirror.grid().cells() {
        match host.cell(cell) {
            Some(h) => {
                compared += 1;
                differing += usize::from(h.state != state);
            }
            None => differing += usize::from(state.count != 0),
        }
    }
    (compared, differing)
}

impl FrameSource for RecordingReplay<'_> {
    fn frame_count(&self) -> usize {
        self.rec.camera_times.len()
    }

    fn frame(&mut self, i: usize) -> Result<Frame, CoprocError> {
        let cam = &self.rec.calibration.camera;
        let (w, h) = (cam.width as usize, cam.height as usize);
        let image = self.rec.image(i).map_err(source_error)?;
        let probs = self
            .segmenter
            .predict(&[image.as_raw().as_slice()], w, h)
            .map_err(source_error)?;
        let Some(p) = probs.first() else {
            return Err(CoprocError::Source(format!(
                "the model gave no output for frame {i}"
            )));
        };
        let result = self
            .observer
            .observe(i, &image, &p.data)
            .map_err(source_error)?;
        let (robot, yaw_mrad) = self.robot.get(i).copied().unwrap_or_default();
        Ok(Frame {
            robot,
            yaw_mrad,
            observations: result
                .observations
                .cells
                .iter()
                .map(|c| CellObservation {
                    cell: c.cell,
                    probs: c.codes(),
                })
                .collect(),
        })
    }

    fn streamed(&mut self, observations: &[CellObservation]) {
        for o in observations {
            self.host_map.fuse_codes(o.cell, &o.probs, None);
        }
    }

    fn goal(&self, i: usize, _robot: CellCoord, origin: CellCoord) -> CellCoord {
        let last = self.robot.len().saturating_sub(1);
        let (g, _) = self
            .robot
            .get((i + self.goal_ahead).min(last))
            .copied()
            .unwrap_or_default();
        CellCoord::new(
            g.x.clamp(origin.x + 1, origin.x + MAP_W as i32 - 2),
            g.y.clamp(origin.y + 1, origin.y + MAP_H as i32 - 2),
        )
    }
}
