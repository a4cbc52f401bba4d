//! `models.toml`: which ONNX file plays which role, at what input size, with what
//! normalisation and output layout. Paths are relative to the manifest's directory.
//!
//! ```toml
//! [runtime]
//! threads = 2                      # intra-op threads per model (0: ONNX Runtime's choice)
//! # library = "/opt/onnxruntime/lib/libonnxruntime.so.1.31.1"
//!
//! [embeddings]                     # dense encoder, e.g. a RADIO / RADSeg export
//! file = "radio.onnx"
//! input_size = [512, 384]          # width, height the model runs at
//! mean = [0.485, 0.456, 0.406]     # on RGB in [0, 1]
//! std = [0.229, 0.224, 0.225]
//! layout = "nchw"                  # output [1, C, h, w]; "nhwc": [1, h, w, C]
//! output = "features"              # output name; first output when left out
//!
//! [language_adaptor]               # embedding space → text space, [N, C] → [N, D]
//! file = "adaptor.onnx"
//!
//! [text_encoder]                   # inputs input_ids, attention_mask (int64 [B, T])
//! file = "text.onnx"
//! tokenizer = "tokenizer.json"
//! pooling = "graph"                # output already pooled [B, D]; "mean": [B, T, D]
//! max_tokens = 128
//!
//! [depth]
//! file = "depth.onnx"
//! input_size = [518, 392]
//! kind = "metric"                  # metres; "relative" depth; "inverse" (disparity-like)
//!
//! [flow]                           # two frames → [1, 2, h, w] flow in input pixels
//! file = "raft.onnx"
//! input_size = [512, 384]
//! confidence = "confidence"        # optional [1, 1|2, h, w] output in [0, 1]
//!
//! [intrinsics]                     # one frame → the camera
//! file = "geocalib.onnx"
//! input_size = [320, 240]
//! kind = "normalised"              # [fx/W, fy/H, cx/W, cy/H]; "vfov_deg": one value
//! ```

use crate::ModelError;
use crate::depth::DepthKind;
use serde::Deserialize;
use std::path::{Path, PathBuf};

/// `[runtime]`: where ONNX Runtime is and how many threads each model uses.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RuntimeSpec {
    /// The ONNX Runtime library; found automatically when left out.
    pub library: Option<PathBuf>,
    /// Intra-op threads per model; 0 lets ONNX Runtime choose.
    #[serde(default)]
    pub threads: usize,
}

/// Output layout of a dense model.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DenseLayout {
    /// `[1, C, h, w]`.
    #[default]
    Nchw,
    /// `[1, h, w, C]`.
    Nhwc,
}

fn imagenet_mean() -> [f32; 3] {
    [0.485, 0.456, 0.406]
}

fn imagenet_std() -> [f32; 3] {
    [0.229, 0.224, 0.225]
}

/// `[embeddings]`: a dense image encoder; input `[1, 3, H, W]` normalised RGB.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DenseSpec {
    /// ONNX file.
    pub file: PathBuf,
    /// `[width, height]` the model runs at; frames are resized to it.
    pub input_size: [usize; 2],
    /// Per-channel mean subtracted from RGB in `[0, 1]`.
    #[serde(default = "imagenet_mean")]
    pub mean: [f32; 3],
    /// Per-channel standard deviation divided out after the mean.
    #[serde(default = "imagenet_std")]
    pub std: [f32; 3],
    /// Output layout.
    #[serde(default)]
    pub layout: DenseLayout,
    /// Output name; the first output when empty.
    #[serde(default)]
    pub output: String,
}

/// `[language_adaptor]`: projects embeddings into the text encoder's space, `[N, C]` →
/// `[N, D]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AdaptorSpec {
    /// ONNX file.
    pub file: PathBuf,
    /// Output name; the first output when empty.
    #[serde(default)]
    pub output: String,
    /// Rows per run.
    #[serde(default = "default_batch")]
    pub batch: usize,
}

fn default_batch() -> usize {
    4096
}

/// How a text encoder's output becomes one vector per text.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Pooling {
    /// The graph pools: output `[B, D]`.
    #[default]
    Graph,
    /// Output `[B, T, D]` token states, averaged over the attention mask here.
    Mean,
}

/// `[text_encoder]`: a tokenizer (Hugging Face `tokenizer.json`) and an ONNX graph with
/// int64 inputs `input_ids` and `attention_mask` (`[B, T]`). Outputs are L2-normalised.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TextSpec {
    /// ONNX file.
    pub file: PathBuf,
    /// `tokenizer.json`.
    pub tokenizer: PathBuf,
    /// Pooling.
    #[serde(default)]
    pub pooling: Pooling,
    /// Token limit (longer texts are truncated).
    #[serde(default = "default_tokens")]
    pub max_tokens: usize,
    /// Output name; the first output when empty.
    #[serde(default)]
    pub output: String,
}

fn default_tokens() -> usize {
    128
}

/// `[depth]`: monocular depth, input `[1, 3, H, W]`, output `[1, 1, H', W']` or
/// `[1, H', W']`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DepthSpec {
    /// ONNX file.
    pub file: PathBuf,
    /// `[width, height]` the model runs at.
    pub input_size: [usize; 2],
    /// Per-channel mean on RGB in `[0, 1]`.
    #[serde(default = "imagenet_mean")]
    pub mean: [f32; 3],
    /// Per-channel standard deviation.
    #[serde(default = "imagenet_std")]
    pub std: [f32; 3],
    /// What the output means.
    pub kind: DepthKind,
    /// Output name; the first output when empty.
    #[serde(default)]
    pub output: String,
}

/// `[flow]`: a learned flow network; inputs two `[1, 3, H, W]` frames (inputs named
/// `image0`/`image1`, or the first two inputs), output `[1, 2, H', W']`: forward flow in
/// pixels of the model input (x, y); optional `confidence` output `[1, 1 or 2, H', W']`
/// in `[0, 1]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct FlowSpec {
    /// ONNX file.
    pub file: PathBuf,
    /// `[width, height]` the model runs at.
    pub input_size: [usize; 2],
    /// Per-channel mean on RGB in `[0, 1]`.
    #[serde(default = "imagenet_mean")]
    pub mean: [f32; 3],
    /// Per-channel standard deviation.
    #[serde(default = "imagenet_std")]
    pub std: [f32; 3],
    /// Flow output name; the first output when empty.
    #[serde(default)]
    pub output: String,
    /// Confidence output name, if the model has one.
    #[serde(default)]
    pub confidence: String,
}

/// What an intrinsics model's output means.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum IntrinsicsKind {
    /// `[fx/W, fy/H, cx/W, cy/H]` of the model input.
    Normalised,
    /// One value: the vertical field of view, degrees (square pixels, centred).
    VfovDeg,
}

/// `[intrinsics]`: a single-image camera estimator (GeoCalib-style), input
/// `[1, 3, H, W]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct IntrinsicsSpec {
    /// ONNX file.
    pub file: PathBuf,
    /// `[width, height]` the model runs at.
    pub input_size: [usize; 2],
    /// Per-channel mean on RGB in `[0, 1]`.
    #[serde(default = "imagenet_mean")]
    pub mean: [f32; 3],
    /// Per-channel standard deviation.
    #[serde(default = "imagenet_std")]
    pub std: [f32; 3],
    /// What the output means.
    pub kind: IntrinsicsKind,
    /// Output name; the first output when empty.
    #[serde(default)]
    pub output: String,
}

/// The whole manifest. Every role is optional.
#[derive(Debug, Clone, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Manifest {
    /// ONNX Runtime settings.
    #[serde(default)]
    pub runtime: RuntimeSpec,
    /// Dense embeddings.
    pub embeddings: Option<DenseSpec>,
    /// Language adaptor.
    pub language_adaptor: Option<AdaptorSpec>,
    /// Text encoder.
    pub text_encoder: Option<TextSpec>,
    /// Monocular depth.
    pub depth: Option<DepthSpec>,
    /// Learned flow.
    pub flow: Option<FlowSpec>,
    /// Intrinsics estimator.
    pub intrinsics: Option<IntrinsicsSpec>,
    /// Directory relative paths are resolved against.
    #[serde(skip)]
    pub dir: PathBuf,
}

impl Manifest {
    /// Reads `path`.
    pub fn load(path: &Path) -> Result<Self, ModelError> {
        let text = std::fs::read_to_string(path).map_err(|e| ModelError::Manifest {
            path: path.to_path_buf(),
            detail: e.to_string(),
        })?;
        let dir = path.parent().unwrap_or(Path::new(".")).to_path_buf();
        Self::parse(&text, &dir).map_err(|detail| ModelError::Manifest {
            path: path.to_path_buf(),
            detail,
        })
    }

    /// Parses manifest text whose relative paths are relative to `dir`.
    pub fn parse(text: &str, dir: &Path) -> Result<Self, String> {
        let mut m: Self = toml::from_str(text).map_err(|e| e.to_string())?;
        m.dir = dir.to_path_buf();
        m.validate()?;
        Ok(m)
    }

    fn validate(&self) -> Result<(), String> {
        let sizes = [
            self.embeddings
                .as_ref()
                .map(|e| ("embeddings", e.input_size, e.std)),
            self.depth.as_ref().map(|d| ("depth", d.input_size, d.std)),
        ];
        for (role, [w, h], std) in sizes.into_iter().flatten() {
            if w == 0 || h == 0 {
                return Err(format!(
                    "[{role}] input_size must be positive, got [{w}, {h}]"
                ));
            }
            if std.iter().any(|s| !(s.is_finite() && *s > 0.0)) {
                return Err(format!("[{role}] std must be positive, got {std:?}"));
            }
        }
        if let Some(t) = &self.text_encoder
            && t.max_tokens < 3
        {
            return Err(format!(
                "[text_encoder] max_tokens {} is too small",
                t.max_tokens
            ));
        }
        if self.language_adaptor.as_ref().is_some_and(|a| a.batch == 0) {
            return Err("[language_adaptor] batch must be positive".to_string());
        }
        Ok(())
    }

    /// `rel` resolved against the manifest's directory.
    pub fn resolve(&self, rel: &Path) -> PathBuf {
        if rel.is_absolute() {
            rel.to_path_buf()
        } else {
            self.dir.join(rel)
        }
    }

    /// The built-in manifest: the real MiniLM text encoder that `scripts/setup.sh` builds
    /// under `.models/minilm` when it is there, nothing else.
    pub fn builtin() -> Self {
        let mut m = Self::default();
        if let Some(dir) = crate::runtime::find_upwards(".models/minilm/text_encoder.onnx")
            .and_then(|p| p.parent().map(Path::to_path_buf))
        {
            m.text_encoder = Some(TextSpec {
                file: "text_encoder.onnx".into(),
                tokenizer: "tokenizer.json".into(),
                pooling: Pooling::Graph,
                max_tokens: default_tokens(),
                output: "embedding".into(),
            });
            m.dir = dir;
        }
        m
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn parses_every_role_and_resolves_paths() {
        let text = r#"
            [runtime]
            threads = 2
            [embeddings]
            file = "radio.onnx"
            input_size = [512, 384]
            layout = "nhwc"
            [language_adaptor]
            file = "adaptor.onnx"
            [text_encoder]
            file = "text.onnx"
            tokenizer = "tokenizer.json"
            pooling = "mean"
            [depth]
            file = "/abs/depth.onnx"
            input_size = [518, 392]
            kind = "inverse"
            [flow]
            file = "raft.onnx"
            input_size = [512, 384]
            [intrinsics]
            file = "calib.onnx"
            input_size = [320, 240]
            kind = "vfov_deg"
        "#;
        let m = Manifest::parse(text, Path::new("/models")).unwrap();
        assert_eq!(m.runtime.threads, 2);
        let e = m.embeddings.as_ref().unwrap();
        assert_eq!(e.layout, DenseLayout::Nhwc);
        assert_eq!(e.mean, imagenet_mean());
        assert_eq!(m.resolve(&e.file), Path::new("/models/radio.onnx"));
        assert_eq!(m.text_encoder.as_ref().unwrap().pooling, Pooling::Mean);
        assert_eq!(m.text_encoder.as_ref().unwrap().max_tokens, 128);
        let d = m.depth.as_ref().unwrap();
        assert_eq!(d.kind, DepthKind::Inverse);
        assert_eq!(m.resolve(&d.file), Path::new("/abs/depth.onnx"));
        assert_eq!(m.flow.as_ref().unwrap().input_size, [512, 384]);
        assert_eq!(m.intrinsics.as_ref().unwrap().kind, IntrinsicsKind::VfovDeg);
    }

    #[test]
    fn rejects_unknown_keys_and_bad_values() {
        let dir = Path::new(".");
        assert!(Manifest::parse("[embeddings]\nfile = \"a\"\ninput_size = [0, 4]\n", dir).is_err());
        assert!(Manifest::parse("[depth]\nfile = \"a\"\ninput_size = [4, 4]\n", dir).is_err());
        let typo = Manifest::parse("[text_encoder]\nfile = \"a\"\ntokeniser = \"t\"\n", dir);
        assert!(typo.unwrap_err().contains("tokeniser"));
        let std = "[embeddings]\nfile = \"a\"\ninput_size = [8, 8]\nstd = [1.0, 0.0, 1.0]\n";
        assert!(Manifest::parse(std, dir).is_err());
        assert!(Manifest::parse("", dir).is_ok());
    }
}
