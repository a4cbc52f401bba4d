//! `rvipe-bench dynamic`: the user's path (built-in descriptor features, the true
//! intrinsics given, no depth prior) on scenes where something moves near the camera,
//! over seeds, with the dynamic-region signal off and on side by side: per run the
//! Sim(3) ATE, the rotation drift, FPS and, with the signal, its masks' precision and
//! recall against the simulator's moving objects; per scene the median and worst.

use anyhow::{Context, Result};
use rvipe_daemon::features::FeatureChoice;
use rvipe_daemon::pipeline::{RunOptions, run};
use rvipe_eval::{Alignment, evaluate};
use rvipe_sim::render::Image;
use rvipe_sim::{SimSpec, Simulator};
use rvipe_slam::tracker::GRID_CELL_PX;
use rvipe_slam::tracker::dynamic::DYNAMIC_ABOVE;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// What the bench runs.
#[derive(Debug, Clone)]
pub struct DynamicBench {
    /// Simulator scenes.
    pub scenes: Vec<String>,
    /// Simulator seeds.
    pub seeds: Vec<u64>,
    /// Frames per run.
    pub frames: usize,
    /// The tracker's parameters (`ba.dynamic_cells` set per column).
    pub tracker: rvipe_slam::tracker::TrackerConfig,
}

/// One run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DynamicRow {
    /// Scene.
    pub scene: String,
    /// Seed.
    pub seed: u64,
    /// Whether the dynamic-region signal weighed the cells.
    pub dynamic_cells: bool,
    /// Sim(3) ATE RMSE of every frame, metres.
    pub ate_sim3_m: f64,
    /// RMS orientation drift from the first frame after alignment, degrees.
    pub rotation_drift_rms_deg: f64,
    /// Frames tracked per second.
    pub fps: f64,
    /// Keyframes made.
    pub keyframes: usize,
    /// Of the cells the signal excluded, the share on a moving object (null: none
    /// excluded, or the signal off).
    pub mask_precision: Option<f64>,
    /// Of the cells on a moving object, the share the signal excluded (null: none moving
    /// in the retired keyframes, or the signal off).
    pub mask_recall: Option<f64>,
}

/// Median and worst of a scene's runs in one column.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DynamicSummary {
    /// Scene.
    pub scene: String,
    /// Whether the signal was on.
    pub dynamic_cells: bool,
    /// Runs.
    pub runs: usize,
    /// Median Sim(3) ATE, metres.
    pub ate_median_m: f64,
    /// Worst Sim(3) ATE, metres.
    pub ate_worst_m: f64,
    /// Worst RMS rotation drift, degrees.
    pub rotation_worst_deg: f64,
    /// Median FPS.
    pub fps_median: f64,
    /// Median mask precision (null: signal off).
    pub precision_median: Option<f64>,
    /// Median mask recall (null: signal off).
    pub recall_median: Option<f64>,
}

/// `rvipe-bench dynamic`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DynamicResult {
    /// Always `dynamic`.
    pub bench: String,
    /// Frames per run.
    pub frames: usize,
    /// Every run.
    pub rows: Vec<DynamicRow>,
    /// Per scene and column.
    pub summary: Vec<DynamicSummary>,
}

/// Precision and recall of the masks in `out/masks/` against the moving objects of the
/// simulation `spec` (a cell is moving when most of its pixels are).
fn mask_scores(spec: &SimSpec, out: &Path) -> Result<(Option<f64>, Option<f64>)> {
    let config = spec.config();
    let mut sim = Simulator::new(config)?;
    let mut image = Image::new(config.width, config.height);
    let (mut hits, mut called, mut moving) = (0usize, 0usize, 0usize);
    let dir = out.join("masks");
    let entries = std::fs::read_dir(&dir).with_context(|| dir.display().to_string())?;
    let cell = GRID_CELL_PX as usize;
    let limit = (DYNAMIC_ABOVE * 255.0).round() as u8;
    for entry in entries {
        let path = entry?.path();
        let stamp: f64 = path
            .file_stem()
            .and_then(|s| s.to_str())
            .and_then(|s| s.parse().ok())
            .with_context(|| format!("mask name {}", path.display()))?;
        let t = stamp - rvipe_sim::START_US as f64 * 1e-6;
        let index = (t * config.fps).round() as usize;
        let mask = rvipe_formats::tum::read_u8(&path)?;
        sim.render(index, &mut image);
        let time = sim.time_s(index);
        let (gw, gh) = (mask.width / cell, mask.height / cell);
        for (gy, gx) in (0..gh).flat_map(|y| (0..gw).map(move |x| (y, x))) {
            let mut on = 0;
            for y in gy * cell..(gy + 1) * cell {
                for x in gx * cell..(gx + 1) * cell {
                    let id = image.instance_id[y * image.width + x];
                    on += usize::from(sim.world().is_moving(id, time));
                }
            }
            let truth = 2 * on > cell * cell;
            let flagged = mask.data[gy * cell * mask.width + gx * cell] >= limit;
            hits += usize::from(truth && flagged);
            called += usize::from(flagged);
            moving += usize::from(truth);
        }
    }
    let share = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
    Ok((share(hits, called), share(hits, moving)))
}

fn one_run(b: &DynamicBench, scene: &str, seed: u64, dynamic: bool) -> Result<DynamicRow> {
    let input = format!("sim:{scene}:seed={seed}");
    let spec = SimSpec::parse(input.trim_start_matches("sim:"))?;
    let k = spec.config().camera();
    let out = std::env::temp_dir().join(format!(
        "rvipe-bench-dynamic-{}-{scene}-{seed}-{dynamic}",
        std::process::id()
    ));
    let mut opts = RunOptions::new(&input, &out);
    opts.frames = Some(b.frames);
    opts.existing = rvipe_daemon::out_dir::Existing::Replace;
    opts.features = FeatureChoice::Descriptor;
    opts.debug_masks = dynamic;
    opts.tracker = b.tracker;
    opts.tracker.calibration.intrinsics = Some(k);
    opts.tracker.ba.dynamic_cells = dynamic;
    let result = (|| {
        let report = run(&opts)?;
        let gt = rvipe_formats::tum::read_trajectory(&out.join("groundtruth.txt"))?;
        let est = rvipe_formats::tum::read_trajectory(&out.join("trajectory.txt"))?;
        let e = evaluate(&gt, &est, Alignment::Sim3, 1e-4)?;
        let (precision, recall) = if dynamic {
            mask_scores(&spec, &out)?
        } else {
            (None, None)
        };
        Ok(DynamicRow {
            scene: scene.to_string(),
            seed,
            dynamic_cells: dynamic,
            ate_sim3_m: e.ate_m.rmse,
            rotation_drift_rms_deg: e.rotation_drift_deg.rmse,
            fps: report.fps,
            keyframes: report.keyframes,
            mask_precision: precision,
            mask_recall: recall,
        })
    })();
    let _ = std::fs::remove_dir_all(&out);
    result
}

fn median(mut v: Vec<f64>) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied()
}

fn summarise(scene: &str, dynamic: bool, rows: &[DynamicRow]) -> DynamicSummary {
    let rows: Vec<&DynamicRow> = rows
        .iter()
        .filter(|r| r.scene == scene && r.dynamic_cells == dynamic)
        .collect();
    let of = |f: fn(&DynamicRow) -> f64| rows.iter().map(|r| f(r)).collect::<Vec<_>>();
    let worst = |v: Vec<f64>| v.into_iter().fold(f64::NAN, f64::max);
    DynamicSummary {
        scene: scene.to_string(),
        dynamic_cells: dynamic,
        runs: rows.len(),
        ate_median_m: median(of(|r| r.ate_sim3_m)).unwrap_or(f64::NAN),
        ate_worst_m: worst(of(|r| r.ate_sim3_m)),
        rotation_worst_deg: worst(of(|r| r.rotation_drift_rms_deg)),
        fps_median: median(of(|r| r.fps)).unwrap_or(f64::NAN),
        precision_median: median(rows.iter().filter_map(|r| r.mask_precision).collect()),
        recall_median: median(rows.iter().filter_map(|r| r.mask_recall).collect()),
    }
}

/// Runs every scene × seed with the signal off and on; prints a row per run and a
/// summary per scene, returns the result.
pub fn dynamic(b: &DynamicBench) -> Result<DynamicResult> {
    let opt = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.2}"));
    println!("scene            seed  signal  ATE cm   rot drift°   FPS   kf  precision recall");
    let mut rows = Vec::new();
    for scene in &b.scenes {
        for &seed in &b.seeds {
            for dynamic in [false, true] {
                let r = one_run(b, scene, seed, dynamic)?;
                println!(
                    "{:16} {:4}  {:6} {:7.2} {:10.2} {:7.1} {:4} {:>9} {:>6}",
                    r.scene,
                    r.seed,
                    if dynamic { "on" } else { "off" },
                    100.0 * r.ate_sim3_m,
                    r.rotation_drift_rms_deg,
                    r.fps,
                    r.keyframes,
                    opt(r.mask_precision),
                    opt(r.mask_recall),
                );
                rows.push(r);
            }
        }
    }
    println!(
        "scene            signal  runs  ATE median cm  worst cm  rot worst°  FPS  precision recall"
    );
    let mut summary = Vec::new();
    for scene in &b.scenes {
        for dynamic in [false, true] {
            let s = summarise(scene, dynamic, &rows);
            println!(
                "{:16} {:6} {:5} {:13.2} {:9.2} {:10.2} {:5.1} {:>9} {:>6}",
                s.scene,
                if dynamic { "on" } else { "off" },
                s.runs,
                100.0 * s.ate_median_m,
                100.0 * s.ate_worst_m,
                s.rotation_worst_deg,
                s.fps_median,
                opt(s.precision_median),
                opt(s.recall_median),
            );
            summary.push(s);
        }
    }
    Ok(DynamicResult {
        bench: "dynamic".into(),
        frames: b.frames,
        rows,
        summary,
    })
}
