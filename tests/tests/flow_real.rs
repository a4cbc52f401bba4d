//! The built-in flow operator on real pairs with ground truth (installed by
//! `scripts/setup.sh --deps`): Castle-simu 10 → 12 and Middlebury motorcycle.
//! Measured: Castle-simu median end-point error 0.90 px, mean 1.6 px (OpenCV's DIS:
//! 0.76 px, 1.41 px), Middlebury 0.70 px; on the cells the operator is confident
//! about, 0.29 px on both.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_slam::flow::{AlignerConfig, FlowField, FlowOperator, PatchAligner};
use rvipe_tests::datasets::{
    FlowPair, FlowScore, castle_simu, middlebury_motorcycle, pyramids_and_prior, score,
};

fn run(pair: &FlowPair) -> FlowScore {
    let levels = 5;
    let (a, b, prior) = pyramids_and_prior(pair, levels).unwrap();
    let mut op = PatchAligner::new(AlignerConfig {
        top_level: levels - 1,
        ..AlignerConfig::default()
    });
    let mut field = FlowField::default();
    op.flow(&a, &b, &prior, &mut field).unwrap();
    let s = score(pair, &field.target, &field.weight);
    eprintln!("{}: {s:?}", pair.name);
    s
}

#[test]
fn castle_simu_end_point_error() {
    let s = run(&castle_simu(10, 12).expect("Castle-simu: run scripts/setup.sh --deps"));
    assert!(
        s.cells > 500 && (s.mean_motion_px - 12.4).abs() < 1.0,
        "{s:?}"
    );
    assert!(s.median_px < 1.0 && s.mean_px < 2.0, "{s:?}");
    assert!(s.confident > 100 && s.confident_median_px < 0.4, "{s:?}");
}

#[test]
fn middlebury_motorcycle_end_point_error() {
    let s = run(&middlebury_motorcycle().expect("Middlebury: run scripts/setup.sh --deps"));
    assert!(s.cells > 4000, "{s:?}");
    assert!(s.median_px < 0.9, "median {}", s.median_px);
    assert!(s.confident > 1000 && s.confident_median_px < 0.4, "{s:?}");
}
