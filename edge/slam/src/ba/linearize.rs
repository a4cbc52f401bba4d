//! One source keyframe's linearisation, in two passes per chunk of [`CHUNK`] pixels:
//! first each pixel's reprojection, Jacobian rows, flow residual and stability; then,
//! for the whole chunk, the robust weights ([`Kernel::weights`], eight at a time), the
//! embedding terms (exact ones [`LANES`] at a time) and the sums. Run one pixel after
//! another, the weight's power and the embedding term's square roots were long
//! dependency chains that the next pixel, hundreds of instructions later, could not
//! overlap; batched they run side by side.
//!
//! [`Kernel::weights`]: crate::kernel::Kernel::weights

use super::BaConfig;
#[cfg(feature = "embedding-residual")]
use super::embed::{EmbeddingGrid, EmbeddingLin, EmbeddingModel, LANES};
use super::graph::Keyframe;
use super::pixels::{EdgeLin, KeyframeLin, PixelContext, REL, grid_cells, prior_term, source_map};
use super::project::{EdgeFrame, reproject_with_jacobians};
use super::rows::{CHUNK, EdgeSums, Pending, expand_edge, fill_basis};
use crate::kernel::WEIGHT_LANES;

/// What the chunk pass needs of each pending pixel besides its rows.
#[derive(Clone, Copy)]
struct PixelIn {
    /// `μ` (for the embedding term), the flow residual `target − μ` and the confidence
    /// weights (the cell is `Pending::cells`).
    #[cfg(feature = "embedding-residual")]
    mu: [f64; 2],
    res: [f64; 2],
    w: [f32; 2],
    /// The previous linearisation's robust weight (negative: no residual then) and
    /// embedding energy (NaN: none), for the energy of this state under them.
    kw_prev: f32,
    #[cfg(feature = "embedding-residual")]
    embed_prev: f32,
}

/// The chunk's per-pixel inputs; residual magnitudes and stabilities as the weights'
/// lanes take them (entries past the chunk's length are stale and ignored).
struct ChunkIn<'a> {
    px: [PixelIn; CHUNK],
    rn: [f64; CHUNK],
    stability: [f64; CHUNK],
    /// The source cell's weight from the caller (`BundleAdjuster::set_cell_weights`).
    cell_weight: [f32; CHUNK],
    /// The edge's source and target embeddings when its embedding term is on.
    #[cfg(feature = "embedding-residual")]
    embeddings: Option<(EmbeddingGrid<'a>, EmbeddingGrid<'a>)>,
    #[cfg(not(feature = "embedding-residual"))]
    embeddings: std::marker::PhantomData<&'a ()>,
}

/// Sums of a linearisation pass: this state's energy and its energy under the previous
/// linearisation's weights.
#[derive(Default)]
struct Energies {
    now: f64,
    previous: f64,
}

pub(super) fn linearize_keyframe(
    ctx: &PixelContext<'_>,
    i: usize,
    kl: &mut KeyframeLin,
) -> (f64, f64) {
    let graph = ctx.graph;
    let cfg = ctx.config;
    let kf: &Keyframe = &graph.keyframes[i];
    kl.hdd.fill(0.0);
    kl.gd.fill(0.0);
    kl.coupling.fill(0.0);
    let (m, row_len) = (kl.edges.len(), kl.rel_len);
    let w = graph.width;
    let mut energies = Energies::default();
    let mut pending = Pending::new();
    let none = PixelIn {
        #[cfg(feature = "embedding-residual")]
        mu: [0.0; 2],
        res: [0.0; 2],
        w: [0.0; 2],
        kw_prev: -1.0,
        #[cfg(feature = "embedding-residual")]
        embed_prev: f32::NAN,
    };
    let mut chunk = ChunkIn {
        px: [none; CHUNK],
        rn: [0.0; CHUNK],
        stability: [0.5; CHUNK],
        cell_weight: [1.0; CHUNK],
        #[cfg(feature = "embedding-residual")]
        embeddings: None,
        #[cfg(not(feature = "embedding-residual"))]
        embeddings: std::marker::PhantomData,
    };
    let cell_weights = ctx
        .cell_weights
        .and_then(|f| f.get(i))
        .filter(|f| !f.is_empty());
    for (e, el) in kl.edges.iter_mut().enumerate() {
        let edge = &graph.edges[el.edge];
        let relative = graph.relative_pose(edge);
        let frame = EdgeFrame::new(&relative);
        el.source_map = source_map(&relative);
        // Relative parameters in use: ξ_j, and intrinsics only when optimised.
        let nr = if cfg.optimize_intrinsics { REL } else { 6 };
        let mut sums = EdgeSums {
            hr: [0.0; REL * REL],
            gr: [0.0; REL],
            nr,
            e,
            m,
            coupling: &mut kl.coupling,
            row_len,
            hdd: &mut kl.hdd,
            gd: &mut kl.gd,
        };
        #[cfg(feature = "embedding-residual")]
        {
            chunk.embeddings = ctx.edge_embeddings(i, edge.j);
            el.embed_counts = (0, 0, 0);
        }
        el.residuals = 0;
        for (u, x, y) in grid_cells(w, graph.height) {
            // The previous linearisation's per-pixel state, for the energy of this state
            // under the previous robust weights (what `energy` would compute).
            let (kw_prev, energy_prev) = (el.kernel_weight[u], el.energy_at[u]);
            #[cfg(feature = "embedding-residual")]
            let embed_prev = std::mem::replace(&mut el.embed_at[u], f32::NAN);
            el.kernel_weight[u] = -1.0;
            el.energy_at[u] = 0.0;
            let [wx, wy] = edge.weight[u];
            if !(wx > 0.0 || wy > 0.0) {
                continue;
            }
            let d = kf.disparity[u];
            let Some(r) =
                reproject_with_jacobians(&graph.intrinsics, &frame, x, y, d, cfg.min_depth_m)
            else {
                if kw_prev >= 0.0 {
                    energies.previous += energy_prev as f64;
                }
                continue;
            };
            let t = edge.target[u];
            let res = [t[0] as f64 - r.mu[0], t[1] as f64 - r.mu[1]];
            let p = pending.len;
            chunk.rn[p] = (res[0] * res[0] + res[1] * res[1]).sqrt();
            // An edge is as stable as the less stable of its two ends (the target end
            // read at the nearest pixel to μ).
            chunk.stability[p] = ctx.stability.map_or(0.5, |field| {
                let (x, y) = (r.mu[0].round(), r.mu[1].round());
                let target =
                    if x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < graph.height {
                        field[edge.j][y as usize * w + x as usize]
                    } else {
                        0.5
                    };
                field[i][u].min(target)
            });
            chunk.cell_weight[p] = cell_weights.map_or(1.0, |f| f[u]);
            chunk.px[p] = PixelIn {
                #[cfg(feature = "embedding-residual")]
                mu: r.mu,
                res,
                w: [wx, wy],
                kw_prev,
                #[cfg(feature = "embedding-residual")]
                embed_prev,
            };
            let rows = &mut pending.rows[p];
            rows.j0[..6].copy_from_slice(&r.jj[0]);
            rows.j1[..6].copy_from_slice(&r.jj[1]);
            rows.j0[6..].copy_from_slice(&r.jk[0]);
            rows.j1[6..].copy_from_slice(&r.jk[1]);
            rows.jd = r.jd;
            pending.cells[p] = u;
            pending.len += 1;
            if pending.len == CHUNK {
                finish_chunk(cfg, &chunk, el, &mut pending, &mut energies);
                sums.flush(&mut pending);
            }
        }
        finish_chunk(cfg, &chunk, el, &mut pending, &mut energies);
        sums.flush(&mut pending);
        let (mut hr, gr) = (sums.hr, sums.gr);
        expand_edge(el, &mut hr, &gr, nr);
    }
    fill_basis(kl);
    kl.prior_energy = 0.0;
    if let Some(prior) = &kf.disparity_prior
        && cfg.alpha_disp > 0.0
    {
        let cells = kl.hdd.iter_mut().zip(kl.gd.iter_mut()).zip(&kl.prior_on);
        for (((hdd, gd), on), (p, d)) in cells.zip(prior.iter().zip(&kf.disparity)) {
            if *on && p.is_finite() {
                let diff = d - p;
                let (w, e) = prior_term(cfg, diff, *p);
                *hdd += cfg.alpha_disp * w;
                *gd -= cfg.alpha_disp * w * diff;
                kl.prior_energy += cfg.alpha_disp * e;
            }
        }
    }
    (energies.now, energies.previous + kl.prior_energy)
}

/// The chunk pass over the pending pixels: their robust weights, `μ`-space information
/// `A` and right-hand side `b` (the rows' `a`, `b`), embedding terms, energies and
/// per-pixel state; the rows are then ready to be summed.
fn finish_chunk(
    cfg: &BaConfig,
    chunk: &ChunkIn<'_>,
    el: &mut EdgeLin,
    pending: &mut Pending,
    energies: &mut Energies,
) {
    let n = pending.len;
    if n == 0 {
        return;
    }
    let mut kw = [0.0f32; CHUNK];
    for ((out, rn), s) in kw
        .as_chunks_mut::<WEIGHT_LANES>()
        .0
        .iter_mut()
        .zip(chunk.rn.as_chunks::<WEIGHT_LANES>().0)
        .zip(chunk.stability.as_chunks::<WEIGHT_LANES>().0)
        .take(n.div_ceil(WEIGHT_LANES))
    {
        *out = cfg.kernel.weights(rn, s);
    }
    for (kw, c) in kw.iter_mut().zip(&chunk.cell_weight).take(n) {
        *kw *= c;
    }
    let mut e_px = [0.0f64; CHUNK];
    for p in 0..n {
        let PixelIn { res, w, .. } = chunk.px[p];
        let kw = kw[p] as f64;
        let (ax, ay) = (
            cfg.gamma_photo * kw * w[0] as f64,
            cfg.gamma_photo * kw * w[1] as f64,
        );
        let rows = &mut pending.rows[p];
        rows.a = [ax, 0.0, ay];
        rows.b = [ax * res[0], ay * res[1]];
        e_px[p] = ax * res[0] * res[0] + ay * res[1] * res[1];
    }
    // The embedding part of each pixel's energy, where it has one.
    #[cfg(feature = "embedding-residual")]
    let mut embed_now = [f64::NAN; CHUNK];
    #[cfg(feature = "embedding-residual")]
    add_embedding_terms(cfg, chunk, el, pending, &mut e_px, &mut embed_now);
    for p in 0..n {
        let u = pending.cells[p];
        let PixelIn {
            res, w, kw_prev, ..
        } = chunk.px[p];
        if kw_prev >= 0.0 {
            let flow = w[0] as f64 * res[0] * res[0] + w[1] as f64 * res[1] * res[1];
            energies.previous += cfg.gamma_photo * kw_prev as f64 * flow;
            #[cfg(feature = "embedding-residual")]
            if !chunk.px[p].embed_prev.is_nan() {
                let (now, prev) = (embed_now[p], chunk.px[p].embed_prev);
                energies.previous += if now.is_nan() { prev as f64 } else { now };
            }
        }
        el.kernel_weight[u] = kw[p];
        el.energy_at[u] = e_px[p] as f32;
        energies.now += e_px[p];
        el.residuals += 1;
    }
}

/// Adds the chunk's embedding terms (where the edge has them) to the pending rows and
/// the pixels' energies `e_px`; `embed_now` gets each pixel's embedding part (NaN where
/// it has none).
#[cfg(feature = "embedding-residual")]
fn add_embedding_terms(
    cfg: &BaConfig,
    chunk: &ChunkIn<'_>,
    el: &mut EdgeLin,
    pending: &mut Pending,
    e_px: &mut [f64; CHUNK],
    embed_now: &mut [f64; CHUNK],
) {
    let Some((zi, zj)) = &chunk.embeddings else {
        return;
    };
    let n = pending.len;
    let mut add = |p: usize, lin: &EmbeddingLin, el: &mut EdgeLin| {
        let (u, w) = (pending.cells[p], chunk.px[p].w);
        let we = cfg.gamma_embed * 0.5 * (w[0] + w[1]) as f64;
        let rows = &mut pending.rows[p];
        for (a, h) in rows.a.iter_mut().zip(lin.information) {
            *a += we * h;
        }
        rows.b[0] -= we * lin.gradient[0];
        rows.b[1] -= we * lin.gradient[1];
        e_px[p] += we * lin.residual_sq;
        el.embed_at[u] = (we * lin.residual_sq) as f32;
        embed_now[p] = we * lin.residual_sq;
    };
    // By the model near its last exact linearisation, else exactly, a few at once.
    let mut exact = [(0usize, [0.0f64; 2]); CHUNK];
    let mut slot = [0usize; CHUNK];
    let mut ne = 0;
    for p in 0..n {
        let (u, mu) = (pending.cells[p], chunk.px[p].mu);
        match el.embed_model[u].within(mu, cfg.embed_reuse_px, cfg.embed_lambda) {
            Some(lin) => {
                el.embed_counts.1 += 1;
                add(p, &lin, el);
            }
            None => {
                (exact[ne], slot[ne]) = ((u, mu), p);
                ne += 1;
            }
        }
    }
    let mut out = [None; LANES];
    let (k, lambda) = (cfg.embed_k, cfg.embed_lambda);
    for (lanes, slots) in exact[..ne].chunks(LANES).zip(slot[..ne].chunks(LANES)) {
        zj.linearize_lanes(zi, lanes, k, lambda, &mut el.embed_dots, &mut out);
        for ((&(u, mu), &p), lin) in lanes.iter().zip(slots).zip(&out) {
            el.embed_model[u] =
                lin.map_or(EmbeddingModel::NONE, |(l, _)| EmbeddingModel::new(mu, &l));
            if let Some((lin, kept)) = lin {
                el.embed_counts.0 += 1;
                el.embed_counts.2 += usize::from(*kept);
                add(p, lin, el);
            }
        }
    }
}
