//! Dense bundle adjustment over poses, disparities and intrinsics (paper Sec. III-C to
//! III-E).
//!
//! Energy (all terms on the `H/8 × W/8` grid):
//!
//! `E = γ_photo · Σ w_k · (w_x r_x² + w_y r_y²) + γ_embed · Σ w̄ · ‖r_e‖² + α_disp · Σ (d − d_prior)²
//!      + w_pp · ((cx − cx₀)² + (cy − cy₀)²)`
//!
//! - flow: `r = target − μ_ij(u)`, `μ_ij(u) = Π(T_j T_i⁻¹ Π⁻¹(u, d_i(u)))`, per-axis
//!   confidences `(w_x, w_y)` from the flow operator, robust IRLS weight `w_k` from the
//!   chosen [`Kernel`] (ARK: shape from the stability field of keyframe `i`);
//! - embedding: `r_e = λ (ẑ_i − normalize(Ẑ_j(μ)))`, weighted by the pixel's mean flow
//!   confidence `w̄`; built only with the `embedding-residual` feature (off by default:
//!   it did not earn its cost, docs/measurements.md);
//! - disparity prior where a finite prior exists;
//! - a weak prior holding the principal point near the image centre `(cx₀, cy₀)` while
//!   intrinsics are optimised.
//!
//! Solver: Levenberg–Marquardt-damped Gauss–Newton. Disparities are eliminated by the
//! Schur complement (their block is diagonal); the reduced system over the free poses
//! (6 each, left perturbation `T ← exp(ξ)·T`) and the intrinsics (4) is solved by a
//! dense Cholesky factorisation (faer); disparities are back-substituted and kept above
//! `min_disparity`. The oldest `fixed_poses` keyframes fix the gauge; the oldest
//! `frozen_disparities` keep their disparities. A step that does
//! not lower the energy is rolled back and the damping raised.

#[cfg(feature = "embedding-residual")]
mod basis;
pub mod embed;
pub mod graph;
mod linearize;
mod pixels;
pub(crate) mod project;
mod rows;
mod schur;
mod solver;

pub use graph::{Edge, Embeddings, Graph, GraphError, Keyframe};
pub use solver::BundleAdjuster;

use crate::kernel::Kernel;

/// Parameters of the bundle adjustment.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaConfig {
    /// Gauss–Newton iterations (linearisations) per [`BundleAdjuster::optimize`] call.
    pub iterations: usize,
    /// Weight of the flow term.
    pub gamma_photo: f64,
    /// Weight of the embedding term (0 switches it off).
    #[cfg(feature = "embedding-residual")]
    pub gamma_embed: f64,
    /// `λ` of the embedding residual.
    #[cfg(feature = "embedding-residual")]
    pub embed_lambda: f64,
    /// Leading embedding components used by BA (its stability field, and the
    /// embedding term).
    pub embed_k: usize,
    /// Within a solve, a pixel-edge whose reprojection moved less than this (grid
    /// pixels, on both axes) since its embedding term was last linearised exactly counts
    /// that term by the quadratic of that linearisation ([`embed::EmbeddingModel`]) —
    /// the flow term's cost instead of `O(embed_k)` — and is linearised exactly again
    /// once it moves further. Every solve starts exact. 0: exact at every
    /// linearisation (plain Gauss–Newton).
    #[cfg(feature = "embedding-residual")]
    pub embed_reuse_px: f64,
    /// Weight of the disparity prior.
    pub alpha_disp: f64,
    /// Huber threshold of the disparity prior as a fraction of the prior's value: a
    /// cell further than that from its prior is pulled with a constant force instead of
    /// one growing with the difference (infinite: the paper's quadratic `E_reg`).
    pub prior_huber: f64,
    /// Cells whose stability `S` under [`StabilityCells::MAP`] (computed for this under
    /// every kernel) is below this get no disparity prior: a depth prior pins a moving
    /// object's cell at its true depth, where its flow, which the static scene cannot
    /// explain, then pulls the poses instead of the cell's disparity. Cells without a
    /// stability estimate count 0.5; keyframes without embeddings keep every prior this
    /// check would take. 0 gives every cell its prior (the paper).
    pub prior_min_stability: f64,
    /// Cells whose confident correspondences agree with their reprojection (within
    /// `prior_agreement_px`) on less than this fraction of the keyframe's
    /// edges get no disparity prior either: the same rule without embeddings, and
    /// without the embeddings' blind spot, a moving object whose reprojection lands on
    /// itself again (class-level features agree there). Cells without a confident
    /// correspondence keep their prior. 0 switches the check off.
    pub prior_min_agreement: f64,
    /// The residual (grid pixels) within which a correspondence agrees for
    /// `prior_min_agreement`.
    pub prior_agreement_px: f64,
    /// Optimise `(fx, fy, cx, cy)`.
    pub optimize_intrinsics: bool,
    /// Weight of the prior holding the principal point at the image centre.
    pub principal_point_prior: f64,
    /// The oldest this many keyframes are held fixed (gauge).
    pub fixed_poses: usize,
    /// The oldest this many keyframes keep their disparities as they are (keyframes
    /// brought back from outside a sliding window as fixed references: their depth
    /// was estimated already and holds the scale they were estimated at).
    pub frozen_disparities: usize,
    /// Robust kernel on the flow term.
    pub kernel: Kernel,
    /// Disparities are kept at or above this (1/m).
    pub min_disparity: f64,
    /// Points nearer than this (metres) in the target camera are dropped.
    pub min_depth_m: f64,
    /// Initial Levenberg–Marquardt damping (relative to the diagonal).
    pub lambda_init: f64,
    /// Smallest damping.
    pub lambda_min: f64,
    /// Largest damping; reaching it ends the solve.
    pub lambda_max: f64,
    /// An accepted step that lowers the energy by less than this fraction ends the
    /// solve (`BaReport::converged`); 0 runs every iteration.
    pub min_relative_decrease: f64,
    /// Run the per-pixel work in parallel over source keyframes (rayon's current pool).
    pub parallel: bool,
}

impl Default for BaConfig {
    fn default() -> Self {
        Self {
            iterations: 4,
            gamma_photo: 1.0,
            #[cfg(feature = "embedding-residual")]
            gamma_embed: 0.1,
            #[cfg(feature = "embedding-residual")]
            embed_lambda: 2.0,
            embed_k: 64,
            #[cfg(feature = "embedding-residual")]
            embed_reuse_px: 0.05,
            alpha_disp: 1.0,
            prior_huber: f64::INFINITY,
            prior_min_stability: 0.0,
            prior_min_agreement: 0.0,
            prior_agreement_px: StabilityCells::MAP_MAX_RESIDUAL_PX,
            optimize_intrinsics: false,
            principal_point_prior: 1e-2,
            fixed_poses: 1,
            frozen_disparities: 0,
            kernel: Kernel::Off,
            min_disparity: 1e-3,
            min_depth_m: 0.1,
            lambda_init: 1e-4,
            lambda_min: 1e-7,
            lambda_max: 1e4,
            min_relative_decrease: 0.0,
            parallel: true,
        }
    }
}

/// What a solve did.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaReport {
    /// Linearisations performed.
    pub linearizations: usize,
    /// Steps accepted.
    pub accepted: usize,
    /// Steps rolled back.
    pub rejected: usize,
    /// Energy at the start.
    pub initial_energy: f64,
    /// Energy at the end (with the last linearisation's robust weights).
    pub final_energy: f64,
    /// Damping at the end.
    pub lambda: f64,
    /// Pixel–edge flow residuals used in the last linearisation.
    pub residuals: usize,
    /// Embedding terms linearised exactly, summed over the solve's linearisations.
    #[cfg(feature = "embedding-residual")]
    pub embedding_exact: usize,
    /// Embedding terms counted by their model (`BaConfig::embed_reuse_px`), summed
    /// likewise.
    #[cfg(feature = "embedding-residual")]
    pub embedding_reused: usize,
    /// Of the exact ones, those whose target cell's dot products were kept from an
    /// earlier linearisation of the solve (`embed::CellDots`: the same numbers without
    /// the `O(k)` products), summed likewise.
    #[cfg(feature = "embedding-residual")]
    pub embedding_cells_kept: usize,
    /// Whether the budget of [`BundleAdjuster::optimize_within`] stopped it early.
    pub cut: bool,
    /// Whether a step below `BaConfig::min_relative_decrease` stopped it early.
    pub converged: bool,
}

/// Why a solve failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BaError {
    /// The graph is inconsistent.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// Nothing to optimise: every pose fixed and intrinsics off, or no residuals.
    #[error("nothing to optimise ({free_poses} free poses, {residuals} residuals)")]
    Empty {
        /// Free poses.
        free_poses: usize,
        /// Residuals.
        residuals: usize,
    },
    /// The reduced system could not be factorised even with the largest damping.
    #[error("reduced camera system is not positive definite")]
    NotPositiveDefinite,
    /// A non-finite value appeared in the state or the system.
    #[error("non-finite value in the {0}")]
    NonFinite(&'static str),
}

/// Which cells of an edge count towards the stability field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum StabilityCells {
    /// Only cells with a confident correspondence (what the BA weighs).
    Confident,
    /// Every cell whose reprojection lands in the other keyframe (what a map needs:
    /// the flow's forward-backward check rejects most cells on a walking person, which
    /// would otherwise stay unknown); a cell whose confident correspondence lies more
    /// than `max_residual_px` grid pixels from its reprojection counts a cosine of at
    /// most 0 for that edge: the geometry says it did not stay where it was.
    Map {
        /// Reprojection error (grid pixels) beyond which a correspondence disagrees.
        max_residual_px: f64,
    },
}

impl StabilityCells {
    /// The map's choice, 0.5 grid px (measured: docs/design-notes.md).
    pub const MAP: Self = Self::Map {
        max_residual_px: Self::MAP_MAX_RESIDUAL_PX,
    };
    /// [`Self::MAP`]'s residual (grid pixels).
    pub const MAP_MAX_RESIDUAL_PX: f64 = 0.5;
}

/// Calls `visit(edge, u, uv_in_j)` for every cell `u` of every edge `keep` accepts whose
/// reprojection under the current estimate exists (`uv_in_j`: where it lands in the
/// target, grid pixels), with `confident_only` only where the edge has a confident
/// correspondence.
fn for_each_reprojection(
    graph: &Graph,
    confident_only: bool,
    keep: impl Fn(&Edge) -> bool,
    mut visit: impl FnMut(&Edge, usize, [f64; 2]),
) {
    for e in graph.edges.iter().filter(|e| keep(e)) {
        let tji = graph.relative_pose(e);
        let disp = &graph.keyframes[e.i].disparity;
        for (u, &d) in disp.iter().enumerate() {
            let [wx, wy] = e.weight[u];
            if confident_only && !(wx > 0.0 || wy > 0.0) {
                continue; // no correspondence: occluded or out of view in j
            }
            let uv = nalgebra::Vector2::new((u % graph.width) as f64, (u / graph.width) as f64);
            if let Some(r) = rvipe_calib::reproject(&graph.intrinsics, &tji, &uv, d) {
                visit(e, u, [r.uv_in_j.x, r.uv_in_j.y]);
            }
        }
    }
}

/// Whether an edge's confident correspondence at cell `u` lies more than `max_px` grid
/// pixels from the reprojection `uv`.
fn disagrees(e: &Edge, u: usize, uv: [f64; 2], max_px: f64) -> bool {
    let t = e.target[u];
    let (dx, dy) = (t[0] as f64 - uv[0], t[1] as f64 - uv[1]);
    dx * dx + dy * dy > max_px * max_px
}

/// Per keyframe and cell, the fraction of its confident correspondences that agree with
/// their reprojection within `max_residual_px` grid pixels (1 where it has none).
pub fn agreement_field(graph: &Graph, max_residual_px: f64) -> Vec<Vec<f64>> {
    let n = graph.pixels();
    let mut agree = vec![vec![0u32; n]; graph.keyframes.len()];
    let mut count = vec![vec![0u32; n]; graph.keyframes.len()];
    for_each_reprojection(
        graph,
        true,
        |_| true,
        |e, u, uv| {
            count[e.i][u] += 1;
            agree[e.i][u] += u32::from(!disagrees(e, u, uv, max_residual_px));
        },
    );
    agree
        .iter()
        .zip(&count)
        .map(|(a, c)| {
            a.iter()
                .zip(c)
                .map(|(&a, &c)| {
                    if c == 0 {
                        1.0
                    } else {
                        f64::from(a) / f64::from(c)
                    }
                })
                .collect()
        })
        .collect()
}

/// The temporal stability field `S_i(u)` of every keyframe (paper Eq. 8) under the
/// current estimate, from the cosine similarities over the keyframe's outgoing edges,
/// counting the cells `cells` says. Pixels with no valid edge get 0.5 (unknown), as do
/// keyframes without embeddings.
pub fn stability_field(graph: &Graph, config: &BaConfig, cells: StabilityCells) -> Vec<Vec<f64>> {
    stability_of(graph, config, cells, 0..graph.keyframes.len())
}

/// [`stability_field`] of the keyframes `of` only (one entry each, in order): the
/// edges out of the others are not visited.
pub fn stability_of(
    graph: &Graph,
    config: &BaConfig,
    cells: StabilityCells,
    of: std::ops::Range<usize>,
) -> Vec<Vec<f64>> {
    let n = graph.pixels();
    let of = of.start.min(graph.keyframes.len())..of.end.min(graph.keyframes.len());
    let mut sum = vec![vec![0.0; n]; of.len()];
    let mut sum2 = vec![vec![0.0; n]; of.len()];
    let mut count = vec![vec![0u32; n]; of.len()];
    let confident_only = cells == StabilityCells::Confident;
    let with_embeddings = |e: &Edge| {
        of.contains(&e.i)
            && graph.keyframes[e.i].embeddings.is_some()
            && graph.keyframes[e.j].embeddings.is_some()
    };
    for_each_reprojection(graph, confident_only, with_embeddings, |e, u, uv| {
        let (Some(zi), Some(zj)) = (
            &graph.keyframes[e.i].embeddings,
            &graph.keyframes[e.j].embeddings,
        ) else {
            return;
        };
        let cs = zj
            .grid(graph)
            .cosine(&zi.data[u * zi.dim..(u + 1) * zi.dim], uv, config.embed_k);
        let [wx, wy] = e.weight[u];
        let confident = wx > 0.0 || wy > 0.0;
        let disagrees = match cells {
            StabilityCells::Map { max_residual_px } if confident => {
                disagrees(e, u, uv, max_residual_px)
            }
            _ => false,
        };
        let cs = cs.map(|cs| if disagrees { cs.min(0.0) } else { cs });
        if let Some(cs) = cs {
            let k = e.i - of.start;
            sum[k][u] += cs;
            sum2[k][u] += cs * cs;
            count[k][u] += 1;
        }
    });
    (0..of.len())
        .map(|k| {
            (0..n)
                .map(|u| {
                    crate::kernel::stability_from_moments(
                        count[k][u] as usize,
                        sum[k][u],
                        sum2[k][u],
                    )
                    .unwrap_or(0.5)
                })
                .collect()
        })
        .collect()
}
