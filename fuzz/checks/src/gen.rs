//! Input generators shared by the checks: floats that are usually sane and sometimes
//! wild (NaN, ±inf, huge, subnormal), and wire messages covering every variant.
use arbitrary::{Result, Unstructured};
use trackletmapper_core::grid::CellCoord;

/// A float in `[lo, hi]` most of the time, otherwise any bit pattern or a special value.
pub fn f32_in(u: &mut Unstructured<'_>, lo: f32, hi: f32) -> Result<f32> {
    Ok(match u.int_in_range(0u8..=15)? {
        0 => f32::from_bits(u.arbitrary()?),
        1 => *u.choose(&[
            f32::NAN,
            f32::INFINITY,
            f32::NEG_INFINITY,
            0.0,
            -0.0,
            f32::MAX,
            f32::MIN,
            f32::MIN_POSITIVE,
            1e-30,
            -1e-30,
            1e30,
            -1e30,
        ])?,
        2 => {
            // Exact 1/16 steps: hits pixel centres and edges exactly.
            let steps = ((hi - lo) * 16.0).clamp(0.0, 1e6) as i32;
            lo.floor() + u.int_in_range(0..=steps)? as f32 / 16.0
        }
        _ => {
            let t = f32::from(u.arbitrary::<u16>()?) / f32::from(u16::MAX);
            lo + (hi - lo) * t
        }
    })
}

/// A float in `[lo, hi]` (never special).
pub fn f32_sane(u: &mut Unstructured<'_>, lo: f32, hi: f32) -> Result<f32> {
    let t = f32::from(u.arbitrary::<u16>()?) / f32::from(u16::MAX);
    Ok(lo + (hi - lo) * t)
}

/// A cell coordinate near `around` most of the time, otherwise anywhere in `i32`.
pub fn cell_near(u: &mut Unstructured<'_>, around: CellCoord, spread: i32) -> Result<CellCoord> {
    if u.ratio(1u8, 8u8)? {
        return Ok(CellCoord::new(u.arbitrary()?, u.arbitrary()?));
    }
    let dx = u.int_in_range(-spread..=spread)?;
    let dy = u.int_in_range(-spread..=spread)?;
    Ok(CellCoord::new(
        around.x.saturating_add(dx),
        around.y.saturating_add(dy),
    ))
}

/// An origin: usually small, sometimes at the edges of `i32` (window arithmetic overflow).
pub fn origin(u: &mut Unstructured<'_>) -> Result<CellCoord> {
    let pick = |u: &mut Unstructured<'_>| -> Result<i32> {
        Ok(match u.int_in_range(0u8..=5)? {
            0 => i32::MAX - u.int_in_range(0..=40)?,
            1 => i32::MIN + u.int_in_range(0..=40)?,
            2 => u.arbitrary()?,
            _ => u.int_in_range(-50..=50)?,
        })
    };
    Ok(CellCoord::new(pick(u)?, pick(u)?))
}

use trackletmapper_core::wire::{
    CellChunk, CellEncoder, CellObservation, CellReadback, ObservationBatch, PathChunk, PlanStatus,
    PlanSummary, Region, Request, RequestFrame, Response, ResponseFrame, Stats, TileReply,
    TileRequest, WindowState, WireError, MAX_BATCH_CELLS, MAX_CHUNK_BYTES, MAX_PATH_CHUNK,
    MAX_TILE_CELLS,
};

/// Window side of the cell chunks [`request`] makes (the firmware target's coprocessor).
pub const CHUNK_WINDOW: u16 = 16;

/// A cell chunk for a `CHUNK_WINDOW`² window: half the time the first chunk of a
/// well-formed frame (random cells in row order, coded by the host's encoder, so the
/// decoder's deep paths are reached), else arbitrary bits and counts.
pub fn cell_chunk(u: &mut Unstructured<'_>) -> Result<CellChunk> {
    const W: usize = CHUNK_WINDOW as usize;
    let last = CHUNK_WINDOW - 1;
    if u.arbitrary()? {
        let mut cells = Vec::new();
        let (mut x, mut y) = (0u16, 0u16);
        for _ in 0..u.int_in_range(1..=64)? {
            match u.int_in_range(0u8..=3)? {
                0 => {
                    y += u.int_in_range(1..=3)?;
                    x = u.int_in_range(0..=last)?;
                }
                1 => x += u.int_in_range(2..=9)?,
                _ => x += 1,
            }
            if x > last || y > last {
                break;
            }
            cells.push((x, y, u.arbitrary::<[u8; 4]>()?));
        }
        let mut first = None;
        let capacity = u.int_in_range(21..=MAX_CHUNK_BYTES)?;
        let _ = CellEncoder::<W, W, 4>::new().encode_frame(&cells, capacity, |c| {
            first.get_or_insert(c);
        });
        if let Some(c) = first {
            return Ok(c);
        }
    }
    let mut bits = heapless::Vec::new();
    for _ in 0..u.int_in_range(0..=MAX_CHUNK_BYTES)? {
        let _ = bits.push(u.arbitrary()?);
    }
    Ok(CellChunk {
        start: u.arbitrary()?,
        cells: u.arbitrary()?,
        bits,
    })
}

fn cell(u: &mut Unstructured<'_>) -> Result<CellCoord> {
    Ok(CellCoord::new(u.arbitrary()?, u.arbitrary()?))
}

/// Any request (every variant reachable; collections up to their capacity).
pub fn request(u: &mut Unstructured<'_>) -> Result<Request> {
    Ok(match u.int_in_range(0u8..=11)? {
        0 => Request::Hello {
            // Mostly this version, so that a session opens and the handlers are reached.
            version: if u.ratio(3u8, 4u8)? {
                trackletmapper_core::wire::PROTOCOL_VERSION
            } else {
                u.arbitrary()?
            },
            capabilities: u.arbitrary()?,
        },
        1 => Request::SetOrigin { origin: cell(u)? },
        2 => Request::Pose {
            cell: cell(u)?,
            yaw_mrad: u.arbitrary()?,
        },
        3 => {
            let mut cells = heapless::Vec::new();
            for _ in 0..u.int_in_range(0..=MAX_BATCH_CELLS)? {
                let _ = cells.push(CellObservation {
                    cell: cell(u)?,
                    probs: u.arbitrary()?,
                });
            }
            Request::Observe(ObservationBatch { cells })
        }
        4 => Request::Plan {
            start: if u.arbitrary()? { Some(cell(u)?) } else { None },
            goal: cell(u)?,
        },
        5 => Request::PathChunk {
            plan_id: u.arbitrary()?,
            offset: u.arbitrary()?,
        },
        6 => Request::Tile(TileRequest {
            x0: u.arbitrary()?,
            y0: u.arbitrary()?,
            w: u.arbitrary()?,
            h: u.arbitrary()?,
        }),
        7 => Request::Digest(Region {
            x0: u.arbitrary()?,
            y0: u.arbitrary()?,
            w: u.arbitrary()?,
            h: u.arbitrary()?,
        }),
        8 => Request::Stats,
        9 => Request::Reset,
        10 => Request::Diagnostics,
        _ => Request::Cells(cell_chunk(u)?),
    })
}

pub fn request_frame(u: &mut Unstructured<'_>) -> Result<RequestFrame> {
    Ok(RequestFrame {
        seq: u.arbitrary()?,
        request: request(u)?,
    })
}

fn plan_status(u: &mut Unstructured<'_>) -> Result<PlanStatus> {
    Ok(*u.choose(&[
        PlanStatus::Found,
        PlanStatus::OutOfWindow,
        PlanStatus::StartBlocked,
        PlanStatus::GoalBlocked,
        PlanStatus::NoPath,
        PlanStatus::TooLong,
        PlanStatus::Failed,
    ])?)
}

fn wire_error(u: &mut Unstructured<'_>) -> Result<WireError> {
    Ok(match u.int_in_range(0u8..=10)? {
        0 => WireError::BadCrc,
        1 => WireError::BadFraming,
        2 => WireError::Oversize,
        3 => WireError::Undecodable,
        4 => WireError::VersionMismatch {
            supported: u.arbitrary()?,
        },
        5 => WireError::NoSession,
        6 => WireError::BadRegion,
        7 => WireError::NoSuchPlan,
        8 => WireError::BadChunk,
        9 => WireError::NoFrame,
        _ => WireError::Unsupported,
    })
}

/// Any response (every variant reachable; collections up to their capacity).
pub fn response(u: &mut Unstructured<'_>) -> Result<Response> {
    Ok(match u.int_in_range(0u8..=10)? {
        0 => Response::Hello {
            version: u.arbitrary()?,
            capabilities: u.arbitrary()?,
            width: u.arbitrary()?,
            height: u.arbitrary()?,
            classes: u.arbitrary()?,
            max_path: u.arbitrary()?,
            origin: cell(u)?,
            window: u.arbitrary()?,
            max_chunk: u.arbitrary()?,
            hold_payload: u.arbitrary()?,
        },
        1 => Response::Ack,
        2 => Response::Observed {
            fused: u.arbitrary()?,
            outside: u.arbitrary()?,
        },
        3 => Response::Plan(PlanSummary {
            plan_id: u.arbitrary()?,
            status: plan_status(u)?,
            cost: u.arbitrary()?,
            len: u.arbitrary()?,
            start: cell(u)?,
            goal: cell(u)?,
        }),
        4 => {
            let mut moves = heapless::Vec::new();
            for _ in 0..u.int_in_range(0..=MAX_PATH_CHUNK)? {
                let _ = moves.push(u.arbitrary()?);
            }
            Response::PathChunk(PathChunk {
                plan_id: u.arbitrary()?,
                offset: u.arbitrary()?,
                moves,
            })
        }
        5 => {
            let mut cells = heapless::Vec::new();
            for _ in 0..u.int_in_range(0..=MAX_TILE_CELLS)? {
                let c = if u.arbitrary()? {
                    Some(CellReadback {
                        evidence: u.arbitrary()?,
                        count: u.arbitrary()?,
                    })
                } else {
                    None
                };
                let _ = cells.push(c);
            }
            Response::Tile(TileReply {
                x0: u.arbitrary()?,
                y0: u.arbitrary()?,
                w: u.arbitrary()?,
                h: u.arbitrary()?,
                cells,
            })
        }
        6 => Response::Digest {
            crc: u.arbitrary()?,
            cells: u.arbitrary()?,
            observed: u.arbitrary()?,
        },
        7 => Response::Stats(Stats {
            frames_ok: u.arbitrary()?,
            frames_rejected: u.arbitrary()?,
            rejected_crc: u.arbitrary()?,
            rejected_cobs: u.arbitrary()?,
            rejected_oversize: u.arbitrary()?,
            rejected_undecodable: u.arbitrary()?,
            duplicates: u.arbitrary()?,
            cells_fused: u.arbitrary()?,
            cells_outside: u.arbitrary()?,
            plans: u.arbitrary()?,
            queue_depth: u.arbitrary()?,
            buffered: u.arbitrary()?,
            chunks: u.arbitrary()?,
            chunks_refused: u.arbitrary()?,
        }),
        8 => Response::Diagnostics {
            stack_used: u.arbitrary()?,
            stack_size: u.arbitrary()?,
            busy_ticks: u.arbitrary()?,
            tick_hz: u.arbitrary()?,
            busy_cells: u.arbitrary()?,
        },
        9 => Response::Window(WindowState {
            next: u.arbitrary()?,
            sack: u.arbitrary()?,
        }),
        _ => Response::Error(wire_error(u)?),
    })
}

pub fn response_frame(u: &mut Unstructured<'_>) -> Result<ResponseFrame> {
    Ok(ResponseFrame {
        ack: if u.arbitrary()? {
            Some(u.arbitrary()?)
        } else {
            None
        },
        response: response(u)?,
    })
}
