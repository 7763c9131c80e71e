//! Stable-toolchain fuzz smoke: every target's committed corpus plus bounded random inputs.
use trackletmapper_fuzz_checks::{smoke, TARGETS};

#[test]
fn corpora_and_random_inputs_hold_every_property() {
    for (i, (name, check)) in TARGETS.iter().enumerate() {
        let n = smoke::run_corpus(name, *check);
        assert!(n > 0, "empty corpus for {name}");
        smoke::run_random(*check, 0x5EED_0000 + i as u64, 300, 512);
    }
}
