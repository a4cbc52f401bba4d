//! `rvipe run`: frames from a source through the tracker, keyframe features, the fused
//! map; trajectory, intrinsics, map and a report written into the output folder.

use crate::features::{FeatureChoice, FeatureSource};
use crate::mapping::MapBuilder;
use crate::outputs::{
    TrajectoryWriter, percentiles, write_groundtruth, write_intrinsics, write_report,
    write_trajectories,
};
use anyhow::{Context, Result, bail};
use rvipe_slam::kernel::Kernel;
use rvipe_slam::tracker::{Tracker, TrackerConfig};
use std::path::{Path, PathBuf};

/// The tracker's robust kernel unless `--kernel` names another: Huber at 0.3 grid
/// pixels (2.4 px at full resolution, ~3× the flow's median error). Why: at the
/// library's default threshold of 1 grid pixel a person crossing a quarter of the view
/// pulled walking_xyz's trajectory by 13 cm (frames 300–375, built-in descriptor or no
/// features; 3.1 cm with the SIMULATED oracle features); at 0.3 by 4.4 cm (0.9 cm), and
/// every simulator scene's 300-frame ATE went down or stayed (README, Numbers).
pub const DEFAULT_KERNEL: &str = "huber:0.3";

/// Everything `rvipe run` takes.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// `sim:SCENE[:WxH]`, `images:DIR` or `tum:DIR`.
    pub input: String,
    /// Output folder (created).
    pub out: PathBuf,
    /// Frame limit (simulated inputs default to 300).
    pub frames: Option<usize>,
    /// Robust kernel name.
    pub kernel: String,
    /// Keyframe features.
    pub features: FeatureChoice,
    /// `models.toml`, when given.
    pub models: Option<PathBuf>,
    /// Voxel side (map units); by default 5 cm with a metric depth prior, else a fraction
    /// of the first keyframe's depth.
    pub voxel: Option<f64>,
    /// The most voxels the map keeps (`MapConfig::max_voxels`).
    pub map_max_voxels: usize,
    /// Save the map after this many fused keyframes (0: only at the end).
    pub save_every: usize,
    /// Answer queries over iceoryx2 on `{live}/query` while running.
    pub live: Option<String>,
    /// Tracker parameters (the kernel is set from `kernel`).
    pub tracker: TrackerConfig,
    /// Keyframe depth priors.
    pub depth: crate::depth_prior::DepthChoice,
}

impl RunOptions {
    /// Defaults for `input` into `out`.
    pub fn new(input: &str, out: &Path) -> Self {
        Self {
            input: input.to_string(),
            out: out.to_path_buf(),
            frames: None,
            kernel: DEFAULT_KERNEL.into(),
            features: FeatureChoice::Auto,
            models: None,
            voxel: None,
            map_max_voxels: rvipe_slam::map::MapConfig::default().max_voxels,
            save_every: 10,
            live: None,
            tracker: TrackerConfig::default(),
            depth: crate::depth_prior::DepthChoice::None,
        }
    }
}

/// Runs the pipeline; returns the report (also written to `OUT/report.json`).
pub fn run(opts: &RunOptions) -> Result<serde_json::Value> {
    // Read (decoded, rendered) two frames ahead on a thread of its own.
    let mut source = rvipe_capture::ReadAhead::new(rvipe_capture::open(&opts.input)?, 2);
    let kernel = Kernel::parse(&opts.kernel).with_context(|| {
        format!(
            "unknown kernel '{}' ({})",
            opts.kernel,
            rvipe_slam::kernel::KERNEL_NAMES
        )
    })?;
    let simulated = opts.input.starts_with("sim:");
    let limit = opts
        .frames
        .unwrap_or(if simulated { 300 } else { usize::MAX });
    std::fs::create_dir_all(&opts.out)
        .with_context(|| format!("cannot create output folder {}", opts.out.display()))?;
    let (w, h) = source.frame_size();

    let manifest = match &opts.models {
        Some(path) => rvipe_models::Manifest::load(path)?,
        None => rvipe_models::Manifest::default(),
    };
    let mut models = rvipe_models::Models::open(&manifest)?;
    for note in &models.notes {
        tracing::info!("models: {note}");
    }
    let model_name = manifest
        .embeddings
        .as_ref()
        .map(|e| e.file.display().to_string());
    let mut features =
        FeatureSource::choose(opts.features, &opts.input, w, h, &mut models, model_name)?;
    let label = features.label();
    tracing::info!("features: {label}");
    let mut depth =
        crate::depth_prior::DepthSource::choose(opts.depth, &opts.input, w, h, &mut models)?;
    tracing::info!("depth prior: {}", depth.label());

    let mut tracker_config = TrackerConfig {
        kernel,
        ..opts.tracker
    };
    let mut tracker = Tracker::new(tracker_config, w, h);
    tracker.set_clock(Some(rvipe_ipc::clock::monotonic_ns));
    // An intrinsics model's seed: the field of view (degrees) and the principal point
    // if taken (`config::seed_intrinsics`).
    let mut seeded: Option<(f64, Option<[f64; 2]>)> = None;
    let voxel = opts
        .voxel
        .or_else(|| depth.is_metric().then_some(crate::mapping::METRIC_VOXEL_M));
    let mut builder = MapBuilder::new(&opts.out, voxel, &label, opts.save_every);
    builder.max_voxels = opts.map_max_voxels;
    let wanted = features.is_some();
    let mut live = match &opts.live {
        Some(prefix) => {
            tracing::info!("answering queries on {prefix}/query");
            Some((
                rvipe_ipc::query::QueryServer::create(prefix)?,
                crate::grounding::LiveAnswerer::new(opts.models.clone()),
            ))
        }
        None => None,
    };
    let mut pixels = vec![0u8; 3 * w * h];
    let mut stamps = Vec::new();
    // Per-frame latency (ms) of waiting for the frame, tracking (keyframes apart) and
    // features.
    let (mut read_ms, mut frame_ms, mut keyframe_ms, mut feature_ms) =
        (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    let mut keyframe_split = crate::stages::SplitStats::default();
    let mut trajectory = TrajectoryWriter::default();
    let mut memory = crate::memory::MemoryTrace::new(std::time::Duration::from_secs(10));
    let start = std::time::Instant::now();
    let progress = source
        .total_frames()
        .map(|n| n.min(limit))
        .filter(|_| std::io::IsTerminal::is_terminal(&std::io::stderr()));
    while stamps.len() < limit {
        let t0 = std::time::Instant::now();
        let Some(meta) = source.next_into(&mut pixels)? else {
            break;
        };
        let t1 = std::time::Instant::now();
        memory.tick();
        let index = stamps.len();
        if index == 0
            && tracker_config.intrinsics.is_none()
            && let Some(m) = models.intrinsics.as_mut()
        {
            match m.estimate(&pixels, w, h) {
                Ok(k) => {
                    seeded = Some(crate::config::seed_intrinsics(&mut tracker_config, k, w, h));
                    tracker = Tracker::new(tracker_config, w, h);
                    tracker.set_clock(Some(rvipe_ipc::clock::monotonic_ns));
                }
                Err(e) => {
                    tracing::warn!("intrinsics: model failed on the first frame ({e}); focal sweep")
                }
            }
        }
        let mut spent = 0.0;
        let mut compute = |out: &mut Vec<f32>| {
            let t = std::time::Instant::now();
            let r = features.compute(&pixels, w, h, index, out);
            spent = t.elapsed().as_secs_f64() * 1e3;
            r
        };
        let with = if wanted {
            Some(&mut compute as rvipe_slam::tracker::FeatureFn)
        } else {
            None
        };
        let has_prior = depth.is_some();
        let mut prior = |out: &mut Vec<f32>| depth.compute(&pixels, w, h, index, out);
        let with_prior = if has_prior {
            Some(&mut prior as rvipe_slam::tracker::DepthFn)
        } else {
            None
        };
        let result = tracker.process_with_prior(&pixels, meta.timestamp_s, with, with_prior)?;
        let ms = t1.elapsed().as_secs_f64() * 1e3;
        read_ms.push((t1 - t0).as_secs_f64() * 1e3);
        if result.keyframe {
            // What is tracked so far is on disk should the run be stopped.
            trajectory.update(&opts.out, &tracker)?;
            if let Some(split) = tracker.keyframe_split() {
                keyframe_split.push(&split);
            }
            keyframe_ms.push(ms);
            if spent > 0.0 {
                feature_ms.push(spent);
            }
        } else {
            frame_ms.push(ms);
        }
        builder.fuse_retired(&mut tracker)?;
        if let Some((server, answerer)) = live.as_mut() {
            server.serve(&mut |req| answerer.reply(req, builder.map()))?;
        }
        stamps.push(meta.timestamp_s);
        match progress {
            // File input on a terminal: one line rewritten in place.
            Some(total) if stamps.len() % 5 == 0 || stamps.len() == total => {
                let done = stamps.len().min(total);
                let bar = "#".repeat(30 * done / total.max(1));
                eprint!(
                    "\r[{bar:<30}] {done}/{total} frames, {} keyframes, {:.1} FPS ",
                    tracker.keyframe_count(),
                    done as f64 / start.elapsed().as_secs_f64().max(1e-9)
                );
                if done == total {
                    eprintln!();
                }
            }
            None if stamps.len() % 50 == 0 => tracing::info!(
                "{} frames, {} keyframes",
                stamps.len(),
                tracker.keyframe_count()
            ),
            _ => {}
        }
    }
    if stamps.is_empty() {
        bail!("{}: no frames", opts.input);
    }
    tracker.finish()?;
    if let Some(k) = tracker.short_warm_up() {
        tracing::warn!(
            "the input ended during the warm-up: initialised at the end on {k} keyframes \
             (of {}): focal length and depth from less motion than the warm-up's",
            tracker.config().warmup
        );
    }
    builder.fuse_retired(&mut tracker)?;
    builder.save()?;
    let seconds = start.elapsed().as_secs_f64();

    let keyframes = write_trajectories(&opts.out, &tracker)?;
    write_intrinsics(&opts.out, &tracker, w, h)?;
    let frames: Vec<(u64, f64)> = stamps
        .iter()
        .enumerate()
        .map(|(k, &t)| (k as u64, t))
        .collect();
    write_groundtruth(&opts.out, &opts.input, w, h, &frames)?;
    let map = builder.map();
    let refreshed = tracker.refreshed_cells();
    // The map's scale against a metric prior, over the keyframes (1: metric).
    let mut scales = tracker.prior_scales().to_vec();
    scales.sort_by(f64::total_cmp);
    let at = |q: f64| scales.get(((scales.len() as f64 - 1.0) * q).round() as usize);
    let prior_scale = (!scales.is_empty()).then(|| {
        serde_json::json!({"keyframes": scales.len(), "p10": at(0.1), "median": at(0.5), "p90": at(0.9)})
    });
    let report = serde_json::json!({
        "input": opts.input, "frames": stamps.len(), "keyframes": keyframes,
        "seconds": seconds, "fps": stamps.len() as f64 / seconds, "kernel": opts.kernel,
        "dropped_frames": 0,
        "features": label,
        "seeded_fov_deg": seeded.map(|s| s.0),
        "seeded_principal_point": seeded.and_then(|s| s.1),
        "intrinsics_given": tracker_config.intrinsics.is_some(),
        "focal_sweep": tracker.focal_sweep(),
        "covisibility_links": tracker.covisibility_links(),
        "proximity_links": tracker.proximity_links(),
        "anchor_links": tracker.anchor_links().0, "anchors": tracker.anchor_links().1,
        "refreshed_cells": refreshed.0, "refresh_kept_cells": refreshed.1,
        "depth_prior": depth.label(), "prior_failures": tracker.prior_failures(),
        "prior_scale": prior_scale,
        "poses": tracker.trajectory().len(), "unposed_frames": tracker.unposed_frames(),
        "initialised": tracker.initialised(), "short_warm_up_keyframes": tracker.short_warm_up(),
        "lost_frames": tracker.lost_frames(),
        "feature_failures": tracker.feature_failures(),
        "pca": tracker.pca().map(|p| serde_json::json!({
            "input_dim": p.input_dim, "components": p.components(), "explained": p.explained(),
        })),
        "map": map.map(|m| serde_json::json!({
            "voxels": m.len(), "voxel_size": m.config().voxel, "fused_keyframes": m.fused_keyframes(),
            "skipped_unstable_points": m.skipped_unstable(), "memory_bytes": m.memory_bytes(),
            "dropped_voxels": m.dropped(),
            "failed_keyframes": builder.failures,
        })),
        "latency": {
            "read": percentiles(&mut read_ms),
            "track_non_keyframe": percentiles(&mut frame_ms),
            "track_keyframe": percentiles(&mut keyframe_ms),
            "keyframe_split": keyframe_split.summary(),
            "features": percentiles(&mut feature_ms),
        },
        "memory": memory.report(),
        "trajectory": "every frame (camera-to-world); keyframes.txt: the keyframes",
        "live_queries_answered": live.as_ref().map(|(_, a)| a.answered),
    });
    write_report(&opts.out, &report)?;
    if !tracker.initialised() {
        bail!(
            "{}: too short to track: {} frames made {keyframes} keyframe, the warm-up needs 2 \
             (a camera that moves by keyframe_flow = {} grid px, or a still one for \
             keyframe_still_gap = {} frames); {} holds the unsolved poses",
            opts.input,
            stamps.len(),
            tracker_config.keyframe_flow,
            tracker_config.keyframe_still_gap,
            opts.out.display()
        );
    }
    tracing::info!(
        "tracked {} frames ({} keyframes) at {:.1} FPS into {}; map: {} voxels",
        stamps.len(),
        keyframes,
        stamps.len() as f64 / seconds,
        opts.out.display(),
        map.map_or(0, |m| m.len())
    );
    Ok(report)
}
