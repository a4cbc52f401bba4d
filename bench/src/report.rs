//! `rvipe-bench report`: runs the benches behind `docs/numbers.md` as child processes
//! (this binary), saves each one's JSON with the command, machine, date and commit in
//! `bench/results/NAME.json`, and writes the tables from those files. `--reuse` only
//! reads them.

use crate::dynamic::DynamicResult;
use crate::intrinsics::IntrinsicsResult;
use crate::results::{AccuracyResult, PipelineResult};
use crate::semantic::SemanticResult;
use crate::tables::{
    accuracy_table, dynamic_table, intrinsics_table, pipeline_table, semantic_table,
};
use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::PathBuf;
use std::time::Instant;

/// `rvipe-bench report`'s options.
#[derive(clap::Args, Debug)]
pub struct ReportArgs {
    /// Read the saved results in `--results` instead of running the benches.
    #[arg(long)]
    reuse: bool,
    /// Folder of the saved results, one JSON file per bench.
    #[arg(long, default_value = "bench/results")]
    results: PathBuf,
    /// The file written.
    #[arg(long, default_value = "docs/numbers.md")]
    out: PathBuf,
    /// Simulator seeds of the accuracy tables (seed 0 is the one the defaults were
    /// tuned on: leave it out).
    #[arg(long, value_delimiter = ',', default_value = "1,2,3,4,5")]
    seeds: Vec<u64>,
    /// Frames per accuracy run.
    #[arg(long, default_value_t = 300)]
    frames: usize,
    /// Frames per daemon run.
    #[arg(long, default_value_t = 300)]
    pipeline_frames: usize,
    /// Run only these benches (comma separated names, see `docs/numbers.md`); the
    /// others are read from `--results`.
    #[arg(long, value_delimiter = ',')]
    only: Vec<String>,
}

/// A bench's saved result.
#[derive(Debug, Serialize, Deserialize)]
struct Saved {
    /// The bench's name in the report.
    name: String,
    /// `rvipe-bench` arguments that produced it.
    command: Vec<String>,
    /// UTC date and time of the run.
    date: String,
    /// `git describe` of the tree it ran on.
    commit: String,
    machine: Machine,
    /// Wall-clock seconds the bench took.
    seconds: f64,
    /// The machine's 1-minute load average at the bench's start and end (other work
    /// on the cores slows the timings; null where unknown).
    #[serde(default)]
    load: Option<[f64; 2]>,
    /// Its last line of output.
    result: serde_json::Value,
}

/// Where a bench ran.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct Machine {
    /// CPU model.
    cpu: String,
    /// Cores available to the process.
    cores: usize,
    /// Memory, GiB.
    memory_gib: f64,
}

/// The benches of the report: name and `rvipe-bench` arguments.
fn benches(a: &ReportArgs) -> Vec<(&'static str, Vec<String>)> {
    let seeds = a
        .seeds
        .iter()
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(",");
    let words = |s: &str| s.split_whitespace().map(String::from).collect::<Vec<_>>();
    let accuracy = |features: &str| {
        words(&format!(
            "accuracy --features {features} --kernels huber:0.3 --seeds {seeds} --frames {}",
            a.frames
        ))
    };
    // The keyframe rule side by side: turning, translating and still cameras.
    let keyframes = |config: &str| {
        words(&format!(
            "accuracy --features descriptor --kernels huber:0.3 --no-prior --scenes walking_rpy,walking_halfsphere,walking_xyz,walking_static --seeds {seeds} --frames {}{config}",
            a.frames
        ))
    };
    let pipeline = |input: &str| {
        words(&format!(
            "pipeline --input {input} --features descriptor --rates 10,30 --frames {}",
            a.pipeline_frames
        ))
    };
    // The daemon first: its real-time figures suffer most from other work on the cores.
    vec![
        ("pipeline-translating", pipeline("sim:walking_xyz")),
        ("pipeline-turning", pipeline("sim:walking_rpy")),
        ("accuracy", accuracy("descriptor")),
        (
            "accuracy-turning",
            words(&format!(
                "accuracy --features descriptor --kernels huber:0.3 --scenes turning_xyz --seeds {seeds} --frames {}",
                a.frames
            )),
        ),
        ("intrinsics", words(&format!("intrinsics --seeds {seeds}"))),
        // Seeds 0, 1 and 7–12 tuned the signal.
        ("dynamic", words("dynamic --seeds 2,3,4,5,6")),
        ("semantic", words(&format!("semantic --seeds {seeds}"))),
        (
            "accuracy-keyframes",
            keyframes(" --config bench/configs/keyframe-rotation-share.toml"),
        ),
        (
            "accuracy-keyframes-plain-flow",
            keyframes(" --config bench/configs/keyframe-plain-flow.toml"),
        ),
    ]
}

/// Runs (or reads) every bench and writes the report.
pub fn run(a: &ReportArgs) -> Result<()> {
    let all = benches(a);
    if let Some(unknown) = a.only.iter().find(|o| !all.iter().any(|(n, _)| n == o)) {
        let names: Vec<_> = all.iter().map(|(n, _)| *n).collect();
        bail!("unknown bench '{unknown}' (one of {})", names.join(", "));
    }
    std::fs::create_dir_all(&a.results)?;
    let mut saved = Vec::new();
    for (name, args) in &all {
        let path = a.results.join(format!("{name}.json"));
        let wanted = !a.reuse && (a.only.is_empty() || a.only.iter().any(|o| o == name));
        let s = if wanted {
            let s = run_bench(name, args)?;
            let mut json = serde_json::to_string_pretty(&s)?;
            json.push('\n');
            rvipe_formats::write_atomic(&path, json.as_bytes())?;
            s
        } else {
            read_saved(&path)?
        };
        saved.push(s);
    }
    let text = render(&saved)?;
    rvipe_formats::write_atomic(&a.out, text.as_bytes())?;
    println!("wrote {}", a.out.display());
    Ok(())
}

/// A result saved by an earlier run.
fn read_saved(path: &std::path::Path) -> Result<Saved> {
    let bytes = std::fs::read(path)
        .with_context(|| format!("{}: run `rvipe-bench report` first", path.display()))?;
    serde_json::from_slice(&bytes).with_context(|| format!("{}", path.display()))
}

fn run_bench(name: &str, args: &[String]) -> Result<Saved> {
    eprintln!("report: {name}: rvipe-bench {}", args.join(" "));
    // The tree and the time at the start (the tree may change while it runs).
    let commit = shell(&["git", "describe", "--always", "--dirty"]);
    let date = shell(&["date", "-u", "+%Y-%m-%d %H:%M UTC"]);
    let load_before = load_average();
    let start = Instant::now();
    let out = std::process::Command::new(std::env::current_exe()?)
        .args(args)
        .stderr(std::process::Stdio::null())
        .output()?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    print!("{stdout}");
    if !out.status.success() {
        bail!("{name}: rvipe-bench {} failed", args.join(" "));
    }
    let last = stdout.lines().rev().find(|l| !l.trim().is_empty());
    let result = serde_json::from_str(last.context("no output")?)
        .with_context(|| format!("{name}: its last line is not JSON"))?;
    Ok(Saved {
        name: name.to_string(),
        command: args.to_vec(),
        date,
        commit,
        machine: machine(),
        seconds: start.elapsed().as_secs_f64(),
        load: load_before.zip(load_average()).map(|(a, b)| [a, b]),
        result,
    })
}

/// A command's first line of output, or `unknown`.
fn shell(cmd: &[&str]) -> String {
    std::process::Command::new(cmd[0])
        .args(&cmd[1..])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .and_then(|s| s.lines().next().map(str::to_string))
        .unwrap_or_else(|| "unknown".into())
}

/// The 1-minute load average (`/proc/loadavg`).
fn load_average() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/loadavg").ok()?;
    text.split_whitespace().next()?.parse().ok()
}

fn machine() -> Machine {
    let read = |p: &str| std::fs::read_to_string(p).unwrap_or_default();
    let field = |text: &str, key: &str| {
        text.lines()
            .find(|l| l.starts_with(key))
            .and_then(|l| l.split_once(':'))
            .map(|(_, v)| v.trim().to_string())
    };
    let kib: f64 = field(&read("/proc/meminfo"), "MemTotal")
        .and_then(|v| v.trim_end_matches("kB").trim().parse().ok())
        .unwrap_or(f64::NAN);
    Machine {
        cpu: field(&read("/proc/cpuinfo"), "model name").unwrap_or_else(|| "unknown".into()),
        cores: std::thread::available_parallelism().map_or(0, |n| n.get()),
        memory_gib: (kib / (1024.0 * 1024.0) * 10.0).round() / 10.0,
    }
}

/// `docs/numbers.md` from the saved results.
fn render(saved: &[Saved]) -> Result<String> {
    let mut t = String::new();
    writeln!(t, "# Numbers\n")?;
    writeln!(
        t,
        "Written by `rvipe-bench report` from the results it saved in `bench/results/` (`--reuse` rewrites this file from them without running anything); not edited by hand. Each section names the command, the machine, the date and the commit of its run. The simulator's scenes are `sim:SCENE:seed=N`: the defaults were tuned on seed 0, these tables use seeds the tuning never looked at. Timings vary with the machine's load (a shared 2-core VM here: up to ±25 % between runs).\n"
    )?;
    for s in saved {
        let title = match s.name.as_str() {
            "accuracy" => {
                "Tracking on the user's path: built-in descriptor, no depth prior, no calibration (last columns: the same runs with the SIMULATED oracle depth prior)"
            }
            "accuracy-turning" => {
                "A turning camera that also translates a little (turning_xyz), user's path (last columns: the SIMULATED oracle depth prior)"
            }
            "pipeline-translating" => "The daemon's three processes, translating camera",
            "pipeline-turning" => "The daemon's three processes, turning camera",
            "accuracy-keyframes" => {
                "Keyframes with the rotation taken out of their distance (keyframes.rotation_share 0.3, the default at the commit it ran at, not now), user's path"
            }
            "accuracy-keyframes-plain-flow" => {
                "The same runs with the plain mean flow as the keyframe distance (keyframes.rotation_share 1, the default)"
            }
            "intrinsics" => {
                "Intrinsics on the user's path, cameras far from the prior (SIMULATED scenes)"
            }
            "semantic" => {
                "The semantic map at the estimated poses against the map at the true poses, with and without the SIMULATED oracle depth prior (SIMULATED oracle embeddings)"
            }
            "dynamic" => {
                "Moving objects near the camera on the user's path, the dynamic-region signal off and on (SIMULATED scenes)"
            }
            other => other,
        };
        writeln!(t, "## {title}\n")?;
        writeln!(
            t,
            "`rvipe-bench {}` — {}, commit {}, {} ({} cores, {} GiB), {:.0} s.\n",
            s.command.join(" "),
            s.date,
            s.commit,
            s.machine.cpu,
            s.machine.cores,
            s.machine.memory_gib,
            s.seconds
        )?;
        if let Some([before, after]) = s.load {
            writeln!(
                t,
                "Load average (1 min) {before:.1} at the start, {after:.1} at the end.\n"
            )?;
        }
        if s.name.starts_with("accuracy") {
            let a: AccuracyResult = serde_json::from_value(s.result.clone())
                .with_context(|| format!("{}: not an accuracy result", s.name))?;
            accuracy_table(
                &mut t,
                &a,
                a.rows.iter().any(|r| r.with_oracle_depth.is_some()),
            )?;
        } else if s.name == "dynamic" {
            let r: DynamicResult = serde_json::from_value(s.result.clone())
                .with_context(|| format!("{}: not a dynamic result", s.name))?;
            dynamic_table(&mut t, &r)?;
        } else if s.name == "semantic" {
            let r: SemanticResult = serde_json::from_value(s.result.clone())
                .with_context(|| format!("{}: not a semantic result", s.name))?;
            semantic_table(&mut t, &r)?;
        } else if s.name == "intrinsics" {
            let r: IntrinsicsResult = serde_json::from_value(s.result.clone())
                .with_context(|| format!("{}: not an intrinsics result", s.name))?;
            intrinsics_table(&mut t, &r)?;
        } else {
            let p: PipelineResult = serde_json::from_value(s.result.clone())
                .with_context(|| format!("{}: not a pipeline result", s.name))?;
            pipeline_table(&mut t, &p)?;
        }
        writeln!(t)?;
    }
    Ok(t)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_md_is_what_the_saved_results_render() {
        // docs/numbers.md is generated: `rvipe-bench report --reuse` must rewrite it
        // unchanged from bench/results/.
        let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let args = ReportArgs {
            reuse: true,
            results: root.join("bench/results"),
            out: root.join("docs/numbers.md"),
            seeds: vec![1, 2, 3, 4, 5],
            frames: 300,
            pipeline_frames: 300,
            only: Vec::new(),
        };
        let saved: Vec<Saved> = benches(&args)
            .iter()
            .map(|(name, _)| read_saved(&args.results.join(format!("{name}.json"))).unwrap())
            .collect();
        let on_disk = std::fs::read_to_string(&args.out).unwrap();
        assert!(
            render(&saved).unwrap() == on_disk,
            "docs/numbers.md differs from what bench/results/ render: run `rvipe-bench report --reuse`"
        );
    }
}
