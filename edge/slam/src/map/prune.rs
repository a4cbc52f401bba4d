//! Keeping the map bounded: voxels carved away and, past the voxel budget, the least
//! supported ones leave the map after each fusion. The storage keeps its capacity, so a
//! map at its budget stops growing in memory.

use super::VoxelMap;

/// Voxels dropped from a map since it was created (not kept in the saved map).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Dropped {
    /// Their misses outnumbered their keyframes by `drop_misses`.
    pub carved: u64,
    /// Over `max_voxels`.
    pub over_budget: u64,
}

impl VoxelMap {
    fn carved_away(&self, v: usize) -> bool {
        let margin = self.config.drop_misses;
        margin > 0 && self.misses[v] >= self.keyframes[v].saturating_add(margin)
    }

    /// Drops what `MapConfig::drop_misses` and `MapConfig::max_voxels` say must go.
    pub(super) fn prune(&mut self) {
        let n = self.len();
        let mut keep: Vec<bool> = (0..n).map(|v| !self.carved_away(v)).collect();
        let kept = keep.iter().filter(|&&k| k).count();
        self.dropped.carved += (n - kept) as u64;
        let max = self.config.max_voxels;
        if max > 0 && kept > max {
            let excess = kept - (max - max / 10);
            let recent = self
                .fused_keyframes
                .saturating_sub(self.config.carve_history as u32);
            let rank = |v: &u32| {
                let v = *v as usize;
                (
                    self.last_keyframe[v] > recent,
                    self.keyframes[v],
                    self.points[v],
                    self.last_keyframe[v],
                )
            };
            let mut order: Vec<u32> = (0..n as u32).filter(|&v| keep[v as usize]).collect();
            order.select_nth_unstable_by_key(excess, rank);
            for &v in &order[..excess] {
                keep[v as usize] = false;
            }
            self.dropped.over_budget += excess as u64;
        }
        self.compact(&keep);
    }

    /// Removes the voxels `keep` says not to (if any), in place, keeping the others'
    /// order.
    fn compact(&mut self, keep: &[bool]) {
        let Some(first) = keep.iter().position(|&k| !k) else {
            return;
        };
        for (key, _) in self.keys.iter().zip(keep).filter(|(_, k)| !**k) {
            self.index.remove(key);
        }
        fn retain<T>(values: &mut Vec<T>, keep: &[bool], per_voxel: usize) {
            let mut i = 0;
            values.retain(|_| {
                i += 1;
                keep[(i - 1) / per_voxel]
            });
        }
        retain(&mut self.keys, keep, 1);
        retain(&mut self.position_sum, keep, 1);
        retain(&mut self.colour_sum, keep, 1);
        retain(&mut self.points, keep, 1);
        retain(&mut self.keyframes, keep, 1);
        retain(&mut self.last_keyframe, keep, 1);
        retain(&mut self.misses, keep, 1);
        retain(&mut self.stability_sum, keep, 1);
        if self.dim > 0 {
            retain(&mut self.feature_sum, keep, self.dim);
        }
        for (v, key) in self.keys.iter().enumerate().skip(first) {
            if let Some(slot) = self.index.get_mut(key) {
                *slot = v as u32;
            }
        }
    }
}
