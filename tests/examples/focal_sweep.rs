//! Warm-up BA energy against a fixed focal length: does its minimum sit at the truth?
//! `cargo run --release -p rvipe-tests --example focal_sweep -- SCENE [WIDTH]`

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::FrameSource;
use rvipe_sim::{SceneName, SimConfig, Simulator};
use rvipe_slam::tracker::{Tracker, TrackerConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scene: SceneName = args.get(1).map_or("static_xyz", |s| s).parse().unwrap();
    let w: usize = args.get(2).map_or(320, |s| s.parse().unwrap());
    let h = w * 3 / 4;
    let config = SimConfig {
        width: w,
        height: h,
        ..SimConfig::new(scene)
    };
    let truth = Simulator::new(config).unwrap().intrinsics();
    let mut pixels = vec![0u8; 3 * w * h];
    for fov in (30..=110).step_by(10) {
        let f = 0.5 * w as f64 / (0.5 * (fov as f64).to_radians()).tan();
        let k = rvipe_calib::Pinhole::new(f, f, 0.5 * (w as f64 - 1.0), 0.5 * (h as f64 - 1.0));
        let mut tracker = Tracker::new(
            TrackerConfig {
                keyframe_flow: 2.0 * w as f32 / 640.0,
                intrinsics: Some(k),
                ..TrackerConfig::default()
            },
            w,
            h,
        );
        let mut source = rvipe_capture::SimSource::new(config).unwrap();
        let mut frames = 0;
        while tracker.keyframe_count() < 6 && frames < 200 {
            let meta = source.next_frame(&mut pixels).unwrap().unwrap();
            tracker.process(&pixels, meta.timestamp_s).unwrap();
            frames += 1;
        }
        let r = tracker.last_ba_report().unwrap();
        println!(
            "fov {fov:>3}° f {f:>6.1} (true {:.1}): energy {:.4} per residual ({} residuals, {frames} frames)",
            truth.fx,
            r.final_energy / r.residuals.max(1) as f64,
            r.residuals
        );
    }
}
