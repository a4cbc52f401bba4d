//! The edge daemon as three processes (`rvipe capture | infer | backend`) on a
//! simulated stream: poses arrive, the trajectory matches the single-process run,
//! every frame is accounted for; a SIGKILLed inference process is restarted without
//! restarting the others; malformed messages from a rogue publisher are rejected and
//! counted; SIGTERM drains and exits cleanly.

#![allow(clippy::unwrap_used, clippy::expect_used)]

mod common;
use common::{wait_exit, wait_for};

use rvipe_daemon::report::Report;
use rvipe_eval::{Alignment, evaluate};
use rvipe_ipc::shm::{ShmFeaturesPublisher, ShmMessageSubscriber, SliceServiceConfig};
use rvipe_ipc::{FeaturesHeader, Header, MessageSubscriber, PoseMessage, feature_status};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const INPUT: &str = "sim:static_xyz:320x240";

fn rvipe(args: &[&str]) -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_rvipe"));
    c.args(args).stdout(Stdio::null()).stderr(Stdio::null());
    c
}

fn temp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("rvipe-3p-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// The backend; `ba_budget_ms` "0" runs every BA iteration (the single process's
/// result is only reproducible without a time box, whose cuts depend on the machine).
fn backend(prefix: &str, out: &Path, idle_exit: &str, ba_budget_ms: &str) -> Child {
    rvipe(&[
        "backend",
        "--prefix",
        prefix,
        "--input",
        INPUT,
        "--keyframe-flow",
        "1",
    ])
    .args(["--idle-exit", idle_exit, "--save-every", "2"])
    .args(["--ba-budget-ms", ba_budget_ms, "--out"])
    .arg(out)
    .spawn()
    .unwrap()
}

fn infer(prefix: &str, models: Option<&Path>) -> Child {
    let mut c = rvipe(&["infer", "--prefix", prefix, "--features", "descriptor"]);
    if let Some(m) = models {
        c.arg("--models").arg(m);
    }
    c.spawn().unwrap()
}

/// A manifest naming the SIMULATED intrinsics model (the simulator's true camera for
/// any image, `scripts/models.py`), written into `dir`.
fn sim_intrinsics_manifest(dir: &Path) -> PathBuf {
    let model =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../.models/tiny/sim_intrinsics.onnx");
    assert!(
        model.is_file(),
        "tiny models missing: bash scripts/setup.sh --deps"
    );
    std::fs::create_dir_all(dir).unwrap();
    let manifest = dir.join("models.toml");
    std::fs::write(
        &manifest,
        format!(
            "[intrinsics]\nfile = \"{}\"\ninput_size = [64, 48]\nkind = \"normalised\"\n",
            model.display()
        ),
    )
    .unwrap();
    manifest
}

fn terminate(child: &mut Child) -> std::process::ExitStatus {
    let ok = Command::new("kill")
        .args(["-TERM", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
    wait_exit(child, 20)
}

fn ate(out: &Path) -> (f64, usize) {
    let gt = rvipe_formats::tum::read_trajectory(&out.join("groundtruth.txt")).unwrap();
    let est = rvipe_formats::tum::read_trajectory(&out.join("trajectory.txt")).unwrap();
    let e = evaluate(&gt, &est, Alignment::Sim3, 1e-6).unwrap();
    (e.ate_m.rmse, est.len())
}

fn report(out: &Path) -> Report {
    Report::read(out).unwrap()
}

#[test]
fn three_processes_track_like_one() {
    let prefix = format!("rvipe-3p-{}-match", std::process::id());
    let (out, single) = (temp("match"), temp("single"));
    let frames = 90;
    let mut poses = ShmMessageSubscriber::<PoseMessage>::create(&prefix).unwrap();
    // Any start order: the consumers first here, so that no frame is lost.
    let mut back = backend(&prefix, &out, "4", "0");
    // The inference stage runs the intrinsics model on its first frame; the backend
    // starts its tracker from it (as `rvipe run --models` below).
    let manifest_dir = temp("manifest");
    let manifest = sim_intrinsics_manifest(&manifest_dir);
    let mut inf = infer(&prefix, Some(&manifest));
    wait_for(&prefix, &["backend", "infer"]);
    let mut cap = rvipe(&[
        "capture", "--prefix", &prefix, "--input", INPUT, "--rate", "5",
    ])
    .args(["--frames", &frames.to_string()])
    .spawn()
    .unwrap();
    let mut received = Vec::new();
    while back.try_wait().unwrap().is_none() {
        poses.drain(&mut |p| received.push(*p)).unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    poses.drain(&mut |p| received.push(*p)).unwrap();
    assert!(wait_exit(&mut cap, 10).success());
    assert!(terminate(&mut inf).success(), "infer drains on SIGTERM");
    let r = report(&out);
    let processed = r.frames as u64;
    let accounted = processed + r.intake.dropped_frames + r.intake.skipped_stale;
    eprintln!("three processes: {r:#?}");
    assert_eq!(accounted, frames, "every frame processed or counted");
    // The keyframe work ran on the mapping thread and committed every frame.
    let mapping = r.mapping_thread.as_ref().expect("a mapping thread");
    assert_eq!(mapping.dropped_frames, 0, "{r:?}");
    assert_eq!(mapping.errors, 0, "{r:?}");
    // The pose subscriber holds 16: a slow test thread may lose some, never most.
    assert!(
        received.len() as u64 >= processed / 2,
        "{} poses of {processed}",
        received.len()
    );
    assert!(
        received.windows(2).all(|w| w[0].seq < w[1].seq),
        "poses in order"
    );
    assert!(received.iter().any(|p| p.keyframe >= 0));

    let status = rvipe(&[
        "run",
        "--input",
        INPUT,
        "--features",
        "descriptor",
        "--keyframe-flow",
        "1",
    ])
    .args(["--frames", &frames.to_string(), "--models"])
    .arg(&manifest)
    .arg("--out")
    .arg(&single)
    .status()
    .unwrap();
    assert!(status.success());
    // Both took the model's principal point (the truth's within half a pixel: 164.3,
    // 114.7 at 320×240) and kept it.
    for r in [&r, &report(&single)] {
        let pp = r.intrinsics.seeded_principal_point.expect("seeded");
        let [cx, cy] = pp;
        assert!(
            (cx - 164.3).abs() < 0.5 && (cy - 114.7).abs() < 0.5,
            "{pp:?}"
        );
    }
    for d in [&out, &single] {
        let k: serde_json::Value =
            serde_json::from_slice(&std::fs::read(d.join("intrinsics.json")).unwrap()).unwrap();
        assert!((k["cx"].as_f64().unwrap() - 164.3).abs() < 0.5, "{k}");
        assert!((k["fy"].as_f64().unwrap() - 269.6).abs() < 0.01, "{k}");
    }
    let ((a3, k3), (a1, k1)) = (ate(&out), ate(&single));
    eprintln!("ATE sim3: three processes {a3:.4} m ({k3} keyframes), one {a1:.4} m ({k1})");
    assert!(
        k3 >= 6 && a3 < 0.02,
        "three-process ATE {a3} over {k3} keyframes"
    );
    assert!((a3 - a1).abs() < 0.005, "{a3} vs {a1}");
    if r.intake.dropped_frames == 0 && r.intake.skipped_stale == 0 {
        // The same frames in: the same keyframes out.
        assert_eq!(k3, k1);
    }
    for d in [out, single, manifest_dir] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_killed_inference_process_is_restarted_alone_and_garbage_is_counted() {
    let prefix = format!("rvipe-3p-{}-kill", std::process::id());
    let out = temp("kill");
    let mut poses = ShmMessageSubscriber::<PoseMessage>::create(&prefix).unwrap();
    // A 1 ms time box: every keyframe after the warm-up runs one refresh and one GN
    // iteration only, and the trajectory stays valid.
    let mut back = backend(&prefix, &out, "6", "1");
    let mut inf = infer(&prefix, None);
    wait_for(&prefix, &["backend", "infer"]);
    let mut cap = rvipe(&[
        "capture", "--prefix", &prefix, "--input", INPUT, "--rate", "8",
    ])
    .args(["--frames", "160"])
    .spawn()
    .unwrap();
    let newest = |poses: &mut ShmMessageSubscriber<PoseMessage>, last: &mut u64| {
        poses.drain(&mut |p| *last = (*last).max(p.seq)).unwrap();
    };
    let mut last = 0;
    let deadline = Instant::now() + Duration::from_secs(60);
    while last < 30 {
        assert!(Instant::now() < deadline, "no poses");
        newest(&mut poses, &mut last);
        std::thread::sleep(Duration::from_millis(20));
    }
    inf.kill().unwrap(); // SIGKILL
    inf.wait().unwrap();
    let killed_at = last;
    // While inference is gone the backend's files stay valid.
    std::thread::sleep(Duration::from_millis(500));
    assert!(rvipe_formats::tum::read_trajectory(&out.join("trajectory.txt")).is_ok());

    // A rogue publisher on the features service: wrong lengths, nonsense fields.
    let probe = FeaturesHeader {
        width: 320,
        height: 240,
        dim: 40,
        status: feature_status::OK,
        ..Default::default()
    };
    let mut rogue = ShmFeaturesPublisher::create(
        &prefix,
        SliceServiceConfig {
            max_len: probe.payload_len(),
            subscriber_buffer: 4,
            max_ports: 4,
        },
    )
    .unwrap();
    rogue
        .publish_unchecked(
            FeaturesHeader {
                seq: 1_000_000,
                ..probe
            },
            17,
            &mut |p| p.fill(f32::NAN),
        )
        .unwrap();
    rogue
        .publish_unchecked(
            FeaturesHeader {
                seq: 1_000_001,
                status: 9,
                ..probe
            },
            probe.payload_len(),
            &mut |_| {},
        )
        .unwrap();
    rogue
        .publish_unchecked(
            FeaturesHeader {
                seq: 1_000_002,
                width: 4,
                ..probe
            },
            probe.payload_len(),
            &mut |_| {},
        )
        .unwrap();

    let mut inf = infer(&prefix, None);
    let deadline = Instant::now() + Duration::from_secs(60);
    while last < killed_at + 20 {
        assert!(
            Instant::now() < deadline,
            "poses did not resume after the restart ({last})"
        );
        newest(&mut poses, &mut last);
        std::thread::sleep(Duration::from_millis(20));
    }
    // Held until the backend has tracked frames since: a publisher gone before its
    // subscriber polled takes its messages with it (a busy machine lost all three).
    drop(rogue);
    assert!(wait_exit(&mut cap, 60).success());
    assert!(wait_exit(&mut back, 60).success());
    assert!(terminate(&mut inf).success());
    let r = report(&out);
    eprintln!("after the restart: {r:#?}");
    assert_eq!(r.intake.rejected, 3, "the rogue's three messages");
    assert!(
        r.intake.dropped_frames > 0,
        "frames lost while inference was down are counted"
    );
    assert!(r.frames as u64 > killed_at + 20);
    assert!(
        rvipe_formats::tum::read_trajectory(&out.join("trajectory.txt"))
            .unwrap()
            .len()
            >= 6
    );
    assert!(out.join("map.bin").exists());
    let cut = r
        .tracking
        .as_ref()
        .expect("a tracker")
        .counts
        .ba_cut_keyframes;
    let keyframes = r.keyframes;
    assert!(
        cut > 0 && cut < keyframes,
        "{cut} of {keyframes} keyframes cut"
    );
    let _ = std::fs::remove_dir_all(out);
}
