#![no_main]
//! See `fuzz/checks/src/map_files.rs` for the properties checked.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    trackletmapper_fuzz_checks::map_files::check(data);
});
