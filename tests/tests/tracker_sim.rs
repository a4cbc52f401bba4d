//! The tracking loop on a short simulated sequence: calibration-free, monocular.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_capture::FrameSource;
use rvipe_sim::{SceneName, SimConfig};
use rvipe_slam::eval::{Alignment, evaluate};
use rvipe_slam::tracker::{Tracker, TrackerConfig};

#[test]
fn tracks_static_xyz_from_no_calibration() {
    let (w, h) = (320, 240);
    let config = SimConfig {
        width: w,
        height: h,
        ..SimConfig::new(SceneName::StaticXyz)
    };
    let mut source = rvipe_capture::SimSource::new(config).unwrap();
    let sim = rvipe_sim::Simulator::new(config).unwrap();
    // A quarter-size image moves half as many grid pixels: a lower keyframe threshold.
    let mut tracker = Tracker::new(
        TrackerConfig {
            keyframe_flow: 1.0,
            motion_stride: 1,
            ..TrackerConfig::default()
        },
        w,
        h,
    );
    let mut pixels = vec![0u8; 3 * w * h];
    let mut truth = Vec::new();
    // Keyframe features: the built-in descriptor, except a NaN-filled one and a
    // wrong-sized one, which must be counted and skipped, not break tracking.
    let mut asked = 0usize;
    let mut pyramid = rvipe_slam::flow::GrayPyramid::new();
    let mut retired = Vec::new();
    for k in 0..120 {
        let meta = source.next_frame(&mut pixels).unwrap().unwrap();
        let frame = pixels.clone();
        let mut features = |out: &mut Vec<f32>| -> Result<usize, String> {
            asked += 1;
            let dim = rvipe_slam::descriptor::DESCRIPTOR_DIM;
            out.resize((w / 8) * (h / 8) * dim, 0.0);
            pyramid.build(&frame, w, h, 1).map_err(|e| e.to_string())?;
            rvipe_slam::descriptor::describe(&frame, &pyramid.levels[0], 8, out)
                .map_err(|e| e.to_string())?;
            match asked {
                3 => out.fill(f32::NAN),
                4 => out.truncate(10),
                _ => {}
            }
            Ok(dim)
        };
        tracker
            .process_with(&pixels, meta.timestamp_s, Some(&mut features))
            .unwrap();
        retired.extend(tracker.take_retired());
        truth.push(rvipe_calib::StampedPose {
            timestamp_s: meta.timestamp_s,
            world_from_camera: sim.world_from_camera(k),
        });
    }
    let est = tracker.keyframe_trajectory();
    assert_eq!(tracker.feature_failures(), 2);
    let pca = tracker.pca().expect("PCA fitted at the warm-up");
    assert_eq!((pca.input_dim, pca.components()), (40, 40));
    tracker.finish();
    retired.extend(tracker.take_retired());
    assert_eq!(retired.len(), est.len(), "every keyframe comes out once");
    assert_eq!(tracker.keyframe_trajectory().len(), est.len());
    assert_eq!(retired.iter().filter(|r| r.features.is_none()).count(), 2);
    for r in &retired {
        assert_eq!(r.features.as_ref().map_or(40, |f| f.dim), 40);
        assert!(r.stability.iter().all(|s| (0.0..=1.0).contains(s)));
    }
    let e = evaluate(&truth, &est, Alignment::Sim3, 1e-6).unwrap();
    let k = tracker.intrinsics();
    let fx_err = (k.fx / sim.intrinsics().fx - 1.0).abs();
    eprintln!(
        "{} keyframes, ATE sim3 {:.4} m, fx {:.1} (true {:.1})",
        est.len(),
        e.ate_m.rmse,
        k.fx,
        sim.intrinsics().fx
    );
    // The full-rate trajectory: every frame, as accurate as the keyframes.
    let full = tracker.trajectory();
    assert_eq!(tracker.unposed_frames(), 0);
    assert_eq!(full.len(), truth.len(), "one pose per frame");
    assert!(full.windows(2).all(|p| p[0].timestamp_s < p[1].timestamp_s));
    let f = evaluate(&truth, &full, Alignment::Sim3, 1e-6).unwrap();
    eprintln!("full rate: ATE sim3 {:.4} m", f.ate_m.rmse);
    let kts: Vec<f64> = est.iter().map(|p| p.timestamp_s).collect();
    for (p, t) in full.iter().zip(&truth) {
        let q = f.alignment.apply(&p.world_from_camera.translation);
        let err = (q - t.world_from_camera.translation).norm();
        eprintln!(
            "DBG {:.3} {} {:.4}",
            p.timestamp_s,
            kts.contains(&p.timestamp_s),
            err
        );
    }
    assert!(
        f.ate_m.rmse <= 1.2 * e.ate_m.rmse,
        "full-rate ATE {} vs keyframes {}",
        f.ate_m.rmse,
        e.ate_m.rmse
    );
    assert!(est.len() >= 6, "{} keyframes", est.len());
    assert!(e.ate_m.rmse < 0.02, "ATE {}", e.ate_m.rmse);
    assert!(fx_err < 0.05, "focal error {fx_err}");
}
