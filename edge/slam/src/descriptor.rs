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

/// Computes the descriptor of every `cell_px` cell of a `w × h` image into `out`
/// (pixel-major: `DESCRIPTOR_DIM` values per cell, cells row-major). `rgb` is 8-bit
/// interleaved RGB; `gray` is level 0 of the image's pyramid (its gradients are used).
pub fn describe(
    rgb: &[u8],
    gray: &GrayLevel,
    cell_px: usize,
    out: &mut [f32],
) -> Result<(), DescriptorError> {
    let (w, h) = (gray.width, gray.height);
    let check = |what, got: usize, expected: usize| {
        if got == expected {
            Ok(())
        } else {
            Err(DescriptorError::BadBuffer {
                what,
                got,
                expected,
            })
        }
    };
    check("rgb", rgb.len(), 3 * w * h)?;
    let c = cell_px.max(1);
    let (gw, gh) = (w / c, h / c);
    check("descriptor output", out.len(), gw * gh * DESCRIPTOR_DIM)?;
    let half = c as isize; // the window spans one cell on each side of the centre
    for cy in 0..gh {
        for cx in 0..gw {
            let d = &mut out[(cy * gw + cx) * DESCRIPTOR_DIM..][..DESCRIPTOR_DIM];
            d.fill(0.0);
            let (centre_x, centre_y) = ((cx * c) as isize + half / 2, (cy * c) as isize + half / 2);
            let mut chroma_n = [0f32; 4];
            for dy in -half..half {
                let y = (centre_y + dy).clamp(0, h as isize - 1) as usize;
                for dx in -half..half {
                    let x = (centre_x + dx).clamp(0, w as isize - 1) as usize;
                    let quadrant = (dy >= 0) as usize * 2 + (dx >= 0) as usize;
                    let i = y * w + x;
                    let (gx, gy) = (gray.gx[i], gray.gy[i]);
                    let magnitude = (gx * gx + gy * gy).sqrt();
                    // Soft orientation binning over [0, 2π).
                    let angle = gy.atan2(gx).rem_euclid(std::f32::consts::TAU);
                    let pos = angle / std::f32::consts::TAU * BINS as f32;
                    let b0 = pos as usize % BINS;
                    let frac = pos - pos.floor();
                    let base = quadrant * (BINS + 2);
                    d[base + b0] += magnitude * (1.0 - frac);
                    d[base + (b0 + 1) % BINS] += magnitude * frac;
                    let (r, g, b) = (
                        rgb[3 * i] as f32,
                        rgb[3 * i + 1] as f32,
                        rgb[3 * i + 2] as f32,
                    );
                    let sum = r + g + b + 1.0;
                    d[base + BINS] += r / sum;
                    d[base + BINS + 1] += g / sum;
                    chroma_n[quadrant] += 1.0;
                }
            }
            // Each part centred and scaled on its own, then the whole normalised.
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
            for (q, count) in chroma_n.iter().enumerate() {
                let base = q * (BINS + 2);
                for v in &mut d[base..base + BINS] {
                    *v *= grad_scale;
                }
                let n = count.max(1.0);
                // Chroma relative to grey (1/3), scaled to the gradient part.
                d[base + BINS] = (d[base + BINS] / n - 1.0 / 3.0) * CHROMA_WEIGHT * 3.0;
                d[base + BINS + 1] = (d[base + BINS + 1] / n - 1.0 / 3.0) * CHROMA_WEIGHT * 3.0;
            }
            let norm = d.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-6);
            d.iter_mut().for_each(|v| *v /= norm);
        }
    }
    Ok(())
}
