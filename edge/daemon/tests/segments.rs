//! Restarts never destroy a run: a restarted capture starts a new segment in the
//! backend (the stretch before it written and kept in `segments/NNN/`, never sorted
//! into the new one), and a backend restarted on its folder after `kill -9` keeps the
//! killed run's files there too.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{wait_exit, wait_for};

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const INPUT: &str = "sim:static_xyz:160x120";

fn rvipe(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rvipe"));
    c.args(args).stdout(Stdio::null()).stderr(Stdio::null());
    c
}

fn backend(prefix: &str, out: &Path) -> Child {
    rvipe(&["backend", "--prefix", prefix, "--input", INPUT])
        .args([
            "--keyframe-flow",
            "0.5",
            "--idle-exit",
            "4",
            "--save-every",
            "2",
        ])
        .args(["--mapping", "inline", "--out"])
        .arg(out)
        .spawn()
        .unwrap()
}

fn capture(prefix: &str, frames: &str) -> Child {
    rvipe(&["capture", "--prefix", prefix, "--input", INPUT])
        .args(["--rate", "20", "--frames", frames])
        .spawn()
        .unwrap()
}

/// Waits (60 s at most) until `path` exists.
fn wait_for_file(path: &Path) {
    let deadline = Instant::now() + Duration::from_secs(60);
    while !path.exists() {
        assert!(
            Instant::now() < deadline,
            "{} never written",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The stamps of `dir/trajectory.txt`, which must parse and increase.
fn stamps(dir: &Path) -> Vec<f64> {
    let t = rvipe_formats::tum::read_trajectory(&dir.join("trajectory.txt")).unwrap();
    let stamps: Vec<f64> = t.iter().map(|p| p.timestamp_s).collect();
    assert!(
        stamps.windows(2).all(|w| w[0] < w[1]),
        "{}: not increasing",
        dir.display()
    );
    stamps
}

#[test]
fn a_restarted_capture_or_backend_starts_a_segment_and_keeps_the_one_before() {
    let prefix = format!("rvipe-seg-{}", std::process::id());
    let out: PathBuf = std::env::temp_dir().join(&prefix);
    let _ = std::fs::remove_dir_all(&out);
    let mut back = backend(&prefix, &out);
    let mut inf = rvipe(&["infer", "--prefix", &prefix, "--features", "none"])
        .spawn()
        .unwrap();
    wait_for(&prefix, &["backend", "infer"]);
    // Two capture runs, one after the other: the second numbers its frames from 0.
    for _ in 0..2 {
        let mut cap = capture(&prefix, "40");
        assert!(wait_exit(&mut cap, 60).success());
        std::thread::sleep(Duration::from_millis(500));
    }
    assert!(wait_exit(&mut back, 60).success(), "idle exit");
    let first = stamps(&out.join("segments/000"));
    let second = stamps(&out);
    assert!(
        !first.is_empty() && first.len() <= 40,
        "{} frames",
        first.len()
    );
    assert!(
        !second.is_empty() && second.len() <= 40,
        "{} frames",
        second.len()
    );
    let report = rvipe_daemon::report::Report::read(&out).unwrap();
    assert_eq!(report.capture_restarts, 1, "{report:?}");
    assert!(report.complete);

    // A backend restarted on the folder keeps the finished run (segments/001), and one
    // killed mid-run keeps what it wrote (segments/002).
    let mut back = backend(&prefix, &out);
    wait_for_file(&out.join("segments/001/trajectory.txt"));
    let mut cap = capture(&prefix, "200");
    wait_for_file(&out.join("trajectory.txt"));
    back.kill().unwrap();
    back.wait().unwrap();
    let killed = stamps(&out);
    let mut back = backend(&prefix, &out);
    wait_for_file(&out.join("segments/002/trajectory.txt"));
    assert_eq!(
        stamps(&out.join("segments/002")),
        killed,
        "the killed run, as it was"
    );
    for c in [&mut cap, &mut back, &mut inf] {
        let _ = c.kill();
        let _ = c.wait();
    }
    let _ = std::fs::remove_dir_all(&out);
}
