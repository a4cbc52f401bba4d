//! The calibration-free start's intrinsics bootstrap on the simulator's scenes
//! (320×240): the focal length within 2% of the truth from no prior, whatever the
//! start guess, and the principal point within 2% of the image size (the simulated
//! camera's, TUM fr1's, lies 1.5% and 2% of the image from the centre).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_calib::Pinhole;
use rvipe_capture::FrameSource;
use rvipe_sim::{SceneName, SimConfig, Simulator};
use rvipe_slam::tracker::{
    CalibrationConfig, FocalSweep, KeyframeConfig, MAX_LOG_FOCAL_SIGMA, ObservedBy, RotationCheck,
    SWEEP_FOV_DEG, Tracker, TrackerConfig, Unobserved,
};

/// The focal length the warm-up's bootstrap chose on `scene`, against the truth
/// (relative error), with the start guess `fov_deg`; the principal point's offset from
/// the truth as a share of the image size.
fn swept(scene: SceneName, fov_deg: f64) -> (f64, f64) {
    swept_with(scene, fov_deg, true)
}

fn swept_with(scene: SceneName, fov_deg: f64, refine_principal_point: bool) -> (f64, f64) {
    let (w, h) = (320, 240);
    let config = SimConfig {
        width: w,
        height: h,
        ..SimConfig::new(scene)
    };
    let truth = Simulator::new(config).unwrap().intrinsics();
    let tracker = warmed_up(
        config,
        TrackerConfig {
            keyframes: KeyframeConfig {
                flow: 1.0,
                ..Default::default()
            },
            calibration: CalibrationConfig {
                initial_fov_deg: fov_deg,
                refine_principal_point,
                ..Default::default()
            },
            ..TrackerConfig::default()
        },
    );
    let sweep = tracker.focal_sweep().expect("the warm-up ran");
    let k = tracker.intrinsics();
    assert_eq!(k.fx, sweep.focal, "the chosen focal length is kept");
    assert_eq!([k.cx, k.cy], sweep.principal_point);
    assert_eq!(k.fx, k.fy);
    // The refinement starts from the sweep's choice at the image centre and logs
    // every candidate it solved.
    assert_eq!(sweep.refinement.is_empty(), !refine_principal_point);
    if sweep
        .refinement
        .iter()
        .all(|c| c[3] >= sweep.refinement[0][3])
    {
        assert_eq!(
            sweep.focal, sweep.swept_focal,
            "nothing better: the sweep stands"
        );
    }
    // Every candidate was scored, over the whole field-of-view range.
    let span = |fov: f64| 0.5 * w as f64 / (0.5 * fov.to_radians()).tan();
    let (lo, hi) = (span(SWEEP_FOV_DEG[1]), span(SWEEP_FOV_DEG[0]));
    assert!(sweep.candidates.iter().all(|c| c.1.is_finite()));
    assert!(sweep.candidates.iter().any(|c| (c.0 - lo).abs() < 1e-6));
    assert!(sweep.candidates.iter().any(|c| (c.0 - hi).abs() < 1e-6));
    let error = k.fx / truth.fx - 1.0;
    let pp = ((k.cx - truth.cx) / w as f64)
        .abs()
        .max(((k.cy - truth.cy) / h as f64).abs());
    eprintln!(
        "{scene:?} (guess {fov_deg}°, refined {refine_principal_point}): fx {:.1}, true {:.1} \
         ({:+.2}%), principal point ({:.1}, {:.1}), true ({:.1}, {:.1})",
        k.fx,
        truth.fx,
        100.0 * error,
        k.cx,
        k.cy,
        truth.cx,
        truth.cy
    );
    (error, pp)
}

fn assert_within(scene: SceneName, bound: f64) {
    let (error, pp) = swept(scene, 60.0);
    assert!(error.abs() < bound, "{scene:?}: focal error {error}");
    assert!(pp < 0.02, "{scene:?}: principal point off by {pp}");
}

#[test]
fn static_xyz_focal_from_a_guess_50_percent_off() {
    // 100° gives a focal length 50% below the truth (61.7°); 36° one 63% above. The
    // sweep does not start from the guess: all three land on the same focal length.
    let (error, _) = swept(SceneName::StaticXyz, 60.0);
    assert!(error.abs() < 0.02, "focal error {error}");
    for guess in [100.0, 36.0] {
        let (e, _) = swept(SceneName::StaticXyz, guess);
        assert!((e - error).abs() < 1e-9, "guess {guess}°: {e} vs {error}");
    }
}

#[test]
fn sitting_xyz_focal() {
    assert_within(SceneName::SittingXyz, 0.02);
}

#[test]
fn walking_xyz_focal() {
    assert_within(SceneName::WalkingXyz, 0.02);
}

#[test]
fn walking_halfsphere_focal_and_principal_point() {
    // At 640×480 the principal point left at the image centre biased the orbit's
    // swept focal length by +2.7% (refined: +0.3%); here the sweep is already close.
    let (error, pp) = swept(SceneName::WalkingHalfsphere, 60.0);
    assert!(error.abs() < 0.01, "focal error {error}");
    assert!(pp < 0.02, "principal point off by {pp}");
}

#[test]
fn walking_rpy_focal_and_principal_point() {
    // Mostly rotation with little translation: at the image centre (2% of the image
    // height from the true principal point) the sweep lands 2.7% low; the refinement
    // moves the principal point, then the focal length. (At 640×480 the score gains
    // too little to leave the centre: −2.7% there.)
    let (error, pp) = swept(SceneName::WalkingRpy, 60.0);
    let (centred, centre) = swept_with(SceneName::WalkingRpy, 60.0, false);
    assert!(error.abs() < 0.02, "focal error {error}");
    assert!(
        error.abs() < 0.5 * centred.abs(),
        "refined {error}, centred {centred}"
    );
    assert!(
        pp < 0.75 * centre,
        "principal point off by {pp}, centred {centre}"
    );
}

/// What a calibration-free tracker on `scene` at 640×480 (seed 0) says once its window
/// is first full: the warm-up's sweep, the rotation check, the intrinsics then, the
/// truth.
fn checked_once_full(scene: SceneName, seed: u64) -> (FocalSweep, RotationCheck, Pinhole, Pinhole) {
    let (w, h) = (640, 480);
    let config = SimConfig {
        width: w,
        height: h,
        seed,
        ..SimConfig::new(scene)
    };
    let truth = Simulator::new(config).unwrap().intrinsics();
    let mut tracker = Tracker::new(TrackerConfig::default(), w, h);
    let mut source = rvipe_capture::SimSource::new(config).unwrap();
    let mut pixels = vec![0u8; 3 * w * h];
    let checked = |t: &Tracker| t.focal_sweep().and_then(|s| s.rotation_check.clone());
    for _ in 0..150 {
        if checked(&tracker).is_some() {
            break;
        }
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        tracker
            .process(rvipe_slam::tracker::Frame::rgb(&pixels, meta.timestamp_s))
            .unwrap();
    }
    let sweep = tracker.focal_sweep().expect("the warm-up ran").clone();
    let check = checked(&tracker).expect("the window filled");
    (sweep, check, tracker.intrinsics(), truth)
}

/// The relative focal error and the principal point's largest error as a share of the
/// image's side.
fn errors(k: &Pinhole, truth: &Pinhole) -> (f64, f64) {
    let pp = ((k.cx - truth.cx) / 640.0)
        .abs()
        .max(((k.cy - truth.cy) / 480.0).abs());
    (k.fx / truth.fx - 1.0, pp)
}

#[test]
fn walking_rpy_at_640_takes_its_focal_length_from_the_rotation_once_the_window_is_full() {
    // At 640×480 the warm-up's sweep leaves walking_rpy's focal length 2.7% low with the
    // principal point at the centre; once the window is full its turn (~30°) gives both
    // from the rotation-only model, refined by the window's BA.
    let (sweep, check, k, truth) = checked_once_full(SceneName::WalkingRpy, 0);
    let swept = sweep.focal / truth.fx - 1.0;
    let (error, pp) = errors(&k, &truth);
    eprintln!(
        "walking_rpy 640×480: swept {swept:+.4}, in the end {error:+.4}, pp {pp:.4}, {check:?}"
    );
    assert!(check.applied, "{check:?}");
    assert!(!check.refinement.is_empty());
    assert!(swept < -0.02, "the sweep alone: {swept}");
    assert!(error.abs() < 0.01, "focal error {error}");
    assert!(pp < 0.015, "principal point off by {pp}");
}

#[test]
fn a_turning_camera_that_translates_a_little_still_gives_its_focal_length() {
    // turning_xyz turns as walking_rpy while it translates up to ~8 cm: the rotation-only
    // fit takes the parallax for intrinsics; the window's BA, translation free, refines
    // them.
    let (_, check, k, truth) = checked_once_full(SceneName::TurningXyz, 0);
    let rotation_only = check.focal_rotation / truth.fx - 1.0;
    let (error, pp) = errors(&k, &truth);
    eprintln!(
        "turning_xyz 640×480: rotation-only {rotation_only:+.4}, refined {error:+.4}, pp {pp:.4}, {check:?}"
    );
    assert!(check.applied, "{check:?}");
    assert!(error.abs() < 0.02, "focal error {error}");
    assert!(pp < 0.02, "principal point off by {pp}");
}

#[test]
fn a_sweep_gone_wrong_on_a_turning_camera_is_caught_by_the_rotation_fit_from_the_prior() {
    // turning_xyz seed 1: the warm-up's sweep settles 65% low with a small σ; the
    // rotation fit from there finds no rotation, the fit from the prior nearly one (the
    // camera translates), and the window's BA score prefers it to the sweep's.
    let (sweep, check, k, truth) = checked_once_full(SceneName::TurningXyz, 1);
    let swept = sweep.focal / truth.fx - 1.0;
    let (error, _) = errors(&k, &truth);
    eprintln!("turning_xyz seed 1 640×480: swept {swept:+.4}, in the end {error:+.4}, {check:?}");
    assert!(swept < -0.3, "the sweep alone: {swept}");
    assert!(check.applied && check.from_prior, "{check:?}");
    assert!(
        check.ba_scores.is_some_and(|[sweep, fit]| fit < sweep),
        "{check:?}"
    );
    assert!(error.abs() < 0.02, "focal error {error}");
}

#[test]
fn a_still_camera_warms_up_with_the_principal_point_at_the_centre() {
    // walking_static's camera stands still (2 mm of jitter): its keyframes come from the
    // still gap, the warm-up's flow lies far below the keyframe threshold, and the
    // principal point, which that flow cannot place, stays at the image centre (refined
    // on noise at 640×480 it had walked 38 px away).
    let (w, h) = (320, 240);
    let config = SimConfig {
        width: w,
        height: h,
        ..SimConfig::new(SceneName::WalkingStatic)
    };
    let tracker_config = TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 1.0,
            ..Default::default()
        },
        ..TrackerConfig::default()
    };
    let mut tracker = Tracker::new(tracker_config, w, h);
    let mut source = rvipe_capture::SimSource::new(config).unwrap();
    let mut pixels = vec![0u8; 3 * w * h];
    let frames = (tracker_config.window.warmup + 1) * tracker_config.keyframes.still_gap;
    for _ in 0..frames {
        if tracker.focal_sweep().is_some() {
            break;
        }
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        tracker
            .process(rvipe_slam::tracker::Frame::rgb(&pixels, meta.timestamp_s))
            .unwrap();
    }
    let sweep = tracker.focal_sweep().expect("the still gap gave a warm-up");
    assert!(sweep.window_flow < 0.5 * f64::from(tracker_config.keyframes.flow));
    assert!(sweep.refinement.is_empty());
    let centre = [0.5 * (w as f64 - 1.0), 0.5 * (h as f64 - 1.0)];
    assert_eq!(sweep.principal_point, centre);
    assert_eq!([tracker.intrinsics().cx, tracker.intrinsics().cy], centre);
}

/// A calibration-free tracker of `tracker` parameters on `config`'s frames, once its
/// sweep has run (or after 200 frames).
fn warmed_up(config: SimConfig, tracker: TrackerConfig) -> Tracker {
    let (w, h) = (config.width, config.height);
    let mut tracker = Tracker::new(tracker, w, h);
    let mut source = rvipe_capture::SimSource::new(config).unwrap();
    let mut pixels = vec![0u8; 3 * w * h];
    for _ in 0..200 {
        if tracker.focal_sweep().is_some() {
            break;
        }
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        tracker
            .process(rvipe_slam::tracker::Frame::rgb(&pixels, meta.timestamp_s))
            .unwrap();
    }
    tracker
}

/// The defaults at a quarter of the size (a lower keyframe threshold).
fn calibration_free() -> TrackerConfig {
    TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 1.0,
            ..Default::default()
        },
        ..TrackerConfig::default()
    }
}

#[test]
fn a_wide_camera_far_from_the_prior_is_observed_with_a_sigma_that_covers_its_error() {
    // 90° of field of view: the prior (60°) is 73 % off; the translating camera's motion
    // gives the focal length, with a σ from the sweep's curvature.
    let config = SimConfig {
        width: 320,
        height: 240,
        fov_deg: Some(90.0),
        ..SimConfig::new(SceneName::WalkingXyz)
    };
    let truth = config.camera();
    let tracker = warmed_up(config, calibration_free());
    let sweep = tracker.focal_sweep().expect("the warm-up ran");
    let k = tracker.intrinsics();
    let error = k.fx / truth.fx - 1.0;
    let sigma = sweep.focal_sigma(k.fx).expect("a σ") / k.fx;
    eprintln!(
        "fov 90: error {error:+.4}, σ {sigma:.4}, {:?}",
        sweep.unobserved
    );
    assert_eq!(sweep.observed_by, ObservedBy::Motion);
    assert!(error.abs() < 0.03, "focal error {error}");
    assert!(error.abs() < 3.0 * sigma && sigma < MAX_LOG_FOCAL_SIGMA);
}

#[test]
fn a_camera_narrower_than_the_search_range_keeps_the_prior_never_the_bound() {
    // 20° of field of view lies outside the sweep's 30°–120°: its best candidate is the
    // range's end, which is no estimate; the prior (60°) is kept and said to be.
    let config = SimConfig {
        width: 320,
        height: 240,
        fov_deg: Some(20.0),
        ..SimConfig::new(SceneName::WalkingXyz)
    };
    let tracker = warmed_up(config, calibration_free());
    let sweep = tracker.focal_sweep().expect("the warm-up ran");
    let prior = 160.0 / (30f64).to_radians().tan();
    eprintln!(
        "fov 20: {:?}, swept {:.1}, kept {:.1}",
        sweep.unobserved,
        sweep.swept_focal,
        tracker.intrinsics().fx
    );
    assert_eq!(sweep.unobserved, Some(Unobserved::RangeEnd));
    assert_eq!(sweep.observed_by, ObservedBy::Prior);
    assert!((tracker.intrinsics().fx - prior).abs() < 1e-6 * prior);
    assert!((sweep.prior_focal - prior).abs() < 1e-6 * prior);
}

#[test]
fn a_still_camera_asks_the_lines_and_keeps_the_prior_where_they_do_not_tell() {
    // A camera standing still straight before the far wall at 90° of field of view: the
    // motion does not determine the focal length, so the warm-up keyframes' lines are
    // asked; two of the room's vanishing points lie near infinity, their minimum does
    // not stand out (the lines' estimate is 9 % off), and the prior is kept and said to be.
    let config = SimConfig {
        seed: 3,
        fov_deg: Some(90.0),
        ..SimConfig::new(SceneName::WalkingStatic)
    };
    let tracker = warmed_up(config, TrackerConfig::default());
    let sweep = tracker.focal_sweep().expect("the warm-up ran");
    let lines = sweep.lines.as_ref().expect("the lines were asked");
    eprintln!("lines: {:?} {:?}", lines.focal, lines.unobserved);
    assert!(sweep.unobserved.is_some());
    assert!(lines.unobserved.is_some() && lines.focal.is_some());
    assert_eq!(sweep.observed_by, ObservedBy::Prior);
    assert!((tracker.intrinsics().fx - sweep.prior_focal).abs() < 1e-6 * sweep.prior_focal);
}
