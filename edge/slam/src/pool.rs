//! Buffers kept for reuse that give back what a run stopped needing.
//!
//! A plain free list keeps its high-water mark: one burst (a slow camera holding twenty
//! frames for the next keyframe, a mapping queue running deep) leaves its buffers
//! there for the rest of the run, and a process's memory rises in steps each time a
//! burst is deeper than any before. [`SparePool`] tracks the fewest buffers it held
//! between two [`SparePool::trim`] calls (its low-water mark): buffers that were never
//! taken over the last [`TRIM_PERIODS`] periods are dropped, all but a margin.

/// Periods a buffer must stay unused before it is dropped.
pub const TRIM_PERIODS: usize = 8;

/// A free list of `T` with a low-water mark per period.
#[derive(Debug, Clone)]
pub struct SparePool<T> {
    items: Vec<T>,
    /// Most items kept (more given back are dropped).
    capacity: usize,
    /// Items kept untaken through each of the last periods, newest at `next - 1`.
    unused: [usize; TRIM_PERIODS],
    next: usize,
    /// The fewest items held since the current period began.
    low: usize,
}

impl<T> SparePool<T> {
    /// An empty pool that keeps at most `capacity` items.
    pub fn new(capacity: usize) -> Self {
        Self {
            items: Vec::new(),
            capacity,
            unused: [0; TRIM_PERIODS],
            next: 0,
            low: 0,
        }
    }

    /// Items held now.
    pub fn len(&self) -> usize {
        self.items.len()
    }

    /// Whether the pool holds nothing.
    pub fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    /// An item, if one is held.
    pub fn take(&mut self) -> Option<T> {
        let item = self.items.pop();
        self.low = self.low.min(self.items.len());
        item
    }

    /// Keeps `item` for reuse unless the pool is full (then it is dropped).
    pub fn give(&mut self, item: T) {
        if self.items.len() < self.capacity {
            self.items.push(item);
        }
    }

    /// Ends a period: drops the items left untaken through each of the last
    /// [`TRIM_PERIODS`] periods, but `margin`; returns how many were dropped.
    pub fn trim(&mut self, margin: usize) -> usize {
        self.unused[self.next] = self.low;
        self.next = (self.next + 1) % TRIM_PERIODS;
        let idle = self.unused.iter().copied().min().unwrap_or(0);
        let drop = idle.saturating_sub(margin);
        self.items
            .truncate(self.items.len() - drop.min(self.items.len()));
        // The dropped ones were among those untaken in every period counted.
        for u in self.unused.iter_mut() {
            *u -= drop.min(*u);
        }
        self.low = self.items.len();
        drop
    }
}

impl<T: Default> SparePool<T> {
    /// An item: a held one, else a new empty one.
    pub fn take_or_default(&mut self) -> T {
        self.take().unwrap_or_default()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_burst_is_given_back_after_the_idle_periods_and_steady_use_is_kept() {
        let mut pool = SparePool::new(100);
        // Steady use: 5 items out and back each period.
        let cycle = |pool: &mut SparePool<Vec<u8>>, used: usize| {
            let out: Vec<_> = (0..used).map(|_| pool.take_or_default()).collect();
            out.into_iter().for_each(|v| pool.give(v));
            pool.trim(2)
        };
        for _ in 0..20 {
            assert_eq!(cycle(&mut pool, 5), 0);
        }
        assert_eq!(pool.len(), 5);
        // A burst of 20, then steady again: the 15 extra stay for TRIM_PERIODS periods
        // (all but the margin of 2 are dropped then), the 5 in use are never dropped.
        cycle(&mut pool, 20);
        assert_eq!(pool.len(), 20);
        let mut dropped = 0;
        for k in 0..TRIM_PERIODS {
            dropped += cycle(&mut pool, 5);
            if k + 1 < TRIM_PERIODS {
                assert_eq!(pool.len(), 20, "period {k}");
            }
        }
        assert_eq!((dropped, pool.len()), (13, 7));
        for _ in 0..30 {
            assert_eq!(cycle(&mut pool, 5), 0);
            assert_eq!(pool.len(), 7);
        }
    }

    #[test]
    fn a_full_pool_drops_what_is_given_back() {
        let mut pool = SparePool::new(2);
        (0..4).for_each(|k| pool.give(k));
        assert_eq!(pool.len(), 2);
        assert_eq!(
            (pool.take(), pool.take(), pool.take()),
            (Some(1), Some(0), None)
        );
        assert!(pool.is_empty());
    }
}
