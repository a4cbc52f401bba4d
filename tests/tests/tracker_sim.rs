//! The tracking loop on a short simulated sequence: calibration-free, monocular.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::FrameSource;
use rvipe_sim::{SceneName, SimConfig};
use rvipe_slam::eval::{Alignment, evaluate};
use rvipe_slam::tracker::{Tracker, TrackerConfig};

#[test]
fn tracks_static_xyz_from_no_calibration() {
    let (w, h) = (320, 240);
    let config = SimConfig {
        width: w,
        height: h,
        ..SimConfig::new(SceneName::StaticXyz)
    };
    let mut source = rvipe_capture::SimSource::new(config).unwrap();
    let sim = rvipe_sim::Simulator::new(config).unwrap();
    // A quarter-size image moves half as many grid pixels: a lower keyframe threshold.
    let mut tracker = Tracker::new(
        TrackerConfig {
            keyframe_flow: 1.0,
            ..TrackerConfig::default()
        },
        w,
        h,
    );
    let mut pixels = vec![0u8; 3 * w * h];
    let mut truth = Vec::new();
    for k in 0..120 {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        tracker.process(&pixels, meta.timestamp_s).unwrap();
        truth.push(rvipe_calib::StampedPose {
            timestamp_s: meta.timestamp_s,
            world_from_camera: sim.world_from_camera(k),
        });
    }
    let est = tracker.keyframe_trajectory();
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
    assert!(est.len() >= 6, "{} keyframes", est.len());
    assert!(e.ate_m.rmse < 0.02, "ATE {}", e.ate_m.rmse);
    assert!(fx_err < 0.05, "focal error {fx_err}");
}
