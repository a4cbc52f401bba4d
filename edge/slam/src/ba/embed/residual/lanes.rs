//! The embedding term of up to [`LANES`] pixel-edges at once: each lane's sample, kept
//! products and cell Gram matrix are gathered one by one, then the quadratic forms, the
//! two reciprocal norms and the outputs run in `f64x4` lanes. Per lane the operations
//! are the scalar ones in the same order (no fused multiply-adds), so a lane's numbers
//! are the ones one pixel alone would get, bit for bit: the dependency chains of four
//! pixels (square roots, divisions) overlap instead of following each other.

use super::{CellDots, EmbeddingGrid, EmbeddingLin, basis_dots};
use wide::f64x4;

/// Pixel-edges per call of [`EmbeddingGrid::linearize_lanes`].
pub const LANES: usize = 4;

/// One lane's gathered inputs: the cell Gram matrix, the five products, the fractions,
/// and whether the sample is inside the grid and its products were kept.
#[derive(Clone, Copy)]
struct Lane {
    gram: [f32; 10],
    dots: [f32; 5],
    a: f64,
    b: f64,
    inside: bool,
    kept: bool,
}

impl Lane {
    /// A lane without a sample (its numbers are computed and ignored).
    const OUTSIDE: Self = Self {
        gram: [0.0; 10],
        dots: [0.0; 5],
        a: 0.0,
        b: 0.0,
        inside: false,
        kept: false,
    };
}

impl EmbeddingGrid<'_> {
    /// The embedding terms of the pixel-edges `lanes` (`(u, μ)`: the source pixel `u`
    /// of `source`, whose kept products are `dots[u]`), into `out[..lanes.len()]`: lane
    /// by lane what [`Self::linearize_cached`] gives (`None` outside the grid or for a
    /// zero vector). At most [`LANES`] lanes; any further ones are ignored.
    pub fn linearize_lanes(
        &self,
        source: &EmbeddingGrid<'_>,
        lanes: &[(usize, [f64; 2])],
        k: usize,
        lambda: f64,
        dots: &mut [CellDots],
        out: &mut [Option<(EmbeddingLin, bool)>; LANES],
    ) {
        let n = lanes.len().min(LANES);
        let gathered: [Lane; LANES] = std::array::from_fn(|l| match lanes.get(l) {
            Some(&(u, mu)) if l < n => self.gather(source, u, mu, k, dots),
            _ => Lane::OUTSIDE,
        });
        let lin = forms(&gathered, lambda);
        for (l, (o, lane)) in out.iter_mut().zip(&gathered).enumerate().take(n) {
            *o = (lane.inside && lin.norms_ok[l]).then(|| {
                let lin = EmbeddingLin {
                    cosine: lin.cosine[l],
                    residual_sq: lin.residual_sq[l],
                    information: lin.information.map(|v| v[l]),
                    gradient: lin.gradient.map(|v| v[l]),
                };
                (lin, lane.kept)
            });
        }
    }

    /// One lane's sample, products (kept or computed and kept) and Gram matrix.
    #[inline(always)]
    fn gather(
        &self,
        source: &EmbeddingGrid<'_>,
        u: usize,
        mu: [f64; 2],
        k: usize,
        dots: &mut [CellDots],
    ) -> Lane {
        let z = source.data.get(u * source.dim..(u + 1) * source.dim);
        let (Some(z), Some(dots)) = (z, dots.get_mut(u)) else {
            return Lane::OUTSIDE;
        };
        let k = k.min(self.dim).min(z.len());
        let Some(s) = self.sample(mu, k) else {
            return Lane::OUTSIDE;
        };
        let (products, kept) = dots.get_or(s.cell, || basis_dots(&z[..k], s.corners));
        Lane {
            gram: self.gram(&s, k),
            dots: products,
            a: s.ax,
            b: s.ay,
            inside: true,
            kept,
        }
    }
}

/// The outputs of four lanes.
struct LaneLin {
    norms_ok: [bool; LANES],
    cosine: [f64; LANES],
    residual_sq: [f64; LANES],
    information: [[f64; LANES]; 3],
    gradient: [[f64; LANES]; 2],
}

/// The quadratic forms of the cell basis at each lane's fractions and the term's
/// information and gradient from them (see the module docs of `embed`): the scalar
/// expressions, lane-wise.
#[inline(always)]
fn forms(lanes: &[Lane; LANES], lambda: f64) -> LaneLin {
    let across = |f: &dyn Fn(&Lane) -> f64| f64x4::new(lanes.each_ref().map(f));
    let e: [f64x4; 10] = std::array::from_fn(|i| across(&|l| f64::from(l.gram[i])));
    let [zz, q0, q1, q2, q3]: [f64x4; 5] =
        std::array::from_fn(|i| across(&|l| f64::from(l.dots[i])));
    let (a, b) = (across(&|l| l.a), across(&|l| l.b));
    // The Gram matrix rows, upper triangle mirrored.
    let rows = [
        [e[0], e[1], e[2], e[3]],
        [e[1], e[4], e[5], e[6]],
        [e[2], e[5], e[7], e[8]],
        [e[3], e[6], e[8], e[9]],
    ];
    let one = f64x4::splat(1.0);
    let cv = [one, a, b, a * b];
    let gv = rows.map(|r| r[0] * cv[0] + r[1] * cv[1] + r[2] * cv[2] + r[3] * cv[3]);
    let vv = cv[0] * gv[0] + cv[1] * gv[1] + cv[2] * gv[2] + cv[3] * gv[3];
    let vz = q0 + a * q1 + b * q2 + cv[3] * q3;
    let (nz, nv) = (zz.sqrt(), vv.sqrt());
    let (nz_l, nv_l) = (nz.to_array(), nv.to_array());
    let (rz, rv) = (one / nz, one / nv);
    let cosine = (vz * rz * rv).fast_clamp(f64x4::splat(-1.0), one);
    let two = f64x4::splat(2.0);
    let (g11, g12, g13) = (e[4], e[5], e[6]);
    let (g22, g23, g33) = (e[7], e[8], e[9]);
    let gxx = g11 + b * (two * g13 + b * g33);
    let gxy = g12 + b * g23 + a * (g13 + b * g33);
    let gyy = g22 + a * (two * g23 + a * g33);
    let (gxv, gyv) = (gv[1] + b * gv[3], gv[2] + a * gv[3]);
    let (gxz, gyz) = (q1 + b * q3, q2 + a * q3);
    let (gnx, gny) = (gxv * rv, gyv * rv);
    let (gzx, gzy) = (gxz * rz, gyz * rz);
    let l2 = f64x4::splat(lambda * lambda);
    let s = l2 * rv * rv;
    let t = f64x4::splat(-(lambda * lambda)) * rv;
    LaneLin {
        norms_ok: std::array::from_fn(|l| nz_l[l] >= 1e-12 && nv_l[l] >= 1e-12),
        cosine: cosine.to_array(),
        residual_sq: (l2 * two * (one - cosine)).to_array(),
        information: [
            s * (gxx - gnx * gnx),
            s * (gxy - gnx * gny),
            s * (gyy - gny * gny),
        ]
        .map(f64x4::to_array),
        gradient: [t * (gzx - cosine * gnx), t * (gzy - cosine * gny)].map(f64x4::to_array),
    }
}
