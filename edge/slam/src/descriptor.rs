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

/// Semantic flow initialisation (paper Eq. 1): for every source cell, the best cosine
/// match of its embedding among the target cells within `radius` cells of the prior,
/// blended with the prior as `β·prior + (1 − β)·match`,
/// `β = photo_confidence / (photo_confidence + peak similarity)`. Embeddings are
/// pixel-major (`dim` per cell) on a `width × height` grid; `photo_confidence` is the
/// per-cell confidence of the previous flow (0 where none). Writes the blended prior.
#[allow(clippy::too_many_arguments)]
pub fn semantic_prior(
    z_i: &[f32],
    z_j: &[f32],
    dim: usize,
    width: usize,
    height: usize,
    prior: &[[f32; 2]],
    photo_confidence: &[f32],
    radius: usize,
    out: &mut [[f32; 2]],
) -> Result<(), DescriptorError> {
    let n = width * height;
    for (what, got, expected) in [
        ("source embeddings", z_i.len(), n * dim),
        ("target embeddings", z_j.len(), n * dim),
        ("prior", prior.len(), n),
        ("photo confidence", photo_confidence.len(), n),
        ("output", out.len(), n),
    ] {
        if got != expected {
            return Err(DescriptorError::BadBuffer {
                what,
                got,
                expected,
            });
        }
    }
    let r = radius as isize;
    for u in 0..n {
        let zu = &z_i[u * dim..(u + 1) * dim];
        let [px, py] = prior[u];
        let (cx, cy) = (px.round() as isize, py.round() as isize);
        let (mut best, mut best_at) = (f32::NEG_INFINITY, [px, py]);
        for y in (cy - r).max(0)..(cy + r + 1).min(height as isize) {
            for x in (cx - r).max(0)..(cx + r + 1).min(width as isize) {
                let v = (y as usize) * width + x as usize;
                let s: f32 = zu
                    .iter()
                    .zip(&z_j[v * dim..(v + 1) * dim])
                    .map(|(a, b)| a * b)
                    .sum();
                if s > best {
                    best = s;
                    best_at = [x as f32, y as f32];
                }
            }
        }
        if best.is_nan() || best <= 0.0 {
            out[u] = prior[u];
            continue;
        }
        let beta = photo_confidence[u] / (photo_confidence[u] + best);
        out[u] = [
            beta * px + (1.0 - beta) * best_at[0],
            beta * py + (1.0 - beta) * best_at[1],
        ];
    }
    Ok(())
}
