//! The tracking loop on frames it cannot use as they come: a camera that stands still
//! (bounded buffers, what it drops counted) and frames with nothing to track (lost,
//! counted, survived).

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;

use common::setup;
use rvipe_capture::FrameSource;
use rvipe_eval::{Alignment, evaluate};
use rvipe_sim::SceneName;
use rvipe_slam::tracker::{CalibrationConfig, Frame, KeyframeConfig, Tracker, TrackerConfig};

/// A camera that stops after the warm-up: its frames keep coming and get poses, but
/// only the newest few of them hold correspondences and pyramids (without the still
/// gap, so that no keyframe comes to release them).
#[test]
fn a_camera_standing_still_holds_bounded_buffers() {
    let config = TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 1.0,
            still_gap: 0,
            ..Default::default()
        },
        ..TrackerConfig::default()
    };
    let (mut source, _, mut tracker) = setup(SceneName::StaticXyz, config);
    let mut pixels = vec![0u8; 3 * 320 * 240];
    let mut t = 0.0;
    while tracker.focal_sweep().is_none() {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        t = meta.timestamp_s;
        tracker.process(Frame::rgb(&pixels, t)).unwrap();
    }
    let keyframes = tracker.keyframe_count();
    let mut held = Vec::new();
    for k in 1..=80 {
        let r = tracker
            .process(Frame::rgb(&pixels, t + k as f64 * 0.033))
            .unwrap();
        assert!(!r.keyframe, "a still camera makes no keyframe");
        held.push(tracker.held_frame_buffers());
    }
    // The window's earlier frames hold theirs until their keyframes leave; the still
    // frames add at most MAX_HELD_PYRAMIDS (the newest).
    let cap = rvipe_slam::tracker::MAX_HELD_PYRAMIDS;
    assert_eq!(held[cap + 3], held[79], "held buffers grew: {:?}", held[79]);
    assert!(held[79].1 <= cap + held[0].1, "{:?} pyramids", held[79]);
    assert_eq!(tracker.keyframe_count(), keyframes);
    tracker.finish().unwrap();
    assert_eq!(tracker.stats().unposed_frames, 0);
    let trajectory = tracker.trajectory();
    assert_eq!(trajectory.len(), tracker.frames(), "every frame has a pose");
    // The still frames sit where the last one before them does.
    let last = trajectory.last().unwrap().world_from_camera;
    let before = trajectory[trajectory.len() - 81].world_from_camera;
    let moved = (last.translation - before.translation).norm();
    assert!(moved < 1e-3, "still frames moved {moved}");
}

#[test]
fn a_camera_still_from_the_start_holds_bounded_buffers_and_counts_what_it_drops() {
    // One keyframe for the whole run: no still gap.
    let config = TrackerConfig {
        keyframes: KeyframeConfig {
            still_gap: 0,
            ..Default::default()
        },
        ..TrackerConfig::default()
    };
    let (mut source, _, mut tracker) = setup(SceneName::StaticXyz, config);
    let mut pixels = vec![0u8; 3 * 320 * 240];
    let meta = source.next_frame(&mut pixels).unwrap().unwrap();
    let still = 300;
    for k in 0..=still {
        let r = tracker
            .process(Frame::rgb(&pixels, meta.timestamp_s + k as f64 * 0.033))
            .unwrap();
        assert_eq!(r.keyframe, k == 0);
        let (cells, pyramids) = tracker.held_frame_buffers();
        assert!(
            cells <= rvipe_slam::tracker::MAX_UNPOSED_HELD,
            "{cells} frames hold cells"
        );
        assert!(
            pyramids <= rvipe_slam::tracker::MAX_HELD_PYRAMIDS,
            "{pyramids} pyramids"
        );
    }
    assert!(tracker.focal_sweep().is_none(), "no warm-up without motion");
    let dropped = still - rvipe_slam::tracker::MAX_UNPOSED_HELD;
    assert_eq!(tracker.stats().unposed_frames, dropped);
    tracker.finish().unwrap();
    // Every frame is accounted for: posed (against the one keyframe) or counted.
    assert_eq!(
        tracker.trajectory().len() + tracker.stats().unposed_frames,
        tracker.frames()
    );
    assert_eq!(tracker.stats().unposed_frames, dropped);
}

/// Frames with no texture (uniform grey) or nothing of the scene (noise, as if the
/// lens were covered) in the middle of a tracked run: reported lost, never keyframes,
/// left out of the trajectory and counted; tracking resumes on the frames after them.
#[test]
fn frames_with_nothing_to_track_are_lost_counted_and_survived() {
    let config = TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 1.0,
            ..Default::default()
        },
        ..TrackerConfig::default()
    };
    let (mut source, sim, _) = setup(SceneName::StaticXyz, config);
    let config = TrackerConfig {
        calibration: CalibrationConfig {
            intrinsics: Some(sim.intrinsics()),
            ..config.calibration
        },
        ..config
    };
    let mut tracker = Tracker::new(config, 320, 240);
    let mut pixels = vec![0u8; 3 * 320 * 240];
    let mut truth = Vec::new();
    let (grey, noise) = (60..64, 64..67);
    let mut seed = 12345u32;
    let mut states = Vec::new();
    for k in 0..120 {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        if grey.contains(&k) {
            pixels.fill(128);
        } else if noise.contains(&k) {
            for p in pixels.iter_mut() {
                seed = seed.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                *p = (seed >> 24) as u8;
            }
        }
        let r = tracker
            .process(Frame::rgb(&pixels, meta.timestamp_s))
            .unwrap();
        states.push((r.state, r.keyframe, r.confident_cells));
        truth.push(rvipe_calib::StampedPose {
            timestamp_s: meta.timestamp_s,
            world_from_camera: sim.world_from_camera(k),
        });
    }
    tracker.finish().unwrap();
    use rvipe_slam::tracker::TrackingState::{Lost, Tracking};
    for k in grey.clone().chain(noise.clone()) {
        let (state, keyframe, cells) = states[k];
        assert!(state == Lost && !keyframe, "frame {k}: {:?}", states[k]);
        assert!(cells < 12, "frame {k}: {cells} confident cells");
    }
    let blanked = grey.len() + noise.len();
    assert_eq!(tracker.stats().lost_frames, blanked);
    assert!(
        states[67..].iter().all(|s| s.0 == Tracking),
        "tracking resumes: {:?}",
        &states[67..]
    );
    assert!(states[67..].iter().any(|s| s.1), "keyframes after the gap");
    // The blank frames have no pose; every other frame has one.
    let trajectory = tracker.trajectory();
    assert_eq!(tracker.stats().unposed_frames, blanked);
    assert_eq!(trajectory.len() + blanked, tracker.frames());
    let ate = evaluate(&truth, &trajectory, Alignment::Sim3, 1e-6).unwrap();
    eprintln!(
        "ATE {:.4} m over {} frames",
        ate.ate_m.rmse,
        trajectory.len()
    );
    assert!(ate.ate_m.rmse < 0.005, "ATE {}", ate.ate_m.rmse);
}
