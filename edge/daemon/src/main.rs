//! `rvipe`: the radio-vipe command line.
//!
//! Subcommands: `run` (track a video, build the map), `query` (ground text or an example
//! in a saved map), `sim` (write a simulated sequence in the TUM layout), `eval ate`
//! (trajectory error), `eval semantic` (map against labels), and the edge daemon's
//! `capture`, `infer`, `backend` and `stats`. Every failure prints one
//! `error:` line and exits non-zero.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use rvipe_daemon::args;
use rvipe_eval::{Alignment, evaluate};
use std::path::PathBuf;
use std::process::ExitCode;

mod daemon_cli;

#[derive(Parser, Debug)]
#[command(
    name = "rvipe",
    version,
    about = "Online semantic SLAM from monocular RGB video"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Track a video: keyframe trajectory, intrinsics, the fused map and a report into
    /// `--out`.
    Run(RunArgs),
    /// Ground a text (or an example point) in a saved map; prints one JSON object.
    Query(QueryArgs),
    /// Render a simulated sequence into the TUM RGB-D layout.
    #[cfg(feature = "sim")]
    Sim(SimArgs),
    /// Evaluate estimates against ground truth.
    #[command(subcommand)]
    Eval(EvalCommand),
    /// Edge daemon: publish frames from a source on `{prefix}/frames`.
    Capture(daemon_cli::CaptureArgs),
    /// Edge daemon: newest frame → tracking image, cell colours and dense features on
    /// `{prefix}/features`.
    Infer(daemon_cli::InferArgs),
    /// Edge daemon: features → tracking, map, poses on `{prefix}/poses`, queries on
    /// `{prefix}/query`, outputs into `--out`.
    Backend(daemon_cli::BackendArgs),
    /// Edge daemon: every stage's counters and latencies, refreshing.
    Stats(daemon_cli::StatsArgs),
}

#[cfg(feature = "sim")]
#[derive(clap::Args, Debug)]
struct SimArgs {
    /// Scene: walking_xyz, walking_rpy, walking_halfsphere, walking_static, sitting_xyz,
    /// static_xyz, crowd_xyz, occluder_xyz, plain_xyz, photo_xyz, turning_xyz.
    #[arg(long, default_value = "walking_xyz")]
    scene: String,
    /// Number of frames (30 per second).
    #[arg(long, default_value_t = 300)]
    frames: usize,
    /// Output folder (created).
    #[arg(long)]
    out: PathBuf,
    /// Image width, pixels.
    #[arg(long, default_value_t = 640, value_parser = args::image_side)]
    width: usize,
    /// Image height, pixels.
    #[arg(long, default_value_t = 480, value_parser = args::image_side)]
    height: usize,
    /// Seed of textures, motion phases and noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    /// sim:SCENE[:WxH][:seed=N], images:DIR, tum:DIR or v4l2:/dev/videoN[:WxH[@FPS]].
    #[arg(long)]
    input: String,
    /// Output folder (created; one holding a run is refused without --resume or --force).
    #[arg(long)]
    out: PathBuf,
    /// Stop after this many frames (simulated inputs are endless; default 300 for them).
    #[arg(long)]
    frames: Option<usize>,
    /// Robust kernel: off, l2, huber, ark, ark-cauchy, cauchy, gm; NAME:SCALE sets its
    /// scale in grid pixels (default 1).
    #[arg(long, default_value = rvipe_daemon::pipeline::DEFAULT_KERNEL, value_parser = args::kernel_name)]
    kernel: String,
    /// Keyframe features: auto (the manifest's model; SIMULATED oracle embeddings for
    /// sim: inputs; else the built-in descriptor), oracle, descriptor, model, none.
    #[arg(long, default_value = "auto")]
    features: String,
    /// Model manifest (models.toml).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Map voxel side in map units (default: 5 cm with a metric depth prior, else 2.5%
    /// of the first keyframe's median depth).
    #[arg(long, value_parser = args::voxel)]
    voxel: Option<f64>,
    /// The most voxels the map keeps (0: no bound); past it the least supported go.
    #[arg(long, default_value_t = rvipe_slam::map::MapConfig::default().max_voxels)]
    map_max_voxels: usize,
    /// Write map.bin / map.ply after this many fused keyframes (0: only at the end).
    #[arg(long, default_value_t = 10)]
    save_every: usize,
    /// Answer `rvipe query --live PREFIX` over iceoryx2 while running.
    #[arg(long)]
    live: Option<String>,
    /// Keyframe when the mean confident flow exceeds this many grid pixels (default 2 at
    /// 640 px width; halve it at half the width).
    #[arg(long, value_parser = args::grid_pixels)]
    keyframe_flow: Option<f32>,
    /// Known intrinsics `fx,fy,cx,cy` in pixels of the input frames: used as given (no
    /// calibration, no intrinsics model).
    #[arg(long)]
    intrinsics: Option<String>,
    /// Keyframe depth priors: none, oracle (SIMULATED metric depth, sim: inputs), model
    /// (the manifest's [depth])
    #[arg(long, default_value = "none")]
    depth_prior: String,
    /// Tracker parameters (TOML, `[tracker.SECTION]`; `config/default.toml` lists them all).
    #[arg(long)]
    config: Option<PathBuf>,
    /// `--out` holds an earlier run: keep it (moved into OUT/segments/NNN/) and start a
    /// new segment.
    #[arg(long, conflicts_with = "force")]
    resume: bool,
    /// `--out` holds an earlier run: replace it.
    #[arg(long)]
    force: bool,
    /// End the run after this many unreadable frames in a row (each one is skipped,
    /// counted and logged).
    #[arg(long, default_value_t = rvipe_daemon::pipeline::DEFAULT_MAX_BAD_FRAMES)]
    max_bad_frames: usize,
    /// Write each keyframe's dynamic-region evidence as a grey PNG into OUT/masks/
    /// (white: moving; needs `ba.dynamic_cells`, on by default).
    #[arg(long)]
    debug_masks: bool,
    #[command(flatten)]
    viewer: rvipe_daemon::viewer::ViewerArgs,
}

#[derive(clap::Args, Debug)]
struct QueryArgs {
    /// The run's output folder (or its map.bin).
    #[arg(long)]
    map: Option<PathBuf>,
    /// Ask a running `rvipe run --live PREFIX` over iceoryx2 instead.
    #[arg(long, conflicts_with = "map")]
    live: Option<String>,
    /// Seconds to wait for a live answer.
    #[arg(long, default_value_t = 10.0, value_parser = args::seconds)]
    timeout: f64,
    /// Text to ground.
    #[arg(long, conflicts_with = "example")]
    text: Option<String>,
    /// Query by example: the voxel nearest this map point, "X,Y,Z".
    #[arg(long)]
    example: Option<String>,
    /// Hits returned at most.
    #[arg(long, default_value_t = 5)]
    top_k: usize,
    /// Voxels scoring at least this form clusters (relevancy in [0, 1], or cosine with
    /// --no-negatives / --example).
    #[arg(long, value_parser = args::score)]
    threshold: Option<f32>,
    /// Score by plain cosine instead of relevancy against the canonical negatives.
    #[arg(long)]
    no_negatives: bool,
    /// Model manifest (text encoder, language adaptor); the built-in MiniLM otherwise.
    #[arg(long)]
    models: Option<PathBuf>,
    /// Also write the map as PLY with every voxel's score.
    #[arg(long)]
    ply: Option<PathBuf>,
    /// The map coloured by score and the hits as boxes, for the rerun viewer (`--map`
    /// only).
    #[command(flatten)]
    viewer: rvipe_daemon::viewer::ViewerArgs,
}

#[derive(Subcommand, Debug)]
enum EvalCommand {
    /// Absolute trajectory error (and RPE) after Umeyama alignment; prints one JSON
    /// object. Agrees with `evo_ape tum GT EST -a` (se3) / `-as` (sim3).
    Ate(AteArgs),
    /// Semantic map metrics (RayFronts protocol: mIoU, f-mIoU, Acc, with and without
    /// background) of a run's map against a labelled sequence; prints one JSON object.
    Semantic(SemanticArgs),
}

#[derive(clap::Args, Debug)]
struct SemanticArgs {
    /// Labelled sequence (as `rvipe sim` writes it).
    #[arg(long)]
    seq: PathBuf,
    /// The run's output folder (map.bin, trajectory.txt).
    #[arg(long)]
    map: PathBuf,
    /// Model manifest (text encoder, language adaptor).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Leave out map voxels seen by fewer keyframes.
    #[arg(long, default_value_t = 1)]
    min_keyframes: u32,
    /// The map is metric (run with a metric depth prior): align it with scale 1.
    #[arg(long)]
    metric: bool,
}

#[derive(Clone, Copy, Debug, ValueEnum)]
enum AlignArg {
    Se3,
    Sim3,
}

#[derive(clap::Args, Debug)]
struct AteArgs {
    /// Ground-truth trajectory (TUM format, camera-to-world).
    #[arg(long)]
    gt: PathBuf,
    /// Estimated trajectory (TUM format, camera-to-world).
    #[arg(long)]
    est: PathBuf,
    /// Alignment before the error is taken.
    #[arg(long, value_enum, default_value = "sim3")]
    align: AlignArg,
    /// Largest timestamp difference for associating poses, seconds.
    #[arg(long, default_value_t = 0.02, value_parser = args::seconds)]
    max_diff: f64,
}

#[cfg(feature = "sim")]
fn sim(args: &SimArgs) -> Result<()> {
    use rvipe_sim::{SceneName, SimConfig, Simulator};
    let scene: SceneName = args.scene.parse()?;
    let config = SimConfig {
        scene,
        width: args.width,
        height: args.height,
        seed: args.seed,
        frames: args.frames,
        ..SimConfig::new(scene)
    };
    let mut simulator = Simulator::new(config)?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create output folder {}", args.out.display()))?;
    let every = (args.frames / 10).max(1);
    rvipe_sim::write_sequence(&args.out, &mut simulator, args.frames, |k| {
        if (k + 1) % every == 0 || k + 1 == args.frames {
            eprintln!("rendered {}/{} frames", k + 1, args.frames);
        }
    })?;
    eprintln!(
        "wrote simulated sequence '{scene}' ({} frames, {}x{}) to {}",
        args.frames,
        args.width,
        args.height,
        args.out.display()
    );
    Ok(())
}

fn run(args: &RunArgs) -> Result<()> {
    use rvipe_daemon::out_dir::Existing;
    use rvipe_daemon::pipeline::{RunOptions, run};
    let mut opts = RunOptions {
        frames: args.frames,
        kernel: args.kernel.clone(),
        features: args.features.parse()?,
        models: args.models.clone(),
        voxel: args.voxel,
        map_max_voxels: args.map_max_voxels,
        save_every: args.save_every,
        live: args.live.clone(),
        depth: args.depth_prior.parse()?,
        existing: match (args.resume, args.force) {
            (true, _) => Existing::NewSegment,
            (_, true) => Existing::Replace,
            _ => Existing::Refuse,
        },
        max_bad_frames: args.max_bad_frames,
        viewer: args.viewer.target()?,
        debug_masks: args.debug_masks,
        ..RunOptions::new(&args.input, &args.out)
    };
    opts.tracker = rvipe_daemon::config::tracker_config(
        args.config.as_deref(),
        args.keyframe_flow,
        args.intrinsics.as_deref(),
    )?;
    run(&opts).map(|_| ())
}

fn parse_point(s: &str) -> Result<[f32; 3]> {
    let v: Vec<f32> = s
        .split(',')
        .map(|x| x.trim().parse::<f32>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--example '{s}': expected X,Y,Z"))?;
    match v.as_slice() {
        [x, y, z] if v.iter().all(|c| c.is_finite()) => Ok([*x, *y, *z]),
        _ => bail!("--example '{s}': expected three numbers X,Y,Z"),
    }
}

/// Refuses a `--ply` path that holds anything but a PLY file (a run's `map.bin`, say):
/// the query never overwrites what it did not write.
fn check_ply_target(ply: &std::path::Path) -> Result<()> {
    use std::io::Read;
    if ply.is_dir() {
        bail!("--ply {}: is a folder; give a file name", ply.display());
    }
    if let Ok(mut file) = std::fs::File::open(ply) {
        let mut head = [0u8; 4];
        let is_ply = file.read_exact(&mut head).is_ok() && &head == b"ply\n";
        if !is_ply {
            bail!(
                "--ply {}: exists and is not a PLY file; not overwritten (choose another name)",
                ply.display()
            );
        }
    }
    Ok(())
}

fn query(args: &QueryArgs) -> Result<()> {
    use rvipe_daemon::grounding::{Grounder, QueryRequest, answer};
    let request = QueryRequest {
        text: args.text.clone(),
        example: args.example.as_deref().map(parse_point).transpose()?,
        top_k: args.top_k,
        threshold: args.threshold,
        no_negatives: args.no_negatives,
    };
    if request.text.is_none() == request.example.is_none() {
        bail!("give --text or --example");
    }
    let recording = args.viewer.target()?;
    if let Some(prefix) = &args.live {
        if args.ply.is_some() || recording.is_some() {
            bail!("--ply and --rerun need --map");
        }
        let mut body =
            serde_json::json!({"top_k": request.top_k, "no_negatives": request.no_negatives});
        if let Some(t) = &request.text {
            body["text"] = serde_json::json!(t);
        }
        if let Some(p) = request.example {
            body["example"] = serde_json::json!(p);
        }
        if let Some(t) = request.threshold {
            body["threshold"] = serde_json::json!(t);
        }
        let mut client = rvipe_ipc::query::QueryClient::create(prefix)?;
        let timeout = std::time::Duration::from_secs_f64(args.timeout);
        let reply = client
            .ask(body.to_string().as_bytes(), timeout)?
            .with_context(|| format!("no answer on {prefix}/query within {:.1} s (is `rvipe run --live {prefix}` running?)", args.timeout))?;
        let json: serde_json::Value =
            serde_json::from_slice(&reply).context("live answer is not JSON")?;
        if let Some(e) = json.get("error") {
            bail!("live backend: {}", e.as_str().unwrap_or("error"));
        }
        println!("{json}");
        return Ok(());
    }
    let map = args
        .map
        .as_deref()
        .context("give --map OUT (a run's folder or its map.bin) or --live PREFIX")?;
    if let Some(ply) = &args.ply {
        check_ply_target(ply)?;
    }
    let recording = recording
        .map(|t| t.claim(rvipe_daemon::out_dir::Existing::Refuse))
        .transpose()?;
    let t0 = std::time::Instant::now();
    let mut g = Grounder::open(map, args.models.as_deref())?;
    let load_ms = t0.elapsed().as_secs_f64() * 1e3;
    let rvipe_daemon::grounding::Answer {
        mut json,
        scores,
        hits,
    } = answer(&mut g, &request)?;
    json["load_ms"] = serde_json::json!(load_ms);
    if let Some(ply) = &args.ply {
        rvipe_daemon::map_files::save_ply(ply, &g.map, Some(&scores))?;
    }
    if let Some(target) = recording {
        let mut viewer = rvipe_daemon::viewer::Viewer::open(&target, "rvipe query")?;
        viewer.query(&g.map, &scores, &hits);
        viewer.flush();
    }
    println!("{json}");
    Ok(())
}

fn eval_semantic(args: &SemanticArgs) -> Result<()> {
    let params = rvipe_daemon::semantic_eval::EvalParams {
        min_keyframes: args.min_keyframes,
        metric: args.metric,
        ..Default::default()
    };
    let json = rvipe_daemon::semantic_eval::evaluate_run(
        &args.seq,
        &args.map,
        args.models.as_deref(),
        &params,
    )?;
    println!("{json}");
    Ok(())
}

fn eval_ate(args: &AteArgs) -> Result<()> {
    let gt = rvipe_formats::tum::read_trajectory(&args.gt)?;
    let est = rvipe_formats::tum::read_trajectory(&args.est)?;
    let alignment = match args.align {
        AlignArg::Se3 => Alignment::Se3,
        AlignArg::Sim3 => Alignment::Sim3,
    };
    let e = evaluate(&gt, &est, alignment, args.max_diff)?;
    let json = serde_json::json!({
        "ate_rmse_m": e.ate_m.rmse,
        "ate_mean_m": e.ate_m.mean,
        "ate_median_m": e.ate_m.median,
        "ate_max_m": e.ate_m.max,
        "rpe_trans_m": e.rpe_trans_m.rmse,
        "rpe_rot_deg": e.rpe_rot_deg.rmse,
        "rotation_drift_max_deg": e.rotation_drift_deg.max,
        "rotation_drift_rmse_deg": e.rotation_drift_deg.rmse,
        "pairs": e.pairs,
        "scale": e.alignment.scale,
        "align": match args.align { AlignArg::Se3 => "se3", AlignArg::Sim3 => "sim3" },
    });
    println!("{json}");
    Ok(())
}

fn main() -> ExitCode {
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        Err(e) => {
            use clap::error::ErrorKind;
            if matches!(
                e.kind(),
                ErrorKind::DisplayHelp
                    | ErrorKind::DisplayVersion
                    | ErrorKind::DisplayHelpOnMissingArgumentOrSubcommand
            ) {
                let _ = e.print();
                return ExitCode::from(if e.use_stderr() { 2 } else { 0 });
            }
            // One line: clap's first line names the problem, with the indented lines
            // under it (the arguments it means); the rest is usage.
            let text = e.render().to_string();
            let mut lines = text.lines();
            let mut first = lines
                .next()
                .unwrap_or("error: invalid arguments")
                .to_string();
            for named in lines.take_while(|l| l.starts_with("  ")) {
                first.push(' ');
                first.push_str(named.trim());
            }
            eprintln!("{first} (see 'rvipe --help')");
            return ExitCode::from(2);
        }
    };
    // Image-sized buffers go back to the system when freed, whatever was freed before
    // (see `pin_mmap_threshold`): a long run's memory follows what it holds.
    rvipe_daemon::memory::pin_mmap_threshold(rvipe_daemon::memory::MMAP_THRESHOLD_BYTES);
    rvipe_daemon::log::init();
    let result = match &cli.command {
        Command::Run(args) => run(args),
        Command::Query(args) => query(args),
        #[cfg(feature = "sim")]
        Command::Sim(args) => sim(args),
        Command::Eval(EvalCommand::Ate(args)) => eval_ate(args),
        Command::Eval(EvalCommand::Semantic(args)) => eval_semantic(args),
        Command::Capture(args) => daemon_cli::capture(args),
        Command::Infer(args) => daemon_cli::infer(args),
        Command::Backend(args) => daemon_cli::backend(args),
        Command::Stats(args) => daemon_cli::stats(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
