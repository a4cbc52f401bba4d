//! The fill pass of the patch aligner: cells without a confident result are aligned
//! again from what their confident neighbours predict.

use super::{FlowField, GrayPyramid, PatchAligner, SEED_CONFIDENCE};

impl PatchAligner {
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
        for ny in (y - r).max(0)..(y + r + 1).min(gh) {
            for nx in (x - r).max(0)..(x + r + 1).min(gw) {
                let n = (ny * gw + nx) as usize;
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
        for cell in 0..out.target.len() {
            if self.confident[cell] || keep.is_some_and(|k| k[cell]) {
                continue;
            }
            let (x, y) = ((cell as isize) % gw, (cell as isize) / gw);
            // The nearest ring of confident neighbours: radius r, widened up to 4r.
            let mut median = None;
            let mut radius = r;
            while median.is_none() && radius <= 4 * r {
                median = self.neighbour_prediction(out, x, y, radius);
                radius *= 2;
            }
            let Some(median) = median else {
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
                }
                _ => out.target[cell] = start,
            }
        }
    }
}
