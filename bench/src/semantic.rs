//! `rvipe-bench semantic | query | map-memory`: the semantic map's accuracy (GT poses vs
//! estimated poses, SIMULATED oracle embeddings), the query latency on a 100k-voxel map,
//! and the map's memory over a long run.

use anyhow::{Context, Result};
use rvipe_daemon::depth_prior::DepthChoice;
use rvipe_daemon::pipeline::{RunOptions, run};
use rvipe_daemon::semantic_eval::{EvalParams, evaluate_run};
use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::ba::Embeddings;
use rvipe_slam::map::{MapConfig, VoxelMap};
use rvipe_slam::pca::Pca;
use rvipe_slam::query::{LanguageField, QueryConfig, Scoring, clusters, score};
use rvipe_slam::tracker::RetiredKeyframe;
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// `rvipe-bench semantic`'s last line.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SemanticResult {
    /// Always `semantic`.
    pub bench: String,
    /// What the map's features are (SIMULATED oracle embeddings).
    pub embeddings: String,
    /// Frames per run.
    pub frames: usize,
    /// Image width and height, pixels.
    pub size: [usize; 2],
    /// Map voxels seen by fewer keyframes are left out of the evaluation.
    pub min_keyframes: u32,
    /// The estimated runs' depth priors (`none`, `oracle`).
    pub depth_priors: Vec<String>,
    /// The targets.
    pub targets: SemanticTargets,
    /// One row per scene, seed and depth prior.
    pub rows: Vec<SemanticRow>,
}

/// Targets of the estimated-pose map against the GT-pose map.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SemanticTargets {
    /// Smallest est/GT mIoU ratio without a depth prior.
    pub ratio_miou_none: f64,
    /// Smallest est/GT mIoU ratio with the SIMULATED oracle depth prior.
    pub ratio_miou_oracle: f64,
    /// Largest |person share est − GT| of the map, a fraction (0.01: one point).
    pub person_share: f64,
}

/// One scene, seed and depth prior: the GT-pose map and the estimated-pose map, scored
/// by the RayFronts protocol (mIoU with the background class).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct SemanticRow {
    /// Simulator scene.
    pub scene: String,
    /// Simulator seed (camera path phases, people, textures).
    pub seed: u64,
    /// The estimated run's depth prior.
    pub depth_prior: String,
    /// mIoU of the map fused at the ground-truth poses, 0–1.
    pub miou_gt: f64,
    /// The same without the background class, 0–1.
    pub miou_gt_without_background: f64,
    /// Share of the GT-pose map's voxels labelled person, 0–1.
    pub person_share_gt: f64,
    /// The estimated-pose map (null where it could not be evaluated).
    pub estimated: Option<EstimatedMap>,
    /// Why the estimated map could not be evaluated (a still camera: one keyframe).
    pub error: Option<String>,
}

/// The map fused at the estimated poses.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct EstimatedMap {
    /// mIoU, 0–1.
    pub miou: f64,
    /// mIoU without the background class, 0–1.
    pub miou_without_background: f64,
    /// mIoU against the GT-pose map's (1: as good as the true poses).
    pub ratio_miou: f64,
    /// Share of its voxels labelled person, 0–1.
    pub person_share: f64,
    /// The keyframe trajectory's ATE RMSE under the map's alignment, metres.
    pub ate_m: Option<f64>,
    /// Share of the map's visible voxels whose true/map depth ratio lies within ±10 %
    /// of the median one, 0–1 (null where unmeasured).
    #[serde(default)]
    pub depth_within_10pct: Option<f64>,
}

/// What `rvipe-bench semantic` runs.
pub struct SemanticBench {
    /// Simulator scenes.
    pub scenes: Vec<String>,
    /// Simulator seeds.
    pub seeds: Vec<u64>,
    /// Frames per run.
    pub frames: usize,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Map voxels seen by fewer keyframes are left out of the evaluation.
    pub min_keyframes: u32,
    /// The tracker's keyframe threshold at 640 pixels of width (scaled with the width).
    pub keyframe_flow: f32,
    /// The estimated runs' depth priors, each a column: none (what a user without a
    /// depth model has), oracle (SIMULATED metric depth).
    pub depths: Vec<DepthChoice>,
    /// The estimated runs' other tracker parameters.
    pub tracker: rvipe_slam::tracker::TrackerConfig,
}

/// GT-pose and estimated-pose maps of every scene and seed, scored by the RayFronts
/// protocol; the estimated runs once for each depth prior, side by side.
pub fn semantic(b: &SemanticBench) -> Result<SemanticResult> {
    let SemanticBench {
        ref scenes,
        ref seeds,
        frames,
        width,
        height,
        min_keyframes,
        keyframe_flow,
        ref depths,
        tracker,
    } = *b;
    let root = std::env::temp_dir().join(format!("rvipe-bench-semantic-{}", std::process::id()));
    let mut text =
        rvipe_models::TextEncoder::minilm().context("MiniLM: bash scripts/setup.sh --deps")?;
    let mut rows = Vec::new();
    println!(
        "scene                seed  depth prior   mIoU GT   mIoU est  ratio  (w/o bg: GT / est)   person share GT / est   ATE est   depth ±10 %"
    );
    for name in scenes {
        let scene: SceneName = name.parse()?;
        for &seed in seeds {
            let config = SimConfig {
                width,
                height,
                frames,
                seed,
                ..SimConfig::new(scene)
            };
            let dir = root.join(name).join(seed.to_string());
            let seq = dir.join("seq");
            std::fs::create_dir_all(&seq)?;
            let mut sim = Simulator::new(config)?;
            rvipe_sim::write_sequence(&seq, &mut sim, frames, |_| {})?;
            let gt = dir.join("gt");
            rvipe_daemon::gt_map::gt_map(config, frames, 10, &mut text, &gt)?;
            for &depth in depths {
                let label = depth_label(depth);
                let params = EvalParams {
                    min_keyframes,
                    // The oracle's metric depth holds the estimated map at metric scale.
                    metric: depth == DepthChoice::Oracle,
                    ..EvalParams::default()
                };
                let g = evaluate_run(&seq, &gt, None, &params)?;
                let est = dir.join(format!("est-{label}"));
                let mut opts =
                    RunOptions::new(&format!("sim:{name}:{width}x{height}:seed={seed}"), &est);
                opts.frames = Some(frames);
                opts.existing = rvipe_daemon::out_dir::Existing::Replace;
                opts.depth = depth;
                opts.tracker = tracker;
                crate::accuracy::scale_to_width(&mut opts, keyframe_flow, width);
                run(&opts)?;
                let mut row = SemanticRow {
                    scene: name.clone(),
                    seed,
                    depth_prior: label.into(),
                    miou_gt: miou(&g, "with_background"),
                    miou_gt_without_background: miou(&g, "without_background"),
                    person_share_gt: person_share(&g),
                    estimated: None,
                    error: None,
                };
                match evaluate_run(&seq, &est, None, &params) {
                    Ok(e) => {
                        row.estimated = Some(EstimatedMap {
                            miou: miou(&e, "with_background"),
                            miou_without_background: miou(&e, "without_background"),
                            ratio_miou: miou(&e, "with_background") / row.miou_gt.max(1e-9),
                            person_share: person_share(&e),
                            ate_m: e["alignment"]["trajectory_ate_rmse_m"].as_f64(),
                            depth_within_10pct: e["alignment"]["depth_within_10pct"].as_f64(),
                        })
                    }
                    // A still camera gives one keyframe: no map scale, no alignment.
                    Err(err) => row.error = Some(format!("{err:#}")),
                }
                print_row(&row);
                rows.push(row);
            }
        }
    }
    let _ = std::fs::remove_dir_all(&root);
    Ok(SemanticResult {
        bench: "semantic".into(),
        embeddings: "SIMULATED oracle (MiniLM class-name vectors)".into(),
        frames,
        size: [width, height],
        min_keyframes,
        depth_priors: depths.iter().map(|&d| depth_label(d).into()).collect(),
        targets: SemanticTargets {
            ratio_miou_none: 0.85,
            ratio_miou_oracle: 0.92,
            person_share: 0.01,
        },
        rows,
    })
}

/// A map evaluation's mIoU (`with_background` or `without_background`), 0 where absent.
fn miou(eval: &serde_json::Value, key: &str) -> f64 {
    eval[key]["miou"].as_f64().unwrap_or(0.0)
}

/// A map evaluation's share of person voxels, 0–1.
fn person_share(eval: &serde_json::Value) -> f64 {
    eval["predicted_share"]["person"].as_f64().unwrap_or(0.0)
}

/// One row of the bench's table on stdout.
fn print_row(r: &SemanticRow) {
    let head = format!(
        "{:<20} {:>4}  {:<12} {:>8.3}",
        r.scene, r.seed, r.depth_prior, r.miou_gt
    );
    match (&r.estimated, &r.error) {
        (Some(e), _) => println!(
            "{head} {:>9.3} {:>6.2}   ({:.3} / {:.3})     {:>5.2}% / {:>5.2}%     {:.3} m   {:>4.0}%",
            e.miou,
            e.ratio_miou,
            r.miou_gt_without_background,
            e.miou_without_background,
            100.0 * r.person_share_gt,
            100.0 * e.person_share,
            e.ate_m.unwrap_or(f64::NAN),
            100.0 * e.depth_within_10pct.unwrap_or(f64::NAN),
        ),
        (None, error) => println!("{head}       n/a   ({})", error.as_deref().unwrap_or("")),
    }
}

/// The name a depth prior goes by in the bench's table and JSON.
fn depth_label(depth: DepthChoice) -> &'static str {
    match depth {
        DepthChoice::None => "none",
        DepthChoice::Oracle => "oracle",
        DepthChoice::Model => "model",
    }
}

/// A synthetic map of about `voxels` voxels with `components`-d features of a
/// `dim`-d PCA, and the query latency (field build once; scoring + clustering per query).
pub fn query(
    voxels: usize,
    dim: usize,
    components: usize,
    runs: usize,
) -> Result<serde_json::Value> {
    let mut rng = rvipe_sim::rng::Rng::new(3);
    let samples: Vec<f32> = (0..4096 * dim).map(|_| rng.gaussian() as f32).collect();
    let pca = Pca::fit(&samples, dim, components, 4096)?;
    let (gw, gh) = (80, 60);
    let mut map = VoxelMap::new(MapConfig::default(), components);
    map.set_pca(Some(pca));
    let k = rvipe_calib::Pinhole::new(40.0, 40.0, 39.5, 29.5);
    let mut shift = 0;
    while map.len() < voxels {
        // A fronto-parallel patch of 80×60 voxels, 5 cm apart, one slab further back
        // each time.
        let pose = rvipe_calib::Se3::new(
            nalgebra::UnitQuaternion::identity(),
            nalgebra::Vector3::new(0.0, 0.0, 0.05 * shift as f64),
        );
        let data: Vec<f32> = (0..gw * gh * components)
            .map(|_| rng.gaussian() as f32)
            .collect();
        map.fuse(
            &RetiredKeyframe {
                timestamp_s: shift as f64,
                world_from_camera: pose,
                grid_width: gw,
                disparity: vec![0.5; gw * gh],
                colour: vec![[128; 3]; gw * gh],
                features: Some(Embeddings {
                    dim: components,
                    data,
                }),
                stability: vec![1.0; gw * gh],
                dynamic: None,
            },
            &k,
        )?;
        shift += 1;
    }
    let t = Instant::now();
    let mut field = LanguageField::build(&map, None).map_err(anyhow::Error::msg)?;
    let d = field.dim;
    let mut q = vec![0.0; d];
    field.vector(0, &mut q);
    let mut negatives = vec![0.0; 4 * d];
    for (k, row) in negatives.chunks_mut(d).enumerate() {
        field.vector(k + 1, row);
    }
    field
        .set_negatives(&negatives)
        .map_err(anyhow::Error::msg)?;
    let build_ms = t.elapsed().as_secs_f64() * 1e3;
    let mut scores = vec![0.0; field.len()];
    let config = QueryConfig::default();
    let (mut ms, mut score_ms) = (Vec::new(), Vec::new());
    for _ in 0..runs.max(1) + 2 {
        let t = Instant::now();
        let scoring = Scoring::Relevancy {
            temperature: config.temperature,
        };
        score(&field, &q, scoring, &mut scores).map_err(anyhow::Error::msg)?;
        score_ms.push(t.elapsed().as_secs_f64() * 1e3);
        let hits = clusters(&map, &scores, &config);
        std::hint::black_box(hits);
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let mut timed = ms.split_off(2);
    timed.sort_by(f64::total_cmp);
    let p50 = timed[timed.len() / 2];
    let mut score_timed = score_ms.split_off(2);
    score_timed.sort_by(f64::total_cmp);
    let score_p50 = score_timed[score_timed.len() / 2];
    println!(
        "map of {} voxels, {components}-d features of a {dim}-d PCA: field build + negatives {build_ms:.0} ms (once per map), query p50 {p50:.1} ms (scoring vs 4 negatives {score_p50:.1} ms, then clusters; target 50 ms, ratio {:.2})",
        map.len(),
        p50 / 50.0
    );
    Ok(serde_json::json!({
        "bench": "query", "voxels": map.len(), "input_dim": dim, "components": components,
        "field_build_ms": build_ms, "query_p50_ms": p50, "score_p50_ms": score_p50, "query_max_ms": timed.last(),
        "target_ms": 50.0, "threads": rayon::current_num_threads(),
    }))
}

/// Map memory over `minutes` at `fps` with a keyframe every `keyframe_every` frames:
/// the walking_halfsphere camera path, true depth, random 256-d features.
pub fn map_memory(
    minutes: f64,
    fps: f64,
    keyframe_every: usize,
    components: usize,
) -> Result<serde_json::Value> {
    let frames = (minutes * 60.0 * fps) as usize;
    let config = SimConfig {
        frames,
        fps,
        ..SimConfig::new(SceneName::WalkingHalfsphere)
    };
    let mut sim = Simulator::new(config)?;
    let (w, h) = (config.width, config.height);
    let (gw, gh) = (w / 8, h / 8);
    let k = sim.intrinsics().scaled(1.0 / 8.0);
    let mut map = VoxelMap::new(MapConfig::default(), components);
    let mut image = Image::new(w, h);
    let mut rng = rvipe_sim::rng::Rng::new(5);
    let mut peak = 0usize;
    let t = Instant::now();
    for index in (0..frames).step_by(keyframe_every.max(1)) {
        sim.render(index, &mut image);
        let disparity = (0..gw * gh)
            .map(|c| 1.0 / (image.depth_m[(c / gw * 8 + 4) * w + c % gw * 8 + 4] as f64).max(1e-3))
            .collect();
        let data = (0..gw * gh * components)
            .map(|_| rng.gaussian() as f32)
            .collect();
        map.fuse(
            &RetiredKeyframe {
                timestamp_s: index as f64 / fps,
                world_from_camera: sim.world_from_camera(index),
                grid_width: gw,
                disparity,
                colour: vec![[128; 3]; gw * gh],
                features: Some(Embeddings {
                    dim: components,
                    data,
                }),
                stability: vec![1.0; gw * gh],
                dynamic: None,
            },
            &k,
        )?;
        peak = peak.max(map.memory_bytes());
    }
    let mb = peak as f64 / (1024.0 * 1024.0);
    println!(
        "{minutes} min at {fps} FPS ({frames} frames, {} keyframes): {} voxels, map {mb:.1} MiB (target ≤ 1024 MiB, ratio {:.3}); fused in {:.1} s",
        map.fused_keyframes(),
        map.len(),
        mb / 1024.0,
        t.elapsed().as_secs_f64()
    );
    Ok(serde_json::json!({
        "bench": "map-memory", "minutes": minutes, "fps": fps, "frames": frames,
        "keyframes": map.fused_keyframes(), "voxels": map.len(), "peak_bytes": peak,
        "components": components, "target_bytes": 1u64 << 30,
    }))
}
