//! `rvipe`: the radio-vipe command line.
//!
//! Subcommands: `sim` (write a simulated sequence in the TUM layout) and `eval ate`
//! (trajectory error against ground truth). Every failure prints one `error:` line and
//! exits non-zero.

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
    /// Track a video: keyframe trajectory, intrinsics and a report into `--out`.
    Run(RunArgs),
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
}

#[derive(Subcommand, Debug)]
enum EvalCommand {
    /// Absolute trajectory error (and RPE) after Umeyama alignment; prints one JSON
    /// object. Agrees with `evo_ape tum GT EST -a` (se3) / `-as` (sim3).
    Ate(AteArgs),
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
    use rvipe_slam::tracker::{Tracker, TrackerConfig};
    let mut source = rvipe_capture::open(&args.input)?;
    let kernel = rvipe_slam::kernel::Kernel::parse(&args.kernel).with_context(|| {
        format!(
            "unknown kernel '{}' (off, l2, huber, ark, ark-cauchy)",
            args.kernel
        )
    })?;
    let simulated = args.input.starts_with("sim:");
    let limit = args
        .frames
        .unwrap_or(if simulated { 300 } else { usize::MAX });
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("cannot create output folder {}", args.out.display()))?;
    let (w, h) = source.frame_size();
    let mut tracker = Tracker::new(
        TrackerConfig {
            kernel,
            ..TrackerConfig::default()
        },
        w,
        h,
    );
    let mut pixels = vec![0u8; 3 * w * h];
    let mut stamps = Vec::new();
    // Per-frame latency (ms) of reading the frame and of tracking it, split by whether
    // the frame became a keyframe.
    let (mut read_ms, mut frame_ms, mut keyframe_ms) = (Vec::new(), Vec::new(), Vec::new());
    let start = std::time::Instant::now();
    while stamps.len() < limit {
        let t0 = std::time::Instant::now();
        let Some(meta) = source.next_frame(&mut pixels)? else {
            break;
        };
        let t1 = std::time::Instant::now();
        let result = tracker.process(&pixels, meta.timestamp_s)?;
        let ms = t1.elapsed().as_secs_f64() * 1e3;
        read_ms.push((t1 - t0).as_secs_f64() * 1e3);
        if result.keyframe {
            keyframe_ms.push(ms);
        } else {
            frame_ms.push(ms);
        }
        stamps.push(meta.timestamp_s);
        if stamps.len() % 50 == 0 {
            eprintln!(
                "{} frames, {} keyframes",
                stamps.len(),
                tracker.keyframe_count()
            );
        }
    }
    if stamps.is_empty() {
        bail!("{}: no frames", args.input);
    }
    let seconds = start.elapsed().as_secs_f64();
    let trajectory = tracker.keyframe_trajectory();
    rvipe_sim::tum::write_trajectory(&args.out.join("trajectory.txt"), &trajectory)?;
    let keyframes: String = trajectory
        .iter()
        .map(|p| format!("{:.6}\n", p.timestamp_s))
        .collect();
    rvipe_sim::tum::write_atomic(&args.out.join("keyframes.txt"), keyframes.as_bytes())?;
    let k = tracker.intrinsics();
    let intrinsics = serde_json::json!({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": w, "height": h});
    rvipe_sim::tum::write_atomic(
        &args.out.join("intrinsics.json"),
        format!("{intrinsics:#}\n").as_bytes(),
    )?;
    if simulated {
        // The simulator's true poses of the processed frames, for `rvipe eval ate`.
        let spec: Vec<&str> = args.input.split(':').collect();
        let scene: SceneName = spec[1].parse()?;
        let sim = Simulator::new(SimConfig {
            width: w,
            height: h,
            ..SimConfig::new(scene)
        })?;
        let truth: Vec<rvipe_calib::StampedPose> = (0..stamps.len())
            .map(|k| rvipe_calib::StampedPose {
                timestamp_s: stamps[k],
                world_from_camera: sim.world_from_camera(k),
            })
            .collect();
        rvipe_sim::tum::write_trajectory(&args.out.join("groundtruth.txt"), &truth)?;
    }
    let percentiles = |v: &mut Vec<f64>| {
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            v.get(((v.len() as f64 * q) as usize).min(v.len().saturating_sub(1)))
                .copied()
        };
        serde_json::json!({"count": v.len(), "p50_ms": at(0.5), "p99_ms": at(0.99)})
    };
    let report = serde_json::json!({
        "input": args.input, "frames": stamps.len(), "keyframes": trajectory.len(),
        "seconds": seconds, "fps": stamps.len() as f64 / seconds, "kernel": args.kernel,
        "dropped_frames": 0,
        "latency": {
            "read": percentiles(&mut read_ms),
            "track_non_keyframe": percentiles(&mut frame_ms),
            "track_keyframe": percentiles(&mut keyframe_ms),
        },
        "trajectory": "keyframes only (camera-to-world)",
    });
    rvipe_sim::tum::write_atomic(
        &args.out.join("report.json"),
        format!("{report:#}\n").as_bytes(),
    )?;
    eprintln!(
        "tracked {} frames ({} keyframes) at {:.1} FPS into {}",
        stamps.len(),
        trajectory.len(),
        stamps.len() as f64 / seconds,
        args.out.display()
    );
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
        Command::Sim(args) => sim(args),
        Command::Eval(EvalCommand::Ate(args)) => eval_ate(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
