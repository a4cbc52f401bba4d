//! `rvipe-bench`: end-to-end benchmarks. Each subcommand prints human-readable lines
//! and, as its last line, one JSON object with the numbers.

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
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
