use crate::session::Model;
use crate::{Manifest, ModelError, Pooling, TextSpec};
use ort::value::TensorRef;
use tokenizers::{Tokenizer, TruncationParams};

/// A text encoder: tokenizer + ONNX graph → one L2-normalised vector per text.
///
/// Texts of one call are padded to the longest and pooled with the attention mask (an
/// encoder whose tokenizer pads to a fixed length would otherwise average over the pads).
#[derive(Debug)]
pub struct TextEncoder {
    model: Model,
    tokenizer: Tokenizer,
    pooling: Pooling,
    output: usize,
    dim: usize,
    token_types: bool,
    ids: Vec<i64>,
    mask: Vec<i64>,
}

impl TextEncoder {
    /// Loads the tokenizer and the model, and encodes one word to learn the dimension.
    pub fn open(spec: &TextSpec, manifest: &Manifest) -> Result<Self, ModelError> {
        let tok_path = manifest.resolve(&spec.tokenizer);
        if !tok_path.is_file() {
            return Err(ModelError::MissingFile { path: tok_path });
        }
        let mut tokenizer = Tokenizer::from_file(&tok_path)
            .map_err(|e| ModelError::Tokenizer(format!("{}: {e}", tok_path.display())))?;
        tokenizer.with_padding(None);
        tokenizer
            .with_truncation(Some(TruncationParams {
                max_length: spec.max_tokens,
                ..TruncationParams::default()
            }))
            .map_err(|e| ModelError::Tokenizer(e.to_string()))?;
        let model = Model::from_manifest("text_encoder", manifest, &spec.file)?;
        let output = model.output_index(&spec.output)?;
        for name in ["input_ids", "attention_mask"] {
            if !model.inputs.iter().any(|i| i == name) {
                return Err(ModelError::runtime(
                    "text_encoder",
                    format!("no input named {name} (inputs: {:?})", model.inputs),
                ));
            }
        }
        let token_types = model.inputs.iter().any(|i| i == "token_type_ids");
        let mut t = Self {
            model,
            tokenizer,
            pooling: spec.pooling,
            output,
            dim: 0,
            token_types,
            ids: Vec::new(),
            mask: Vec::new(),
        };
        t.dim = t.run(&["object"], None)?;
        Ok(t)
    }

    /// The built-in text encoder: the real all-MiniLM-L6-v2 (384-d) that
    /// `scripts/setup.sh` exports to `.models/minilm`.
    pub fn minilm() -> Result<Self, ModelError> {
        let manifest = Manifest::builtin();
        match &manifest.text_encoder {
            Some(spec) => Self::open(spec, &manifest),
            None => Err(ModelError::MissingFile {
                path: ".models/minilm/text_encoder.onnx".into(),
            }),
        }
    }

    /// Output dimension.
    pub fn dim(&self) -> usize {
        self.dim
    }

    /// Token ids of `text` as the encoder sees them (special tokens included).
    pub fn token_ids(&self, text: &str) -> Result<Vec<u32>, ModelError> {
        let enc = self
            .tokenizer
            .encode(text, true)
            .map_err(|e| ModelError::Tokenizer(e.to_string()))?;
        Ok(enc.get_ids().to_vec())
    }

    /// Encodes `texts` into `out` (`texts.len() × dim`, each row unit length).
    pub fn encode(&mut self, texts: &[&str], out: &mut [f32]) -> Result<(), ModelError> {
        ModelError::check_len("text embeddings", texts.len() * self.dim, out.len())?;
        if texts.is_empty() {
            return Ok(());
        }
        self.run(texts, Some(out)).map(|_| ())
    }

    fn run(&mut self, texts: &[&str], out: Option<&mut [f32]>) -> Result<usize, ModelError> {
        let role = self.model.role;
        let encodings = texts
            .iter()
            .map(|t| self.tokenizer.encode(*t, true))
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| ModelError::Tokenizer(e.to_string()))?;
        let (b, t) = (
            texts.len(),
            encodings.iter().map(|e| e.len()).max().unwrap_or(0).max(1),
        );
        self.ids.clear();
        self.mask.clear();
        for e in &encodings {
            self.ids.extend(e.get_ids().iter().map(|&i| i as i64));
            self.mask
                .extend(e.get_attention_mask().iter().map(|&m| m as i64));
            self.ids.resize(self.ids.len() + t - e.len(), 0);
            self.mask.resize(self.mask.len() + t - e.len(), 0);
        }
        let err = |e: ort::Error| ModelError::runtime(role, e);
        let ids = TensorRef::from_array_view(([b, t], &self.ids[..])).map_err(err)?;
        let mask = TensorRef::from_array_view(([b, t], &self.mask[..])).map_err(err)?;
        let zeros = vec![0i64; if self.token_types { b * t } else { 0 }];
        let outputs = if self.token_types {
            let types = TensorRef::from_array_view(([b, t], &zeros[..])).map_err(err)?;
            self.model.session.run(ort::inputs![
                "input_ids" => ids,
                "attention_mask" => mask,
                "token_type_ids" => types,
            ])
        } else {
            self.model
                .session
                .run(ort::inputs!["input_ids" => ids, "attention_mask" => mask])
        }
        .map_err(err)?;
        let (shape, data) = outputs[self.output]
            .try_extract_tensor::<f32>()
            .map_err(err)?;
        crate::error::check_finite(role, data)?;
        let d = match (self.pooling, &shape[..]) {
            (Pooling::Graph, [rows, d]) if *rows as usize == b && *d > 0 => *d as usize,
            (Pooling::Mean, [rows, tt, d])
                if *rows as usize == b && *tt as usize == t && *d > 0 =>
            {
                *d as usize
            }
            _ => {
                return Err(ModelError::Shape {
                    model: role.into(),
                    got: shape.to_vec(),
                    expected: match self.pooling {
                        Pooling::Graph => format!("[{b}, D] (pooling = \"graph\")"),
                        Pooling::Mean => format!("[{b}, {t}, D] (pooling = \"mean\")"),
                    },
                });
            }
        };
        if self.dim != 0 && d != self.dim {
            return Err(ModelError::Shape {
                model: role.into(),
                got: shape.to_vec(),
                expected: format!("dimension {}", self.dim),
            });
        }
        let Some(out) = out else { return Ok(d) };
        for (row, dst) in out.chunks_mut(d).enumerate() {
            match self.pooling {
                Pooling::Graph => dst.copy_from_slice(&data[row * d..][..d]),
                Pooling::Mean => {
                    dst.fill(0.0);
                    let mut count = 0.0f32;
                    for k in 0..t {
                        if self.mask[row * t + k] != 0 {
                            let token = &data[(row * t + k) * d..][..d];
                            dst.iter_mut().zip(token).for_each(|(a, v)| *a += v);
                            count += 1.0;
                        }
                    }
                    dst.iter_mut().for_each(|a| *a /= count.max(1e-9));
                }
            }
            let norm = dst.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
            dst.iter_mut().for_each(|v| *v /= norm);
        }
        Ok(d)
    }
}
