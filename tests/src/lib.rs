//! Shared fixtures for the cross-crate tests in `tests/` and the benchmarks.

pub mod datasets;
pub mod fixtures;
