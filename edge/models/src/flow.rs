use crate::image::{resample_channels, resize_normalize_nchw};
use crate::session::Model;
use crate::{DenseLayout, FlowSpec, Manifest, ModelError};
use ort::value::TensorRef;

/// A learned flow network, giving the SLAM grid's correspondences: for every 8-pixel
/// cell of the first frame, where its centre lands in the second frame (grid pixels)
/// and a per-axis confidence.
#[derive(Debug)]
pub struct FlowModel {
    model: Model,
    spec: FlowSpec,
    output: usize,
    confidence: Option<usize>,
    inputs: [Vec<f32>; 2],
    flow: Vec<f32>,
    weight: Vec<f32>,
}

fn flow_grid(shape: &[i64], channels: &[i64]) -> Result<(usize, usize, usize), ModelError> {
    match shape {
        [1, c, h, w] if channels.contains(c) && *h > 0 && *w > 0 => {
            Ok((*c as usize, *h as usize, *w as usize))
        }
        _ => Err(ModelError::Shape {
            model: "flow".into(),
            got: shape.to_vec(),
            expected: format!("[1, {channels:?}, h, w]"),
        }),
    }
}

impl FlowModel {
    /// Loads the model; it must take two image inputs. One warm-up run checks the
    /// output shapes.
    pub fn open(spec: &FlowSpec, manifest: &Manifest) -> Result<Self, ModelError> {
        let model = Model::from_manifest("flow", manifest, &spec.file)?;
        if model.inputs.len() != 2 {
            return Err(ModelError::runtime(
                "flow",
                format!(
                    "expected two image inputs, the model has {:?}",
                    model.inputs
                ),
            ));
        }
        let output = model.output_index(&spec.output)?;
        let confidence = if spec.confidence.is_empty() {
            None
        } else {
            Some(model.output_index(&spec.confidence)?)
        };
        let [w, h] = spec.input_size;
        let mut f = Self {
            model,
            spec: spec.clone(),
            output,
            confidence,
            inputs: [vec![0.0; 3 * w * h], vec![0.0; 3 * w * h]],
            flow: Vec::new(),
            weight: Vec::new(),
        };
        f.run(1, 1)?;
        Ok(f)
    }

    /// Runs on the prepared inputs and resamples flow (and confidence) to `gw × gh`.
    fn run(&mut self, gw: usize, gh: usize) -> Result<(), ModelError> {
        let [iw, ih] = self.spec.input_size;
        let role = self.model.role;
        let err = |e: ort::Error| ModelError::runtime(role, e);
        let a =
            TensorRef::from_array_view(([1usize, 3, ih, iw], &self.inputs[0][..])).map_err(err)?;
        let b =
            TensorRef::from_array_view(([1usize, 3, ih, iw], &self.inputs[1][..])).map_err(err)?;
        let outputs = self.model.session.run(ort::inputs![a, b]).map_err(err)?;
        let (shape, data) = outputs[self.output]
            .try_extract_tensor::<f32>()
            .map_err(err)?;
        crate::error::check_finite(role, data)?;
        let (_, fh, fw) = flow_grid(shape, &[2])?;
        self.flow.resize(gw * gh * 2, 0.0);
        resample_channels(data, DenseLayout::Nchw, 2, fw, fh, gw, gh, &mut self.flow)?;
        self.weight.clear();
        if let Some(c) = self.confidence {
            let (shape, data) = outputs[c].try_extract_tensor::<f32>().map_err(err)?;
            crate::error::check_finite(role, data)?;
            let (channels, ch, cw) = flow_grid(shape, &[1, 2])?;
            let mut w = vec![0.0; gw * gh * channels];
            resample_channels(data, DenseLayout::Nchw, channels, cw, ch, gw, gh, &mut w)?;
            self.weight = (0..gw * gh)
                .flat_map(|u| {
                    let (a, b) = (w[u * channels], w[u * channels + channels - 1]);
                    [a.clamp(0.0, 1.0), b.clamp(0.0, 1.0)]
                })
                .collect();
        }
        Ok(())
    }

    /// Flow from `rgb0` to `rgb1` (RGB8, `width × height`): for every cell `(x, y)` of
    /// the 8-pixel grid, `target` gets where it lands in grid pixels and `weight` the
    /// per-axis confidence (1 without a confidence output).
    #[allow(clippy::too_many_arguments)]
    pub fn flow(
        &mut self,
        rgb0: &[u8],
        rgb1: &[u8],
        width: usize,
        height: usize,
        target: &mut [[f32; 2]],
        weight: &mut [[f32; 2]],
    ) -> Result<(), ModelError> {
        let (gw, gh) = (width / 8, height / 8);
        ModelError::check_len("flow targets", gw * gh, target.len())?;
        ModelError::check_len("flow weights", gw * gh, weight.len())?;
        let [iw, ih] = self.spec.input_size;
        let (mean, std) = (self.spec.mean, self.spec.std);
        for (rgb, input) in [rgb0, rgb1].into_iter().zip(self.inputs.iter_mut()) {
            resize_normalize_nchw(rgb, width, height, iw, ih, mean, std, input)?;
        }
        self.run(gw, gh)?;
        // Model-input pixels → frame pixels → grid pixels.
        let (sx, sy) = (
            width as f32 / iw as f32 / 8.0,
            height as f32 / ih as f32 / 8.0,
        );
        for (u, (t, w)) in target.iter_mut().zip(weight.iter_mut()).enumerate() {
            let (x, y) = ((u % gw) as f32, (u / gw) as f32);
            *t = [x + self.flow[2 * u] * sx, y + self.flow[2 * u + 1] * sy];
            *w = if self.weight.is_empty() {
                [1.0, 1.0]
            } else {
                [self.weight[2 * u], self.weight[2 * u + 1]]
            };
        }
        Ok(())
    }
}
