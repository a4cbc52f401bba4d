//! `rvipe-bench flow`: the built-in flow operator on real pairs with ground truth, as
//! the tracker runs it and with `AlignerConfig::structure_fill`.

use anyhow::{Result, anyhow};
use rvipe_slam::flow::{AlignerConfig, FlowField, FlowOperator, PatchAligner};
use rvipe_tests::datasets::{
    FlowPair, castle_simu, middlebury_motorcycle, pyramids_and_prior, score,
};
use std::time::Instant;

/// OpenCV's DIS on Castle-simu 10 → 12: median end-point error (px), the reference.
pub const DIS_CASTLE_MEDIAN_PX: f64 = 0.76;

/// Timed runs per pair (the median is reported).
const RUNS: usize = 7;

/// Runs the operator on `pair` from a zero-flow prior, with or without
/// `AlignerConfig::structure_fill`; returns the JSON row.
pub fn run_pair(pair: &FlowPair, levels: usize, structure_fill: bool) -> Result<serde_json::Value> {
    let (a, b, prior) = pyramids_and_prior(pair, levels).map_err(|e| anyhow!("{e}"))?;
    let mut op = PatchAligner::new(AlignerConfig {
        top_level: levels - 1,
        structure_fill,
        ..AlignerConfig::default()
    });
    let mut field = FlowField::default();
    op.flow(&a, &b, &prior, &mut field)?; // warm-up
    // The median of several runs: one run's time varies by a third on a shared machine.
    let mut times = Vec::with_capacity(RUNS);
    for _ in 0..RUNS {
        let t = Instant::now();
        op.flow(&a, &b, &prior, &mut field)?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    let ms = times[RUNS / 2];
    let s = score(pair, &field.target, &field.weight);
    println!(
        "flow {}{}: {} cells (mean motion {:.1} px): median EPE {:.3} px, mean {:.3} px; confident {} cells: median {:.3}, mean {:.3}; {ms:.1} ms",
        pair.name,
        if structure_fill {
            " (structure fill)"
        } else {
            ""
        },
        s.cells,
        s.mean_motion_px,
        s.median_px,
        s.mean_px,
        s.confident,
        s.confident_median_px,
        s.confident_mean_px
    );
    Ok(serde_json::json!({
        "pair": pair.name, "structure_fill": structure_fill, "cells": s.cells, "mean_motion_px": s.mean_motion_px,
        "median_epe_px": s.median_px, "mean_epe_px": s.mean_px,
        "confident_cells": s.confident, "confident_median_epe_px": s.confident_median_px,
        "confident_mean_epe_px": s.confident_mean_px, "ms": ms, "levels": levels,
    }))
}

/// Both pairs.
pub fn run(levels: usize) -> Result<serde_json::Value> {
    let castle = castle_simu(10, 12).map_err(|e| anyhow!("{e}"))?;
    let moto = middlebury_motorcycle().map_err(|e| anyhow!("{e}"))?;
    let mut rows = Vec::new();
    for structure_fill in [false, true] {
        let c = run_pair(&castle, levels, structure_fill)?;
        if let Some(median) = c["median_epe_px"].as_f64() {
            println!(
                "castle-simu 10->12{} vs OpenCV DIS ({DIS_CASTLE_MEDIAN_PX} px median): ratio {:.2}",
                if structure_fill {
                    " (structure fill)"
                } else {
                    ""
                },
                median / DIS_CASTLE_MEDIAN_PX
            );
        }
        rows.push(c);
        rows.push(run_pair(&moto, levels, structure_fill)?);
    }
    Ok(
        serde_json::json!({"bench": "flow", "pairs": rows, "dis_castle_median_px": DIS_CASTLE_MEDIAN_PX}),
    )
}
