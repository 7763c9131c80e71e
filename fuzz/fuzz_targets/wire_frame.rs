#![no_main]
//! See `fuzz/checks/src/wire_frame.rs` for the properties checked.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    trackletmapper_fuzz_checks::wire_frame::check(data);
});
