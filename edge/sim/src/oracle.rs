//! SIMULATED models: dense embeddings and a depth prior computed from the simulator's
//! ground truth. They stand in for a vision-language encoder and a monocular depth
//! network so grounding and depth alignment can be exercised end to end. Everything
//! they produce is labelled simulated; no real model is involved.

use crate::render::Image;
use crate::rng::Rng;
use crate::scene::CLASSES;

/// Side of the embedding grid's cells, pixels (the flow grid of the SLAM core).
pub const CELL_PX: usize = 8;

/// Errors of the oracle models.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OracleError {
    /// Input or output buffers do not match the stated image size.
    #[error("buffer of {got} values for a {width}×{height} image, expected {expected}")]
    BadBuffer {
        /// Image width.
        width: usize,
        /// Image height.
        height: usize,
        /// Length required.
        expected: usize,
        /// Length given.
        got: usize,
    },
    /// Class vectors of the wrong count or dimension.
    #[error("expected {classes} class vectors of dimension {dim}, got {got} values")]
    BadClassVectors {
        /// Class count.
        classes: usize,
        /// Dimension.
        dim: usize,
        /// Values given.
        got: usize,
    },
}

fn check_len(width: usize, height: usize, expected: usize, got: usize) -> Result<(), OracleError> {
    if expected == got {
        Ok(())
    } else {
        Err(OracleError::BadBuffer {
            width,
            height,
            expected,
            got,
        })
    }
}

/// The embedding grid of a `width × height` image: `(width / 8, height / 8)` cells.
pub fn grid_size(width: usize, height: usize) -> (usize, usize) {
    (width / CELL_PX, height / CELL_PX)
}

/// Spatial components of the surface-attached part of the simulated embeddings.
const SURFACE_WAVES: usize = 8;

/// SIMULATED dense embeddings: each class has a unit vector; a pixel adds a smooth,
/// surface-attached variation (random directions modulated by waves over the surface
/// point in its object's frame, wavelength ~0.3–0.6 m), like the part information of a
/// real dense encoder; a cell's embedding is the pixel mix of these (boundaries mix),
/// blurred over neighbouring cells, with Gaussian noise, L2-normalised.
#[derive(Debug, Clone)]
pub struct SimulatedEmbeddings {
    dim: usize,
    class_vectors: Vec<f32>,
    /// Strength of the surface-attached variation relative to the class vector.
    pub surface_strength: f32,
    /// `(wave vector, phase)` and direction of each surface component.
    waves: Vec<([f32; 3], f32)>,
    wave_vectors: Vec<f32>,
    /// Norm of the noise added to each (unit) cell embedding before normalisation.
    pub noise_norm: f32,
    seed: u64,
    scratch: Vec<f32>,
}

impl SimulatedEmbeddings {
    /// Seeded random unit vectors per class, dimension `dim`.
    pub fn random(dim: usize, seed: u64) -> Self {
        let mut rng = Rng::stream(seed, 3);
        let mut v = vec![0.0f32; CLASSES.len() * dim];
        for row in v.chunks_mut(dim.max(1)) {
            row.iter_mut().for_each(|x| *x = rng.gaussian() as f32);
            normalize(row);
        }
        let waves = (0..SURFACE_WAVES)
            .map(|_| {
                let dir = [rng.gaussian(), rng.gaussian(), rng.gaussian()];
                let norm = dir.iter().map(|x| x * x).sum::<f64>().sqrt().max(1e-9);
                let k = std::f64::consts::TAU / rng.range(0.15, 0.35);
                (
                    [
                        (dir[0] / norm * k) as f32,
                        (dir[1] / norm * k) as f32,
                        (dir[2] / norm * k) as f32,
                    ],
                    rng.range(0.0, std::f64::consts::TAU) as f32,
                )
            })
            .collect();
        let mut wave_vectors = vec![0.0f32; SURFACE_WAVES * dim];
        for row in wave_vectors.chunks_mut(dim.max(1)) {
            row.iter_mut().for_each(|x| *x = rng.gaussian() as f32);
            normalize(row);
        }
        Self {
            dim,
            class_vectors: v,
            surface_strength: 1.0,
            waves,
            wave_vectors,
            noise_norm: 0.2,
            seed,
            scratch: Vec::new(),
        }
    }

    /// Given class vectors, `CLASSES.len() × dim` row-major (e.g. text embeddings of the
    /// class names); each is normalised.
    pub fn from_class_vectors(
        dim: usize,
        vectors: Vec<f32>,
        seed: u64,
    ) -> Result<Self, OracleError> {
        if dim == 0 || vectors.len() != CLASSES.len() * dim {
            return Err(OracleError::BadClassVectors {
                classes: CLASSES.len(),
                dim,
                got: vectors.len(),
            });
        }
        let mut s = Self::random(dim, seed);
        s.class_vectors = vectors;
        s.class_vectors.chunks_mut(dim).for_each(normalize);
        Ok(s)
    }

    /// Class vectors from a text encoder: `encode(names, out)` writes one `dim`-vector
    /// per class name of [`CLASSES`] (in id order) into `out`. With a real text encoder
    /// (MiniLM) queries through the same encoder behave like language over these
    /// SIMULATED embeddings: "couch" finds the sofa, "kitten" the cat poster.
    pub fn from_class_names<E>(
        dim: usize,
        seed: u64,
        encode: impl FnOnce(&[&str], &mut [f32]) -> Result<(), E>,
    ) -> Result<Self, E>
    where
        E: From<OracleError>,
    {
        let names: Vec<&str> = CLASSES.iter().map(|c| c.name).collect();
        let mut vectors = vec![0.0f32; names.len() * dim];
        encode(&names, &mut vectors)?;
        Ok(Self::from_class_vectors(dim, vectors, seed)?)
    }

    /// Embedding dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// The unit vector of class `id`.
    pub fn class_vector(&self, id: u8) -> Option<&[f32]> {
        let i = id as usize;
        self.class_vectors.get(i * self.dim..(i + 1) * self.dim)
    }

    /// Embeds a rendered frame into `out`, laid out `dim × (h/8) × (w/8)`
    /// (channel-major). `frame_index` seeds the noise.
    pub fn embed(
        &mut self,
        image: &Image,
        frame_index: u64,
        out: &mut [f32],
    ) -> Result<(), OracleError> {
        self.embed_cells(image, CELL_PX, frame_index, out)
    }

    /// [`Self::embed`] with cells of `cell_px × cell_px` pixels (1: one embedding per
    /// pixel of an image that already is at grid resolution).
    pub fn embed_cells(
        &mut self,
        image: &Image,
        cell_px: usize,
        frame_index: u64,
        out: &mut [f32],
    ) -> Result<(), OracleError> {
        let (width, height) = (image.width, image.height);
        let cell = cell_px.max(1);
        check_len(width, height, width * height, image.class_id.len())?;
        check_len(width, height, width * height, image.surface_m.len())?;
        let (gw, gh) = (width / cell, height / cell);
        let cells = gw * gh;
        check_len(width, height, self.dim * cells, out.len())?;
        self.scratch.resize(self.dim * cells, 0.0);
        let mix = &mut self.scratch;
        mix.fill(0.0);
        let mut histogram = [0u16; CLASSES.len()];
        let mut wave_mean = [0f32; SURFACE_WAVES];
        let per_pixel = 1.0 / (cell * cell) as f32;
        for cy in 0..gh {
            for cx in 0..gw {
                histogram.fill(0);
                wave_mean.fill(0.0);
                for y in cy * cell..(cy + 1) * cell {
                    let start = y * width + cx * cell;
                    for i in start..start + cell {
                        if let Some(h) = histogram.get_mut(image.class_id[i] as usize) {
                            *h += 1;
                        }
                        let p = image.surface_m[i];
                        for (m, (k, phase)) in self.waves.iter().enumerate() {
                            wave_mean[m] += (k[0] * p[0] + k[1] * p[1] + k[2] * p[2] + phase).sin();
                        }
                    }
                }
                let index = cy * gw + cx;
                for (c, &n) in histogram.iter().enumerate() {
                    if n == 0 {
                        continue;
                    }
                    let w = n as f32 * per_pixel;
                    let v = &self.class_vectors[c * self.dim..(c + 1) * self.dim];
                    for (k, x) in v.iter().enumerate() {
                        mix[k * cells + index] += w * x;
                    }
                }
                for (m, &a) in wave_mean.iter().enumerate() {
                    let w = self.surface_strength * a * per_pixel;
                    let v = &self.wave_vectors[m * self.dim..(m + 1) * self.dim];
                    for (k, x) in v.iter().enumerate() {
                        mix[k * cells + index] += w * x;
                    }
                }
            }
        }
        // Boundary blur: a 3×3 binomial filter per channel, edges clamped.
        const W: [f32; 3] = [0.25, 0.5, 0.25];
        for k in 0..self.dim {
            let src = &mix[k * cells..(k + 1) * cells];
            let dst = &mut out[k * cells..(k + 1) * cells];
            for cy in 0..gh {
                for cx in 0..gw {
                    let mut acc = 0.0;
                    for (dy, wy) in W.iter().enumerate() {
                        let y = (cy + dy).saturating_sub(1).min(gh - 1);
                        for (dx, wx) in W.iter().enumerate() {
                            let x = (cx + dx).saturating_sub(1).min(gw - 1);
                            acc += wy * wx * src[y * gw + x];
                        }
                    }
                    dst[cy * gw + cx] = acc;
                }
            }
        }
        let mut rng = Rng::stream(self.seed ^ frame_index.wrapping_mul(0x2545_F491), 4);
        let sigma = self.noise_norm / (self.dim as f32).sqrt();
        for cell in 0..cells {
            let mut norm2 = 0.0;
            for k in 0..self.dim {
                let x = &mut out[k * cells + cell];
                *x += sigma * rng.gaussian() as f32;
                norm2 += *x * *x;
            }
            let inv = 1.0 / norm2.sqrt().max(1e-12);
            for k in 0..self.dim {
                out[k * cells + cell] *= inv;
            }
        }
        Ok(())
    }
}

fn normalize(v: &mut [f32]) {
    let n = v.iter().map(|x| x * x).sum::<f32>().sqrt().max(1e-12);
    v.iter_mut().for_each(|x| *x /= n);
}

/// SIMULATED monocular depth: the true depth under a per-sequence scale and shift that
/// the SLAM does not know (`scale · depth · (1 + ε(u, v)) + shift`), with smooth,
/// frame-varying relative error ε, like an affine-invariant depth network.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimulatedDepthPrior {
    /// The hidden scale.
    pub scale: f32,
    /// The hidden shift, metres before scaling.
    pub shift: f32,
    /// Bound on the relative error `|ε|`.
    pub relative_error: f32,
    seed: u64,
}

impl SimulatedDepthPrior {
    /// A prior with scale in `[0.5, 2]`, shift in `[0, 0.5]` and 3 % relative error.
    pub fn new(seed: u64) -> Self {
        let mut rng = Rng::stream(seed, 5);
        Self {
            scale: rng.range(0.5, 2.0) as f32,
            shift: rng.range(0.0, 0.5) as f32,
            relative_error: 0.03,
            seed,
        }
    }

    /// A prior that is metric (scale 1, shift 0) but still noisy.
    pub fn metric(seed: u64) -> Self {
        Self {
            scale: 1.0,
            shift: 0.0,
            ..Self::new(seed)
        }
    }

    /// Writes the prior for a true depth image into `out` (same size).
    pub fn predict(
        &self,
        depth_m: &[f32],
        width: usize,
        height: usize,
        frame_index: u64,
        out: &mut [f32],
    ) -> Result<(), OracleError> {
        check_len(width, height, width * height, depth_m.len())?;
        check_len(width, height, width * height, out.len())?;
        let mut rng = Rng::stream(self.seed ^ frame_index.wrapping_mul(0x9E37_79B9), 6);
        let waves: Vec<(f32, f32, f32)> = (0..3)
            .map(|_| {
                let angle = rng.range(0.0, std::f64::consts::TAU);
                let freq = rng.range(0.5, 2.0) * std::f64::consts::TAU / width.max(1) as f64;
                (
                    (angle.cos() * freq) as f32,
                    (angle.sin() * freq) as f32,
                    rng.range(0.0, std::f64::consts::TAU) as f32,
                )
            })
            .collect();
        let amp = self.relative_error / waves.len() as f32;
        for y in 0..height {
            for x in 0..width {
                let i = y * width + x;
                let eps: f32 = waves
                    .iter()
                    .map(|(a, b, p)| (a * x as f32 + b * y as f32 + p).sin())
                    .sum::<f32>()
                    * amp;
                out[i] = self.scale * (depth_m[i] * (1.0 + eps) + self.shift);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dot(a: &[f32], b: &[f32]) -> f32 {
        a.iter().zip(b).map(|(x, y)| x * y).sum()
    }

    #[test]
    fn embeddings_follow_classes_with_blurred_boundaries() {
        let (w, h) = (64, 32);
        // Left half wall (0), right half table (3).
        let mut image = Image::new(w, h);
        image.class_id = (0..w * h).map(|i| if i % w < 32 { 0 } else { 3 }).collect();
        let mut e = SimulatedEmbeddings::random(32, 9);
        e.surface_strength = 0.0;
        let (gw, gh) = grid_size(w, h);
        let mut out = vec![0.0; 32 * gw * gh];
        e.embed(&image, 0, &mut out).expect("sizes match");
        let at = |out: &[f32], cx: usize, cy: usize| -> Vec<f32> {
            (0..32).map(|k| out[k * gw * gh + cy * gw + cx]).collect()
        };
        let cell = |cx, cy| at(&out, cx, cy);
        let wall = e.class_vector(0).expect("class").to_vec();
        let table = e.class_vector(3).expect("class").to_vec();
        assert!(dot(&cell(0, 1), &wall) > 0.9);
        assert!(dot(&cell(7, 1), &table) > 0.9);
        // Next to the boundary both classes show.
        let edge = cell(3, 1);
        assert!(
            dot(&edge, &wall) > 0.5 && dot(&edge, &table) > 0.1,
            "{} {}",
            dot(&edge, &wall),
            dot(&edge, &table)
        );
        assert!((dot(&edge, &edge) - 1.0).abs() < 1e-5);
        assert!(e.embed(&image, 0, &mut out[1..]).is_err());
        // The surface-attached part varies along a surface and follows it.
        e.surface_strength = 0.6;
        for (i, p) in image.surface_m.iter_mut().enumerate() {
            *p = [(i % w) as f32 * 0.05, 0.0, 0.0];
        }
        e.embed(&image, 0, &mut out).expect("sizes match");
        let (a, b) = (at(&out, 0, 1), at(&out, 2, 1));
        assert!(dot(&a, &b) < 0.99, "{}", dot(&a, &b));
    }

    #[test]
    fn depth_prior_is_affine_in_the_truth_up_to_its_error() {
        let (w, h) = (40, 30);
        let depth: Vec<f32> = (0..w * h).map(|i| 1.0 + (i % 7) as f32 * 0.5).collect();
        let prior = SimulatedDepthPrior::new(3);
        let mut out = vec![0.0; w * h];
        prior
            .predict(&depth, w, h, 5, &mut out)
            .expect("sizes match");
        for (d, p) in depth.iter().zip(&out) {
            let undone = p / prior.scale - prior.shift;
            assert!((undone / d - 1.0).abs() <= prior.relative_error * 1.01);
        }
        assert!(prior.predict(&depth, w, h + 1, 5, &mut out).is_err());
    }
}
