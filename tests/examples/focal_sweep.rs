//! The warm-up's intrinsics bootstrap on simulator scenes: every sweep candidate's
//! score, the swept focal length (principal point at the image centre), the refined
//! focal length and principal point, and the focal length after the warm-up, against the
//! truth. A scene whose camera barely moves (walking_static) may not finish a warm-up in
//! 300 frames. `cargo run --release -p rvipe-tests --example focal_sweep -- WIDTH SCENE...`

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::FrameSource;
use rvipe_sim::{SceneName, SimConfig, Simulator};
use rvipe_slam::tracker::{KeyframeConfig, Tracker, TrackerConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let w: usize = args.get(1).map_or(320, |s| s.parse().unwrap());
    let h = w * 3 / 4;
    for name in &args[2..] {
        let scene: SceneName = name.parse().unwrap();
        let config = SimConfig {
            width: w,
            height: h,
            ..SimConfig::new(scene)
        };
        let truth = Simulator::new(config).unwrap().intrinsics();
        let mut tracker = Tracker::new(
            TrackerConfig {
                keyframes: KeyframeConfig {
                    flow: 2.0 * w as f32 / 640.0,
                    ..Default::default()
                },
                ..TrackerConfig::default()
            },
            w,
            h,
        );
        let mut pixels = vec![0u8; 3 * w * h];
        let mut source = rvipe_capture::SimSource::new(config).unwrap();
        let start = std::time::Instant::now();
        for _ in 0..300 {
            if tracker.focal_sweep().is_some() {
                break;
            }
            let meta = source.next_frame(&mut pixels).unwrap().unwrap();
            tracker
                .process(rvipe_slam::tracker::Frame::rgb(&pixels, meta.timestamp_s))
                .unwrap();
        }
        let Some(sweep) = tracker.focal_sweep() else {
            println!("{name}: no warm-up in 300 frames");
            continue;
        };
        let curve: Vec<String> = sweep
            .candidates
            .iter()
            .map(|(f, e)| format!("{:.0}:{:.5}", f, e))
            .collect();
        let [cx, cy] = sweep.principal_point;
        println!(
            "{name}: true {:.1} swept {:.1} ({:+.1}%) refined {:.1} ({:+.1}%) at ({cx:.1}, {cy:.1}), \
             true ({:.1}, {:.1}), {} refinement solves; after warm-up {:.1} ({:+.1}%), {:.1} s\n  {}",
            truth.fx,
            sweep.swept_focal,
            100.0 * (sweep.swept_focal / truth.fx - 1.0),
            sweep.focal,
            100.0 * (sweep.focal / truth.fx - 1.0),
            truth.cx,
            truth.cy,
            sweep.refinement.len(),
            tracker.intrinsics().fx,
            100.0 * (tracker.intrinsics().fx / truth.fx - 1.0),
            start.elapsed().as_secs_f64(),
            curve.join(" ")
        );
    }
}
