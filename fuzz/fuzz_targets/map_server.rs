#![no_main]
//! See `fuzz/checks/src/map_server.rs` for the properties checked.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    trackletmapper_fuzz_checks::map_server::check(data);
});
