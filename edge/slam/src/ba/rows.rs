//! One pixel's Jacobian rows and their sums over an edge in the relative layout
//! `[ξ_j, K]` (see `pixels.rs`), and the map of those sums to a keyframe's local layout
//! `[ξ_i, ξ_j…, K]`.

use super::pixels::{EdgeLin, KeyframeLin, LOCAL, REL};

/// Fills `kl.basis`: the map from keyframe `i`'s relative layout `[ξ_j per edge, K]`
/// to its local layout `[ξ_i, ξ_j per edge, K]` (rows local, columns relative).
pub(super) fn fill_basis(kl: &mut KeyframeLin) {
    let nr = kl.rel_len;
    let m = kl.edges.len();
    kl.basis.fill(0.0);
    for (e, el) in kl.edges.iter().enumerate() {
        for a in 0..6 {
            for b in 0..6 {
                // Local ξ_i row a gets Mᵀ: B[a][6e + b] = M[b][a].
                kl.basis[a * nr + 6 * e + b] = el.source_map[b * 6 + a];
            }
            kl.basis[(6 + 6 * e + a) * nr + 6 * e + a] = 1.0;
        }
    }
    for k in 0..nr - 6 * m {
        kl.basis[(6 + 6 * m + k) * nr + 6 * m + k] = 1.0;
    }
}

/// Maps an edge's Hessian and gradient summed in the relative layout (`hr` upper
/// triangle, first `nr` entries in use) to the local layout `[ξ_i, ξ_j, K]`.
pub(super) fn expand_edge(el: &mut EdgeLin, hr: &mut [f64; REL * REL], gr: &[f64; REL], nr: usize) {
    for p in 0..nr {
        for q in 0..p {
            hr[p * REL + q] = hr[q * REL + p];
        }
    }
    // Relative entry p (ξ_j, then K) is local entry 6 + p.
    let m = &el.source_map;
    el.h.fill(0.0);
    el.g.fill(0.0);
    for p in 0..nr {
        el.g[6 + p] = gr[p];
        for q in p..nr {
            el.h[(6 + p) * LOCAL + 6 + q] = hr[p * REL + q];
        }
    }
    // The ξ_i rows: Mᵀ·H[ξ_j, ·] beside the ξ_j and K columns, then Mᵀ·H_jj·M.
    for a in 0..6 {
        for q in 0..nr {
            el.h[a * LOCAL + 6 + q] = (0..6).map(|b| m[b * 6 + a] * hr[b * REL + q]).sum();
        }
        el.g[a] = (0..6).map(|b| m[b * 6 + a] * gr[b]).sum();
    }
    for a in 0..6 {
        for c in a..6 {
            el.h[a * LOCAL + c] = (0..6).map(|b| el.h[a * LOCAL + 6 + b] * m[b * 6 + c]).sum();
        }
    }
}

/// One pixel's Jacobian rows `∂μ/∂(ξ_j, K)` and `∂μ/∂d`, `μ`-space information `A`
/// (`a00, a01, a11`) and right-hand side `b`.
#[derive(Clone, Copy)]
pub(super) struct PixelRows {
    pub(super) j0: [f64; REL],
    pub(super) j1: [f64; REL],
    pub(super) jd: [f64; 2],
    pub(super) a: [f64; 3],
    pub(super) b: [f64; 2],
}

/// Pixels whose rows are summed together: a pixel's rows are written with scalar
/// stores and read back as vectors, and a read that closely follows the writes waits
/// for them (store forwarding fails on mismatched widths: this took ~40% of the
/// linearisation's cycles when each pixel was summed at once).
pub(super) const CHUNK: usize = 16;

/// Rows waiting to be summed, with their cells.
pub(super) struct Pending {
    pub(super) rows: [PixelRows; CHUNK],
    pub(super) cells: [usize; CHUNK],
    pub(super) len: usize,
}

impl Pending {
    pub(super) fn new() -> Self {
        let zero = PixelRows {
            j0: [0.0; REL],
            j1: [0.0; REL],
            jd: [0.0; 2],
            a: [0.0; 3],
            b: [0.0; 2],
        };
        Self {
            rows: [zero; CHUNK],
            cells: [0; CHUNK],
            len: 0,
        }
    }
}

/// One edge's sums in the relative layout, and where its couplings go.
pub(super) struct EdgeSums<'a> {
    pub(super) hr: [f64; REL * REL],
    pub(super) gr: [f64; REL],
    /// Relative parameters in use: 6 (`ξ_j`) or [`REL`] (with intrinsics).
    pub(super) nr: usize,
    /// The edge's index among the keyframe's edges, and the keyframe's edge count.
    pub(super) e: usize,
    pub(super) m: usize,
    pub(super) coupling: &'a mut [f64],
    pub(super) row_len: usize,
    pub(super) hdd: &'a mut [f64],
    pub(super) gd: &'a mut [f64],
}

impl EdgeSums<'_> {
    /// Sums the pending pixels and empties `pending`.
    #[inline(always)]
    pub(super) fn flush(&mut self, pending: &mut Pending) {
        for (rows, &u) in pending.rows[..pending.len].iter().zip(&pending.cells) {
            // This edge's ξ_j columns, and its share of the summed intrinsics columns.
            let (e, m) = (self.e, self.m);
            let row = &mut self.coupling[u * self.row_len..(u + 1) * self.row_len];
            let (pose, k) = row.split_at_mut(6 * m);
            let pose = &mut pose[6 * e..6 * e + 6];
            let PixelRows { jd, a, b, .. } = rows;
            let ajd = [a[0] * jd[0] + a[1] * jd[1], a[1] * jd[0] + a[2] * jd[1]];
            if self.nr == REL {
                accumulate::<REL>(rows, &ajd, &mut self.hr, &mut self.gr, pose, k);
            } else {
                accumulate::<6>(rows, &ajd, &mut self.hr, &mut self.gr, pose, k);
            }
            self.hdd[u] += jd[0] * ajd[0] + jd[1] * ajd[1];
            self.gd[u] += jd[0] * b[0] + jd[1] * b[1];
        }
        pending.len = 0;
    }
}

/// One pixel's `Jᵀ A J` (upper triangle) and `Jᵀ b` over the first `N` relative
/// parameters; its coupling `Jᵀ A J_d` (`ajd = A J_d`) written to `pose` (the `ξ_j` entries) and added
/// to `k` (the intrinsics entries, summed over the edges). `N` is a constant so the
/// loops unroll.
#[inline(always)]
fn accumulate<const N: usize>(
    PixelRows { j0, j1, a, b, .. }: &PixelRows,
    ajd: &[f64; 2],
    hr: &mut [f64; REL * REL],
    gr: &mut [f64; REL],
    pose: &mut [f64],
    k: &mut [f64],
) {
    for p in 0..N {
        let (aj0, aj1) = (a[0] * j0[p] + a[1] * j1[p], a[1] * j0[p] + a[2] * j1[p]);
        // Upper triangle only; `expand_edge` mirrors it.
        for q in p..N {
            hr[p * REL + q] += aj0 * j0[q] + aj1 * j1[q];
        }
        gr[p] += j0[p] * b[0] + j1[p] * b[1];
        let c = j0[p] * ajd[0] + j1[p] * ajd[1];
        if p < 6 {
            pose[p] = c;
        } else {
            k[p - 6] += c;
        }
    }
}
