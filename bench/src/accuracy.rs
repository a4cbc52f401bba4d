//! `rvipe-bench accuracy`: `rvipe run` on the simulator scenes with each robust kernel,
//! one table. Per run: ATE (Sim(3) RMSE, the project's evaluator) of the full-rate
//! trajectory and of its keyframes (and the keyframes' under the full-rate
//! trajectory's alignment, `kf@full`: a fit to a few keyframes absorbs part of their
//! error), FPS, the focal length's error against the
//! simulator's true intrinsics, the intrinsics floor (`K floor`: the Sim(3) ATE a tracker
//! exact but for the run's intrinsics leaves a camera that keeps its first orientation,
//! `eval::at_intrinsics` — for a camera that translates without turning, what neither
//! flow nor a metric depth prior can remove), the largest orientation drift from the first frame
//! (which ATE does not see where the camera turns in place); per scene one more run
//! with the SIMULATED oracle depth as the keyframes' prior (the first kernel): SE(3)
//! and Sim(3) ATE, the trajectory's scale against metric, the map's against the prior
//! (`Tracker::prior_scales`: a camera turning in place has no trajectory scale to
//! speak of) and the drift. Features as
//! asked (by default the pipeline's for `sim:` inputs: the SIMULATED MiniLM oracle when
//! installed).

use crate::results::{AccuracyResult, AccuracyRow, PriorRow, finite};
use anyhow::Result;
use rvipe_daemon::depth_prior::DepthChoice;
use rvipe_daemon::features::FeatureChoice;
use rvipe_daemon::outputs::read_keyframe_trajectory;
use rvipe_daemon::pipeline::{RunOptions, run};
use rvipe_eval::{Alignment, at_intrinsics, ate_under, evaluate};
use rvipe_sim::{SceneName, SimConfig, Simulator};
use std::path::Path;

/// What the table runs.
#[derive(Debug, Clone)]
pub struct AccuracyBench {
    pub scenes: Vec<String>,
    /// Simulator seeds: each scene runs once per seed.
    pub seeds: Vec<u64>,
    pub kernels: Vec<String>,
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    /// Keyframe threshold at 640 pixels of width (scaled with the width).
    pub keyframe_flow: f32,
    /// Keyframe features.
    pub features: FeatureChoice,
    /// Each scene once more with the SIMULATED oracle depth prior (the first kernel).
    pub prior: bool,
    /// The tracker's parameters (the keyframe threshold and the prior's agreement
    /// residual then scaled to the width).
    pub tracker: rvipe_slam::tracker::TrackerConfig,
    /// Model manifest (`rvipe run --models`).
    pub models: Option<std::path::PathBuf>,
}

/// One run's figures.
struct RunFigures {
    keyframes_made: usize,
    full: f64,
    keyframes: f64,
    /// The keyframes' ATE under the full-rate trajectory's Sim(3) alignment.
    keyframes_under_full: f64,
    fps: f64,
    focal_error_pct: f64,
    /// The Sim(3) ATE a tracker exact but for the run's intrinsics leaves a camera that
    /// keeps its first orientation (`eval::at_intrinsics`).
    intrinsics_floor: f64,
    se3: f64,
    scale: f64,
    /// The map's median disparity over a metric prior's (`report.json` `prior_scale`).
    map_scale: f64,
    /// Largest orientation drift from the first frame, degrees.
    drift_deg: f64,
}

/// `opts`'s tracker for images `width` pixels wide: the keyframe threshold
/// `keyframes.flow` (grid pixels at 640 pixels of width) and the prior's agreement
/// residual scaled with the width, as `config/default.toml` says.
pub fn scale_to_width(opts: &mut RunOptions, keyframe_flow: f32, width: usize) {
    opts.tracker.keyframes.flow = keyframe_flow * width as f32 / 640.0;
    opts.tracker.priors.agreement_px *= width as f64 / 640.0;
}

fn one_run(
    b: &AccuracyBench,
    (scene, seed): (&str, u64),
    kernel: &str,
    depth: DepthChoice,
    out: &Path,
) -> Result<RunFigures> {
    let input = format!("sim:{scene}:{}x{}:seed={seed}", b.width, b.height);
    let mut opts = RunOptions::new(&input, out);
    opts.frames = Some(b.frames);
    opts.existing = rvipe_daemon::out_dir::Existing::Replace;
    opts.kernel = kernel.to_string();
    opts.depth = depth;
    opts.features = b.features;
    opts.tracker = b.tracker;
    opts.models.clone_from(&b.models);
    scale_to_width(&mut opts, b.keyframe_flow, b.width);
    let report = run(&opts)?;
    let gt = rvipe_formats::tum::read_trajectory(&out.join("groundtruth.txt"))?;
    let full = rvipe_formats::tum::read_trajectory(&out.join("trajectory.txt"))?;
    let keyframes = read_keyframe_trajectory(out)?;
    let sim3 = evaluate(&gt, &full, Alignment::Sim3, 1e-4)?;
    let se3 = evaluate(&gt, &full, Alignment::Se3, 1e-4)?;
    let kf = evaluate(&gt, &keyframes, Alignment::Sim3, 1e-4).map_or(f64::NAN, |e| e.ate_m.rmse);
    let kf_under_full =
        ate_under(&gt, &keyframes, &sim3.alignment, 1e-4).map_or(f64::NAN, |e| e.rmse);
    let k: rvipe_daemon::outputs::IntrinsicsFile =
        serde_json::from_slice(&std::fs::read(out.join("intrinsics.json"))?)?;
    let truth = Simulator::new(SimConfig {
        width: b.width,
        height: b.height,
        ..SimConfig::new(scene.parse::<SceneName>()?)
    })?
    .intrinsics();
    let fx = k.fx;
    let estimated = rvipe_calib::Pinhole::new(k.fx, k.fy, k.cx, k.cy);
    let floor = evaluate(
        &gt,
        &at_intrinsics(&gt, &truth, &estimated),
        Alignment::Sim3,
        1e-4,
    )?;
    Ok(RunFigures {
        keyframes_made: report.keyframes,
        full: sim3.ate_m.rmse,
        keyframes: kf,
        keyframes_under_full: kf_under_full,
        fps: report.fps,
        focal_error_pct: 100.0 * (fx / truth.fx - 1.0),
        intrinsics_floor: floor.ate_m.rmse,
        se3: se3.ate_m.rmse,
        scale: sim3.alignment.scale,
        map_scale: report
            .tracking
            .and_then(|t| t.prior_scale)
            .map_or(f64::NAN, |s| s.median),
        drift_deg: sim3.rotation_drift_deg.max,
    })
}

/// Runs the table; returns its rows.
pub fn accuracy(b: &AccuracyBench) -> Result<AccuracyResult> {
    let root = std::env::temp_dir().join(format!("rvipe-bench-accuracy-{}", std::process::id()));
    let mut rows = Vec::new();
    println!(
        "scene                seed kernel      ATE full  ATE kf   full/kf  kf@full   FPS   focal err  K floor  rot drift | with oracle depth: SE(3)   Sim(3)   scale  map scale  rot drift"
    );
    for scene in &b.scenes {
        for &seed in &b.seeds {
            for (k, kernel) in b.kernels.iter().enumerate() {
                let out = root.join(format!("{scene}-{seed}")).join(kernel);
                let r = one_run(b, (scene, seed), kernel, DepthChoice::None, &out)?;
                let prior = if k == 0 && b.prior {
                    let out = root
                        .join(format!("{scene}-{seed}"))
                        .join(format!("{kernel}-depth"));
                    Some(one_run(
                        b,
                        (scene, seed),
                        kernel,
                        DepthChoice::Oracle,
                        &out,
                    )?)
                } else {
                    None
                };
                print_row(scene, seed, kernel, &r, prior.as_ref());
                rows.push(row_of(scene, seed, kernel, &r, prior.as_ref()));
            }
        }
    }
    let _ = std::fs::remove_dir_all(&root);
    Ok(AccuracyResult {
        bench: "accuracy".into(),
        features: format!("{:?}", b.features).to_lowercase(),
        frames: b.frames,
        width: b.width,
        height: b.height,
        rows,
    })
}

fn print_row(scene: &str, seed: u64, kernel: &str, r: &RunFigures, prior: Option<&RunFigures>) {
    let tail = prior.map_or(String::new(), |p| {
        format!(
            "{:>26.4} {:>8.4} {:>7.3} {:>10.3} {:>8.2}°",
            p.se3, p.full, p.scale, p.map_scale, p.drift_deg
        )
    });
    println!(
        "{scene:<20} {seed:>4} {kernel:<10} {:>8.4} {:>8.4} {:>8.2} {:>8.4} {:>6.1} {:>+8.1}% {:>8.4} {:>8.2}° |{tail}",
        r.full,
        r.keyframes,
        r.full / r.keyframes,
        r.keyframes_under_full,
        r.fps,
        r.focal_error_pct,
        r.intrinsics_floor,
        r.drift_deg
    );
}

fn row_of(
    scene: &str,
    seed: u64,
    kernel: &str,
    r: &RunFigures,
    prior: Option<&RunFigures>,
) -> AccuracyRow {
    AccuracyRow {
        scene: scene.to_string(),
        seed,
        kernel: kernel.to_string(),
        keyframes: r.keyframes_made,
        ate_sim3_m: r.full,
        ate_sim3_keyframes_m: finite(r.keyframes),
        ate_keyframes_under_full_alignment_m: finite(r.keyframes_under_full),
        fps: r.fps,
        focal_error_pct: r.focal_error_pct,
        intrinsics_floor_sim3_m: r.intrinsics_floor,
        rotation_drift_max_deg: r.drift_deg,
        with_oracle_depth: prior.map(|p| PriorRow {
            ate_se3_m: p.se3,
            ate_sim3_m: p.full,
            sim3_scale: p.scale,
            map_scale_vs_prior: finite(p.map_scale),
            fps: p.fps,
            focal_error_pct: p.focal_error_pct,
            rotation_drift_max_deg: p.drift_deg,
        }),
    }
}
