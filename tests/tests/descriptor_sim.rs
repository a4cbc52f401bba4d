//! The built-in dense descriptor and the semantic flow initialisation on rendered
//! frames with exact correspondences.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::descriptor::{DESCRIPTOR_DIM, describe, semantic_prior};
use rvipe_slam::flow::GrayPyramid;

struct Pair {
    a: Vec<f32>,
    b: Vec<f32>,
    truth: Vec<Option<[f32; 2]>>,
    gw: usize,
    gh: usize,
}

/// Descriptors of static_xyz frames 30 and 36, and the true target cell of each cell.
fn pair() -> Pair {
    let mut sim = Simulator::new(SimConfig {
        frames: 300,
        ..SimConfig::new(SceneName::StaticXyz)
    })
    .unwrap();
    let k = sim.intrinsics();
    let (mut ia, mut ib) = (Image::new(640, 480), Image::new(640, 480));
    let ta = sim.render(30, &mut ia);
    let tb = sim.render(36, &mut ib);
    let (gw, gh) = (80, 60);
    let mut out = Vec::new();
    for img in [&ia, &ib] {
        let mut p = GrayPyramid::new();
        p.build(&img.rgb, 640, 480, 1).unwrap();
        let mut d = vec![0.0; gw * gh * DESCRIPTOR_DIM];
        describe(&img.rgb, &p.levels[0], 8, &mut d).unwrap();
        out.push(d);
    }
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
    let b = out.pop().unwrap();
    let a = out.pop().unwrap();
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

#[test]
fn semantic_initialisation_repairs_a_wrong_prior() {
    let p = pair();
    let n = p.gw * p.gh;
    // A prior 4 cells (32 px) off everywhere, and no photometric confidence.
    let prior: Vec<[f32; 2]> = (0..n)
        .map(|u| match p.truth[u] {
            Some(t) => [t[0] + 4.0, t[1] - 3.0],
            None => [(u % p.gw) as f32, (u / p.gw) as f32],
        })
        .collect();
    let mut blended = vec![[0.0; 2]; n];
    semantic_prior(
        &p.a,
        &p.b,
        DESCRIPTOR_DIM,
        p.gw,
        p.gh,
        &prior,
        &vec![0.0; n],
        8,
        &mut blended,
    )
    .unwrap();
    let (mut near, mut total) = (0, 0);
    for (u, t) in p.truth.iter().enumerate() {
        let Some(t) = t else { continue };
        total += 1;
        if (blended[u][0] - t[0]).hypot(blended[u][1] - t[1]) <= 1.0 {
            near += 1;
        }
    }
    eprintln!("{near} of {total} cells within one cell of the truth after semantic initialisation");
    assert!(near * 10 >= total * 6, "{near} of {total}");
    // Full photometric confidence keeps the prior.
    semantic_prior(
        &p.a,
        &p.b,
        DESCRIPTOR_DIM,
        p.gw,
        p.gh,
        &prior,
        &vec![1e9; n],
        8,
        &mut blended,
    )
    .unwrap();
    assert!(
        blended
            .iter()
            .zip(&prior)
            .all(|(b, q)| (b[0] - q[0]).abs() < 1e-3 && (b[1] - q[1]).abs() < 1e-3)
    );
}
