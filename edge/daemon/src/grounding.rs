//! Answering queries over a saved map: text (through the text encoder and, when the
//! manifest has one, the language adaptor) or an example point (its voxel's feature).

use anyhow::{Context, Result, bail};
use rvipe_models::{Manifest, Models, TextEncoder};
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
    /// What runs, for logs.
    pub notes: Vec<String>,
}

impl Grounder {
    /// Loads `map` (a folder with `map.bin`, or the file) and the models of `manifest`
    /// (text encoder, language adaptor; the built-in MiniLM when none is named).
    pub fn open(map: &Path, manifest: Option<&Path>) -> Result<Self> {
        let file = map_file(map);
        let map = VoxelMap::load(&file)?;
        if map.dim() == 0 || map.is_empty() {
            bail!("{}: the map has no features to query", file.display());
        }
        let manifest = match manifest {
            Some(p) => Manifest::load(p)?,
            None => Manifest::default(),
        };
        let mut models = Models::open(&Manifest {
            embeddings: None,
            depth: None,
            ..manifest
        })?;
        let mut notes = std::mem::take(&mut models.notes);
        let field = match models.adaptor.as_mut() {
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
        notes.push(format!(
            "map: {} voxels, features: {}, query space {}-d",
            map.len(),
            map.features(),
            field.dim
        ));
        let mut g = Self {
            map,
            field,
            text: models.text.take(),
            notes,
        };
        if let Some(t) = g.text.as_mut()
            && t.dim() == g.field.dim
        {
            let mut neg = vec![0.0; CANONICAL_NEGATIVES.len() * t.dim()];
            t.encode(&CANONICAL_NEGATIVES, &mut neg)?;
            g.field.set_negatives(&neg).map_err(anyhow::Error::msg)?;
        }
        Ok(g)
    }

    /// Whether text queries make sense: language-aligned features of the text
    /// encoder's dimension.
    pub fn text_ready(&self) -> Result<()> {
        if self.map.features().starts_with("built-in descriptor") {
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
