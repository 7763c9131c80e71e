#![no_main]
//! See `fuzz/checks/src/wire_cells.rs` for the properties checked.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    trackletmapper_fuzz_checks::wire_cells::check(data);
});
