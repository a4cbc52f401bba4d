//! Model adapters: dense embeddings, language adaptor, text encoder and monocular depth
//! through ONNX Runtime, the `models.toml` manifest, and the built-in defaults that need
//! no weights. Filled by the models issue.
