use crate::image::{resample_channels, resize_normalize_nchw};
use crate::session::{Model, run_image};
use crate::{DenseLayout, DenseSpec, Manifest, ModelError};

/// Side of the SLAM grid's cells in working-frame pixels.
pub const CELL_PX: usize = 8;

/// A dense image encoder: frame → one `C`-vector per cell of the frame's 8-pixel grid.
#[derive(Debug)]
pub struct DenseEmbedder {
    model: Model,
    spec: DenseSpec,
    output: usize,
    input: Vec<f32>,
    channels: usize,
    native: (usize, usize),
}

/// `(C, h, w)` of a dense output, or a shape error.
fn grid_of(layout: DenseLayout, shape: &[i64]) -> Result<(usize, usize, usize), ModelError> {
    let dims = match (layout, shape) {
        (DenseLayout::Nchw, [1, c, h, w]) | (DenseLayout::Nhwc, [1, h, w, c]) => [*c, *h, *w],
        _ => [0; 3],
    };
    if dims.iter().all(|&d| d > 0) {
        Ok((dims[0] as usize, dims[1] as usize, dims[2] as usize))
    } else {
        Err(ModelError::Shape {
            model: "embeddings".into(),
            got: shape.to_vec(),
            expected: match layout {
                DenseLayout::Nchw => "[1, C, h, w] (layout nchw)".into(),
                DenseLayout::Nhwc => "[1, h, w, C] (layout nhwc)".into(),
            },
        })
    }
}

impl DenseEmbedder {
    /// Loads the model named by `spec` and runs it once on a grey frame to learn its
    /// output depth and grid (and to warm it up).
    pub fn open(spec: &DenseSpec, manifest: &Manifest) -> Result<Self, ModelError> {
        let model = Model::from_manifest("embeddings", manifest, &spec.file)?;
        let output = model.output_index(&spec.output)?;
        let [w, h] = spec.input_size;
        let mut e = Self {
            model,
            spec: spec.clone(),
            output,
            input: vec![0.0; 3 * w * h],
            channels: 0,
            native: (0, 0),
        };
        let (mut channels, mut native) = (0, (0, 0));
        run_image(
            &mut e.model,
            output,
            &e.input,
            spec.input_size,
            |shape, _| {
                let (c, gh, gw) = grid_of(spec.layout, shape)?;
                (channels, native) = (c, (gw, gh));
                Ok(())
            },
        )?;
        (e.channels, e.native) = (channels, native);
        Ok(e)
    }

    /// Values per cell.
    pub fn dim(&self) -> usize {
        self.channels
    }

    /// The model's own output grid, `(width, height)`.
    pub fn native_grid(&self) -> (usize, usize) {
        self.native
    }

    /// Embeds an RGB8 frame into `out`: `(width / 8) · (height / 8)` cells, pixel-major,
    /// [`Self::dim`] values each, resampled bilinearly from the model's grid. Values are
    /// the model's, not normalised. NaN/Inf in the output → [`ModelError::NonFinite`]
    /// (the frame should be skipped and counted).
    pub fn embed(
        &mut self,
        rgb: &[u8],
        width: usize,
        height: usize,
        out: &mut [f32],
    ) -> Result<(), ModelError> {
        let (gw, gh) = (width / CELL_PX, height / CELL_PX);
        ModelError::check_len("embedding grid", gw * gh * self.channels, out.len())?;
        let [iw, ih] = self.spec.input_size;
        let (mean, std) = (self.spec.mean, self.spec.std);
        resize_normalize_nchw(rgb, width, height, iw, ih, mean, std, &mut self.input)?;
        let (layout, channels, native) = (self.spec.layout, self.channels, self.native);
        run_image(
            &mut self.model,
            self.output,
            &self.input,
            [iw, ih],
            |shape, data| {
                if grid_of(layout, shape)? != (channels, native.1, native.0) {
                    return Err(ModelError::Shape {
                        model: "embeddings".into(),
                        got: shape.to_vec(),
                        expected: format!(
                            "the {channels}×{}×{} of the first run",
                            native.1, native.0
                        ),
                    });
                }
                resample_channels(data, layout, channels, native.0, native.1, gw, gh, out)
            },
        )
    }
}
