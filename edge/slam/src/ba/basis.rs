//! The embedding term's products by each bilinear cell's basis (see [`super::embed`]):
//! the cell Gram matrices built once per keyframe, the five per-pixel dot products and
//! the quadratic forms that turn them into the sample's products.

use wide::f32x8;

/// The Gram matrix `BᵀB` of one bilinear cell's basis `[Z₀₀, D₁, D₂, D₃]` (`ba::embed`
/// docs) over the leading `k` components, upper triangle row by row: `(0,0), (0,1),
/// (0,2), (0,3), (1,1), (1,2), (1,3), (2,2), (2,3), (3,3)`.
pub type CellGram = [f32; 10];

/// The cell Gram matrices of a grid for one `k`: entry `y₀·width + x₀` for the cell whose
/// top-left neighbour is `(x₀, y₀)` (the last column and row are unused).
#[derive(Debug, Clone, Copy)]
pub struct CellGrams<'a> {
    /// Components the matrices were built over.
    pub k: usize,
    /// `width · height` matrices.
    pub cells: &'a [CellGram],
}

impl CellGrams<'_> {
    /// No matrices: the grid builds the one it needs per sample.
    pub const NONE: CellGrams<'static> = CellGrams { k: 0, cells: &[] };
}

/// The sample's `z·z`, `v·v` and `v·z` (`v` the bilinear sample at fractions `(a, b)`)
/// from the cell's Gram matrix and the five products, in f64: the operations of
/// [`super::embed::EmbeddingGrid::linearize_lanes`] in the same order, so its cosine is
/// the same number.
#[inline(always)]
pub(super) fn sample_forms(gram: &CellGram, dots: [f32; 5], a: f64, b: f64) -> (f64, f64, f64) {
    let e = gram.map(f64::from);
    let [zz, q0, q1, q2, q3] = dots.map(f64::from);
    let rows = [
        [e[0], e[1], e[2], e[3]],
        [e[1], e[4], e[5], e[6]],
        [e[2], e[5], e[7], e[8]],
        [e[3], e[6], e[8], e[9]],
    ];
    let cv = [1.0, a, b, a * b];
    let gv = rows.map(|r| r[0] * cv[0] + r[1] * cv[1] + r[2] * cv[2] + r[3] * cv[3]);
    let vv = cv[0] * gv[0] + cv[1] * gv[1] + cv[2] * gv[2] + cv[3] * gv[3];
    let vz = q0 + a * q1 + b * q2 + cv[3] * q3;
    (zz, vv, vz)
}

/// The cell basis `[Z₀₀, D₁, D₂, D₃]` of corners `c` (`Z₀₀, Z₁₀, Z₀₁, Z₁₁`), eight
/// components at a time.
#[inline(always)]
fn basis8(a: f32x8, b: f32x8, c: f32x8, d: f32x8) -> [f32x8; 4] {
    let d2 = c - a;
    [a, b - a, d2, (d - b) - d2]
}

/// `[z·z, z·Z₀₀, z·D₁, z·D₂, z·D₃]` over the components of `z`, accumulated in eight
/// f32 lanes (one 256-bit register each with AVX), summed across lanes and with the
/// remainder in f32 (so a [`super::embed::CellDots`] keeps them exactly).
#[inline(always)]
pub(super) fn basis_dots(z: &[f32], c: [&[f32]; 4]) -> [f32; 5] {
    const L: usize = 8;
    let k = z.len();
    let full = k / L * L;
    let mut acc = [f32x8::ZERO; 5];
    let (z8, _) = z[..full].as_chunks::<L>();
    let corner = |n: usize| c[n][..full].as_chunks::<L>().0;
    let (a8, b8, c8, d8) = (corner(0), corner(1), corner(2), corner(3));
    for ((((zc, a), b), cc), d) in z8.iter().zip(a8).zip(b8).zip(c8).zip(d8) {
        let zc = f32x8::new(*zc);
        let basis = basis8(
            f32x8::new(*a),
            f32x8::new(*b),
            f32x8::new(*cc),
            f32x8::new(*d),
        );
        acc[0] = zc.mul_add(zc, acc[0]);
        for (acc, v) in acc[1..].iter_mut().zip(basis) {
            *acc = zc.mul_add(v, *acc);
        }
    }
    let mut out = acc.map(f32x8::reduce_add);
    for (i, &zc) in z.iter().enumerate().skip(full) {
        let basis = basis1(c, i);
        out[0] += zc * zc;
        for (o, v) in out[1..].iter_mut().zip(basis) {
            *o += zc * v;
        }
    }
    out
}

/// Component `i` of the cell basis of corners `c`.
#[inline(always)]
fn basis1(c: [&[f32]; 4], i: usize) -> [f32; 4] {
    let (a, b, cc, d) = (c[0][i], c[1][i], c[2][i], c[3][i]);
    let d2 = cc - a;
    [a, b - a, d2, (d - b) - d2]
}

/// The Gram matrix of the cell basis of corners `c` (`Z₀₀, Z₁₀, Z₀₁, Z₁₁`, equal
/// lengths) in [`CellGram`]'s order.
pub(super) fn cell_gram(c: [&[f32]; 4]) -> CellGram {
    const L: usize = 8;
    const PAIRS: [(usize, usize); 10] = [
        (0, 0),
        (0, 1),
        (0, 2),
        (0, 3),
        (1, 1),
        (1, 2),
        (1, 3),
        (2, 2),
        (2, 3),
        (3, 3),
    ];
    let k = c[0].len();
    let full = k / L * L;
    let mut acc = [f32x8::ZERO; 10];
    let corner = |n: usize| c[n][..full].as_chunks::<L>().0;
    let (a8, b8, c8, d8) = (corner(0), corner(1), corner(2), corner(3));
    for (((a, b), cc), d) in a8.iter().zip(b8).zip(c8).zip(d8) {
        let basis = basis8(
            f32x8::new(*a),
            f32x8::new(*b),
            f32x8::new(*cc),
            f32x8::new(*d),
        );
        for (acc, (p, q)) in acc.iter_mut().zip(PAIRS) {
            *acc = basis[p].mul_add(basis[q], *acc);
        }
    }
    let mut out = acc.map(|lanes| lanes.reduce_add());
    for i in full..k {
        let basis = basis1(c, i);
        for (o, (p, q)) in out.iter_mut().zip(PAIRS) {
            *o += basis[p] * basis[q];
        }
    }
    out
}
