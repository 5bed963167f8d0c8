//! The bodies of the cargo-fuzz targets in `fuzz_targets/`, as plain
//! functions: each takes the fuzzer's bytes, drives one input surface of the
//! project, and panics only when an invariant is broken. `tests/samples.rs`
//! runs them on sample inputs under a normal `cargo test`. See
//! `docs/fuzzing.md`.

pub mod config;
pub mod operator;
pub mod sim;
