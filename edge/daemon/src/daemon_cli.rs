//! The edge daemon's subcommands: `capture`, `infer`, `backend` (one process each,
//! over iceoryx2 services under `--prefix`) and `stats` (their live counters).

use anyhow::Result;
use rvipe_daemon::args;
use rvipe_daemon::stages::{backend, capture, infer};
use rvipe_ipc::shm::ShmMessageSubscriber;
use rvipe_ipc::{MessageSubscriber, StatsMessage};
use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// The service prefix every stage of one pipeline shares.
pub const DEFAULT_PREFIX: &str = "rvipe";

#[derive(clap::Args, Debug)]
pub struct CaptureArgs {
    /// sim:SCENE[:WxH][:seed=N], images:DIR, tum:DIR or v4l2:/dev/videoN[:WxH@FPS].
    #[arg(long)]
    input: String,
    /// Service prefix shared by the pipeline's processes.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    prefix: String,
    /// Frames per second (0: as fast as the source gives them; cameras pace themselves).
    #[arg(long, default_value_t = 10.0, value_parser = args::frame_rate)]
    rate: f64,
    /// Stop after this many frames.
    #[arg(long)]
    frames: Option<usize>,
}

#[derive(clap::Args, Debug)]
pub struct InferArgs {
    /// Service prefix shared by the pipeline's processes.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    prefix: String,
    /// Features: auto, oracle, descriptor, model, none (as for `rvipe run`).
    #[arg(long, default_value = "auto")]
    features: String,
    /// The capture's --input (read only for sim: inputs: the SIMULATED oracle re-renders
    /// the scene).
    #[arg(long)]
    input: Option<String>,
    /// Model manifest (models.toml).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Skip frames older than this at intake, milliseconds (0: never).
    #[arg(long, default_value_t = 1000.0, value_parser = args::milliseconds)]
    max_age_ms: f64,
}

#[derive(clap::Args, Debug)]
pub struct BackendArgs {
    /// Output folder (created): trajectory, intrinsics, map, report.
    #[arg(long)]
    out: PathBuf,
    /// Service prefix shared by the pipeline's processes.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    prefix: String,
    /// Robust kernel: off, l2, huber, ark, ark-cauchy, cauchy, gm; NAME:SCALE sets its
    /// scale in grid pixels (default 1).
    #[arg(long, default_value = rvipe_daemon::pipeline::DEFAULT_KERNEL, value_parser = args::kernel_name)]
    kernel: String,
    /// The capture's --input (for groundtruth.txt of sim: inputs).
    #[arg(long)]
    input: Option<String>,
    /// Model manifest (text side of live queries).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Map voxel side in map units (default: 2.5% of the first keyframe's median depth).
    #[arg(long, value_parser = args::voxel)]
    voxel: Option<f64>,
    /// The most voxels the map keeps (0: no bound); past it the least supported go.
    #[arg(long, default_value_t = rvipe_slam::map::MapConfig::default().max_voxels)]
    map_max_voxels: usize,
    /// Write map.bin / map.ply after this many fused keyframes (0: only at the end).
    #[arg(long, default_value_t = 10)]
    save_every: usize,
    /// Skip features older than this at intake, milliseconds (0: never).
    #[arg(long, default_value_t = 5000.0, value_parser = args::milliseconds)]
    max_age_ms: f64,
    /// Stop after this many frames.
    #[arg(long)]
    frames: Option<usize>,
    /// Finish after this many seconds without input, once input was seen (0: never).
    #[arg(long, default_value_t = 0.0, value_parser = args::seconds)]
    idle_exit: f64,
    /// Keyframe when the mean confident flow exceeds this many grid pixels.
    #[arg(long, value_parser = args::grid_pixels)]
    keyframe_flow: Option<f32>,
    /// Known intrinsics `fx,fy,cx,cy` in pixels of the input frames: used as given, no
    /// calibration.
    #[arg(long)]
    intrinsics: Option<String>,
    /// Tracker parameters (TOML, `[tracker.SECTION]`; `config/default.toml` lists them all).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Time box of each keyframe's BA, milliseconds from the start of its processing
    /// (at least one flow refresh and one GN iteration always run; 0: none). Default:
    /// none with `--mapping thread` (no frame waits for the BA), 250 with `--mapping
    /// inline`.
    #[arg(long, value_parser = args::milliseconds)]
    ba_budget_ms: Option<f64>,
    /// Where the keyframe work runs: `thread` (its own thread: a frame's pose never
    /// waits for it) or `inline` (each frame tracked to the end before the next: the
    /// same results as `rvipe run`).
    #[arg(long, default_value = "thread", value_parser = ["thread", "inline"])]
    mapping: String,
    #[command(flatten)]
    viewer: rvipe_daemon::viewer::ViewerArgs,
}

#[derive(clap::Args, Debug)]
pub struct StatsArgs {
    /// Service prefix shared by the pipeline's processes.
    #[arg(long, default_value = DEFAULT_PREFIX)]
    prefix: String,
    /// Listen this long, print the newest counters of every stage as one JSON object
    /// and exit (instead of a refreshing table).
    #[arg(long, value_parser = args::seconds)]
    once: Option<f64>,
}

pub fn capture(args: &CaptureArgs) -> Result<()> {
    capture::run(&capture::CaptureOptions {
        input: args.input.clone(),
        prefix: args.prefix.clone(),
        rate: args.rate,
        frames: args.frames,
        max_failures: 10,
    })
    .map(|_| ())
}

pub fn infer(args: &InferArgs) -> Result<()> {
    infer::run(infer::InferOptions {
        prefix: args.prefix.clone(),
        features: args.features.parse()?,
        input: args.input.clone(),
        models: args.models.clone(),
        max_age_ms: args.max_age_ms,
    })
    .map(|_| ())
}

pub fn backend(args: &BackendArgs) -> Result<()> {
    let tracker = rvipe_daemon::config::tracker_config(
        args.config.as_deref(),
        args.keyframe_flow,
        args.intrinsics.as_deref(),
    )?;
    let thread = args.mapping == "thread";
    let ba_budget_ms = args
        .ba_budget_ms
        .unwrap_or(if thread { 0.0 } else { 250.0 });
    backend::run(backend::BackendOptions {
        prefix: args.prefix.clone(),
        out: args.out.clone(),
        kernel: args.kernel.clone(),
        tracker,
        voxel: args.voxel,
        map_max_voxels: args.map_max_voxels,
        save_every: args.save_every,
        max_age_ms: args.max_age_ms,
        input: args.input.clone(),
        models: args.models.clone(),
        frames: args.frames,
        idle_exit_s: args.idle_exit,
        ba_budget_ms,
        mapping_thread: thread,
        viewer: args.viewer.target()?,
    })
    .map(|_| ())
}

fn stats_json(s: &StatsMessage) -> serde_json::Value {
    serde_json::json!({
        "pid": s.pid, "uptime_s": s.uptime_s, "processed": s.processed, "fps": s.fps,
        "skipped_stale": s.skipped_stale, "dropped": s.dropped, "rejected": s.rejected,
        "errors": s.errors, "keyframes": s.keyframes, "queue_depth": s.queue_depth,
        "mapping_queue_depth": s.mapping_queue_depth,
        "work_p50_ms": s.work_p50_ms, "work_p99_ms": s.work_p99_ms,
        "age_p50_ms": s.age_p50_ms, "age_p99_ms": s.age_p99_ms,
        "seen_ago_s": rvipe_ipc::clock::age_ms(s.time_ns) / 1e3,
    })
}

pub fn stats(args: &StatsArgs) -> Result<()> {
    let mut rx = ShmMessageSubscriber::<StatsMessage>::create(&args.prefix)?;
    let mut latest: BTreeMap<String, StatsMessage> = BTreeMap::new();
    if let Some(seconds) = args.once {
        let deadline = Instant::now() + Duration::from_secs_f64(seconds);
        while Instant::now() < deadline {
            rx.drain(&mut |s| {
                latest.insert(s.stage_name().to_string(), *s);
            })?;
            std::thread::sleep(Duration::from_millis(20));
        }
        let json: serde_json::Map<String, serde_json::Value> = latest
            .iter()
            .map(|(k, s)| (k.clone(), stats_json(s)))
            .collect();
        println!("{}", serde_json::Value::Object(json));
        return Ok(());
    }
    let terminal = std::io::stdout().is_terminal();
    loop {
        rx.drain(&mut |s| {
            latest.insert(s.stage_name().to_string(), *s);
        })?;
        if terminal {
            print!("\x1b[2J\x1b[H");
        }
        println!(
            "{:<8} {:>7} {:>6} {:>9} {:>9} {:>9} {:>9} {:>7} {:>7} {:>5} {:>5} {:>7}",
            "stage",
            "frames",
            "fps",
            "work p50",
            "work p99",
            "age p50",
            "age p99",
            "stale",
            "dropped",
            "rej",
            "queue",
            "mapping"
        );
        for (name, s) in &latest {
            let gone = rvipe_ipc::clock::age_ms(s.time_ns) > 3000.0;
            println!(
                "{:<8} {:>7} {:>6.1} {:>8.1}ms {:>8.1}ms {:>8.1}ms {:>8.1}ms {:>7} {:>7} {:>5} {:>5} {:>7}{}",
                name,
                s.processed,
                s.fps,
                s.work_p50_ms,
                s.work_p99_ms,
                s.age_p50_ms,
                s.age_p99_ms,
                s.skipped_stale,
                s.dropped,
                s.rejected,
                s.queue_depth,
                s.mapping_queue_depth,
                if gone { "  (silent)" } else { "" }
            );
        }
        if latest.is_empty() {
            println!("(no stage has reported on {}/stats yet)", args.prefix);
        }
        std::thread::sleep(Duration::from_secs(1));
    }
}
