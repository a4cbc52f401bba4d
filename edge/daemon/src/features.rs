//! Where keyframe features come from: a dense ONNX model named by the manifest, the
//! SIMULATED oracle (for `sim:` inputs: the real MiniLM embeddings of the class names,
//! plus surface variation, noise and blur), the built-in descriptor (not
//! language-aligned), or nothing.

use crate::simulated::OracleFeatures;
use anyhow::{Context, Result, bail};
use rvipe_models::DenseEmbedder;
use rvipe_slam::descriptor::{DESCRIPTOR_DIM, Describer};
use rvipe_slam::flow::GrayPyramid;

/// What the user asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FeatureChoice {
    /// The manifest's model if any; the oracle for simulated input when MiniLM is
    /// installed; the built-in descriptor otherwise.
    Auto,
    /// SIMULATED oracle embeddings (simulated input only).
    Oracle,
    /// The built-in descriptor.
    Descriptor,
    /// The manifest's dense model.
    Model,
    /// None: no map features (geometry and colour only).
    None,
}

impl std::str::FromStr for FeatureChoice {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "auto" => Self::Auto,
            "oracle" => Self::Oracle,
            "descriptor" => Self::Descriptor,
            "model" => Self::Model,
            "none" => Self::None,
            _ => bail!("unknown features '{s}' (auto, oracle, descriptor, model, none)"),
        })
    }
}

/// Label of the oracle's features (kept in maps and reports).
pub const ORACLE_LABEL: &str = "SIMULATED oracle: MiniLM class-name embeddings";
/// Label of the built-in descriptor.
pub const DESCRIPTOR_LABEL: &str = "built-in descriptor (not language-aligned)";

/// A source of per-keyframe features.
#[derive(Debug)]
pub enum FeatureSource {
    /// No features.
    None,
    /// The built-in 40-d descriptor, with the pyramid and buffers it reuses.
    Descriptor(Box<(GrayPyramid, Describer)>),
    /// SIMULATED embeddings of the simulator's own frame `index`.
    Oracle(Box<OracleFeatures>),
    /// An ONNX dense model.
    Model(Box<DenseEmbedder>, String),
}

impl FeatureSource {
    /// The SIMULATED oracle for `config`'s scene, its class vectors from `text`.
    #[cfg(feature = "sim")]
    pub fn oracle(
        config: rvipe_sim::SimConfig,
        text: &mut rvipe_models::TextEncoder,
    ) -> Result<Self> {
        Ok(Self::Oracle(Box::new(OracleFeatures::of(config, text)?)))
    }

    /// Resolves `choice` for `input` (`sim:SCENE[:WxH][:seed=N]`, ...) at `width × height`.
    pub fn choose(
        choice: FeatureChoice,
        input: &str,
        width: usize,
        height: usize,
        models: &mut rvipe_models::Models,
        model_name: Option<String>,
    ) -> Result<Self> {
        let simulated = crate::simulated::sim_config(input, width, height)?.is_some();
        let oracle = |models: &mut rvipe_models::Models| -> Result<Self> {
            let text = models
                .text
                .as_mut()
                .context("oracle features need the text encoder (bash scripts/setup.sh --deps)")?;
            Ok(Self::Oracle(Box::new(OracleFeatures::new(
                input, width, height, text,
            )?)))
        };
        Ok(match choice {
            FeatureChoice::None => Self::None,
            FeatureChoice::Descriptor => Self::Descriptor(Box::default()),
            FeatureChoice::Oracle => oracle(models)?,
            FeatureChoice::Model => match models.embeddings.take() {
                Some(e) => Self::Model(Box::new(e), model_name.unwrap_or_default()),
                None => bail!("--features model needs a manifest with [embeddings]"),
            },
            FeatureChoice::Auto => match models.embeddings.take() {
                Some(e) => Self::Model(Box::new(e), model_name.unwrap_or_default()),
                None if simulated && models.text.is_some() => oracle(models)?,
                None => Self::Descriptor(Box::default()),
            },
        })
    }

    /// What these features are, for maps and reports.
    pub fn label(&self) -> String {
        match self {
            Self::None => "none".into(),
            Self::Descriptor(_) => DESCRIPTOR_LABEL.into(),
            Self::Oracle(_) => ORACLE_LABEL.into(),
            Self::Model(_, name) => format!("model: {name}"),
        }
    }

    /// Values per cell (0 without features).
    pub fn dim(&self) -> usize {
        match self {
            Self::None => 0,
            Self::Descriptor(_) => DESCRIPTOR_DIM,
            Self::Oracle(o) => o.dim(),
            Self::Model(e, _) => e.dim(),
        }
    }

    /// Whether there are features at all.
    pub fn is_some(&self) -> bool {
        !matches!(self, Self::None)
    }

    /// Features of frame `index` (`rgb`, `width × height`) into `out`, pixel-major on
    /// the 8-pixel grid; returns the dimension.
    pub fn compute(
        &mut self,
        rgb: &[u8],
        width: usize,
        height: usize,
        index: usize,
        out: &mut Vec<f32>,
    ) -> Result<usize, String> {
        let cells = (width / 8) * (height / 8);
        match self {
            Self::None => Err("no features".into()),
            Self::Descriptor(parts) => {
                let (pyramid, describer) = &mut **parts;
                pyramid
                    .build(rgb, width, height, 1)
                    .map_err(|e| e.to_string())?;
                out.resize(cells * DESCRIPTOR_DIM, 0.0);
                describer
                    .describe(rgb, &pyramid.levels[0], 8, out)
                    .map_err(|e| e.to_string())?;
                Ok(DESCRIPTOR_DIM)
            }
            Self::Oracle(o) => o.compute(index, out),
            Self::Model(e, _) => {
                out.resize(cells * e.dim(), 0.0);
                e.embed(rgb, width, height, out)
                    .map_err(|e| e.to_string())?;
                Ok(e.dim())
            }
        }
    }
}
