//! `rvipe`: the radio-vipe command line.
//!
//! Subcommands: `run` (track a video, build the map), `query` (ground text or an example
//! in a saved map), `sim` (write a simulated sequence in the TUM layout), `eval ate`
//! (trajectory error) and `eval semantic` (map against labels). Every failure prints one
//! `error:` line and exits non-zero.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand, ValueEnum};
use rvipe_sim::{SceneName, SimConfig, Simulator};
use rvipe_slam::eval::{Alignment, evaluate};
use std::path::PathBuf;
use std::process::ExitCode;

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
    Sim(SimArgs),
    /// Evaluate estimates against ground truth.
    #[command(subcommand)]
    Eval(EvalCommand),
}

#[derive(clap::Args, Debug)]
struct SimArgs {
    /// Scene: walking_xyz, walking_rpy, walking_halfsphere, walking_static, sitting_xyz,
    /// static_xyz.
    #[arg(long, default_value = "walking_xyz")]
    scene: String,
    /// Number of frames (30 per second).
    #[arg(long, default_value_t = 300)]
    frames: usize,
    /// Output folder (created).
    #[arg(long)]
    out: PathBuf,
    /// Image width, pixels.
    #[arg(long, default_value_t = 640)]
    width: usize,
    /// Image height, pixels.
    #[arg(long, default_value_t = 480)]
    height: usize,
    /// Seed of textures, motion phases and noise.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    /// sim:SCENE[:WxH], images:DIR or tum:DIR.
    #[arg(long)]
    input: String,
    /// Output folder (created).
    #[arg(long)]
    out: PathBuf,
    /// Stop after this many frames (simulated inputs are endless; default 300 for them).
    #[arg(long)]
    frames: Option<usize>,
    /// Robust kernel: off, l2, huber, ark, ark-cauchy.
    #[arg(long, default_value = "huber")]
    kernel: String,
    /// Keyframe features: auto (the manifest's model; SIMULATED oracle embeddings for
    /// sim: inputs; else the built-in descriptor), oracle, descriptor, model, none.
    #[arg(long, default_value = "auto")]
    features: String,
    /// Model manifest (models.toml).
    #[arg(long)]
    models: Option<PathBuf>,
    /// Map voxel side in map units (default: 2.5% of the first keyframe's median depth).
    #[arg(long)]
    voxel: Option<f64>,
    /// Write map.bin / map.ply after this many fused keyframes (0: only at the end).
    #[arg(long, default_value_t = 10)]
    save_every: usize,
}

#[derive(clap::Args, Debug)]
struct QueryArgs {
    /// The run's output folder (or its map.bin).
    #[arg(long)]
    map: PathBuf,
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
    #[arg(long)]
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
    #[arg(long, default_value_t = 0.02)]
    max_diff: f64,
}

fn sim(args: &SimArgs) -> Result<()> {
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
    rvipe_sim::tum::write_sequence(&args.out, &mut simulator, args.frames, |k| {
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
    use rvipe_daemon::pipeline::{RunOptions, run};
    let opts = RunOptions {
        frames: args.frames,
        kernel: args.kernel.clone(),
        features: args.features.parse()?,
        models: args.models.clone(),
        voxel: args.voxel,
        save_every: args.save_every,
        ..RunOptions::new(&args.input, &args.out)
    };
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

fn query(args: &QueryArgs) -> Result<()> {
    use rvipe_daemon::grounding::{Grounder, hits_json};
    use rvipe_slam::query::QueryConfig;
    let t0 = std::time::Instant::now();
    let mut g = Grounder::open(&args.map, args.models.as_deref())?;
    let load_ms = t0.elapsed().as_secs_f64() * 1e3;
    let negatives = !args.no_negatives && args.example.is_none();
    let mut config = QueryConfig {
        top_k: args.top_k,
        ..QueryConfig::default()
    };
    config.threshold = args
        .threshold
        .unwrap_or(if negatives { config.threshold } else { 0.8 });
    let t1 = std::time::Instant::now();
    let (what, scores) = match (&args.text, &args.example) {
        (Some(text), None) => (
            serde_json::json!({"text": text}),
            g.text_scores(text, &config, negatives)?,
        ),
        (None, Some(p)) => {
            let p = parse_point(p)?;
            (serde_json::json!({"example": p}), g.example_scores(p)?)
        }
        _ => bail!("give --text or --example"),
    };
    let hits = g.hits(&scores, &config);
    let query_ms = t1.elapsed().as_secs_f64() * 1e3;
    if let Some(ply) = &args.ply {
        g.map.write_ply(ply, Some(&scores))?;
    }
    let json = serde_json::json!({
        "query": what, "scoring": if negatives { "relevancy vs canonical negatives" } else { "cosine" },
        "threshold": config.threshold, "hits": hits_json(&hits), "map_voxels": g.map.len(),
        "features": g.map.features(), "load_ms": load_ms, "query_ms": query_ms,
    });
    println!("{json}");
    Ok(())
}

fn eval_semantic(args: &SemanticArgs) -> Result<()> {
    let params = rvipe_daemon::semantic_eval::EvalParams::default();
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
    if !(args.max_diff.is_finite() && args.max_diff >= 0.0) {
        bail!("--max-diff must be a non-negative number of seconds");
    }
    let gt = rvipe_sim::tum::read_trajectory(&args.gt)?;
    let est = rvipe_sim::tum::read_trajectory(&args.est)?;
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
            // One line: clap's first line names the problem; the rest is usage.
            let text = e.render().to_string();
            let first = text.lines().next().unwrap_or("error: invalid arguments");
            eprintln!("{first} (see 'rvipe --help')");
            return ExitCode::from(2);
        }
    };
    let result = match &cli.command {
        Command::Run(args) => run(args),
        Command::Query(args) => query(args),
        Command::Sim(args) => sim(args),
        Command::Eval(EvalCommand::Ate(args)) => eval_ate(args),
        Command::Eval(EvalCommand::Semantic(args)) => eval_semantic(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
