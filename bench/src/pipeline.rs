//! `rvipe-bench pipeline`: the three daemon processes (`rvipe capture | infer | backend`,
//! the `rvipe` binary next to this one) on a simulated stream at each input rate, from
//! the backend's report: frames tracked per second, capture → pose latency (the age of a
//! frame when its pose was published) p50/p99, frames dropped, the trajectory's ATE —
//! with the backend's keyframe work on its mapping thread and inline, side by side —
//! and the single-process `rvipe run` on the same input for the FPS it should sustain.

use crate::results::{PipelineResult, PipelineRow};
use anyhow::{Result, bail};
use rvipe_daemon::report::Report;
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

fn three_processes(
    bin: &Path,
    input: &str,
    features: &str,
    (rate, mapping): (f64, &str),
    frames: usize,
    out: &Path,
) -> Result<Report> {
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
    Report::read(out)
}

/// Each rate in `rates` with each of `mappings` (`thread`, `inline`).
pub fn run(
    input: &str,
    features: &str,
    frames: usize,
    rates: &[f64],
    mappings: &[String],
) -> Result<PipelineResult> {
    if let Some(m) = mappings
        .iter()
        .find(|m| !matches!(m.as_str(), "thread" | "inline"))
    {
        bail!("unknown mapping '{m}' (thread, inline)");
    }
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
    let single_fps = Report::read(&single_out)?.fps;
    println!(
        "pipeline {input}: single process (rvipe run) {single_fps:.2} FPS over {frames} frames"
    );
    let mut rows = Vec::new();
    let runs = rates
        .iter()
        .flat_map(|r| mappings.iter().map(move |m| (r, m.as_str())));
    for (&rate, mapping) in runs {
        let out = base.join(format!("rate{rate}-{mapping}"));
        let r = three_processes(&bin, input, features, (rate, mapping), frames, &out)?;
        let age = r.latency.age.clone().unwrap_or_default();
        // Poses per second of input: the stream lasts frames / rate seconds.
        let fps = r.frames as f64 * rate / frames as f64;
        let mapper = r.mapping_thread.clone().unwrap_or_default();
        let work = mapper.keyframe_work.clone().unwrap_or_default();
        let row = PipelineRow {
            rate,
            mapping: mapping.to_string(),
            tracked: r.frames,
            poses: r.tracking.as_ref().map(|t| t.poses),
            dropped: r.intake.dropped_frames,
            stale: r.intake.skipped_stale,
            mapping_dropped: mapper.dropped_frames,
            deferred_keyframes: mapper.deferred_keyframes,
            poses_per_s: fps,
            keyframes: r.keyframes,
            ba_cut_keyframes: r.tracking.as_ref().map_or(0, |t| t.counts.ba_cut_keyframes),
            capture_to_pose_p50_ms: age.p50_ms,
            capture_to_pose_p99_ms: age.p99_ms,
            keyframe_work_p50_ms: work.p50_ms,
            keyframe_work_p99_ms: work.p99_ms,
            ate_sim3_m: ate_m(&out).ok(),
        };
        let ms = |v: Option<f64>| v.map_or("-".into(), |v| format!("{v:.0}"));
        println!(
            "pipeline {input} at {rate} FPS in, mapping {mapping}: {fps:.2} poses/s, tracked {} of {frames} frames, {} with a pose in trajectory.txt ({} dropped, {} stale, {} not committed by the mapping thread, {} keyframes deferred), capture->pose p50 {} ms p99 {} ms, keyframe work p50 {} ms p99 {} ms, ATE {} m, BA cut on {} of {} keyframes",
            row.tracked,
            row.poses.map_or("-".into(), |p| p.to_string()),
            row.dropped,
            row.stale,
            row.mapping_dropped,
            row.deferred_keyframes,
            ms(row.capture_to_pose_p50_ms),
            ms(row.capture_to_pose_p99_ms),
            ms(row.keyframe_work_p50_ms),
            ms(row.keyframe_work_p99_ms),
            row.ate_sim3_m.map_or("-".into(), |a| format!("{a:.4}")),
            row.ba_cut_keyframes,
            row.keyframes
        );
        rows.push(row);
    }
    let _ = std::fs::remove_dir_all(&base);
    Ok(PipelineResult {
        bench: "pipeline".into(),
        input: input.to_string(),
        features: features.to_string(),
        frames,
        single_process_fps: single_fps,
        rates: rows,
    })
}

/// Sim(3) ATE of a backend's `trajectory.txt` against its `groundtruth.txt`.
fn ate_m(out: &Path) -> Result<f64> {
    let gt = rvipe_formats::tum::read_trajectory(&out.join("groundtruth.txt"))?;
    let est = rvipe_formats::tum::read_trajectory(&out.join("trajectory.txt"))?;
    let e = rvipe_eval::evaluate(&gt, &est, rvipe_eval::Alignment::Sim3, 1e-6)?;
    Ok(e.ate_m.rmse)
}
