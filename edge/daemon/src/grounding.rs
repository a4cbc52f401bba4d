//! Answering queries over a saved map: text (through the text encoder and, when the
//! manifest has one, the language adaptor) or an example point (its voxel's feature).

use anyhow::{Context, Result, bail};
use rvipe_models::{LanguageAdaptor, Manifest, Models, TextEncoder};
use rvipe_slam::map::VoxelMap;
use rvipe_slam::query::{
    CANONICAL_NEGATIVES, Hit, LanguageField, QueryConfig, Scoring, clusters, score,
};
use std::path::{Path, PathBuf};

/// The map file inside an output folder, or the file itself.
pub fn map_file(path: &Path) -> PathBuf {
    if path.is_dir() {
        path.join("map.bin")
    } else {
        path.to_path_buf()
    }
}

/// A loaded map ready for queries.
#[derive(Debug)]
pub struct Grounder {
    /// The map.
    pub map: VoxelMap,
    /// Voxel features in the query space.
    pub field: LanguageField,
    text: Option<TextEncoder>,
    adaptor: Option<LanguageAdaptor>,
    /// What runs, for logs.
    pub notes: Vec<String>,
}

impl Grounder {
    /// Loads `map` (a folder with `map.bin`, or the file) and the models of `manifest`
    /// (text encoder, language adaptor; the built-in MiniLM when none is named).
    pub fn open(map: &Path, manifest: Option<&Path>) -> Result<Self> {
        let file = map_file(map);
        let map = crate::map_files::load_map(&file)?;
        Self::from_map(map, manifest).with_context(|| file.display().to_string())
    }

    /// A grounder over an in-memory map.
    pub fn from_map(map: VoxelMap, manifest: Option<&Path>) -> Result<Self> {
        let manifest = match manifest {
            Some(p) => Manifest::load(p)?,
            None => Manifest::default(),
        };
        // Only the text side is needed here.
        let mut models = Models::open(&Manifest {
            embeddings: None,
            depth: None,
            flow: None,
            intrinsics: None,
            ..manifest
        })?;
        let mut g = Self {
            map: VoxelMap::default(),
            field: LanguageField::default(),
            text: models.text.take(),
            adaptor: models.adaptor.take(),
            notes: std::mem::take(&mut models.notes),
        };
        g.set_map(map)?;
        Ok(g)
    }

    /// Replaces the map (the models stay): rebuilds the query field and the negatives.
    pub fn set_map(&mut self, map: VoxelMap) -> Result<()> {
        if map.dim() == 0 || map.is_empty() {
            bail!("the map has no features to query");
        }
        let field = match self.adaptor.as_mut() {
            Some(adaptor) => {
                let mut project = |rows: &[f32], out: &mut Vec<f32>| -> Result<usize, String> {
                    let d = adaptor.out_dim();
                    out.resize(rows.len() / adaptor.in_dim().max(1) * d, 0.0);
                    adaptor.project(rows, out).map_err(|e| e.to_string())?;
                    Ok(d)
                };
                LanguageField::build(&map, Some(&mut project))
            }
            None => LanguageField::build(&map, None),
        }
        .map_err(anyhow::Error::msg)?;
        self.notes.retain(|n| !n.starts_with("map: "));
        self.notes.push(format!(
            "map: {} voxels, features: {}, query space {}-d",
            map.len(),
            map.features(),
            field.dim
        ));
        (self.map, self.field) = (map, field);
        if let Some(t) = self.text.as_mut()
            && t.dim() == self.field.dim
        {
            let mut neg = vec![0.0; CANONICAL_NEGATIVES.len() * t.dim()];
            t.encode(&CANONICAL_NEGATIVES, &mut neg)?;
            self.field.set_negatives(&neg).map_err(anyhow::Error::msg)?;
        }
        Ok(())
    }

    /// Whether text queries make sense: language-aligned features of the text
    /// encoder's dimension.
    pub fn text_ready(&self) -> Result<()> {
        if self.map.features() == crate::features::DESCRIPTOR_LABEL {
            bail!(
                "the map's features are the built-in descriptor, which is not language-aligned: query by example (--example X,Y,Z) or map with a language-aligned model"
            );
        }
        let t = self
            .text
            .as_ref()
            .context("no text encoder (bash scripts/setup.sh --deps installs MiniLM)")?;
        if t.dim() != self.field.dim {
            bail!(
                "the map's query space is {}-d but the text encoder gives {}-d: name a language adaptor in the manifest",
                self.field.dim,
                t.dim()
            );
        }
        Ok(())
    }

    /// Encodes texts into unit vectors of the query space (`texts.len() × dim`).
    pub fn embed_texts(&mut self, texts: &[&str]) -> Result<Vec<f32>> {
        self.text_ready()?;
        let t = self.text.as_mut().context("no text encoder")?;
        let mut out = vec![0.0; texts.len() * t.dim()];
        t.encode(texts, &mut out)?;
        Ok(out)
    }

    /// Scores of every voxel against `text` (relevancy against the canonical negatives
    /// when `negatives`, else cosine).
    pub fn text_scores(
        &mut self,
        text: &str,
        config: &QueryConfig,
        negatives: bool,
    ) -> Result<Vec<f32>> {
        let q = self.embed_texts(&[text])?;
        let mut s = vec![0.0; self.field.len()];
        let scoring = if negatives {
            Scoring::Relevancy {
                temperature: config.temperature,
            }
        } else {
            Scoring::Cosine
        };
        score(&self.field, &q, scoring, &mut s).map_err(anyhow::Error::msg)?;
        Ok(s)
    }

    /// Scores of every voxel against the feature of the voxel nearest `point` (cosine).
    pub fn example_scores(&self, point: [f32; 3]) -> Result<Vec<f32>> {
        let nearest = self
            .map
            .voxels()
            .enumerate()
            .min_by(|(_, a), (_, b)| {
                let d = |v: &rvipe_slam::map::Voxel| {
                    (0..3)
                        .map(|k| (v.position[k] - point[k]).powi(2))
                        .sum::<f32>()
                };
                d(a).total_cmp(&d(b))
            })
            .map(|(i, _)| i)
            .context("empty map")?;
        let d = self.field.dim;
        let mut q = vec![0.0; d];
        self.field.vector(nearest, &mut q);
        let mut s = vec![0.0; self.field.len()];
        score(&self.field, &q, Scoring::Cosine, &mut s).map_err(anyhow::Error::msg)?;
        Ok(s)
    }

    /// Clusters of `scores`.
    pub fn hits(&self, scores: &[f32], config: &QueryConfig) -> Vec<Hit> {
        clusters(&self.map, scores, config)
    }
}

/// The hits as JSON.
pub fn hits_json(hits: &[Hit]) -> serde_json::Value {
    serde_json::Value::Array(
        hits.iter()
            .map(|h| {
                serde_json::json!({
                    "score": h.score, "mean_score": h.mean_score, "centroid": h.centroid,
                    "box_min": h.min, "box_max": h.max, "voxels": h.voxels.len(),
                })
            })
            .collect(),
    )
}

/// One query: a text or an example point, and how to answer it.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct QueryRequest {
    /// Text to ground.
    pub text: Option<String>,
    /// Query by example: the voxel nearest this map point.
    pub example: Option<[f32; 3]>,
    /// Hits returned at most.
    #[serde(default = "default_top_k")]
    pub top_k: usize,
    /// Cluster threshold (default: 0.9 for relevancy, 0.8 for cosine).
    pub threshold: Option<f32>,
    /// Plain cosine instead of relevancy against the canonical negatives.
    #[serde(default)]
    pub no_negatives: bool,
}

fn default_top_k() -> usize {
    5
}

/// What a query found.
#[derive(Debug, Clone)]
pub struct Answer {
    /// The JSON object `rvipe query` prints.
    pub json: serde_json::Value,
    /// Every voxel's score, in the map's voxel order.
    pub scores: Vec<f32>,
    /// The hits, best first.
    pub hits: Vec<Hit>,
}

/// Answers `request` over `g`.
pub fn answer(g: &mut Grounder, request: &QueryRequest) -> Result<Answer> {
    let negatives = !request.no_negatives && request.example.is_none();
    let mut config = QueryConfig {
        top_k: request.top_k,
        ..QueryConfig::default()
    };
    config.threshold = request
        .threshold
        .unwrap_or(if negatives { config.threshold } else { 0.8 });
    let t = std::time::Instant::now();
    let (what, scores) = match (&request.text, request.example) {
        (Some(text), None) => (
            serde_json::json!({"text": text}),
            g.text_scores(text, &config, negatives)?,
        ),
        (None, Some(p)) => (serde_json::json!({"example": p}), g.example_scores(p)?),
        _ => bail!("give a text or an example point"),
    };
    let hits = g.hits(&scores, &config);
    let json = serde_json::json!({
        "query": what, "scoring": if negatives { "relevancy vs canonical negatives" } else { "cosine" },
        "threshold": config.threshold, "hits": hits_json(&hits), "map_voxels": g.map.len(),
        "features": g.map.features(), "query_ms": t.elapsed().as_secs_f64() * 1e3,
    });
    Ok(Answer { json, scores, hits })
}

/// Answers live requests (JSON bytes) over a map that grows: the grounder is made on
/// the first request and its map refreshed when more keyframes were fused.
#[derive(Debug, Default)]
pub struct LiveAnswerer {
    grounder: Option<Grounder>,
    fused: u32,
    manifest: Option<PathBuf>,
    /// Requests answered.
    pub answered: usize,
}

impl LiveAnswerer {
    /// Answers with the models of `manifest` (the built-in MiniLM when `None`).
    pub fn new(manifest: Option<PathBuf>) -> Self {
        Self {
            manifest,
            ..Self::default()
        }
    }

    /// The JSON answer to `request` over `map` (an `{"error": ...}` object on failure).
    pub fn reply(&mut self, request: &[u8], map: Option<&VoxelMap>) -> Vec<u8> {
        self.answered += 1;
        let result = (|| -> Result<serde_json::Value> {
            let req: QueryRequest = serde_json::from_slice(request).context("request")?;
            let map = map.context("no map yet: keyframes are fused once they leave the window")?;
            match self.grounder.as_mut() {
                Some(_) if self.fused == map.fused_keyframes() => {}
                Some(g) => g.set_map(map.clone())?,
                None => {
                    self.grounder = Some(Grounder::from_map(map.clone(), self.manifest.as_deref())?)
                }
            }
            self.fused = map.fused_keyframes();
            let g = self.grounder.as_mut().context("grounder")?;
            let mut json = answer(g, &req)?.json;
            json["live"] = serde_json::json!(true);
            json["fused_keyframes"] = serde_json::json!(self.fused);
            Ok(json)
        })();
        let json = result.unwrap_or_else(|e| serde_json::json!({"error": format!("{e:#}")}));
        json.to_string().into_bytes()
    }
}
