//! The dynamic-region signal end to end: `rvipe run` on a board carrying a photo that
//! slides through the view from the first frame, the user's path (built-in descriptor,
//! the true intrinsics given); with the signal, the board is excluded and the camera
//! tracked, without it the board pulls the estimate.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_daemon::report::Report;
use rvipe_eval::{Alignment, evaluate};
use std::path::{Path, PathBuf};
use std::process::Command;

fn scratch(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("rvipe-dynamic-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

/// `rvipe run` on the occluder scene with `ba.dynamic_cells` as given; its report and ATE.
fn run(dir: &Path, dynamic: bool) -> (Report, f64) {
    let out = dir.join(if dynamic { "on" } else { "off" });
    std::fs::create_dir_all(dir).unwrap();
    let config = dir.join(format!("{dynamic}.toml"));
    std::fs::write(
        &config,
        format!("[tracker.ba]\ndynamic_cells = {dynamic}\n"),
    )
    .unwrap();
    let k = rvipe_sim::true_intrinsics(640, 480);
    let run = Command::new(env!("CARGO_BIN_EXE_rvipe"))
        .args([
            "run",
            "--input",
            "sim:occluder_xyz:seed=1",
            "--frames",
            "60",
        ])
        .args(["--features", "descriptor", "--debug-masks"])
        .args([
            "--intrinsics",
            &format!("{},{},{},{}", k.fx, k.fy, k.cx, k.cy),
        ])
        .arg("--config")
        .arg(&config)
        .arg("--out")
        .arg(&out)
        .output()
        .expect("binary runs");
    assert!(
        run.status.success(),
        "{}",
        String::from_utf8_lossy(&run.stderr)
    );
    let gt = rvipe_formats::tum::read_trajectory(&out.join("groundtruth.txt")).unwrap();
    let est = rvipe_formats::tum::read_trajectory(&out.join("trajectory.txt")).unwrap();
    let ate = evaluate(&gt, &est, Alignment::Sim3, 1e-4)
        .unwrap()
        .ate_m
        .rmse;
    (Report::read(&out).unwrap(), ate)
}

#[test]
fn the_signal_keeps_a_sliding_board_out_and_writes_its_masks() {
    let dir = scratch("occluder");
    let (off, ate_off) = run(&dir, false);
    let (on, ate_on) = run(&dir, true);
    assert!(off.dynamic.is_none());
    let d = on.dynamic.expect("a signal");
    // The board covers about a quarter of the view.
    assert!(
        (0.05..0.5).contains(&d.excluded_share),
        "excluded {}",
        d.excluded_share
    );
    let masks = std::fs::read_dir(dir.join("on/masks")).unwrap().count();
    assert!(masks > 0 && masks == d.masks_written && d.masks_written == d.keyframes);
    let png = rvipe_formats::tum::read_u8(
        &std::fs::read_dir(dir.join("on/masks"))
            .unwrap()
            .next()
            .unwrap()
            .unwrap()
            .path(),
    )
    .unwrap();
    assert_eq!((png.width, png.height), (640, 480));
    assert!(
        ate_on < 0.2 * ate_off && ate_on < 0.005,
        "ATE with the signal {ate_on} m, without {ate_off} m"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
