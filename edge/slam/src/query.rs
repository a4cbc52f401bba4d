//! Open-vocabulary grounding over the voxel map (paper Sec. III-A item 8): voxel
//! features are decoded from the PCA, projected into the text space (the language
//! adaptor, or as they are), normalised once into a [`LanguageField`]; a query vector
//! (a text embedding, or the feature of an example) is scored against every voxel —
//! plain cosine, or LERF's relevancy against canonical negatives ("object", "things",
//! "stuff", "texture"): `min_k σ((s_q − s_k) / τ)` — and the voxels above a threshold
//! are grouped into 26-connected clusters, ranked by their best score.
//!
//! The field is stored as 16-bit integer codes (11 bits used) with one scale per voxel
//! (cosine error ≈ 1e-3): half the memory of `f32`, and integer dot products that
//! vectorise on every x86-64 (`pmaddwd`).

use crate::map::VoxelMap;
use rayon::prelude::*;
use std::collections::{HashMap, VecDeque};

/// The canonical negatives of LERF / RayFronts.
pub const CANONICAL_NEGATIVES: [&str; 4] = ["object", "things", "stuff", "texture"];

/// Unit vectors in the query space, one per voxel, quantised to integer codes.
#[derive(Debug, Clone, Default)]
pub struct LanguageField {
    /// Values per voxel.
    pub dim: usize,
    /// `voxels × dim` codes; row `v` is `codes[v] · scales[v]`, unit length (zero rows
    /// for voxels without features).
    codes: Vec<i16>,
    scales: Vec<f32>,
    /// Cosines of every voxel with each canonical negative (`voxels × negatives`),
    /// computed once: a query then reads each voxel once for one dot product.
    negative_sims: Vec<f32>,
    negatives: usize,
}

/// A projection of decoded features into the query space: reads `rows × C` values and
/// fills the output with `rows × D`, returning `D`.
pub type Projection<'a> = &'a mut dyn FnMut(&[f32], &mut Vec<f32>) -> Result<usize, String>;

/// Largest code (11 bits): per-lane `i32` sums of products stay exact up to 8192
/// dimensions; the lanes are added in `i64`.
const Q: f32 = 2047.0;

/// `(codes, scale)` of a vector: `v ≈ codes · scale`.
fn quantise(row: &[f32], codes: &mut [i16]) -> f32 {
    let big = row.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    if !(big > 1e-30 && big.is_finite()) {
        codes.fill(0);
        return 0.0;
    }
    let q = Q / big;
    codes
        .iter_mut()
        .zip(row)
        .for_each(|(c, v)| *c = (v * q).round().clamp(-Q, Q) as i16);
    big / Q
}

impl LanguageField {
    /// Decodes every voxel's feature through the map's PCA (when it has one), maps the
    /// decoded rows through `project` (batches of 4096; `None`: as they are) and
    /// normalises them.
    pub fn build(map: &VoxelMap, mut project: Option<Projection>) -> Result<Self, String> {
        let (n, dim) = (map.len(), map.dim());
        if dim == 0 {
            return Err("the map has no features".into());
        }
        let c = map.pca().map_or(dim, |p| p.input_dim);
        let mut field = Self::default();
        let (mut compressed, mut decoded, mut projected) = (vec![0.0; dim], Vec::new(), Vec::new());
        for start in (0..n).step_by(4096) {
            let rows = (n - start).min(4096);
            decoded.resize(rows * c, 0.0);
            for r in 0..rows {
                map.feature(start + r, &mut compressed);
                let out = &mut decoded[r * c..(r + 1) * c];
                match map.pca() {
                    Some(p) => p.decode(&compressed, out).map_err(|e| e.to_string())?,
                    None => out.copy_from_slice(&compressed),
                }
            }
            let (values, d) = match project.as_mut() {
                Some(f) => {
                    let d = f(&decoded, &mut projected)?;
                    if d == 0 || projected.len() != rows * d {
                        return Err(format!(
                            "projection gave {} values for {rows} rows",
                            projected.len()
                        ));
                    }
                    (&projected, d)
                }
                None => (&decoded, c),
            };
            if field.dim != 0 && field.dim != d {
                return Err(format!("projection changed dimension {} → {d}", field.dim));
            }
            field.dim = d;
            for row in values.chunks(d) {
                let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt();
                let at = field.codes.len();
                field.codes.resize(at + d, 0);
                let s = quantise(row, &mut field.codes[at..]);
                field.scales.push(if norm > 1e-12 && norm.is_finite() {
                    s / norm
                } else {
                    0.0
                });
            }
        }
        Ok(field)
    }

    /// Voxels in the field.
    pub fn len(&self) -> usize {
        self.scales.len()
    }

    /// Whether the field is empty.
    pub fn is_empty(&self) -> bool {
        self.scales.is_empty()
    }

    /// Voxel `v`'s unit vector (dequantised) into `out` (`dim` values).
    pub fn vector(&self, v: usize, out: &mut [f32]) {
        let s = self.scales[v];
        for (o, c) in out
            .iter_mut()
            .zip(&self.codes[v * self.dim..(v + 1) * self.dim])
        {
            *o = *c as f32 * s;
        }
    }

    /// For every voxel `v`, `each(v, similarities)` with the cosines to each of `queries`
    /// (`m × dim` unit rows, at most 16) written into `out`, in parallel over voxels.
    pub fn map_similarities(
        &self,
        queries: &[f32],
        each: impl Fn(usize, &[f32]) -> f32 + Sync,
        out: &mut [f32],
    ) -> Result<(), String> {
        let d = self.dim.max(1);
        let m = queries.len() / d;
        if m == 0 || m > 16 || queries.len() != m * d || out.len() != self.len() {
            return Err(format!(
                "{} query values (1 to 16 rows of {d}) and {} outputs for {} voxels",
                queries.len(),
                out.len(),
                self.len()
            ));
        }
        let mut qcodes = vec![0i16; queries.len()];
        let qscale: Vec<f32> = queries
            .chunks(d)
            .zip(qcodes.chunks_mut(d))
            .map(|(row, codes)| quantise(row, codes))
            .collect();
        out.par_iter_mut()
            .zip(self.codes.par_chunks(d))
            .zip(self.scales.par_iter())
            .enumerate()
            .with_min_len(2048)
            .for_each(|(v, ((o, row), s))| {
                let mut sims = [0.0f32; 16];
                for (k, sim) in sims.iter_mut().enumerate().take(m) {
                    *sim = dot_i16(row, &qcodes[k * d..(k + 1) * d]) * s * qscale[k];
                }
                *o = each(v, &sims[..m]);
            });
        Ok(())
    }

    /// Caches every voxel's cosine with each of `negatives` (unit rows of `dim`, at
    /// most 16), for [`Scoring::Relevancy`].
    pub fn set_negatives(&mut self, negatives: &[f32]) -> Result<(), String> {
        let m = negatives.len() / self.dim.max(1);
        let mut sims = vec![0.0f32; self.len() * m];
        for k in 0..m {
            let mut col = vec![0.0f32; self.len()];
            self.map_similarities(
                &negatives[k * self.dim..(k + 1) * self.dim],
                |_, s| s[0],
                &mut col,
            )?;
            for (v, c) in col.into_iter().enumerate() {
                sims[v * m + k] = c;
            }
        }
        self.negative_sims = sims;
        self.negatives = m;
        Ok(())
    }

    /// Canonical negatives cached.
    pub fn negatives(&self) -> usize {
        self.negatives
    }
}

/// Integer dot product of two code rows (auto-vectorised over 16 lanes of `i32`).
#[inline]
fn dot_i16(a: &[i16], b: &[i16]) -> f32 {
    let mut acc = [0i32; 16];
    let (ca, cb) = (a.chunks_exact(16), b.chunks_exact(16));
    let tail: i32 = ca
        .remainder()
        .iter()
        .zip(cb.remainder())
        .map(|(x, y)| *x as i32 * *y as i32)
        .sum();
    for (x, y) in ca.zip(cb) {
        for k in 0..16 {
            acc[k] += x[k] as i32 * y[k] as i32;
        }
    }
    (acc.iter().map(|&a| a as i64).sum::<i64>() + tail as i64) as f32
}

/// How voxels are scored against a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Scoring {
    /// Cosine similarity.
    Cosine,
    /// LERF relevancy against the field's cached negatives
    /// ([`LanguageField::set_negatives`]) at temperature τ.
    Relevancy {
        /// Temperature τ.
        temperature: f32,
    },
}

/// Parameters of a query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QueryConfig {
    /// Temperature τ of the relevancy against negatives.
    pub temperature: f32,
    /// Voxels scoring at least this join clusters (relevancy: 0.5 is "no preference").
    pub threshold: f32,
    /// Clusters smaller than this are dropped.
    pub min_voxels: usize,
    /// Voxels seen by fewer keyframes are ignored (transients).
    pub min_keyframes: u32,
    /// Hits returned at most.
    pub top_k: usize,
}

impl Default for QueryConfig {
    fn default() -> Self {
        Self {
            temperature: 0.05,
            threshold: 0.9,
            min_voxels: 3,
            min_keyframes: 1,
            top_k: 5,
        }
    }
}

/// One grounded answer: a cluster of connected voxels.
#[derive(Debug, Clone, PartialEq)]
pub struct Hit {
    /// Best voxel score.
    pub score: f32,
    /// Mean voxel score.
    pub mean_score: f32,
    /// Mean voxel position.
    pub centroid: [f32; 3],
    /// Lower corner of the voxel positions.
    pub min: [f32; 3],
    /// Upper corner.
    pub max: [f32; 3],
    /// Voxel indices.
    pub voxels: Vec<usize>,
}

/// Scores every voxel of `field` against the unit query `q` into `out`: the cosine, or
/// `min_k σ((cos_q − cos_k) / τ)` over the cached negatives.
pub fn score(
    field: &LanguageField,
    q: &[f32],
    scoring: Scoring,
    out: &mut [f32],
) -> Result<(), String> {
    if q.len() != field.dim {
        return Err(format!(
            "query of {} values for a {}-d field",
            q.len(),
            field.dim
        ));
    }
    match scoring {
        Scoring::Cosine => field.map_similarities(q, |_, s| s[0], out),
        Scoring::Relevancy { temperature } => {
            let m = field.negatives;
            if m == 0 {
                return Err("relevancy needs the negatives cached (set_negatives)".into());
            }
            let tau = temperature.max(1e-6);
            let neg = &field.negative_sims;
            field.map_similarities(
                q,
                |v, s| {
                    neg[v * m..(v + 1) * m]
                        .iter()
                        .map(|n| 1.0 / (1.0 + ((n - s[0]) / tau).exp()))
                        .fold(1.0, f32::min)
                },
                out,
            )
        }
    }
}

/// Groups the voxels scoring at least `config.threshold` (seen by enough keyframes, not
/// transient)
/// into 26-connected clusters of at least `config.min_voxels`, best first, at most
/// `config.top_k`.
pub fn clusters(map: &VoxelMap, scores: &[f32], config: &QueryConfig) -> Vec<Hit> {
    let keep = |v: usize| {
        let vx = map.voxel(v);
        scores.get(v).is_some_and(|s| *s >= config.threshold)
            && vx.keyframes >= config.min_keyframes
            && !vx.is_transient()
    };
    let mut seen: HashMap<usize, bool> = HashMap::new();
    let mut hits = Vec::new();
    let mut queue = VecDeque::new();
    for start in 0..map.len().min(scores.len()) {
        if !keep(start) || seen.contains_key(&start) {
            continue;
        }
        seen.insert(start, true);
        queue.push_back(start);
        let mut members = Vec::new();
        while let Some(v) = queue.pop_front() {
            members.push(v);
            let [x, y, z] = map.voxel(v).key;
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        if let Some(nb) = map.find([x + dx, y + dy, z + dz])
                            && keep(nb)
                            && !seen.contains_key(&nb)
                        {
                            seen.insert(nb, true);
                            queue.push_back(nb);
                        }
                    }
                }
            }
        }
        if members.len() >= config.min_voxels {
            hits.push(hit(map, scores, members));
        }
    }
    hits.sort_by(|a, b| {
        b.score
            .total_cmp(&a.score)
            .then(b.voxels.len().cmp(&a.voxels.len()))
    });
    hits.truncate(config.top_k);
    hits
}

fn hit(map: &VoxelMap, scores: &[f32], voxels: Vec<usize>) -> Hit {
    let (mut min, mut max, mut sum) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3], [0.0f32; 3]);
    let (mut best, mut total) = (f32::NEG_INFINITY, 0.0f32);
    for &v in &voxels {
        let p = map.voxel(v).position;
        for k in 0..3 {
            min[k] = min[k].min(p[k]);
            max[k] = max[k].max(p[k]);
            sum[k] += p[k];
        }
        best = best.max(scores[v]);
        total += scores[v];
    }
    let n = voxels.len() as f32;
    Hit {
        score: best,
        mean_score: total / n,
        centroid: sum.map(|s| s / n),
        min,
        max,
        voxels,
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;
    use crate::ba::Embeddings;
    use crate::map::MapConfig;
    use crate::tracker::RetiredKeyframe;
    use rvipe_calib::{Pinhole, Se3};

    /// A 16×4 grid at 2 m: the left half has feature e0, the right half e1.
    fn map() -> VoxelMap {
        let (w, h) = (16, 4);
        let mut map = VoxelMap::new(MapConfig::default(), 3);
        let kf = RetiredKeyframe {
            timestamp_s: 0.0,
            world_from_camera: Se3::identity(),
            grid_width: w,
            disparity: vec![0.5; w * h],
            colour: vec![[9, 9, 9]; w * h],
            features: Some(Embeddings {
                dim: 3,
                data: (0..w * h)
                    .flat_map(|u| {
                        if u % w < w / 2 {
                            [1.0, 0.0, 0.1]
                        } else {
                            [0.0, 1.0, 0.1]
                        }
                    })
                    .collect(),
            }),
            stability: vec![1.0; w * h],
            dynamic: None,
        };
        // f = 40 px at 2 m: cells 5 cm apart, one voxel each, neighbours touching.
        map.fuse(&kf, &Pinhole::new(40.0, 40.0, 7.5, 1.5)).unwrap();
        map
    }

    #[test]
    fn a_query_finds_its_half_as_one_cluster() {
        let map = map();
        let field = LanguageField::build(&map, None).unwrap();
        assert_eq!((field.dim, field.len()), (3, 64));
        let q = [1.0, 0.0, 0.0];
        let mut s = vec![0.0; field.len()];
        score(&field, &q, Scoring::Cosine, &mut s).unwrap();
        let config = QueryConfig {
            threshold: 0.9,
            ..QueryConfig::default()
        };
        let hits = clusters(&map, &s, &config);
        assert_eq!(hits.len(), 1);
        assert_eq!(hits[0].voxels.len(), 32);
        assert!(hits[0].centroid[0] < 0.0 && hits[0].max[0] < 0.0);
        // Relevancy against a negative equal to the other half's feature.
        let mut field = field;
        field.set_negatives(&[0.0, 1.0, 0.0]).unwrap();
        score(&field, &q, Scoring::Relevancy { temperature: 0.05 }, &mut s).unwrap();
        let hits = clusters(&map, &s, &config);
        assert_eq!(hits[0].voxels.len(), 32);
        assert!(hits[0].score > 0.99);
        assert!(s.iter().filter(|v| **v < 0.01).count() == 32);
        // Wrong sizes are errors.
        assert!(score(&field, &q[..2], Scoring::Cosine, &mut s).is_err());
    }

    #[test]
    fn a_projection_maps_features_into_the_query_space() {
        let map = map();
        // Swap the two axes and drop the third.
        let mut swap = |rows: &[f32], out: &mut Vec<f32>| -> Result<usize, String> {
            out.clear();
            out.extend(rows.chunks(3).flat_map(|r| [r[1], r[0]]));
            Ok(2)
        };
        let field = LanguageField::build(&map, Some(&mut swap)).unwrap();
        let mut s = vec![0.0; field.len()];
        score(&field, &[1.0, 0.0], Scoring::Cosine, &mut s).unwrap();
        let hits = clusters(&map, &s, &QueryConfig::default());
        assert!(hits[0].centroid[0] > 0.0, "the right half now answers");
        let mut bad = |_: &[f32], out: &mut Vec<f32>| -> Result<usize, String> {
            out.clear();
            Ok(2)
        };
        assert!(LanguageField::build(&map, Some(&mut bad)).is_err());
    }

    #[test]
    fn quantised_cosines_match_exact_ones() {
        let d = 384;
        let mut state = 12345u64;
        let mut next = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 33) as f32 / (1u64 << 31) as f32) - 0.5
        };
        let rows: Vec<f32> = (0..50 * d).map(|_| next()).collect();
        let mut field = LanguageField {
            dim: d,
            ..LanguageField::default()
        };
        for row in rows.chunks(d) {
            let at = field.codes.len();
            field.codes.resize(at + d, 0);
            let s = quantise(row, &mut field.codes[at..]);
            let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt();
            field.scales.push(s / norm);
        }
        let mut q: Vec<f32> = (0..d).map(|_| next()).collect();
        let n = q.iter().map(|v| v * v).sum::<f32>().sqrt();
        q.iter_mut().for_each(|v| *v /= n);
        let mut got = vec![0.0; 50];
        score(&field, &q, Scoring::Cosine, &mut got).unwrap();
        for (row, g) in rows.chunks(d).zip(&got) {
            let norm = row.iter().map(|v| v * v).sum::<f32>().sqrt();
            let exact: f32 = row.iter().zip(&q).map(|(a, b)| a * b).sum::<f32>() / norm;
            assert!((exact - g).abs() < 2e-3, "{exact} vs {g}");
        }
    }
}
