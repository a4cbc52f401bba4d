//! The built-in dense descriptor on rendered frames with exact correspondences, and
//! what its cosine at the flow target says about what moves.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::descriptor::{DESCRIPTOR_DIM, describe};
use rvipe_slam::flow::GrayPyramid;

struct Pair {
    a: Vec<f32>,
    b: Vec<f32>,
    truth: Vec<Option<[f32; 2]>>,
    gw: usize,
    gh: usize,
}

/// Frames `i` and `j` of `scene` at 640×480 with their poses, grey pyramids (four
/// levels) and descriptors on the 80×60 grid.
struct Rendered {
    sim: Simulator,
    images: [Image; 2],
    world_from_camera: [rvipe_calib::Se3; 2],
    pyramids: Vec<GrayPyramid>,
    descriptors: Vec<Vec<f32>>,
}

fn render_pair(scene: SceneName, i: usize, j: usize) -> Rendered {
    let mut sim = Simulator::new(SimConfig {
        frames: 300,
        ..SimConfig::new(scene)
    })
    .unwrap();
    let mut images = [Image::new(640, 480), Image::new(640, 480)];
    let world_from_camera = [sim.render(i, &mut images[0]), sim.render(j, &mut images[1])];
    let (mut pyramids, mut descriptors) = (Vec::new(), Vec::new());
    for img in &images {
        let mut p = GrayPyramid::new();
        p.build(&img.rgb, 640, 480, 4).unwrap();
        let mut z = vec![0.0; 80 * 60 * DESCRIPTOR_DIM];
        describe(&img.rgb, &p.levels[0], 8, &mut z).unwrap();
        pyramids.push(p);
        descriptors.push(z);
    }
    Rendered {
        sim,
        images,
        world_from_camera,
        pyramids,
        descriptors,
    }
}

/// Descriptors of static_xyz frames 30 and 36, and the true target cell of each cell.
fn pair() -> Pair {
    let Rendered {
        sim,
        images: [ia, _],
        world_from_camera: [ta, tb],
        mut descriptors,
        ..
    } = render_pair(SceneName::StaticXyz, 30, 36);
    let k = sim.intrinsics();
    let (gw, gh) = (80, 60);
    let b_from_a = tb.inverse() * ta;
    let truth = (0..gw * gh)
        .map(|c| {
            let (cx, cy) = (c % gw, c / gw);
            let uv = nalgebra::Vector2::new(cx as f64 * 8.0 + 3.5, cy as f64 * 8.0 + 3.5);
            let depth = ia.depth_m[(cy * 8 + 4) * 640 + cx * 8 + 4] as f64;
            let p = b_from_a.transform_point(&rvipe_calib::unproject_depth(&k, &uv, depth));
            let (x, y) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
            let g = [((x - 3.5) / 8.0) as f32, ((y - 3.5) / 8.0) as f32];
            (g[0] > 1.0 && g[1] > 1.0 && g[0] < (gw - 2) as f32 && g[1] < (gh - 2) as f32)
                .then_some(g)
        })
        .collect();
    let b = descriptors.pop().unwrap();
    let a = descriptors.pop().unwrap();
    Pair {
        a,
        b,
        truth,
        gw,
        gh,
    }
}

fn cosine(p: &Pair, u: usize, v: usize) -> f32 {
    let d = DESCRIPTOR_DIM;
    p.a[u * d..(u + 1) * d]
        .iter()
        .zip(&p.b[v * d..(v + 1) * d])
        .map(|(x, y)| x * y)
        .sum()
}

#[test]
fn descriptors_match_across_a_small_viewpoint_change() {
    let p = pair();
    let (mut same, mut other, mut n) = (0.0, 0.0, 0);
    for (u, t) in p.truth.iter().enumerate() {
        let Some(t) = t else { continue };
        let v = t[1].round() as usize * p.gw + t[0].round() as usize;
        let far = (u * 7919 + 1234) % (p.gw * p.gh);
        same += cosine(&p, u, v);
        other += cosine(&p, u, far);
        n += 1;
    }
    let (same, other) = (same / n as f32, other / n as f32);
    eprintln!("mean cosine: corresponding {same:.3}, unrelated {other:.3} over {n} cells");
    assert!(
        same > 0.7 && other.abs() < 0.2,
        "corresponding {same}, unrelated {other}"
    );
}

/// Probability that a random moving cell scores above a random static one (ties
/// half): 0.5 for a score that cannot tell them apart, 1 for one that always can.
fn auc(moving: &[f32], still: &[f32]) -> f64 {
    let mut wins = 0.0;
    for m in moving {
        for s in still {
            wins += if m > s {
                1.0
            } else if m == s {
                0.5
            } else {
                0.0
            };
        }
    }
    wins / (moving.len() * still.len()).max(1) as f64
}

/// Scores of every confidently tracked cell of frame `i` against frame `j` of `scene`:
/// `(moving, descriptor dissimilarity 1 − cos at the flow target, reprojection
/// residual of the flow target under the true motion, grid pixels)`.
fn moving_cell_scores(scene: SceneName, i: usize, j: usize) -> Vec<(bool, f32, f32)> {
    use rvipe_slam::flow::{AlignerConfig, FlowField, FlowOperator, PatchAligner};
    let Rendered {
        sim,
        images: [ia, _],
        world_from_camera: [ta, tb],
        pyramids,
        descriptors,
    } = render_pair(scene, i, j);
    let k = sim.intrinsics();
    let (gw, gh, d) = (80, 60, DESCRIPTOR_DIM);
    let prior: Vec<[f32; 2]> = (0..gw * gh)
        .map(|c| [(c % gw) as f32, (c / gw) as f32])
        .collect();
    let mut field = FlowField::default();
    PatchAligner::new(AlignerConfig::default())
        .flow(&pyramids[0], &pyramids[1], &prior, &mut field)
        .unwrap();
    let b_from_a = tb.inverse() * ta;
    let t_s = sim.time_s(i);
    let mut out = Vec::new();
    for c in 0..gw * gh {
        let [tx, ty] = field.target[c];
        let (x, y) = (tx.round(), ty.round());
        if field.weight[c][0].min(field.weight[c][1]) < 0.5
            || !(x >= 0.0 && y >= 0.0 && x < gw as f32 && y < gh as f32)
        {
            continue;
        }
        let (cx, cy) = (c % gw, c / gw);
        let centre = (cy * 8 + 4) * 640 + cx * 8 + 4;
        let moving = sim.world().is_moving(ia.instance_id[centre], t_s);
        let v = y as usize * gw + x as usize;
        let cos: f32 = descriptors[0][c * d..(c + 1) * d]
            .iter()
            .zip(&descriptors[1][v * d..(v + 1) * d])
            .map(|(a, b)| a * b)
            .sum();
        let uv = nalgebra::Vector2::new(cx as f64 * 8.0 + 3.5, cy as f64 * 8.0 + 3.5);
        let p = b_from_a.transform_point(&rvipe_calib::unproject_depth(
            &k,
            &uv,
            f64::from(ia.depth_m[centre]),
        ));
        let (px, py) = (k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
        let residual = ((px - 3.5) / 8.0 - f64::from(tx)).hypot((py - 3.5) / 8.0 - f64::from(ty));
        out.push((moving, 1.0 - cos, residual as f32));
    }
    out
}

#[test]
fn the_descriptor_does_not_single_out_what_moves_and_the_geometry_does() {
    // Six frames apart (a keyframe's distance), two scenes with movers near the camera.
    for (scene, i) in [(SceneName::CrowdXyz, 60), (SceneName::OccluderXyz, 30)] {
        let scores = moving_cell_scores(scene, i, i + 6);
        let pick = |moving: bool, f: fn(&(bool, f32, f32)) -> f32| -> Vec<f32> {
            scores.iter().filter(|s| s.0 == moving).map(f).collect()
        };
        let (m_cos, s_cos) = (pick(true, |s| s.1), pick(false, |s| s.1));
        let (m_res, s_res) = (pick(true, |s| s.2), pick(false, |s| s.2));
        let (by_descriptor, by_geometry) = (auc(&m_cos, &s_cos), auc(&m_res, &s_res));
        eprintln!(
            "{scene}: {} moving, {} static confident cells; AUC of 1 − cos {by_descriptor:.3}, of the true-motion residual {by_geometry:.3}",
            m_cos.len(),
            s_cos.len()
        );
        assert!(m_cos.len() > 30 && s_cos.len() > 500);
        assert!(by_geometry > 0.9, "{scene}: geometry {by_geometry}");
        assert!(by_descriptor < 0.75, "{scene}: descriptor {by_descriptor}");
    }
}
