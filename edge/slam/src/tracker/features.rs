//! A keyframe's dense features: taken from the caller, checked, compressed by the PCA
//! once it exists; the PCA fitted on the warm-up keyframes; mean cell colours.

use super::config::FeatureConfig;
use super::input::FeatureFn;
use crate::ba::{Embeddings, Keyframe};
use crate::pca::{Pca, PcaError};

/// The keyframes' dense features as one part of the tracker: the buffer a callback
/// fills, the PCA once the warm-up fitted it, and the features that failed.
#[derive(Debug)]
pub(super) struct KeyframeFeatures {
    config: FeatureConfig,
    buf: Vec<f32>,
    pca: Option<Pca>,
    /// Keyframes whose features could not be computed or did not fit (kept without).
    failures: usize,
}

impl KeyframeFeatures {
    /// No features yet, none compressed.
    pub(super) fn new(config: FeatureConfig) -> Self {
        Self {
            config,
            buf: Vec::new(),
            pca: None,
            failures: 0,
        }
    }

    /// A new keyframe's features from `features` for its `cells` grid cells: compressed
    /// when the PCA exists. A failure or a bad buffer is counted and the keyframe goes on
    /// without.
    pub(super) fn take(&mut self, features: Option<FeatureFn>, cells: usize) -> Option<Embeddings> {
        let f = features?;
        let dim = match f(&mut self.buf) {
            Ok(dim) if dim > 0 && self.buf.len() == cells * dim => dim,
            _ => {
                self.failures += 1;
                return None;
            }
        };
        if self.buf.iter().any(|v| !v.is_finite()) {
            self.failures += 1;
            return None;
        }
        match &self.pca {
            Some(pca) if pca.input_dim == dim => {
                let mut data = vec![0.0; cells * pca.components()];
                match pca.compress_all(&self.buf, &mut data) {
                    Ok(()) => Some(Embeddings {
                        dim: pca.components(),
                        data,
                    }),
                    Err(_) => {
                        self.failures += 1;
                        None
                    }
                }
            }
            Some(_) => {
                self.failures += 1;
                None
            }
            None => Some(Embeddings {
                dim,
                data: self.buf.clone(),
            }),
        }
    }

    /// Fits the PCA on the raw features of `keyframes` (`cells` grid cells each; those of
    /// the most common dimension) and compresses them in place; the others lose theirs.
    pub(super) fn fit_pca(
        &mut self,
        keyframes: &mut [Keyframe],
        cells: usize,
    ) -> Result<(), PcaError> {
        let dims: Vec<usize> = keyframes
            .iter()
            .filter_map(|k| k.embeddings.as_ref().map(|e| e.dim))
            .collect();
        let Some(&dim) = dims
            .iter()
            .max_by_key(|&&d| dims.iter().filter(|&&x| x == d).count())
        else {
            return Ok(());
        };
        let samples: Vec<f32> = keyframes
            .iter()
            .filter_map(|k| k.embeddings.as_ref().filter(|e| e.dim == dim))
            .flat_map(|e| e.data.iter().copied())
            .collect();
        let d = self.config.components.clamp(1, dim);
        let pca = Pca::fit(&samples, dim, d, self.config.pca_samples)?;
        for kf in keyframes.iter_mut() {
            kf.embeddings = match kf.embeddings.take() {
                Some(e) if e.dim == dim => {
                    let mut data = vec![0.0; cells * d];
                    pca.compress_all(&e.data, &mut data)?;
                    Some(Embeddings { dim: d, data })
                }
                Some(_) => {
                    self.failures += 1;
                    None
                }
                None => None,
            };
        }
        self.pca = Some(pca);
        Ok(())
    }

    /// The PCA, once fitted.
    pub(super) fn pca(&self) -> Option<&Pca> {
        self.pca.as_ref()
    }

    /// Keyframes whose features could not be computed or did not fit.
    pub(super) fn failures(&self) -> usize {
        self.failures
    }
}

/// Mean RGB of every 8×8 cell of an RGB8 frame (all zero when the buffer is short).
pub fn cell_colours(rgb: &[u8], width: usize, height: usize) -> Vec<[u8; 3]> {
    let (gw, gh) = (width / 8, height / 8);
    let mut out = vec![[0u8; 3]; gw * gh];
    if rgb.len() < width * height * 3 {
        return out;
    }
    for (c, cell) in out.iter_mut().enumerate() {
        let (cx, cy) = (c % gw * 8, c / gw * 8);
        let mut sum = [0u32; 3];
        for y in cy..cy + 8 {
            for px in rgb[(y * width + cx) * 3..(y * width + cx + 8) * 3].chunks_exact(3) {
                sum.iter_mut().zip(px).for_each(|(s, &v)| *s += v as u32);
            }
        }
        *cell = sum.map(|s| (s / 64) as u8);
    }
    out
}
