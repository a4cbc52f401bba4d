//! `rvipe-bench`: end-to-end benchmarks. Each subcommand prints human-readable lines
//! and, as its last line, one JSON object with the numbers.

mod accuracy;
mod ba;
mod dynamic;
mod flow;
mod intrinsics;
mod ipc;
mod models;
mod pipeline;
mod report;
mod results;
mod semantic;
mod tables;

use anyhow::Result;
use clap::{Parser, Subcommand};
use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use std::process::ExitCode;
use std::time::Instant;

#[derive(Parser, Debug)]
#[command(
    name = "rvipe-bench",
    about = "radio-vipe benchmarks (last line: JSON)"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Moving objects on the user's path (descriptor features, true intrinsics): per
    /// scene and seed the ATE, rotation drift, FPS and the dynamic masks' precision and
    /// recall, the dynamic-region signal off and on (JSON last).
    Dynamic {
        /// Scenes (comma separated).
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "crowd_xyz,occluder_xyz,plain_xyz,photo_xyz,walking_xyz"
        )]
        scenes: Vec<String>,
        /// Simulator seeds (comma separated; 0, 1 and 7–12 were used to tune the signal).
        #[arg(long, value_delimiter = ',', default_value = "2,3,4,5,6")]
        seeds: Vec<u64>,
        /// Frames per run.
        #[arg(long, default_value_t = 200)]
        frames: usize,
        /// Tracker parameters (TOML `[tracker.SECTION]`, over `config/default.toml`'s defaults).
        #[arg(long)]
        config: Option<std::path::PathBuf>,
    },
    /// Calibration-free intrinsics on cameras with other fields of view than the
    /// default prior's: focal error, reported σ, what determined it (JSON last).
    Intrinsics {
        /// Scenes (comma separated).
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "walking_xyz,walking_rpy,walking_halfsphere,walking_static,static_xyz,turning_xyz"
        )]
        scenes: Vec<String>,
        /// Horizontal fields of view of the simulated camera, degrees (comma separated).
        #[arg(long, value_delimiter = ',', default_value = "45,90")]
        fovs: Vec<f64>,
        /// Simulator seeds (comma separated).
        #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5")]
        seeds: Vec<u64>,
        /// Frames per run.
        #[arg(long, default_value_t = 120)]
        frames: usize,
        /// Tracker parameters for every run (TOML `[tracker.SECTION]`, as `rvipe run --config`).
        #[arg(long)]
        config: Option<std::path::PathBuf>,
    },
    /// Tracking accuracy: `rvipe run` per scene and kernel (ATE of every frame and of
    /// the keyframes, FPS, focal error), and per scene with the SIMULATED oracle depth
    /// prior (SE(3) ATE, scale).
    Accuracy {
        /// Scenes (comma separated).
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "walking_xyz,walking_rpy,walking_halfsphere,walking_static,sitting_xyz,static_xyz"
        )]
        scenes: Vec<String>,
        /// Simulator seeds (comma separated): each scene runs once per seed.
        #[arg(long, value_delimiter = ',', default_value = "0")]
        seeds: Vec<u64>,
        /// Robust kernels (comma separated; the first one also runs with the depth prior).
        #[arg(long, value_delimiter = ',', default_value = "huber:0.3,l2,ark:0.3")]
        kernels: Vec<String>,
        /// Frames per run.
        #[arg(long, default_value_t = 300)]
        frames: usize,
        /// Image width.
        #[arg(long, default_value_t = 640)]
        width: usize,
        /// Image height.
        #[arg(long, default_value_t = 480)]
        height: usize,
        /// Keyframe threshold, mean flow in pixels at 640 pixels of width (scaled with
        /// the width).
        #[arg(long, default_value_t = rvipe_slam::tracker::TrackerConfig::default().keyframes.flow)]
        keyframe_flow: f32,
        /// Keyframe features, as `rvipe run --features` (auto: the SIMULATED oracle
        /// where MiniLM is installed).
        #[arg(long, default_value = "auto")]
        features: String,
        /// Skip the runs with the SIMULATED oracle depth prior.
        #[arg(long)]
        no_prior: bool,
        /// Tracker parameters for every run (TOML `[tracker.SECTION]`, as `rvipe run --config`;
        /// `--keyframe-flow` still sets the keyframe threshold).
        #[arg(long)]
        config: Option<std::path::PathBuf>,
        /// Model manifest for every run, as `rvipe run --models` (e.g. an `[intrinsics]`
        /// model seeding the focal length and the principal point).
        #[arg(long)]
        models: Option<std::path::PathBuf>,
    },
    /// Semantic map accuracy: GT-pose vs estimated-pose maps (SIMULATED oracle
    /// embeddings), RayFronts protocol, per scene.
    Semantic {
        /// Scenes (comma separated).
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "static_xyz,sitting_xyz,walking_xyz,walking_static,walking_rpy,walking_halfsphere"
        )]
        scenes: Vec<String>,
        /// Simulator seeds (comma separated; seed 0 is the one the defaults were tuned on).
        #[arg(long, value_delimiter = ',', default_value = "1")]
        seeds: Vec<u64>,
        /// Frames per scene.
        #[arg(long, default_value_t = 150)]
        frames: usize,
        /// Image width.
        #[arg(long, default_value_t = 640)]
        width: usize,
        /// Image height.
        #[arg(long, default_value_t = 480)]
        height: usize,
        /// Map voxels seen by fewer keyframes are left out of the evaluation.
        #[arg(long, default_value_t = 1)]
        min_keyframes: u32,
        /// Keyframe threshold, mean flow in pixels at 640 pixels of width (scaled with
        /// the width).
        #[arg(long, default_value_t = rvipe_slam::tracker::TrackerConfig::default().keyframes.flow)]
        keyframe_flow: f32,
        /// Depth priors of the estimated runs, each a column (comma separated): none
        /// (what a user without a depth model has), oracle (SIMULATED metric depth; the
        /// map's voxels are then 5 cm like the ground truth's).
        #[arg(long, value_delimiter = ',', default_value = "none,oracle")]
        depth_prior: Vec<rvipe_daemon::depth_prior::DepthChoice>,
        /// Tracker parameters of the estimated runs (TOML `[tracker.SECTION]`, as `rvipe run
        /// --config`; `--keyframe-flow` still sets the keyframe threshold).
        #[arg(long)]
        config: Option<std::path::PathBuf>,
    },
    /// Query latency on a synthetic map.
    Query {
        /// Voxels, at least.
        #[arg(long, default_value_t = 100_000)]
        voxels: usize,
        /// Feature dimension C before PCA.
        #[arg(long, default_value_t = 384)]
        dim: usize,
        /// Stored PCA components D.
        #[arg(long, default_value_t = 256)]
        components: usize,
        /// Timed queries.
        #[arg(long, default_value_t = 20)]
        runs: usize,
    },
    /// Map memory over a long simulated run.
    MapMemory {
        /// Minutes.
        #[arg(long, default_value_t = 10.0)]
        minutes: f64,
        /// Frames per second.
        #[arg(long, default_value_t = 10.0)]
        fps: f64,
        /// A keyframe every n frames.
        #[arg(long, default_value_t = 5)]
        keyframe_every: usize,
        /// Stored feature components.
        #[arg(long, default_value_t = 256)]
        components: usize,
    },
    /// Simulator render rate, single thread.
    Sim {
        /// Scene to render.
        #[arg(long, default_value = "walking_xyz")]
        scene: String,
        /// Frames to time (after 5 warm-up frames).
        #[arg(long, default_value_t = 150)]
        frames: usize,
        /// Image width.
        #[arg(long, default_value_t = 640)]
        width: usize,
        /// Image height.
        #[arg(long, default_value_t = 480)]
        height: usize,
    },
    /// Flow operator end-point error on Castle-simu 10→12 and Middlebury motorcycle.
    Flow {
        /// Pyramid levels.
        #[arg(long, default_value_t = 5)]
        levels: usize,
    },
    /// Frame hand-off latency: iceoryx2 against a Unix socket at 640×480, 1280×720, 1920×1080.
    Ipc {
        /// Frames to time.
        #[arg(long, default_value_t = 500)]
        frames: usize,
    },
    /// The three daemon processes at each input rate: tracked frames, drops, capture →
    /// pose latency; and the single-process FPS on the same input.
    Pipeline {
        /// Input.
        #[arg(long, default_value = "sim:walking_xyz")]
        input: String,
        /// Features (as for `rvipe infer`).
        #[arg(long, default_value = "descriptor")]
        features: String,
        /// Frames per run.
        #[arg(long, default_value_t = 150)]
        frames: usize,
        /// Input rates, frames per second (comma separated).
        #[arg(long, value_delimiter = ',', default_value = "10,30")]
        rates: Vec<f64>,
        /// Where the backend does its keyframe work, each rate run with each: `thread`
        /// (the mapping thread), `inline` (on the frame path), comma separated.
        #[arg(long, value_delimiter = ',', default_value = "thread,inline")]
        mappings: Vec<String>,
    },
    /// Model latencies (none yet) and PCA fit time on 12 keyframes of SIMULATED embeddings.
    Models {
        /// Embedding dimensions C (comma separated).
        #[arg(long, value_delimiter = ',', default_value = "384,1024")]
        dims: Vec<usize>,
        /// Components D (capped at C).
        #[arg(long, default_value_t = 256)]
        components: usize,
        /// Samples used for the fit, at most (evenly strided).
        #[arg(long, default_value_t = 16384)]
        max_samples: usize,
        /// A models.toml whose models are timed too (the built-in MiniLM and the tiny
        /// test models always are).
        #[arg(long)]
        manifest: Option<std::path::PathBuf>,
        /// Timed runs per model.
        #[arg(long, default_value_t = 20)]
        runs: usize,
    },
    /// Runs the benches behind `docs/numbers.md` (or reads their saved results) and
    /// writes it.
    Report(report::ReportArgs),
    /// Dense BA: one GN iteration and one full solve per embedding size and thread count.
    Ba {
        /// Keyframes in the window.
        #[arg(long, default_value_t = 16)]
        keyframes: usize,
        /// Edges in the window.
        #[arg(long, default_value_t = 48)]
        edges: usize,
        /// Grid width.
        #[arg(long, default_value_t = 80)]
        width: usize,
        /// Grid height.
        #[arg(long, default_value_t = 60)]
        height: usize,
        /// Embedding components used by BA (comma separated; 0 = no embedding term, the
        /// only choice without the `embedding-residual` feature).
        #[arg(long, value_delimiter = ',', default_value = ba::DEFAULT_KS)]
        k: Vec<usize>,
        /// Thread counts (comma separated).
        #[arg(long, value_delimiter = ',', default_value = "1,2")]
        threads: Vec<usize>,
        /// Timed iterations per configuration (median reported).
        #[arg(long, default_value_t = 5)]
        iterations: usize,
        /// Robust kernel: off, l2, huber, ark, ark-cauchy, cauchy, gm; NAME:SCALE sets its
        /// scale in grid pixels (default 1).
        #[arg(long, default_value = "ark")]
        kernel: String,
        /// Skip the pose-accuracy comparison of the kernels (timing only).
        #[arg(long)]
        no_accuracy: bool,
    },
}

/// The `q`-quantile of sorted samples (nearest rank).
fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() as f64 * q).ceil() as usize).clamp(1, sorted.len()) - 1;
    sorted[i]
}

fn bench_sim(scene: &str, frames: usize, width: usize, height: usize) -> Result<()> {
    let scene: SceneName = scene.parse()?;
    let config = SimConfig {
        width,
        height,
        frames: frames + 5,
        ..SimConfig::new(scene)
    };
    let mut sim = Simulator::new(config)?;
    let mut image = Image::new(width, height);
    for k in 0..5 {
        sim.render(k, &mut image);
    }
    let mut ms = Vec::with_capacity(frames);
    let start = Instant::now();
    for k in 5..frames + 5 {
        let t = Instant::now();
        sim.render(k, &mut image);
        ms.push(t.elapsed().as_secs_f64() * 1e3);
    }
    let total_s = start.elapsed().as_secs_f64();
    ms.sort_by(f64::total_cmp);
    let fps = frames as f64 / total_s;
    let (p50, p99) = (quantile(&ms, 0.5), quantile(&ms, 0.99));
    println!(
        "sim {scene} {width}x{height}: {fps:.1} FPS, p50 {p50:.2} ms, p99 {p99:.2} ms (one thread)"
    );
    println!("target 30 FPS: ratio {:.2}", fps / 30.0);
    println!(
        "{}",
        serde_json::json!({
            "bench": "sim", "scene": scene.as_str(), "width": width, "height": height,
            "frames": frames, "threads": 1, "fps": fps, "ms_p50": p50, "ms_p99": p99,
            "target_fps": 30.0, "ratio_to_target": fps / 30.0,
        })
    );
    Ok(())
}

fn bench_ba(no_accuracy: bool, b: ba::BaBench) -> Result<()> {
    let rows = ba::run(&b)?;
    let accuracy = if no_accuracy {
        serde_json::Value::Null
    } else {
        ba::kernel_accuracy(&b)?
    };
    let target = |k: usize, threads: usize| {
        if threads == 1 {
            (k == 64).then_some(20.0)
        } else {
            (k == 64).then_some(12.0)
        }
    };
    for row in rows.as_array().into_iter().flatten() {
        let (k, t) = (
            row["k"].as_u64().unwrap_or(0) as usize,
            row["threads"].as_u64().unwrap_or(0) as usize,
        );
        if let (Some(limit), Some(ms)) = (target(k, t), row["iteration_ms"].as_f64()) {
            println!(
                "k={k} threads={t}: target {limit} ms per iteration, ratio {:.2}",
                ms / limit
            );
        }
    }
    println!(
        "{}",
        serde_json::json!({
            "bench": "ba", "keyframes": b.keyframes, "edges": b.edges, "grid": [b.width, b.height],
            "kernel": b.kernel, "runs": rows, "kernel_accuracy": accuracy,
            "targets_ms": {"k64_1_thread": 20.0, "k64_2_threads": 12.0},
        })
    );
    Ok(())
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(c) => c,
        Err(e) => {
            let _ = e.print();
            return ExitCode::from(2);
        }
    };
    let result = match cli.command {
        Command::Sim {
            scene,
            frames,
            width,
            height,
        } => bench_sim(&scene, frames, width, height),
        Command::Ipc { frames } => ipc::run(frames.max(1)).map(|json| println!("{json}")),
        Command::Pipeline {
            input,
            features,
            frames,
            rates,
            mappings,
        } => pipeline::run(&input, &features, frames.max(1), &rates, &mappings)
            .and_then(|result| print_json(&result)),
        Command::Report(args) => report::run(&args),
        Command::Models {
            dims,
            components,
            max_samples,
            manifest,
            runs,
        } => models::run(
            &dims,
            components,
            max_samples,
            manifest.as_deref(),
            runs.max(1),
        )
        .map(|json| println!("{json}")),
        Command::Dynamic {
            scenes,
            seeds,
            frames,
            config,
        } => tracker_config(config.as_deref())
            .and_then(|tracker| {
                dynamic::dynamic(&dynamic::DynamicBench {
                    scenes,
                    seeds,
                    frames,
                    tracker,
                })
            })
            .and_then(|result| print_json(&result)),
        Command::Intrinsics {
            scenes,
            fovs,
            seeds,
            frames,
            config,
        } => tracker_config(config.as_deref())
            .and_then(|tracker| {
                intrinsics::intrinsics(&intrinsics::IntrinsicsBench {
                    scenes,
                    fovs,
                    seeds,
                    frames,
                    tracker,
                })
            })
            .and_then(|result| print_json(&result)),
        Command::Accuracy {
            scenes,
            seeds,
            kernels,
            frames,
            width,
            height,
            keyframe_flow,
            features,
            no_prior,
            config,
            models,
        } => features
            .parse()
            .and_then(|features| {
                accuracy::accuracy(&accuracy::AccuracyBench {
                    scenes,
                    seeds,
                    kernels,
                    frames,
                    width,
                    height,
                    keyframe_flow,
                    features,
                    prior: !no_prior,
                    tracker: tracker_config(config.as_deref())?,
                    models,
                })
            })
            .and_then(|result| print_json(&result)),
        Command::Semantic {
            scenes,
            seeds,
            frames,
            width,
            height,
            min_keyframes,
            keyframe_flow,
            depth_prior,
            config,
        } => tracker_config(config.as_deref())
            .and_then(|tracker| {
                semantic::semantic(&semantic::SemanticBench {
                    scenes,
                    seeds,
                    frames,
                    width,
                    height,
                    min_keyframes,
                    keyframe_flow,
                    depths: depth_prior,
                    tracker,
                })
            })
            .and_then(|result| print_json(&result)),
        Command::Query {
            voxels,
            dim,
            components,
            runs,
        } => semantic::query(voxels, dim, components, runs).map(|json| println!("{json}")),
        Command::MapMemory {
            minutes,
            fps,
            keyframe_every,
            components,
        } => semantic::map_memory(minutes, fps, keyframe_every, components)
            .map(|json| println!("{json}")),
        Command::Flow { levels } => flow::run(levels.max(1)).map(|json| println!("{json}")),
        Command::Ba {
            keyframes,
            edges,
            width,
            height,
            k,
            threads,
            iterations,
            kernel,
            no_accuracy,
        } => bench_ba(
            no_accuracy,
            ba::BaBench {
                keyframes,
                edges,
                width,
                height,
                ks: k,
                threads,
                iterations: iterations.max(1),
                kernel,
            },
        ),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Prints `result` as one line of JSON (a bench's last line).
fn print_json(result: &impl serde::Serialize) -> Result<()> {
    println!("{}", serde_json::to_string(result)?);
    Ok(())
}

/// The tracker's parameters of a bench's runs: `config/default.toml`'s defaults, or a
/// `--config` file's `[tracker.*]` tables over them.
fn tracker_config(
    config: Option<&std::path::Path>,
) -> anyhow::Result<rvipe_slam::tracker::TrackerConfig> {
    rvipe_daemon::config::tracker_config(config, None, None)
}
