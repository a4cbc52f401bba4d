//! The built-in dense descriptor (used as embeddings when no embedding model is
//! configured): per grid cell, oriented-gradient histograms of the four quadrants of a
//! window twice the cell's size, plus the chroma of those quadrants; centred and
//! L2-normalised so unrelated cells score near zero. Not language-aligned.

use crate::flow::GrayLevel;

/// Orientation bins per quadrant.
const BINS: usize = 8;
/// Descriptor length: 4 quadrants × (8 orientation bins + 2 chroma values).
pub const DESCRIPTOR_DIM: usize = 4 * (BINS + 2);

/// Why descriptors cannot be computed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DescriptorError {
    /// Buffers do not match the image or grid size.
    #[error("{what} has {got} values, expected {expected}")]
    BadBuffer {
        /// Which buffer.
        what: &'static str,
        /// Values given.
        got: usize,
        /// Values expected.
        expected: usize,
    },
}

/// Weight of the colour part relative to the gradient part.
const CHROMA_WEIGHT: f32 = 1.5;

/// One quadrant's sums: `BINS` orientation-weighted gradient magnitudes, then the r and
/// g chromaticities summed over its pixels.
type QuadrantSums = [f32; BINS + 2];

/// Computes the built-in descriptor; holds the quadrant sums of two block rows between
/// calls, so a warmed-up `Describer` allocates nothing.
///
/// A cell's window spans one cell on each side of a centre half a cell into it, so its
/// four quadrants are cell-sized blocks on a grid offset by half a cell, each shared by
/// up to four cells: every block is summed once (in the same pixel order as a
/// per-cell loop, so the values are the same to the bit).
#[derive(Debug, Default, Clone)]
pub struct Describer {
    /// Block rows `cy` and `cy + 1` of the current cell row, `gw + 1` blocks each.
    rows: [Vec<QuadrantSums>; 2],
}

impl Describer {
    /// A describer with no buffers yet.
    pub fn new() -> Self {
        Self::default()
    }

    /// Computes the descriptor of every `cell_px` cell of a `w × h` image into `out`
    /// (pixel-major: `DESCRIPTOR_DIM` values per cell, cells row-major). `rgb` is 8-bit
    /// interleaved RGB; `gray` is level 0 of the image's pyramid (its gradients are used).
    pub fn describe(
        &mut self,
        rgb: &[u8],
        gray: &GrayLevel,
        cell_px: usize,
        out: &mut [f32],
    ) -> Result<(), DescriptorError> {
        let (w, h) = (gray.width, gray.height);
        check("rgb", rgb.len(), 3 * w * h)?;
        let c = cell_px.max(1);
        let (gw, gh) = (w / c, h / c);
        check("descriptor output", out.len(), gw * gh * DESCRIPTOR_DIM)?;
        for row in &mut self.rows {
            row.resize(gw + 1, [0.0; BINS + 2]);
        }
        if gw == 0 || gh == 0 {
            return Ok(());
        }
        block_row(rgb, gray, c, 0, &mut self.rows[1]);
        for cy in 0..gh {
            self.rows.swap(0, 1);
            block_row(rgb, gray, c, cy + 1, &mut self.rows[1]);
            for cx in 0..gw {
                let d = &mut out[(cy * gw + cx) * DESCRIPTOR_DIM..][..DESCRIPTOR_DIM];
                let quadrants = [
                    &self.rows[0][cx],
                    &self.rows[0][cx + 1],
                    &self.rows[1][cx],
                    &self.rows[1][cx + 1],
                ];
                for (part, q) in d.chunks_exact_mut(BINS + 2).zip(quadrants) {
                    part.copy_from_slice(q);
                }
                normalise(d, (c * c) as f32);
            }
        }
        Ok(())
    }
}

/// Computes the descriptor of every `cell_px` cell into `out` with a fresh
/// [`Describer`] (allocates its buffers: for one-off use).
pub fn describe(
    rgb: &[u8],
    gray: &GrayLevel,
    cell_px: usize,
    out: &mut [f32],
) -> Result<(), DescriptorError> {
    Describer::new().describe(rgb, gray, cell_px, out)
}

fn check(what: &'static str, got: usize, expected: usize) -> Result<(), DescriptorError> {
    if got == expected {
        Ok(())
    } else {
        Err(DescriptorError::BadBuffer {
            what,
            got,
            expected,
        })
    }
}

/// The quadrant sums of block row `by` (rows `by·c − c + c/2` to `by·c + c/2 − 1`,
/// clamped to the image) into `out`, `out.len()` blocks from the left.
fn block_row(rgb: &[u8], gray: &GrayLevel, c: usize, by: usize, out: &mut [QuadrantSums]) {
    let (w, h) = (gray.width, gray.height);
    let offset = (c / 2) as isize - c as isize;
    let y0 = (by * c) as isize + offset;
    for (bx, sums) in out.iter_mut().enumerate() {
        sums.fill(0.0);
        let x0 = (bx * c) as isize + offset;
        for y in y0..y0 + c as isize {
            let y = y.clamp(0, h as isize - 1) as usize;
            for x in x0..x0 + c as isize {
                let x = x.clamp(0, w as isize - 1) as usize;
                add_pixel(rgb, gray, y * w + x, sums);
            }
        }
    }
}

/// Adds pixel `i`'s gradient (soft-binned by orientation over [0, 2π)) and
/// chromaticity to `sums`.
#[inline]
fn add_pixel(rgb: &[u8], gray: &GrayLevel, i: usize, sums: &mut QuadrantSums) {
    let (gx, gy) = (gray.gx[i], gray.gy[i]);
    let magnitude = (gx * gx + gy * gy).sqrt();
    let angle = gy.atan2(gx).rem_euclid(std::f32::consts::TAU);
    let pos = angle / std::f32::consts::TAU * BINS as f32;
    let b0 = pos as usize % BINS;
    let frac = pos - pos.floor();
    sums[b0] += magnitude * (1.0 - frac);
    sums[(b0 + 1) % BINS] += magnitude * frac;
    let (r, g, b) = (
        rgb[3 * i] as f32,
        rgb[3 * i + 1] as f32,
        rgb[3 * i + 2] as f32,
    );
    let sum = r + g + b + 1.0;
    sums[BINS] += r / sum;
    sums[BINS + 1] += g / sum;
}

/// Turns one cell's four quadrant sums (`count` pixels each) into its descriptor: each
/// part centred and scaled on its own, chroma relative to grey, the whole normalised.
fn normalise(d: &mut [f32], count: f32) {
    let mut grad_norm = 0f32;
    let bins_sum: f32 = (0..4)
        .map(|q| d[q * (BINS + 2)..q * (BINS + 2) + BINS].iter().sum::<f32>())
        .sum();
    let mean_bin = bins_sum / (4 * BINS) as f32;
    for q in 0..4 {
        let base = q * (BINS + 2);
        for v in &mut d[base..base + BINS] {
            *v -= mean_bin;
            grad_norm += *v * *v;
        }
    }
    let grad_scale = 1.0 / grad_norm.sqrt().max(1e-6);
    let n = count.max(1.0);
    for q in 0..4 {
        let base = q * (BINS + 2);
        for v in &mut d[base..base + BINS] {
            *v *= grad_scale;
        }
        // Chroma relative to grey (1/3), scaled to the gradient part.
        d[base + BINS] = (d[base + BINS] / n - 1.0 / 3.0) * CHROMA_WEIGHT * 3.0;
        d[base + BINS + 1] = (d[base + BINS + 1] / n - 1.0 / 3.0) * CHROMA_WEIGHT * 3.0;
    }
    let norm = d.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-6);
    d.iter_mut().for_each(|v| *v /= norm);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::flow::GrayPyramid;

    /// The per-cell loop the blocks replace: every window's pixels visited in turn.
    fn describe_per_cell(rgb: &[u8], gray: &GrayLevel, c: usize, out: &mut [f32]) {
        let (w, h) = (gray.width, gray.height);
        let gw = w / c;
        let half = c as isize;
        for cy in 0..h / c {
            for cx in 0..gw {
                let d = &mut out[(cy * gw + cx) * DESCRIPTOR_DIM..][..DESCRIPTOR_DIM];
                d.fill(0.0);
                let (centre_x, centre_y) =
                    ((cx * c) as isize + half / 2, (cy * c) as isize + half / 2);
                let mut sums = [[0f32; BINS + 2]; 4];
                for dy in -half..half {
                    let y = (centre_y + dy).clamp(0, h as isize - 1) as usize;
                    for dx in -half..half {
                        let x = (centre_x + dx).clamp(0, w as isize - 1) as usize;
                        let quadrant = (dy >= 0) as usize * 2 + (dx >= 0) as usize;
                        add_pixel(rgb, gray, y * w + x, &mut sums[quadrant]);
                    }
                }
                for (part, q) in d.chunks_exact_mut(BINS + 2).zip(&sums) {
                    part.copy_from_slice(q);
                }
                normalise(d, (c * c) as f32);
            }
        }
    }

    #[test]
    fn shared_blocks_give_the_per_cell_values_to_the_bit() {
        // A textured image whose size is not a multiple of the cell (edge clamping).
        let (w, h) = (101, 75);
        let rgb: Vec<u8> = (0..w * h * 3)
            .map(|i| {
                let (p, ch) = (i / 3, i % 3);
                let (x, y) = ((p % w) as f32, (p / w) as f32);
                (127.0 + 100.0 * ((x * 0.37 + ch as f32).sin() * (y * 0.23).cos())) as u8
            })
            .collect();
        let mut pyramid = GrayPyramid::new();
        pyramid.build(&rgb, w, h, 1).unwrap();
        let gray = &pyramid.levels[0];
        let mut describer = Describer::new();
        for c in [8, 5, 1] {
            let n = (w / c) * (h / c) * DESCRIPTOR_DIM;
            let (mut blocks, mut cells) = (vec![0.0; n], vec![0.0; n]);
            describer.describe(&rgb, gray, c, &mut blocks).unwrap();
            describe_per_cell(&rgb, gray, c, &mut cells);
            let same = blocks
                .iter()
                .zip(&cells)
                .all(|(a, b)| a.to_bits() == b.to_bits());
            assert!(
                same,
                "cell {c} px: the shared blocks differ from the per-cell loop"
            );
        }
    }

    #[test]
    fn a_wrong_output_size_is_an_error() {
        let rgb = vec![0u8; 16 * 16 * 3];
        let mut pyramid = GrayPyramid::new();
        pyramid.build(&rgb, 16, 16, 1).unwrap();
        let mut out = vec![0.0; 3];
        let err = describe(&rgb, &pyramid.levels[0], 8, &mut out).unwrap_err();
        assert!(matches!(err, DescriptorError::BadBuffer { .. }));
    }
}
