//! Model adapters through ONNX Runtime: dense embeddings, language adaptor, text encoder
//! and monocular depth, described by a `models.toml` manifest ([`Manifest`]). Roles left
//! out of the manifest fall back to the built-in defaults (classical flow, the hand-made
//! descriptor, no depth prior), and [`Models::open`] says so once.
//!
//! ONNX Runtime is loaded at run time (`ort` with `load-dynamic`) from the library that
//! `scripts/setup.sh` installs (the `onnxruntime` 1.31.1 wheel, in `.data/py`), or from
//! `ORT_DYLIB_PATH`, or from the manifest's `[runtime] library`; see [`runtime`].
//!
//! Every adapter writes into caller-provided buffers and checks what the model returns
//! (shape, NaN/Inf): a bad output is a [`ModelError`], never a panic, so the caller can
//! skip the frame and count it.

mod adaptor;
mod dense;
mod depth;
mod error;
mod flow;
mod image;
mod intrinsics;
mod manifest;
mod models;
pub mod runtime;
mod session;
mod text;

pub use adaptor::LanguageAdaptor;
pub use dense::DenseEmbedder;
pub use depth::{DepthKind, DepthModel};
pub use error::ModelError;
pub use flow::FlowModel;
pub use image::{resample_channels, resize_normalize_nchw};
pub use intrinsics::IntrinsicsModel;
pub use manifest::{
    AdaptorSpec, DenseLayout, DenseSpec, DepthSpec, FlowSpec, IntrinsicsKind, IntrinsicsSpec,
    Manifest, Pooling, RuntimeSpec, TextSpec,
};
pub use models::Models;
pub use text::TextEncoder;
