//! The files a run or a backend writes into its output folder, each with an atomic
//! rename (a crash leaves the previous complete version, never a torn file).

use anyhow::{Context, Result};
use rvipe_sim::tum::{write_atomic, write_trajectory};
use rvipe_sim::{SceneName, SimConfig, Simulator};
use rvipe_slam::tracker::Tracker;
use std::path::Path;

/// `{count, p50_ms, p99_ms}` of `v` (sorted in place).
pub fn percentiles(v: &mut [f64]) -> serde_json::Value {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| {
        v.get(((v.len() as f64 * q) as usize).min(v.len().saturating_sub(1)))
            .copied()
    };
    serde_json::json!({"count": v.len(), "p50_ms": at(0.5), "p99_ms": at(0.99)})
}

/// `trajectory.txt` (every frame with a pose, TUM, camera-to-world) and
/// `keyframes.txt` (the keyframes' stamps); returns how many keyframes.
pub fn write_trajectories(out: &Path, tracker: &Tracker) -> Result<usize> {
    write_trajectory(&out.join("trajectory.txt"), &tracker.trajectory())?;
    let keyframes = tracker.keyframe_trajectory();
    let stamps: String = keyframes
        .iter()
        .map(|p| format!("{:.6}\n", p.timestamp_s))
        .collect();
    write_atomic(&out.join("keyframes.txt"), stamps.as_bytes())?;
    Ok(keyframes.len())
}

/// The keyframes' poses of a run's output folder: the lines of `trajectory.txt` whose
/// stamps `keyframes.txt` lists (every line where there is no `keyframes.txt`). The map
/// was fused from the keyframes, so it is aligned by them.
pub fn read_keyframe_trajectory(out: &Path) -> Result<Vec<rvipe_calib::StampedPose>> {
    let mut poses = rvipe_sim::tum::read_trajectory(&out.join("trajectory.txt"))?;
    let list = out.join("keyframes.txt");
    if list.exists() {
        let text = std::fs::read_to_string(&list).with_context(|| format!("{}", list.display()))?;
        let stamps: Vec<f64> = text
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| l.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("{}: a stamp per line", list.display()))?;
        poses.retain(|p| stamps.iter().any(|t| (t - p.timestamp_s).abs() < 1e-5));
    }
    Ok(poses)
}

/// `intrinsics.json`: the tracker's current estimate at `width × height`.
pub fn write_intrinsics(out: &Path, tracker: &Tracker, width: usize, height: usize) -> Result<()> {
    let k = tracker.intrinsics();
    let intrinsics = serde_json::json!({"fx": k.fx, "fy": k.fy, "cx": k.cx, "cy": k.cy, "width": width, "height": height});
    write_atomic(
        &out.join("intrinsics.json"),
        format!("{intrinsics:#}\n").as_bytes(),
    )?;
    Ok(())
}

/// For `sim:` inputs, `groundtruth.txt`: the simulator's true poses of frames `seqs`
/// stamped `stamps` (for `rvipe eval ate`). Nothing for other inputs.
pub fn write_groundtruth(
    out: &Path,
    input: &str,
    width: usize,
    height: usize,
    frames: &[(u64, f64)],
) -> Result<()> {
    let Some(rest) = input.strip_prefix("sim:") else {
        return Ok(());
    };
    let scene: SceneName = rest.split(':').next().unwrap_or(rest).parse()?;
    let sim = Simulator::new(SimConfig {
        width,
        height,
        ..SimConfig::new(scene)
    })?;
    let truth: Vec<rvipe_calib::StampedPose> = frames
        .iter()
        .map(|&(seq, t)| rvipe_calib::StampedPose {
            timestamp_s: t,
            world_from_camera: sim.world_from_camera(seq as usize),
        })
        .collect();
    write_trajectory(&out.join("groundtruth.txt"), &truth)?;
    Ok(())
}

/// `report.json`.
pub fn write_report(out: &Path, report: &serde_json::Value) -> Result<()> {
    write_atomic(&out.join("report.json"), format!("{report:#}\n").as_bytes())?;
    Ok(())
}
