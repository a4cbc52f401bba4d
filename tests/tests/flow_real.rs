//! The built-in flow operator on real pairs with ground truth (installed by
//! `scripts/setup.sh --deps`): Castle-simu 10 → 12 and Middlebury motorcycle.
//! Measured: Castle-simu median end-point error 0.87 px, mean 1.57 px (OpenCV's DIS:
//! 0.76 px, 1.41 px), Middlebury 0.69 px; on the cells the operator is confident
//! about, 0.29 px on both. With `AlignerConfig::structure_fill`: 0.59 and 0.65 px.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_slam::flow::{AlignerConfig, FlowField, FlowOperator, PatchAligner};
use rvipe_tests::datasets::{
    FlowPair, FlowScore, castle_simu, middlebury_motorcycle, pyramids_and_prior, score,
};

fn run(pair: &FlowPair) -> FlowScore {
    run_with(pair, false)
}

fn run_with(pair: &FlowPair, structure_fill: bool) -> FlowScore {
    let levels = 5;
    let (a, b, prior) = pyramids_and_prior(pair, levels).unwrap();
    let mut op = PatchAligner::new(AlignerConfig {
        top_level: levels - 1,
        structure_fill,
        ..AlignerConfig::default()
    });
    let mut field = FlowField::default();
    op.flow(&a, &b, &prior, &mut field).unwrap();
    let s = score(pair, &field.target, &field.weight);
    eprintln!("{} (structure fill {structure_fill}): {s:?}", pair.name);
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

#[test]
fn the_structure_fill_beats_dis_on_castle_simu() {
    // Castle-simu's faces are flat: their cells have no texture, their edges one
    // direction each. Measured 0.59 px median, 1.07 px mean (DIS 0.76, 1.41; without
    // the structure fill 0.87, 1.57); Middlebury 0.65 px median (0.69 without).
    let castle = castle_simu(10, 12).expect("Castle-simu: run scripts/setup.sh --deps");
    let (plain, fitted) = (run_with(&castle, false), run_with(&castle, true));
    assert!(fitted.median_px < 0.7 && fitted.mean_px < 1.3, "{fitted:?}");
    assert!(
        fitted.median_px < 0.8 * plain.median_px,
        "{fitted:?} vs {plain:?}"
    );
    // The confident cells are measured, not predicted: the same either way.
    assert_eq!(fitted.confident, plain.confident);
    let moto = middlebury_motorcycle().expect("Middlebury: run scripts/setup.sh --deps");
    let (plain, fitted) = (run_with(&moto, false), run_with(&moto, true));
    assert!(
        fitted.median_px < plain.median_px,
        "{fitted:?} vs {plain:?}"
    );
}
