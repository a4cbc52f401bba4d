//! The edge daemon's three stages — capture, inference, backend — each a loop in its
//! own process over iceoryx2 (`rvipe capture | infer | backend`), plus what they share:
//! the per-stage meter behind the published [`StatsMessage`]s and systemd's notify
//! protocol.
//!
//! Scheduling: capture never blocks (frames are newest-wins), inference takes the
//! newest frame, the backend takes features in order from a small queue whose oldest
//! entry is overwritten when it is full. Every message carries its capture time; a
//! stage skips (and counts) input older than its budget.

pub mod backend;
pub mod capture;
pub mod infer;
pub mod mapper;
pub mod notify;

use crate::report::Percentiles;
use rvipe_ipc::StatsMessage;
use rvipe_ipc::clock::monotonic_ns;
use rvipe_slam::tracker::{KeyframePart, KeyframeSplit};
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Samples kept for the run's percentiles (the oldest are overwritten: bounded memory).
const KEPT: usize = 4096;

/// A bounded ring of recent samples.
#[derive(Debug, Clone)]
pub struct Recent {
    values: Vec<f64>,
    next: usize,
}

impl Default for Recent {
    fn default() -> Self {
        Self {
            values: Vec::with_capacity(KEPT),
            next: 0,
        }
    }
}

impl Recent {
    /// Adds a sample.
    pub fn push(&mut self, v: f64) {
        if self.values.len() < KEPT {
            self.values.push(v);
        } else {
            self.values[self.next] = v;
        }
        self.next = (self.next + 1) % KEPT;
    }

    /// Count, median and 99th percentile of the kept samples.
    pub fn summary(&self) -> Percentiles {
        Percentiles::of(&mut self.values.clone())
    }

    fn quantiles(&self, since: usize) -> (f32, f32) {
        let mut v: Vec<f64> = if since >= self.values.len() {
            self.values.clone()
        } else {
            // The newest `since` samples (`next` follows the newest).
            let n = self.values.len();
            (0..since)
                .map(|k| self.values[(self.next + n - 1 - k) % n])
                .collect()
        };
        if v.is_empty() {
            return (0.0, 0.0);
        }
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() as f64 * q) as usize).min(v.len() - 1)] as f32;
        (at(0.5), at(0.99))
    }
}

/// Per part of the keyframe work (the tracker's [`KeyframePart`]s, then any the
/// caller adds, such as writing the trajectory), the milliseconds of recent keyframes.
#[derive(Debug, Default)]
pub struct SplitStats {
    parts: Vec<(&'static str, Recent, f64)>,
    keyframes: usize,
}

impl SplitStats {
    /// One keyframe's split from the tracker.
    pub fn push(&mut self, split: &KeyframeSplit) {
        self.keyframes += 1;
        for part in KeyframePart::ALL {
            self.add(part.name(), split.ms(part));
        }
    }

    /// Milliseconds of a part named `name` (created on first use).
    pub fn add(&mut self, name: &'static str, ms: f64) {
        let k = match self.parts.iter().position(|p| p.0 == name) {
            Some(k) => k,
            None => {
                self.parts.push((name, Recent::default(), 0.0));
                self.parts.len() - 1
            }
        };
        let part = &mut self.parts[k];
        part.1.push(ms);
        part.2 += ms;
    }

    /// Per part, its percentiles and its mean over every keyframe timed (so the means
    /// add up to the mean keyframe's work).
    pub fn summary(&self) -> BTreeMap<String, Percentiles> {
        let n = self.keyframes.max(1) as f64;
        let parts = self.parts.iter().map(|(name, recent, sum)| {
            let s = Percentiles {
                mean_ms: Some(sum / n),
                ..recent.summary()
            };
            (name.to_string(), s)
        });
        parts.collect()
    }
}

/// A stage's counters over its whole run, its work per input and the inputs' age at
/// the end of it (milliseconds).
#[derive(Debug, Clone, serde::Serialize)]
pub struct StageReport {
    /// Inputs processed.
    pub processed: u64,
    /// Inputs skipped as older than the stage's budget.
    pub skipped_stale: u64,
    /// Sequence gaps: inputs that never reached the stage.
    pub dropped: u64,
    /// Messages whose header did not describe their payload.
    pub rejected: u64,
    /// Inputs whose processing failed.
    pub errors: u64,
    /// Seconds since the stage started.
    pub seconds: f64,
    /// Work per input.
    pub work: Percentiles,
    /// Input age when its work finished.
    pub age: Percentiles,
}

/// One stage's counters, latencies and input ages, turned into a [`StatsMessage`]
/// about once a second.
#[derive(Debug)]
pub struct Meter {
    message: StatsMessage,
    started: Instant,
    period_start: Instant,
    period_count: usize,
    /// Work per input, milliseconds.
    pub work_ms: Recent,
    /// Input age when its work finished, milliseconds.
    pub age_ms: Recent,
}

impl Meter {
    /// A meter for `stage`.
    pub fn new(stage: &str) -> Self {
        let mut message = StatsMessage::named(stage);
        message.pid = std::process::id();
        Self {
            message,
            started: Instant::now(),
            period_start: Instant::now(),
            period_count: 0,
            work_ms: Recent::default(),
            age_ms: Recent::default(),
        }
    }

    /// The counters (processed, skipped, dropped, rejected, errors, keyframes, queue).
    pub fn counts(&mut self) -> &mut StatsMessage {
        &mut self.message
    }

    /// One input processed: its work and its age at the end, milliseconds.
    pub fn processed(&mut self, work_ms: f64, age_ms: f64) {
        self.message.processed += 1;
        self.period_count += 1;
        self.work_ms.push(work_ms);
        self.age_ms.push(age_ms);
    }

    /// A snapshot when a second has passed since the last one.
    pub fn due(&mut self) -> Option<StatsMessage> {
        let dt = self.period_start.elapsed();
        (dt >= Duration::from_secs(1)).then(|| self.snapshot())
    }

    /// The current counters, with rates and percentiles over the period since the
    /// last snapshot.
    pub fn snapshot(&mut self) -> StatsMessage {
        let dt = self.period_start.elapsed().as_secs_f64().max(1e-9);
        let m = &mut self.message;
        m.time_ns = monotonic_ns();
        m.uptime_s = self.started.elapsed().as_secs_f64();
        m.fps = (self.period_count as f64 / dt) as f32;
        if self.period_count > 0 {
            (m.work_p50_ms, m.work_p99_ms) = self.work_ms.quantiles(self.period_count);
            (m.age_p50_ms, m.age_p99_ms) = self.age_ms.quantiles(self.period_count);
        }
        self.period_start = Instant::now();
        self.period_count = 0;
        *m
    }

    /// The whole run for a report.
    pub fn report(&self) -> StageReport {
        let m = &self.message;
        StageReport {
            processed: m.processed,
            skipped_stale: m.skipped_stale,
            dropped: m.dropped,
            rejected: m.rejected,
            errors: m.errors,
            seconds: self.started.elapsed().as_secs_f64(),
            work: self.work_ms.summary(),
            age: self.age_ms.summary(),
        }
    }
}

/// A stage's budget: input older than `max_age_ms` at intake is skipped (0: never).
pub fn too_old(capture_time_ns: u64, max_age_ms: f64) -> bool {
    max_age_ms > 0.0 && rvipe_ipc::clock::age_ms(capture_time_ns) > max_age_ms
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recent_keeps_a_bounded_window_and_its_quantiles() {
        let mut r = Recent::default();
        for k in 0..(KEPT + 10) {
            r.push(k as f64);
        }
        assert_eq!(r.values.len(), KEPT);
        // The newest 100 samples are KEPT-90 ..= KEPT+9.
        let (p50, p99) = r.quantiles(100);
        assert_eq!((p50, p99), ((KEPT - 40) as f32, (KEPT + 9) as f32));
        let mut m = Meter::new("test");
        m.processed(2.0, 5.0);
        m.counts().rejected += 1;
        let s = m.snapshot();
        assert_eq!((s.processed, s.rejected, s.work_p50_ms), (1, 1, 2.0));
        assert_eq!(s.stage_name(), "test");
    }
}
