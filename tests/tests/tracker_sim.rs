//! The tracking loop on a short simulated sequence: calibration-free, monocular; and
//! the full-rate trajectory (every frame's pose) against the keyframes'.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::FrameSource;
use rvipe_eval::{Alignment, evaluate};
use rvipe_sim::{SceneName, SimConfig};
mod common;

use common::setup;
use rvipe_slam::tracker::{
    AnchorConfig, CalibrationConfig, Frame, KeyframeConfig, SolveConfig, Tracker, TrackerConfig,
    WindowConfig,
};

#[test]
fn tracks_static_xyz_from_no_calibration() {
    let (w, h) = (320, 240);
    // A quarter-size image moves half as many grid pixels: a lower keyframe threshold.
    let config = TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 1.0,
            ..Default::default()
        },
        ..TrackerConfig::default()
    };
    let (mut source, sim, mut tracker) = setup(SceneName::StaticXyz, config);
    let mut pixels = vec![0u8; 3 * w * h];
    let mut truth = Vec::new();
    // Keyframe features: the built-in descriptor, except a NaN-filled one and a
    // wrong-sized one, which must be counted and skipped, not break tracking.
    let mut asked = 0usize;
    let mut pyramid = rvipe_slam::flow::GrayPyramid::new();
    let mut retired = Vec::new();
    for k in 0..120 {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        let frame = pixels.clone();
        let mut features = |out: &mut Vec<f32>| -> Result<usize, String> {
            asked += 1;
            let dim = rvipe_slam::descriptor::DESCRIPTOR_DIM;
            out.resize((w / 8) * (h / 8) * dim, 0.0);
            pyramid.build(&frame, w, h, 1).map_err(|e| e.to_string())?;
            rvipe_slam::descriptor::describe(&frame, &pyramid.levels[0], 8, out)
                .map_err(|e| e.to_string())?;
            match asked {
                3 => out.fill(f32::NAN),
                4 => out.truncate(10),
                _ => {}
            }
            Ok(dim)
        };
        tracker
            .process(Frame::rgb(&pixels, meta.timestamp_s).features(Some(&mut features)))
            .unwrap();
        retired.extend(tracker.take_retired());
        truth.push(rvipe_calib::StampedPose {
            timestamp_s: meta.timestamp_s,
            world_from_camera: sim.world_from_camera(k),
        });
    }
    let est = tracker.keyframe_trajectory();
    assert_eq!(tracker.stats().feature_failures, 2);
    let pca = tracker.pca().expect("PCA fitted at the warm-up");
    assert_eq!((pca.input_dim, pca.components()), (40, 40));
    tracker.finish().unwrap();
    retired.extend(tracker.take_retired());
    assert_eq!(retired.len(), est.len(), "every keyframe comes out once");
    assert_eq!(tracker.keyframe_trajectory().len(), est.len());
    assert_eq!(retired.iter().filter(|r| r.features.is_none()).count(), 2);
    for r in &retired {
        assert_eq!(r.features.as_ref().map_or(40, |f| f.dim), 40);
        // NaN: no edge of the keyframe weighed the cell (its disparity is not estimated).
        assert!(
            r.stability
                .iter()
                .all(|s| s.is_nan() || (0.0..=1.0).contains(s))
        );
    }
    let (unweighed, cells) = retired.iter().fold((0, 0), |(n, c), r| {
        (
            n + r.stability.iter().filter(|s| s.is_nan()).count(),
            c + r.stability.len(),
        )
    });
    eprintln!("{unweighed} of {cells} keyframe cells unweighed");
    assert!(
        unweighed * 5 < cells,
        "{unweighed} of {cells} cells unweighed"
    );
    let e = evaluate(&truth, &est, Alignment::Sim3, 1e-6).unwrap();
    let k = tracker.intrinsics();
    let fx_err = (k.fx / sim.intrinsics().fx - 1.0).abs();
    eprintln!(
        "{} keyframes, ATE sim3 {:.4} m, fx {:.1} (true {:.1})",
        est.len(),
        e.ate_m.rmse,
        k.fx,
        sim.intrinsics().fx
    );
    // The full-rate trajectory: every frame. Its ATE stays within 1.5× of the
    // keyframes' here; the frames after the last keyframe carry the focal error
    // (the 1.2× bar with known intrinsics is the next test).
    let full = tracker.trajectory();
    assert_eq!(tracker.stats().unposed_frames, 0);
    assert_eq!(full.len(), truth.len(), "one pose per frame");
    assert!(full.windows(2).all(|p| p[0].timestamp_s < p[1].timestamp_s));
    let f = evaluate(&truth, &full, Alignment::Sim3, 1e-6).unwrap();
    eprintln!("full rate: ATE sim3 {:.4} m", f.ate_m.rmse);
    assert!(
        f.ate_m.rmse <= 1.5 * e.ate_m.rmse,
        "full-rate ATE {}",
        f.ate_m.rmse
    );
    assert!(est.len() >= 6, "{} keyframes", est.len());
    assert!(e.ate_m.rmse < 0.02, "ATE {}", e.ate_m.rmse);
    assert!(fx_err < 0.05, "focal error {fx_err}");
    // The refreshes measured the new edges' cells and kept some converged ones.
    let (cells, kept) = (
        tracker.stats().refreshed_cells,
        tracker.stats().refresh_kept_cells,
    );
    eprintln!("refreshes: {kept} of {cells} cells kept");
    assert!(kept > 0 && kept < cells, "{kept} of {cells}");
}

/// Every frame of 120 of `scene` (320×240) through a tracker made with `config` (and
/// the true intrinsics when `known`); returns it finished, the true poses and the
/// true intrinsics.
fn track(
    scene: SceneName,
    config: TrackerConfig,
    known: bool,
) -> (Tracker, Vec<rvipe_calib::StampedPose>, rvipe_calib::Pinhole) {
    track_frames(scene, config, known, 120, (320, 240))
}

/// [`track`] over `frames` frames of size `(w, h)`.
fn track_frames(
    scene: SceneName,
    config: TrackerConfig,
    known: bool,
    frames: usize,
    (w, h): (usize, usize),
) -> (Tracker, Vec<rvipe_calib::StampedPose>, rvipe_calib::Pinhole) {
    let sim_config = SimConfig {
        width: w,
        height: h,
        ..SimConfig::new(scene)
    };
    let mut source = rvipe_capture::SimSource::new(sim_config).unwrap();
    let sim = rvipe_sim::Simulator::new(sim_config).unwrap();
    let config = TrackerConfig {
        calibration: CalibrationConfig {
            intrinsics: known.then(|| sim.intrinsics()),
            ..config.calibration
        },
        ..config
    };
    let mut tracker = Tracker::new(config, w, h);
    let mut pixels = vec![0u8; 3 * w * h];
    let mut truth = Vec::new();
    for k in 0..frames {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        tracker
            .process(Frame::rgb(&pixels, meta.timestamp_s))
            .unwrap();
        truth.push(rvipe_calib::StampedPose {
            timestamp_s: meta.timestamp_s,
            world_from_camera: sim.world_from_camera(k),
        });
    }
    tracker.finish().unwrap();
    (tracker, truth, sim.intrinsics())
}

/// An input that ends during the warm-up (fewer keyframes than `window.warmup`) is initialised
/// at its end on the keyframes it has; with one keyframe nothing can be solved.
#[test]
fn an_input_ending_during_the_warm_up_is_initialised_at_its_end() {
    let config = TrackerConfig::default();
    let warmup = config.window.warmup;
    let (tracker, truth, intrinsics) =
        track_frames(SceneName::StaticXyz, config, false, 40, (320, 240));
    let keyframes = tracker.keyframe_trajectory().len();
    assert!((2..warmup).contains(&keyframes), "{keyframes} keyframes");
    assert!(tracker.initialised());
    assert_eq!(tracker.short_warm_up(), Some(keyframes));
    let e = evaluate(&truth, &tracker.trajectory(), Alignment::Sim3, 1e-6).unwrap();
    let fx_err = tracker.intrinsics().fx / intrinsics.fx - 1.0;
    eprintln!(
        "{keyframes} keyframes: ATE {:.4} m, focal error {:+.2}%",
        e.ate_m.rmse,
        100.0 * fx_err
    );
    // Measured: 3 keyframes, 1.5 mm, −0.5% (unsolved, as before: 9.1 cm at the
    // starting 60° guess, +3.5%).
    assert!(e.ate_m.rmse < 0.006, "ATE {}", e.ate_m.rmse);
    assert!(fx_err.abs() < 0.02, "focal error {fx_err}");
    let (tracker, _, _) = track_frames(
        SceneName::StaticXyz,
        TrackerConfig::default(),
        false,
        10,
        (320, 240),
    );
    assert_eq!(tracker.keyframe_trajectory().len(), 1);
    assert!(!tracker.initialised() && tracker.short_warm_up().is_none());
    assert_eq!(tracker.trajectory().len(), 10, "every frame keeps a pose");
}

#[test]
fn full_rate_poses_are_as_accurate_as_the_keyframes_with_known_intrinsics() {
    let (tracker, truth, intrinsics) = track(
        SceneName::StaticXyz,
        TrackerConfig {
            keyframes: KeyframeConfig {
                flow: 1.0,
                ..Default::default()
            },
            ..TrackerConfig::default()
        },
        true,
    );
    let keyframes = tracker.keyframe_trajectory();
    let full = tracker.trajectory();
    assert_eq!(full.len(), truth.len());
    assert!(keyframes.len() >= 6 && keyframes.len() < full.len() / 4);
    let k = evaluate(&truth, &keyframes, Alignment::Sim3, 1e-6).unwrap();
    let f = evaluate(&truth, &full, Alignment::Sim3, 1e-6).unwrap();
    eprintln!(
        "{} keyframes ATE {:.4} m, {} frames ATE {:.4} m",
        keyframes.len(),
        k.ate_m.rmse,
        full.len(),
        f.ate_m.rmse
    );
    // Known intrinsics stay as given.
    let k_est = tracker.intrinsics();
    assert!((k_est.fx - intrinsics.fx).abs() < 1e-9 && (k_est.cy - intrinsics.cy).abs() < 1e-9);
    assert!(k.ate_m.rmse < 0.005, "keyframe ATE {}", k.ate_m.rmse);
    assert!(
        f.ate_m.rmse <= 1.2 * k.ate_m.rmse,
        "full-rate ATE {} vs keyframes {}",
        f.ate_m.rmse,
        k.ate_m.rmse
    );
}

#[test]
fn one_refine_round_per_keyframe_tracks_nearly_as_well_as_two() {
    // `refine_rounds = 1` is for a mapping thread that falls behind (a fifth less
    // keyframe work): the second round re-measures what the first solve moved.
    let ate = |rounds: usize| {
        let config = TrackerConfig {
            keyframes: KeyframeConfig {
                flow: 1.0,
                ..Default::default()
            },
            ba: SolveConfig {
                refine_rounds: rounds,
                ..Default::default()
            },
            ..TrackerConfig::default()
        };
        let (tracker, truth, _) =
            track_frames(SceneName::WalkingXyz, config, true, 300, (320, 240));
        let keyframes = tracker.keyframe_trajectory().len();
        eprintln!("{rounds} rounds: {keyframes} keyframes");
        assert!(keyframes >= 20, "{keyframes} keyframes");
        evaluate(&truth, &tracker.trajectory(), Alignment::Sim3, 1e-6)
            .unwrap()
            .ate_m
            .rmse
    };
    let (one, two) = (ate(1), ate(2));
    eprintln!("walking_xyz 300 frames: one round ATE {one:.6} m, two rounds {two:.6} m");
    // Measured: 0.47 cm against 0.27 cm (320×240, no features, the true intrinsics;
    // 1.10 against 1.03 cm when the test was written): within a quarter of a centimetre
    // plus a quarter of the two rounds' error, a few millimetres being the flow's floor.
    assert!(two < 0.015, "two rounds: ATE {two}");
    assert!(
        one < 1.25 * two + 0.0025,
        "one round: ATE {one} against {two}"
    );
}

/// The frames after the sequence's last keyframe (no next keyframe to bracket them)
/// keep moving with the camera: solved from the motion between the two newest
/// keyframes carried on, not from their own poses solved on arrival against the newest
/// keyframe alone. Calibration-free, 640×480, 300 frames of the orbit: without it the
/// last frame had moved 2.4 cm of the true 9.1 cm from its keyframe (ATE 1.01 cm); with
/// it 9.1 cm (ATE 0.82 cm).
#[test]
fn the_frames_after_the_last_keyframe_follow_the_camera() {
    let (tracker, truth, _) = track_frames(
        SceneName::WalkingHalfsphere,
        TrackerConfig::default(),
        false,
        300,
        (640, 480),
    );
    let keyframes = tracker.keyframe_trajectory();
    let full = tracker.trajectory();
    assert_eq!(full.len(), truth.len());
    let last_kf = keyframes.last().unwrap();
    let after = full
        .iter()
        .filter(|p| p.timestamp_s > last_kf.timestamp_s)
        .count();
    assert!(after >= 2, "{after} frames after the last keyframe");
    let f = evaluate(&truth, &full, Alignment::Sim3, 1e-6).unwrap();
    let at = |t: f64, poses: &[rvipe_calib::StampedPose]| {
        poses
            .iter()
            .find(|p| (p.timestamp_s - t).abs() < 1e-6)
            .unwrap()
            .world_from_camera
            .translation
    };
    let end = full.last().unwrap().timestamp_s;
    let moved = f.alignment.scale * (at(end, &full) - last_kf.world_from_camera.translation).norm();
    let truly = (at(end, &truth) - at(last_kf.timestamp_s, &truth)).norm();
    eprintln!(
        "{after} frames after the last keyframe: the last moved {moved:.4} m, truly {truly:.4} m; ATE {:.4} m",
        f.ate_m.rmse
    );
    assert!(
        (moved / truly - 1.0).abs() < 0.3,
        "moved {moved} m against {truly} m"
    );
}

/// Proximity edges: without features (so no co-visibility edges) a new keyframe is
/// linked to the older window keyframes it sees from nearby, and they cost no accuracy
/// (measured here 0.64 against 0.67 cm; 300 frames at 640×480, 1.8 against 3.6 cm).
#[test]
fn proximity_edges_link_keyframes_seen_from_nearby() {
    let config = TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 1.0,
            ..Default::default()
        },
        ..TrackerConfig::default()
    };
    let mut ate = Vec::new();
    for proximity_max in [2, 0] {
        let (tracker, truth, _) = track(
            SceneName::SittingXyz,
            TrackerConfig {
                window: WindowConfig {
                    proximity_max,
                    ..config.window
                },
                ..config
            },
            true,
        );
        assert_eq!(tracker.stats().covisibility_links, 0);
        let links = tracker.stats().proximity_links;
        assert_eq!(links > 0, proximity_max > 0, "{links} links");
        let e = evaluate(&truth, &tracker.trajectory(), Alignment::Sim3, 1e-6).unwrap();
        eprintln!(
            "proximity_max {proximity_max}: {links} links, ATE {:.4} m",
            e.ate_m.rmse
        );
        ate.push(e.ate_m.rmse);
    }
    assert!(ate[0] < 0.01, "ATE {} m", ate[0]);
    assert!(
        ate[0] <= 1.1 * ate[1],
        "with {} m, without {} m",
        ate[0],
        ate[1]
    );
}

/// Anchors: with a short window the camera comes back to places whose keyframes left
/// it; linked to them again, held, it keeps the scale it had there (a local loop
/// closure). Measured here (600 frames, the person crossing the view after frame 300
/// included): ATE 1.7 against 13.1 cm, orientation drift 1.5° against 4.4°.
#[test]
fn anchors_link_the_camera_back_to_places_it_left() {
    // The anchors alone: the dynamic signal, which also keeps the person out, off.
    let config = TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 1.0,
            ..Default::default()
        },
        window: WindowConfig {
            size: 6,
            ..Default::default()
        },
        ba: SolveConfig {
            dynamic_cells: false,
            ..Default::default()
        },
        ..TrackerConfig::default()
    };
    let mut ate = Vec::new();
    for anchors in [32, 0] {
        let (tracker, truth, _) = track_frames(
            SceneName::WalkingXyz,
            TrackerConfig {
                anchors: AnchorConfig {
                    count: anchors,
                    ..config.anchors
                },
                ..config
            },
            true,
            600,
            (320, 240),
        );
        let (links, stored) = (tracker.stats().anchor_links, tracker.stats().anchors);
        assert_eq!(
            links > 0 && stored > 0,
            anchors > 0,
            "{links} links, {stored}"
        );
        assert!(stored <= anchors);
        let e = evaluate(&truth, &tracker.trajectory(), Alignment::Sim3, 1e-6).unwrap();
        eprintln!(
            "anchors {anchors}: {links} links, {stored} stored, {} keyframes, ATE {:.4} m",
            tracker.keyframe_count(),
            e.ate_m.rmse
        );
        ate.push(e.ate_m.rmse);
    }
    assert!(ate[0] < 0.03, "ATE {} m", ate[0]);
    assert!(
        ate[0] < 0.5 * ate[1],
        "with {} m, without {} m",
        ate[0],
        ate[1]
    );
}

/// `keyframes.max_gap`: in slow motion a keyframe comes after that many frames even
/// below the flow threshold (once the flow reaches half of it); a camera standing still
/// gets none.
#[test]
fn a_keyframe_gap_adds_keyframes_in_slow_motion_and_none_standing_still() {
    let keyframes = |scene: SceneName, gap: usize| {
        let config = TrackerConfig {
            keyframes: KeyframeConfig {
                flow: 1.0,
                max_gap: gap,
                still_gap: 0,
                ..Default::default()
            },
            ..TrackerConfig::default()
        };
        track(scene, config, true).0.keyframe_count()
    };
    let (flow_only, with_gap) = (
        keyframes(SceneName::StaticXyz, 0),
        keyframes(SceneName::StaticXyz, 4),
    );
    eprintln!("static_xyz: {flow_only} keyframes by flow, {with_gap} with a gap of 4");
    assert!(with_gap > flow_only);
    // walking_static's camera barely moves (people do): not one keyframe every 4
    // frames, at most one more than the flow alone makes.
    let (still, still_gap) = (
        keyframes(SceneName::WalkingStatic, 0),
        keyframes(SceneName::WalkingStatic, 4),
    );
    eprintln!("walking_static: {still} keyframes by flow, {still_gap} with a gap of 4");
    assert!(still_gap <= still + 1);
}
