#![no_main]
//! See `fuzz/checks/src/bag_message.rs` for the properties checked.
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    trackletmapper_fuzz_checks::bag_message::check(data);
});
