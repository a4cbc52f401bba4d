//! PCA of dense embeddings (paper Sec. III-B): fitted on the warm-up keyframes in the
//! encoder's feature space, then used to store every keyframe compressed; BA reads the
//! leading components, grounding decodes them back.

use faer::Mat;

/// Why a PCA cannot be fitted or applied.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PcaError {
    /// Sizes that do not fit together.
    #[error("{0}")]
    Shape(String),
    /// A sample holds NaN or infinity.
    #[error("sample {0} is not finite")]
    NonFinite(usize),
    /// The eigendecomposition failed.
    #[error("eigendecomposition of the covariance failed")]
    Eigen,
}

/// Mean and principal components of a set of `input_dim`-dimensional samples.
#[derive(Debug, Clone, PartialEq)]
pub struct Pca {
    /// Input dimension `C`.
    pub input_dim: usize,
    /// Mean sample.
    pub mean: Vec<f32>,
    /// Components, `components × input_dim` row-major, orthonormal, by decreasing
    /// variance.
    pub basis: Vec<f32>,
    /// Variance along each component.
    pub variance: Vec<f64>,
    /// Total variance of the samples (trace of the covariance).
    pub total_variance: f64,
    /// Samples the fit used.
    pub samples_used: usize,
    /// `mean · basisᵀ`, the offset of a batch projection.
    mean_projection: Vec<f32>,
}

impl Pca {
    /// A PCA from its stored parts (as [`crate::map::VoxelMap::encode`] writes them):
    /// `basis` is `variance.len() × mean.len()`.
    pub fn from_parts(
        mean: Vec<f32>,
        basis: Vec<f32>,
        variance: Vec<f64>,
        total_variance: f64,
        samples_used: usize,
    ) -> Result<Self, PcaError> {
        let (c, d) = (mean.len(), variance.len());
        if c == 0 || d == 0 || d > c || basis.len() != c * d {
            return Err(PcaError::Shape(format!(
                "{} basis values for {d} components of {c}-d data",
                basis.len()
            )));
        }
        let mean_projection = basis
            .chunks_exact(c)
            .map(|row| row.iter().zip(&mean).map(|(a, b)| a * b).sum())
            .collect();
        Ok(Self {
            input_dim: c,
            mean,
            basis,
            variance,
            total_variance,
            samples_used,
            mean_projection,
        })
    }

    /// Fits `components` principal components to `samples` (`n × input_dim`,
    /// row-major), using at most `max_samples` of them (evenly strided, deterministic).
    pub fn fit(
        samples: &[f32],
        input_dim: usize,
        components: usize,
        max_samples: usize,
    ) -> Result<Self, PcaError> {
        if input_dim == 0 || !samples.len().is_multiple_of(input_dim) {
            return Err(PcaError::Shape(format!(
                "{} values are not a whole number of {input_dim}-d samples",
                samples.len()
            )));
        }
        let n_all = samples.len() / input_dim;
        if components == 0 || components > input_dim || n_all < 2 {
            return Err(PcaError::Shape(format!(
                "{components} components of {input_dim}-d data from {n_all} samples"
            )));
        }
        let stride = n_all.div_ceil(max_samples.max(2));
        let rows: Vec<usize> = (0..n_all).step_by(stride.max(1)).collect();
        let n = rows.len();
        let mut mean = vec![0f64; input_dim];
        for &r in &rows {
            let s = &samples[r * input_dim..(r + 1) * input_dim];
            if s.iter().any(|x| !x.is_finite()) {
                return Err(PcaError::NonFinite(r));
            }
            mean.iter_mut().zip(s).for_each(|(m, &x)| *m += x as f64);
        }
        mean.iter_mut().for_each(|m| *m /= n as f64);
        let x = Mat::<f64>::from_fn(n, input_dim, |i, j| {
            samples[rows[i] * input_dim + j] as f64 - mean[j]
        });
        let covariance = x.transpose() * &x * (1.0 / n as f64);
        let total_variance = (0..input_dim).map(|i| covariance[(i, i)]).sum();
        let eigen = covariance
            .self_adjoint_eigen(faer::Side::Lower)
            .map_err(|_| PcaError::Eigen)?;
        let (u, s) = (eigen.U(), eigen.S().column_vector());
        // Eigenvalues ascend: the last `components` columns, reversed.
        let mut basis = vec![0f32; components * input_dim];
        let mut variance = vec![0f64; components];
        for k in 0..components {
            let col = input_dim - 1 - k;
            variance[k] = s[col].max(0.0);
            for j in 0..input_dim {
                basis[k * input_dim + j] = u[(j, col)] as f32;
            }
        }
        let mean: Vec<f32> = mean.iter().map(|&m| m as f32).collect();
        Self::from_parts(mean, basis, variance, total_variance, n)
    }

    /// Number of components.
    pub fn components(&self) -> usize {
        self.variance.len()
    }

    /// Share of the total variance the components explain.
    pub fn explained(&self) -> f64 {
        if self.total_variance > 0.0 {
            self.variance.iter().sum::<f64>() / self.total_variance
        } else {
            1.0
        }
    }

    /// Projects one sample (`input_dim`) onto the components (`components` values).
    pub fn compress(&self, sample: &[f32], out: &mut [f32]) -> Result<(), PcaError> {
        self.check(sample.len(), out.len(), "compress")?;
        for (k, o) in out.iter_mut().enumerate() {
            let b = &self.basis[k * self.input_dim..(k + 1) * self.input_dim];
            *o = b
                .iter()
                .zip(sample)
                .zip(&self.mean)
                .map(|((b, x), m)| b * (x - m))
                .sum();
        }
        Ok(())
    }

    /// Maps compressed values back to the input space.
    pub fn decode(&self, compressed: &[f32], out: &mut [f32]) -> Result<(), PcaError> {
        self.check(out.len(), compressed.len(), "decode")?;
        out.copy_from_slice(&self.mean);
        for (k, &z) in compressed.iter().enumerate() {
            let b = &self.basis[k * self.input_dim..(k + 1) * self.input_dim];
            out.iter_mut().zip(b).for_each(|(o, b)| *o += z * b);
        }
        Ok(())
    }

    /// [`Self::compress`] for many samples (`n × input_dim` into `n × components`).
    pub fn compress_all(&self, samples: &[f32], out: &mut [f32]) -> Result<(), PcaError> {
        let (c, d) = (self.input_dim, self.components());
        if !samples.len().is_multiple_of(c) || out.len() != samples.len() / c * d {
            return Err(PcaError::Shape(format!(
                "compress_all: {} inputs and {} outputs for {c} → {d}",
                samples.len(),
                out.len()
            )));
        }
        let n = samples.len() / c;
        // Z = X·Bᵀ − 1·(mean·Bᵀ), as one matrix product.
        let x = faer::MatRef::from_row_major_slice(samples, n, c);
        let b = faer::MatRef::from_row_major_slice(&self.basis, d, c);
        let mut z = faer::MatMut::from_row_major_slice_mut(out, n, d);
        faer::linalg::matmul::matmul(
            z.as_mut(),
            faer::Accum::Replace,
            x,
            b.transpose(),
            1.0f32,
            faer::Par::Seq,
        );
        for row in out.chunks_exact_mut(d) {
            row.iter_mut()
                .zip(&self.mean_projection)
                .for_each(|(z, m)| *z -= m);
        }
        Ok(())
    }

    fn check(&self, input: usize, output: usize, what: &str) -> Result<(), PcaError> {
        if input != self.input_dim || output != self.components() {
            return Err(PcaError::Shape(format!(
                "{what}: {input} input and {output} compressed values, expected {} and {}",
                self.input_dim,
                self.components()
            )));
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `n` samples of `c`-d data on a rank-`r` subspace plus a mean.
    fn low_rank(n: usize, c: usize, r: usize) -> Vec<f32> {
        let mut state = 99u64;
        let mut rand = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f64 / (1u64 << 31) as f64 - 0.5) as f32
        };
        let basis: Vec<f32> = (0..r * c).map(|_| rand()).collect();
        let mean: Vec<f32> = (0..c).map(|_| rand() * 3.0).collect();
        let mut out = Vec::with_capacity(n * c);
        for _ in 0..n {
            let w: Vec<f32> = (0..r).map(|k| rand() * (r - k) as f32).collect();
            for j in 0..c {
                out.push(mean[j] + (0..r).map(|k| w[k] * basis[k * c + j]).sum::<f32>());
            }
        }
        out
    }

    #[test]
    fn recovers_a_low_rank_subspace() {
        let (n, c, r) = (500, 32, 5);
        let data = low_rank(n, c, r);
        let pca = Pca::fit(&data, c, r, usize::MAX).expect("fits");
        assert!(pca.explained() > 0.999999, "{}", pca.explained());
        for k in 0..r {
            for l in 0..r {
                let dot: f32 = (0..c)
                    .map(|j| pca.basis[k * c + j] * pca.basis[l * c + j])
                    .sum();
                assert!((dot - if k == l { 1.0 } else { 0.0 }).abs() < 1e-5);
            }
        }
        assert!(pca.variance.windows(2).all(|w| w[0] >= w[1]));
        let (mut z, mut back) = (vec![0.0; r], vec![0.0; c]);
        for s in data.chunks_exact(c).take(50) {
            pca.compress(s, &mut z).expect("sizes");
            pca.decode(&z, &mut back).expect("sizes");
            let err = s
                .iter()
                .zip(&back)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0, f32::max);
            assert!(err < 1e-4, "reconstruction error {err}");
        }
        let mut batch = vec![0.0; 50 * r];
        pca.compress_all(&data[..50 * c], &mut batch)
            .expect("sizes");
        for (s, zb) in data.chunks_exact(c).zip(batch.chunks_exact(r)) {
            pca.compress(s, &mut z).expect("sizes");
            assert!(
                z.iter().zip(zb).all(|(a, b)| (a - b).abs() < 1e-4),
                "{z:?} vs {zb:?}"
            );
        }
        let extra = Pca::fit(&data, c, r + 3, usize::MAX).expect("fits");
        assert!(
            extra.variance[r..]
                .iter()
                .all(|&v| v < 1e-9 * extra.total_variance)
        );
    }

    #[test]
    fn subsampling_keeps_the_subspace_and_bad_input_is_an_error() {
        let (c, r) = (16, 3);
        let data = low_rank(4000, c, r);
        let pca = Pca::fit(&data, c, r, 300).expect("fits");
        assert!(pca.samples_used <= 300 && pca.explained() > 0.99999);
        assert!(Pca::fit(&data, c, c + 1, 100).is_err());
        assert!(Pca::fit(&data[1..], c, r, 100).is_err());
        let mut bad = data.clone();
        bad[5 * c + 2] = f32::NAN;
        assert_eq!(
            Pca::fit(&bad, c, r, usize::MAX),
            Err(PcaError::NonFinite(5))
        );
        assert!(pca.compress(&data[..c - 1], &mut [0.0; 3]).is_err());
    }
}
