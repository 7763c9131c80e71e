//! Stable-CI fuzz smoke: the properties of every cargo-fuzz target (`fuzz/checks`) over the
//! committed seed corpora (`fuzz/corpus/<target>/`) plus a bounded number of seeded random
//! inputs, so a regression fails `cargo test --workspace` without a nightly toolchain.
use trackletmapper_fuzz_checks::{smoke, TARGETS};

/// Random inputs per target (each up to 1 KiB): keeps the whole smoke to a few seconds.
const RANDOM_CASES: usize = 2000;

#[test]
fn fuzz_corpora_and_random_inputs_hold_every_property() {
    for (i, (name, check)) in TARGETS.iter().enumerate() {
        let n = smoke::run_corpus(name, *check);
        assert!(n > 0, "no committed corpus for fuzz target {name}");
        smoke::run_random(*check, 0xF022_0000 + i as u64, RANDOM_CASES, 1024);
    }
}
