//! `--rerun`: a short run's recording and a query's, read back with rerun's own reader
//! (`rerun rrd print` of the `rerun-sdk` wheel that `scripts/setup.sh` installs).
#![cfg(feature = "viewer")]
#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{wait_exit, wait_for};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn rvipe() -> Command {
    Command::new(env!("CARGO_BIN_EXE_rvipe"))
}

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// Rows per entity path and the components each carries, as `rerun rrd print` lists
/// its chunks ("Chunk(…) with N rows (…) - /path - data columns: [A:b, …]").
#[derive(Debug, Default)]
struct Contents {
    rows: BTreeMap<String, usize>,
    columns: BTreeMap<String, Vec<String>>,
}

fn read_back(rrd: &Path) -> Contents {
    let reader = workspace().join(".data/py/bin/rerun");
    assert!(
        reader.exists(),
        "{} missing: run scripts/setup.sh --deps (installs rerun-sdk)",
        reader.display()
    );
    let out = Command::new(&reader)
        .args(["rrd", "print"])
        .arg(rrd)
        .env("RERUN_ANALYTICS", "false")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "rerun rrd print failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut contents = Contents::default();
    for line in String::from_utf8_lossy(&out.stdout).lines() {
        let Some(rest) = line.strip_prefix("Chunk(") else {
            continue;
        };
        let rows: usize = rest
            .split(" with ")
            .nth(1)
            .and_then(|r| r.split(' ').next())
            .and_then(|n| n.parse().ok())
            .unwrap_or_else(|| panic!("no row count in {line}"));
        let mut parts = rest.split(" - ");
        let path = parts.nth(1).unwrap_or_else(|| panic!("no path in {line}"));
        let columns = parts.next().unwrap_or_default();
        *contents.rows.entry(path.to_string()).or_default() += rows;
        contents
            .columns
            .entry(path.to_string())
            .or_default()
            .push(columns.to_string());
    }
    contents
}

fn has_column(c: &Contents, path: &str, column: &str) -> bool {
    c.columns
        .get(path)
        .is_some_and(|cols| cols.iter().any(|s| s.contains(column)))
}

#[test]
fn a_run_records_one_transform_per_frame_and_the_map() {
    let dir = std::env::temp_dir().join(format!("rvipe-viewer-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = dir.join("run");
    let rrd = dir.join("run.rrd");
    std::fs::create_dir_all(&dir).unwrap();
    let status = rvipe()
        .args(["run", "--input", "sim:static_xyz:320x240", "--frames", "40"])
        .args(["--keyframe-flow", "1", "--out"])
        .arg(&out)
        .arg("--rerun")
        .arg(&rrd)
        .status()
        .unwrap();
    assert!(status.success());
    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["viewer"]["recording"], rrd.display().to_string());
    assert_eq!(report["viewer"]["errors"], 0);
    let frames = report["frames"].as_u64().unwrap() as usize;
    let keyframes = report["keyframes"].as_u64().unwrap() as usize;
    assert_eq!(frames, 40);

    let c = read_back(&rrd);
    assert_eq!(c.rows.get("/world/camera"), Some(&frames), "{c:?}");
    assert!(has_column(&c, "/world/camera", "Transform3D"), "{c:?}");
    assert!(has_column(&c, "/world/camera/image", "Pinhole"), "{c:?}");
    assert!(has_column(&c, "/world/camera/image", "Image"), "{c:?}");
    assert_eq!(c.rows.get("/metrics/track_ms"), Some(&frames), "{c:?}");
    assert_eq!(c.rows.get("/metrics/keyframes"), Some(&frames), "{c:?}");
    assert!(has_column(&c, "/world/map", "Points3D:positions"), "{c:?}");
    assert!(has_column(&c, "/world/map", "Points3D:colors"), "{c:?}");
    assert!(
        has_column(&c, "/world/trajectory/estimate", "LineStrips3D"),
        "{c:?}"
    );
    assert!(
        has_column(&c, "/world/trajectory/ground_truth", "LineStrips3D"),
        "{c:?}"
    );
    assert!(keyframes >= 2, "{keyframes} keyframes");

    // The recording is an output like the rest: a second run does not replace it.
    let again = rvipe()
        .args([
            "run",
            "--input",
            "sim:static_xyz:320x240",
            "--frames",
            "5",
            "--out",
        ])
        .arg(dir.join("other"))
        .arg("--rerun")
        .arg(&rrd)
        .output()
        .unwrap();
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--force"));

    // A query over the run's map: voxels coloured by score and the hits as boxes.
    let query_rrd = dir.join("query.rrd");
    let q = rvipe()
        .args(["query", "--text", "where is the chair?", "--map"])
        .arg(&out)
        .arg("--rerun")
        .arg(&query_rrd)
        .output()
        .unwrap();
    assert!(q.status.success(), "{}", String::from_utf8_lossy(&q.stderr));
    let answer: serde_json::Value = serde_json::from_slice(&q.stdout).unwrap();
    let hits = answer["hits"].as_array().unwrap().len();
    let c = read_back(&query_rrd);
    assert!(has_column(&c, "/world/map", "Points3D:colors"), "{c:?}");
    if hits > 0 {
        assert!(has_column(&c, "/world/query/hits", "Boxes3D"), "{c:?}");
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_backend_records_every_frame_it_poses() {
    let dir = std::env::temp_dir().join(format!("rvipe-viewer-backend-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (out, rrd) = (dir.join("out"), dir.join("backend.rrd"));
    let prefix = format!("rvipe-viewer-{}", std::process::id());
    let quiet = |mut c: Command| {
        c.stdout(Stdio::null()).stderr(Stdio::null());
        c.spawn().unwrap()
    };
    let mut backend = rvipe();
    backend
        .args(["backend", "--prefix", &prefix, "--keyframe-flow", "1"])
        .args([
            "--input",
            "sim:static_xyz:320x240",
            "--idle-exit",
            "3",
            "--out",
        ])
        .arg(&out)
        .arg("--rerun")
        .arg(&rrd);
    let mut backend = quiet(backend);
    let mut infer = rvipe();
    infer.args(["infer", "--prefix", &prefix, "--features", "descriptor"]);
    let mut infer = quiet(infer);
    wait_for(&prefix, &["backend", "infer"]);
    let mut capture = rvipe();
    capture
        .args([
            "capture",
            "--prefix",
            &prefix,
            "--input",
            "sim:static_xyz:320x240",
        ])
        .args(["--rate", "10", "--frames", "40"]);
    let mut capture = quiet(capture);
    assert!(wait_exit(&mut capture, 60).success());
    assert!(wait_exit(&mut backend, 120).success());
    let _ = infer.kill();
    let _ = infer.wait();

    let report: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["viewer"]["recording"], rrd.display().to_string());
    let frames = report["frames"].as_u64().unwrap() as usize;
    assert!(frames >= 30, "{frames} frames posed");
    let c = read_back(&rrd);
    assert_eq!(c.rows.get("/world/camera"), Some(&frames), "{c:?}");
    assert!(has_column(&c, "/world/camera/image", "Pinhole"), "{c:?}");
    assert!(has_column(&c, "/world/camera/image", "Image"), "{c:?}");
    assert!(has_column(&c, "/world/map", "Points3D:positions"), "{c:?}");
    assert!(
        has_column(&c, "/world/trajectory/ground_truth", "LineStrips3D"),
        "{c:?}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn a_run_streams_to_a_listening_viewer() {
    let dir = std::env::temp_dir().join(format!("rvipe-viewer-live-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let saved = dir.join("received.rrd");
    // A free loopback port for rerun's own server, which saves what it receives.
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let mut server = Command::new(workspace().join(".data/py/bin/rerun"))
        .args(["--port", &port.to_string(), "--save"])
        .arg(&saved)
        .env("RERUN_ANALYTICS", "false")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("rerun-sdk: run scripts/setup.sh --deps");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(30);
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            std::time::Instant::now() < deadline,
            "rerun's server did not listen"
        );
        std::thread::sleep(std::time::Duration::from_millis(100));
    }
    let addr = format!("rerun+http://127.0.0.1:{port}/proxy");
    let status = rvipe()
        .args(["run", "--input", "sim:static_xyz:320x240", "--frames", "20"])
        .args(["--keyframe-flow", "1", "--rerun-connect", &addr, "--out"])
        .arg(dir.join("run"))
        .status()
        .unwrap();
    assert!(status.success());
    // The server writes what it received when interrupted.
    let interrupted = Command::new("kill")
        .args(["-INT", &server.id().to_string()])
        .status()
        .unwrap();
    assert!(interrupted.success());
    wait_exit(&mut server, 20);
    let c = read_back(&saved);
    assert_eq!(c.rows.get("/world/camera"), Some(&20), "{c:?}");
    std::fs::remove_dir_all(&dir).ok();
}
