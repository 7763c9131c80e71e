#![no_main]
//! See `fuzz/checks/src/bag_file.rs` for the properties checked.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    trackletmapper_fuzz_checks::bag_file::check(data);
});
