//! The dynamic-region signal: per window keyframe and grid cell, the evidence in
//! `[0, 1]` that the cell does not move with the camera. After every solve each cell's
//! flow correspondences are held against their reprojection under the estimate; the
//! share of its edges that disagree by more than a threshold taken from the window's own
//! residuals is blended into the evidence it had (fast up, [`DECAY`]; slowly down,
//! [`DECAY_FALLING`]). A new keyframe starts from its predecessor's evidence where its
//! flow lands there, so a region once seen moving stays flagged while it is tracked. The
//! BA and the frames' pose solve weigh each cell by [`static_weight`] of its evidence.

use crate::ba::Graph;
use crate::ba::project::{EdgeFrame, reproject_point};

/// Share of the old evidence kept at an update that raises it (`0..1`).
pub const DECAY: f32 = 0.5;
/// Share of the old evidence kept at an update that lowers it (`0..1`): evidence rises
/// fast and falls slowly, so a region seen moving stays flagged while it looks still.
pub const DECAY_FALLING: f32 = 0.95;
/// Disagreement threshold as a multiple of the window's median residual.
pub const RESIDUAL_MEDIANS: f64 = 4.0;
/// Smallest disagreement threshold, grid pixels.
pub const MIN_THRESHOLD_PX: f64 = 0.3;
/// Evidence at and below which a cell keeps its full weight.
pub const STATIC_BELOW: f32 = 0.3;
/// Evidence at and above which a cell gets no weight.
pub const DYNAMIC_ABOVE: f32 = 0.6;
/// Nearest depth a reprojection counts at, metres (in the map's units).
const MIN_DEPTH: f64 = 0.05;

/// The weight in `[0, 1]` of a cell with evidence `d`: 1 up to [`STATIC_BELOW`], 0 from
/// [`DYNAMIC_ABOVE`], linear between.
pub fn static_weight(d: f32) -> f32 {
    ((DYNAMIC_ABOVE - d) / (DYNAMIC_ABOVE - STATIC_BELOW)).clamp(0.0, 1.0)
}

/// The evidence of every window keyframe, in window order.
#[derive(Debug, Clone, Default)]
pub(super) struct DynamicCells {
    /// Per window keyframe, per cell, evidence in `[0, 1]`.
    evidence: Vec<Vec<f32>>,
    /// Per window keyframe, whether it has been updated once (a new one is seeded from
    /// its predecessor first).
    seeded: Vec<bool>,
    /// Scratch: per cell, edges counted and edges that disagree.
    counts: Vec<[u16; 2]>,
    /// Scratch: every confident residual of the window, grid pixels.
    residuals: Vec<f32>,
    /// The threshold of the last update, grid pixels.
    threshold_px: f64,
    /// Buffers of keyframes that left, for the next ones.
    spare: Vec<Vec<f32>>,
}

impl DynamicCells {
    /// A new keyframe at the end of the window (no evidence yet).
    pub(super) fn push(&mut self, cells: usize) {
        let mut d = self.spare.pop().unwrap_or_default();
        d.clear();
        d.resize(cells, 0.0);
        self.evidence.push(d);
        self.seeded.push(false);
    }

    /// The oldest keyframe left the window.
    pub(super) fn remove_oldest(&mut self) {
        if !self.evidence.is_empty() {
            self.seeded.remove(0);
            self.spare.push(self.evidence.remove(0));
        }
    }

    /// Every keyframe left the window.
    pub(super) fn clear(&mut self) {
        self.spare.append(&mut self.evidence);
        self.seeded.clear();
    }

    /// Window keyframe `k`'s evidence per cell.
    pub(super) fn of(&self, k: usize) -> Option<&[f32]> {
        self.evidence.get(k).map(Vec::as_slice)
    }

    /// The disagreement threshold of the last update, grid pixels.
    pub(super) fn threshold_px(&self) -> f64 {
        self.threshold_px
    }

    /// Updates the evidence from `graph`'s edges under its current estimate; graph
    /// keyframe `k + offset` is window keyframe `k` (anchors in front).
    pub(super) fn update(&mut self, graph: &Graph, offset: usize) {
        let n = graph.pixels();
        self.residuals.clear();
        visit_residuals(graph, offset, |_, _, r| self.residuals.push(r as f32));
        if self.residuals.is_empty() {
            return;
        }
        let mid = self.residuals.len() / 2;
        let (_, median, _) = self.residuals.select_nth_unstable_by(mid, f32::total_cmp);
        let threshold = (RESIDUAL_MEDIANS * f64::from(*median)).max(MIN_THRESHOLD_PX);
        self.threshold_px = threshold;
        for k in 0..self.evidence.len() {
            if !self.seeded[k] && k > 0 {
                self.seed(graph, offset, k);
            }
            self.seeded[k] = true;
            self.counts.clear();
            self.counts.resize(n, [0, 0]);
            let counts = &mut self.counts;
            visit_residuals_of(graph, k + offset, |u, r| {
                counts[u][0] = counts[u][0].saturating_add(1);
                counts[u][1] = counts[u][1].saturating_add(u16::from(r > threshold));
            });
            for (d, c) in self.evidence[k].iter_mut().zip(&self.counts) {
                if c[0] > 0 {
                    let share = f32::from(c[1]) / f32::from(c[0]);
                    let keep = if share >= *d { DECAY } else { DECAY_FALLING };
                    *d = keep * *d + (1.0 - keep) * share;
                }
            }
        }
    }

    /// Window keyframe `k`'s evidence from keyframe `k − 1`'s where its flow to it lands.
    fn seed(&mut self, graph: &Graph, offset: usize, k: usize) {
        let (i, j) = (k + offset, k - 1 + offset);
        let Some(e) = graph.edges.iter().find(|e| e.i == i && e.j == j) else {
            return;
        };
        let (before, rest) = self.evidence.split_at_mut(k);
        let (previous, now) = (&before[k - 1], &mut rest[0]);
        let (w, h) = (graph.width, graph.height);
        for (u, d) in now.iter_mut().enumerate() {
            let [wx, wy] = e.weight[u];
            let [tx, ty] = if wx > 0.0 || wy > 0.0 {
                e.target[u]
            } else {
                [(u % w) as f32, (u / w) as f32]
            };
            let (x, y) = (tx.round(), ty.round());
            if x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h {
                *d = previous[y as usize * w + x as usize];
            }
        }
    }

    /// The BA's cell weights for `graph` (anchors, the first `offset` keyframes, weigh
    /// 1), into `out` (its buffers reused).
    pub(super) fn weights_into(&self, graph: &Graph, offset: usize, out: &mut Vec<Vec<f32>>) {
        out.resize_with(graph.keyframes.len(), Vec::new);
        for (k, w) in out.iter_mut().enumerate() {
            w.clear();
            if let Some(d) = k.checked_sub(offset).and_then(|k| self.evidence.get(k)) {
                w.extend(d.iter().map(|&d| static_weight(d)));
            }
        }
    }
}

impl DynamicCells {
    /// ARK's stability field from the evidence, `S = 1 − evidence` (anchors, the first
    /// `offset` keyframes, `S = 1`): the shape `α` per cell comes from the signal.
    pub(super) fn stability(&self, graph: &Graph, offset: usize) -> Vec<Vec<f64>> {
        let n = graph.pixels();
        (0..graph.keyframes.len())
            .map(
                |k| match k.checked_sub(offset).and_then(|k| self.evidence.get(k)) {
                    Some(d) => d.iter().map(|&d| f64::from(1.0 - d)).collect(),
                    None => vec![1.0; n],
                },
            )
            .collect()
    }
}

/// Calls `visit(i, u, r)` with the residual `r` (grid pixels) of every confident
/// correspondence out of the window keyframes (graph index ≥ `offset`).
fn visit_residuals(graph: &Graph, offset: usize, mut visit: impl FnMut(usize, usize, f64)) {
    for i in offset..graph.keyframes.len() {
        visit_residuals_of(graph, i, |u, r| visit(i, u, r));
    }
}

/// Calls `visit(u, r)` for every confident correspondence out of graph keyframe `i`.
fn visit_residuals_of(graph: &Graph, i: usize, mut visit: impl FnMut(usize, f64)) {
    let w = graph.width;
    for e in graph.edges.iter().filter(|e| e.i == i) {
        let frame = EdgeFrame::new(&graph.relative_pose(e));
        let disparity = &graph.keyframes[i].disparity;
        for (u, &d) in disparity.iter().enumerate() {
            let [wx, wy] = e.weight[u];
            if !(wx > 0.0 || wy > 0.0) {
                continue;
            }
            let (x, y) = ((u % w) as f64, (u / w) as f64);
            if let Some(mu) = reproject_point(&graph.intrinsics, &frame, x, y, d, MIN_DEPTH) {
                let t = e.target[u];
                visit(u, (f64::from(t[0]) - mu[0]).hypot(f64::from(t[1]) - mu[1]));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use crate::ba::{Edge, Keyframe};
    use nalgebra::Vector6;
    use rvipe_calib::{Pinhole, Se3};

    const W: usize = 40;
    const H: usize = 30;

    /// Whether cell `u` lies on the moving block (a fifth of the view).
    fn on_block(u: usize) -> bool {
        (8..24).contains(&(u % W)) && (6..21).contains(&(u / W))
    }

    /// Three keyframes of a wall 2 m away, moving sideways; the block's cells seen
    /// `shift` grid pixels further along in every other keyframe per keyframe apart.
    fn graph(shift: f32) -> Graph {
        let k = Pinhole::new(33.0, 33.0, 19.5, 14.5);
        let poses: Vec<Se3> = (0..3)
            .map(|i| {
                Se3::exp(&Vector6::new(
                    0.05 * i as f64,
                    0.01 * i as f64,
                    0.0,
                    0.0,
                    0.01,
                    0.0,
                ))
            })
            .collect();
        let keyframes = poses
            .iter()
            .map(|&camera_from_world| Keyframe {
                camera_from_world,
                disparity: vec![0.5; W * H],
                disparity_prior: None,
                embeddings: None,
            })
            .collect();
        let mut g = Graph {
            width: W,
            height: H,
            intrinsics: k,
            keyframes,
            edges: Vec::new(),
        };
        for (i, j) in [(0, 1), (1, 0), (1, 2), (2, 1), (0, 2), (2, 0)] {
            let frame = EdgeFrame::new(&(poses[j] * poses[i].inverse()));
            let mut e = Edge {
                i,
                j,
                target: vec![[0.0; 2]; W * H],
                weight: vec![[0.0; 2]; W * H],
            };
            for u in 0..W * H {
                let (x, y) = ((u % W) as f64, (u / W) as f64);
                if let Some(mu) = reproject_point(&k, &frame, x, y, 0.5, MIN_DEPTH) {
                    let moved = if on_block(u) {
                        shift * (j as f32 - i as f32)
                    } else {
                        0.0
                    };
                    // A little flow noise everywhere, as a real operator has.
                    let noise = 0.05 * (((u * 7919) % 13) as f32 / 6.0 - 1.0);
                    e.target[u] = [mu[0] as f32 + moved + noise, mu[1] as f32 - noise];
                    e.weight[u] = [1.0, 1.0];
                }
            }
            g.edges.push(e);
        }
        g
    }

    /// The evidence of `g`'s three keyframes after three updates.
    fn updated_three_times(g: &Graph) -> DynamicCells {
        let mut d = DynamicCells::default();
        for _ in 0..3 {
            d.push(W * H);
        }
        for _ in 0..3 {
            d.update(g, 0);
        }
        d
    }

    #[test]
    fn the_moving_block_is_flagged_and_the_wall_is_not() {
        let g = graph(1.5);
        let d = updated_three_times(&g);
        for k in 0..3 {
            let ev = d.of(k).unwrap();
            let flagged = |u: usize| static_weight(ev[u]) == 0.0;
            let hits = (0..W * H).filter(|&u| flagged(u) && on_block(u)).count();
            let called = (0..W * H).filter(|&u| flagged(u)).count();
            let moving = (0..W * H).filter(|&u| on_block(u)).count();
            let (precision, recall) = (hits as f64 / called as f64, hits as f64 / moving as f64);
            // The newest keyframe also keeps the column beside the block that its
            // seed took over (evidence falls slowly): precision 0.94 there.
            assert!(
                precision > 0.93 && recall > 0.9,
                "keyframe {k}: {precision} {recall}"
            );
            let full = (0..W * H).filter(|&u| !on_block(u) && ev[u] <= STATIC_BELOW);
            assert!(full.count() as f64 > 0.95 * (W * H - moving) as f64);
        }
        // The threshold comes from the residuals, not the block: a few noise levels.
        assert!(d.threshold_px() < 0.5, "{}", d.threshold_px());
    }

    #[test]
    fn a_block_that_stops_stays_flagged_for_a_while() {
        let mut d = updated_three_times(&graph(1.5));
        let still = graph(0.0);
        let flagged = |d: &DynamicCells| {
            (0..W * H)
                .filter(|&u| on_block(u) && static_weight(d.of(1).unwrap()[u]) == 0.0)
                .count()
        };
        let block = (0..W * H).filter(|&u| on_block(u)).count();
        // Evidence ≥ 0.875 after three updates falls by 5 % per still update.
        for _ in 0..3 {
            d.update(&still, 0);
        }
        assert!(flagged(&d) > block * 9 / 10, "{} of {block}", flagged(&d));
        // It does go: after 40 still updates every cell weighs fully again.
        for _ in 0..40 {
            d.update(&still, 0);
        }
        assert_eq!(flagged(&d), 0);
        assert!(d.of(1).unwrap().iter().all(|&e| e <= STATIC_BELOW));
    }

    #[test]
    fn ark_takes_its_shape_per_cell_from_the_signal() {
        let g = graph(1.5);
        let d = updated_three_times(&g);
        // One anchor in front: static.
        let mut with_anchor = g.clone();
        with_anchor.keyframes.insert(0, g.keyframes[0].clone());
        let field = d.stability(&with_anchor, 1);
        assert!(field[0].iter().all(|&s| s == 1.0));
        let ark = crate::kernel::ArkConfig::default();
        let evidence = d.of(1).unwrap();
        for (u, (&s, &e)) in field[2].iter().zip(evidence).enumerate() {
            let alpha = ark.alpha(s);
            if on_block(u) && e > 0.8 {
                assert!(alpha < 0.0, "cell {u}: α {alpha}");
            } else if e == 0.0 {
                assert_eq!(alpha, 2.0, "cell {u}");
            }
        }
        let moving = (0..W * H).filter(|&u| ark.alpha(field[2][u]) < 0.0).count();
        let block = (0..W * H).filter(|&u| on_block(u)).count();
        assert!(moving > block * 9 / 10, "{moving} of {block}");
    }

    #[test]
    fn a_still_scene_flags_nothing_and_a_new_keyframe_inherits_through_its_flow() {
        let g = graph(0.0);
        let mut d = DynamicCells::default();
        d.push(W * H);
        d.update(&g, 0);
        assert!(d.of(0).unwrap().iter().all(|&e| e == 0.0));
        // Keyframe 0 marked moving on the block; keyframe 1 (new) takes it over where
        // its flow to keyframe 0 lands, before its own evidence is blended in.
        d.evidence[0] = (0..W * H)
            .map(|u| if on_block(u) { 1.0 } else { 0.0 })
            .collect();
        d.push(W * H);
        d.seed(&g, 0, 1);
        let inherited = (0..W * H).filter(|&u| d.evidence[1][u] == 1.0).count();
        let block = (0..W * H).filter(|&u| on_block(u)).count();
        assert!(
            inherited.abs_diff(block) < block / 5,
            "{inherited} vs {block}"
        );
        d.remove_oldest();
        assert_eq!(d.evidence.len(), 1);
    }
}
