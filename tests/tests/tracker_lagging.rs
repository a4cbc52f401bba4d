//! The frame path ahead of the keyframe work: frames measured against snapshots of the
//! newest keyframe (provisional ones after a proposal) and committed many frames
//! later, as the backend's mapping thread does, against the same stream tracked in
//! step ([`Tracker::process`]).

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::FrameSource;
use rvipe_eval::{Alignment, evaluate};
use rvipe_sim::{SceneName, SimConfig};
use rvipe_slam::tracker::{
    FrameBuffers, FrameFront, KeyframeConfig, KeyframeSnapshot, Measurement, Tracker, TrackerConfig,
};
use std::collections::VecDeque;

const W: usize = 320;
const H: usize = 240;
const FRAMES: usize = 120;

fn config() -> TrackerConfig {
    // A quarter-size image moves half as many grid pixels: a lower keyframe threshold.
    TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 1.0,
            ..Default::default()
        },
        ..TrackerConfig::default()
    }
}

fn stream() -> (Vec<(f64, Vec<u8>)>, Vec<rvipe_calib::StampedPose>) {
    let sim_config = SimConfig {
        width: W,
        height: H,
        ..SimConfig::new(SceneName::StaticXyz)
    };
    let mut source = rvipe_capture::SimSource::new(sim_config).unwrap();
    let sim = rvipe_sim::Simulator::new(sim_config).unwrap();
    let mut frames = Vec::new();
    let mut truth = Vec::new();
    let mut pixels = vec![0u8; 3 * W * H];
    for k in 0..FRAMES {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        frames.push((meta.timestamp_s, pixels.clone()));
        truth.push(rvipe_calib::StampedPose {
            timestamp_s: meta.timestamp_s,
            world_from_camera: sim.world_from_camera(k),
        });
    }
    (frames, truth)
}

/// A measured frame and, for a keyframe proposal, its cells' colours.
type Job = (Measurement, Vec<[u8; 3]>);

fn colours_of(rgb: &[u8]) -> Vec<[u8; 3]> {
    rvipe_slam::tracker::cell_colours(rgb, W, H)
}

#[test]
fn frames_measured_ahead_of_the_keyframe_work_track_like_frames_in_step() {
    let (frames, truth) = stream();
    let mut in_step = Tracker::new(config(), W, H);
    for (t, rgb) in &frames {
        in_step
            .process(rvipe_slam::tracker::Frame::rgb(rgb, *t))
            .unwrap();
    }
    in_step.finish().unwrap();

    // The mapper commits frames at once but takes `LAG` frames' time over a keyframe
    // (`WARMUP_LAG` over the warm-up's): the frames behind it wait in the queue. Its
    // snapshot reaches the frame path one frame after the commit.
    const LAG: usize = 6;
    const WARMUP_LAG: usize = 30;
    const PYRAMIDS: usize = 4;
    let mut mapper = Tracker::new(config(), W, H);
    let mut front = FrameFront::new(mapper.config());
    let mut queue: VecDeque<(usize, Job)> = VecDeque::new();
    let mut in_flight: VecDeque<(usize, KeyframeSnapshot)> = VecDeque::new();
    let mut spare: Vec<FrameBuffers> = Vec::new();
    let mut published = Vec::new();
    let mut released = 0;
    let commit = |mapper: &mut Tracker,
                  (m, colours): Job,
                  spare: &mut Vec<FrameBuffers>,
                  in_flight: &mut VecDeque<(usize, KeyframeSnapshot)>| {
        let mut colours = Some(colours);
        let (result, back) = mapper
            .commit(m, &mut || colours.take().unwrap(), None, None)
            .unwrap();
        spare.push(back);
        if result.keyframe {
            in_flight.push_back((1, mapper.keyframe_snapshot().unwrap()));
        }
    };
    let warmup = config().window.warmup;
    for (k, (t, rgb)) in frames.iter().enumerate() {
        // Snapshots that arrived.
        for (wait, _) in in_flight.iter_mut() {
            *wait -= 1;
        }
        while in_flight.front().is_some_and(|(wait, _)| *wait == 0) {
            front.adopt(in_flight.pop_front().unwrap().1);
        }
        let mut buffers = spare.pop().unwrap_or_default();
        buffers
            .pyramid_mut()
            .build(rgb, W, H, config().flow.levels)
            .unwrap();
        assert!(!front.needs_keyframe(), "the first keyframe came back");
        let mut m = front.measure(buffers, *t).unwrap();
        if let Some(p) = m.world_from_camera() {
            published.push(rvipe_calib::StampedPose {
                timestamp_s: *t,
                world_from_camera: p,
            });
        }
        // Deep in the queue, frames go without their pyramids.
        if queue.len() >= PYRAMIDS
            && let Some(p) = m.release_pyramid()
        {
            released += 1;
            spare.push(FrameBuffers::from_pyramid(p));
        }
        front.accept(&m);
        let colours = if m.result().keyframe {
            colours_of(rgb)
        } else {
            Vec::new()
        };
        queue.push_back((k, (m, colours)));
        while let Some((at, (m, _))) = queue.front() {
            let lag = match mapper.keyframe_count() + 1 {
                1 => 0,
                _ if !m.result().keyframe => 0,
                n if n == warmup => WARMUP_LAG,
                _ => LAG,
            };
            if k < at + lag {
                break;
            }
            let job = queue.pop_front().unwrap().1;
            commit(&mut mapper, job, &mut spare, &mut in_flight);
        }
    }
    while let Some((_, job)) = queue.pop_front() {
        commit(&mut mapper, job, &mut spare, &mut in_flight);
    }
    mapper.finish().unwrap();

    let stamps = |t: &Tracker| -> Vec<f64> {
        t.keyframe_trajectory()
            .iter()
            .map(|p| p.timestamp_s)
            .collect()
    };
    assert_eq!(stamps(&mapper), stamps(&in_step), "the same keyframes");
    assert!(released > FRAMES / 4, "{released} pyramids released");
    let (a, b) = (mapper.trajectory(), in_step.trajectory());
    assert_eq!(a.len(), FRAMES, "every frame committed and posed");
    let ate = |est: &[rvipe_calib::StampedPose]| {
        evaluate(&truth, est, Alignment::Sim3, 1e-6)
            .unwrap()
            .ate_m
            .rmse
    };
    let (lagging, stepped, live) = (ate(&a), ate(&b), ate(&published));
    eprintln!(
        "ATE: committed behind {lagging:.4} m, in step {stepped:.4} m, published at once {live:.4} m over {} frames",
        published.len()
    );
    assert!(
        lagging < 1.3 * stepped + 0.001,
        "{lagging} vs {stepped} in step"
    );
    // After the warm-up solve every frame had its pose at once, but those that came
    // while it ran and until the keyframes proposed meanwhile were committed.
    let warmup_done = stamps(&in_step)[config().window.warmup - 1];
    let after = frames.iter().filter(|(t, _)| *t > warmup_done).count();
    eprintln!(
        "{} poses published, {after} frames after the warm-up",
        published.len()
    );
    assert!(
        published.len() + WARMUP_LAG + LAG >= after,
        "{} of {after}",
        published.len()
    );
    assert!(live < 0.02, "published poses {live}");
}
