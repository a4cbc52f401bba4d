//! `write_sequence` output reads back exactly through the TUM reader.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_formats::tum;
use rvipe_formats::tum::{TumSequence, read_depth, read_rgb, read_u8, read_u16};
use rvipe_sim::{Image, SceneName, SimConfig, Simulator, write_sequence};
use std::path::PathBuf;

fn scratch(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("rvipe-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    p
}

#[test]
fn simulated_sequence_reads_back_exactly() {
    let dir = scratch("roundtrip");
    let config = SimConfig {
        width: 96,
        height: 72,
        frames: 8,
        seed: 3,
        ..SimConfig::new(SceneName::WalkingRpy)
    };
    let mut sim = Simulator::new(config).expect("config");
    write_sequence(&dir, &mut sim, 8, |_| {}).expect("written");

    let seq = TumSequence::open(&dir).expect("opens");
    let frames = seq.frames(0.02);
    assert_eq!(frames.len(), 8);
    let mut image = Image::new(96, 72);
    for (k, f) in frames.iter().enumerate() {
        let pose = sim.render(k, &mut image);
        assert_eq!(f.timestamp_s, sim.timestamp_us(k) as f64 / 1e6);
        // Poses are printed with round-trip precision: the same bits come back.
        let back = f.world_from_camera.expect("pose associated");
        assert_eq!(back.translation, pose.translation);
        let (q, p) = (back.quaternion_xyzw(), pose.quaternion_xyzw());
        for i in 0..4 {
            assert!((q[i] - p[i]).abs() < 1e-15, "quaternion {q:?} vs {p:?}");
        }
        let rgb = read_rgb(&f.rgb).expect("rgb");
        assert_eq!((rgb.width, rgb.height), (96, 72));
        assert_eq!(rgb.data, image.rgb);
        let depth = read_depth(f.depth.as_ref().expect("depth")).expect("depth png");
        for (d, truth) in depth.data.iter().zip(&image.depth_m) {
            assert_eq!(tum::encode_depth(*d), tum::encode_depth(*truth));
            assert!((d - truth).abs() <= 1e-4 + 1e-6 * truth);
        }
        let labels = read_u8(f.labels.as_ref().expect("labels")).expect("labels png");
        assert_eq!(labels.data, image.class_id);
        let inst_path = dir.join("instances").join(f.rgb.file_name().expect("name"));
        assert_eq!(
            read_u16(&inst_path).expect("instances").data,
            image.instance_id
        );
    }
    let classes: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("classes.json")).expect("classes"))
            .expect("json");
    assert_eq!(classes["simulated"], true);
    assert_eq!(classes["classes"][10]["name"], "person");
    let k: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.join("intrinsics_gt.json")).expect("intrinsics"),
    )
    .expect("json");
    assert_eq!(k["fx"].as_f64(), Some(sim.intrinsics().fx));
    assert_eq!(k["cy"].as_f64(), Some(sim.intrinsics().cy));
    std::fs::remove_dir_all(&dir).expect("cleanup");
}

#[test]
fn unreadable_inputs_are_errors_naming_the_file() {
    let dir = scratch("bad");
    std::fs::create_dir_all(&dir).expect("dir");
    let err = TumSequence::open(&dir).expect_err("no rgb.txt");
    assert!(err.to_string().contains("rgb.txt"), "{err}");
    std::fs::write(
        dir.join("rgb.txt"),
        "1.0 rgb/a.png\nnot-a-number rgb/b.png\n",
    )
    .expect("w");
    let err = TumSequence::open(&dir).expect_err("bad stamp");
    assert!(err.to_string().contains("rgb.txt:2"), "{err}");
    std::fs::write(dir.join("x.png"), b"not a png").expect("w");
    assert!(read_rgb(&dir.join("x.png")).is_err());
    std::fs::remove_dir_all(&dir).expect("cleanup");
}
