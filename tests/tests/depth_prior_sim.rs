//! The depth prior on a simulated sequence: with the SIMULATED oracle depth (metric)
//! as every keyframe's prior, the trajectory takes the metric scale (within 5%) and
//! stays about as accurate as without (within 10%), and a camera turning in place keeps
//! its orientation.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::FrameSource;
use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::eval::{Alignment, evaluate};
use rvipe_slam::tracker::{DepthPriorKind, Tracker, TrackerConfig};

/// ATE (Sim(3) RMSE, SE(3) RMSE), the Sim(3) scale, the keyframes, the largest
/// orientation drift (degrees) and the map's median scale against the prior
/// (`Tracker::prior_scales`; NaN without) of `frames` frames of `scene` at `size`,
/// tracked with `tracker`, with the oracle depth as the keyframes' prior when `prior`.
fn track(
    scene: SceneName,
    (w, h): (usize, usize),
    frames: usize,
    tracker: TrackerConfig,
    prior: bool,
) -> (f64, f64, f64, usize, f64, f64) {
    let (mut source, mut oracle) = sources(scene, (w, h));
    let mut tracker = Tracker::new(tracker, w, h);
    let (mut pixels, mut image, mut block) = (vec![0u8; 3 * w * h], Image::new(w, h), Vec::new());
    let mut truth = Vec::new();
    for k in 0..frames {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        let mut depth = |out: &mut Vec<f32>| -> Result<DepthPriorKind, String> {
            oracle.render(k, &mut image);
            image.grid_depth(8, out, &mut block);
            Ok(DepthPriorKind::Metric)
        };
        let depth = prior.then_some(&mut depth as rvipe_slam::tracker::DepthFn);
        tracker
            .process_with_prior(&pixels, meta.timestamp_s, None, depth)
            .unwrap();
        truth.push(rvipe_calib::StampedPose {
            timestamp_s: meta.timestamp_s,
            world_from_camera: oracle.world_from_camera(k),
        });
    }
    tracker.finish().unwrap();
    assert_eq!(tracker.prior_failures(), 0);
    let est = tracker.trajectory();
    let sim3 = evaluate(&truth, &est, Alignment::Sim3, 1e-6).unwrap();
    let se3 = evaluate(&truth, &est, Alignment::Se3, 1e-6).unwrap();
    (
        sim3.ate_m.rmse,
        se3.ate_m.rmse,
        sim3.alignment.scale,
        tracker.keyframe_count(),
        sim3.rotation_drift_deg.max,
        median(tracker.prior_scales()),
    )
}

/// The frames of `scene` at `size` and a second simulator of it for the oracle depth.
fn sources(scene: SceneName, (w, h): (usize, usize)) -> (rvipe_capture::SimSource, Simulator) {
    let config = SimConfig {
        width: w,
        height: h,
        ..SimConfig::new(scene)
    };
    (
        rvipe_capture::SimSource::new(config).unwrap(),
        Simulator::new(config).unwrap(),
    )
}

fn median(values: &[f64]) -> f64 {
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    v.get(v.len() / 2).copied().unwrap_or(f64::NAN)
}

/// [`track`] over 120 frames at 320×240, calibration-free (the pixel thresholds
/// halved).
fn run(scene: SceneName, prior: bool) -> (f64, f64, f64, usize, f64) {
    let tracker = TrackerConfig {
        keyframe_flow: 1.0,
        prior_agreement_px: 0.15,
        ..TrackerConfig::default()
    };
    let (sim3, se3, scale, keyframes, _, map_scale) = track(scene, (320, 240), 120, tracker, prior);
    (sim3, se3, scale, keyframes, map_scale)
}

#[test]
fn a_camera_turning_in_place_keeps_its_orientation_with_a_metric_prior() {
    // walking_rpy turns in place with a person close to the camera. Without features
    // the stability gate cannot see the person; the agreement gate takes the prior off
    // the cells whose correspondences leave their reprojection. Measured (80 frames):
    // with every cell pinned the estimate turns 0.70° too far (SE(3) ATE 1.4 cm), gated
    // 0.10° (0.2 cm; 0.16° and 0.3 cm at a 0.5 px residual); over 150 frames with
    // `rvipe run --features none` 17° against 6.6° (0.5 px). The true intrinsics keep
    // the calibration's error out of it.
    let truth = Simulator::new(SimConfig::new(SceneName::WalkingRpy))
        .unwrap()
        .intrinsics();
    let run = |prior_min_agreement: f64| {
        let tracker = TrackerConfig {
            intrinsics: Some(truth),
            prior_min_agreement,
            ..TrackerConfig::default()
        };
        let (sim3, se3, scale, keyframes, drift, map_scale) =
            track(SceneName::WalkingRpy, (640, 480), 80, tracker, true);
        eprintln!(
            "walking_rpy, agreement gate {prior_min_agreement}: orientation drift {drift:.2}°, \
             SE(3) {se3:.4} m, Sim(3) {sim3:.4} m (scale {scale:.3}), map scale \
             {map_scale:.3}, {keyframes} keyframes"
        );
        (drift, se3, map_scale)
    };
    let (pinned, gated) = (run(0.0), run(1.0));
    assert!(gated.0 < 1.0, "orientation drift {}°", gated.0);
    // The camera translates by a few centimetres: the trajectory's Sim(3) scale says
    // little, the map's against the metric prior is the scale.
    assert!((gated.2 - 1.0).abs() < 0.05, "map scale {}", gated.2);
    assert!(
        gated.0 < 0.5 * pinned.0,
        "drift {}° vs {}°",
        gated.0,
        pinned.0
    );
    assert!(
        gated.1 < 0.5 * pinned.1,
        "SE(3) ATE {} vs {} m",
        gated.1,
        pinned.1
    );
}

#[test]
fn a_metric_depth_prior_gives_the_metric_scale_and_no_worse_poses() {
    // walking_halfsphere is left out: its focal length calibrates 16% off at
    // 320×240, and the metric prior cannot make that consistent (scale 0.68).
    for scene in [SceneName::StaticXyz, SceneName::SittingXyz] {
        let (sim3_free, _, scale_free, kf_free, _) = run(scene, false);
        let (sim3, se3, scale, kf, map_scale) = run(scene, true);
        eprintln!(
            "{scene:?}: without prior Sim(3) {sim3_free:.4} m (scale {scale_free:.3}, {kf_free} keyframes); \
             with prior Sim(3) {sim3:.4} m, SE(3) {se3:.4} m, scale {scale:.3}, map scale \
             {map_scale:.3} ({kf} keyframes)"
        );
        assert!((scale - 1.0).abs() < 0.05, "{scene:?}: scale {scale}");
        assert!(
            (map_scale - 1.0).abs() < 0.05,
            "{scene:?}: map scale {map_scale}"
        );
        assert!(se3 < 2.0 * sim3 + 0.005, "{scene:?}: SE(3) ATE {se3}");
        assert!(
            sim3 <= 1.05 * sim3_free + 0.001,
            "{scene:?}: {sim3} vs {sim3_free}"
        );
    }
}

/// Over 120 frames of `scene` at 320×240 with the oracle prior: the share of the
/// retired keyframes' cells that are mapped (finite stability), the share of those
/// whose disparity lies within 5% of the true one, and the keyframes retired.
fn mapped_cells(scene: SceneName, map_prior: bool, keyframe_flow: f32) -> (f64, f64, usize) {
    let (w, h) = (320, 240);
    let (mut source, mut oracle) = sources(scene, (w, h));
    let tracker = TrackerConfig {
        keyframe_flow,
        prior_agreement_px: 0.15,
        map_prior,
        ..TrackerConfig::default()
    };
    let mut tracker = Tracker::new(tracker, w, h);
    let (mut pixels, mut image, mut block) = (vec![0u8; 3 * w * h], Image::new(w, h), Vec::new());
    let mut truth: Vec<(f64, Vec<f32>)> = Vec::new();
    let mut retired = Vec::new();
    for k in 0..120 {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        oracle.render(k, &mut image);
        let mut grid = Vec::new();
        image.grid_depth(8, &mut grid, &mut block);
        truth.push((meta.timestamp_s, grid.clone()));
        let mut depth = |out: &mut Vec<f32>| -> Result<DepthPriorKind, String> {
            out.clone_from(&grid);
            Ok(DepthPriorKind::Metric)
        };
        tracker
            .process_with_prior(&pixels, meta.timestamp_s, None, Some(&mut depth))
            .unwrap();
        retired.extend(tracker.take_retired());
    }
    tracker.finish().unwrap();
    retired.extend(tracker.take_retired());
    let (mut cells, mut mapped, mut close) = (0, 0, 0);
    for kf in &retired {
        let (_, depth) = truth
            .iter()
            .find(|(t, _)| *t == kf.timestamp_s)
            .expect("a keyframe is a frame");
        for ((s, d), z) in kf.stability.iter().zip(&kf.disparity).zip(depth) {
            cells += 1;
            if s.is_finite() {
                mapped += 1;
                let true_d = 1.0 / f64::from(*z);
                close += usize::from((d - true_d).abs() < 0.05 * true_d);
            }
        }
    }
    (
        mapped as f64 / cells.max(1) as f64,
        close as f64 / mapped.max(1) as f64,
        retired.len(),
    )
}

#[test]
fn keyframes_are_mapped_at_their_metric_prior_where_the_flow_gave_no_depth() {
    let (share_off, close_off, kf_off) = mapped_cells(SceneName::StaticXyz, false, 1.0);
    let (share, close, kf) = mapped_cells(SceneName::StaticXyz, true, 1.0);
    eprintln!(
        "static_xyz: BA disparities only {:.1}% of the cells mapped, {:.1}% of them within \
         5% of the truth ({kf_off} keyframes); with the prior's {:.1}%, {:.1}% ({kf} keyframes)",
        100.0 * share_off,
        100.0 * close_off,
        100.0 * share,
        100.0 * close
    );
    assert_eq!(kf, kf_off, "the map choice does not change the tracking");
    assert!(share > share_off + 0.02, "{share} vs {share_off}");
    assert!(close > 0.99, "{close}");
    assert!(close > close_off, "{close} vs {close_off}");
    // A still camera's one keyframe (its jitter under a high keyframe threshold) has no
    // edge to judge its cells' stability: none is mapped at the prior (its walking
    // people would be).
    let (still, _, still_kf) = mapped_cells(SceneName::WalkingStatic, true, 8.0);
    assert_eq!(still_kf, 1);
    assert_eq!(still, 0.0, "walking_static: {still}");
}
