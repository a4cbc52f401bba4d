//! The host's monotonic clock, shared by every process on it: message ages are
//! `now − capture_time` across process boundaries.

use iceoryx2_bb_posix::clock::{ClockType, Time};

/// Nanoseconds on `CLOCK_MONOTONIC` (0 if the clock cannot be read).
pub fn monotonic_ns() -> u64 {
    Time::now_with_clock(ClockType::Monotonic)
        .map(|t| t.as_duration().as_nanos() as u64)
        .unwrap_or(0)
}

/// Milliseconds from `then_ns` to now (0 when `then_ns` is in the future or unset).
pub fn age_ms(then_ns: u64) -> f64 {
    if then_ns == 0 {
        return 0.0;
    }
    monotonic_ns().saturating_sub(then_ns) as f64 * 1e-6
}
