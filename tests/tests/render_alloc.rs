//! Rendering a frame into reused buffers allocates nothing after the first frames.

#![allow(clippy::unwrap_used, clippy::expect_used, unsafe_code)]

use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

struct Counting;
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn steady_state_rendering_allocates_nothing() {
    for scene in [SceneName::WalkingHalfsphere, SceneName::SittingXyz] {
        let config = SimConfig {
            width: 80,
            height: 60,
            frames: 60,
            ..SimConfig::new(scene)
        };
        let mut sim = Simulator::new(config).expect("config");
        let mut image = Image::new(80, 60);
        for k in 0..3 {
            sim.render(k, &mut image);
        }
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        for k in 3..60 {
            sim.render(k, &mut image);
        }
        let after = ALLOCATIONS.load(Ordering::Relaxed);
        assert_eq!(after - before, 0, "{scene}: {} allocations", after - before);
    }
}
