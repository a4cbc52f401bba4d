//! Dense BA on correspondences generated from simulator ground truth.

#![allow(clippy::unwrap_used, clippy::expect_used, clippy::needless_range_loop)]

use rvipe_slam::ba::{
    BaConfig, BundleAdjuster, Graph, StabilityCells, stability_field, stability_of,
};
use rvipe_slam::kernel::{ArkConfig, Kernel};
use rvipe_tests::fixtures::{
    Setup, Truth, add_target_noise, ba_test_config as config, build, disparity_error, perturb,
    pose_error, solve_perturbed, walking_window,
};

#[test]
fn noise_free_converges_to_ground_truth() {
    let truth = build(&Setup::default()).unwrap();
    let mut graph = truth.graph.clone();
    perturb(&mut graph, 2, 0.02, 0.1, 5);
    let (t0, r0) = pose_error(&graph, &truth.poses);
    let mut ba = BundleAdjuster::new(config());
    let report = ba.optimize(&mut graph).expect("solves");
    let (t, r) = pose_error(&graph, &truth.poses);
    let d = disparity_error(&graph, &truth.disparity);
    eprintln!(
        "{report:?}\nbefore {t0:.3e} m {r0:.3e}°, after {t:.3e} m {r:.3e}°, disparity {d:.3e}"
    );
    assert!(t < 1e-6 && r < 1e-4, "pose error {t} m, {r}°");
    assert!(d < 1e-5, "disparity error {d}");
    assert!(report.final_energy < 1e-8 * report.initial_energy.max(1.0));
}

#[test]
fn a_spent_budget_stops_after_one_iteration_and_keeps_the_progress() {
    let truth = build(&Setup::default()).unwrap();
    let mut start = truth.graph.clone();
    perturb(&mut start, 2, 0.02, 0.1, 5);
    let mut ba = BundleAdjuster::new(config());
    let (mut cut, mut full) = (start.clone(), start.clone());
    let mut asked = 0;
    let short = ba
        .optimize_within(&mut cut, &mut || {
            asked += 1;
            asked >= 2
        })
        .unwrap();
    let whole = ba.optimize(&mut full).unwrap();
    eprintln!("cut {short:?}\nwhole {whole:?}");
    assert!(short.cut && !whole.cut);
    assert_eq!(asked, 2, "asked before the 2nd and 3rd iterations only");
    assert!(short.accepted <= 2 && whole.accepted > short.accepted);
    assert!(
        short.final_energy < short.initial_energy,
        "the iterations done count"
    );
    let (t_start, _) = pose_error(&start, &truth.poses);
    let (t_cut, _) = pose_error(&cut, &truth.poses);
    let (t_full, _) = pose_error(&full, &truth.poses);
    assert!(
        t_full < t_cut && t_cut < t_start,
        "{t_full} < {t_cut} < {t_start}"
    );
}

#[test]
fn a_reference_keyframe_with_frozen_disparities_holds_the_scale() {
    // One fixed pose leaves the scale free; keyframe 0's true disparities, held, pin
    // it: the others come back to the truth from a start 20% too small in depth.
    let truth = build(&Setup::default()).unwrap();
    let mut graph = truth.graph.clone();
    perturb(&mut graph, 1, 0.02, 0.0, 5);
    for kf in graph.keyframes.iter_mut().skip(1) {
        kf.disparity.iter_mut().for_each(|d| *d *= 1.25);
    }
    let held = graph.keyframes[0].disparity.clone();
    let frozen = BaConfig {
        fixed_poses: 1,
        frozen_disparities: 1,
        iterations: 30,
        ..config()
    };
    let report = BundleAdjuster::new(frozen).optimize(&mut graph).unwrap();
    let (t, r) = pose_error(&graph, &truth.poses);
    let d = disparity_error(&graph, &truth.disparity);
    eprintln!("{report:?}\npose {t:.3e} m {r:.3e}°, disparity {d:.3e}");
    assert_eq!(graph.keyframes[0].disparity, held, "held as they were");
    assert!(t < 1e-6 && r < 1e-4, "pose error {t} m, {r}°");
    assert!(d < 1e-5, "disparity error {d}");
    // Free, the same start keeps most of its scale error: the energy does not see it.
    let mut free = truth.graph.clone();
    perturb(&mut free, 1, 0.02, 0.0, 5);
    for kf in free.keyframes.iter_mut() {
        kf.disparity.iter_mut().for_each(|d| *d *= 1.25);
    }
    let loose = BaConfig {
        fixed_poses: 1,
        iterations: 30,
        ..config()
    };
    BundleAdjuster::new(loose).optimize(&mut free).unwrap();
    let (t_free, _) = pose_error(&free, &truth.poses);
    assert!(
        t_free > 100.0 * t.max(1e-9),
        "free {t_free} m, frozen {t} m"
    );
}

/// The working grid of a 640×480 stream, its truth and a perturbed start.
fn grid_80x60() -> (Truth, Graph) {
    let truth = build(&Setup {
        width: 80,
        height: 60,
        ..Setup::default()
    })
    .unwrap();
    let mut graph = truth.graph.clone();
    perturb(&mut graph, 2, 0.02, 0.1, 6);
    (truth, graph)
}

#[test]
fn half_pixel_noise_stays_bounded() {
    let (truth, graph) = grid_80x60();
    // Noise in grid pixels, and the stated bounds on the largest pose error: 0.5 px at
    // full resolution (1/16 grid px) and 0.5 grid px (4 px at full resolution).
    for (sigma, max_m, max_deg) in [(0.5 / 8.0, 1.5e-3, 0.02), (0.5, 1e-2, 0.1)] {
        let mut noisy = graph.clone();
        add_target_noise(&mut noisy, sigma, 7);
        let mut ba = BundleAdjuster::new(config());
        ba.optimize(&mut noisy).expect("solves");
        let (t, r) = pose_error(&noisy, &truth.poses);
        eprintln!("{sigma} grid px noise: {t:.5} m, {r:.5}°");
        assert!(
            t < max_m && r < max_deg,
            "σ {sigma}: pose error {t} m, {r}°"
        );
    }
}

#[test]
fn a_converged_solve_stops_early_where_the_full_one_would_end() {
    let (truth, mut graph) = grid_80x60();
    add_target_noise(&mut graph, 0.5 / 8.0, 7);
    let solve = |min_relative_decrease| {
        let mut g = graph.clone();
        let mut ba = BundleAdjuster::new(BaConfig {
            iterations: 30,
            min_relative_decrease,
            ..config()
        });
        let report = ba.optimize(&mut g).expect("solves");
        (report, pose_error(&g, &truth.poses).0)
    };
    let (full, full_error) = solve(0.0);
    let (short, short_error) = solve(1e-6);
    eprintln!(
        "full: {} linearisations, energy {:.6e}, {full_error:.6} m; stopped: {}, {:.6e}, {short_error:.6} m",
        full.linearizations, full.final_energy, short.linearizations, short.final_energy
    );
    assert!(!full.converged && short.converged);
    assert!(short.linearizations < full.linearizations);
    assert!(short.final_energy <= full.final_energy * (1.0 + 1e-5));
    assert!((short_error - full_error).abs() <= 0.02 * full_error + 1e-6);
}

#[test]
fn intrinsics_recovered_from_a_focal_length_twenty_percent_off() {
    let truth = build(&Setup {
        scene: rvipe_sim::SceneName::WalkingHalfsphere,
        keyframes: 8,
        stride: 10,
        drop_dynamic: true,
        ..Setup::default()
    })
    .unwrap();
    let mut graph = truth.graph.clone();
    let k = truth.intrinsics;
    graph.intrinsics = rvipe_calib::Pinhole::new(k.fx * 1.2, k.fy * 1.2, k.cx, k.cy);
    perturb(&mut graph, 2, 0.01, 0.05, 8);
    let mut ba = BundleAdjuster::new(BaConfig {
        optimize_intrinsics: true,
        iterations: 30,
        ..config()
    });
    let report = ba.optimize(&mut graph).expect("solves");
    let got = graph.intrinsics;
    let fx_err = (got.fx / k.fx - 1.0).abs();
    let fy_err = (got.fy / k.fy - 1.0).abs();
    eprintln!(
        "{report:?}\nfx {} vs {} ({fx_err:.2e}), fy {} vs {} ({fy_err:.2e}), cx {} vs {}, cy {} vs {}",
        got.fx, k.fx, got.fy, k.fy, got.cx, k.cx, got.cy, k.cy
    );
    assert!(
        fx_err < 0.01 && fy_err < 0.01,
        "focal error {fx_err} {fy_err}"
    );
}

/// Pixel–edges of `truth` on people: weighted there, absent from `clean`.
fn person_mask(truth: &Graph, clean: &Graph) -> Vec<Vec<bool>> {
    let mut mask = vec![vec![false; truth.pixels()]; truth.keyframes.len()];
    for (e, ec) in truth.edges.iter().zip(&clean.edges) {
        for u in 0..truth.pixels() {
            mask[e.i][u] |= e.weight[u][0] > 0.0 && ec.weight[u][0] == 0.0;
        }
    }
    mask
}

/// Pose error after three IRLS rounds from a perturbed start with 1/16 px noise.
fn solve_walking(
    graph: &Graph,
    truth: &rvipe_tests::fixtures::Truth,
    kernel: Kernel,
    field: Option<Vec<Vec<f64>>>,
) -> f64 {
    let config = BaConfig {
        kernel,
        iterations: 20,
        ..config()
    };
    solve_perturbed(graph, &truth.poses, config, field).expect("solves")
}

const ARK: ArkConfig = ArkConfig {
    theta_s: 0.75,
    theta_m: 0.35,
    alpha_dyn: -2.0,
    scale_px: 0.25,
    epsilon: 1e-6,
};

#[test]
fn ark_with_a_known_stability_field_keeps_people_out_of_the_poses() {
    // Stability from the simulator's labels (SIMULATED: 0 on people, 1 elsewhere), to
    // test the kernel and the IRLS loop apart from the stability estimate.
    let (truth, clean) = walking_window().unwrap();
    let people = person_mask(&truth.graph, &clean.graph);
    let field: Vec<Vec<f64>> = people
        .iter()
        .map(|m| m.iter().map(|&p| if p { 0.0 } else { 1.0 }).collect())
        .collect();
    let l2 = Kernel::L2 {
        scale_px: ARK.scale_px,
    };
    let e_clean = solve_walking(&clean.graph, &truth, l2, None);
    let e_l2 = solve_walking(&truth.graph, &truth, l2, None);
    let e_gm = solve_walking(&truth.graph, &truth, Kernel::Ark(ARK), Some(field.clone()));
    let e_cauchy = solve_walking(
        &truth.graph,
        &truth,
        Kernel::Ark(ArkConfig {
            alpha_dyn: 0.0,
            ..ARK
        }),
        Some(field),
    );
    eprintln!(
        "clean {e_clean:.5} m, l2 {e_l2:.5} m, ark α_dyn=-2 {e_gm:.5} m, α_dyn=0 {e_cauchy:.5} m"
    );
    assert!(e_gm <= 2.0 * e_clean, "ark {e_gm} vs clean {e_clean}");
    assert!(e_l2 >= 100.0 * e_gm, "l2 {e_l2} vs ark {e_gm}");
}

#[test]
fn embedding_stability_separates_people_from_static_surfaces() {
    let (truth, clean) = walking_window().unwrap();
    let people = person_mask(&truth.graph, &clean.graph);
    let s = stability_field(&truth.graph, &config(), StabilityCells::Confident);
    let mut observed = vec![vec![false; truth.graph.pixels()]; s.len()];
    for e in &clean.graph.edges {
        for (u, w) in e.weight.iter().enumerate() {
            observed[e.i][u] |= w[0] > 0.0;
        }
    }
    let (mut sp, mut np, mut ss, mut ns) = (0.0, 0, 0.0, 0);
    for k in 0..s.len() {
        for u in 0..s[k].len() {
            if people[k][u] {
                sp += s[k][u];
                np += 1;
            } else if observed[k][u] {
                ss += s[k][u];
                ns += 1;
            }
        }
    }
    let (sp, ss) = (sp / np as f64, ss / ns as f64);
    eprintln!("mean stability: people {sp:.3} ({np} px), static {ss:.3} ({ns} px)");
    assert!(sp < 0.3 && ss > 0.8, "people {sp}, static {ss}");
}

#[test]
fn the_maps_stability_sees_people_whose_flow_failed_and_cells_that_disagree() {
    // The built-in flow's forward-backward check rejects most cells on a walking
    // person: with no confident correspondence they count as unknown (0.5) for the BA,
    // which would let the map fuse them. The map's field takes every reprojection.
    let (truth, clean) = walking_window().unwrap();
    let people = person_mask(&truth.graph, &clean.graph);
    let mut rejected = truth.graph.clone();
    for e in rejected.edges.iter_mut() {
        for (u, w) in e.weight.iter_mut().enumerate() {
            if people[e.i][u] {
                *w = [0.0, 0.0];
            }
        }
    }
    let mean_on_people = |s: &[Vec<f64>]| {
        let (mut sum, mut n) = (0.0, 0);
        for (k, row) in s.iter().enumerate() {
            for (u, v) in row.iter().enumerate() {
                if people[k][u] && v.is_finite() {
                    sum += v;
                    n += 1;
                }
            }
        }
        sum / n.max(1) as f64
    };
    let ba = mean_on_people(&stability_field(
        &rejected,
        &config(),
        StabilityCells::Confident,
    ));
    let map = mean_on_people(&stability_field(&rejected, &config(), StabilityCells::MAP));
    eprintln!("people's stability with their flow rejected: BA {ba:.3}, map {map:.3}");
    assert!((ba - 0.5).abs() < 1e-9, "BA field {ba}");
    assert!(map < 0.3, "map field {map}");
    // A confident correspondence that disagrees with the reprojection (2 grid px off)
    // makes the map's stability low; the BA's field does not look at it.
    let mut moved = clean.graph.clone();
    for e in moved.edges.iter_mut().filter(|e| e.i == 0) {
        e.target.iter_mut().for_each(|t| t[0] += 2.0);
    }
    let mean_of_first = |s: &[Vec<f64>]| s[0].iter().sum::<f64>() / s[0].len() as f64;
    let ba = mean_of_first(&stability_field(
        &moved,
        &config(),
        StabilityCells::Confident,
    ));
    let whole = stability_field(&moved, &config(), StabilityCells::MAP);
    let map = mean_of_first(&whole);
    eprintln!("keyframe 0 with its correspondences 2 px off: BA {ba:.3}, map {map:.3}");
    assert!(ba > 0.65 && map < 0.35, "BA field {ba}, map field {map}");
    // The field of some keyframes alone (what a keyframe leaving the window needs) is
    // theirs of the whole field.
    let n = whole.len();
    assert_eq!(
        stability_of(&moved, &config(), StabilityCells::MAP, 0..1),
        whole[..1]
    );
    assert_eq!(
        stability_of(&moved, &config(), StabilityCells::MAP, 1..n + 3),
        whole[1..]
    );
}

#[test]
fn ark_with_embedding_stability_beats_l2_on_people() {
    // The end-to-end case: stability from the SIMULATED embeddings. Measured: clean
    // 0.5 mm, l2 0.80 m, ark 0.066 m (α_dyn = −2), 0.098 m (α_dyn = 0). ARK is ten times
    // better than l2 here but far from the clean case: people whose static reprojection
    // lands on another part of a person keep a middling stability (see the notes of the
    // dense-BA issue).
    let (truth, clean) = walking_window().unwrap();
    let l2 = Kernel::L2 {
        scale_px: ARK.scale_px,
    };
    let e_clean = solve_walking(&clean.graph, &truth, l2, None);
    let e_l2 = solve_walking(&truth.graph, &truth, l2, None);
    let e_gm = solve_walking(&truth.graph, &truth, Kernel::Ark(ARK), None);
    let e_cauchy = solve_walking(
        &truth.graph,
        &truth,
        Kernel::Ark(ArkConfig {
            alpha_dyn: 0.0,
            ..ARK
        }),
        None,
    );
    eprintln!(
        "clean {e_clean:.5} m, l2 {e_l2:.5} m, ark α_dyn=-2 {e_gm:.5} m, α_dyn=0 {e_cauchy:.5} m"
    );
    assert!(e_l2 >= 5.0 * e_gm, "l2 {e_l2} vs ark {e_gm}");
    assert!(e_l2 >= 3.0 * e_cauchy, "l2 {e_l2} vs ark-cauchy {e_cauchy}");
}

/// A walking_xyz window of 4 keyframes with 16 embedding components per pixel.
fn four_keyframes_with_embeddings() -> Truth {
    build(&Setup {
        scene: rvipe_sim::SceneName::WalkingXyz,
        keyframes: 4,
        embed_dim: 16,
        ..Setup::default()
    })
    .unwrap()
}

#[test]
fn assembled_gradient_matches_finite_differences_of_the_energy() {
    // Every term on: flow with ARK weights, embeddings (with the `embedding-residual`
    // feature), a disparity prior, intrinsics with the principal-point prior.
    let truth = four_keyframes_with_embeddings();
    let mut graph = truth.graph.clone();
    for (kf, d) in graph.keyframes.iter_mut().zip(&truth.disparity) {
        kf.disparity_prior = Some(d.iter().map(|x| x * 1.05).collect());
    }
    perturb(&mut graph, 1, 0.01, 0.05, 21);
    add_target_noise(&mut graph, 0.3, 22);
    let cfg = BaConfig {
        fixed_poses: 1,
        optimize_intrinsics: true,
        #[cfg(feature = "embedding-residual")]
        gamma_embed: 0.5,
        // 12 of the 16 stored components: the packed copy is what BA samples.
        embed_k: 12,
        kernel: Kernel::parse("ark").unwrap(),
        ..config()
    };
    let mut ba = BundleAdjuster::new(cfg);
    ba.linearize(&graph).unwrap();
    let g = ba.camera_gradient().to_vec();
    assert_eq!(g.len(), 6 * 3 + 4);
    // Small steps: the bilinear embedding samples have kinks at grid lines, which a
    // wide step would straddle.
    let h = 1e-6;
    let mut worst = 0.0f64;
    let scale = g.iter().fold(0.0f64, |a, b| a.max(b.abs()));
    for (a, &ga) in g.iter().enumerate() {
        let energy_at = |step: f64| {
            let mut p = graph.clone();
            if a < 18 {
                let mut xi = nalgebra::Vector6::zeros();
                xi[a % 6] = step;
                let kf = &mut p.keyframes[1 + a / 6];
                kf.camera_from_world = rvipe_calib::Se3::exp(&xi) * kf.camera_from_world;
            } else {
                let mut k = p.intrinsics.to_array();
                k[a - 18] += step;
                p.intrinsics = rvipe_calib::Pinhole::from_array(k);
            }
            ba.energy(&p)
        };
        let numeric = -(energy_at(h) - energy_at(-h)) / (4.0 * h);
        worst = worst.max((numeric - ga).abs() / scale);
    }
    // Its dot products run in f32: 1e-4 of the largest entry.
    eprintln!("worst relative gradient error {worst:.2e}");
    assert!(worst < 1e-4, "worst relative gradient error {worst}");
}

#[cfg(feature = "embedding-residual")]
#[test]
fn the_leading_components_packed_give_what_embeddings_of_that_size_give() {
    // 16 stored, 8 used: BA packs the leading 8 per pixel; a graph that stores only
    // those 8 takes the unpacked path. Same data, same sums: the same numbers.
    let truth = four_keyframes_with_embeddings();
    let mut stored = truth.graph.clone();
    perturb(&mut stored, 1, 0.01, 0.05, 31);
    let mut leading = stored.clone();
    for kf in &mut leading.keyframes {
        let e = kf.embeddings.as_mut().unwrap();
        e.data = e
            .data
            .chunks_exact(16)
            .flat_map(|px| px[..8].to_vec())
            .collect();
        e.dim = 8;
    }
    let cfg = BaConfig {
        fixed_poses: 1,
        gamma_embed: 0.5,
        embed_k: 8,
        kernel: Kernel::parse("ark").unwrap(),
        ..config()
    };
    let mut results = Vec::new();
    for graph in [&stored, &leading] {
        let mut ba = BundleAdjuster::new(cfg);
        let energy = ba.linearize(graph).unwrap();
        let gradient = ba.camera_gradient().to_vec();
        let mut g = graph.clone();
        let report = ba.optimize(&mut g).unwrap();
        results.push((energy, gradient, report.final_energy));
    }
    assert!(results[0].0 > 0.0);
    assert_eq!(results[0], results[1]);
}

#[cfg(feature = "embedding-residual")]
#[test]
fn embedding_models_reach_what_exact_linearisations_reach() {
    // The embedding term counted by each pixel's model between exact linearisations
    // (`embed_reuse_px`) against exact ones at every linearisation: same window, same
    // start, three solves each.
    // Without the people's correspondences: this compares linearisations, not kernels.
    let truth = build(&Setup {
        scene: rvipe_sim::SceneName::WalkingXyz,
        keyframes: 4,
        embed_dim: 16,
        drop_dynamic: true,
        ..Setup::default()
    })
    .unwrap();
    let mut start = truth.graph.clone();
    perturb(&mut start, 2, 0.01, 0.05, 41);
    add_target_noise(&mut start, 1.0 / 16.0, 42);
    let solve = |reuse: f64| {
        let mut ba = BundleAdjuster::new(BaConfig {
            gamma_embed: 0.1,
            embed_reuse_px: reuse,
            ..config()
        });
        let mut g = start.clone();
        let reports: Vec<_> = (0..3).map(|_| ba.optimize(&mut g).unwrap()).collect();
        (g, reports)
    };
    let (exact, exact_reports) = solve(0.0);
    let (reused, reused_reports) = solve(BaConfig::default().embed_reuse_px);
    let (t_start, _) = pose_error(&start, &truth.poses);
    let (t_exact, r_exact) = pose_error(&exact, &truth.poses);
    let (t_reused, r_reused) = pose_error(&reused, &truth.poses);
    let share = |reports: &[rvipe_slam::ba::BaReport]| {
        let (e, r) = reports.iter().fold((0, 0), |(e, r), rep| {
            (e + rep.embedding_exact, r + rep.embedding_reused)
        });
        r as f64 / (e + r) as f64
    };
    let between = exact
        .keyframes
        .iter()
        .zip(&reused.keyframes)
        .map(|(a, b)| (a.camera_from_world.translation - b.camera_from_world.translation).norm())
        .fold(0.0, f64::max);
    eprintln!(
        "start {t_start:.2e} m; exact {t_exact:.2e} m {r_exact:.2e}°, reused {t_reused:.2e} m \
         {r_reused:.2e}° ({:.0}% of the terms by their model); apart {between:.2e} m",
        100.0 * share(&reused_reports)
    );
    assert_eq!(share(&exact_reports), 0.0);
    assert!(share(&reused_reports) > 0.5, "the models are used");
    assert!(t_exact < 0.2 * t_start, "exact {t_exact} from {t_start}");
    assert!(t_reused < 1.1 * t_exact + 1e-5, "{t_reused} vs {t_exact}");
    assert!(between < 0.1 * t_exact + 1e-5, "apart {between}");
}

#[cfg(feature = "embedding-residual")]
#[test]
fn linearising_again_reuses_the_models_and_prepares_a_changed_graph() {
    let truth = four_keyframes_with_embeddings();
    let mut graph = truth.graph.clone();
    perturb(&mut graph, 2, 0.01, 0.05, 51);
    let mut ba = BundleAdjuster::new(BaConfig {
        gamma_embed: 0.5,
        ..config()
    });
    let exact = ba.linearize(&graph).unwrap();
    let (terms, by_model) = ba.embedding_counts();
    assert!(terms > 0 && by_model == 0, "a first linearisation is exact");
    // The same state again: every term by the model of its exact linearisation.
    let again = ba.linearize_again(&graph).unwrap();
    assert_eq!(ba.embedding_counts(), (0, terms));
    assert!((again - exact).abs() <= 1e-6 * exact, "{again} vs {exact}");
    // Exact at every linearisation: the same numbers.
    let mut plain = BundleAdjuster::new(BaConfig {
        gamma_embed: 0.5,
        embed_reuse_px: 0.0,
        ..config()
    });
    let first = plain.linearize(&graph).unwrap();
    assert_eq!(
        plain.embedding_cells_kept(),
        0,
        "a solve's start computes every product"
    );
    assert_eq!(plain.linearize_again(&graph).unwrap(), first);
    assert_eq!(plain.embedding_counts(), (terms, 0));
    assert_eq!(
        plain.embedding_cells_kept(),
        terms,
        "the same cells: every product kept"
    );
    // Moved a little: the terms still in their cells use the kept products, and the
    // linearisation is exactly a fresh one's.
    let mut moved = graph.clone();
    perturb(&mut moved, 2, 0.002, 0.01, 52);
    let again = plain.linearize_again(&moved).unwrap();
    let kept = plain.embedding_cells_kept();
    let mut fresh = BundleAdjuster::new(*plain.config());
    assert_eq!(again, fresh.linearize(&moved).unwrap());
    assert_eq!(plain.camera_gradient(), fresh.camera_gradient());
    assert!(kept > terms / 2 && kept < terms, "{kept} of {terms} kept");
    // One edge fewer: prepared again, not indexed with the old layout.
    let mut fewer = graph.clone();
    fewer.edges.pop();
    let e = ba.linearize_again(&fewer).unwrap();
    assert!(e.is_finite() && e < exact);
}
