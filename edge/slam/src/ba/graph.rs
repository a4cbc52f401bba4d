//! The factor graph state of dense bundle adjustment: keyframes on the flow grid, one
//! shared camera, directed edges with dense target correspondences.

use rvipe_calib::{Pinhole, Se3};

/// Dense embeddings of one keyframe on the grid, pixel-major (`height × width × dim`,
/// each pixel's `dim` components contiguous, so bilinear sampling reads four
/// contiguous vectors). Components are ordered by importance (PCA order): BA uses the
/// leading `k`.
#[derive(Debug, Clone, PartialEq)]
pub struct Embeddings {
    /// Stored components per pixel.
    pub dim: usize,
    /// `height · width · dim` values.
    pub data: Vec<f32>,
}

impl Embeddings {
    /// These embeddings as a sampling grid of `graph`'s size.
    pub fn grid<'a>(&'a self, graph: &Graph) -> super::embed::EmbeddingGrid<'a> {
        super::embed::EmbeddingGrid {
            data: &self.data,
            dim: self.dim,
            width: graph.width,
            height: graph.height,
            #[cfg(feature = "embedding-residual")]
            grams: super::embed::CellGrams::NONE,
        }
    }
}

/// One keyframe.
#[derive(Debug, Clone, PartialEq)]
pub struct Keyframe {
    /// World-to-camera pose `T_i` (the paper's convention).
    pub camera_from_world: Se3,
    /// Inverse depth (1/m) per grid pixel, row-major `height × width`; kept positive.
    pub disparity: Vec<f64>,
    /// Disparity prior per grid pixel (from a depth model), if any; non-finite values
    /// mean "no prior here".
    pub disparity_prior: Option<Vec<f64>>,
    /// Dense embeddings, if any.
    pub embeddings: Option<Embeddings>,
}

/// A directed edge `i → j`: for every grid pixel `u` of keyframe `i`, where it is seen
/// in keyframe `j` (`target`, grid pixels) and how much to trust each axis (`weight`,
/// 0 = ignore).
#[derive(Debug, Clone, PartialEq)]
pub struct Edge {
    /// Source keyframe index.
    pub i: usize,
    /// Target keyframe index.
    pub j: usize,
    /// Target correspondence per source pixel, `(x, y)` in grid pixels of `j`.
    pub target: Vec<[f32; 2]>,
    /// Confidence per source pixel and axis, `≥ 0`.
    pub weight: Vec<[f32; 2]>,
}

/// Why a graph is not usable.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GraphError {
    /// A per-pixel buffer has the wrong length.
    #[error("{what} has {got} values, expected {expected} ({width}×{height} grid)")]
    BadLength {
        /// Which buffer.
        what: &'static str,
        /// Values given.
        got: usize,
        /// Values expected.
        expected: usize,
        /// Grid width.
        width: usize,
        /// Grid height.
        height: usize,
    },
    /// An edge names a keyframe that does not exist, or links a keyframe to itself.
    #[error("edge {edge} links {i} → {j} in a graph of {keyframes} keyframes")]
    BadEdge {
        /// Edge index.
        edge: usize,
        /// Source.
        i: usize,
        /// Target.
        j: usize,
        /// Keyframe count.
        keyframes: usize,
    },
    /// Embedding dimensions differ between keyframes.
    #[error(
        "keyframe {keyframe} stores {got} embedding components, keyframe {first} stores {expected}"
    )]
    EmbeddingDim {
        /// Keyframe index.
        keyframe: usize,
        /// Its dimension.
        got: usize,
        /// The first keyframe with embeddings.
        first: usize,
        /// Its dimension.
        expected: usize,
    },
}

/// The graph: keyframes, edges and the shared camera, all on a `width × height` grid.
#[derive(Debug, Clone, PartialEq)]
pub struct Graph {
    /// Grid width, pixels.
    pub width: usize,
    /// Grid height, pixels.
    pub height: usize,
    /// The one camera, at grid scale (see [`Pinhole::scaled`]).
    pub intrinsics: Pinhole,
    /// Keyframes, oldest first.
    pub keyframes: Vec<Keyframe>,
    /// Edges.
    pub edges: Vec<Edge>,
}

impl Graph {
    /// Pixels per keyframe.
    pub fn pixels(&self) -> usize {
        self.width * self.height
    }

    /// Checks every buffer length and edge; the solver calls this before it starts.
    pub fn validate(&self) -> Result<(), GraphError> {
        let n = self.pixels();
        let len = |what, got: usize, expected: usize| {
            if got == expected {
                Ok(())
            } else {
                Err(GraphError::BadLength {
                    what,
                    got,
                    expected,
                    width: self.width,
                    height: self.height,
                })
            }
        };
        // Keyframes without embeddings may sit anywhere (their edges go without the
        // embedding term); those with them agree on the dimension.
        let first = self
            .keyframes
            .iter()
            .enumerate()
            .find_map(|(k, kf)| Some((k, kf.embeddings.as_ref()?.dim)));
        for (k, kf) in self.keyframes.iter().enumerate() {
            len("keyframe disparity", kf.disparity.len(), n)?;
            if let Some(p) = &kf.disparity_prior {
                len("disparity prior", p.len(), n)?;
            }
            if let Some(e) = &kf.embeddings {
                len("embeddings", e.data.len(), n * e.dim)?;
                if let Some((first, dim)) = first
                    && dim != e.dim
                {
                    return Err(GraphError::EmbeddingDim {
                        keyframe: k,
                        got: e.dim,
                        first,
                        expected: dim,
                    });
                }
            }
        }
        for (k, e) in self.edges.iter().enumerate() {
            if e.i >= self.keyframes.len() || e.j >= self.keyframes.len() || e.i == e.j {
                return Err(GraphError::BadEdge {
                    edge: k,
                    i: e.i,
                    j: e.j,
                    keyframes: self.keyframes.len(),
                });
            }
            len("edge targets", e.target.len(), n)?;
            len("edge weights", e.weight.len(), n)?;
        }
        Ok(())
    }

    /// `T_j · T_i⁻¹` of edge `e`.
    pub fn relative_pose(&self, e: &Edge) -> Se3 {
        self.keyframes[e.j].camera_from_world * self.keyframes[e.i].camera_from_world.inverse()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keyframe(dim: Option<usize>) -> Keyframe {
        Keyframe {
            camera_from_world: Se3::identity(),
            disparity: vec![1.0; 2],
            disparity_prior: None,
            embeddings: dim.map(|dim| Embeddings {
                dim,
                data: vec![0.5; 2 * dim],
            }),
        }
    }

    fn graph(dims: &[Option<usize>]) -> Graph {
        Graph {
            width: 2,
            height: 1,
            intrinsics: Pinhole::new(1.0, 1.0, 0.5, 0.0),
            keyframes: dims.iter().map(|&d| keyframe(d)).collect(),
            edges: Vec::new(),
        }
    }

    #[test]
    fn keyframes_without_embeddings_may_come_first() {
        assert_eq!(graph(&[None, Some(3), None, Some(3)]).validate(), Ok(()));
        assert_eq!(
            graph(&[None, Some(3), Some(4)]).validate(),
            Err(GraphError::EmbeddingDim {
                keyframe: 2,
                got: 4,
                first: 1,
                expected: 3
            })
        );
    }
}
