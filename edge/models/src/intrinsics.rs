use crate::image::resize_normalize_nchw;
use crate::session::{Model, run_image};
use crate::{IntrinsicsKind, IntrinsicsSpec, Manifest, ModelError};

/// A single-image camera estimator: seeds the focal length (and principal point) that
/// BA then refines.
#[derive(Debug)]
pub struct IntrinsicsModel {
    model: Model,
    spec: IntrinsicsSpec,
    output: usize,
    input: Vec<f32>,
}

impl IntrinsicsModel {
    /// Loads the model and runs it once (warm-up, shape check).
    pub fn open(spec: &IntrinsicsSpec, manifest: &Manifest) -> Result<Self, ModelError> {
        let model = Model::from_manifest("intrinsics", manifest, &spec.file)?;
        let output = model.output_index(&spec.output)?;
        let [w, h] = spec.input_size;
        let mut m = Self {
            model,
            spec: spec.clone(),
            output,
            input: vec![0.0; 3 * w * h],
        };
        let grey = vec![128u8; w * h * 3];
        m.estimate(&grey, w, h)?;
        Ok(m)
    }

    /// `[fx, fy, cx, cy]` of an RGB8 frame of `width × height`, in its pixels.
    pub fn estimate(
        &mut self,
        rgb: &[u8],
        width: usize,
        height: usize,
    ) -> Result<[f64; 4], ModelError> {
        let [iw, ih] = self.spec.input_size;
        let (mean, std) = (self.spec.mean, self.spec.std);
        resize_normalize_nchw(rgb, width, height, iw, ih, mean, std, &mut self.input)?;
        let kind = self.spec.kind;
        let mut out = [0.0; 4];
        run_image(
            &mut self.model,
            self.output,
            &self.input,
            [iw, ih],
            |shape, data| {
                let (w, h) = (width as f64, height as f64);
                out = match (kind, data.len()) {
                    (IntrinsicsKind::Normalised, 4) => [
                        data[0] as f64 * w,
                        data[1] as f64 * h,
                        data[2] as f64 * w,
                        data[3] as f64 * h,
                    ],
                    (IntrinsicsKind::VfovDeg, 1) => {
                        let f = 0.5 * h / (0.5 * (data[0] as f64).to_radians()).tan();
                        [f, f, 0.5 * (w - 1.0), 0.5 * (h - 1.0)]
                    }
                    _ => {
                        return Err(ModelError::Shape {
                            model: "intrinsics".into(),
                            got: shape.to_vec(),
                            expected: match kind {
                                IntrinsicsKind::Normalised => "4 values".into(),
                                IntrinsicsKind::VfovDeg => "1 value".into(),
                            },
                        });
                    }
                };
                Ok(())
            },
        )?;
        if out.iter().all(|v| v.is_finite()) && out[0] > 0.0 && out[1] > 0.0 {
            Ok(out)
        } else {
            Err(ModelError::Shape {
                model: "intrinsics".into(),
                got: vec![],
                expected: format!("positive focal lengths, got {out:?}"),
            })
        }
    }
}
