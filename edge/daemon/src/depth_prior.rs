//! Where keyframe depth priors come from: the manifest's depth model, the SIMULATED
//! oracle depth (for `sim:` inputs: the simulator's own depth of the frame, metric), or
//! nothing (the default).

use crate::simulated::OracleDepth;
use anyhow::{Result, bail};
use rvipe_models::{DepthKind, DepthModel};
use rvipe_slam::tracker::DepthPriorKind;

/// What the user asked for.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum DepthChoice {
    /// No depth prior.
    #[default]
    None,
    /// SIMULATED oracle depth (simulated input only).
    Oracle,
    /// The manifest's depth model.
    Model,
}

impl std::str::FromStr for DepthChoice {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "none" => Self::None,
            "oracle" => Self::Oracle,
            "model" => Self::Model,
            _ => bail!("unknown depth prior '{s}' (none, oracle, model)"),
        })
    }
}

/// Label of the oracle depth (kept in reports).
pub const ORACLE_DEPTH_LABEL: &str = "SIMULATED oracle depth (metric)";

/// A source of keyframe depth priors.
#[derive(Debug)]
pub enum DepthSource {
    /// None.
    None,
    /// The simulator re-rendering frame `index`.
    Oracle(Box<OracleDepth>),
    /// An ONNX depth model.
    Model(Box<DepthModel>),
}

impl DepthSource {
    /// Resolves `choice` for `input` at `width × height`.
    pub fn choose(
        choice: DepthChoice,
        input: &str,
        width: usize,
        height: usize,
        models: &mut rvipe_models::Models,
    ) -> Result<Self> {
        Ok(match choice {
            DepthChoice::None => Self::None,
            DepthChoice::Oracle => Self::Oracle(Box::new(OracleDepth::new(input, width, height)?)),
            DepthChoice::Model => match models.depth.take() {
                Some(m) => Self::Model(Box::new(m)),
                None => bail!("--depth-prior model needs a manifest with [depth]"),
            },
        })
    }

    /// What these priors are, for reports.
    pub fn label(&self) -> String {
        match self {
            Self::None => "none".into(),
            Self::Oracle(_) => ORACLE_DEPTH_LABEL.into(),
            Self::Model(m) => format!("model ({:?})", m.kind()).to_lowercase(),
        }
    }

    /// Whether there is a prior at all.
    pub fn is_some(&self) -> bool {
        !matches!(self, Self::None)
    }

    /// Whether the priors are in metres (the simulator's oracle, a metric model): BA
    /// then holds the map at metric scale.
    pub fn is_metric(&self) -> bool {
        match self {
            Self::None => false,
            Self::Oracle(_) => true,
            Self::Model(m) => matches!(m.kind(), DepthKind::Metric),
        }
    }

    /// The prior of frame `index` (`rgb`, `width × height`) on the 8-pixel grid.
    pub fn compute(
        &mut self,
        rgb: &[u8],
        width: usize,
        height: usize,
        index: usize,
        out: &mut Vec<f32>,
    ) -> Result<DepthPriorKind, String> {
        match self {
            Self::None => Err("no depth prior".into()),
            Self::Oracle(o) => {
                o.compute(index, out);
                Ok(DepthPriorKind::Metric)
            }
            Self::Model(m) => {
                let (gw, gh) = (width / 8, height / 8);
                out.resize(gw * gh, 0.0);
                m.predict(rgb, width, height, gw, gh, out)
                    .map_err(|e| e.to_string())?;
                Ok(match m.kind() {
                    DepthKind::Metric => DepthPriorKind::Metric,
                    DepthKind::Relative => DepthPriorKind::Relative,
                    DepthKind::Inverse => DepthPriorKind::Inverse,
                })
            }
        }
    }
}
