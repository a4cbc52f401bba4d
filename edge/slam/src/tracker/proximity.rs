//! Proximity edges (DROID-SLAM's frontend, ViPE's too): a new keyframe is linked both
//! ways to the older window keyframes it sees from nearby — those whose flow distance
//! (the mean motion of a grid cell between the two keyframes under the current poses
//! and disparities, both directions averaged) is below `window.proximity_flow` grid pixels,
//! the nearest first, at most `window.proximity_max` of them. Non-maximum suppression keeps
//! them spread along the window: no two links of the new keyframe (co-visibility links
//! included) to keyframes within `window.proximity_nms` of each other. Neighbours are linked
//! already and never past `window.max_edges`.

use super::config::WindowConfig;
use super::keyframe_window::KeyframeWindow;
use crate::ba::Graph;
use crate::ba::project::{EdgeFrame, reproject_point};
use rvipe_calib::{Pinhole, Se3};

/// Cells sampled in each direction for the distance: every fourth.
const STRIDE: usize = 4;

/// Mean grid-pixel motion of keyframe `from`'s cells (every [`STRIDE`]-th in each
/// direction) when reprojected into keyframe `to`; `None` when fewer than a quarter of
/// them land in front of `to`.
pub(super) fn flow_distance(graph: &Graph, from: usize, to: usize) -> Option<f64> {
    let (a, b) = (graph.keyframes.get(from)?, graph.keyframes.get(to)?);
    flow_between(
        &graph.intrinsics,
        graph.width,
        graph.height,
        &a.camera_from_world,
        &a.disparity,
        &b.camera_from_world,
    )
}

/// [`flow_distance`] of a keyframe at `from` (disparities `disparity` on a
/// `width × height` grid) to a camera at `to`.
pub(super) fn flow_between(
    k: &Pinhole,
    width: usize,
    height: usize,
    from: &Se3,
    disparity: &[f64],
    to: &Se3,
) -> Option<f64> {
    let relative = *to * from.inverse();
    let frame = EdgeFrame::new(&relative);
    let (mut sum, mut valid, mut sampled) = (0.0, 0usize, 0usize);
    for y in (0..height).step_by(STRIDE) {
        for x in (0..width).step_by(STRIDE) {
            sampled += 1;
            let d = *disparity.get(y * width + x)?;
            let (u, v) = (x as f64, y as f64);
            if let Some(mu) = reproject_point(k, &frame, u, v, d, 0.0)
                && mu.iter().all(|m| m.is_finite())
            {
                sum += (mu[0] - u).hypot(mu[1] - v);
                valid += 1;
            }
        }
    }
    (valid > 0 && 4 * valid >= sampled).then(|| sum / valid as f64)
}

impl KeyframeWindow {
    /// Links the newest keyframe to the older window keyframes it sees from nearby;
    /// returns how many pairs it linked.
    pub(super) fn link_proximate(&mut self, c: &WindowConfig) -> usize {
        let graph = &self.graph;
        let Some(newest) = graph.keyframes.len().checked_sub(1) else {
            return 0;
        };
        let gap = c.neighbours + 1;
        if c.proximity_max == 0 || newest < gap {
            return 0;
        }
        // Keyframes the newest one is linked to already (neighbours, co-visibility).
        let linked_to: Vec<usize> = graph
            .edges
            .iter()
            .filter(|e| e.i == newest)
            .map(|e| e.j)
            .collect();
        let mut candidates: Vec<(usize, f64)> = (0..=newest - gap)
            .filter(|k| !linked_to.contains(k))
            .filter_map(|k| {
                let there = flow_distance(graph, newest, k)?;
                let back = flow_distance(graph, k, newest)?;
                Some((k, 0.5 * (there + back)))
            })
            .filter(|&(_, d)| d < c.proximity_flow)
            .collect();
        candidates.sort_by(|a, b| a.1.total_cmp(&b.1));
        // Only the links past the neighbours suppress: the neighbours sit next to the
        // newest keyframe, where no candidate is.
        let mut chosen: Vec<usize> = linked_to
            .into_iter()
            .filter(|&k| k + gap <= newest)
            .collect();
        let mut linked = 0;
        for (k, _) in candidates {
            if linked == c.proximity_max || self.graph.edges.len() + 2 > c.max_edges {
                break;
            }
            if chosen.iter().any(|&o| o.abs_diff(k) <= c.proximity_nms) {
                continue;
            }
            self.link_both_ways(newest, k);
            chosen.push(k);
            linked += 1;
        }
        linked
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ba::Keyframe;
    use crate::tracker::Tracker;

    /// The pairs the newest keyframe of `t`'s window links.
    fn links(t: &mut Tracker) -> usize {
        t.window.link_proximate(&t.config.window)
    }
    use crate::tracker::{TrackerConfig, WindowConfig};
    use nalgebra::Vector6;

    /// A tracker whose window holds keyframes at camera centres `x` (metres along the
    /// optical x axis), every cell at disparity 1 on a 16×12 grid.
    fn window(x: &[f64], config: TrackerConfig) -> Tracker {
        let mut t = Tracker::new(config, 16 * 8, 12 * 8);
        t.window.graph.intrinsics = Pinhole::new(12.0, 12.0, 7.5, 5.5);
        for &x in x {
            t.window.graph.keyframes.push(Keyframe {
                camera_from_world: Se3::exp(&Vector6::new(-x, 0.0, 0.0, 0.0, 0.0, 0.0)),
                disparity: vec![1.0; 16 * 12],
                disparity_prior: None,
                embeddings: None,
            });
        }
        t
    }

    fn pairs(t: &Tracker) -> Vec<(usize, usize)> {
        t.window.graph.edges.iter().map(|e| (e.i, e.j)).collect()
    }

    #[test]
    fn the_distance_is_the_mean_cell_motion_both_ways() {
        let t = window(&[0.0, 0.5], TrackerConfig::default());
        // A sideways step of 0.5 at depth 1 moves every cell by f·0.5 = 6 grid pixels.
        let d = flow_distance(&t.window.graph, 0, 1).unwrap();
        assert!((d - 6.0).abs() < 1e-9, "{d}");
        assert!((flow_distance(&t.window.graph, 1, 0).unwrap() - 6.0).abs() < 1e-9);
        assert!(flow_distance(&t.window.graph, 0, 7).is_none());
    }

    #[test]
    fn a_camera_back_where_it_was_links_the_nearest_old_keyframes_spread_out() {
        // The camera goes out and comes back: keyframes 0 and 1 are 0.05 and 0.1 from
        // the newest (6), 2 is 0.5 away, 3 and 4 farther, 5 is the neighbour.
        let x = [0.05, 0.1, 0.5, 1.0, 1.2, 0.4, 0.0];
        let config = TrackerConfig {
            window: WindowConfig {
                neighbours: 1,
                proximity_flow: 7.0,
                proximity_max: 3,
                proximity_nms: 1,
                ..Default::default()
            },
            ..TrackerConfig::default()
        };
        // Distances 12·|Δx| grid pixels: 0.6, 1.2, 6.0, 12, 14.4 (5 is the neighbour).
        // 0 is the nearest; 1 lies next to it (suppressed); 2 is two away.
        let mut t = window(&x, config);
        assert_eq!(links(&mut t), 2);
        assert_eq!(pairs(&t), [(6, 0), (0, 6), (6, 2), (2, 6)]);
        // Without suppression, all three under the threshold, the nearest first.
        let mut t = window(
            &x,
            TrackerConfig {
                window: WindowConfig {
                    proximity_nms: 0,
                    ..config.window
                },
                ..config
            },
        );
        assert_eq!(links(&mut t), 3);
        assert_eq!(pairs(&t)[2..4], [(6, 1), (1, 6)]);
        // At most proximity_max of them.
        let one = TrackerConfig {
            window: WindowConfig {
                proximity_max: 1,
                ..config.window
            },
            ..config
        };
        assert_eq!(links(&mut window(&x, one)), 1);
        // Never past the edge budget; off with proximity_max 0.
        let budget = TrackerConfig {
            window: WindowConfig {
                max_edges: 1,
                ..config.window
            },
            ..config
        };
        assert_eq!(links(&mut window(&x, budget)), 0);
        let off = TrackerConfig {
            window: WindowConfig {
                proximity_max: 0,
                ..config.window
            },
            ..config
        };
        assert_eq!(links(&mut window(&x, off)), 0);
    }
}
