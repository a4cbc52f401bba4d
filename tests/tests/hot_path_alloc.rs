//! Per-frame and per-iteration work allocates nothing after warm-up: rendering, image
//! pyramids, the flow operator, the dense descriptor and a BA iteration (linearise,
//! Schur + Cholesky solve, step, energy, rollback) and the tracking of a frame between
//! keyframes. Counted per thread, so tests in this binary may run in parallel.

#![allow(clippy::unwrap_used, clippy::expect_used, unsafe_code)]

use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::ba::{BaConfig, BundleAdjuster};
use rvipe_slam::descriptor::{DESCRIPTOR_DIM, Describer};
use rvipe_slam::flow::{AlignerConfig, FlowField, FlowOperator, GrayPyramid, PatchAligner};
use rvipe_tests::fixtures::{Setup, build, perturb};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

fn count() {
    // `try_with`: the thread-local may be gone while a thread shuts down.
    let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards to the system allocator unchanged; only counts calls.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Allocations made by `f` on this thread.
fn allocations(f: impl FnOnce()) -> usize {
    let before = ALLOCATIONS.with(Cell::get);
    f();
    ALLOCATIONS.with(Cell::get) - before
}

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
        let n = allocations(|| {
            for k in 3..60 {
                sim.render(k, &mut image);
            }
        });
        assert_eq!(n, 0, "{scene}: {n} allocations");
    }
}

#[test]
fn pyramids_flow_and_descriptors_allocate_nothing_after_warm_up() {
    let mut sim = Simulator::new(SimConfig {
        width: 320,
        height: 240,
        ..SimConfig::new(SceneName::StaticXyz)
    })
    .unwrap();
    let (mut a, mut b) = (Image::new(320, 240), Image::new(320, 240));
    sim.render(10, &mut a);
    sim.render(12, &mut b);
    let (mut pa, mut pb) = (GrayPyramid::new(), GrayPyramid::new());
    let (gw, gh) = (40, 30);
    let prior: Vec<[f32; 2]> = (0..gw * gh)
        .map(|c| [(c % gw) as f32, (c / gw) as f32])
        .collect();
    let mut op = PatchAligner::new(AlignerConfig::default());
    let mut field = FlowField::default();
    let mut descriptors = vec![0.0; gw * gh * DESCRIPTOR_DIM];
    let mut describer = Describer::new();
    let mut step = || {
        pa.build(&a.rgb, 320, 240, 4).unwrap();
        pb.build(&b.rgb, 320, 240, 4).unwrap();
        op.flow(&pa, &pb, &prior, &mut field).unwrap();
        describer
            .describe(&a.rgb, &pa.levels[0], 8, &mut descriptors)
            .unwrap();
    };
    step();
    let n = allocations(step);
    assert_eq!(n, 0, "{n} allocations");
}

#[test]
fn a_ba_iteration_allocates_nothing_after_warm_up() {
    let truth = build(&Setup {
        embed_dim: 16,
        ..Setup::default()
    })
    .unwrap();
    let mut graph = truth.graph.clone();
    perturb(&mut graph, 1, 0.01, 0.05, 3);
    let mut ba = BundleAdjuster::new(BaConfig {
        parallel: false,
        optimize_intrinsics: true,
        kernel: rvipe_slam::kernel::Kernel::parse("ark").unwrap(),
        ..BaConfig::default()
    });
    ba.optimize(&mut graph).unwrap();
    let n = allocations(|| {
        for _ in 0..3 {
            ba.linearize(&graph).unwrap();
            ba.solve_step(1e-3).unwrap();
            ba.apply_step(&mut graph);
            let _ = ba.energy(&graph);
            ba.rollback(&mut graph);
        }
    });
    assert_eq!(n, 0, "{n} allocations");
}

/// A frame that does not become a keyframe (motion check, pose solve, its pyramid and
/// correspondences held for the next keyframe's edge) reuses pooled buffers once the
/// window is full: the first keyframe to leave returns its frames' buffers, and from
/// then on such a frame allocates nothing on the tracking thread.
#[test]
fn tracking_a_frame_between_keyframes_allocates_nothing_after_warm_up() {
    let (w, h) = (320, 240);
    let config = SimConfig {
        width: w,
        height: h,
        ..SimConfig::new(SceneName::StaticXyz)
    };
    let mut sim = Simulator::new(config).expect("config");
    let mut tracker = rvipe_slam::tracker::Tracker::new(
        rvipe_slam::tracker::TrackerConfig {
            keyframes: rvipe_slam::tracker::KeyframeConfig {
                flow: 1.0,
                ..Default::default()
            },
            // A short window, so that it fills (and starts handing buffers back) well
            // within the 200 frames.
            window: rvipe_slam::tracker::WindowConfig {
                size: 10,
                ..Default::default()
            },
            ..rvipe_slam::tracker::TrackerConfig::default()
        },
        w,
        h,
    );
    let mut image = Image::new(w, h);
    let (mut steady, mut checked, mut allocated) = (false, 0, 0);
    for k in 0..200 {
        sim.render(k, &mut image);
        let mut result = None;
        let t = k as f64 / 30.0;
        let n = allocations(|| {
            result = Some(
                tracker
                    .process(rvipe_slam::tracker::Frame::rgb(&image.rgb, t))
                    .unwrap(),
            )
        });
        steady |= !tracker.take_retired().is_empty();
        if steady && !result.unwrap().keyframe {
            checked += 1;
            allocated += n;
        }
    }
    assert!(checked >= 20, "{checked} frames after the window filled");
    assert_eq!(
        allocated, 0,
        "{allocated} allocations over {checked} frames"
    );
}
