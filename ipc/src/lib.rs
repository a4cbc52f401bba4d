//! Wire types and transports between the capture, inference and backend processes:
//! `#[repr(C)]` zero-copy messages over iceoryx2, and an in-process twin with the same
//! interface for single-process runs and tests. Filled by the edge-daemon issue.
