//! The focal length from a rendered room's straight lines (the tracker's prior where
//! the motion leaves it unobserved), against the simulator's true camera.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_calib::{
    Gradients, LineFocal, LineFocalConfig, Segment, SegmentConfig, SegmentDetector,
    focal_from_lines,
};
use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::flow::GrayPyramid;

/// What the lines of frames `frames` of `scene` (640×480, camera field of view `fov`,
/// degrees, or the default) say, found on the half-resolution level as the tracker
/// finds them; and the true focal length.
fn estimate(scene: SceneName, seed: u64, fov: Option<f64>, frames: &[usize]) -> (LineFocal, f64) {
    let mut sim = Simulator::new(SimConfig {
        frames: 300,
        seed,
        fov_deg: fov,
        ..SimConfig::new(scene)
    })
    .unwrap();
    let truth = sim.intrinsics().fx;
    let mut image = Image::new(640, 480);
    let mut detector = SegmentDetector::new(SegmentConfig::default());
    let mut pyramid = GrayPyramid::new();
    let (mut found, mut images) = (Vec::new(), Vec::new());
    for &i in frames {
        sim.render(i, &mut image);
        pyramid.build(&image.rgb, 640, 480, 2).unwrap();
        let l = &pyramid.levels[1];
        let g = Gradients {
            width: l.width,
            height: l.height,
            gx: &l.gx,
            gy: &l.gy,
        };
        detector.detect(g, &mut found);
        let full: Vec<Segment> = found.iter().map(|s| s.scaled(2.0, 0.5)).collect();
        images.push(full);
    }
    let config = LineFocalConfig::default();
    (focal_from_lines(&images, 640, 480, &config), truth)
}

#[test]
fn a_room_seen_obliquely_gives_its_focal_length_within_two_percent() {
    // The camera looks down across the room: three finite vanishing points.
    for fov in [None, Some(45.0), Some(90.0)] {
        let (r, truth) = estimate(SceneName::WalkingHalfsphere, 6, fov, &[0, 20]);
        let f = r.observed().unwrap_or_else(|| panic!("{fov:?}: {r:?}"));
        let error = f / truth - 1.0;
        let sigma = r.log_focal_sigma.unwrap();
        assert!(error.abs() < 0.02, "{fov:?}: {:.1} %", 100.0 * error);
        assert!(
            error.abs() < 3.0 * sigma,
            "{fov:?}: {error} against σ {sigma}"
        );
    }
}

#[test]
fn a_view_whose_lines_fit_any_focal_length_is_unobserved() {
    // Straight at the far wall: the lines' estimate is 54 % off and must say it is not
    // determined.
    let (r, _) = estimate(SceneName::WalkingXyz, 6, None, &[0, 20]);
    assert!(r.unobserved.is_some(), "{r:?}");
}
