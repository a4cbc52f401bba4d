//! Embedding co-visibility edges (paper Sec. III-A item 3): each keyframe's global
//! descriptor is the normalised mean of its dense features; a new keyframe is linked
//! both ways to the older window keyframes (at least `window.covis_gap` keyframes back and
//! never a neighbour) whose descriptors agree with its own above `window.covis_threshold`, the
//! most similar first, at most `window.covis_max` of them and never past `window.max_edges`.

use super::config::WindowConfig;
use super::keyframe_window::KeyframeWindow;
use crate::ba::Embeddings;

/// The normalised mean of a keyframe's features (`None` without features or when the
/// mean vanishes).
pub(super) fn global_descriptor(embeddings: &Embeddings) -> Option<Vec<f64>> {
    let dim = embeddings.dim;
    if dim == 0 {
        return None;
    }
    let mut mean = vec![0.0f64; dim];
    for cell in embeddings.data.chunks_exact(dim) {
        for (m, &v) in mean.iter_mut().zip(cell) {
            *m += f64::from(v);
        }
    }
    let norm = mean.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !(norm.is_finite() && norm > 0.0) {
        return None;
    }
    mean.iter_mut().for_each(|v| *v /= norm);
    Some(mean)
}

impl KeyframeWindow {
    /// Links the newest keyframe to its co-visible older window keyframes; returns how
    /// many pairs it linked.
    pub(super) fn link_covisible(&mut self, c: &WindowConfig) -> usize {
        let keyframes = &self.graph.keyframes;
        let Some(newest) = keyframes.len().checked_sub(1) else {
            return 0;
        };
        let gap = c.covis_gap.max(c.neighbours + 1);
        if c.covis_max == 0 || newest < gap {
            return 0;
        }
        let Some(own) = keyframes[newest]
            .embeddings
            .as_ref()
            .and_then(global_descriptor)
        else {
            return 0;
        };
        let mut candidates: Vec<(usize, f64)> = (0..=newest - gap)
            .filter_map(|k| {
                let other = global_descriptor(keyframes[k].embeddings.as_ref()?)?;
                (other.len() == own.len())
                    .then(|| (k, own.iter().zip(&other).map(|(a, b)| a * b).sum::<f64>()))
            })
            .filter(|&(_, cosine)| cosine > c.covis_threshold)
            .collect();
        candidates.sort_by(|a, b| b.1.total_cmp(&a.1));
        let mut linked = 0;
        for (other, _) in candidates.into_iter().take(c.covis_max) {
            if self.graph.edges.len() + 2 > c.max_edges {
                break;
            }
            self.link_both_ways(newest, other);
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
        t.window.link_covisible(&t.config.window)
    }
    use crate::tracker::{TrackerConfig, WindowConfig};
    use rvipe_calib::Se3;

    /// A tracker whose window holds keyframes with one-cell features `features`.
    fn window(features: &[[f32; 2]], config: TrackerConfig) -> Tracker {
        let mut t = Tracker::new(config, 8, 8);
        for f in features {
            t.window.graph.keyframes.push(Keyframe {
                camera_from_world: Se3::identity(),
                disparity: vec![1.0],
                disparity_prior: None,
                embeddings: Some(Embeddings {
                    dim: 2,
                    data: f.to_vec(),
                }),
            });
        }
        t
    }

    #[test]
    fn the_newest_keyframe_links_its_most_similar_older_ones() {
        // Newest (index 5) looks like 0 and 2, not like 1; 3 and 4 are neighbours.
        let features = [
            [2.0, 0.4],
            [0.0, 1.0],
            [1.0, 0.5],
            [1.0, 0.0],
            [1.0, 0.0],
            [1.0, 0.2],
        ];
        let config = TrackerConfig {
            window: WindowConfig {
                covis_max: 1,
                ..Default::default()
            },
            ..TrackerConfig::default()
        };
        let mut t = window(&features, config);
        assert_eq!(links(&mut t), 1);
        let pairs: Vec<(usize, usize)> = t.window.graph.edges.iter().map(|e| (e.i, e.j)).collect();
        assert_eq!(pairs, [(5, 0), (0, 5)], "the most similar, both ways");
        let mut t = window(&features, TrackerConfig::default());
        assert_eq!(links(&mut t), 2);
        assert!(t.window.graph.edges.iter().all(|e| e.i != 1 && e.j != 1));
        // Never past the edge budget, never without features.
        let config = TrackerConfig {
            window: WindowConfig {
                max_edges: 1,
                ..Default::default()
            },
            ..TrackerConfig::default()
        };
        assert_eq!(links(&mut window(&features, config)), 0);
        let mut t = window(&features, TrackerConfig::default());
        t.window.graph.keyframes[5].embeddings = None;
        assert_eq!(links(&mut t), 0);
    }

    #[test]
    fn the_global_descriptor_is_the_normalised_mean() {
        let e = Embeddings {
            dim: 2,
            data: vec![1.0, 0.0, 3.0, 4.0],
        };
        let g = global_descriptor(&e).unwrap();
        // mean (2, 2) → (1/√2, 1/√2)
        assert!((g[0] - 0.5f64.sqrt()).abs() < 1e-12 && (g[1] - g[0]).abs() < 1e-12);
        let zero = Embeddings {
            dim: 2,
            data: vec![1.0, 0.0, -1.0, 0.0],
        };
        assert!(global_descriptor(&zero).is_none());
        let nan = Embeddings {
            dim: 1,
            data: vec![f32::NAN],
        };
        assert!(global_descriptor(&nan).is_none());
    }
}
