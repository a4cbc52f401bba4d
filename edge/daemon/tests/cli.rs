//! The `rvipe` binary: outputs, and one clear error line with a non-zero exit for bad
//! arguments and unreadable paths.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_daemon::report::Report;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn rvipe(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rvipe"))
        .args(args)
        .output()
        .expect("binary runs")
}

fn scratch(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("rvipe-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

/// Fails unless the command failed with exactly one `error:` line on stderr and nothing
/// on stdout; returns that line.
fn one_error_line(out: &Output) -> String {
    assert!(!out.status.success(), "expected failure");
    let err = String::from_utf8_lossy(&out.stderr);
    let lines: Vec<&str> = err.lines().collect();
    assert_eq!(lines.len(), 1, "stderr: {err}");
    assert!(lines[0].starts_with("error:"), "stderr: {err}");
    assert!(!err.contains("panicked"));
    assert!(out.stdout.is_empty());
    lines[0].to_string()
}

fn evo_data(name: &str) -> String {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data/evo")
        .join(name)
        .display()
        .to_string()
}

#[test]
fn bad_arguments_give_one_error_line() {
    for args in [
        vec!["sim", "--frames", "ten", "--out", "x"],
        vec!["sim", "--no-such-flag"],
        vec!["eval", "ate", "--gt", "a.txt"],
        vec!["eval", "ate", "--gt", "a", "--est", "b", "--align", "sim4"],
        vec!["frobnicate"],
    ] {
        let out = rvipe(&args);
        one_error_line(&out);
        assert_eq!(out.status.code(), Some(2), "{args:?}");
    }
}

#[test]
fn bad_values_and_unreadable_paths_give_one_error_line() {
    let dir = scratch("bad");
    let d = dir.display().to_string();
    let line = one_error_line(&rvipe(&["sim", "--scene", "kitchen", "--out", &d]));
    assert!(line.contains("unknown scene 'kitchen'"), "{line}");
    let line = one_error_line(&rvipe(&["sim", "--width", "3", "--out", &d]));
    assert!(line.contains("image size"), "{line}");
    let line = one_error_line(&rvipe(&["run", "--input", "webcam", "--out", &d]));
    assert!(line.contains("unknown input 'webcam'"), "{line}");
    let line = one_error_line(&rvipe(&[
        "run",
        "--input",
        "tum:/nonexistent/seq",
        "--out",
        &d,
    ]));
    assert!(line.contains("/nonexistent/seq"), "{line}");
    let line = one_error_line(&rvipe(&[
        "run",
        "--input",
        "sim:static_xyz:64x48",
        "--kernel",
        "fancy",
        "--out",
        &d,
    ]));
    assert!(line.contains("unknown kernel 'fancy'"), "{line}");
    let line = one_error_line(&rvipe(&[
        "run",
        "--input",
        "sim:static_xyz:64x48",
        "--depth-prior",
        "lidar",
        "--out",
        &d,
    ]));
    assert!(line.contains("unknown depth prior 'lidar'"), "{line}");
    for (bad, says) in [
        ("500,500,320", "four numbers"),
        ("a,1,2,3", "expected fx,fy,cx,cy"),
        ("0,500,320,240", "positive"),
    ] {
        let line = one_error_line(&rvipe(&[
            "run",
            "--input",
            "sim:static_xyz:64x48",
            "--intrinsics",
            bad,
            "--out",
            &d,
        ]));
        assert!(
            line.contains("--intrinsics") && line.contains(says),
            "{line}"
        );
    }
    let line = one_error_line(&rvipe(&[
        "eval",
        "ate",
        "--gt",
        "/nonexistent/gt.txt",
        "--est",
        "x",
    ]));
    assert!(line.contains("/nonexistent/gt.txt"), "{line}");
    std::fs::create_dir_all(&dir).expect("dir");
    let bad = dir.join("bad.txt");
    std::fs::write(&bad, "1.0 0 0 0\n").expect("write");
    let gt = evo_data("gt.txt");
    let line = one_error_line(&rvipe(&[
        "eval",
        "ate",
        "--gt",
        &gt,
        "--est",
        &bad.display().to_string(),
    ]));
    assert!(
        line.contains("bad.txt:1") && line.contains("expected 8 fields"),
        "{line}"
    );
    // A file where a folder must be created.
    let blocked = dir.join("file");
    std::fs::write(&blocked, "x").expect("write");
    let line = one_error_line(&rvipe(&[
        "sim",
        "--frames",
        "1",
        "--width",
        "32",
        "--height",
        "32",
        "--out",
        &blocked.join("seq").display().to_string(),
    ]));
    assert!(line.contains("cannot create output folder"), "{line}");
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

#[test]
fn eval_ate_prints_the_evo_figures_as_json() {
    let out = rvipe(&[
        "eval",
        "ate",
        "--gt",
        &evo_data("gt.txt"),
        "--est",
        &evo_data("est.txt"),
        "--align",
        "sim3",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).expect("utf8");
    let v: serde_json::Value = serde_json::from_str(text.trim()).expect("one JSON object");
    for key in [
        "ate_rmse_m",
        "ate_mean_m",
        "ate_median_m",
        "ate_max_m",
        "rpe_trans_m",
        "rpe_rot_deg",
        "rotation_drift_max_deg",
        "rotation_drift_rmse_deg",
        "pairs",
        "scale",
    ] {
        assert!(v.get(key).is_some(), "missing {key}");
    }
    // evo 1.38.1: `evo_ape tum gt.txt est.txt -as --t_max_diff 0.02` → rmse 0.025965020161191052
    let rmse = v["ate_rmse_m"].as_f64().expect("number");
    assert!((rmse - 0.025965020161191052).abs() < 1e-6, "{rmse}");
    assert_eq!(v["pairs"], 129);
}

#[test]
fn sim_writes_a_sequence_and_its_ground_truth_evaluates_to_zero() {
    let dir = scratch("sim");
    let d = dir.display().to_string();
    let out = rvipe(&[
        "sim",
        "--scene",
        "sitting_xyz",
        "--frames",
        "4",
        "--width",
        "64",
        "--height",
        "48",
        "--out",
        &d,
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    for f in [
        "rgb.txt",
        "depth.txt",
        "groundtruth.txt",
        "classes.json",
        "intrinsics_gt.json",
    ] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    assert_eq!(std::fs::read_dir(dir.join("rgb")).expect("rgb").count(), 4);
    let gt = dir.join("groundtruth.txt").display().to_string();
    let out = rvipe(&["eval", "ate", "--gt", &gt, "--est", &gt, "--align", "se3"]);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    assert!(v["ate_rmse_m"].as_f64().expect("number") < 1e-12);
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

/// Runs `rvipe ARGS`, which must succeed, and reads the report it wrote into `out`.
#[test]
fn an_input_too_short_to_track_is_a_clear_error_that_keeps_the_outputs() {
    // 10 frames of a slowly moving camera: one keyframe, nothing to initialise on.
    let dir = scratch("short");
    let out = Command::new(env!("CARGO_BIN_EXE_rvipe"))
        .args(["run", "--input", "sim:static_xyz:160x120", "--frames", "10"])
        .arg("--out")
        .arg(&dir)
        .env("RVIPE_LOG", "error")
        .output()
        .expect("binary runs");
    let line = one_error_line(&out);
    assert!(
        line.contains("too short to track") && line.contains("10 frames made 1 keyframe"),
        "{line}"
    );
    let tracking = Report::read(&dir).unwrap().tracking.expect("a tracker");
    assert!(!tracking.initialised);
    assert_eq!(tracking.poses, 10);
    assert!(dir.join("trajectory.txt").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}

fn run_report(args: &[&str], out: &Path) -> Report {
    let run = rvipe(args);
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    Report::read(out).unwrap()
}

/// `dir/models.toml` (`dir` created) naming the tiny model `file` (64×48 input,
/// `scripts/models.py`) for `role`, with the role's `rest` lines.
fn tiny_manifest(dir: &Path, role: &str, file: &str, rest: &str) -> PathBuf {
    let model = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../.models/tiny")
        .join(file);
    assert!(
        model.is_file(),
        "tiny models missing: bash scripts/setup.sh --deps"
    );
    std::fs::create_dir_all(dir).unwrap();
    let manifest = dir.join("models.toml");
    let text = format!(
        "[{role}]\nfile = \"{}\"\ninput_size = [64, 48]\n{rest}",
        model.display()
    );
    std::fs::write(&manifest, text).unwrap();
    manifest
}

#[test]
fn a_depth_model_gives_the_keyframes_their_priors() {
    let dir = scratch("depth");
    let manifest = tiny_manifest(&dir, "depth", "depth.onnx", "kind = \"inverse\"\n");
    let out = dir.join("out");
    let (m, o) = (manifest.display().to_string(), out.display().to_string());
    let args = [
        "run",
        "--input",
        "sim:static_xyz:160x120",
        "--frames",
        "60",
        "--features",
        "none",
        "--keyframe-flow",
        "0.5",
        "--depth-prior",
        "model",
    ];
    let report_of = |args: &[&str]| run_report(args, &out);
    let report = report_of(&[&args[..], &["--models", &m, "--out", &o]].concat());
    assert_eq!(report.depth_prior.as_deref(), Some("model (inverse)"));
    let tracking = report.tracking.as_ref().expect("a tracker");
    assert_eq!(tracking.counts.prior_failures, 0);
    assert_eq!(tracking.poses, 60, "every frame has a pose");
    // An inverse-depth model leaves the map's scale free: its voxels are a fraction of
    // the first keyframe's depth.
    let voxel = |report: &Report| report.map.as_ref().expect("map").voxel_size;
    assert_ne!(voxel(&report), 0.05);
    // Without a manifest naming a depth model: a clear error, no run.
    let run = rvipe(&[&args[..], &["--out", &o]].concat());
    assert!(!run.status.success());
    assert!(String::from_utf8_lossy(&run.stderr).contains("needs a manifest with [depth]"));
    // The metric oracle holds the map at metric scale: 5 cm voxels, as the ground truth.
    let report =
        report_of(&[&args[..args.len() - 1], &["oracle", "--out", &o, "--force"]].concat());
    assert_eq!(
        report.depth_prior.as_deref(),
        Some("SIMULATED oracle depth (metric)")
    );
    assert_eq!(voxel(&report), 0.05);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_intrinsics_model_seeds_the_focal_length_and_the_principal_point() {
    // The tiny model answers (fx/W, fy/H, cx/W, cy/H) = (0.8, 1.1, 0.52, 0.47) for any
    // image (scripts/models.py).
    let dir = scratch("intrinsics");
    let rest = "mean = [0.5, 0.5, 0.5]\nstd = [0.25, 0.25, 0.25]\nkind = \"normalised\"\n";
    let manifest = tiny_manifest(&dir, "intrinsics", "intrinsics.onnx", rest);
    let out = dir.join("out");
    let (m, o) = (manifest.display().to_string(), out.display().to_string());
    let report = run_report(
        &[
            "run",
            "--input",
            "sim:static_xyz:160x120",
            "--frames",
            "40",
            "--features",
            "none",
            "--keyframe-flow",
            "0.5",
            "--models",
            &m,
            "--out",
            &o,
        ],
        &out,
    );
    let fov = report.intrinsics.seeded_fov_deg.expect("seeded");
    assert!(
        (fov - 2.0 * 0.625f64.atan().to_degrees()).abs() < 1e-3,
        "{fov}"
    );
    let [cx, cy] = report.intrinsics.seeded_principal_point.expect("seeded");
    assert!(
        (cx - 83.2).abs() < 1e-3 && (cy - 56.4).abs() < 1e-3,
        "{cx}, {cy}"
    );
    assert!(
        report.intrinsics.focal_sweep.is_none(),
        "no sweep: {:?}",
        report.intrinsics.focal_sweep
    );
    // The run keeps them: nothing refines a principal point the sweep did not find.
    let k: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("intrinsics.json")).unwrap()).unwrap();
    assert!((k["cx"].as_f64().unwrap() - cx).abs() < 1e-9, "{k}");
    assert!((k["cy"].as_f64().unwrap() - cy).abs() < 1e-9, "{k}");
    assert!((k["fx"].as_f64().unwrap() - 128.0).abs() < 1e-3, "{k}");
    assert!((k["fy"].as_f64().unwrap() - 132.0).abs() < 1e-3, "{k}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_map_keeps_to_its_voxel_budget() {
    let dir = scratch("budget");
    let report_of = |budget: &str| -> Report {
        let out = dir.join(budget);
        let args = [
            "run",
            "--input",
            "sim:walking_xyz:160x120",
            "--frames",
            "60",
            "--features",
            "none",
            "--keyframe-flow",
            "0.5",
            "--map-max-voxels",
            budget,
            "--out",
            &out.display().to_string(),
        ];
        run_report(&args, &out)
    };
    let free = report_of("0");
    let all = free.map.as_ref().expect("a map").voxels;
    assert_eq!(free.map.as_ref().unwrap().dropped_voxels.over_budget, 0);
    let budget = all / 2;
    let bounded = report_of(&budget.to_string());
    let bounded = bounded.map.expect("a map");
    let kept = bounded.voxels;
    assert!(
        kept <= budget && kept > 0,
        "{kept} voxels for a budget of {budget}"
    );
    assert!(bounded.dropped_voxels.over_budget > 0);
    let _ = std::fs::remove_dir_all(&dir);
}
