//! Bad input and interruptions as a user meets them: every one a clear error or a
//! counted skip, never a panic, never an earlier run's results lost.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_daemon::report::Report;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn rvipe(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_rvipe"))
        .args(args)
        .env("RVIPE_LOG", "error")
        .output()
        .expect("binary runs")
}

fn scratch(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("rvipe-robust-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

/// The command failed with one `error:` line and no panic; returns the line.
fn error_line(out: &Output) -> String {
    assert!(!out.status.success(), "expected failure");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("error:")).collect();
    assert_eq!(lines.len(), 1, "stderr: {err}");
    lines[0].to_string()
}

fn s(p: &Path) -> String {
    p.display().to_string()
}

fn report(out: &Path) -> Report {
    Report::read(out).unwrap()
}

fn lines(path: &Path) -> usize {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines().filter(|l| !l.starts_with('#')).count()
}

/// A simulated sequence of `frames` 160×120 frames in the TUM layout under `dir/seq`.
fn sequence(dir: &Path, frames: usize) -> PathBuf {
    let seq = dir.join("seq");
    let out = rvipe(&[
        "sim",
        "--scene",
        "static_xyz",
        "--frames",
        &frames.to_string(),
        "--width",
        "160",
        "--height",
        "120",
        "--out",
        &s(&seq),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    seq
}

/// A child process that a failing test does not leave running.
struct KillOnDrop(std::process::Child);

impl Drop for KillOnDrop {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

const RUN: [&str; 6] = [
    "run",
    "--features",
    "none",
    "--keyframe-flow",
    "0.5",
    "--save-every",
];

#[test]
fn numbers_out_of_range_are_one_error_line_not_a_panic() {
    let run = ["run", "--input", "sim:static_xyz", "--out", "x"];
    let mut cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec![
                "query",
                "--live",
                "p",
                "--text",
                "chair",
                "--timeout",
                "inf",
            ],
            "seconds",
        ),
        (vec!["stats", "--once", "inf"], "seconds"),
        (
            vec![
                "capture",
                "--input",
                "sim:static_xyz:320x240",
                "--rate",
                "1e-300",
            ],
            "frames per second",
        ),
        (vec!["backend", "--out", "x", "--idle-exit=-3"], "seconds"),
        (
            vec!["query", "--map", "x", "--text", "chair", "--threshold", "7"],
            "score",
        ),
        ([&run[..], &["--kernel", "huber:-1"]].concat(), "scale"),
    ];
    for voxel in ["--voxel=0", "--voxel=nan", "--voxel=inf", "--voxel=-1"] {
        cases.push(([&run[..], &[voxel]].concat(), "map units"));
    }
    for (args, says) in cases {
        let out = rvipe(&args);
        let line = error_line(&out);
        assert!(line.contains(says), "{args:?}: {line}");
        assert_eq!(out.status.code(), Some(2), "{args:?}");
    }
    assert!(
        !Path::new("x").exists(),
        "no output folder for refused arguments"
    );
}

#[test]
fn a_query_without_a_map_names_both_ways_and_never_overwrites_a_map_with_ply() {
    let line = error_line(&rvipe(&["query", "--text", "chair"]));
    assert!(line.contains("--map") && line.contains("--live"), "{line}");
    let dir = scratch("ply");
    let map = dir.join("map.bin");
    std::fs::write(&map, b"RVIPEMAP the run's map").unwrap();
    let line = error_line(&rvipe(&[
        "query",
        "--map",
        &s(&dir),
        "--text",
        "chair",
        "--ply",
        &s(&map),
    ]));
    assert!(line.contains("not a PLY file"), "{line}");
    assert_eq!(std::fs::read(&map).unwrap(), b"RVIPEMAP the run's map");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn tum_stamps_that_repeat_or_go_back_are_refused_with_their_line() {
    let dir = scratch("stamps");
    let seq = sequence(&dir, 3);
    let list = seq.join("rgb.txt");
    let text = std::fs::read_to_string(&list).unwrap();
    let mut rows: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
    rows.push(rows[1]);
    std::fs::write(&list, rows.join("\n")).unwrap();
    let input = format!("tum:{}", s(&seq));
    let line = error_line(&rvipe(&[
        "run",
        "--input",
        &input,
        "--out",
        &s(&dir.join("out")),
    ]));
    assert!(line.contains("not after") && line.contains(":4"), "{line}");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_corrupt_frame_is_skipped_and_counted_and_an_earlier_run_is_kept_or_refused() {
    let dir = scratch("corrupt");
    let seq = sequence(&dir, 40);
    let rgb = seq.join("rgb");
    let mut files: Vec<PathBuf> = std::fs::read_dir(&rgb)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    std::fs::write(&files[20], b"\x89PNG not really").unwrap();
    let input = format!("images:{}", s(&rgb));
    let out = dir.join("out");
    let run = |extra: &[&str]| {
        rvipe(
            &[
                &RUN[..],
                &["2", "--input", &input, "--out", &s(&out)],
                extra,
            ]
            .concat(),
        )
    };
    let first = run(&[]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let written = report(&out);
    assert_eq!(written.intake.skipped_frames, 1, "{written:?}");
    assert_eq!(written.frames, 39);
    assert!(written.complete);
    assert_eq!(
        lines(&out.join("trajectory.txt")),
        39,
        "every readable frame tracked"
    );
    // The same folder again: refused, the run untouched.
    let before = std::fs::read(out.join("trajectory.txt")).unwrap();
    let line = error_line(&run(&[]));
    assert!(
        line.contains("--resume") && line.contains("--force"),
        "{line}"
    );
    assert_eq!(std::fs::read(out.join("trajectory.txt")).unwrap(), before);
    // --resume keeps it as a segment; --force replaces the newest.
    assert!(run(&["--resume"]).status.success());
    assert_eq!(
        std::fs::read(out.join("segments/000/trajectory.txt")).unwrap(),
        before
    );
    assert!(out.join("segments/000/map.bin").exists());
    assert_eq!(
        report(&out).earlier_run_kept_in,
        Some(s(&out.join("segments/000")))
    );
    assert!(run(&["--force"]).status.success());
    assert!(!out.join("segments/001").exists());
    // Too many bad frames in a row end the run, with what was tracked before them written.
    for f in &files[25..] {
        std::fs::write(f, b"broken").unwrap();
    }
    let failed = run(&["--force", "--max-bad-frames", "5"]);
    let line = error_line(&failed);
    assert!(line.contains("6 unreadable frames in a row"), "{line}");
    assert_eq!(
        lines(&out.join("trajectory.txt")),
        24,
        "the frames before the error"
    );
    assert!(out.join("map.bin").exists() && out.join("intrinsics.json").exists());
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn an_interrupted_run_writes_everything_it_tracked() {
    let dir = scratch("sigint");
    let out = dir.join("out");
    let child = Command::new(env!("CARGO_BIN_EXE_rvipe"))
        .args(RUN)
        .args([
            "2",
            "--input",
            "sim:static_xyz:160x120",
            "--frames",
            "100000",
            "--out",
        ])
        .arg(&out)
        .env("RVIPE_LOG", "error")
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let mut child = KillOnDrop(child);
    // Mid-run: the report, intrinsics and trajectory are there before the end.
    let deadline = Instant::now() + Duration::from_secs(120);
    let written = ["report.json", "intrinsics.json", "keyframes.txt", "map.bin"];
    while !written.iter().all(|f| out.join(f).exists()) {
        assert!(
            Instant::now() < deadline,
            "not every output written mid-run"
        );
        std::thread::sleep(Duration::from_millis(100));
    }
    let running = report(&out);
    assert!(!running.complete);
    let kill = Command::new("kill")
        .args(["-INT", &child.0.id().to_string()])
        .status();
    assert!(kill.unwrap().success());
    let status = child.0.wait().unwrap();
    assert!(status.success(), "an interrupted run exits 0");
    let ended = report(&out);
    assert!(ended.complete);
    assert_eq!(ended.ended.as_deref(), Some("interrupted"));
    let frames = ended.frames;
    assert_eq!(
        lines(&out.join("trajectory.txt")),
        frames,
        "every frame tracked is written"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_full_disk_leaves_the_last_complete_files_and_no_temporaries() {
    // A 200 KiB tmpfs fills up within the run (needs root to mount; else skipped).
    let dir = scratch("full");
    let mounted = Command::new("mount")
        .args(["-t", "tmpfs", "-o", "size=200k", "tmpfs", &s(&dir)])
        .stderr(Stdio::null())
        .status()
        .is_ok_and(|st| st.success());
    if !mounted {
        eprintln!("skipped: cannot mount a tmpfs here (not root)");
        return;
    }
    let out = dir.join("out");
    let run = rvipe(
        &[
            &RUN[..],
            &[
                "1",
                "--input",
                "sim:static_xyz:160x120",
                "--frames",
                "150",
                "--out",
                &s(&out),
            ],
        ]
        .concat(),
    );
    let line = error_line(&run);
    assert!(line.contains("No space left"), "{line}");
    let names: Vec<String> = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(names.iter().all(|n| !n.ends_with(".tmp")), "{names:?}");
    let poses = rvipe_formats::tum::read_trajectory(&out.join("trajectory.txt")).unwrap();
    assert!(
        poses.len() > 30,
        "the last complete trajectory: {} poses",
        poses.len()
    );
    assert!(rvipe_daemon::map_files::load_map(&out.join("map.bin")).is_ok());
    assert!(Command::new("umount").arg(&dir).status().unwrap().success());
    let _ = std::fs::remove_dir_all(&dir);
}
