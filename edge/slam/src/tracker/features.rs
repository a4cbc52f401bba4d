//! A keyframe's dense features: taken from the caller, checked, compressed by the PCA
//! once it exists; the PCA fitted on the warm-up keyframes; mean cell colours.

use super::{FeatureFn, TrackError, Tracker};
use crate::ba::Embeddings;
use crate::pca::Pca;

impl Tracker {
    /// The newest keyframe's features from `features`: compressed when the PCA exists.
    /// A failure or a bad buffer is counted and the keyframe goes on without.
    pub(super) fn keyframe_features(&mut self, features: Option<FeatureFn>) -> Option<Embeddings> {
        let f = features?;
        let n = self.graph.pixels();
        let dim = match f(&mut self.feature_buf) {
            Ok(dim) if dim > 0 && self.feature_buf.len() == n * dim => dim,
            _ => {
                self.feature_failures += 1;
                return None;
            }
        };
        if self.feature_buf.iter().any(|v| !v.is_finite()) {
            self.feature_failures += 1;
            return None;
        }
        match &self.pca {
            Some(pca) if pca.input_dim == dim => {
                let mut data = vec![0.0; n * pca.components()];
                match pca.compress_all(&self.feature_buf, &mut data) {
                    Ok(()) => Some(Embeddings {
                        dim: pca.components(),
                        data,
                    }),
                    Err(_) => {
                        self.feature_failures += 1;
                        None
                    }
                }
            }
            Some(_) => {
                self.feature_failures += 1;
                None
            }
            None => Some(Embeddings {
                dim,
                data: self.feature_buf.clone(),
            }),
        }
    }

    /// Fits the PCA on the raw features of the window's keyframes (those of the most
    /// common dimension) and compresses them in place; the others lose theirs.
    pub(super) fn fit_pca(&mut self) -> Result<(), TrackError> {
        let dims: Vec<usize> = self
            .graph
            .keyframes
            .iter()
            .filter_map(|k| k.embeddings.as_ref().map(|e| e.dim))
            .collect();
        let Some(&dim) = dims
            .iter()
            .max_by_key(|&&d| dims.iter().filter(|&&x| x == d).count())
        else {
            return Ok(());
        };
        let samples: Vec<f32> = self
            .graph
            .keyframes
            .iter()
            .filter_map(|k| k.embeddings.as_ref().filter(|e| e.dim == dim))
            .flat_map(|e| e.data.iter().copied())
            .collect();
        let d = self.config.features.components.clamp(1, dim);
        let pca = Pca::fit(&samples, dim, d, self.config.features.pca_samples)?;
        let n = self.graph.pixels();
        for kf in self.graph.keyframes.iter_mut() {
            kf.embeddings = match kf.embeddings.take() {
                Some(e) if e.dim == dim => {
                    let mut data = vec![0.0; n * d];
                    pca.compress_all(&e.data, &mut data)?;
                    Some(Embeddings { dim: d, data })
                }
                Some(_) => {
                    self.feature_failures += 1;
                    None
                }
                None => None,
            };
        }
        self.pca = Some(pca);
        Ok(())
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
