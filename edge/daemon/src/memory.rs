//! The process's memory over a run: resident size next to what the allocator holds in
//! use and free, so a report can tell data that grows from an allocator that keeps
//! freed memory (fragmentation, a high-water mark) — the two look the same in RSS.
//!
//! The allocator's figures come from glibc's `mallinfo2`; on other C libraries only the
//! resident size is sampled.

use crate::report::{MemoryMax, MemoryReport};
use std::time::{Duration, Instant};

/// Samples kept; when full, every other one is dropped and the period doubles, so a run
/// of any length keeps between half and all of this many, evenly spread.
const KEPT: usize = 256;

const MIB: f64 = 1024.0 * 1024.0;

/// One sample, MiB (the allocator's figures `NaN` where unknown).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MemorySample {
    /// Seconds since the trace started.
    pub t_secs: f64,
    /// Resident set size.
    pub rss_mib: f64,
    /// Bytes the program holds: allocated and not freed (heap and mmapped chunks).
    pub in_use_mib: f64,
    /// Bytes the allocator holds free in its arenas (not returned to the system).
    pub free_mib: f64,
    /// Of `in_use_mib`, chunks the allocator mapped on their own (returned on free).
    pub mmapped_mib: f64,
}

/// The resident set size of this process, MiB (from `/proc/self/status`).
pub fn rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmRSS:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

/// `(in use, free, mmapped)` bytes as glibc's allocator counts them, over all arenas.
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
fn allocator_bytes() -> Option<(f64, f64, f64)> {
    // SAFETY: `mallinfo2` takes no arguments, only reads the allocator's counters
    // under its arena locks and returns a plain struct by value.
    let m = unsafe { libc::mallinfo2() };
    let mmapped = m.hblkhd as f64;
    Some((m.uordblks as f64 + mmapped, m.fordblks as f64, mmapped))
}

#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
fn allocator_bytes() -> Option<(f64, f64, f64)> {
    None
}

/// The threshold `rvipe` pins: a 640×480 pyramid's two finest levels (1.2 and 0.3 MB
/// per buffer) are above it.
pub const MMAP_THRESHOLD_BYTES: usize = 256 << 10;

/// Makes glibc's allocator serve every allocation of `bytes` or more with its own
/// mapping, returned to the system when freed. By default the threshold moves up to
/// the largest chunk freed so far (up to 32 MiB), after which image-sized buffers come
/// from the arenas, whose freed space other allocations fragment and which then stay
/// resident: a process's memory rises in steps that do not come back. Returns whether
/// the allocator took the setting (false on other C libraries).
#[cfg(all(target_os = "linux", target_env = "gnu"))]
#[allow(unsafe_code)]
pub fn pin_mmap_threshold(bytes: usize) -> bool {
    let Ok(value) = libc::c_int::try_from(bytes) else {
        return false;
    };
    // SAFETY: `mallopt` only sets an allocator parameter; M_MMAP_THRESHOLD accepts any
    // value up to 32 MiB on 64-bit (larger ones are refused with 0, not undefined).
    unsafe { libc::mallopt(libc::M_MMAP_THRESHOLD, value) == 1 }
}

/// See the glibc version: other C libraries have no such setting here.
#[cfg(not(all(target_os = "linux", target_env = "gnu")))]
pub fn pin_mmap_threshold(_bytes: usize) -> bool {
    false
}

/// The current sample, `t_secs` 0.
pub fn sample() -> MemorySample {
    let (in_use, free, mmapped) = allocator_bytes().unwrap_or((f64::NAN, f64::NAN, f64::NAN));
    MemorySample {
        t_secs: 0.0,
        rss_mib: rss_mib().unwrap_or(f64::NAN),
        in_use_mib: in_use / MIB,
        free_mib: free / MIB,
        mmapped_mib: mmapped / MIB,
    }
}

/// Memory samples over a run, bounded in number.
#[derive(Debug)]
pub struct MemoryTrace {
    started: Instant,
    every: Duration,
    next_at: Duration,
    samples: Vec<MemorySample>,
}

impl MemoryTrace {
    /// A trace sampled every `every` (at first; see [`KEPT`]).
    pub fn new(every: Duration) -> Self {
        Self {
            started: Instant::now(),
            every,
            next_at: Duration::ZERO,
            samples: Vec::with_capacity(KEPT),
        }
    }

    /// Takes a sample when one is due (cheap otherwise: one clock read).
    pub fn tick(&mut self) {
        self.tick_at(self.started.elapsed());
    }

    /// [`Self::tick`] at `now` since the start.
    fn tick_at(&mut self, now: Duration) {
        if now < self.next_at {
            return;
        }
        if self.samples.len() == KEPT {
            let mut k = 0;
            self.samples.retain(|_| {
                k += 1;
                k % 2 == 1
            });
            self.every *= 2;
        }
        self.samples.push(MemorySample {
            t_secs: now.as_secs_f64(),
            ..sample()
        });
        self.next_at = now + self.every;
    }

    /// The samples kept, oldest first.
    pub fn samples(&self) -> &[MemorySample] {
        &self.samples
    }

    /// The samples for a report: `[t_s, rss, in_use, free, mmapped]` each (MiB, one
    /// decimal; `None` where unknown), the last and the largest.
    pub fn report(&self) -> MemoryReport {
        let round = |v: f64| v.is_finite().then(|| (v * 10.0).round() / 10.0);
        let row = |s: &MemorySample| {
            [
                Some((s.t_secs * 10.0).round() / 10.0),
                round(s.rss_mib),
                round(s.in_use_mib),
                round(s.free_mib),
                round(s.mmapped_mib),
            ]
        };
        let max = |f: fn(&MemorySample) -> f64| {
            round(self.samples.iter().map(f).fold(f64::NAN, f64::max))
        };
        MemoryReport {
            period_s: self.every.as_secs_f64(),
            columns: ["t_s", "rss_mib", "in_use_mib", "free_mib", "mmapped_mib"]
                .map(String::from)
                .to_vec(),
            samples: self.samples.iter().map(row).collect(),
            last: self.samples.last().map(row),
            max: MemoryMax {
                rss_mib: max(|s| s.rss_mib),
                in_use_mib: max(|s| s.in_use_mib),
                free_mib: max(|s| s.free_mib),
            },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sample_sees_this_process_and_a_large_allocation() {
        let before = sample();
        assert!(before.rss_mib > 0.0, "{before:?}");
        let block = vec![1u8; 64 << 20];
        let during = sample();
        // 64 MiB more, less what tests running beside this one freed meanwhile (the
        // threshold test's 8 MiB blocks, a few buffers).
        if before.in_use_mib.is_finite() {
            assert!(
                during.in_use_mib - before.in_use_mib > 40.0,
                "{before:?} → {during:?}"
            );
        }
        assert!(
            during.rss_mib - before.rss_mib > 40.0,
            "{before:?} → {during:?}"
        );
        drop(block);
    }

    #[test]
    fn the_trace_stays_bounded_and_spread_over_the_run() {
        let mut t = MemoryTrace::new(Duration::from_secs(1));
        let end = 3 * KEPT as u64;
        for second in 0..end {
            t.tick_at(Duration::from_secs(second));
        }
        let s = t.samples();
        assert!(s.len() <= KEPT && s.len() >= KEPT / 2, "{}", s.len());
        assert_eq!(s[0].t_secs, 0.0);
        // Full twice: the period doubled twice, and the newest is one period old at most.
        assert_eq!(t.every, Duration::from_secs(4));
        assert!(s[s.len() - 1].t_secs >= (end - 4) as f64);
        let gaps: Vec<f64> = s.windows(2).map(|w| w[1].t_secs - w[0].t_secs).collect();
        assert!(gaps.iter().all(|&g| g <= 4.0), "{gaps:?}");
        let r = t.report();
        assert_eq!(r.samples.len(), s.len());
        assert!(r.max.rss_mib.is_some_and(|m| m > 0.0));
    }

    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    #[test]
    fn a_pinned_threshold_maps_large_blocks_on_their_own() {
        // Freeing a mapped 8 MiB block lifts glibc's moving threshold to 8 MiB: a
        // 4 MiB block would then come from an arena. Pinned at 1 MiB, it is mapped.
        drop(std::hint::black_box(vec![1u8; 8 << 20]));
        assert!(pin_mmap_threshold(1 << 20));
        let block = std::hint::black_box(vec![1u8; 4 << 20]);
        let s = sample();
        assert!(s.mmapped_mib >= 4.0, "{s:?}");
        drop(block);
        assert!(!pin_mmap_threshold(usize::MAX));
    }
}
