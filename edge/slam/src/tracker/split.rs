//! Where a keyframe's work goes: the time each part of a keyframe's commit took, read
//! from a clock the caller hands in ([`super::Tracker::set_clock`]; the tracker has none of
//! its own and times nothing without one).

/// A monotonic clock in nanoseconds (e.g. `CLOCK_MONOTONIC`).
pub type Clock = fn() -> u64;

/// The parts of a keyframe's commit, in the order they run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyframePart {
    /// Its features, depth prior and the push into the window.
    Insert,
    /// Its neighbour, co-visibility, proximity and anchor links.
    Link,
    /// Anchors put in front of the window and taken out again.
    Anchors,
    /// The flow refreshes of the newest edges (both rounds).
    Refresh,
    /// The BA solves (both rounds).
    Solve,
    /// The frames' second edges and their poses solved again (`bracket_frames`).
    Frames,
    /// The oldest keyframe leaving the window: its stability, its frames' final poses,
    /// the anchor kept.
    Slide,
    /// The warm-up solve, the focal sweep and the one-off rotation check.
    Warmup,
}

impl KeyframePart {
    /// Every part, in order.
    pub const ALL: [Self; 8] = [
        Self::Insert,
        Self::Link,
        Self::Anchors,
        Self::Refresh,
        Self::Solve,
        Self::Frames,
        Self::Slide,
        Self::Warmup,
    ];

    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            Self::Insert => "insert",
            Self::Link => "link",
            Self::Anchors => "anchors",
            Self::Refresh => "refresh",
            Self::Solve => "solve",
            Self::Frames => "frames",
            Self::Slide => "slide",
            Self::Warmup => "warmup",
        }
    }
}

/// Milliseconds each part of one keyframe's commit took.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct KeyframeSplit {
    ms: [f64; KeyframePart::ALL.len()],
}

impl KeyframeSplit {
    /// Milliseconds of `part`.
    pub fn ms(&self, part: KeyframePart) -> f64 {
        self.ms[part as usize]
    }

    /// Milliseconds of every part together.
    pub fn total_ms(&self) -> f64 {
        self.ms.iter().sum()
    }
}

/// The laps of the keyframe being committed.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct SplitTimer {
    clock: Option<Clock>,
    last_ns: u64,
    current: KeyframeSplit,
    /// The last keyframe's split, once one was timed.
    done: Option<KeyframeSplit>,
}

impl SplitTimer {
    pub(super) fn start(&mut self) {
        if let Some(now) = self.clock {
            self.last_ns = now();
            self.current = KeyframeSplit::default();
        }
    }

    /// The time since the previous lap goes to `part`.
    pub(super) fn lap(&mut self, part: KeyframePart) {
        if let Some(now) = self.clock {
            let t = now();
            self.current.ms[part as usize] += t.saturating_sub(self.last_ns) as f64 * 1e-6;
            self.last_ns = t;
        }
    }

    pub(super) fn finish(&mut self) {
        if self.clock.is_some() {
            self.done = Some(self.current);
        }
    }
}

impl SplitTimer {
    /// A timer reading `clock` (none: nothing is timed).
    pub(super) fn with_clock(clock: Option<Clock>) -> Self {
        Self {
            clock,
            ..Self::default()
        }
    }

    /// The newest finished keyframe's split.
    pub(super) fn done(&self) -> Option<KeyframeSplit> {
        self.done
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::atomic::{AtomicU64, Ordering};

    static NOW: AtomicU64 = AtomicU64::new(0);

    /// A clock that moves 1 ms per reading.
    fn ticking() -> u64 {
        NOW.fetch_add(1_000_000, Ordering::Relaxed)
    }

    #[test]
    fn laps_go_to_their_parts_and_nothing_is_timed_without_a_clock() {
        let mut t = SplitTimer::default();
        t.start();
        t.lap(KeyframePart::Refresh);
        t.finish();
        assert_eq!(t.done, None);
        t.clock = Some(ticking);
        t.start();
        t.lap(KeyframePart::Refresh);
        t.lap(KeyframePart::Solve);
        t.lap(KeyframePart::Refresh);
        t.finish();
        let split = t.done.unwrap_or_default();
        assert_eq!(split.ms(KeyframePart::Refresh), 2.0);
        assert_eq!(split.ms(KeyframePart::Solve), 1.0);
        assert_eq!(split.ms(KeyframePart::Insert), 0.0);
        assert_eq!(split.total_ms(), 3.0);
    }
}
