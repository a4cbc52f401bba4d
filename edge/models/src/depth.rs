use crate::image::{resample_channels, resize_normalize_nchw};
use crate::session::{Model, run_image};
use crate::{DenseLayout, DepthSpec, Manifest, ModelError};
use serde::Deserialize;

/// What a depth model's output means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DepthKind {
    /// Depth in metres.
    Metric,
    /// Depth up to an unknown scale (and shift).
    Relative,
    /// Inverse depth up to an unknown scale (disparity-like, as MiDaS/Depth Anything).
    Inverse,
}

/// A monocular depth network.
#[derive(Debug)]
pub struct DepthModel {
    model: Model,
    spec: DepthSpec,
    output: usize,
    input: Vec<f32>,
}

/// `(h, w)` of a depth output `[1, 1, h, w]` or `[1, h, w]`.
fn depth_grid(shape: &[i64]) -> Result<(usize, usize), ModelError> {
    match shape {
        [1, 1, h, w] | [1, h, w] if *h > 0 && *w > 0 => Ok((*h as usize, *w as usize)),
        _ => Err(ModelError::Shape {
            model: "depth".into(),
            got: shape.to_vec(),
            expected: "[1, 1, h, w] or [1, h, w]".into(),
        }),
    }
}

impl DepthModel {
    /// Loads the model named by `spec` and runs it once (warm-up, shape check).
    pub fn open(spec: &DepthSpec, manifest: &Manifest) -> Result<Self, ModelError> {
        let model = Model::from_manifest("depth", manifest, &spec.file)?;
        let output = model.output_index(&spec.output)?;
        let [w, h] = spec.input_size;
        let mut d = Self {
            model,
            spec: spec.clone(),
            output,
            input: vec![0.0; 3 * w * h],
        };
        run_image(
            &mut d.model,
            output,
            &d.input,
            spec.input_size,
            |shape, _| depth_grid(shape).map(|_| ()),
        )?;
        Ok(d)
    }

    /// What [`Self::predict`] writes.
    pub fn kind(&self) -> DepthKind {
        self.spec.kind
    }

    /// Predicts from an RGB8 frame and writes the model's quantity ([`Self::kind`]),
    /// resampled bilinearly to `out_width × out_height` (the frame, or its 8-pixel grid),
    /// into `out`. NaN/Inf → [`ModelError::NonFinite`].
    #[allow(clippy::too_many_arguments)]
    pub fn predict(
        &mut self,
        rgb: &[u8],
        width: usize,
        height: usize,
        out_width: usize,
        out_height: usize,
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        ModelError::check_len("depth buffer", out_width * out_height, out.len())?;
        let [iw, ih] = self.spec.input_size;
        let (mean, std) = (self.spec.mean, self.spec.std);
        resize_normalize_nchw(rgb, width, height, iw, ih, mean, std, &mut self.input)?;
        run_image(
            &mut self.model,
            self.output,
            &self.input,
            [iw, ih],
            |shape, data| {
                let (h, w) = depth_grid(shape)?;
                resample_channels(data, DenseLayout::Nchw, 1, w, h, out_width, out_height, out)
            },
        )
    }
}
