//! `rvipe-bench ba`: one Gauss–Newton iteration and one full solve of dense BA on a
//! window built from simulator ground truth.

use anyhow::{Result, anyhow};
use rvipe_slam::ba::{BaConfig, BaReport, BundleAdjuster, Graph};
use rvipe_slam::kernel::Kernel;
use rvipe_tests::fixtures::{Setup, add_target_noise, build, perturb};
use std::time::Instant;

/// `--k`'s default: the embedding term's sizes where the build has it, else none.
pub const DEFAULT_KS: &str = if cfg!(feature = "embedding-residual") {
    "64,256"
} else {
    "0"
};

/// What `rvipe-bench ba` measures.
#[derive(Debug, Clone)]
pub struct BaBench {
    /// Keyframes in the window.
    pub keyframes: usize,
    /// Edges.
    pub edges: usize,
    /// Grid width.
    pub width: usize,
    /// Grid height.
    pub height: usize,
    /// Embedding components used by BA, one run each.
    pub ks: Vec<usize>,
    /// Thread counts, one run each.
    pub threads: Vec<usize>,
    /// Timed iterations per run.
    pub iterations: usize,
    /// Kernel name (`off | l2 | huber | ark | ark-cauchy`).
    pub kernel: String,
}

/// The window: a simulated walk with people, perturbed and with 1/16 px target noise,
/// and the true `camera_from_world` poses.
fn window(b: &BaBench, embed_dim: usize) -> Result<(Graph, Vec<rvipe_calib::Se3>)> {
    let truth = build(&Setup {
        scene: rvipe_sim::SceneName::WalkingXyz,
        keyframes: b.keyframes,
        stride: 4,
        width: b.width,
        height: b.height,
        radius: 4,
        max_edges: b.edges,
        embed_dim,
        ..Setup::default()
    })
    .map_err(|e| anyhow!("building the window: {e}"))?;
    let mut g = truth.graph;
    perturb(&mut g, 1, 0.01, 0.05, 3);
    add_target_noise(&mut g, 1.0 / 16.0, 4);
    Ok((g, truth.poses))
}

/// Largest camera-centre error (m) of `graph` against `truth`.
fn centre_error(graph: &Graph, truth: &[rvipe_calib::Se3]) -> f64 {
    graph
        .keyframes
        .iter()
        .zip(truth)
        .map(|(k, t)| (k.camera_from_world.inverse().translation - t.inverse().translation).norm())
        .fold(0.0, f64::max)
}

/// Pose accuracy of every kernel on the window (people included), three IRLS rounds of
/// `iterations` linearisations each, embeddings k = 64 (SIMULATED oracle).
pub fn kernel_accuracy(b: &BaBench) -> Result<serde_json::Value> {
    let (graph, truth) = window(b, 64)?;
    let mut rows = Vec::new();
    for name in ["off", "l2", "huber", "ark", "ark-cauchy"] {
        let Some(mut kernel) = Kernel::parse(name) else {
            continue;
        };
        if let Kernel::Ark(cfg) = &mut kernel {
            cfg.scale_px = 0.25;
        }
        let mut g = graph.clone();
        let mut ba = BundleAdjuster::new(BaConfig {
            kernel,
            fixed_poses: 1,
            #[cfg(feature = "embedding-residual")]
            gamma_embed: 0.0,
            iterations: 10,
            ..BaConfig::default()
        });
        let before = centre_error(&g, &truth);
        for _ in 0..3 {
            ba.optimize(&mut g)?;
        }
        let after = centre_error(&g, &truth);
        println!("kernel {name}: largest camera-centre error {before:.4} m -> {after:.4} m");
        rows.push(
            serde_json::json!({"kernel": name, "error_before_m": before, "error_after_m": after}),
        );
    }
    Ok(serde_json::Value::Array(rows))
}

/// Of the last linearisation's exact embedding terms, the share whose target cell's
/// products were kept (0 without the embedding term).
fn kept_share(ba: &BundleAdjuster) -> f64 {
    #[cfg(feature = "embedding-residual")]
    return ba.embedding_cells_kept() as f64 / ba.embedding_counts().0.max(1) as f64;
    #[cfg(not(feature = "embedding-residual"))]
    {
        let _ = ba;
        0.0
    }
}

/// Of a solve's embedding terms, the shares counted by their models and, of the exact
/// ones, from kept cell products (0 without the embedding term).
fn model_shares(report: &BaReport) -> (f64, f64) {
    #[cfg(feature = "embedding-residual")]
    return (
        report.embedding_reused as f64
            / (report.embedding_exact + report.embedding_reused).max(1) as f64,
        report.embedding_cells_kept as f64 / report.embedding_exact.max(1) as f64,
    );
    #[cfg(not(feature = "embedding-residual"))]
    {
        let _ = report;
        (0.0, 0.0)
    }
}

fn median(v: &mut [f64]) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs every `(k, threads)` combination; prints one line each and returns the JSON rows.
pub fn run(b: &BaBench) -> Result<serde_json::Value> {
    let kernel =
        Kernel::parse(&b.kernel).ok_or_else(|| anyhow!("unknown kernel '{}'", b.kernel))?;
    #[cfg(not(feature = "embedding-residual"))]
    if let Some(k) = b.ks.iter().find(|&&k| k > 0) {
        return Err(anyhow!(
            "--k {k}: this build has no embedding term (0 only; build rvipe-bench with \
             --features embedding-residual)"
        ));
    }
    let embed_dim = b.ks.iter().copied().max().unwrap_or(0);
    let (graph, truth) = window(b, embed_dim)?;
    let mut rows = Vec::new();
    // With embeddings, once exact at every linearisation and once with the default
    // reuse of each pixel's embedding model (`BaConfig::embed_reuse_px`).
    #[cfg(feature = "embedding-residual")]
    let reuse_default = BaConfig::default().embed_reuse_px;
    #[cfg(not(feature = "embedding-residual"))]
    let reuse_default = 0.0;
    let runs = b.ks.iter().flat_map(|&k| {
        let reuse = if k > 0 {
            vec![0.0, reuse_default]
        } else {
            vec![0.0]
        };
        reuse
            .into_iter()
            .flat_map(move |r| b.threads.iter().map(move |&t| (k, r, t)))
    });
    for (k, reuse, threads) in runs {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| anyhow!("thread pool: {e}"))?;
        let config = BaConfig {
            embed_k: k,
            #[cfg(feature = "embedding-residual")]
            embed_reuse_px: reuse,
            #[cfg(feature = "embedding-residual")]
            gamma_embed: if k > 0 { 0.1 } else { 0.0 },
            kernel,
            parallel: threads > 1,
            fixed_poses: 1,
            ..BaConfig::default()
        };
        let row = pool.install(|| -> Result<serde_json::Value> {
                let mut g = graph.clone();
                let mut ba = BundleAdjuster::new(config);
                // Warm-up: sizes every buffer. With reuse, every pixel then has its
                // embedding model and the timed iterations below, rolled back to the
                // same state, count every embedding term by it (a solve's later
                // iterations at rest; the three solves show what real ones reuse).
                ba.linearize(&g)?;
                ba.solve_step(1e-4)?;
                let (mut lin, mut solve, mut update, mut check) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
                // A solve's first linearisation also packs the leading k components
                // when more are stored; its iterations do not.
                let t = Instant::now();
                ba.linearize(&g)?;
                let first = t.elapsed().as_secs_f64() * 1e3;
                for _ in 0..b.iterations {
                    let t0 = Instant::now();
                    ba.linearize_again(&g)?;
                    let t1 = Instant::now();
                    ba.solve_step(1e-4)?;
                    let t2 = Instant::now();
                    ba.apply_step(&mut g);
                    let t3 = Instant::now();
                    let _ = ba.energy(&g);
                    let t4 = Instant::now();
                    ba.rollback(&mut g);
                    lin.push((t1 - t0).as_secs_f64() * 1e3);
                    solve.push((t2 - t1).as_secs_f64() * 1e3);
                    update.push((t3 - t2).as_secs_f64() * 1e3);
                    check.push((t4 - t3).as_secs_f64() * 1e3);
                }
                let residuals = ba.residual_count();
                let kept_share = kept_share(&ba);
                let (lin, solve, update, check) =
                    (median(&mut lin), median(&mut solve), median(&mut update), median(&mut check));
                // In `optimize` a step is judged while re-linearising; only the last
                // iteration of a solve pays for the separate energy pass.
                let total = lin + solve + update;
                let mut g = graph.clone();
                // Three solves in a row (the tracker solves the window again each
                // frame): what each costs, and how many embedding terms its models
                // stood in for.
                let mut full = BundleAdjuster::new(config);
                let mut solves = Vec::new();
                for _ in 0..3 {
                    let t = Instant::now();
                    let report = full.optimize(&mut g)?;
                    let ms = t.elapsed().as_secs_f64() * 1e3;
                    let (reused, kept) = model_shares(&report);
                    solves.push((ms, report.linearizations, reused, kept));
                }
                let error = centre_error(&g, &truth);
                let described: Vec<String> = solves
                    .iter()
                    .map(|(ms, n, reused, kept)| {
                        format!(
                            "{ms:.0} ms ({n} linearisations, {:.0}% by models, {:.0}% of the exact from kept cell products)",
                            100.0 * reused,
                            100.0 * kept
                        )
                    })
                    .collect();
                println!(
                    "ba k={k} reuse={reuse} threads={threads}: iteration {total:.1} ms (linearise {lin:.1}, solve {solve:.1}, step {update:.1}; a solve's first linearisation {first:.1}; exact terms from kept cell products {:.0}%); \
                     last-iteration energy check {check:.1} ms; three solves {}, largest camera-centre error then {:.1} mm; {residuals} residuals",
                    100.0 * kept_share,
                    described.join(", "),
                    1e3 * error,
                );
                let solves: Vec<_> = solves
                    .iter()
                    .map(|(ms, n, reused, kept)| {
                        serde_json::json!({"ms": ms, "linearizations": n, "embedding_reused_share": reused, "exact_cells_kept_share": kept})
                    })
                    .collect();
                Ok(serde_json::json!({
                    "k": k, "embed_reuse_px": reuse,
                    "threads": threads, "iteration_ms": total, "linearize_ms": lin,
                    "first_linearize_ms": first, "iteration_cells_kept_share": kept_share,
                    "solve_ms": solve, "step_ms": update, "energy_check_ms": check,
                    "linearize_share": lin / total, "solve_share": solve / total,
                    "solves": solves, "error_after_solves_m": error,
                    "residuals": residuals, "reduced_dimension": ba.reduced_dimension(),
                }))
            })?;
        rows.push(row);
    }
    Ok(serde_json::Value::Array(rows))
}
