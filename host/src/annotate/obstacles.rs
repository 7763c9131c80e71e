//! (in progress; contract in annotate/mod.rs)
