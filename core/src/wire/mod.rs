//! # wire — the host ↔ map-coprocessor protocol
//!
//! Three layers, each in its own file:
//!
//! * [`messages`]: `serde` types with compile-time maximum sizes (`MaxSize`), encoded
//!   with postcard (varint integers, zig-zag signed, enum tags as varints). The byte layout
//!   is specified in `docs/WIRE.md`.
//! * [`framing`]: `postcard ‖ CRC-32` → COBS → `0x00`; an incremental [`FrameDecoder`]
//!   over a fixed buffer that rejects oversize / bad-CRC / undecodable frames with a typed
//!   [`FrameError`] and resynchronises at the next delimiter.
//! * [`session`]: a selective-repeat receive window with sequence numbers and a response
//!   cache, so that pipelined requests are applied exactly once, in order, and a retried
//!   control request is answered again without being applied twice.
//! * [`cells`]: the v2 coding of a frame's cell observations (row order, predicted
//!   evidence, adaptive Rice codes), about 2.4 bytes a cell instead of 12.
//! * [`digest`]: a CRC-32 over the raw states of a map region, so the host can check the
//!   coprocessor's map against its own without reading it back cell by cell.
//! * [`profile`]: the coprocessor's map / costmap / planner parameters, which the host
//!   mirrors.
//!
//! Nothing here allocates or panics; all buffers are sized by the constants in
//! [`framing`] (`MAX_FRAME` is the largest frame on the wire, delimiter included).

pub mod cells;
pub mod digest;
pub mod framing;
pub mod messages;
pub mod profile;
pub mod session;

pub use cells::{CellDecoder, CellEncoder, CellError, MAX_CHUNK_BYTES};
pub use framing::{
    decode_frame, decode_payload, encode_frame, FrameDecoder, FrameError, MAX_ENCODED, MAX_FRAME,
    MAX_PAYLOAD,
};
pub use messages::*;
pub use session::{ClientSession, Disposition, ServerSession};
