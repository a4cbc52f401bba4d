//! Shared fixtures for the cross-crate tests in `tests/` and the benchmarks.

pub mod fixtures;
