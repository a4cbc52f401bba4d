//! The depth prior on a simulated sequence: with the SIMULATED oracle depth (metric)
//! as every keyframe's prior, the trajectory takes the metric scale (within 5%) and
//! is no less accurate than without, and a camera turning in place keeps
//! its orientation.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::FrameSource;
use rvipe_eval::{Alignment, evaluate};
use rvipe_sim::oracle::SimulatedEmbeddings;
use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::tracker::{
    CalibrationConfig, DepthPriorKind, KeyframeConfig, PriorConfig, SolveConfig, Tracker,
    TrackerConfig,
};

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
            .process(rvipe_slam::tracker::Frame::rgb(&pixels, meta.timestamp_s).depth(depth))
            .unwrap();
        truth.push(rvipe_calib::StampedPose {
            timestamp_s: meta.timestamp_s,
            world_from_camera: oracle.world_from_camera(k),
        });
    }
    tracker.finish().unwrap();
    assert_eq!(tracker.stats().prior_failures, 0);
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
        keyframes: KeyframeConfig {
            flow: 1.0,
            ..Default::default()
        },
        priors: PriorConfig {
            agreement_px: 0.15,
            ..Default::default()
        },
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
        // The agreement gate alone: the dynamic signal, which also keeps the person
        // out, off.
        let tracker = TrackerConfig {
            calibration: CalibrationConfig {
                intrinsics: Some(truth),
                ..Default::default()
            },
            priors: PriorConfig {
                min_agreement: prior_min_agreement,
                ..Default::default()
            },
            ba: SolveConfig {
                dynamic_cells: false,
                ..Default::default()
            },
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
        // The calibration issue's bar: no worse with the prior. Measured: static_xyz
        // 1.2 against 1.3 mm, sitting_xyz 5.9 against 6.7 mm (at 640×480 over 300
        // frames static_xyz sits at its intrinsics floor either way: docs/measurements.md).
        assert!(sim3 <= sim3_free, "{scene:?}: {sim3} vs {sim3_free}");
    }
}

/// What the retired keyframes of a run left for the map (see [`mapped_cells`]).
struct Mapped {
    /// The share of their cells that are mapped (finite stability).
    share: f64,
    /// The share of the mapped cells whose disparity lies within 5% of the true one.
    close: f64,
    /// The share of the fused cells (stability at least the map's θ_m) that see a
    /// person (at the cell's centre pixel), and the share of the mapped cells fused.
    person: f64,
    fused: f64,
    /// The share of all mapped cells that see a person.
    person_mapped: f64,
    keyframes: usize,
}

/// Over `frames` frames of `scene` at 320×240 with the oracle prior and SIMULATED
/// oracle features (random class vectors: the map's stability compares them), tracked
/// with `tracker` (its `keyframes.flow`, `priors.map_prior` and `keyframes.still_gap` as given).
fn mapped_cells(scene: SceneName, frames: usize, tracker: TrackerConfig) -> Mapped {
    let (w, h) = (320, 240);
    let (mut source, mut oracle) = sources(scene, (w, h));
    let tracker = TrackerConfig {
        priors: PriorConfig {
            agreement_px: 0.15,
            ..tracker.priors
        },
        ..tracker
    };
    let mut tracker = Tracker::new(tracker, w, h);
    let (mut pixels, mut image, mut block) = (vec![0u8; 3 * w * h], Image::new(w, h), Vec::new());
    let mut truth: Vec<(f64, Vec<f32>, Vec<bool>)> = Vec::new();
    let mut retired = Vec::new();
    let (dim, cells) = (16, (w / 8) * (h / 8));
    let mut embeddings = SimulatedEmbeddings::random(dim, 5);
    let mut channel_major = vec![0.0; dim * cells];
    for k in 0..frames {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        oracle.render(k, &mut image);
        embeddings
            .embed(&image, k as u64, &mut channel_major)
            .unwrap();
        let mut features = |out: &mut Vec<f32>| -> Result<usize, String> {
            out.resize(dim * cells, 0.0);
            for c in 0..cells {
                for d in 0..dim {
                    out[c * dim + d] = channel_major[d * cells + c];
                }
            }
            Ok(dim)
        };
        let mut grid = Vec::new();
        image.grid_depth(8, &mut grid, &mut block);
        let person = (0..grid.len())
            .map(|u| {
                let (x, y) = (8 * (u % (w / 8)) + 4, 8 * (u / (w / 8)) + 4);
                image.class_id[y * w + x] == rvipe_sim::scene::class::PERSON
            })
            .collect();
        truth.push((meta.timestamp_s, grid.clone(), person));
        let mut depth = |out: &mut Vec<f32>| -> Result<DepthPriorKind, String> {
            out.clone_from(&grid);
            Ok(DepthPriorKind::Metric)
        };
        tracker
            .process(
                rvipe_slam::tracker::Frame::rgb(&pixels, meta.timestamp_s)
                    .features(Some(&mut features))
                    .depth(Some(&mut depth)),
            )
            .unwrap();
        retired.extend(tracker.take_retired());
    }
    tracker.finish().unwrap();
    retired.extend(tracker.take_retired());
    let min_stability = rvipe_slam::map::MapConfig::default().min_stability;
    let (mut cells, mut mapped, mut close) = (0, 0, 0);
    let (mut fused, mut person, mut person_mapped) = (0, 0, 0);
    for kf in &retired {
        let (_, depth, people) = truth
            .iter()
            .find(|(t, _, _)| *t == kf.timestamp_s)
            .expect("a keyframe is a frame");
        for (((s, d), z), p) in kf
            .stability
            .iter()
            .zip(&kf.disparity)
            .zip(depth)
            .zip(people)
        {
            cells += 1;
            if s.is_finite() {
                mapped += 1;
                let true_d = 1.0 / f64::from(*z);
                close += usize::from((d - true_d).abs() < 0.05 * true_d);
                person_mapped += usize::from(*p);
                if *s >= min_stability {
                    fused += 1;
                    person += usize::from(*p);
                }
            }
        }
    }
    Mapped {
        share: mapped as f64 / cells.max(1) as f64,
        close: close as f64 / mapped.max(1) as f64,
        person: person as f64 / fused.max(1) as f64,
        fused: fused as f64 / mapped.max(1) as f64,
        person_mapped: person_mapped as f64 / mapped.max(1) as f64,
        keyframes: retired.len(),
    }
}

#[test]
fn keyframes_are_mapped_at_their_metric_prior_where_the_flow_gave_no_depth() {
    let config = |map_prior: bool| TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 1.0,
            ..Default::default()
        },
        priors: PriorConfig {
            map_prior,
            ..Default::default()
        },
        ..TrackerConfig::default()
    };
    let off = mapped_cells(SceneName::StaticXyz, 120, config(false));
    let on = mapped_cells(SceneName::StaticXyz, 120, config(true));
    eprintln!(
        "static_xyz: BA disparities only {:.1}% of the cells mapped, {:.1}% of them within \
         5% of the truth ({} keyframes); with the prior's {:.1}%, {:.1}% ({} keyframes)",
        100.0 * off.share,
        100.0 * off.close,
        off.keyframes,
        100.0 * on.share,
        100.0 * on.close,
        on.keyframes
    );
    assert_eq!(
        on.keyframes, off.keyframes,
        "the map choice does not change the tracking"
    );
    assert!(on.share > off.share + 0.02, "{} vs {}", on.share, off.share);
    assert!(on.close > 0.99, "{}", on.close);
    assert!(on.close > off.close, "{} vs {}", on.close, off.close);
    // A still camera's one keyframe (its jitter under a high keyframe threshold, no
    // still gap) has no edge to judge its cells' stability: none is mapped at the prior
    // (its walking people would be).
    let single = TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 8.0,
            still_gap: 0,
            ..Default::default()
        },
        ..TrackerConfig::default()
    };
    let still = mapped_cells(SceneName::WalkingStatic, 120, single);
    assert_eq!(still.keyframes, 1);
    assert_eq!(still.share, 0.0, "walking_static: {}", still.share);
}

/// `keyframes.still_gap`: a camera standing still while people walk through its view
/// keeps making keyframes, warms up and maps its keyframes at the prior, their people
/// left out by the stability the keyframes judge together.
#[test]
fn a_still_camera_maps_its_scene_and_not_its_people() {
    let config = TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 1.0,
            ..Default::default()
        },
        ..TrackerConfig::default()
    };
    let gap = config.keyframes.still_gap;
    let frames = 7 * gap + 2;
    let still = mapped_cells(SceneName::WalkingStatic, frames, config);
    eprintln!(
        "walking_static, {frames} frames: {} keyframes, {:.1}% of their cells mapped, {:.1}% \
         within 5% of the truth, {:.2}% on people; {:.1}% of them stable enough to fuse, \
         {:.2}% of these on people",
        still.keyframes,
        100.0 * still.share,
        100.0 * still.close,
        100.0 * still.person_mapped,
        100.0 * still.fused,
        100.0 * still.person
    );
    assert!(still.keyframes >= 7, "{}", still.keyframes);
    assert!(still.share > 0.5, "{}", still.share);
    assert!(still.close > 0.99, "{}", still.close);
    assert!(still.fused > 0.5, "{}", still.fused);
    // The stability leaves out most of the people (10.4% of the mapped cells, 2.9% of
    // the fused ones); the map's carving takes most of the rest (`rvipe-bench
    // semantic`: 0.6% of its voxels).
    assert!(
        still.person < 0.35 * still.person_mapped,
        "{} of {}",
        still.person,
        still.person_mapped
    );
}
