use crate::session::Model;
use crate::{AdaptorSpec, Manifest, ModelError};
use ort::value::TensorRef;

/// The language adaptor: projects rows of the embedding space (`[N, C]`) into the text
/// encoder's space (`[N, D]`), so text queries can score map features by cosine.
#[derive(Debug)]
pub struct LanguageAdaptor {
    model: Model,
    output: usize,
    batch: usize,
    in_dim: usize,
    out_dim: usize,
}

impl LanguageAdaptor {
    /// Loads the model; its input must be `[N, C]` with a fixed `C`. One warm-up run
    /// learns `D`.
    pub fn open(spec: &AdaptorSpec, manifest: &Manifest) -> Result<Self, ModelError> {
        let model = Model::from_manifest("language_adaptor", manifest, &spec.file)?;
        let output = model.output_index(&spec.output)?;
        let shape = model
            .session
            .inputs()
            .first()
            .and_then(|i| i.dtype().tensor_shape().map(|s| s.to_vec()))
            .unwrap_or_default();
        let in_dim = match shape.as_slice() {
            [_, c] if *c > 0 => *c as usize,
            _ => {
                return Err(ModelError::Shape {
                    model: "language_adaptor".into(),
                    got: shape,
                    expected: "input [N, C] with a fixed C".into(),
                });
            }
        };
        let mut a = Self {
            model,
            output,
            batch: spec.batch,
            in_dim,
            out_dim: 0,
        };
        a.out_dim = a.run(&vec![0.0; in_dim], 1, None)?;
        Ok(a)
    }

    /// Input dimension `C`.
    pub fn in_dim(&self) -> usize {
        self.in_dim
    }

    /// Output dimension `D`.
    pub fn out_dim(&self) -> usize {
        self.out_dim
    }

    /// Runs one batch of `rows`; writes into `out` when given; returns `D`.
    fn run(
        &mut self,
        rows: &[f32],
        n: usize,
        out: Option<&mut [f32]>,
    ) -> Result<usize, ModelError> {
        let role = self.model.role;
        let tensor = TensorRef::from_array_view(([n, self.in_dim], rows))
            .map_err(|e| ModelError::runtime(role, e))?;
        let outputs = self
            .model
            .session
            .run(ort::inputs![tensor])
            .map_err(|e| ModelError::runtime(role, e))?;
        let (shape, data) = outputs[self.output]
            .try_extract_tensor::<f32>()
            .map_err(|e| ModelError::runtime(role, e))?;
        let d = match &shape[..] {
            [rows, d] if *rows as usize == n && *d > 0 => *d as usize,
            _ => {
                return Err(ModelError::Shape {
                    model: role.into(),
                    got: shape.to_vec(),
                    expected: format!("[{n}, D]"),
                });
            }
        };
        crate::error::check_finite(role, data)?;
        if let Some(out) = out {
            ModelError::check_len("adaptor output", n * d, out.len())?;
            out.copy_from_slice(data);
        }
        Ok(d)
    }

    /// Projects `features` (`rows × C`, row-major) into `out` (`rows × D`).
    pub fn project(&mut self, features: &[f32], out: &mut [f32]) -> Result<(), ModelError> {
        let rows = features.len() / self.in_dim.max(1);
        ModelError::check_len("adaptor input", rows * self.in_dim, features.len())?;
        ModelError::check_len("adaptor output", rows * self.out_dim, out.len())?;
        let (c, d, batch) = (self.in_dim, self.out_dim, self.batch);
        for (chunk, dst) in features.chunks(batch * c).zip(out.chunks_mut(batch * d)) {
            self.run(chunk, chunk.len() / c, Some(dst))?;
        }
        Ok(())
    }
}
