//! Anchors: keyframes that left the window, kept (pose, disparities, grey image) so that
//! a camera coming back to a place it saw before is tied to what it estimated there.
//! A new keyframe is linked both ways to the nearest stored anchor (flow distance under
//! the current estimate below `anchors.flow`, the anchor out of the window for at least a
//! window's length). For the new keyframe's solves the linked anchors are put in front
//! of the window, pose and disparities held (`BaConfig::frozen_disparities`), and taken
//! out after: the window can no longer drift away from them in scale or pose. A local
//! loop closure without a pose graph: the trajectory already retired is not corrected.
//!
//! At most `anchors.count` are stored: a retired keyframe is not stored where an anchor sees
//! nearly the same (flow distance below `anchors.spacing`), so the oldest views of a
//! place stay its references; past the capacity the anchor unused longest goes. At most
//! `anchors.links` pairs are live; a link leaves once its window keyframe is among the
//! window's fixed ones (then neither end of it can move). An anchor's edges out of it
//! give no weight to the cells it never estimated.

use super::config::TrackerConfig;
use super::keyframe_window::{KeyframeWindow, unmeasured_edge};
use super::proximity::flow_between;
use crate::ba::{Edge, Graph, Keyframe};
use crate::flow::GrayPyramid;
use crate::pool::SparePool;
use rvipe_calib::Se3;

/// The window keyframes held fixed in the solves after the warm-up (gauge).
pub(super) const WINDOW_FIXED: usize = 2;

/// A keyframe kept out of the window.
#[derive(Debug, Clone)]
pub(super) struct Anchor {
    /// Its keyframe number.
    number: usize,
    camera_from_world: Se3,
    /// Per grid cell (empty while attached: moved into the graph).
    disparity: Vec<f64>,
    /// Per grid cell, whether an edge of it weighed the cell when it left the window
    /// (elsewhere its disparity is the one it started from, not estimated: its edges
    /// out of the anchor give such cells no weight).
    weighed: Vec<bool>,
    /// Full-resolution intensity, 8 bits (its pyramid is rebuilt when attached).
    grey: Vec<u8>,
    /// The keyframe number at which it was stored or last linked.
    last_used: usize,
}

impl Anchor {
    fn view(&self) -> (&Se3, &[f64]) {
        (&self.camera_from_world, &self.disparity)
    }
}

/// The flow distance between two keyframes `(camera_from_world, disparity)` on
/// `graph`'s grid and camera, both ways averaged.
fn mutual_flow(graph: &Graph, a: (&Se3, &[f64]), b: (&Se3, &[f64])) -> Option<f64> {
    let (k, w, h) = (&graph.intrinsics, graph.width, graph.height);
    let there = flow_between(k, w, h, a.0, a.1, b.0)?;
    let back = flow_between(k, w, h, b.0, b.1, a.0)?;
    Some(0.5 * (there + back))
}

/// A live link between an anchor and a window keyframe: edges anchor → keyframe and
/// keyframe → anchor, their indices set while attached.
#[derive(Debug, Clone)]
pub(super) struct AnchorLink {
    anchor: usize,
    keyframe: usize,
    edges: [Edge; 2],
}

/// The anchors as one part of the tracker: those stored, their live links and the ones
/// attached in front of the window during a solve.
#[derive(Debug, Default)]
pub(super) struct AnchorStore {
    /// Keyframes kept after leaving the window, oldest first.
    stored: Vec<Anchor>,
    /// Live links between anchors and window keyframes.
    links: Vec<AnchorLink>,
    /// The anchors in front of the window during a solve, by keyframe number.
    attached: Vec<usize>,
    /// Anchor pairs linked so far.
    linked: usize,
}

impl AnchorStore {
    /// Anchors in front of the window now (during a solve), each pose and disparities
    /// held.
    pub(super) fn held(&self) -> usize {
        self.attached.len()
    }

    /// Anchors stored now.
    pub(super) fn stored(&self) -> usize {
        self.stored.len()
    }

    /// Anchor pairs linked so far.
    pub(super) fn linked(&self) -> usize {
        self.linked
    }

    /// Counts `n` new anchor links.
    pub(super) fn count_links(&mut self, n: usize) {
        self.linked += n;
    }
}

impl AnchorStore {
    /// Whether window keyframe 0 of `window`, about to retire, is to be stored as an
    /// anchor: not before the warm-up's keyframes have left, not where one sees nearly
    /// the same already; past the capacity the anchor unused longest (never one a live
    /// link needs) makes room, and without one to go it is not stored.
    pub fn make_room(&mut self, window: &KeyframeWindow, c: &TrackerConfig) -> bool {
        let (Some(kf), Some(_)) = (window.graph.keyframes.first(), window.pyramids.first()) else {
            return false;
        };
        let number = window.retired.len();
        // The warm-up's keyframes, solved from identity poses and one constant
        // disparity, are no reference (measured: docs/design-notes.md).
        if c.anchors.count == 0 || number < c.window.warmup {
            return false;
        }
        let redundant = self.stored.iter().any(|a| {
            let d = mutual_flow(
                &window.graph,
                (&kf.camera_from_world, &kf.disparity),
                a.view(),
            );
            d.is_some_and(|d| d < c.anchors.spacing)
        });
        if redundant {
            return false;
        }
        if self.stored.len() >= c.anchors.count {
            let links = &self.links;
            let Some(out) = self
                .stored
                .iter()
                .enumerate()
                .filter(|(_, a)| links.iter().all(|l| l.anchor != a.number))
                .min_by_key(|(_, a)| a.last_used)
                .map(|(i, _)| i)
            else {
                return false;
            };
            self.stored.remove(out);
        }
        true
    }

    /// Stores window keyframe 0 of `window` as an anchor, `weighed` its cells that an
    /// edge estimated (after [`Self::make_room`] said so).
    pub fn store(&mut self, window: &KeyframeWindow, weighed: Vec<bool>) {
        let (Some(kf), Some(pyramid)) = (window.graph.keyframes.first(), window.pyramids.first())
        else {
            return;
        };
        let Some(level) = pyramid.levels.first() else {
            return;
        };
        let number = window.retired.len();
        let grey = level
            .data
            .iter()
            .map(|v| (v * 255.0).round().clamp(0.0, 255.0) as u8)
            .collect();
        self.stored.push(Anchor {
            number,
            camera_from_world: kf.camera_from_world,
            disparity: kf.disparity.clone(),
            weighed,
            grey,
            last_used: number,
        });
    }

    /// Links the newest keyframe both ways to the nearest anchor it sees from nearby;
    /// returns how many pairs it linked (0 or 1).
    pub fn link(&mut self, window: &KeyframeWindow, c: &TrackerConfig) -> usize {
        let g = &window.graph;
        let Some(newest) = g.keyframes.last() else {
            return 0;
        };
        let retired = window.retired.len();
        let view = (&newest.camera_from_world, &newest.disparity[..]);
        let nearest = self
            .stored
            .iter_mut()
            .filter(|a| a.number + c.window.size <= retired)
            .filter_map(|a| Some((mutual_flow(g, view, a.view())?, a)))
            .filter(|(d, _)| *d < c.anchors.flow)
            .min_by(|a, b| a.0.total_cmp(&b.0));
        let Some((_, anchor)) = nearest else {
            return 0;
        };
        let keyframe = retired + g.keyframes.len() - 1;
        anchor.last_used = keyframe;
        let n = g.pixels();
        self.links.push(AnchorLink {
            anchor: anchor.number,
            keyframe,
            edges: [unmeasured_edge(0, 0, n), unmeasured_edge(0, 0, n)],
        });
        if self.links.len() > c.anchors.links {
            self.links.remove(0);
        }
        1
    }

    /// Puts the anchors of the live links in front of the window (their pyramids
    /// rebuilt) and their edges at the end of the graph's; returns how many anchors.
    /// Until [`Self::detach`], window keyframe `k` is graph keyframe `k + a`. The
    /// pyramids, of `size` (width, height) and `levels` levels, come from `spare`.
    pub fn attach(
        &mut self,
        window: &mut KeyframeWindow,
        spare: &mut SparePool<GrayPyramid>,
        size: (usize, usize),
        levels: usize,
    ) -> usize {
        let base = window.retired.len();
        let live = base + WINDOW_FIXED..base + window.graph.keyframes.len();
        self.links.retain(|l| live.contains(&l.keyframe));
        let mut keyframes = Vec::new();
        let mut pyramids = Vec::new();
        for l in &self.links {
            if self.attached.contains(&l.anchor) {
                continue;
            }
            let Some(a) = self.stored.iter_mut().find(|a| a.number == l.anchor) else {
                continue;
            };
            let mut pyramid = spare.take_or_default();
            if pyramid.build(&a.grey, size.0, size.1, levels).is_err() {
                spare.give(pyramid);
                continue;
            }
            pyramids.push(pyramid);
            keyframes.push(Keyframe {
                camera_from_world: a.camera_from_world,
                disparity: std::mem::take(&mut a.disparity),
                disparity_prior: None,
                embeddings: None,
            });
            self.attached.push(l.anchor);
        }
        let count = self.attached.len();
        // Links whose anchor could not come stay out of this solve.
        for e in window.graph.edges.iter_mut() {
            e.i += count;
            e.j += count;
        }
        for l in self.links.iter_mut() {
            let Some(slot) = self.attached.iter().position(|&n| n == l.anchor) else {
                continue;
            };
            let own = l.keyframe - base + count;
            for (edge, (i, j)) in l.edges.iter_mut().zip([(slot, own), (own, slot)]) {
                window.graph.edges.push(Edge {
                    i,
                    j,
                    target: std::mem::take(&mut edge.target),
                    weight: std::mem::take(&mut edge.weight),
                });
            }
        }
        window.graph.keyframes.splice(0..0, keyframes);
        window.pyramids.splice(0..0, pyramids);
        count
    }

    /// Takes the weight off the cells of the attached anchors' edges out of them that
    /// were not estimated (see `Anchor::weighed`); after every flow refresh.
    pub fn mask_edges(&self, graph: &mut Graph) {
        for e in graph.edges.iter_mut() {
            let Some(a) = self
                .attached
                .get(e.i)
                .and_then(|n| self.stored.iter().find(|a| a.number == *n))
            else {
                continue;
            };
            for (w, &weighed) in e.weight.iter_mut().zip(&a.weighed) {
                if !weighed {
                    *w = [0.0; 2];
                }
            }
        }
    }

    /// Undoes [`Self::attach`]: the anchors' edges (with their new targets) and
    /// disparities go back to the links and anchors, their pyramids to `spare`.
    pub fn detach(&mut self, window: &mut KeyframeWindow, spare: &mut SparePool<GrayPyramid>) {
        let attached = std::mem::take(&mut self.attached);
        let count = attached.len();
        if count == 0 {
            return;
        }
        let first = window
            .graph
            .edges
            .iter()
            .position(|e| e.i < count || e.j < count)
            .unwrap_or(window.graph.edges.len());
        let mut back = window.graph.edges.split_off(first).into_iter();
        for l in self.links.iter_mut() {
            if !attached.contains(&l.anchor) {
                continue;
            }
            for (edge, e) in l.edges.iter_mut().zip(back.by_ref()) {
                edge.target = e.target;
                edge.weight = e.weight;
            }
        }
        for (number, kf) in attached
            .into_iter()
            .zip(window.graph.keyframes.drain(..count))
        {
            if let Some(a) = self.stored.iter_mut().find(|a| a.number == number) {
                a.disparity = kf.disparity;
            }
        }
        for pyramid in window.pyramids.drain(..count) {
            spare.give(pyramid);
        }
        for e in window.graph.edges.iter_mut() {
            e.i -= count;
            e.j -= count;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::GrayPyramid;
    use crate::tracker::Tracker;
    use crate::tracker::{AnchorConfig, TrackerConfig, WindowConfig};
    use nalgebra::Vector6;
    use rvipe_calib::Pinhole;

    const W: usize = 16;
    const H: usize = 12;

    fn at(x: f64) -> Se3 {
        Se3::exp(&Vector6::new(-x, 0.0, 0.0, 0.0, 0.0, 0.0))
    }

    /// A tracker whose window holds keyframes at camera centres `x` (metres along the
    /// optical x axis), every cell at disparity 1 on a 16×12 grid, each with a pyramid,
    /// after `retired` keyframes left.
    fn window(x: &[f64], retired: usize, config: TrackerConfig) -> Tracker {
        let mut t = Tracker::new(config, W * 8, H * 8);
        t.window.graph.intrinsics = Pinhole::new(12.0, 12.0, 7.5, 5.5);
        let grey: Vec<u8> = (0..W * H * 64).map(|p| (p % 251) as u8).collect();
        for &x in x {
            t.window.graph.keyframes.push(Keyframe {
                camera_from_world: at(x),
                disparity: vec![1.0; W * H],
                disparity_prior: None,
                embeddings: None,
            });
            let mut p = GrayPyramid::new();
            p.build(&grey, W * 8, H * 8, config.flow.levels).unwrap();
            t.window.pyramids.push(p);
        }
        t.window.retired = vec![(0.0, Se3::identity()); retired];
        t
    }

    /// Links `t`'s newest keyframe to an anchor, as a new keyframe's commit does.
    fn link(t: &mut Tracker) -> usize {
        t.anchors.link(&t.window, &t.config)
    }

    /// Attaches `t`'s linked anchors, as a new keyframe's solves do.
    fn attach(t: &mut Tracker) -> usize {
        let levels = t.config.flow.levels;
        t.anchors
            .attach(&mut t.window, &mut t.spare_pyramids, (W * 8, H * 8), levels)
    }

    /// Stores window keyframe 0 and takes it out as `slide` would.
    fn retire_first(t: &mut Tracker) {
        t.keep_anchor();
        let kf = t.window.graph.keyframes.remove(0);
        t.window.pyramids.remove(0);
        t.window.retired.push((0.0, kf.camera_from_world));
    }

    #[test]
    fn a_retiring_keyframe_is_kept_unless_an_anchor_sees_the_same() {
        let config = TrackerConfig {
            anchors: AnchorConfig {
                count: 2,
                spacing: 2.0,
                ..Default::default()
            },
            window: WindowConfig {
                warmup: 0,
                ..Default::default()
            },
            ..TrackerConfig::default()
        };
        // Flow distances 12·|Δx| grid pixels: 0.1 apart is 1.2 (redundant), 0.5 is 6.
        let mut t = window(&[0.0, 0.1, 0.5, 1.0, 2.0], 0, config);
        for _ in 0..3 {
            retire_first(&mut t);
        }
        let kept: Vec<usize> = t.anchors.stored.iter().map(|a| a.number).collect();
        assert_eq!(kept, [0, 2], "keyframe 1 lies 1.2 px from anchor 0");
        assert_eq!(t.anchors.stored[0].grey.len(), W * H * 64);
        assert_eq!(
            t.anchors.stored[0].grey[..3],
            [0, 1, 2],
            "the image, 8 bits"
        );
        // Full: the one unused longest goes, unless a live link needs it.
        t.anchors.stored[0].last_used = 9;
        retire_first(&mut t);
        let kept: Vec<usize> = t.anchors.stored.iter().map(|a| a.number).collect();
        assert_eq!(kept, [0, 3]);
        t.anchors.links.push(AnchorLink {
            anchor: 3,
            keyframe: 4,
            edges: [edge(), edge()],
        });
        t.anchors.stored[0].last_used = 0;
        retire_first(&mut t);
        let kept: Vec<usize> = t.anchors.stored.iter().map(|a| a.number).collect();
        assert_eq!(kept, [3, 4]);
        let off = TrackerConfig {
            anchors: AnchorConfig {
                count: 0,
                ..config.anchors
            },
            ..config
        };
        let mut t = window(&[0.0, 1.0], 0, off);
        retire_first(&mut t);
        assert!(t.anchors.stored.is_empty());
        // Nor the warm-up's keyframes.
        let warmup = TrackerConfig {
            window: WindowConfig {
                warmup: 6,
                ..config.window
            },
            ..config
        };
        let mut t = window(&[0.0, 1.0], 5, warmup);
        retire_first(&mut t);
        assert!(t.anchors.stored.is_empty());
        retire_first(&mut t);
        assert_eq!(t.anchors.stored.len(), 1);
    }

    fn edge() -> Edge {
        unmeasured_edge(0, 0, W * H)
    }

    #[test]
    fn a_new_keyframe_links_the_nearest_anchor_left_long_enough_ago() {
        let config = TrackerConfig {
            window: WindowConfig {
                size: 3,
                warmup: 0,
                ..Default::default()
            },
            anchors: AnchorConfig {
                flow: 7.0,
                spacing: 0.5,
                ..Default::default()
            },
            ..TrackerConfig::default()
        };
        // Anchors at 0.0 (number 0), 0.3 (1), 0.05 (2), 1.0 (3); the newest at 0.0.
        let mut t = window(&[0.0, 0.3, 0.05, 1.0, 0.5, 0.4, 0.0], 0, config);
        for _ in 0..4 {
            retire_first(&mut t);
        }
        assert_eq!(t.anchors.stored.len(), 4);
        // 4 retired, window 3: only anchors 0 and 1 left long enough ago; 0 is nearer.
        assert_eq!(link(&mut t), 1);
        assert_eq!(
            (t.anchors.links[0].anchor, t.anchors.links[0].keyframe),
            (0, 6)
        );
        assert_eq!(t.anchors.stored[0].last_used, 6);
        // Too far for anchor_flow: none.
        t.window.graph.keyframes[2].camera_from_world = at(5.0);
        assert_eq!(link(&mut t), 0);
        // At most anchor_links live: the oldest goes.
        t.window.graph.keyframes[2].camera_from_world = at(0.3);
        let capped = TrackerConfig {
            anchors: AnchorConfig {
                links: 1,
                ..config.anchors
            },
            ..config
        };
        t.config = capped;
        assert_eq!(link(&mut t), 1);
        assert_eq!(t.anchors.links.len(), 1);
        assert_eq!(t.anchors.links[0].anchor, 1);
    }

    #[test]
    fn attached_anchors_sit_in_front_held_and_go_back_with_their_measurements() {
        let config = TrackerConfig {
            window: WindowConfig {
                size: 2,
                warmup: 0,
                ..Default::default()
            },
            anchors: AnchorConfig {
                spacing: 0.5,
                ..Default::default()
            },
            ..TrackerConfig::default()
        };
        let mut t = window(&[0.0, 1.0, 0.5, 0.4, 0.0], 0, config);
        retire_first(&mut t);
        retire_first(&mut t);
        // Window: 0.5 (number 2), 0.4 (3), 0.0 (4), an edge 4 → 3.
        t.window.link_both_ways(2, 1);
        assert_eq!(link(&mut t), 1, "anchor 0 sees the newest");
        let before = t.window.graph.clone();
        let attached = attach(&mut t);
        assert_eq!(attached, 1);
        assert_eq!(t.window.graph.keyframes.len(), 4);
        assert_eq!(t.window.pyramids.len(), 4);
        assert_eq!(t.window.graph.keyframes[0].camera_from_world, at(0.0));
        let pairs: Vec<(usize, usize)> = t.window.graph.edges.iter().map(|e| (e.i, e.j)).collect();
        assert_eq!(pairs, [(3, 2), (2, 3), (0, 3), (3, 0)]);
        let ba = t.ba_config(1, WINDOW_FIXED);
        assert_eq!((ba.fixed_poses, ba.frozen_disparities), (3, 1));
        t.window.graph.edges[2].target[5] = [7.0, 8.0];
        // Cells of the anchor no edge weighed (here: all, it had none) get no weight
        // on its edges out of it; the edges into it keep theirs.
        t.window.graph.edges[2].weight[5] = [1.0; 2];
        t.window.graph.edges[3].weight[5] = [1.0; 2];
        t.anchors.mask_edges(&mut t.window.graph);
        assert_eq!(t.window.graph.edges[2].weight[5], [0.0; 2]);
        assert_eq!(t.window.graph.edges[3].weight[5], [1.0; 2]);
        t.anchors.detach(&mut t.window, &mut t.spare_pyramids);
        assert_eq!(t.window.graph, before, "the window as it was");
        assert_eq!(t.window.pyramids.len(), 3);
        assert_eq!(t.anchors.links[0].edges[0].target[5], [7.0, 8.0]);
        assert_eq!(
            t.anchors.stored[0].disparity.len(),
            W * H,
            "disparities back"
        );
        assert_eq!(t.ba_config(1, WINDOW_FIXED).frozen_disparities, 0);
        // A link whose keyframe became one of the window's fixed ones leaves.
        retire_first(&mut t);
        retire_first(&mut t);
        assert_eq!(attach(&mut t), 0);
        assert!(t.anchors.links.is_empty());
    }
}
