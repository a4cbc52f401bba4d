//! Frames through both transports: in place, latest-wins, across processes, and
//! without allocation in steady state for the in-process twin.

#![allow(clippy::unwrap_used, clippy::expect_used, unsafe_code)]

use rvipe_ipc::shm::{
    FrameServiceConfig, ShmFeaturesPublisher, ShmFeaturesSubscriber, ShmFramePublisher,
    ShmFrameSubscriber, ShmMessagePublisher, ShmMessageSubscriber, SliceServiceConfig,
};
use rvipe_ipc::{
    FeaturesHeader, FrameHeader, Header, IpcError, MessagePublisher, MessageSubscriber,
    PoseMessage, SlicePublisher, SliceSubscriber, StatsMessage, feature_status, local,
    pixel_format,
};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::{Duration, Instant};

struct Counting;
thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
    static ALLOCATED_BYTES: Cell<usize> = const { Cell::new(0) };
}
// SAFETY: forwards to the system allocator unchanged; only counts calls and bytes.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        let _ = ALLOCATED_BYTES.try_with(|c| c.set(c.get() + layout.size()));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
}
#[global_allocator]
static GLOBAL: Counting = Counting;

const W: u32 = 64;
const H: u32 = 48;

fn header(seq: u64) -> FrameHeader {
    FrameHeader {
        seq,
        capture_time_ns: seq * 33_333_333,
        timestamp_s: seq as f64 / 30.0,
        width: W,
        height: H,
        pixel_format: pixel_format::RGB8,
        stride: 3 * W,
    }
}

/// A recognisable pixel pattern for frame `seq`.
fn pattern(seq: u64, i: usize) -> u8 {
    (seq as usize * 31 + i * 7) as u8
}

fn prefix(test: &str) -> String {
    format!("rvipe-test-{}-{test}", std::process::id())
}

fn check_frame(h: &FrameHeader, pixels: &[u8]) {
    assert_eq!(pixels.len(), h.payload_len());
    assert!(
        pixels
            .iter()
            .enumerate()
            .all(|(i, &p)| p == pattern(h.seq, i)),
        "frame {} corrupted",
        h.seq
    );
}

#[test]
fn local_frames_are_latest_wins_and_written_once() {
    let (mut tx, mut rx) = local::channel(3 * (W * H) as usize, 3);
    let mut fills = 0;
    for seq in 0..3 {
        tx.publish(header(seq), &mut |px| {
            fills += 1;
            px.iter_mut()
                .enumerate()
                .for_each(|(i, p)| *p = pattern(seq, i));
        })
        .unwrap();
    }
    assert_eq!(fills, 3, "one write per frame");
    let mut got = None;
    let skipped = rx.newest(&mut |h, px| {
        check_frame(h, px);
        got = Some(h.seq);
    });
    assert_eq!((skipped.unwrap(), got), (Some(2), Some(2)));
    assert!(
        rx.newest(&mut |_, _| panic!("nothing new"))
            .unwrap()
            .is_none()
    );
    let too_big = FrameHeader {
        height: 2 * H,
        ..header(9)
    };
    assert!(matches!(
        tx.publish(too_big, &mut |_| {}),
        Err(IpcError::TooLarge { .. })
    ));
}

#[test]
fn local_steady_state_allocates_nothing() {
    let (mut tx, mut rx) = local::channel(3 * (W * H) as usize, 2);
    let mut round = |seq: u64| {
        tx.publish(header(seq), &mut |px| {
            px.iter_mut()
                .enumerate()
                .for_each(|(i, p)| *p = pattern(seq, i))
        })
        .unwrap();
        rx.newest(&mut check_frame).unwrap();
    };
    round(0);
    let before = ALLOCATIONS.with(Cell::get);
    for seq in 1..100 {
        round(seq);
    }
    assert_eq!(ALLOCATIONS.with(Cell::get) - before, 0);
}

#[test]
fn shared_memory_1080p_frames_are_written_once_and_never_copied_to_the_heap() {
    let (w, h) = (1920u32, 1080u32);
    let len = 3 * (w * h) as usize;
    let cfg = FrameServiceConfig {
        max_len: len,
        ..FrameServiceConfig::default()
    };
    let p = prefix("written-once");
    let mut rx = ShmFrameSubscriber::create(&p, cfg).unwrap();
    let mut tx = ShmFramePublisher::create(&p, cfg).unwrap();
    let (mut fills, mut bytes_written) = (0usize, 0usize);
    let mut round = |seq: u64, fills: &mut usize, written: &mut usize| {
        let hdr = FrameHeader {
            width: w,
            height: h,
            stride: 3 * w,
            ..header(seq)
        };
        tx.publish(hdr, &mut |px| {
            // The only writer of the frame's bytes, straight into the loaned sample.
            *fills += 1;
            *written += px.len();
            px.iter_mut()
                .enumerate()
                .for_each(|(i, p)| *p = pattern(seq, i))
        })
        .unwrap();
        let mut seen = false;
        rx.newest(&mut |got, px| {
            assert_eq!((got.seq, px.len()), (seq, len));
            assert!(
                px.iter()
                    .step_by(997)
                    .enumerate()
                    .all(|(k, &v)| v == pattern(seq, k * 997)),
                "the reader sees the writer's bytes in place"
            );
            seen = true;
        })
        .unwrap();
        assert!(seen);
    };
    for seq in 0..3 {
        round(seq, &mut fills, &mut bytes_written);
    }
    let (calls, bytes) = (ALLOCATIONS.with(Cell::get), ALLOCATED_BYTES.with(Cell::get));
    let rounds = 30;
    for seq in 3..3 + rounds {
        round(seq, &mut fills, &mut bytes_written);
    }
    let (calls, bytes) = (
        ALLOCATIONS.with(Cell::get) - calls,
        ALLOCATED_BYTES.with(Cell::get) - bytes,
    );
    eprintln!("{rounds} frames of {len} B: {calls} allocations, {bytes} B on the heap");
    // Each frame's bytes were written exactly once (by the fill) ...
    assert_eq!(fills, 3 + rounds as usize);
    assert_eq!(bytes_written, fills * len);
    // ... and no frame-sized buffer came from the heap on either side: nothing copied
    // the pixels out of shared memory.
    assert!(
        bytes < len / 100,
        "{bytes} B allocated over {rounds} frames"
    );
}

#[test]
fn shared_memory_frames_arrive_intact_and_latest_wins() {
    let cfg = FrameServiceConfig {
        max_len: 3 * (W * H) as usize,
        ..FrameServiceConfig::default()
    };
    let p = prefix("latest");
    let mut rx = ShmFrameSubscriber::create(&p, cfg).unwrap();
    let mut tx = ShmFramePublisher::create(&p, cfg).unwrap();
    for seq in 0..5 {
        tx.publish(header(seq), &mut |px| {
            px.iter_mut()
                .enumerate()
                .for_each(|(i, p)| *p = pattern(seq, i))
        })
        .unwrap();
    }
    let mut got = None;
    let skipped = rx
        .newest(&mut |h, px| {
            check_frame(h, px);
            got = Some(h.seq);
        })
        .unwrap();
    // The subscriber keeps the newest two; the one before the newest is skipped.
    assert_eq!(got, Some(4));
    assert_eq!(skipped, Some(1));
    assert!(
        rx.newest(&mut |_, _| panic!("nothing new"))
            .unwrap()
            .is_none()
    );
}

/// Runs only as the child process of `frames_cross_process_boundaries`.
#[test]
fn child_publisher() {
    let Ok(p) = std::env::var("RVIPE_IPC_CHILD_PREFIX") else {
        return;
    };
    let cfg = FrameServiceConfig {
        max_len: 3 * (W * H) as usize,
        ..FrameServiceConfig::default()
    };
    let mut tx = ShmFramePublisher::create(&p, cfg).unwrap();
    for seq in 0..40 {
        tx.publish(header(seq), &mut |px| {
            px.iter_mut()
                .enumerate()
                .for_each(|(i, p)| *p = pattern(seq, i))
        })
        .unwrap();
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn frames_cross_process_boundaries() {
    let cfg = FrameServiceConfig {
        max_len: 3 * (W * H) as usize,
        ..FrameServiceConfig::default()
    };
    let p = prefix("cross");
    let mut rx = ShmFrameSubscriber::create(&p, cfg).unwrap();
    let mut child = std::process::Command::new(std::env::current_exe().unwrap())
        .args(["--exact", "child_publisher", "--nocapture"])
        .env("RVIPE_IPC_CHILD_PREFIX", &p)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let (mut frames, mut last) = (0, None);
    let deadline = Instant::now() + Duration::from_secs(20);
    while last != Some(39) && Instant::now() < deadline {
        rx.newest(&mut |h, px| {
            check_frame(h, px);
            assert!(last.is_none_or(|l| h.seq > l), "out of order");
            last = Some(h.seq);
            frames += 1;
        })
        .unwrap();
        std::thread::sleep(Duration::from_millis(2));
    }
    assert!(child.wait().unwrap().success());
    assert_eq!(last, Some(39), "the newest frame arrives");
    assert!(frames >= 5, "only {frames} frames seen");
}

fn features_header(seq: u64) -> FeaturesHeader {
    FeaturesHeader {
        seq,
        width: W,
        height: H,
        dim: 4,
        status: feature_status::OK,
        ..Default::default()
    }
}

#[test]
fn headers_reject_what_they_do_not_describe() {
    let h = header(0);
    assert!(h.validate(h.payload_len()).is_ok());
    assert!(matches!(
        h.validate(h.payload_len() - 1),
        Err(IpcError::HeaderMismatch { .. })
    ));
    let bad = [
        FrameHeader {
            pixel_format: 77,
            ..h
        },
        FrameHeader { stride: W, ..h },
        FrameHeader { width: 0, ..h },
        FrameHeader {
            height: 100_000,
            ..h
        },
    ];
    for b in bad {
        assert!(b.validate(b.payload_len()).is_err(), "{b:?} accepted");
    }
    let f = features_header(0);
    assert_eq!(f.payload_len(), (W * H) as usize + 48 * 3 + 48 * 4);
    assert!(f.validate(f.payload_len()).is_ok());
    for b in [
        FeaturesHeader { dim: 0, ..f },
        FeaturesHeader {
            status: feature_status::NONE,
            ..f
        },
        FeaturesHeader { status: 9, ..f },
        FeaturesHeader { width: 4, ..f },
        FeaturesHeader { dim: 1 << 20, ..f },
        FeaturesHeader {
            intrinsics: [f32::NAN, 100.0, 32.0, 24.0],
            ..f
        },
        FeaturesHeader {
            intrinsics: [100.0, 0.0, 32.0, 24.0],
            ..f
        },
    ] {
        assert!(b.validate(b.payload_len()).is_err(), "{b:?} accepted");
    }
    let none = FeaturesHeader {
        dim: 0,
        status: feature_status::NONE,
        ..f
    };
    assert!(none.validate(none.payload_len()).is_ok());
    let seeded = FeaturesHeader {
        intrinsics: [100.0, 101.0, 33.0, 23.0],
        ..f
    };
    assert!(seeded.validate(seeded.payload_len()).is_ok());
}

type SendUnchecked<'a> = &'a mut dyn FnMut(FeaturesHeader, usize, &mut dyn FnMut(&mut [f32]));

/// Publishes seq 0..5 (seq 2 malformed) and checks oldest-first reads over `rx`.
fn ordered_with_one_rogue(send: SendUnchecked, rx: &mut dyn SliceSubscriber<FeaturesHeader, f32>) {
    for seq in 0..5 {
        let h = features_header(seq);
        let len = if seq == 2 {
            h.payload_len() - 3
        } else {
            h.payload_len()
        };
        send(h, len, &mut |p| {
            let (intensity, _, features) = h.parts_mut(p);
            intensity.fill(seq as f32);
            features.fill(-(seq as f32));
        });
    }
    let mut seen = Vec::new();
    while rx
        .next(&mut |h, p| {
            assert_eq!(h.intensity(p)[7], h.seq as f32);
            assert_eq!(h.features(p)[0], -(h.seq as f32));
            seen.push(h.seq);
        })
        .unwrap()
    {}
    // The queue holds four: seq 0 was overwritten; seq 2 was rejected.
    assert_eq!(seen, vec![1, 3, 4]);
    assert_eq!(rx.rejected(), 1);
}

#[test]
fn local_features_queue_in_order_and_reject_garbage() {
    let max = features_header(0).payload_len();
    let (mut tx, mut rx) = local::slice_channel::<FeaturesHeader, f32>(max, 4);
    ordered_with_one_rogue(
        &mut |h, len, fill| tx.publish_unchecked(h, len, fill).unwrap(),
        &mut rx,
    );
}

#[test]
fn shared_memory_features_queue_in_order_and_reject_garbage() {
    let cfg = SliceServiceConfig {
        max_len: features_header(0).payload_len(),
        subscriber_buffer: 4,
        max_ports: 4,
    };
    let p = prefix("features");
    let mut rx = ShmFeaturesSubscriber::create(&p, cfg).unwrap();
    let mut tx = ShmFeaturesPublisher::create(&p, cfg).unwrap();
    ordered_with_one_rogue(
        &mut |h, len, fill| tx.publish_unchecked(h, len, fill).unwrap(),
        &mut rx,
    );
    // A rogue frame publisher: wrong length and an unknown pixel format are rejected.
    let fcfg = FrameServiceConfig {
        max_len: 3 * (W * H) as usize,
        subscriber_buffer: 4,
        ..FrameServiceConfig::default()
    };
    let mut frx = ShmFrameSubscriber::create(&p, fcfg).unwrap();
    let mut ftx = ShmFramePublisher::create(&p, fcfg).unwrap();
    ftx.publish(header(0), &mut |px| px.fill(1)).unwrap();
    ftx.publish_unchecked(header(1), 10, &mut |_| {}).unwrap();
    let odd = FrameHeader {
        pixel_format: 99,
        ..header(2)
    };
    ftx.publish_unchecked(odd, odd.payload_len(), &mut |_| {})
        .unwrap();
    let mut got = None;
    frx.newest(&mut |h, _| got = Some(h.seq)).unwrap();
    assert_eq!((got, frx.rejected()), (Some(0), 2));
}

#[test]
fn poses_and_stats_pass_in_order() {
    let p = prefix("messages");
    let mut poses = ShmMessageSubscriber::<PoseMessage>::create(&p).unwrap();
    let mut tx = ShmMessagePublisher::<PoseMessage>::create(&p).unwrap();
    for seq in 0..3 {
        tx.send(&PoseMessage {
            seq,
            ..Default::default()
        })
        .unwrap();
    }
    let mut seqs = Vec::new();
    assert_eq!(poses.drain(&mut |m| seqs.push(m.seq)).unwrap(), 3);
    assert_eq!(seqs, vec![0, 1, 2]);

    let (mut stx, mut srx) = local::message_channel::<StatsMessage>(2);
    for name in ["capture", "infer", "a-very-long-stage-name"] {
        stx.send(&StatsMessage::named(name)).unwrap();
    }
    let mut names = Vec::new();
    srx.drain(&mut |m| names.push(m.stage_name().to_string()))
        .unwrap();
    assert_eq!(names, vec!["infer", "a-very-long-stag"]);
}
