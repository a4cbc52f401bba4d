use crate::{ModelError, runtime};
use ort::session::Session;
use std::path::Path;

/// One ONNX session with the names of its inputs and outputs.
pub(crate) struct Model {
    pub(crate) role: &'static str,
    pub(crate) session: Session,
    pub(crate) inputs: Vec<String>,
    pub(crate) outputs: Vec<String>,
}

impl std::fmt::Debug for Model {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Model")
            .field("role", &self.role)
            .field("inputs", &self.inputs)
            .field("outputs", &self.outputs)
            .finish()
    }
}

impl Model {
    /// Loads `path` for `role` with `threads` intra-op threads (0: ONNX Runtime's choice).
    pub(crate) fn open(
        role: &'static str,
        path: &Path,
        threads: usize,
        library: Option<&Path>,
    ) -> Result<Self, ModelError> {
        if !path.is_file() {
            return Err(ModelError::MissingFile {
                path: path.to_path_buf(),
            });
        }
        let env = runtime::environment(library)?;
        let err = |e: ort::Error<_>| ModelError::runtime(role, e);
        let mut builder = Session::builder(env).map_err(|e| ModelError::runtime(role, e))?;
        if threads > 0 {
            builder = builder.with_intra_threads(threads).map_err(err)?;
        }
        let session = builder
            .commit_from_file(path)
            .map_err(|e| ModelError::runtime(role, format!("{}: {e}", path.display())))?;
        let inputs = session
            .inputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        let outputs = session
            .outputs()
            .iter()
            .map(|o| o.name().to_string())
            .collect();
        Ok(Self {
            role,
            session,
            inputs,
            outputs,
        })
    }

    /// Loads `file` (relative to the manifest) for `role` with the manifest's runtime
    /// settings.
    pub(crate) fn from_manifest(
        role: &'static str,
        manifest: &crate::Manifest,
        file: &Path,
    ) -> Result<Self, ModelError> {
        Self::open(
            role,
            &manifest.resolve(file),
            manifest.runtime.threads,
            manifest.runtime.library.as_deref(),
        )
    }

    /// The output called `name`, or the first one when `name` is empty.
    pub(crate) fn output_index(&self, name: &str) -> Result<usize, ModelError> {
        if name.is_empty() {
            return if self.outputs.is_empty() {
                Err(ModelError::runtime(self.role, "the model has no outputs"))
            } else {
                Ok(0)
            };
        }
        self.outputs.iter().position(|o| o == name).ok_or_else(|| {
            ModelError::runtime(
                self.role,
                format!("no output named {name:?} (outputs: {:?})", self.outputs),
            )
        })
    }
}

/// Runs a one-input image model on a `[1, 3, height, width]` tensor and hands output
/// `output`'s shape and values (checked finite) to `take`.
pub(crate) fn run_image(
    model: &mut Model,
    output: usize,
    input: &[f32],
    [width, height]: [usize; 2],
    take: impl FnOnce(&[i64], &[f32]) -> Result<(), ModelError>,
) -> Result<(), ModelError> {
    let role = model.role;
    let tensor = ort::value::TensorRef::from_array_view(([1usize, 3, height, width], input))
        .map_err(|e| ModelError::runtime(role, e))?;
    let outputs = model
        .session
        .run(ort::inputs![tensor])
        .map_err(|e| ModelError::runtime(role, e))?;
    let (shape, data) = outputs[output]
        .try_extract_tensor::<f32>()
        .map_err(|e| ModelError::runtime(role, e))?;
    crate::error::check_finite(role, data)?;
    take(shape, data)
}
