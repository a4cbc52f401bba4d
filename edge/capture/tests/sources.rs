//! Every source yields what was written, and bad inputs are clear errors.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::{CaptureError, open};
use rvipe_formats::tum;
use rvipe_sim::{Image, SceneName, SimConfig, Simulator, write_sequence};
use std::path::PathBuf;

fn scratch(name: &str) -> PathBuf {
    let p = std::env::temp_dir().join(format!("rvipe-capture-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&p);
    std::fs::create_dir_all(&p).unwrap();
    p
}

#[test]
fn sim_source_is_the_simulator() {
    let mut source = open("sim:walking_rpy:96x72").unwrap();
    assert_eq!(source.frame_size(), (96, 72));
    let mut sim = Simulator::new(SimConfig {
        width: 96,
        height: 72,
        ..SimConfig::new(SceneName::WalkingRpy)
    })
    .unwrap();
    let mut image = Image::new(96, 72);
    let mut pixels = vec![0u8; 96 * 72 * 3];
    for k in 0..3 {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        sim.render(k, &mut image);
        assert_eq!(meta.seq, k as u64);
        assert_eq!(pixels, image.rgb);
    }
    assert!(matches!(
        source.next_frame(&mut pixels[1..]),
        Err(CaptureError::BadDestination { .. })
    ));
}

#[test]
fn tum_source_reads_a_written_sequence_in_order() {
    let dir = scratch("tum");
    let mut sim = Simulator::new(SimConfig {
        width: 64,
        height: 48,
        frames: 5,
        ..SimConfig::new(SceneName::StaticXyz)
    })
    .unwrap();
    write_sequence(&dir, &mut sim, 5, |_| {}).unwrap();
    // Only rgb.txt matters: a broken ground truth does not stop the source.
    std::fs::write(dir.join("groundtruth.txt"), "garbage\n").unwrap();
    let mut source = open(&format!("tum:{}", dir.display())).unwrap();
    let mut pixels = vec![0u8; 64 * 48 * 3];
    let mut image = Image::new(64, 48);
    for k in 0..5 {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        sim.render(k, &mut image);
        assert_eq!(pixels, image.rgb);
        assert!((meta.timestamp_s - sim.timestamp_us(k) as f64 * 1e-6).abs() < 1e-9);
    }
    assert!(source.next_frame(&mut pixels).unwrap().is_none());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_inputs_are_clear_errors() {
    assert!(matches!(open("webcam"), Err(CaptureError::BadSpec(_))));
    assert!(matches!(open("sim:kitchen"), Err(CaptureError::Sim(_))));
    assert!(matches!(
        open("sim:static_xyz:64by48"),
        Err(CaptureError::BadSpec(_))
    ));
    let empty = scratch("empty");
    let err = open(&format!("images:{}", empty.display())).unwrap_err();
    assert!(matches!(err, CaptureError::Empty(_)), "{err}");
    assert!(
        open("tum:/nonexistent/seq")
            .unwrap_err()
            .to_string()
            .contains("/nonexistent/seq")
    );
    // Mixed sizes: the second image differs from the first.
    let mixed = scratch("mixed");
    for (name, w) in [("a.png", 16), ("b.png", 20)] {
        let px = vec![100u8; w * 12 * 3];
        tum::write_png(
            &mixed.join(name),
            w,
            12,
            png::ColorType::Rgb,
            png::BitDepth::Eight,
            &px,
        )
        .unwrap();
    }
    let mut source = open(&format!("images:{}", mixed.display())).unwrap();
    let mut pixels = vec![0u8; 16 * 12 * 3];
    assert_eq!(source.next_frame(&mut pixels).unwrap().unwrap().seq, 0);
    let err = source.next_frame(&mut pixels).unwrap_err();
    assert!(
        err.to_string().contains("b.png") && err.to_string().contains("20×12"),
        "{err}"
    );
    std::fs::remove_dir_all(&empty).unwrap();
    std::fs::remove_dir_all(&mixed).unwrap();
}
