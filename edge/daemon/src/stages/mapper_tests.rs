//! Tests of the mapping thread: a full queue, in-step keyframes, deferred keyframes.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use super::*;
use rvipe_capture::FrameSource;
use rvipe_slam::tracker::{KeyframeConfig, TrackerConfig};

/// What [`run`] gives back.
struct Run {
    tracker: Tracker,
    dropped: u64,
    deferred: u64,
    /// Frames with a pose on the frame path.
    posed: usize,
    /// The keyframe work's split ([`SplitStats::summary`]).
    split: std::collections::BTreeMap<String, crate::report::Percentiles>,
}

/// Frames of a 320×240 stream through the mapping thread within `limits`, as fast
/// as they can be measured (with `warm_up_in_step`, each waits for the frames before
/// it to be committed until the warm-up is done); the finished tracker and the
/// mapper's counts.
fn run(limits: MapperLimits, frames: usize, warm_up_in_step: bool) -> Run {
    let (w, h) = (320, 240);
    let sim = rvipe_sim::SimConfig {
        width: w,
        height: h,
        ..rvipe_sim::SimConfig::new(rvipe_sim::SceneName::StaticXyz)
    };
    let mut source = rvipe_capture::SimSource::new(sim).unwrap();
    let config = TrackerConfig {
        keyframes: KeyframeConfig {
            flow: 1.0,
            ..Default::default()
        },
        ..TrackerConfig::default()
    };
    let tag = format!("{}-{}", limits.queue, limits.keyframes_in_flight);
    let out = std::env::temp_dir().join(format!("rvipe-mapper-{}-{tag}", std::process::id()));
    std::fs::create_dir_all(&out).unwrap();
    let builder = Arc::new(Mutex::new(MapBuilder::new(&out, None, "none", 0)));
    let budget = (Arc::new(AtomicU64::new(u64::MAX)), 0.0);
    let tracker = Tracker::new(config, w, h);
    let mut mapper =
        ThreadedMapper::spawn(tracker, (w, h), limits, builder, out.clone(), budget).unwrap();
    let (mut pixels, mut intensity) = (vec![0u8; 3 * w * h], vec![0f32; w * h]);
    let mut posed = 0;
    for _ in 0..frames {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        rvipe_slam::flow::rgb_to_intensity(&pixels, &mut intensity);
        let mut colours = || rvipe_slam::tracker::cell_colours(&pixels, w, h);
        let pixels = Pixels::Intensity {
            intensity: &intensity,
            colours: &mut colours,
        };
        while warm_up_in_step && !mapper.warmed_up && mapper.depth() > 0 {
            std::thread::sleep(std::time::Duration::from_millis(1));
        }
        let o = mapper.frame(Frame::of(pixels, meta.timestamp_s)).unwrap();
        posed += usize::from(o.world_from_camera.is_some());
        // What the backend's stats report: never past the queue.
        let depth = mapper.depth();
        assert!(depth <= limits.queue as u64, "depth {depth}");
    }
    let (dropped, deferred) = (mapper.dropped, mapper.deferred);
    assert_eq!(mapper.shared.errors.load(Ordering::Relaxed), 0);
    let shared = Arc::clone(&mapper.shared);
    let mut tracker = mapper.finish().unwrap();
    let split = shared.keyframe_split.lock().unwrap().summary();
    tracker.finish().unwrap();
    let _ = std::fs::remove_dir_all(out);
    Run {
        tracker,
        dropped,
        deferred,
        posed,
        split,
    }
}

/// No limit on the keyframes in flight: only the queue bounds the mapping thread.
fn queue_only(queue: usize) -> MapperLimits {
    MapperLimits {
        queue,
        keyframes_in_flight: usize::MAX,
    }
}

#[test]
fn a_full_queue_drops_frames_counted_and_keeps_every_other() {
    let frames = 100;
    let Run {
        tracker,
        dropped,
        posed,
        ..
    } = run(queue_only(2), frames, false);
    eprintln!(
        "queue 2: {dropped} dropped, {} keyframes, {posed} posed at once",
        tracker.keyframe_count()
    );
    // Frames come as fast as they are measured: the keyframe work keeps the queue
    // full.
    assert!(dropped > 0, "nothing dropped");
    let committed = tracker.trajectory().len() + tracker.stats().unposed_frames;
    assert_eq!(
        committed as u64 + dropped,
        frames as u64,
        "every frame accounted for"
    );
    // Keyframe proposals that found it full were made again later.
    assert!(tracker.keyframe_count() >= 2);
}

#[test]
fn with_room_every_frame_is_committed_and_the_keyframes_match_in_step() {
    let frames = 100;
    let Run {
        tracker,
        dropped,
        split,
        ..
    } = run(queue_only(MAPPER_QUEUE), frames, false);
    assert_eq!(dropped, 0);
    assert_eq!(tracker.trajectory().len(), frames);
    // Every keyframe after the first was timed, part by part.
    let timed = tracker.keyframe_count() as u64 - 1;
    for part in ["insert", "refresh", "solve", "slide", "write", "fuse"] {
        let count = split.get(part).map(|p| p.count as u64);
        assert_eq!(count, Some(timed), "{part}: {split:?}");
    }
    let mean = |part: &str| split.get(part).and_then(|p| p.mean_ms).unwrap_or(0.0);
    assert!(mean("refresh") > 0.0 && mean("solve") > 0.0, "{split:?}");
    // The same stream tracked in step picks the same keyframes.
    let mut in_step = Tracker::new(
        TrackerConfig {
            keyframes: KeyframeConfig {
                flow: 1.0,
                ..Default::default()
            },
            ..TrackerConfig::default()
        },
        320,
        240,
    );
    let sim = rvipe_sim::SimConfig {
        width: 320,
        height: 240,
        ..rvipe_sim::SimConfig::new(rvipe_sim::SceneName::StaticXyz)
    };
    let mut source = rvipe_capture::SimSource::new(sim).unwrap();
    let mut pixels = vec![0u8; 3 * 320 * 240];
    for _ in 0..frames {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        in_step
            .process(rvipe_slam::tracker::Frame::rgb(&pixels, meta.timestamp_s))
            .unwrap();
    }
    in_step.finish().unwrap();
    let stamps = |t: &Tracker| -> Vec<f64> {
        t.keyframe_trajectory()
            .iter()
            .map(|p| p.timestamp_s)
            .collect()
    };
    assert_eq!(stamps(&tracker), stamps(&in_step));
}

#[test]
fn keyframes_give_way_to_frames_when_the_keyframe_work_falls_behind() {
    let frames = 100;
    let limits = MapperLimits {
        queue: MAPPER_QUEUE,
        keyframes_in_flight: 1,
    };
    let Run {
        tracker,
        dropped,
        deferred,
        posed,
        ..
    } = run(limits, frames, true);
    eprintln!(
        "one keyframe in flight: {deferred} deferred, {} keyframes, {posed} posed at once",
        tracker.keyframe_count()
    );
    // Frames come as fast as they are measured, faster than the keyframe work: the
    // proposals made meanwhile become plain frames, and every frame is committed.
    assert_eq!(dropped, 0);
    assert!(deferred > 0, "nothing deferred");
    assert_eq!(tracker.trajectory().len(), frames);
    assert!(
        tracker.keyframe_count() >= 3,
        "{}",
        tracker.keyframe_count()
    );
    assert!(posed > frames / 2, "{posed} posed at once");
}
