//! ATE and RPE agree with the `evo` package on a fixed pair of trajectories.
//!
//! `data/evo/gt.txt` is a simulated ground truth (walking_halfsphere, 150 frames);
//! `data/evo/est.txt` comes from `data/evo/make_estimate.py` (a similarity, noise, drift,
//! timestamp jitter, dropped poses, one pose outside the ground truth). The figures in
//! `data/evo/evo_figures.json` were produced by evo 1.38.1 with the commands listed in
//! that file (`evo_ape tum gt.txt est.txt -a|-as --t_max_diff 0.02`, `evo_rpe` likewise,
//! `-r angle_deg` for rotation), read from `--save_results` at full precision.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_eval::{Alignment, ErrorStats, evaluate};
use rvipe_formats::tum::read_trajectory;
use serde_json::Value;
use std::path::{Path, PathBuf};

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("data/evo")
        .join(name)
}

fn figures() -> Value {
    let text = std::fs::read_to_string(data("evo_figures.json")).expect("figures");
    serde_json::from_str(&text).expect("json")
}

fn assert_stats(ours: &ErrorStats, evo: &Value, tol: f64, what: &str) {
    for (name, value) in [
        ("rmse", ours.rmse),
        ("mean", ours.mean),
        ("median", ours.median),
        ("max", ours.max),
    ] {
        let expected = evo[name].as_f64().expect("number");
        assert!(
            (value - expected).abs() <= tol,
            "{what} {name}: ours {value}, evo {expected}"
        );
    }
}

#[test]
fn ate_and_rpe_match_evo() {
    let gt = read_trajectory(&data("gt.txt")).expect("gt");
    let est = read_trajectory(&data("est.txt")).expect("est");
    let f = figures();
    for (key, alignment) in [("se3", Alignment::Se3), ("sim3", Alignment::Sim3)] {
        let e = evaluate(&gt, &est, alignment, 0.02).expect("evaluates");
        assert_eq!(e.pairs as u64, f["pairs"].as_u64().expect("pairs"));
        // The requirement is 1e-6 m; the implementations agree far closer than that.
        assert_stats(&e.ate_m, &f[key]["ape"], 1e-9, key);
        assert_stats(&e.rpe_trans_m, &f[key]["rpe_trans"], 1e-9, key);
        assert_stats(&e.rpe_rot_deg, &f[key]["rpe_rot_deg"], 1e-7, key);
        if alignment == Alignment::Sim3 {
            let scale = f["sim3_scale"].as_f64().expect("scale");
            assert!(
                (e.alignment.scale - scale).abs() < 1e-9,
                "{}",
                e.alignment.scale
            );
        }
    }
}
