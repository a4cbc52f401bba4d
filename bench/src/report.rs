//! `rvipe-bench report`: runs the benches behind `docs/numbers.md` as child processes
//! (this binary), saves each one's JSON with the command, machine, date and commit in
//! `bench/results/NAME.json`, and writes the tables from those files. `--reuse` only
//! reads them.

use crate::dynamic::DynamicResult;
use crate::intrinsics::IntrinsicsResult;
use crate::results::{AccuracyResult, AccuracyRow, PipelineResult};
use crate::semantic::SemanticResult;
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

/// Median and largest of `v` (the worst, for errors).
fn median_max(v: &mut [f64]) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    match v.len() {
        0 => (f64::NAN, f64::NAN),
        n if n % 2 == 1 => (v[n / 2], v[n - 1]),
        n => (0.5 * (v[n / 2 - 1] + v[n / 2]), v[n - 1]),
    }
}

/// Median and worst (largest magnitude, signed) of `v`.
fn median_worst_signed(v: &[f64]) -> (f64, f64) {
    let (median, _) = median_max(&mut v.to_vec());
    let worst = v
        .iter()
        .copied()
        .fold(0.0, |w: f64, x| if x.abs() > w.abs() { x } else { w });
    (median, worst)
}

fn scenes(rows: &[AccuracyRow]) -> Vec<String> {
    let mut names: Vec<String> = Vec::new();
    for r in rows {
        if !names.contains(&r.scene) {
            names.push(r.scene.clone());
        }
    }
    names
}

/// The distinct seeds of a table's rows, in order, comma separated.
fn seed_list(seeds: impl Iterator<Item = u64>) -> String {
    let mut seeds: Vec<u64> = seeds.collect();
    seeds.sort_unstable();
    seeds.dedup();
    seeds
        .iter()
        .map(u64::to_string)
        .collect::<Vec<_>>()
        .join(", ")
}

fn accuracy_table(t: &mut String, a: &AccuracyResult, prior: bool) -> Result<()> {
    writeln!(
        t,
        "{}×{}, {} frames, features `{}`, seeds {}; Sim(3) ATE RMSE of every frame in cm, the focal length's error against the truth in %, the largest orientation drift from the first frame in degrees. Median / worst over the seeds.\n",
        a.width,
        a.height,
        a.frames,
        a.features,
        seed_list(a.rows.iter().map(|r| r.seed))
    )?;
    let head = if prior {
        "| scene | ATE cm | focal error % | drift ° | keyframes | FPS | with the SIMULATED oracle depth prior: SE(3) ATE cm | Sim(3) scale |\n|---|---|---|---|---|---|---|---|"
    } else {
        "| scene | ATE cm | focal error % | drift ° | keyframes | FPS |\n|---|---|---|---|---|---|"
    };
    writeln!(t, "{head}")?;
    for scene in scenes(&a.rows) {
        let rows: Vec<&AccuracyRow> = a.rows.iter().filter(|r| r.scene == scene).collect();
        let col = |f: fn(&AccuracyRow) -> f64| rows.iter().map(|r| f(r)).collect::<Vec<f64>>();
        let (ate, ate_worst) = median_max(&mut col(|r| 100.0 * r.ate_sim3_m));
        let (focal, focal_worst) = median_worst_signed(&col(|r| r.focal_error_pct));
        let (drift, drift_worst) = median_max(&mut col(|r| r.rotation_drift_max_deg));
        let (keyframes, _) = median_max(&mut col(|r| r.keyframes as f64));
        let (fps, _) = median_max(&mut col(|r| r.fps));
        write!(
            t,
            "| {scene} | {ate:.2} / {ate_worst:.2} | {focal:+.1} / {focal_worst:+.1} | {drift:.2} / {drift_worst:.2} | {keyframes:.0} | {fps:.1} |"
        )?;
        if prior {
            let p: Vec<_> = rows
                .iter()
                .filter_map(|r| r.with_oracle_depth.as_ref())
                .collect();
            let (se3, se3_worst) =
                median_max(&mut p.iter().map(|p| 100.0 * p.ate_se3_m).collect::<Vec<_>>());
            let (scale, _) = median_max(&mut p.iter().map(|p| p.sim3_scale).collect::<Vec<_>>());
            write!(t, " {se3:.2} / {se3_worst:.2} | {scale:.3} |")?;
        }
        writeln!(t)?;
    }
    Ok(())
}

fn pipeline_table(t: &mut String, p: &PipelineResult) -> Result<()> {
    writeln!(
        t,
        "`{}`, features `{}`, {} frames published per run; `rvipe run` on the same input: {:.1} FPS.\n",
        p.input, p.features, p.frames, p.single_process_fps
    )?;
    writeln!(
        t,
        "| rate Hz | mapping | tracked | with a pose in `trajectory.txt` | dropped before the backend | stale | dropped by the mapping thread | keyframes deferred | capture → pose p50 / p99 ms | keyframe work p50 / p99 ms | keyframes | ATE cm |\n|---|---|---|---|---|---|---|---|---|---|---|---|"
    )?;
    let ms = |v: Option<f64>| v.map_or("–".into(), |v| format!("{v:.0}"));
    for r in &p.rates {
        writeln!(
            t,
            "| {} | {} | {} of {} | {} | {} | {} | {} | {} | {} / {} | {} / {} | {} | {} |",
            r.rate,
            r.mapping,
            r.tracked,
            p.frames,
            r.poses.map_or("–".into(), |n| n.to_string()),
            r.dropped,
            r.stale,
            r.mapping_dropped,
            r.deferred_keyframes,
            ms(r.capture_to_pose_p50_ms),
            ms(r.capture_to_pose_p99_ms),
            ms(r.keyframe_work_p50_ms),
            ms(r.keyframe_work_p99_ms),
            r.keyframes,
            r.ate_sim3_m
                .map_or("–".into(), |a| format!("{:.2}", 100.0 * a)),
        )?;
    }
    Ok(())
}

fn intrinsics_table(t: &mut String, r: &IntrinsicsResult) -> Result<()> {
    let seeds = seed_list(r.rows.iter().map(|r| r.seed));
    writeln!(
        t,
        "640×480, {} frames, features `descriptor`, seeds {}, the simulated camera's horizontal field of view as given (the prior: 60°); the focal length's error against the truth in %, median / worst over the seeds; σ: the reported one, median; what determined the estimate, runs of each.\n",
        r.frames, seeds
    )?;
    writeln!(
        t,
        "| scene | fov ° | focal error % | σ % | motion | rotation | lines | prior | failed |\n|---|---|---|---|---|---|---|---|---|"
    )?;
    let mut groups: Vec<(String, f64)> = Vec::new();
    for row in &r.rows {
        if !groups
            .iter()
            .any(|g| g.0 == row.scene && g.1 == row.fov_deg)
        {
            groups.push((row.scene.clone(), row.fov_deg));
        }
    }
    for (scene, fov) in groups {
        let rows: Vec<_> = r
            .rows
            .iter()
            .filter(|x| x.scene == scene && x.fov_deg == fov)
            .collect();
        let errors: Vec<f64> = rows.iter().filter_map(|x| x.focal_error_pct).collect();
        let (median, worst) = median_worst_signed(&errors);
        let mut sigmas: Vec<f64> = rows.iter().filter_map(|x| x.sigma_pct).collect();
        let sigma = match median_max(&mut sigmas).0 {
            s if s.is_nan() => "–".to_string(),
            s => format!("{s:.1}"),
        };
        let count = |source: &str| rows.iter().filter(|x| x.source == source).count();
        writeln!(
            t,
            "| {scene} | {fov:.0} | {median:+.1} / {worst:+.1} | {sigma} | {} | {} | {} | {} | {} |",
            count("motion"),
            count("rotation"),
            count("lines"),
            count("prior"),
            count("failed")
        )?;
    }
    let line = |s: &Option<crate::intrinsics::ErrorSummary>| {
        s.as_ref().map_or("none".to_string(), |s| {
            format!(
                "{} runs, |error| median {:.1} %, worst {:.1} %",
                s.runs, s.median_pct, s.worst_pct
            )
        })
    };
    writeln!(
        t,
        "\nDetermined by the motion, the rotation check or the lines: {}. The prior kept: {}. Failed (no estimate): {}. Runs with a σ whose error lies within 3σ: {:.0} %.",
        line(&r.observed),
        line(&r.prior),
        r.failed,
        100.0 * r.within_3_sigma
    )?;
    if let Some(share) = r.principal_point_within_3_sigma {
        writeln!(
            t,
            "\nRuns whose principal point lies within 3σ of the truth on both axes (`cx_sigma`, `cy_sigma`): {:.0} %.",
            100.0 * share
        )?;
    }
    Ok(())
}

fn dynamic_table(t: &mut String, r: &DynamicResult) -> Result<()> {
    let seeds = seed_list(r.rows.iter().map(|r| r.seed));
    writeln!(
        t,
        "640×480, {} frames, features `descriptor`, the true intrinsics given, seeds {} (0, 1 and 7–12 tuned the signal); Sim(3) ATE in cm, median / worst over the seeds; the worst RMS orientation drift; the masks' precision and recall against the simulator's moving objects, medians.\n",
        r.frames, seeds
    )?;
    writeln!(
        t,
        "| scene | signal | ATE cm | rotation drift ° | FPS | mask precision | mask recall |\n|---|---|---|---|---|---|---|"
    )?;
    let opt = |v: Option<f64>| v.map_or("–".to_string(), |v| format!("{v:.2}"));
    for s in &r.summary {
        writeln!(
            t,
            "| {} | {} | {:.2} / {:.2} | {:.2} | {:.1} | {} | {} |",
            s.scene,
            if s.dynamic_cells { "on" } else { "off" },
            100.0 * s.ate_median_m,
            100.0 * s.ate_worst_m,
            s.rotation_worst_deg,
            s.fps_median,
            opt(s.precision_median),
            opt(s.recall_median),
        )?;
    }
    Ok(())
}

fn semantic_table(t: &mut String, r: &SemanticResult) -> Result<()> {
    let seeds = seed_list(r.rows.iter().map(|r| r.seed));
    writeln!(
        t,
        "{}×{}, {} frames, no calibration, `rvipe run`'s defaults with {} as the features of both the tracker and the map, seeds {}; the map fused at the estimated poses scored against the one fused at the true poses (RayFronts protocol, mIoU with the background class): their ratio, median / worst over the seeds; the share of the map's voxels labelled person in points, medians, and the worst gap between the two; the keyframes' ATE under the map's alignment; the share of the map's visible voxels whose true depth lies within ±10 % of the scaled map's, median (– where the run predates that measure). Targets: ratio ≥ {:.2} without a prior, ≥ {:.2} with the oracle's, person share within {:.0} point.\n",
        r.size[0],
        r.size[1],
        r.frames,
        r.embeddings,
        seeds,
        r.targets.ratio_miou_none,
        r.targets.ratio_miou_oracle,
        100.0 * r.targets.person_share
    )?;
    writeln!(
        t,
        "| scene | depth prior | mIoU ratio | mIoU at the true poses | person share true / estimated poses, points | worst person gap, points | ATE cm | depth within ±10 %, % | not evaluated |\n|---|---|---|---|---|---|---|---|---|"
    )?;
    let mut groups: Vec<(&str, &str)> = Vec::new();
    for row in &r.rows {
        let key = (row.scene.as_str(), row.depth_prior.as_str());
        if !groups.contains(&key) {
            groups.push(key);
        }
    }
    for (scene, prior) in groups {
        let rows: Vec<_> = r
            .rows
            .iter()
            .filter(|x| x.scene == scene && x.depth_prior == prior)
            .collect();
        let estimated: Vec<_> = rows
            .iter()
            .filter_map(|x| x.estimated.as_ref().map(|e| (*x, e)))
            .collect();
        let mut ratios: Vec<f64> = estimated.iter().map(|(_, e)| e.ratio_miou).collect();
        let (ratio, _) = median_max(&mut ratios);
        let ratio_worst = ratios.iter().copied().fold(f64::NAN, f64::min);
        let (miou_gt, _) = median_max(&mut rows.iter().map(|x| x.miou_gt).collect::<Vec<_>>());
        let (share_gt, _) = median_max(
            &mut estimated
                .iter()
                .map(|(x, _)| 100.0 * x.person_share_gt)
                .collect::<Vec<_>>(),
        );
        let (share, _) = median_max(
            &mut estimated
                .iter()
                .map(|(_, e)| 100.0 * e.person_share)
                .collect::<Vec<_>>(),
        );
        let (_, gap_worst) = median_max(
            &mut estimated
                .iter()
                .map(|(x, e)| 100.0 * (e.person_share - x.person_share_gt).abs())
                .collect::<Vec<_>>(),
        );
        let (ate, ate_worst) = median_max(
            &mut estimated
                .iter()
                .filter_map(|(_, e)| e.ate_m.map(|a| 100.0 * a))
                .collect::<Vec<_>>(),
        );
        let mut depth: Vec<f64> = estimated
            .iter()
            .filter_map(|(_, e)| e.depth_within_10pct.map(|d| 100.0 * d))
            .collect();
        let depth = match median_max(&mut depth).0 {
            d if d.is_nan() => "–".to_string(),
            d => format!("{d:.0}"),
        };
        writeln!(
            t,
            "| {scene} | {prior} | {ratio:.2} / {ratio_worst:.2} | {miou_gt:.3} | {share_gt:.2} / {share:.2} | {gap_worst:.2} | {ate:.2} / {ate_worst:.2} | {depth} | {} of {} |",
            rows.len() - estimated.len(),
            rows.len()
        )?;
    }
    Ok(())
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

    #[test]
    fn medians_and_worsts() {
        assert_eq!(median_max(&mut [3.0, 1.0, 2.0]), (2.0, 3.0));
        assert_eq!(median_max(&mut [4.0, 1.0, 2.0, 3.0]), (2.5, 4.0));
        assert_eq!(median_worst_signed(&[1.0, -5.0, 2.0]), (1.0, -5.0));
    }
}
