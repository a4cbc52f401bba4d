//! The semantic map end to end on the simulator, with SIMULATED oracle embeddings (the
//! real MiniLM's class-name vectors): `rvipe run`'s pipeline builds the map from
//! estimated poses, queries through the real MiniLM find the named objects at their
//! true places, and the RayFronts-protocol metrics score it against the labels, beside
//! the ground-truth-pose map.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_daemon::grounding::Grounder;
use rvipe_daemon::pipeline::{RunOptions, run};
use rvipe_daemon::semantic_eval::{EvalParams, evaluate_run};
use rvipe_eval::{Alignment, evaluate};
use rvipe_sim::{SceneName, SimConfig, Simulator};
use rvipe_slam::query::QueryConfig;
use std::path::PathBuf;

const W: usize = 320;
const H: usize = 240;
const FRAMES: usize = 120;

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("rvipe-semantic-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn static_scene_map_answers_queries_where_the_objects_are() {
    let root = scratch("static");
    let config = SimConfig {
        width: W,
        height: H,
        frames: FRAMES,
        ..SimConfig::new(SceneName::StaticXyz)
    };
    let seq = root.join("seq");
    let mut sim = Simulator::new(config).unwrap();
    rvipe_sim::write_sequence(&seq, &mut sim, FRAMES, |_| {}).unwrap();

    let est = root.join("est");
    let mut opts = RunOptions::new(&format!("sim:static_xyz:{W}x{H}"), &est);
    opts.frames = Some(FRAMES);
    opts.existing = rvipe_daemon::out_dir::Existing::Replace;
    opts.tracker.keyframes.flow = 1.0;
    let report = run(&opts).unwrap();
    assert_eq!(
        report.features.as_deref(),
        Some(rvipe_daemon::features::ORACLE_LABEL)
    );
    assert_eq!(report.tracking.as_ref().unwrap().counts.feature_failures, 0);
    assert_eq!(report.pca.as_ref().unwrap().components, 256);
    assert!(report.map.as_ref().unwrap().voxels > 1000);

    // "chair" through MiniLM: the best cluster sits on one of the two chairs.
    let mut g = Grounder::open(&est, None).unwrap();
    let scores = g
        .text_scores("chair", &QueryConfig::default(), true)
        .unwrap();
    let hits = g.hits(&scores, &QueryConfig::default());
    assert!(!hits.is_empty());
    let gt = rvipe_formats::tum::read_trajectory(&seq.join("groundtruth.txt")).unwrap();
    let traj = rvipe_daemon::outputs::read_keyframe_trajectory(&est).unwrap();
    let align = evaluate(&gt, &traj, Alignment::Sim3, 0.02)
        .unwrap()
        .alignment;
    let c = hits[0].centroid;
    let world = align.apply(&nalgebra::Vector3::new(
        c[0] as f64,
        c[1] as f64,
        c[2] as f64,
    ));
    // The chairs' footprints (rvipe_sim's furniture: 0.45 m squares from these
    // corners); the distance from the hit to the nearest one, on the floor plane.
    let chairs = [(1.5, 2.2), (4.2, 2.9)];
    let outside = |v: f64, lo: f64| (lo - v).max(v - (lo + 0.45)).max(0.0);
    let near = chairs
        .iter()
        .map(|&(x, y)| outside(world.x, x).hypot(outside(world.y, y)))
        .fold(f64::INFINITY, f64::min);
    assert!(
        near < 0.25,
        "chair hit {world:?} is {near:.2} m from the nearest chair"
    );

    // The RayFronts protocol, estimated poses beside ground-truth poses.
    let gt_map = root.join("gt");
    let mut text = rvipe_models::TextEncoder::minilm().unwrap();
    rvipe_daemon::gt_map::gt_map(config, FRAMES, 10, &mut text, &gt_map).unwrap();
    let params = EvalParams::default();
    let m_est = evaluate_run(&seq, &est, None, &params).unwrap();
    let m_gt = evaluate_run(&seq, &gt_map, None, &params).unwrap();
    let miou = |m: &serde_json::Value| m["with_background"]["miou"].as_f64().unwrap();
    eprintln!(
        "mIoU: ground-truth poses {:.3}, estimated {:.3}",
        miou(&m_gt),
        miou(&m_est)
    );
    assert!(miou(&m_gt) > 0.85, "{m_gt}");
    assert!(miou(&m_est) > 0.5, "{m_est}");
    assert!(m_est["without_background"]["acc"].as_f64().unwrap() > 0.6);
    std::fs::remove_dir_all(&root).unwrap();
}
