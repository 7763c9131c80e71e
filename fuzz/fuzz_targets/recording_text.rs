#![no_main]
//! See `fuzz/checks/src/recording_text.rs` for the properties checked.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    trackletmapper_fuzz_checks::recording_text::check(data);
});
