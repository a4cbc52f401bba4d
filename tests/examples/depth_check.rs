//! Diagnostic: how far each fused keyframe's depth is from the truth (after the Sim(3)
//! scale of the trajectory), per keyframe, for one simulated scene.
//!
//!     cargo run --release -p rvipe-tests --example depth_check -- sitting_xyz 150

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::FrameSource;
use rvipe_eval::{Alignment, evaluate};
use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::tracker::{Tracker, TrackerConfig};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let scene: SceneName = args
        .get(1)
        .map_or("sitting_xyz", |s| s.as_str())
        .parse()
        .unwrap();
    let frames: usize = args.get(2).map_or(150, |s| s.parse().unwrap());
    let (w, h) = (640, 480);
    let config = SimConfig {
        width: w,
        height: h,
        ..SimConfig::new(scene)
    };
    let mut source = rvipe_capture::SimSource::new(config).unwrap();
    let mut sim = Simulator::new(config).unwrap();
    let mut tracker = Tracker::new(TrackerConfig::default(), w, h);
    let mut pixels = vec![0u8; 3 * w * h];
    let mut truth = Vec::new();
    let mut retired = Vec::new();
    for k in 0..frames {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        tracker
            .process(rvipe_slam::tracker::Frame::rgb(&pixels, meta.timestamp_s))
            .unwrap();
        truth.push(rvipe_calib::StampedPose {
            timestamp_s: meta.timestamp_s,
            world_from_camera: sim.world_from_camera(k),
        });
        retired.extend(tracker.take_retired());
    }
    tracker.finish().unwrap();
    retired.extend(tracker.take_retired());
    let e = evaluate(
        &truth,
        &tracker.keyframe_trajectory(),
        Alignment::Sim3,
        1e-6,
    )
    .unwrap();
    println!("ATE {:.4} m, scale {:.3}", e.ate_m.rmse, e.alignment.scale);
    let mut img = Image::new(w, h);
    for kf in &retired {
        let index = truth
            .iter()
            .position(|p| (p.timestamp_s - kf.timestamp_s).abs() < 1e-6)
            .unwrap();
        sim.render(index, &mut img);
        let mut rel = Vec::new();
        let mut person = Vec::new();
        for (u, d) in kf.disparity.iter().enumerate() {
            let (x, y) = (u % kf.grid_width * 8 + 4, u / kf.grid_width * 8 + 4);
            let z = img.depth_m[y * w + x] as f64;
            if z > 0.0 {
                let r = (e.alignment.scale / d / z - 1.0).abs();
                if img.class_id[y * w + x] == rvipe_sim::scene::class::PERSON {
                    person.push(r)
                } else {
                    rel.push(r)
                }
            }
        }
        rel.sort_by(f64::total_cmp);
        let med = rel[rel.len() / 2];
        let bad = rel.iter().filter(|r| **r > 0.1).count() as f64 / rel.len() as f64;
        println!(
            "keyframe at frame {index:>3}: static cells median |depth error| {:.1}%, {:.0}% off by > 10%; person cells {}",
            100.0 * med,
            100.0 * bad,
            person.len()
        );
    }
}
