//! Dense BA with disparity priors (paper E_reg) on correspondences generated from
//! simulator ground truth.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_slam::ba::{BaConfig, BundleAdjuster};
use rvipe_slam::kernel::{ArkConfig, Kernel};
use rvipe_tests::fixtures::{
    Setup, ba_test_config as config, build, pose_error, solve_perturbed, walking_window,
};

#[test]
fn a_keyframe_with_no_edges_of_its_own_follows_its_disparity_prior() {
    // The newest keyframe is only a target: its disparities enter no residual, only
    // the prior, so the solve moves them onto it.
    let truth = build(&Setup {
        scene: rvipe_sim::SceneName::StaticXyz,
        keyframes: 4,
        ..Setup::default()
    })
    .unwrap();
    let mut graph = truth.graph.clone();
    let last = graph.keyframes.len() - 1;
    graph.edges.retain(|e| e.i != last);
    assert!(graph.edges.iter().any(|e| e.j == last));
    let prior: Vec<f64> = truth.disparity[last].iter().map(|d| 1.5 * d).collect();
    graph.keyframes[last].disparity_prior = Some(prior.clone());
    BundleAdjuster::new(config()).optimize(&mut graph).unwrap();
    let worst = graph.keyframes[last]
        .disparity
        .iter()
        .zip(&prior)
        .map(|(d, p)| (d - p).abs() / p)
        .fold(0.0f64, f64::max);
    assert!(worst < 1e-3, "relative distance from the prior {worst}");
}

/// The pose error (m) and the true path length (m) after solving a window started at a
/// 30% scale error with a SIMULATED metric disparity prior: the true disparity with 2%
/// noise, and `outliers` of the cells (every n-th) at twice it (a depth model wrong at
/// object edges), its Huber threshold `prior_huber`.
fn solve_from_a_scale_error(outliers: usize, prior_huber: f64) -> (f64, f64) {
    let truth = build(&Setup::default()).unwrap();
    let mut graph = truth.graph.clone();
    let mut rng = rvipe_sim::rng::Rng::new(31);
    for (kf, d) in graph.keyframes.iter_mut().zip(&truth.disparity) {
        kf.disparity_prior = Some(
            d.iter()
                .enumerate()
                .map(|(u, x)| {
                    let bad = outliers > 0 && u % outliers == 0;
                    x * (1.0 + 0.02 * rng.gaussian()) * if bad { 2.0 } else { 1.0 }
                })
                .collect(),
        );
    }
    // Start from a 30% scale error: only one pose fixed, so nothing else pins scale.
    for kf in graph.keyframes.iter_mut().skip(1) {
        let c = kf.camera_from_world.inverse();
        let origin = truth.poses[0].inverse().translation;
        let moved = rvipe_calib::Se3::new(c.rotation, origin + (c.translation - origin) * 0.7);
        kf.camera_from_world = moved.inverse();
    }
    for kf in graph.keyframes.iter_mut() {
        kf.disparity.iter_mut().for_each(|d| *d /= 0.7);
    }
    let mut ba = BundleAdjuster::new(BaConfig {
        fixed_poses: 1,
        iterations: 30,
        prior_huber,
        ..config()
    });
    ba.optimize(&mut graph).unwrap();
    let (t, _) = pose_error(&graph, &truth.poses);
    let path: f64 = truth
        .poses
        .windows(2)
        .map(|w| (w[1].inverse().translation - w[0].inverse().translation).norm())
        .sum();
    (t, path)
}

#[test]
fn metric_disparity_prior_fixes_the_scale() {
    let (t, path) = solve_from_a_scale_error(0, f64::INFINITY);
    eprintln!("with prior: {t:.5} m over a {path:.3} m path");
    assert!(t < 0.01 * path, "pose error {t} m over {path} m");
}

#[test]
fn a_huber_disparity_prior_is_not_pulled_by_wrong_cells() {
    // One cell in 7 of the prior at twice its true disparity: the quadratic prior
    // drags the scale towards them, the Huber one (at 2% of the prior) keeps it
    // (measured: 4.5 cm against 3.3 mm over a 32 cm path).
    let (quadratic, path) = solve_from_a_scale_error(7, f64::INFINITY);
    let (huber, _) = solve_from_a_scale_error(7, 0.02);
    eprintln!("pose error over a {path:.3} m path: quadratic {quadratic:.5} m, huber {huber:.5} m");
    assert!(huber < 0.02 * path, "huber: {huber} m over {path} m");
    assert!(
        huber * 5.0 < quadratic,
        "huber {huber} vs quadratic {quadratic}"
    );
}

/// Pose error of the walking window from a perturbed start with every keyframe's true
/// disparity (people included) as a SIMULATED metric prior under the tracker's
/// weights, the cells of map stability below `min_stability` left without it.
fn solve_walking_with_prior(min_stability: f64, min_agreement: f64, prior: bool) -> f64 {
    let (truth, _) = walking_window().unwrap();
    let mut g = truth.graph.clone();
    for (kf, d) in g.keyframes.iter_mut().zip(&truth.disparity) {
        kf.disparity_prior = prior.then(|| d.clone());
    }
    let config = BaConfig {
        kernel: Kernel::Ark(ArkConfig {
            scale_px: 0.25,
            ..ArkConfig::default()
        }),
        iterations: 20,
        alpha_disp: 100.0,
        prior_huber: 0.02,
        prior_min_stability: min_stability,
        prior_min_agreement: min_agreement,
        ..config()
    };
    solve_perturbed(&g, &truth.poses, config, None).expect("solves")
}

#[test]
fn people_keep_no_depth_prior_where_their_cells_disagree_with_the_scene() {
    // Pinned at their true depth, the people's cells cannot absorb their motion into
    // their disparities: their flow pulls the poses. Gated by the map's stability, they
    // lose the prior and the static cells keep theirs. Measured (ARK, embedding
    // stability): every cell 9.1 cm, gated 6.3 cm, no prior at all 6.6 cm (this window
    // is 35% people: see `ark_with_embedding_stability_beats_l2_on_people`).
    // Gated by the agreement of their correspondences with their reprojections alone
    // (no embeddings needed), too.
    let pinned = solve_walking_with_prior(0.0, 0.0, true);
    let gated = solve_walking_with_prior(0.35, 0.0, true);
    let agreeing = solve_walking_with_prior(0.0, 1.0, true);
    let none = solve_walking_with_prior(0.0, 0.0, false);
    eprintln!(
        "pose error: prior on every cell {pinned:.5} m, gated {gated:.5} m, \
         agreeing cells only {agreeing:.5} m, none {none:.5} m"
    );
    assert!(gated < 0.8 * pinned, "gated {gated} vs pinned {pinned}");
    assert!(gated < 1.05 * none, "gated {gated} vs no prior {none}");
    assert!(
        agreeing < 0.8 * pinned,
        "agreeing {agreeing} vs pinned {pinned}"
    );
}

#[test]
fn the_agreement_field_counts_correspondences_that_leave_their_reprojection() {
    // Noise-free correspondences from the truth agree with the true state's
    // reprojections everywhere; moving one cell's target by a grid pixel on one of its
    // edges leaves it agreeing on the rest only.
    let truth = build(&Setup::default()).unwrap();
    let mut graph = truth.graph.clone();
    let before = rvipe_slam::ba::agreement_field(&graph, 0.5);
    assert!(before.iter().flatten().all(|a| *a == 1.0));
    let (e, u) = graph
        .edges
        .iter()
        .enumerate()
        .find_map(|(k, e)| (e.weight[1000][0] > 0.0).then_some((k, 1000)))
        .unwrap();
    let i = graph.edges[e].i;
    let confident = graph
        .edges
        .iter()
        .filter(|x| x.i == i && x.weight[u][0] > 0.0)
        .count();
    graph.edges[e].target[u][0] += 1.0;
    let after = rvipe_slam::ba::agreement_field(&graph, 0.5);
    let expected = (confident - 1) as f64 / confident as f64;
    assert!(
        (after[i][u] - expected).abs() < 1e-12,
        "{} vs {expected}",
        after[i][u]
    );
    let changed = after.iter().flatten().filter(|a| **a < 1.0).count();
    assert_eq!(changed, 1);
}
