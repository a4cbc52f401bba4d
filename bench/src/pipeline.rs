//! `rvipe-bench pipeline`: the three daemon processes (`rvipe capture | infer | backend`,
//! the `rvipe` binary next to this one) on a simulated stream at each input rate, from
//! the backend's report: frames tracked per second, capture → pose latency (the age of a
//! frame when its pose was published) p50/p99, frames dropped, the trajectory's ATE —
//! with the backend's keyframe work on its mapping thread and inline, side by side —
//! and the single-process `rvipe run` on the same input for the FPS it should sustain.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

fn rvipe() -> Result<PathBuf> {
    let exe = std::env::current_exe()?;
    let bin = exe.with_file_name("rvipe");
    if !bin.exists() {
        bail!(
            "{} not found: build it (cargo build --release -p rvipe)",
            bin.display()
        );
    }
    Ok(bin)
}

fn report(out: &Path) -> Result<serde_json::Value> {
    let bytes = std::fs::read(out.join("report.json"))
        .with_context(|| format!("{}/report.json", out.display()))?;
    Ok(serde_json::from_slice(&bytes)?)
}

fn three_processes(
    bin: &Path,
    input: &str,
    features: &str,
    (rate, mapping): (f64, &str),
    frames: usize,
    out: &Path,
) -> Result<serde_json::Value> {
    let prefix = format!(
        "rvipe-bench-pipe-{}-{}-{mapping}",
        std::process::id(),
        rate as u32
    );
    let quiet = |c: &mut Command| {
        c.stdout(Stdio::null()).stderr(Stdio::null());
    };
    let mut back = Command::new(bin);
    back.args(["backend", "--prefix", &prefix, "--idle-exit", "5"])
        .args(["--mapping", mapping, "--input", input, "--out"])
        .arg(out);
    quiet(&mut back);
    let mut back = back.spawn()?;
    let mut inf = Command::new(bin);
    inf.args([
        "infer",
        "--prefix",
        &prefix,
        "--features",
        features,
        "--input",
        input,
    ]);
    quiet(&mut inf);
    let mut inf = inf.spawn()?;
    std::thread::sleep(Duration::from_secs(3));
    let rate_s = rate.to_string();
    let frames_s = frames.to_string();
    let mut cap = Command::new(bin);
    cap.args([
        "capture", "--prefix", &prefix, "--input", input, "--rate", &rate_s, "--frames", &frames_s,
    ]);
    quiet(&mut cap);
    let cap_status = cap.status()?;
    let deadline = Instant::now() + Duration::from_secs(600);
    while back.try_wait()?.is_none() {
        if Instant::now() > deadline {
            let _ = back.kill();
            bail!("backend did not finish");
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    let _ = Command::new("kill")
        .args(["-TERM", &inf.id().to_string()])
        .status();
    let _ = inf.wait();
    if !cap_status.success() {
        bail!("capture failed");
    }
    report(out)
}

/// Each rate in `rates`.
pub fn run(input: &str, features: &str, frames: usize, rates: &[f64]) -> Result<serde_json::Value> {
    let bin = rvipe()?;
    let base = std::env::temp_dir().join(format!("rvipe-bench-pipeline-{}", std::process::id()));
    let single_out = base.join("single");
    let status = Command::new(&bin)
        .args([
            "run",
            "--input",
            input,
            "--features",
            features,
            "--frames",
            &frames.to_string(),
            "--out",
        ])
        .arg(&single_out)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .status()?;
    if !status.success() {
        bail!("rvipe run failed");
    }
    let single_fps = report(&single_out)?["fps"].as_f64().unwrap_or(0.0);
    println!(
        "pipeline {input}: single process (rvipe run) {single_fps:.2} FPS over {frames} frames"
    );
    let mut rows = Vec::new();
    for (&rate, mapping) in rates.iter().flat_map(|r| [(r, "thread"), (r, "inline")]) {
        let out = base.join(format!("rate{rate}-{mapping}"));
        let r = three_processes(&bin, input, features, (rate, mapping), frames, &out)?;
        let age = &r["latency"]["age"];
        // Poses per second of input: the stream lasts frames / rate seconds.
        let tracked = r["frames"].as_f64().unwrap_or(0.0);
        let fps = tracked * rate / frames as f64;
        let (p50, p99) = (
            age["p50_ms"].as_f64().unwrap_or(0.0),
            age["p99_ms"].as_f64().unwrap_or(0.0),
        );
        let ate = ate_m(&out).ok();
        let mapper = &r["mapping_thread"];
        println!(
            "pipeline {input} at {rate} FPS in, mapping {mapping}: {fps:.2} poses/s, tracked {} of {frames} frames ({} dropped, {} stale, {} not committed by the mapping thread), capture->pose p50 {p50:.0} ms p99 {p99:.0} ms, keyframe work p50 {:.0} ms p99 {:.0} ms, ATE {} m, BA cut on {} of {} keyframes",
            r["frames"],
            r["dropped_frames"],
            r["skipped_stale"],
            mapper["dropped_frames"],
            mapper["keyframe_work"]["p50_ms"]
                .as_f64()
                .unwrap_or(f64::NAN),
            mapper["keyframe_work"]["p99_ms"]
                .as_f64()
                .unwrap_or(f64::NAN),
            ate.map_or("-".into(), |a| format!("{a:.4}")),
            r["ba_cut_keyframes"],
            r["keyframes"]
        );
        rows.push(serde_json::json!({
            "rate": rate, "mapping": mapping, "tracked": r["frames"], "dropped": r["dropped_frames"], "stale": r["skipped_stale"],
            "poses_per_s": fps, "ba_cut_keyframes": r["ba_cut_keyframes"], "keyframes": r["keyframes"], "capture_to_pose_p50_ms": p50, "capture_to_pose_p99_ms": p99,
            "work": r["latency"]["work"], "mapping_thread": mapper, "ate_sim3_m": ate,
        }));
    }
    let _ = std::fs::remove_dir_all(&base);
    Ok(
        serde_json::json!({"bench": "pipeline", "input": input, "features": features, "frames": frames,
        "single_process_fps": single_fps, "rates": rows}),
    )
}

/// Sim(3) ATE of a backend's `trajectory.txt` against its `groundtruth.txt`.
fn ate_m(out: &Path) -> Result<f64> {
    let gt = rvipe_sim::tum::read_trajectory(&out.join("groundtruth.txt"))?;
    let est = rvipe_sim::tum::read_trajectory(&out.join("trajectory.txt"))?;
    let e = rvipe_slam::eval::evaluate(&gt, &est, rvipe_slam::eval::Alignment::Sim3, 1e-6)?;
    Ok(e.ate_m.rmse)
}
