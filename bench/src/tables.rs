//! The tables of `docs/numbers.md`, one per kind of bench result, written from the typed
//! results `rvipe-bench report` saved, with the medians and worsts over seeds they show.

use crate::dynamic::DynamicResult;
use crate::intrinsics::IntrinsicsResult;
use crate::results::{AccuracyResult, AccuracyRow, PipelineResult};
use crate::semantic::SemanticResult;
use anyhow::Result;
use std::fmt::Write as _;

/// Median and largest of `v` (the worst, for errors).
fn median_max(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => (f64::NAN, f64::NAN),
        n if n % 2 == 1 => (v[n / 2], v[n - 1]),
        n => (0.5 * (v[n / 2 - 1] + v[n / 2]), v[n - 1]),
    }
}

/// Median and worst (largest magnitude, signed) of `v`.
fn median_worst_signed(v: &[f64]) -> (f64, f64) {
    let (median, _) = median_max(&mut v.to_vec());
    let worst = v
        .iter()
        .copied()
        .fold(0.0, |w: f64, x| if x.abs() > w.abs() { x } else { w });
    (median, worst)
}

/// The distinct values of `keys`, in their first order (a table's row groups).
fn distinct<K: PartialEq>(keys: impl Iterator<Item = K>) -> Vec<K> {
    let mut seen = Vec::new();
    for k in keys {
        if !seen.contains(&k) {
            seen.push(k);
        }
    }
    seen
}

/// The distinct seeds of a table's rows, in order, comma separated.
fn seed_list(seeds: impl Iterator<Item = u64>) -> String {
    let mut seeds: Vec<u64> = seeds.collect();
    seeds.sort_unstable();
    seeds.dedup();
    seeds
        .iter()
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

/// The accuracy table: per scene, median / worst ATE, focal error and drift (with the
/// oracle depth prior's columns where `prior`).
pub fn accuracy_table(t: &mut String, a: &AccuracyResult, prior: bool) -> Result<()> {
    writeln!(
        t,
        "{}×{}, {} frames, features `{}`, seeds {}; Sim(3) ATE RMSE of every frame in cm, the focal length's error against the truth in %, the largest orientation drift from the first frame in degrees. Median / worst over the seeds.\n",
        a.width,
        a.height,
        a.frames,
        a.features,
        seed_list(a.rows.iter().map(|r| r.seed))
    )?;
    let head = if prior {
        "| scene | ATE cm | focal error % | drift ° | keyframes | FPS | with the SIMULATED oracle depth prior: SE(3) ATE cm | Sim(3) scale |\n|---|---|---|---|---|---|---|---|"
    } else {
        "| scene | ATE cm | focal error % | drift ° | keyframes | FPS |\n|---|---|---|---|---|---|"
    };
    writeln!(t, "{head}")?;
    for scene in distinct(a.rows.iter().map(|r| r.scene.clone())) {
        let rows: Vec<&AccuracyRow> = a.rows.iter().filter(|r| r.scene == scene).collect();
        let col = |f: fn(&AccuracyRow) -> f64| rows.iter().map(|r| f(r)).collect::<Vec<f64>>();
        let (ate, ate_worst) = median_max(&mut col(|r| 100.0 * r.ate_sim3_m));
        let (focal, focal_worst) = median_worst_signed(&col(|r| r.focal_error_pct));
        let (drift, drift_worst) = median_max(&mut col(|r| r.rotation_drift_max_deg));
        let (keyframes, _) = median_max(&mut col(|r| r.keyframes as f64));
        let (fps, _) = median_max(&mut col(|r| r.fps));
        write!(
            t,
            "| {scene} | {ate:.2} / {ate_worst:.2} | {focal:+.1} / {focal_worst:+.1} | {drift:.2} / {drift_worst:.2} | {keyframes:.0} | {fps:.1} |"
        )?;
        if prior {
            let p: Vec<_> = rows
                .iter()
                .filter_map(|r| r.with_oracle_depth.as_ref())
                .collect();
            let (se3, se3_worst) =
                median_max(&mut p.iter().map(|p| 100.0 * p.ate_se3_m).collect::<Vec<_>>());
            let (scale, _) = median_max(&mut p.iter().map(|p| p.sim3_scale).collect::<Vec<_>>());
            write!(t, " {se3:.2} / {se3_worst:.2} | {scale:.3} |")?;
        }
        writeln!(t)?;
    }
    Ok(())
}

/// The daemon's table: per camera rate, frames posed and dropped, latencies, ATE.
pub fn pipeline_table(t: &mut String, p: &PipelineResult) -> Result<()> {
    writeln!(
        t,
        "`{}`, features `{}`, {} frames published per run; `rvipe run` on the same input: {:.1} FPS.\n",
        p.input, p.features, p.frames, p.single_process_fps
    )?;
    writeln!(
        t,
        "| rate Hz | mapping | tracked | with a pose in `trajectory.txt` | dropped before the backend | stale | dropped by the mapping thread | keyframes deferred | capture → pose p50 / p99 ms | keyframe work p50 / p99 ms | keyframes | ATE cm |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    let ms = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.0}"));
    for r in &p.rates {
        writeln!(
            t,
            "| {} | {} | {} of {} | {} | {} | {} | {} | {} | {} / {} | {} / {} | {} | {} |",
            r.rate,
            r.mapping,
            r.tracked,
            p.frames,
            r.poses.map_or("–".into(), |n| n.to_string()),
            r.dropped,
            r.stale,
            r.mapping_dropped,
            r.deferred_keyframes,
            ms(r.capture_to_pose_p50_ms),
            ms(r.capture_to_pose_p99_ms),
            ms(r.keyframe_work_p50_ms),
            ms(r.keyframe_work_p99_ms),
            r.keyframes,
            r.ate_sim3_m
                .map_or("–".into(), |a| format!("{:.2}", 100.0 * a)),
        )?;
    }
    Ok(())
}

/// The intrinsics table: per scene and field of view, the focal error, σ and what
/// determined the estimate.
pub fn intrinsics_table(t: &mut String, r: &IntrinsicsResult) -> Result<()> {
    let seeds = seed_list(r.rows.iter().map(|r| r.seed));
    writeln!(
        t,
        "640×480, {} frames, features `descriptor`, seeds {}, the simulated camera's horizontal field of view as given (the prior: 60°); the focal length's error against the truth in %, median / worst over the seeds; σ: the reported one, median; what determined the estimate, runs of each.\n",
        r.frames, seeds
    )?;
    writeln!(
        t,
        "| scene | fov ° | focal error % | σ % | motion | rotation | lines | prior | failed |\n|---|---|---|---|---|---|---|---|---|"
    )?;
    for (scene, fov) in distinct(r.rows.iter().map(|x| (x.scene.clone(), x.fov_deg))) {
        let rows: Vec<_> = r
            .rows
            .iter()
            .filter(|x| x.scene == scene && x.fov_deg == fov)
            .collect();
        let errors: Vec<f64> = rows.iter().filter_map(|x| x.focal_error_pct).collect();
        let (median, worst) = median_worst_signed(&errors);
        let mut sigmas: Vec<f64> = rows.iter().filter_map(|x| x.sigma_pct).collect();
        let sigma = match median_max(&mut sigmas).0 {
            s if s.is_nan() => "–".to_string(),
            s => format!("{s:.1}"),
        };
        let count = |source: &str| rows.iter().filter(|x| x.source == source).count();
        writeln!(
            t,
            "| {scene} | {fov:.0} | {median:+.1} / {worst:+.1} | {sigma} | {} | {} | {} | {} | {} |",
            count("motion"),
            count("rotation"),
            count("lines"),
            count("prior"),
            count("failed")
        )?;
    }
    let line = |s: &Option<crate::intrinsics::ErrorSummary>| {
        s.as_ref().map_or("none".to_string(), |s| {
            format!(
                "{} runs, |error| median {:.1} %, worst {:.1} %",
                s.runs, s.median_pct, s.worst_pct
            )
        })
    };
    writeln!(
        t,
        "\nDetermined by the motion, the rotation check or the lines: {}. The prior kept: {}. Failed (no estimate): {}. Runs with a σ whose error lies within 3σ: {:.0} %.",
        line(&r.observed),
        line(&r.prior),
        r.failed,
        100.0 * r.within_3_sigma
    )?;
    if let Some(share) = r.principal_point_within_3_sigma {
        writeln!(
            t,
            "\nRuns whose principal point lies within 3σ of the truth on both axes (`cx_sigma`, `cy_sigma`): {:.0} %.",
            100.0 * share
        )?;
    }
    Ok(())
}

/// The moving-objects table: per scene and signal, ATE, drift, FPS and the masks' quality.
pub fn dynamic_table(t: &mut String, r: &DynamicResult) -> Result<()> {
    let seeds = seed_list(r.rows.iter().map(|r| r.seed));
    writeln!(
        t,
        "640×480, {} frames, features `descriptor`, the true intrinsics given, seeds {} (0, 1 and 7–12 tuned the signal); Sim(3) ATE in cm, median / worst over the seeds; the worst RMS orientation drift; the masks' precision and recall against the simulator's moving objects, medians.\n",
        r.frames, seeds
    )?;
    writeln!(
        t,
        "| scene | signal | ATE cm | rotation drift ° | FPS | mask precision | mask recall |\n|---|---|---|---|---|---|---|"
    )?;
    let opt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.2}"));
    for s in &r.summary {
        writeln!(
            t,
            "| {} | {} | {:.2} / {:.2} | {:.2} | {:.1} | {} | {} |",
            s.scene,
            if s.dynamic_cells { "on" } else { "off" },
            100.0 * s.ate_median_m,
            100.0 * s.ate_worst_m,
            s.rotation_worst_deg,
            s.fps_median,
            opt(s.precision_median),
            opt(s.recall_median),
        )?;
    }
    Ok(())
}

/// The semantic map's table: per scene and depth prior, the est/GT mIoU ratio, person
/// shares, ATE and the share of the map at the right depth.
pub fn semantic_table(t: &mut String, r: &SemanticResult) -> Result<()> {
    let seeds = seed_list(r.rows.iter().map(|r| r.seed));
    writeln!(
        t,
        "{}×{}, {} frames, no calibration, `rvipe run`'s defaults with {} as the features of both the tracker and the map, seeds {}; the map fused at the estimated poses scored against the one fused at the true poses (RayFronts protocol, mIoU with the background class): their ratio, median / worst over the seeds; the share of the map's voxels labelled person in points, medians, and the worst gap between the two; the keyframes' ATE under the map's alignment; the share of the map's visible voxels whose true depth lies within ±10 % of the scaled map's, median (– where the run predates that measure). Targets: ratio ≥ {:.2} without a prior, ≥ {:.2} with the oracle's, person share within {:.0} point.\n",
        r.size[0],
        r.size[1],
        r.frames,
        r.embeddings,
        seeds,
        r.targets.ratio_miou_none,
        r.targets.ratio_miou_oracle,
        100.0 * r.targets.person_share
    )?;
    writeln!(
        t,
        "| scene | depth prior | mIoU ratio | mIoU at the true poses | person share true / estimated poses, points | worst person gap, points | ATE cm | depth within ±10 %, % | not evaluated |\n|---|---|---|---|---|---|---|---|---|"
    )?;
    let groups = distinct(
        r.rows
            .iter()
            .map(|x| (x.scene.as_str(), x.depth_prior.as_str())),
    );
    for (scene, prior) in groups {
        let rows: Vec<_> = r
            .rows
            .iter()
            .filter(|x| x.scene == scene && x.depth_prior == prior)
            .collect();
        let estimated: Vec<_> = rows
            .iter()
            .filter_map(|x| x.estimated.as_ref().map(|e| (*x, e)))
            .collect();
        let mut ratios: Vec<f64> = estimated.iter().map(|(_, e)| e.ratio_miou).collect();
        let (ratio, _) = median_max(&mut ratios);
        let ratio_worst = ratios.iter().copied().fold(f64::NAN, f64::min);
        let (miou_gt, _) = median_max(&mut rows.iter().map(|x| x.miou_gt).collect::<Vec<_>>());
        let (share_gt, _) = median_max(
            &mut estimated
                .iter()
                .map(|(x, _)| 100.0 * x.person_share_gt)
                .collect::<Vec<_>>(),
        );
        let (share, _) = median_max(
            &mut estimated
                .iter()
                .map(|(_, e)| 100.0 * e.person_share)
                .collect::<Vec<_>>(),
        );
        let (_, gap_worst) = median_max(
            &mut estimated
                .iter()
                .map(|(x, e)| 100.0 * (e.person_share - x.person_share_gt).abs())
                .collect::<Vec<_>>(),
        );
        let (ate, ate_worst) = median_max(
            &mut estimated
                .iter()
                .filter_map(|(_, e)| e.ate_m.map(|a| 100.0 * a))
                .collect::<Vec<_>>(),
        );
        let mut depth: Vec<f64> = estimated
            .iter()
            .filter_map(|(_, e)| e.depth_within_10pct.map(|d| 100.0 * d))
            .collect();
        let depth = match median_max(&mut depth).0 {
            d if d.is_nan() => "–".to_string(),
            d => format!("{d:.0}"),
        };
        writeln!(
            t,
            "| {scene} | {prior} | {ratio:.2} / {ratio_worst:.2} | {miou_gt:.3} | {share_gt:.2} / {share:.2} | {gap_worst:.2} | {ate:.2} / {ate_worst:.2} | {depth} | {} of {} |",
            rows.len() - estimated.len(),
            rows.len()
        )?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn medians_and_worsts() {
        assert_eq!(median_max(&mut [3.0, 1.0, 2.0]), (2.0, 3.0));
        assert_eq!(median_max(&mut [4.0, 1.0, 2.0, 3.0]), (2.5, 4.0));
        assert_eq!(median_worst_signed(&[1.0, -5.0, 2.0]), (1.0, -5.0));
    }
}
