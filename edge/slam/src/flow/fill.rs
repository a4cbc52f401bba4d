//! The fill pass of the patch aligner: cells without a confident result are aligned
//! again from what their neighbours predict — their confident neighbours, or (with
//! `AlignerConfig::structure_fill`) every aligned neighbour weighed by its structure
//! tensor.

use super::{FlowField, GrayPyramid, PatchAligner, SEED_CONFIDENCE};

/// Information-weighted residuals (full-resolution pixels) beyond which a cell's
/// measurement counts less in [`PatchAligner::structure_prediction`] (Cauchy weights).
const FIT_SCALE_PX: f64 = 0.5;

/// The largest variance of the fitted constant displacement, relative to the inverse
/// of the neighbourhood's summed information, at which the fit is used.
const MAX_FIT_VARIANCE: f64 = 50.0;

impl PatchAligner {
    /// The displacement (grid pixels) at `(x, y)` of the affine flow `d = b + A·Δp` that
    /// best explains the measured displacements of every aligned cell within `r`, each
    /// weighed by its information (structure tensor times reliability): a cell on an
    /// edge constrains its normal direction only, so edges of different directions
    /// around a flat face fix the face's flow where no single cell has both axes. Two
    /// reweighting rounds (Cauchy on the information-weighted residual) keep cells of
    /// another surface from pulling it. `None` when the fit does not fix `b`.
    fn structure_prediction(
        &mut self,
        out: &FlowField,
        x: isize,
        y: isize,
        r: isize,
    ) -> Option<[f32; 2]> {
        let (gw, gh) = (out.width as isize, out.height as isize);
        let c = self.config.cell_px.max(1) as f64;
        // Per aligned neighbour: offset (cells), information, measured displacement
        // (full-resolution pixels).
        self.fit.clear();
        for (nx, ny, n) in window(x, y, r, gw, gh) {
            let [ixx, ixy, iyy] = self.information[n].map(f64::from);
            if ixx + iyy > 0.0 {
                self.fit.push([
                    (nx - x) as f64,
                    (ny - y) as f64,
                    ixx,
                    ixy,
                    iyy,
                    (self.measured[n][0] as f64 - nx as f64) * c,
                    (self.measured[n][1] as f64 - ny as f64) * c,
                ]);
            }
        }
        // θ = (A₀₀, A₀₁, b₀, A₁₀, A₁₁, b₁): with u = (Δx, Δy, 1), d = (θ₀..₂·u, θ₃..₅·u).
        let mut theta = nalgebra::Vector6::<f64>::zeros();
        for round in 0..3 {
            let mut m = nalgebra::Matrix6::<f64>::zeros();
            let mut v = nalgebra::Vector6::<f64>::zeros();
            let mut trace = 0.0;
            for &[dx, dy, ixx, ixy, iyy, d0, d1] in &self.fit {
                let u = [dx, dy, 1.0];
                let w = if round == 0 {
                    1.0
                } else {
                    let e0 = d0 - (theta[0] * dx + theta[1] * dy + theta[2]);
                    let e1 = d1 - (theta[3] * dx + theta[4] * dy + theta[5]);
                    let e2 =
                        (ixx * e0 * e0 + 2.0 * ixy * e0 * e1 + iyy * e1 * e1) / (0.5 * (ixx + iyy));
                    1.0 / (1.0 + e2 / (FIT_SCALE_PX * FIT_SCALE_PX))
                };
                let (ixx, ixy, iyy) = (w * ixx, w * ixy, w * iyy);
                trace += ixx + iyy;
                let (vx, vy) = (ixx * d0 + ixy * d1, ixy * d0 + iyy * d1);
                for a in 0..3 {
                    for b in a..3 {
                        let uu = u[a] * u[b];
                        m[(a, b)] += ixx * uu;
                        m[(a, 3 + b)] += ixy * uu;
                        m[(3 + a, 3 + b)] += iyy * uu;
                        if b > a {
                            m[(b, 3 + a)] += ixy * uu;
                        }
                    }
                    v[a] += u[a] * vx;
                    v[3 + a] += u[a] * vy;
                }
            }
            if trace.is_nan() || trace <= 0.0 {
                return None;
            }
            // Mirror the upper triangle; a weak pull of the affine part towards zero
            // keeps a one-sided neighbourhood solvable (the constant part must be fixed
            // by the data).
            m.fill_lower_triangle_with_upper_triangle();
            for a in [0, 1, 3, 4] {
                m[(a, a)] += 1e-3 * trace;
            }
            let chol = m.cholesky()?;
            theta = chol.solve(&v);
            // b's variance per unit of mean information: the fit must fix it.
            let variance = |k: usize| {
                let mut e = nalgebra::Vector6::<f64>::zeros();
                e[k] = 1.0;
                chol.solve(&e)[k]
            };
            let worst = variance(2).max(variance(5)) * trace;
            if !(worst.is_finite() && worst < MAX_FIT_VARIANCE) {
                return None;
            }
        }
        (theta[2].is_finite() && theta[5].is_finite())
            .then(|| [(theta[2] / c) as f32, (theta[5] / c) as f32])
    }

    /// The displacement (grid pixels) at `(x, y)` predicted from the confident cells
    /// within `r`: an affine fit `d = A·(p − (x, y)) + b` when at least six surround it,
    /// else their median.
    fn neighbour_prediction(
        &mut self,
        out: &FlowField,
        x: isize,
        y: isize,
        r: isize,
    ) -> Option<[f32; 2]> {
        let (gw, gh) = (out.width as isize, out.height as isize);
        self.neighbours.clear();
        for (nx, ny, n) in window(x, y, r, gw, gh) {
            if self.confident[n] {
                let (dx, dy) = ((nx - x) as f32, (ny - y) as f32);
                self.neighbours.extend([
                    dx,
                    dy,
                    out.target[n][0] - nx as f32,
                    out.target[n][1] - ny as f32,
                ]);
            }
        }
        let count = self.neighbours.len() / 4;
        if count == 0 {
            return None;
        }
        if count >= 6 {
            // Normal equations of [dx, dy, 1]·θ = d, solved for both axes at once.
            let mut m = [[0f64; 3]; 3];
            let mut rhs = [[0f64; 2]; 3];
            for n in self.neighbours.chunks_exact(4) {
                let row = [n[0] as f64, n[1] as f64, 1.0];
                for a in 0..3 {
                    for b in 0..3 {
                        m[a][b] += row[a] * row[b];
                    }
                    rhs[a][0] += row[a] * n[2] as f64;
                    rhs[a][1] += row[a] * n[3] as f64;
                }
            }
            let m = nalgebra::Matrix3::from_fn(|a, b| m[a][b]);
            if let Some(inv) = m.try_inverse() {
                // The prediction at the cell itself is the constant term.
                let b0 = (0..3).map(|a| inv[(2, a)] * rhs[a][0]).sum::<f64>();
                let b1 = (0..3).map(|a| inv[(2, a)] * rhs[a][1]).sum::<f64>();
                if b0.is_finite() && b1.is_finite() {
                    return Some([b0 as f32, b1 as f32]);
                }
            }
        }
        let mut median = [0.0f32; 2];
        for (axis, m) in median.iter_mut().enumerate() {
            self.scratch.clear();
            self.scratch
                .extend(self.neighbours.chunks_exact(4).map(|n| n[2 + axis]));
            self.scratch.sort_by(f32::total_cmp);
            *m = self.scratch[self.scratch.len() / 2];
        }
        Some(median)
    }

    /// Re-aligns unconfident cells from the median displacement of their confident
    /// neighbours; a cell keeps the better of the two results, and without a confident
    /// result it still takes the neighbours' displacement (at its low confidence).
    pub(super) fn fill(
        &mut self,
        src: &GrayPyramid,
        dst: &GrayPyramid,
        prior: &[[f32; 2]],
        keep: Option<&[bool]>,
        out: &mut FlowField,
    ) {
        let r = self.config.fill_radius as isize;
        if r == 0 {
            return;
        }
        let gw = out.width as isize;
        let c = self.config.cell_px.max(1) as f32;
        let offset = (c - 1.0) * 0.5;
        self.confident.clear();
        self.confident
            .extend(out.weight.iter().map(|w| w[0].min(w[1]) > SEED_CONFIDENCE));
        // What the cells measured, before this pass replaces some of them.
        let structure = self.config.structure_fill;
        if structure {
            self.measured.clear();
            self.measured.extend_from_slice(&out.target);
        }
        for cell in 0..out.target.len() {
            if self.confident[cell] || keep.is_some_and(|k| k[cell]) {
                continue;
            }
            let (x, y) = ((cell as isize) % gw, (cell as isize) / gw);
            // The nearest ring that predicts, radius r widened up to 4r: by the
            // structure-weighted fit (when on), and by the confident cells alone.
            let widened = |f: &mut dyn FnMut(isize) -> Option<[f32; 2]>| {
                let mut radius = r;
                while radius <= 4 * r {
                    if let Some(p) = f(radius) {
                        return Some(p);
                    }
                    radius *= 2;
                }
                None
            };
            let fitted = structure
                .then(|| widened(&mut |radius| self.structure_prediction(out, x, y, radius)))
                .flatten();
            let seeded = widened(&mut |radius| self.neighbour_prediction(out, x, y, radius));
            let Some(median) = fitted.or(seeded) else {
                continue;
            };
            let start = [x as f32 + median[0], y as f32 + median[1]];
            let shift = (start[0] - prior[cell][0]).hypot(start[1] - prior[cell][1]);
            if shift < self.config.fill_min_shift {
                out.target[cell] = start;
                continue;
            }
            // Texture bounds the confidence from any start: a cell whose own bound is not
            // above the seed's would end below it again, as if re-aligned and rejected.
            if self
                .texture
                .get(cell)
                .is_some_and(|&t| t <= SEED_CONFIDENCE)
            {
                out.target[cell] = start;
                continue;
            }
            let p = [x as f32 * c + offset, y as f32 * c + offset];
            let q0 = [start[0] * c + offset, start[1] * c + offset];
            match self.cell(src, dst, p, q0, Some(SEED_CONFIDENCE)) {
                Some((t, w)) if w[0].min(w[1]) > SEED_CONFIDENCE => {
                    out.target[cell] = t;
                    out.weight[cell] = w;
                    continue;
                }
                _ => out.target[cell] = start,
            }
            // Not confident from the fit's start: from the confident cells' one, where
            // that differs (measured: Middlebury 0.697 → 0.653 px median).
            if let (Some(_), Some(s)) = (fitted, seeded) {
                let other = [x as f32 + s[0], y as f32 + s[1]];
                if (other[0] - start[0]).hypot(other[1] - start[1]) >= self.config.fill_min_shift {
                    let q0 = [other[0] * c + offset, other[1] * c + offset];
                    if let Some((t, w)) = self.cell(src, dst, p, q0, Some(SEED_CONFIDENCE))
                        && w[0].min(w[1]) > SEED_CONFIDENCE
                    {
                        out.target[cell] = t;
                        out.weight[cell] = w;
                    }
                }
            }
        }
    }
}

/// The cells within `r` of `(x, y)` on a `gw × gh` grid, row by row: `(x, y, index)`.
fn window(
    x: isize,
    y: isize,
    r: isize,
    gw: isize,
    gh: isize,
) -> impl Iterator<Item = (isize, isize, usize)> {
    ((y - r).max(0)..(y + r + 1).min(gh)).flat_map(move |ny| {
        ((x - r).max(0)..(x + r + 1).min(gw)).map(move |nx| (nx, ny, (ny * gw + nx) as usize))
    })
}
