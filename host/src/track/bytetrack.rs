//! ByteTrack. (Contract: see `track/mod.rs`; implementation in progress.)
