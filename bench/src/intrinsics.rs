//! `rvipe-bench intrinsics`: calibration-free `rvipe run` on simulator scenes whose
//! camera has another field of view than the default prior's, over seeds: the focal
//! length's error against the truth, the σ `intrinsics.json` reports, and what
//! determined the estimate (the motion, the rotation check, or the prior kept because
//! the motion did not). The user's path: built-in descriptor features, no depth prior.

use anyhow::{Context, Result};
use rvipe_daemon::features::FeatureChoice;
use rvipe_daemon::outputs::IntrinsicsFile;
use rvipe_daemon::pipeline::{RunOptions, run};
use serde::{Deserialize, Serialize};

/// What the bench runs.
#[derive(Debug, Clone)]
pub struct IntrinsicsBench {
    /// Simulator scenes.
    pub scenes: Vec<String>,
    /// Horizontal fields of view of the simulated camera, degrees.
    pub fovs: Vec<f64>,
    /// Simulator seeds.
    pub seeds: Vec<u64>,
    /// Frames per run (the warm-up and the rotation check need about 100).
    pub frames: usize,
    /// The tracker's parameters of every run.
    pub tracker: rvipe_slam::tracker::TrackerConfig,
}

/// One run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IntrinsicsRow {
    /// Scene.
    pub scene: String,
    /// True horizontal field of view, degrees.
    pub fov_deg: f64,
    /// Seed.
    pub seed: u64,
    /// True focal length, pixels.
    pub true_fx: f64,
    /// Estimated focal length, pixels (null: the run failed).
    pub fx: Option<f64>,
    /// `fx / true_fx − 1`, percent.
    pub focal_error_pct: Option<f64>,
    /// Principal point error (the larger of x and y), percent of the image width.
    pub principal_point_error_pct: Option<f64>,
    /// Reported σ of `fx`, percent of `fx` (null: none reported).
    pub sigma_pct: Option<f64>,
    /// `|error| / σ` (null without a σ).
    pub error_in_sigma: Option<f64>,
    /// The larger over cx and cy of `|principal point error| / σ` (null without a σ).
    #[serde(default)]
    pub principal_point_error_in_sigma: Option<f64>,
    /// What determined the focal length (`intrinsics.json` `source`), or `failed`.
    pub source: String,
    /// Why the run failed (it then has no estimate).
    pub failure: Option<String>,
}

/// Median and worst `|focal error|` of a group of rows, percent.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ErrorSummary {
    /// Runs in the group.
    pub runs: usize,
    /// Median `|focal error|`, percent.
    pub median_pct: f64,
    /// Worst `|focal error|`, percent.
    pub worst_pct: f64,
}

/// `rvipe-bench intrinsics`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct IntrinsicsResult {
    /// Always `intrinsics`.
    pub bench: String,
    /// Frames per run.
    pub frames: usize,
    /// Every run.
    pub rows: Vec<IntrinsicsRow>,
    /// Runs whose focal length the motion or the rotation check determined.
    pub observed: Option<ErrorSummary>,
    /// Runs that kept the prior.
    pub prior: Option<ErrorSummary>,
    /// Runs that failed (no estimate: too few keyframes, an error).
    pub failed: usize,
    /// Share of runs with a σ whose error is within 3σ.
    pub within_3_sigma: f64,
    /// Share of runs with a principal-point σ whose error (both axes) is within 3σ.
    #[serde(default)]
    pub principal_point_within_3_sigma: Option<f64>,
}

fn summary<'a>(rows: impl Iterator<Item = &'a IntrinsicsRow>) -> Option<ErrorSummary> {
    let mut e: Vec<f64> = rows
        .filter_map(|r| r.focal_error_pct.map(f64::abs))
        .collect();
    if e.is_empty() {
        return None;
    }
    e.sort_by(f64::total_cmp);
    Some(ErrorSummary {
        runs: e.len(),
        median_pct: e[e.len() / 2],
        worst_pct: e[e.len() - 1],
    })
}

fn one_run(b: &IntrinsicsBench, scene: &str, fov: f64, seed: u64) -> Result<IntrinsicsRow> {
    let input = format!("sim:{scene}:seed={seed}:fov={fov}");
    let spec = rvipe_sim::SimSpec::parse(input.trim_start_matches("sim:"))?;
    let truth = spec.config().camera();
    let failed = |e: anyhow::Error| IntrinsicsRow {
        scene: scene.to_string(),
        fov_deg: fov,
        seed,
        true_fx: truth.fx,
        fx: None,
        focal_error_pct: None,
        principal_point_error_pct: None,
        sigma_pct: None,
        error_in_sigma: None,
        principal_point_error_in_sigma: None,
        source: "failed".into(),
        failure: Some(format!("{e:#}")),
    };
    let out = std::env::temp_dir().join(format!(
        "rvipe-bench-intrinsics-{}-{scene}-{fov}-{seed}",
        std::process::id()
    ));
    let mut opts = RunOptions::new(&input, &out);
    opts.frames = Some(b.frames);
    opts.existing = rvipe_daemon::out_dir::Existing::Replace;
    opts.features = FeatureChoice::Descriptor;
    opts.tracker = b.tracker;
    let ran = run(&opts);
    let file = out.join("intrinsics.json");
    let read = std::fs::read(&file);
    let _ = std::fs::remove_dir_all(&out);
    if let Err(e) = ran {
        return Ok(failed(e));
    }
    let k: IntrinsicsFile =
        serde_json::from_slice(&read?).with_context(|| file.display().to_string())?;
    let error = k.fx / truth.fx - 1.0;
    let pp = (k.cx - truth.cx).abs().max((k.cy - truth.cy).abs()) / k.width as f64;
    let sigma = k.fx_sigma.map(|s| s / k.fx);
    let pp_in_sigma = match (k.cx_sigma, k.cy_sigma) {
        (Some(sx), Some(sy)) => {
            Some(((k.cx - truth.cx).abs() / sx).max((k.cy - truth.cy).abs() / sy))
        }
        _ => None,
    };
    Ok(IntrinsicsRow {
        scene: scene.to_string(),
        fov_deg: fov,
        seed,
        true_fx: truth.fx,
        fx: Some(k.fx),
        focal_error_pct: Some(100.0 * error),
        principal_point_error_pct: Some(100.0 * pp),
        sigma_pct: sigma.map(|s| 100.0 * s),
        error_in_sigma: sigma.map(|s| error.abs() / s),
        principal_point_error_in_sigma: pp_in_sigma,
        source: k.source,
        failure: None,
    })
}

/// Runs every scene × field of view × seed; prints a row per run, returns the result.
pub fn intrinsics(b: &IntrinsicsBench) -> Result<IntrinsicsResult> {
    println!(
        "scene                 fov  seed   true fx      fx   focal err  pp err    σ      err/σ  pp err/σ  source"
    );
    let mut rows = Vec::new();
    for scene in &b.scenes {
        for &fov in &b.fovs {
            for &seed in &b.seeds {
                let r = one_run(b, scene, fov, seed)?;
                let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
                println!(
                    "{:20} {:4.0} {:5} {:9.1} {:>7} {:>9}% {:>6}% {:>6}% {:>7} {:>9}  {}{}",
                    r.scene,
                    r.fov_deg,
                    r.seed,
                    r.true_fx,
                    opt(r.fx),
                    opt(r.focal_error_pct),
                    opt(r.principal_point_error_pct),
                    opt(r.sigma_pct),
                    opt(r.error_in_sigma),
                    opt(r.principal_point_error_in_sigma),
                    r.source,
                    r.failure
                        .as_deref()
                        .map_or(String::new(), |f| format!(": {f}"))
                );
                rows.push(r);
            }
        }
    }
    let with_sigma: Vec<f64> = rows.iter().filter_map(|r| r.error_in_sigma).collect();
    let within = with_sigma.iter().filter(|&&k| k <= 3.0).count();
    let pp: Vec<f64> = rows
        .iter()
        .filter_map(|r| r.principal_point_error_in_sigma)
        .collect();
    let pp_within =
        (!pp.is_empty()).then(|| pp.iter().filter(|&&k| k <= 3.0).count() as f64 / pp.len() as f64);
    Ok(IntrinsicsResult {
        bench: "intrinsics".into(),
        frames: b.frames,
        observed: summary(
            rows.iter()
                .filter(|r| r.source != "prior" && r.failure.is_none()),
        ),
        prior: summary(rows.iter().filter(|r| r.source == "prior")),
        failed: rows.iter().filter(|r| r.failure.is_some()).count(),
        within_3_sigma: within as f64 / with_sigma.len().max(1) as f64,
        principal_point_within_3_sigma: pp_within,
        rows,
    })
}
