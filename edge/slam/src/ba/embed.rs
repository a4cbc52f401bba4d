//! Embeddings on the BA's grid: bilinear samples and the cosine similarity of a source
//! pixel's embedding with the target's sample at `μ`, which the stability field
//! (paper Eq. 8) is built from. With the `embedding-residual` feature also the
//! embedding term of the BA (paper Eqs. 4–7: `residual.rs`).

#[cfg(feature = "embedding-residual")]
pub use residual::{CellDots, CellGram, CellGrams, EmbeddingLin, EmbeddingModel, LANES};
use wide::f32x8;

/// Bilinear sample position: the top-left neighbour and the fractions, or `None` when
/// `μ` is outside `[0, w−1] × [0, h−1]`.
#[inline(always)]
pub fn bilinear_cell(
    mu: [f64; 2],
    width: usize,
    height: usize,
) -> Option<(usize, usize, f64, f64)> {
    let (x, y) = (mu[0], mu[1]);
    if !(x >= 0.0 && y >= 0.0 && x <= (width - 1) as f64 && y <= (height - 1) as f64)
        || width < 2
        || height < 2
    {
        return None;
    }
    let x0 = (x.floor() as usize).min(width - 2);
    let y0 = (y.floor() as usize).min(height - 2);
    Some((x0, y0, x - x0 as f64, y - y0 as f64))
}

/// Target embeddings on the grid: pixel-major, `dim` values per pixel.
#[derive(Debug, Clone, Copy)]
pub struct EmbeddingGrid<'a> {
    /// `width · height · dim` values.
    pub data: &'a [f32],
    /// Values per pixel.
    pub dim: usize,
    /// Grid width.
    pub width: usize,
    /// Grid height.
    pub height: usize,
    /// The cells' Gram matrices when built ([`Self::cell_grams`]); used for the `k`
    /// they were built over, otherwise each sample builds its cell's.
    #[cfg(feature = "embedding-residual")]
    pub grams: CellGrams<'a>,
}

/// A bilinear sample: the four neighbours' leading `k` values, the fractions and the
/// cell's index.
struct Sample<'a> {
    corners: [&'a [f32]; 4],
    ax: f64,
    ay: f64,
    #[cfg(feature = "embedding-residual")]
    cell: usize,
}

impl<'a> EmbeddingGrid<'a> {
    /// The four bilinear neighbours of `μ` (leading `k` values each) and the fractions.
    #[inline(always)]
    fn sample(&self, mu: [f64; 2], k: usize) -> Option<Sample<'a>> {
        let (x0, y0, ax, ay) = bilinear_cell(mu, self.width, self.height)?;
        let (data, dim, width) = (self.data, self.dim, self.width);
        let at = |x: usize, y: usize| &data[(y * width + x) * dim..][..k];
        Some(Sample {
            corners: [
                at(x0, y0),
                at(x0 + 1, y0),
                at(x0, y0 + 1),
                at(x0 + 1, y0 + 1),
            ],
            ax,
            ay,
            #[cfg(feature = "embedding-residual")]
            cell: y0 * width + x0,
        })
    }

    /// Cosine similarity of `z_i` with the sample at `μ` over the leading `k` values;
    /// `None` outside the grid or for a zero vector.
    pub fn cosine(&self, z_i: &[f32], mu: [f64; 2], k: usize) -> Option<f64> {
        #[cfg(feature = "embedding-residual")]
        return self.cosine_cached(z_i, mu, k, &CellDots::NONE);
        #[cfg(not(feature = "embedding-residual"))]
        {
            let k = k.min(self.dim).min(z_i.len());
            let s = self.sample(mu, k)?;
            moments_cosine(&z_i[..k], &s)
        }
    }
}

/// The cosine of `z` (the leading `k` values) with the sample `s`, from its moments.
#[inline(always)]
fn moments_cosine(z: &[f32], s: &Sample<'_>) -> Option<f64> {
    let [zz, vv, vz] = sample_moments(z, s.corners, s.ax as f32, s.ay as f32);
    cosine_of(zz, vv, vz)
}

#[inline(always)]
fn sample_moments(z: &[f32], c: [&[f32]; 4], ax: f32, ay: f32) -> [f64; 3] {
    const L: usize = 8;
    let (w00, w10, w01, w11) = (
        (1.0 - ax) * (1.0 - ay),
        ax * (1.0 - ay),
        (1.0 - ax) * ay,
        ax * ay,
    );
    let k = z.len();
    let full = k / L * L;
    let mut acc = [f32x8::ZERO; 3];
    let (z8, _) = z[..full].as_chunks::<L>();
    let corner = |n: usize| c[n][..full].as_chunks::<L>().0;
    let (a8, b8, c8, d8) = (corner(0), corner(1), corner(2), corner(3));
    let splat = f32x8::splat;
    let (w00v, w10v, w01v, w11v) = (splat(w00), splat(w10), splat(w01), splat(w11));
    for ((((zc, a), b), cc), d) in z8.iter().zip(a8).zip(b8).zip(c8).zip(d8) {
        let (zc, a, b, cc, d) = (
            f32x8::new(*zc),
            f32x8::new(*a),
            f32x8::new(*b),
            f32x8::new(*cc),
            f32x8::new(*d),
        );
        let v = w00v.mul_add(a, w10v.mul_add(b, w01v.mul_add(cc, w11v * d)));
        acc[0] = zc.mul_add(zc, acc[0]);
        acc[1] = v.mul_add(v, acc[1]);
        acc[2] = v.mul_add(zc, acc[2]);
    }
    let mut out = acc.map(|lanes| f64::from(lanes.reduce_add()));
    for i in full..k {
        let (a, b, cc, d, zc) = (c[0][i], c[1][i], c[2][i], c[3][i], z[i]);
        let v = w00 * a + w10 * b + w01 * cc + w11 * d;
        for (o, t) in out.iter_mut().zip([zc * zc, v * v, v * zc]) {
            *o += f64::from(t);
        }
    }
    out
}

#[inline(always)]
fn cosine_of(zz: f64, vv: f64, vz: f64) -> Option<f64> {
    let (rz, rv) = inverse_norms(zz, vv)?;
    Some((vz * rz * rv).clamp(-1.0, 1.0))
}

/// `(1/‖z‖, 1/‖v‖)` from the squared norms; `None` when either is below `1e-12`.
#[inline(always)]
fn inverse_norms(zz: f64, vv: f64) -> Option<(f64, f64)> {
    let (nz, nv) = (zz.sqrt(), vv.sqrt());
    (nz >= 1e-12 && nv >= 1e-12).then(|| (1.0 / nz, 1.0 / nv))
}

#[cfg(feature = "embedding-residual")]
mod residual;
