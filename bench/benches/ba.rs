//! Criterion: one dense-BA Gauss–Newton iteration (linearise + Schur solve) on a
//! 16-keyframe, 48-edge window at 80×60, embeddings k = 64, one thread: every embedding
//! term linearised exactly, and every one by its model (`BaConfig::embed_reuse_px`);
//! and one full solve (`BundleAdjuster::optimize`: the default four iterations and reuse)
//! from the same perturbed start.

use criterion::{Criterion, criterion_group, criterion_main};
use rvipe_slam::ba::{BaConfig, BundleAdjuster};
use rvipe_slam::kernel::Kernel;
use rvipe_tests::fixtures::{Setup, build, perturb};

fn gn_iteration(c: &mut Criterion) {
    let Ok(truth) = build(&Setup {
        scene: rvipe_sim::SceneName::WalkingXyz,
        keyframes: 16,
        stride: 4,
        width: 80,
        height: 60,
        radius: 4,
        max_edges: 48,
        embed_dim: 64,
        ..Setup::default()
    }) else {
        return;
    };
    let mut graph = truth.graph;
    perturb(&mut graph, 1, 0.01, 0.05, 3);
    let ark = || Kernel::parse("ark").unwrap_or(Kernel::Off);
    // Every embedding term linearised exactly, and every one by the model of the
    // previous linearisation (the same state again: a solve's later iterations at rest).
    // Without the `embedding-residual` feature there is no embedding term: one run.
    #[cfg(feature = "embedding-residual")]
    let runs = [
        ("ba_gn_iteration_k64_1thread", 0.0),
        (
            "ba_gn_iteration_k64_1thread_embedding_models",
            BaConfig::default().embed_reuse_px,
        ),
    ];
    #[cfg(not(feature = "embedding-residual"))]
    let runs = [("ba_gn_iteration_1thread", 0.0)];
    for (name, _reuse) in runs {
        let mut ba = BundleAdjuster::new(BaConfig {
            kernel: ark(),
            parallel: false,
            #[cfg(feature = "embedding-residual")]
            embed_reuse_px: _reuse,
            ..BaConfig::default()
        });
        // A solve's start (exact, gives every pixel its model); the timed iterations
        // are a solve's later ones.
        let _ = ba.linearize(&graph);
        c.bench_function(name, |b| {
            b.iter(|| {
                let e = ba.linearize_again(&graph).map(|e| e.to_bits()).unwrap_or(0);
                let ok = ba.solve_step(1e-4).is_ok();
                (e, ok)
            })
        });
    }
    // Each sample solves again from the same start, the adjuster's buffers reused (as
    // the tracker's are from one solve to the next).
    let mut ba = BundleAdjuster::new(BaConfig {
        kernel: ark(),
        parallel: false,
        ..BaConfig::default()
    });
    let mut solved = graph.clone();
    let mut group = c.benchmark_group("ba_solve");
    group.sample_size(10);
    group.bench_function("ba_full_solve_k64_1thread", |b| {
        b.iter(|| {
            solved.clone_from(&graph);
            ba.optimize(&mut solved)
                .map(|r| r.linearizations)
                .unwrap_or(0)
        })
    });
    group.finish();
}

criterion_group!(benches, gn_iteration);
criterion_main!(benches);
