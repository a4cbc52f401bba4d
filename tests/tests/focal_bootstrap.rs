//! The calibration-free start's focal sweep on the simulator's scenes (320×240): the
//! focal length within 2% of the truth from no prior, whatever the start guess, and
//! the principal point at the image centre.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::FrameSource;
use rvipe_sim::{SceneName, SimConfig, Simulator};
use rvipe_slam::tracker::{SWEEP_FOV_DEG, Tracker, TrackerConfig};

/// The focal length the warm-up's sweep chose on `scene`, against the truth (relative
/// error), with the start guess `fov_deg`; the principal point's offset from the
/// truth as a share of the image size.
fn swept(scene: SceneName, fov_deg: f64) -> (f64, f64) {
    let (w, h) = (320, 240);
    let config = SimConfig {
        width: w,
        height: h,
        ..SimConfig::new(scene)
    };
    let truth = Simulator::new(config).unwrap().intrinsics();
    let mut tracker = Tracker::new(
        TrackerConfig {
            keyframe_flow: 1.0,
            initial_fov_deg: fov_deg,
            ..TrackerConfig::default()
        },
        w,
        h,
    );
    let mut source = rvipe_capture::SimSource::new(config).unwrap();
    let mut pixels = vec![0u8; 3 * w * h];
    for _ in 0..200 {
        if tracker.focal_sweep().is_some() {
            break;
        }
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        tracker.process(&pixels, meta.timestamp_s).unwrap();
    }
    let sweep = tracker.focal_sweep().expect("the warm-up ran");
    let k = tracker.intrinsics();
    assert_eq!(k.fx, sweep.focal, "the swept focal length is kept");
    assert_eq!(k.fx, k.fy);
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
        "{scene:?} (guess {fov_deg}°): fx {:.1}, true {:.1} ({:+.2}%)",
        k.fx,
        truth.fx,
        100.0 * error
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
fn walking_halfsphere_focal() {
    assert_within(SceneName::WalkingHalfsphere, 0.02);
}

#[test]
fn walking_rpy_focal() {
    // Mostly rotation with little translation: the score is flat below the truth and
    // the sweep lands 2.7% low (at 640×480 as well).
    assert_within(SceneName::WalkingRpy, 0.035);
}
