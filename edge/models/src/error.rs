use std::path::PathBuf;

/// Everything that can go wrong loading or running a model.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// The ONNX Runtime shared library was not found or could not be loaded.
    #[error(
        "ONNX Runtime unavailable: {detail} (install it with `bash scripts/setup.sh --deps`, or set ORT_DYLIB_PATH to libonnxruntime.so.1.31.1)"
    )]
    RuntimeMissing {
        /// What was searched or what failed.
        detail: String,
    },
    /// A model, tokenizer or manifest file is missing.
    #[error("{path}: not found (the built-in models are made by `bash scripts/setup.sh --deps`)")]
    MissingFile {
        /// The file.
        path: PathBuf,
    },
    /// The manifest does not parse or is inconsistent.
    #[error("models manifest {path}: {detail}")]
    Manifest {
        /// The manifest file.
        path: PathBuf,
        /// What is wrong.
        detail: String,
    },
    /// ONNX Runtime refused to load or run a model.
    #[error("model {model}: {detail}")]
    Runtime {
        /// The model's role or file.
        model: String,
        /// ONNX Runtime's message.
        detail: String,
    },
    /// The model's output has a shape other than the manifest promises.
    #[error("model {model}: output shape {got:?}, expected {expected}")]
    Shape {
        /// The model's role.
        model: String,
        /// The shape returned.
        got: Vec<i64>,
        /// What was expected, in words.
        expected: String,
    },
    /// The model's output holds NaN or infinite values: the frame should be skipped.
    #[error("model {model}: {count} of {total} output values are NaN or infinite")]
    NonFinite {
        /// The model's role.
        model: String,
        /// How many values are not finite.
        count: usize,
        /// Output size.
        total: usize,
    },
    /// A caller buffer or input has the wrong size.
    #[error("{what}: {got} values, expected {expected}")]
    Buffer {
        /// Which buffer.
        what: &'static str,
        /// Values required.
        expected: usize,
        /// Values given.
        got: usize,
    },
    /// The tokenizer failed.
    #[error("tokenizer: {0}")]
    Tokenizer(String),
}

impl ModelError {
    pub(crate) fn runtime(model: &str, e: impl std::fmt::Display) -> Self {
        Self::Runtime {
            model: model.to_string(),
            detail: e.to_string(),
        }
    }

    pub(crate) fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), Self> {
        if expected == got {
            Ok(())
        } else {
            Err(Self::Buffer {
                what,
                expected,
                got,
            })
        }
    }
}

/// Fails with [`ModelError::NonFinite`] when `values` hold NaN or infinities.
pub(crate) fn check_finite(model: &str, values: &[f32]) -> Result<(), ModelError> {
    let count = values.iter().filter(|v| !v.is_finite()).count();
    if count == 0 {
        Ok(())
    } else {
        Err(ModelError::NonFinite {
            model: model.to_string(),
            count,
            total: values.len(),
        })
    }
}
