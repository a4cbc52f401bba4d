//! The per-pixel work of dense BA: the scratch each source keyframe owns, its
//! linearisation (`linearize.rs`) and energy (its part of the Schur complement:
//! `schur.rs`). Each function works on one source keyframe, so the solver runs them in
//! parallel over keyframes.
//!
//! Per pixel, only the target pose and the intrinsics are differentiated: with left
//! perturbations `T_ji = T_j T_i⁻¹` moves by `exp(ξ_j)` on the left and by
//! `exp(−Ad(T_ji) ξ_i)` for `ξ_i`, so `∂μ/∂ξ_i = ∂μ/∂ξ_j · M` with `M = −Ad(T_ji)`,
//! one 6×6 matrix per edge. Hessians, couplings and Schur blocks are summed per pixel
//! in these relative coordinates (10 parameters per edge instead of 16) and mapped to
//! `[ξ_i, ξ_j, K]` once per edge or keyframe.

use super::BaConfig;
#[cfg(feature = "embedding-residual")]
use super::embed::{CellDots, CellGram, CellGrams, EmbeddingGrid, EmbeddingModel};
use super::graph::Graph;
use super::project::{EdgeFrame, reproject_point};
use crate::kernel::huber_loss_and_weight;
#[cfg(feature = "embedding-residual")]
use rayon::prelude::*;
use rvipe_calib::Se3;

/// Local parameter layout of one edge: `ξ_i` (0..6), `ξ_j` (6..12), intrinsics (12..16).
pub(super) const LOCAL: usize = 16;
/// Relative layout of one edge's per-pixel work: `ξ_j` (0..6), intrinsics (6..10).
pub(super) const REL: usize = 10;
/// Absolute damping added to every diagonal entry, so unobserved directions stay
/// solvable.
pub(super) const DIAGONAL_FLOOR: f64 = 1e-6;

#[derive(Debug, Clone)]
pub(super) struct EdgeLin {
    pub(super) edge: usize,
    pub(super) j: usize,
    pub(super) h: [f64; LOCAL * LOCAL],
    pub(super) g: [f64; LOCAL],
    /// `M = −Ad(T_ji)` (row-major): `∂μ/∂ξ_i = ∂μ/∂ξ_j · M`.
    pub(super) source_map: [f64; 36],
    /// Robust weight per pixel, frozen for the energy evaluation of a step; negative
    /// where the pixel had no residual.
    pub(super) kernel_weight: Vec<f32>,
    /// Energy per pixel at linearisation, used if the pixel becomes invalid in a step.
    pub(super) energy_at: Vec<f32>,
    /// The embedding part of it; NaN where the pixel had no embedding term.
    #[cfg(feature = "embedding-residual")]
    pub(super) embed_at: Vec<f32>,
    /// Per pixel, the embedding term's last exact linearisation as a quadratic in `μ`.
    #[cfg(feature = "embedding-residual")]
    pub(super) embed_model: Vec<EmbeddingModel>,
    /// Per pixel, the embedding term's products with its last target cell.
    #[cfg(feature = "embedding-residual")]
    pub(super) embed_dots: Vec<CellDots>,
    pub(super) residuals: usize,
    /// Embedding terms of the last linearisation: linearised exactly, by the model, and
    /// of the exact ones those whose target cell's products were kept.
    #[cfg(feature = "embedding-residual")]
    pub(super) embed_counts: (usize, usize, usize),
}

#[derive(Debug, Clone, Default)]
pub(super) struct KeyframeLin {
    pub(super) edges: Vec<EdgeLin>,
    pub(super) hdd: Vec<f64>,
    pub(super) gd: Vec<f64>,
    pub(super) inv: Vec<f64>,
    /// `Jᵀ A J_d` summed per source pixel in the relative layout `[ξ_j per edge, K]`
    /// (pixels × `rel_len`, row-major): the coupling of `d_i(u)` with the cameras. An
    /// edge without a residual at `u` has zeros there.
    pub(super) coupling: Vec<f64>,
    /// `coupling` with row `u` scaled by `inv[u]`, scratch of the Schur complement.
    pub(super) weighted: Vec<f64>,
    pub(super) delta_d: Vec<f64>,
    /// The keyframe's disparities are held (see `BaConfig::frozen_disparities`): no
    /// Schur term, no disparity step.
    pub(super) frozen: bool,
    pub(super) prior_energy: f64,
    /// Per cell, whether the disparity prior counts (see `BaConfig::prior_min_stability`).
    pub(super) prior_on: Vec<bool>,
    /// The free entries of the local layout `[ξ_i, ξ_j per edge, K]`: `(local index,
    /// camera-vector slot)`.
    pub(super) active: Vec<(usize, usize)>,
    /// Entries of the relative layout `[ξ_j per edge, K]` (`K` while optimised).
    pub(super) rel_len: usize,
    /// `B` (local × relative, row-major): a pixel's local coupling is `B` times its
    /// relative one.
    pub(super) basis: Vec<f64>,
    /// Relative Schur block (upper block triangle) and its right-hand side.
    pub(super) schur_rel: Vec<f64>,
    pub(super) schur_rhs_rel: Vec<f64>,
    /// `B · schur_rel` (local × relative), scratch of the mapping.
    pub(super) schur_half: Vec<f64>,
    /// Local Schur block (full square, local × local) and its right-hand side.
    pub(super) schur: Vec<f64>,
    pub(super) schur_rhs: Vec<f64>,
    /// The camera step in the local layout (0 where fixed) and in the relative one.
    pub(super) local_step: Vec<f64>,
    pub(super) rel_step: Vec<f64>,
    pub(super) backup_disparity: Vec<f64>,
}

/// `v` as `len` copies of `value`, in its own buffer where that is large enough.
fn refill<T: Copy>(v: &mut Vec<T>, len: usize, value: T) {
    v.clear();
    v.resize(len, value);
}

impl EdgeLin {
    /// An edge's linearisation with no buffers yet ([`Self::reset`] sizes them).
    pub(super) fn empty() -> Self {
        Self {
            edge: 0,
            j: 0,
            h: [0.0; LOCAL * LOCAL],
            g: [0.0; LOCAL],
            source_map: [0.0; 36],
            kernel_weight: Vec::new(),
            energy_at: Vec::new(),
            #[cfg(feature = "embedding-residual")]
            embed_at: Vec::new(),
            #[cfg(feature = "embedding-residual")]
            embed_model: Vec::new(),
            #[cfg(feature = "embedding-residual")]
            embed_dots: Vec::new(),
            residuals: 0,
            #[cfg(feature = "embedding-residual")]
            embed_counts: (0, 0, 0),
        }
    }

    /// Graph edge `edge` (to keyframe `j`) over `n` pixels, nothing linearised yet.
    pub(super) fn reset(&mut self, edge: usize, j: usize, n: usize) {
        self.edge = edge;
        self.j = j;
        self.h = [0.0; LOCAL * LOCAL];
        self.g = [0.0; LOCAL];
        self.source_map = [0.0; 36];
        refill(&mut self.kernel_weight, n, 0.0);
        refill(&mut self.energy_at, n, 0.0);
        #[cfg(feature = "embedding-residual")]
        {
            refill(&mut self.embed_at, n, f32::NAN);
            refill(&mut self.embed_model, n, EmbeddingModel::NONE);
            refill(&mut self.embed_dots, n, CellDots::NONE);
            self.embed_counts = (0, 0, 0);
        }
        self.residuals = 0;
    }
}

impl KeyframeLin {
    /// A keyframe of `n` pixels with `edges` out of it, local and relative layouts of
    /// `l` and `nr` entries, nothing linearised yet and no active entries.
    pub(super) fn reset(
        &mut self,
        edges: Vec<EdgeLin>,
        n: usize,
        (l, nr): (usize, usize),
        frozen: bool,
    ) {
        self.edges = edges;
        for v in [
            &mut self.hdd,
            &mut self.gd,
            &mut self.inv,
            &mut self.delta_d,
        ] {
            refill(v, n, 0.0);
        }
        refill(&mut self.coupling, n * nr, 0.0);
        refill(&mut self.weighted, n * nr, 0.0);
        self.frozen = frozen;
        self.prior_energy = 0.0;
        refill(&mut self.prior_on, n, true);
        self.active.clear();
        self.rel_len = nr;
        refill(&mut self.basis, l * nr, 0.0);
        refill(&mut self.schur_rel, nr * nr, 0.0);
        refill(&mut self.schur_rhs_rel, nr, 0.0);
        refill(&mut self.schur_half, l * nr, 0.0);
        refill(&mut self.schur, l * l, 0.0);
        refill(&mut self.schur_rhs, l, 0.0);
        refill(&mut self.local_step, l, 0.0);
        refill(&mut self.rel_step, nr, 0.0);
        refill(&mut self.backup_disparity, n, 0.0);
    }
}

pub(super) struct PixelContext<'a> {
    pub(super) graph: &'a Graph,
    pub(super) config: &'a BaConfig,
    /// Stability fields of every keyframe (ARK only).
    pub(super) stability: Option<&'a [Vec<f64>]>,
    /// Per keyframe and cell, a weight in `[0, 1]` on every residual out of the cell
    /// (empty for a keyframe without one).
    pub(super) cell_weights: Option<&'a [Vec<f32>]>,
    /// Per keyframe, the leading `embed_k` embedding components packed contiguously
    /// where more are stored (empty otherwise): see [`compact_embeddings`].
    #[cfg(feature = "embedding-residual")]
    pub(super) compact: &'a [Vec<f32>],
    /// Per keyframe, its cells' Gram matrices over the leading `embed_k` components
    /// (empty where it has no embeddings): see [`cell_grams`].
    #[cfg(feature = "embedding-residual")]
    pub(super) grams: &'a [Vec<CellGram>],
}

#[cfg(feature = "embedding-residual")]
impl PixelContext<'_> {
    /// Keyframe `k`'s embeddings as BA samples them: the packed copy where there is one,
    /// with its cells' Gram matrices.
    fn embeddings(&self, k: usize) -> Option<EmbeddingGrid<'_>> {
        let grid = packed_grid(self.graph, self.config, self.compact, k)?;
        Some(EmbeddingGrid {
            grams: match self.grams.get(k) {
                Some(cells) if !cells.is_empty() => CellGrams {
                    k: self.config.embed_k.min(grid.dim),
                    cells,
                },
                _ => CellGrams::NONE,
            },
            ..grid
        })
    }

    /// The source and target grids of an edge when the embedding term is on.
    pub(super) fn edge_embeddings(
        &self,
        i: usize,
        j: usize,
    ) -> Option<(EmbeddingGrid<'_>, EmbeddingGrid<'_>)> {
        if self.config.gamma_embed > 0.0 {
            Some((self.embeddings(i)?, self.embeddings(j)?))
        } else {
            None
        }
    }
}

#[cfg(feature = "embedding-residual")]
/// Packs the leading `k` components of every keyframe whose embeddings store more
/// (`packed[k]` left empty otherwise, and for all when the term is off): a pixel's
/// sampled values are then one contiguous run, not `k` values at a stride of `dim`
/// (k = 64 of 256 stored: linearising ~1.8× faster). Buffers are reused.
pub(super) fn compact_embeddings(graph: &Graph, cfg: &BaConfig, packed: &mut Vec<Vec<f32>>) {
    packed.resize_with(graph.keyframes.len(), Vec::new);
    for (kf, out) in graph.keyframes.iter().zip(packed.iter_mut()) {
        out.clear();
        let Some(e) = kf.embeddings.as_ref() else {
            continue;
        };
        let k = cfg.embed_k;
        if cfg.gamma_embed <= 0.0 || k == 0 || e.dim <= k {
            continue;
        }
        for px in e.data.chunks_exact(e.dim) {
            out.extend_from_slice(&px[..k]);
        }
    }
}

#[cfg(feature = "embedding-residual")]
/// Keyframe `k`'s embeddings as BA samples them, without Gram matrices: the packed copy
/// where `compact` has one.
fn packed_grid<'a>(
    graph: &'a Graph,
    cfg: &BaConfig,
    compact: &'a [Vec<f32>],
    k: usize,
) -> Option<EmbeddingGrid<'a>> {
    let e = graph.keyframes[k].embeddings.as_ref()?;
    Some(match compact.get(k) {
        Some(packed) if !packed.is_empty() => EmbeddingGrid {
            data: packed,
            dim: cfg.embed_k,
            width: graph.width,
            height: graph.height,
            grams: CellGrams::NONE,
        },
        _ => e.grid(graph),
    })
}

#[cfg(feature = "embedding-residual")]
/// Builds, per keyframe with embeddings, its cells' Gram matrices over the leading
/// `embed_k` components of the grids BA samples (`compact`: [`compact_embeddings`]),
/// into `grams` (buffers reused; left empty for all when the term is off). ~10 dot
/// products per cell, once per preparation: each linearisation then needs five per
/// pixel instead of ten.
pub(super) fn cell_grams(
    graph: &Graph,
    cfg: &BaConfig,
    compact: &[Vec<f32>],
    grams: &mut Vec<Vec<CellGram>>,
) {
    grams.resize_with(graph.keyframes.len(), Vec::new);
    let build = |(k, out): (usize, &mut Vec<CellGram>)| {
        out.clear();
        if cfg.gamma_embed > 0.0
            && cfg.embed_k > 0
            && let Some(grid) = packed_grid(graph, cfg, compact, k)
        {
            grid.cell_grams(cfg.embed_k, out);
        }
    };
    if cfg.parallel {
        grams
            .par_iter_mut()
            .enumerate()
            .with_max_len(1)
            .for_each(build);
    } else {
        grams.iter_mut().enumerate().for_each(build);
    }
}

/// The camera-vector slots of keyframe `i`'s local Schur blocks `[ξ_i, ξ_j…, K]`,
/// element by element.
pub(super) fn block_slots<'a>(
    i: usize,
    kl: &'a KeyframeLin,
    pose_slot: &'a [Option<usize>],
    k_slot: Option<usize>,
) -> impl Iterator<Item = Option<usize>> + Clone + 'a {
    let own = (0..6).map(move |p| pose_slot[i].map(|s| s + p));
    let targets = kl
        .edges
        .iter()
        .flat_map(move |el| (0..6).map(move |p| pose_slot[el.j].map(|s| s + p)));
    let k = (0..4).map(move |p| k_slot.map(|s| s + p));
    own.chain(targets).chain(k)
}

/// Every grid cell row by row: `(index, x, y)` (no division per pixel).
#[inline]
pub(super) fn grid_cells(width: usize, height: usize) -> impl Iterator<Item = (usize, f64, f64)> {
    (0..height).flat_map(move |y| (0..width).map(move |x| (y * width + x, x as f64, y as f64)))
}

/// `M = −Ad(T_ji)` of an edge, row-major.
pub(super) fn source_map(camera_j_from_camera_i: &Se3) -> [f64; 36] {
    let ad = camera_j_from_camera_i.adjoint();
    let mut m = [0.0; 36];
    for r in 0..6 {
        for c in 0..6 {
            m[r * 6 + c] = -ad[(r, c)];
        }
    }
    m
}

pub(super) fn energy_keyframe(ctx: &PixelContext<'_>, i: usize, kl: &KeyframeLin) -> f64 {
    let (graph, cfg) = (ctx.graph, ctx.config);
    let kf = &graph.keyframes[i];
    let w = graph.width;
    let mut energy = 0.0;
    for el in &kl.edges {
        let edge = &graph.edges[el.edge];
        let frame = EdgeFrame::new(&graph.relative_pose(edge));
        #[cfg(feature = "embedding-residual")]
        let embeddings = ctx.edge_embeddings(i, edge.j);
        for (u, x, y) in grid_cells(w, graph.height) {
            let kw = el.kernel_weight[u] as f64;
            if kw < 0.0 {
                continue;
            }
            let Some(mu) = reproject_point(
                &graph.intrinsics,
                &frame,
                x,
                y,
                kf.disparity[u],
                cfg.min_depth_m,
            ) else {
                energy += el.energy_at[u] as f64;
                continue;
            };
            let [wx, wy] = edge.weight[u];
            let t = edge.target[u];
            let (rx, ry) = (t[0] as f64 - mu[0], t[1] as f64 - mu[1]);
            let e_px = cfg.gamma_photo * kw * (wx as f64 * rx * rx + wy as f64 * ry * ry);
            #[cfg(feature = "embedding-residual")]
            let e_px = match embedding_energy(cfg, embeddings.as_ref(), el, u, mu, [wx, wy]) {
                Some(e) => e_px + e,
                None => e_px,
            };
            energy += e_px;
        }
    }
    if let Some(prior) = &kf.disparity_prior
        && cfg.alpha_disp > 0.0
    {
        for ((d, p), on) in kf.disparity.iter().zip(prior).zip(&kl.prior_on) {
            if *on && p.is_finite() {
                energy += cfg.alpha_disp * prior_term(cfg, d - p, *p).1;
            }
        }
    }
    energy
}

/// The embedding part of a pixel-edge's energy at `μ` where it counted at
/// linearisation (none where it did not); if its sample left the grid, its
/// linearisation value stands in. Near its last exact linearisation it is the model's
/// (as `linearize_keyframe`).
#[cfg(feature = "embedding-residual")]
fn embedding_energy(
    cfg: &BaConfig,
    embeddings: Option<&(EmbeddingGrid<'_>, EmbeddingGrid<'_>)>,
    el: &EdgeLin,
    u: usize,
    mu: [f64; 2],
    [wx, wy]: [f32; 2],
) -> Option<f64> {
    let embed_at = el.embed_at[u];
    let (zi, zj) = embeddings?;
    if embed_at.is_nan() {
        return None;
    }
    let residual_sq = match el.embed_model[u].within(mu, cfg.embed_reuse_px, cfg.embed_lambda) {
        Some(lin) => Some(lin.residual_sq),
        None => zj
            .cosine_cached(
                &zi.data[u * zi.dim..(u + 1) * zi.dim],
                mu,
                cfg.embed_k,
                &el.embed_dots[u],
            )
            .map(|cs| cfg.embed_lambda.powi(2) * 2.0 * (1.0 - cs)),
    };
    Some(match residual_sq {
        Some(r) => cfg.gamma_embed * 0.5 * (wx + wy) as f64 * r,
        None => embed_at as f64,
    })
}

/// The disparity prior's IRLS weight and loss for a cell `diff` away from its prior
/// value `prior` (Huber at `prior_huber · prior`; quadratic when that is infinite).
pub(super) fn prior_term(cfg: &BaConfig, diff: f64, prior: f64) -> (f64, f64) {
    let delta = if cfg.prior_huber.is_finite() {
        cfg.prior_huber * prior.abs()
    } else {
        f64::INFINITY
    };
    huber_loss_and_weight(diff, delta)
}
