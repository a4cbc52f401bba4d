//! Frames through both transports: in place, latest-wins, across processes, and
//! without allocation in steady state for the in-process twin.

#![allow(clippy::unwrap_used, clippy::expect_used, unsafe_code)]

use rvipe_ipc::shm::{FrameServiceConfig, ShmFramePublisher, ShmFrameSubscriber};
use rvipe_ipc::{FrameHeader, FramePublisher, FrameSubscriber, IpcError, local, pixel_format};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::time::{Duration, Instant};

struct Counting;
thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}
// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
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
