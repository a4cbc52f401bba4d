//! The built-in flow operator on rendered frames with exact ground truth.

#![allow(clippy::unwrap_used, clippy::expect_used)]

use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::flow::{AlignerConfig, FlowField, FlowOperator, GrayPyramid, PatchAligner};

const LEVELS: usize = 4;

fn render(scene: SceneName, frames: &[usize]) -> (Simulator, Vec<Image>) {
    let mut sim = Simulator::new(SimConfig {
        frames: 300,
        ..SimConfig::new(scene)
    })
    .unwrap();
    let images = frames
        .iter()
        .map(|&k| {
            let mut img = Image::new(640, 480);
            sim.render(k, &mut img);
            img
        })
        .collect();
    (sim, images)
}

fn identity_prior(gw: usize, gh: usize) -> Vec<[f32; 2]> {
    (0..gw * gh)
        .map(|c| [(c % gw) as f32, (c / gw) as f32])
        .collect()
}

fn median(mut v: Vec<f32>) -> f32 {
    v.sort_by(f32::total_cmp);
    v[v.len() / 2]
}

#[test]
fn recovers_a_known_subpixel_shift() {
    let (_, images) = render(SceneName::StaticXyz, &[0]);
    let src = &images[0];
    let (w, h) = (src.width, src.height);
    let (sx, sy) = (2.3f32, -1.7f32);
    // dst(x, y) = src(x − s): content moves by +s.
    let mut shifted = vec![0u8; 3 * w * h];
    for y in 0..h {
        for x in 0..w {
            let (fx, fy) = (
                (x as f32 - sx).clamp(0.0, (w - 2) as f32),
                (y as f32 - sy).clamp(0.0, (h - 2) as f32),
            );
            let (x0, y0) = (fx as usize, fy as usize);
            let (ax, ay) = (fx - x0 as f32, fy - y0 as f32);
            for c in 0..3 {
                let at = |x: usize, y: usize| src.rgb[3 * (y * w + x) + c] as f32;
                let top = at(x0, y0) * (1.0 - ax) + at(x0 + 1, y0) * ax;
                let bottom = at(x0, y0 + 1) * (1.0 - ax) + at(x0 + 1, y0 + 1) * ax;
                shifted[3 * (y * w + x) + c] = (top * (1.0 - ay) + bottom * ay).round() as u8;
            }
        }
    }
    let (mut a, mut b) = (GrayPyramid::new(), GrayPyramid::new());
    a.build(&src.rgb, w, h, LEVELS).unwrap();
    b.build(&shifted, w, h, LEVELS).unwrap();
    let (gw, gh) = (w / 8, h / 8);
    let mut op = PatchAligner::new(AlignerConfig::default());
    let mut field = FlowField::default();
    op.flow(&a, &b, &identity_prior(gw, gh), &mut field)
        .unwrap();
    let mut errors = Vec::new();
    let mut confident = 0;
    for c in 0..gw * gh {
        let (x, y) = ((c % gw) as f32, (c / gw) as f32);
        if x < 1.0 || y < 1.0 || x > (gw - 2) as f32 || y > (gh - 2) as f32 {
            continue;
        }
        if field.weight[c][0].min(field.weight[c][1]) > 0.5 {
            confident += 1;
            let t = field.target[c];
            errors.push(((t[0] - x) * 8.0 - sx).hypot((t[1] - y) * 8.0 - sy));
        }
    }
    let interior = (gw - 2) * (gh - 2);
    let m = median(errors.clone());
    let worst = errors.iter().cloned().fold(0.0, f32::max);
    eprintln!("shift: {confident}/{interior} confident, median EPE {m:.4} px, max {worst:.3} px");
    // Resampling a rendered image and rounding it to 8 bits leaves ~0.07 px of bias.
    assert!(confident * 10 >= interior * 7, "{confident} of {interior}");
    assert!(m < 0.1, "median {m}");
}

#[test]
fn matches_the_true_flow_of_a_moving_camera() {
    let (sim, images) = render(SceneName::StaticXyz, &[30, 33]);
    let k = sim.intrinsics();
    let (ti, tj) = (sim.world_from_camera(30), sim.world_from_camera(33));
    let j_from_i = tj.inverse() * ti;
    let (w, h) = (640, 480);
    let (mut a, mut b) = (GrayPyramid::new(), GrayPyramid::new());
    a.build(&images[0].rgb, w, h, LEVELS).unwrap();
    b.build(&images[1].rgb, w, h, LEVELS).unwrap();
    let (gw, gh) = (w / 8, h / 8);
    let mut op = PatchAligner::new(AlignerConfig::default());
    let mut field = FlowField::default();
    op.flow(&a, &b, &identity_prior(gw, gh), &mut field)
        .unwrap();
    let (mut all, mut confident) = (Vec::new(), Vec::new());
    for c in 0..gw * gh {
        let (cx, cy) = (c % gw, c / gw);
        // The cell's depth must be smooth for its centre to have one true motion.
        let block: Vec<f32> = (0..64)
            .map(|p| images[0].depth_m[(cy * 8 + p / 8) * w + cx * 8 + p % 8])
            .collect();
        let (lo, hi) = block
            .iter()
            .fold((f32::MAX, 0f32), |(l, u), &d| (l.min(d), u.max(d)));
        if hi > lo * 1.02 {
            continue;
        }
        let depth = 0.25 * (block[27] + block[28] + block[35] + block[36]) as f64;
        let uv = nalgebra::Vector2::new(cx as f64 * 8.0 + 3.5, cy as f64 * 8.0 + 3.5);
        let p = j_from_i.transform_point(&rvipe_calib::unproject_depth(&k, &uv, depth));
        let truth = [k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy];
        if !(truth[0] > 8.0
            && truth[1] > 8.0
            && truth[0] < (w - 9) as f64
            && truth[1] < (h - 9) as f64)
        {
            continue;
        }
        let t = field.target[c];
        let e = ((t[0] * 8.0 + 3.5) as f64 - truth[0]).hypot((t[1] * 8.0 + 3.5) as f64 - truth[1])
            as f32;
        all.push(e);
        if field.weight[c][0].min(field.weight[c][1]) > 0.5 {
            confident.push(e);
        }
    }
    let (m_all, m_conf) = (median(all.clone()), median(confident.clone()));
    let mean_conf = confident.iter().sum::<f32>() / confident.len() as f32;
    eprintln!(
        "camera motion: {} cells, median EPE {m_all:.3} px; {} confident, median {m_conf:.3} px, mean {mean_conf:.3} px",
        all.len(),
        confident.len()
    );
    assert!(m_all < 0.3, "median {m_all}");
    assert!(mean_conf < 0.3, "mean of confident {mean_conf}");
    assert!(confident.len() * 2 > all.len());
}

#[test]
fn a_refresh_keeps_the_cells_it_is_told_to_and_measures_the_rest() {
    let (_, images) = render(SceneName::StaticXyz, &[30, 33]);
    let (w, h) = (640, 480);
    let (mut a, mut b) = (GrayPyramid::new(), GrayPyramid::new());
    a.build(&images[0].rgb, w, h, LEVELS).unwrap();
    b.build(&images[1].rgb, w, h, LEVELS).unwrap();
    let (gw, gh) = (w / 8, h / 8);
    let prior = identity_prior(gw, gh);
    let mut op = PatchAligner::new(AlignerConfig::default());
    let mut first = FlowField::default();
    op.flow(&a, &b, &prior, &mut first).unwrap();
    // Re-measured from its own result, with every other cell kept: the kept cells are
    // left exactly as they were, the measured ones land where they did (the start is
    // the converged target).
    let keep: Vec<bool> = (0..gw * gh).map(|c| c % 2 == 0).collect();
    let mut again = first.clone();
    op.update(&a, &b, &first.target, &keep, &mut again).unwrap();
    let mut moved = Vec::new();
    for (c, &kept) in keep.iter().enumerate() {
        if kept {
            assert_eq!(again.target[c], first.target[c]);
            assert_eq!(again.weight[c], first.weight[c]);
        } else if first.weight[c][0].min(first.weight[c][1]) > 0.5 {
            let (p, q) = (first.target[c], again.target[c]);
            moved.push((p[0] - q[0]).hypot(p[1] - q[1]));
        }
    }
    let m = median(moved.clone());
    eprintln!(
        "{} confident cells measured again: median shift {m:.4} grid px",
        moved.len()
    );
    assert!(moved.len() > 500);
    assert!(m < 0.01, "median shift {m}");
    // Nothing kept: the same as measuring afresh.
    let mut fresh = FlowField::default();
    op.flow(&a, &b, &first.target, &mut fresh).unwrap();
    let mut none = first.clone();
    op.update(&a, &b, &first.target, &vec![false; gw * gh], &mut none)
        .unwrap();
    assert_eq!(none, fresh);
    // A mask or a previous field of the wrong size is an error, not a panic.
    assert!(op.update(&a, &b, &prior, &keep[1..], &mut none).is_err());
    let mut small = FlowField::new(gw - 1, gh);
    assert!(op.update(&a, &b, &prior, &keep, &mut small).is_err());
}
