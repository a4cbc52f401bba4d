//! The embedding similarity term of the BA (paper Eqs. 4–7) linearised in `μ`-space
//! (the `embedding-residual` feature).
//!
//! Residual (a `k`-vector): `r_e(μ) = λ · (ẑ_i − n(Ẑ_j(μ)))`, where `ẑ_i` is the unit
//! source embedding, `Ẑ_j(μ)` the bilinear sample of the target embeddings at `μ` and
//! `n(v) = v/‖v‖`. Its squared norm is `λ² · 2(1 − cs)`, the square of the paper's
//! `λ·sqrt(2(1 − cs))`. With `G = ∂Ẑ_j/∂μ` (`k × 2`), `n = n(Ẑ_j)` and `P = I − n nᵀ`,
//! `J_e = ∂r_e/∂μ = −λ P G / ‖Ẑ_j‖`, so
//!
//! - information `H = J_eᵀ J_e = λ²/‖Ẑ_j‖² · (GᵀG − (Gᵀn)(Gᵀn)ᵀ)` (2×2),
//! - gradient `g = J_eᵀ r_e = −λ²/‖Ẑ_j‖ · (Gᵀẑ_i − cs · Gᵀn)` (2-vector).
//!
//! Every dot product in them is bilinear in the cell's basis `B = [Z₀₀, D₁, D₂, D₃]`
//! (`D₁ = Z₁₀ − Z₀₀`, `D₂ = Z₀₁ − Z₀₀`, `D₃ = Z₁₁ − Z₁₀ − Z₀₁ + Z₀₀`): at fractions
//! `(a, b)` the sample is `Ẑ_j = B·[1, a, b, ab]`, its derivatives `B·[0, 1, 0, b]` and
//! `B·[0, 0, 1, a]`. So a pixel needs only the 4×4 Gram matrix `BᵀB` of its target cell
//! ([`CellGram`], built once per keyframe by [`EmbeddingGrid::cell_grams`]) and the four
//! products `Bᵀẑ_i` (plus `‖ẑ_i‖²`): five dot products over the `k` components instead
//! of ten. The differences are taken per component before any product, so the small
//! derivative terms keep their precision.

pub use super::super::basis::{CellGram, CellGrams};
use super::super::basis::{basis_dots, cell_gram, sample_forms};
use super::{EmbeddingGrid, Sample, cosine_of, moments_cosine};
pub use lanes::LANES;

/// The embedding term at one pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmbeddingLin {
    /// Cosine similarity `cs` between the source and the sampled target.
    pub cosine: f64,
    /// `‖r_e‖² = λ² · 2(1 − cs)`.
    pub residual_sq: f64,
    /// `H = J_eᵀ J_e` as `(h00, h01, h11)`.
    pub information: [f64; 3],
    /// `g = J_eᵀ r_e`.
    pub gradient: [f64; 2],
}

/// One pixel-edge's five dot products with its last target cell (`[z·z, z·Z₀₀, z·D₁,
/// z·D₂, z·D₃]`, see the module docs): within a cell they do not depend on `μ`, so a
/// later linearisation whose sample stays in the same cell is exact without the `O(k)`
/// products ([`EmbeddingGrid::linearize_cached`]). Valid while neither keyframe's
/// embeddings nor `k` change.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CellDots {
    /// The target cell's index (top-left neighbour, `y · width + x`); `u32::MAX`: none.
    cell: u32,
    dots: [f32; 5],
}

impl CellDots {
    /// No products kept.
    pub const NONE: Self = Self {
        cell: u32::MAX,
        dots: [0.0; 5],
    };

    /// The products for `cell`, from here when kept for it, else computed by `compute`
    /// and kept.
    #[inline(always)]
    fn get_or(&mut self, cell: usize, compute: impl FnOnce() -> [f32; 5]) -> ([f32; 5], bool) {
        if self.cell as usize == cell {
            return (self.dots, true);
        }
        self.dots = compute();
        self.cell = u32::try_from(cell).unwrap_or(u32::MAX);
        (self.dots, false)
    }

    /// The products when kept for `cell`.
    #[inline(always)]
    fn of(&self, cell: usize) -> Option<[f32; 5]> {
        (self.cell as usize == cell).then_some(self.dots)
    }
}

impl EmbeddingGrid<'_> {
    /// The cell's Gram matrix: from the table when it was built for `k`.
    #[inline(always)]
    fn gram(&self, s: &Sample<'_>, k: usize) -> CellGram {
        match self.grams.cells.get(s.cell) {
            Some(g) if self.grams.k == k => *g,
            _ => cell_gram(s.corners),
        }
    }

    /// Builds every cell's Gram matrix over the leading `k` components into `out`
    /// (reused), for [`Self::grams`] with `CellGrams { k, cells: out }`.
    pub fn cell_grams(&self, k: usize, out: &mut Vec<CellGram>) {
        let k = k.min(self.dim);
        out.clear();
        out.resize(self.width * self.height, [0.0; 10]);
        if self.width < 2 || self.height < 2 {
            return;
        }
        for y in 0..self.height - 1 {
            for x in 0..self.width - 1 {
                let mu = [x as f64, y as f64];
                if let Some(s) = self.sample(mu, k) {
                    out[y * self.width + x] = cell_gram(s.corners);
                }
            }
        }
    }

    /// Linearises the embedding term for source embedding `z_i` (its leading `k` values
    /// are used; it need not be normalised) at `μ`. `None` when `μ` is outside the grid
    /// or either vector is zero.
    pub fn linearize(
        &self,
        z_i: &[f32],
        mu: [f64; 2],
        k: usize,
        lambda: f64,
    ) -> Option<EmbeddingLin> {
        let mut none = CellDots::NONE;
        self.linearize_cached(z_i, mu, k, lambda, &mut none)
            .map(|(lin, _)| lin)
    }

    /// [`Self::linearize`] with the pixel-edge's products with its last target cell in
    /// `dots`: used when `μ` is in that cell (the same numbers: the second value says
    /// so), else computed and kept there. One lane of [`Self::linearize_lanes`].
    pub fn linearize_cached(
        &self,
        z_i: &[f32],
        mu: [f64; 2],
        k: usize,
        lambda: f64,
        dots: &mut CellDots,
    ) -> Option<(EmbeddingLin, bool)> {
        let source = EmbeddingGrid {
            data: z_i,
            dim: z_i.len(),
            width: 1,
            height: 1,
            grams: CellGrams::NONE,
        };
        let mut out = [None; LANES];
        self.linearize_lanes(
            &source,
            &[(0, mu)],
            k,
            lambda,
            std::slice::from_mut(dots),
            &mut out,
        );
        out[0]
    }

    /// [`Self::cosine`] with the products of `dots` when `μ` is in their cell and the
    /// grid has Gram matrices for `k` (the value [`Self::linearize_cached`] computes).
    pub fn cosine_cached(
        &self,
        z_i: &[f32],
        mu: [f64; 2],
        k: usize,
        dots: &CellDots,
    ) -> Option<f64> {
        let k = k.min(self.dim).min(z_i.len());
        let s = self.sample(mu, k)?;
        match self.grams.cells.get(s.cell) {
            Some(g) if self.grams.k == k => {
                let products = dots
                    .of(s.cell)
                    .unwrap_or_else(|| basis_dots(&z_i[..k], s.corners));
                let (zz, vv, vz) = sample_forms(g, products, s.ax, s.ay);
                cosine_of(zz, vv, vz)
            }
            _ => moments_cosine(&z_i[..k], &s),
        }
    }
}

/// The embedding term of one pixel-edge as a quadratic in `μ` around the point `μ₀` of
/// its last exact linearisation: `‖r_e(μ₀) + J_e(μ₀)(μ − μ₀)‖²`, i.e. with `δ = μ − μ₀`,
/// residual `‖r₀‖² + 2gᵀδ + δᵀHδ`, gradient `g + Hδ` and information `H` (`g`, `H` of
/// [`EmbeddingLin`] at `μ₀`). Evaluating it costs a few multiplications instead of the
/// `O(k)` sample; it agrees with [`EmbeddingGrid::linearize`] at `μ₀` and to first order
/// near it (the bilinear sample is curved within a cell and kinked across cells).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EmbeddingModel {
    /// `μ₀` (grid pixels); NaN when there is no model.
    pub at: [f64; 2],
    /// `H` at `μ₀` as `(h00, h01, h11)`.
    pub information: [f32; 3],
    /// `g` at `μ₀`.
    pub gradient: [f32; 2],
    /// `‖r₀‖²`.
    pub residual_sq: f32,
}

impl EmbeddingModel {
    /// No model: [`Self::within`] never answers.
    pub const NONE: Self = Self {
        at: [f64::NAN; 2],
        information: [0.0; 3],
        gradient: [0.0; 2],
        residual_sq: 0.0,
    };

    /// The model of the exact linearisation `lin` at `at`.
    pub fn new(at: [f64; 2], lin: &EmbeddingLin) -> Self {
        Self {
            at,
            information: lin.information.map(|x| x as f32),
            gradient: lin.gradient.map(|x| x as f32),
            residual_sq: lin.residual_sq as f32,
        }
    }

    /// The term at `mu` by the model, when `mu` lies less than `radius` grid pixels
    /// from `μ₀` on both axes (never for `radius ≤ 0` or without a model). `lambda` only
    /// turns the residual back into a cosine.
    #[inline(always)]
    pub fn within(&self, mu: [f64; 2], radius: f64, lambda: f64) -> Option<EmbeddingLin> {
        let (dx, dy) = (mu[0] - self.at[0], mu[1] - self.at[1]);
        if !(dx.abs() < radius && dy.abs() < radius) {
            return None;
        }
        let [h00, h01, h11] = self.information.map(f64::from);
        let (hx, hy) = (h00 * dx + h01 * dy, h01 * dx + h11 * dy);
        let [g0, g1] = self.gradient.map(f64::from);
        let residual_sq =
            (f64::from(self.residual_sq) + 2.0 * (g0 * dx + g1 * dy) + dx * hx + dy * hy).max(0.0);
        Some(EmbeddingLin {
            cosine: 1.0 - residual_sq / (2.0 * lambda * lambda),
            residual_sq,
            information: [h00, h01, h11],
            gradient: [g0 + hx, g1 + hy],
        })
    }
}

#[cfg(test)]
mod tests {
    use super::super::bilinear_cell;
    use super::*;
    use proptest::prelude::*;

    /// The residual vector itself, for finite differences.
    fn residual(
        z_i: &[f32],
        z_j: &[f32],
        dim: usize,
        w: usize,
        h: usize,
        mu: [f64; 2],
        lambda: f64,
    ) -> Vec<f64> {
        let (x0, y0, ax, ay) = bilinear_cell(mu, w, h).expect("inside");
        let at = |x: usize, y: usize, c: usize| z_j[(y * w + x) * dim + c] as f64;
        let v: Vec<f64> = (0..dim)
            .map(|c| {
                (1.0 - ax) * (1.0 - ay) * at(x0, y0, c)
                    + ax * (1.0 - ay) * at(x0 + 1, y0, c)
                    + (1.0 - ax) * ay * at(x0, y0 + 1, c)
                    + ax * ay * at(x0 + 1, y0 + 1, c)
            })
            .collect();
        let nv = v.iter().map(|x| x * x).sum::<f64>().sqrt();
        let nz = z_i.iter().map(|&x| (x as f64).powi(2)).sum::<f64>().sqrt();
        (0..dim)
            .map(|c| lambda * (z_i[c] as f64 / nz - v[c] / nv))
            .collect()
    }

    proptest! {
        #[test]
        fn information_and_gradient_match_finite_differences(
            seed in 0u64..1000, mx in 0.2..2.8f64, my in 0.2..1.8f64) {
            let (w, h, dim) = (4, 3, 8);
            let mut state = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
            let mut rand = || {
                state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) as f32
            };
            let z_j: Vec<f32> = (0..w * h * dim).map(|_| rand() + 0.3).collect();
            let z_i: Vec<f32> = (0..dim).map(|_| rand() + 0.3).collect();
            let mu = [mx, my];
            // Stay inside one bilinear cell for the differences.
            prop_assume!((mx.fract() - 0.5).abs() < 0.49 && (my.fract() - 0.5).abs() < 0.49);
            let grid = EmbeddingGrid { data: &z_j, dim, width: w, height: h, grams: CellGrams::NONE };
            let lin = grid.linearize(&z_i, mu, dim, 2.0).expect("inside");
            let r = residual(&z_i, &z_j, dim, w, h, mu, 2.0);
            let hstep = 1e-4;
            let mut jac = vec![[0.0f64; 2]; dim];
            for axis in 0..2 {
                let mut p = mu;
                let mut m = mu;
                p[axis] += hstep;
                m[axis] -= hstep;
                let (rp, rm) = (residual(&z_i, &z_j, dim, w, h, p, 2.0), residual(&z_i, &z_j, dim, w, h, m, 2.0));
                for c in 0..dim {
                    jac[c][axis] = (rp[c] - rm[c]) / (2.0 * hstep);
                }
            }
            let hn = [
                jac.iter().map(|j| j[0] * j[0]).sum::<f64>(),
                jac.iter().map(|j| j[0] * j[1]).sum::<f64>(),
                jac.iter().map(|j| j[1] * j[1]).sum::<f64>(),
            ];
            let gn = [
                jac.iter().zip(&r).map(|(j, r)| j[0] * r).sum::<f64>(),
                jac.iter().zip(&r).map(|(j, r)| j[1] * r).sum::<f64>(),
            ];
            let scale = hn.iter().chain(&gn).fold(1e-3f64, |a, b| a.max(b.abs()));
            for (a, n) in lin.information.iter().zip(&hn).chain(lin.gradient.iter().zip(&gn)) {
                // f32 accumulation inside: 1e-4 relative to the largest entry.
                prop_assert!((a - n).abs() <= 1e-4 * scale, "{a} vs {n} (scale {scale})");
            }
            let r2: f64 = r.iter().map(|x| x * x).sum();
            prop_assert!((lin.residual_sq - r2).abs() <= 1e-5 * (1.0 + r2));
        }
    }

    #[test]
    fn identical_embeddings_have_zero_residual_and_outside_is_none() {
        let z = vec![1.0f32, 0.0, 0.0, 0.0];
        let grid: Vec<f32> = (0..4).flat_map(|_| z.clone()).collect();
        let g = EmbeddingGrid {
            data: &grid,
            dim: 4,
            width: 2,
            height: 2,
            grams: CellGrams::NONE,
        };
        let lin = g.linearize(&z, [0.5, 0.5], 4, 2.0).expect("inside");
        assert!(lin.residual_sq.abs() < 1e-12 && (lin.cosine - 1.0).abs() < 1e-12);
        assert!(g.linearize(&z, [1.5, 0.5], 4, 2.0).is_none());
        assert!(g.linearize(&z, [f64::NAN, 0.5], 4, 2.0).is_none());
    }
}

mod lanes;

#[cfg(test)]
mod energy_tests;
