//! Factor graphs built from simulator ground truth: true poses, disparities and
//! intrinsics, and edges whose targets are the true correspondences (people's pixels
//! follow the people; occluded pixels get zero weight). Used by the BA tests and the
//! `rvipe-bench ba` benchmark.

use nalgebra::{Vector2, Vector6};
use rvipe_calib::{Pinhole, Se3};
use rvipe_sim::oracle::SimulatedEmbeddings;
use rvipe_sim::rng::Rng;
use rvipe_sim::scene::class;
use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
use rvipe_slam::ba::{BaConfig, BaError, BundleAdjuster, Edge, Embeddings, Graph, Keyframe};

/// A graph at the ground truth and the truth itself.
pub struct Truth {
    /// The graph, every variable at its true value.
    pub graph: Graph,
    /// True `camera_from_world` per keyframe.
    pub poses: Vec<Se3>,
    /// True disparity per keyframe.
    pub disparity: Vec<Vec<f64>>,
    /// True intrinsics at grid scale.
    pub intrinsics: Pinhole,
    /// Share of weighted correspondences on people.
    pub dynamic_share: f64,
}

/// What graph to build.
#[derive(Debug, Clone, Copy)]
pub struct Setup {
    /// Simulated scene.
    pub scene: SceneName,
    /// Keyframe count.
    pub keyframes: usize,
    /// Frames between keyframes (30 FPS).
    pub stride: usize,
    /// Frame of the first keyframe.
    pub first: usize,
    /// Grid width (the simulator renders at grid resolution).
    pub width: usize,
    /// Grid height.
    pub height: usize,
    /// Edges link keyframes at most this far apart.
    pub radius: usize,
    /// At most this many edges (nearest pairs first).
    pub max_edges: usize,
    /// Stored embedding components (0: no embeddings).
    pub embed_dim: usize,
    /// Simulator seed.
    pub seed: u64,
    /// Give people's pixels zero weight.
    pub drop_dynamic: bool,
}

impl Default for Setup {
    fn default() -> Self {
        Self {
            scene: SceneName::StaticXyz,
            keyframes: 6,
            stride: 6,
            first: 0,
            width: 48,
            height: 36,
            radius: 2,
            max_edges: usize::MAX,
            embed_dim: 0,
            seed: 1,
            drop_dynamic: false,
        }
    }
}

/// Renders the keyframes and builds the graph at the ground truth.
pub fn build(s: &Setup) -> Result<Truth, Box<dyn std::error::Error + Send + Sync>> {
    let frames = s.first + s.keyframes * s.stride + 1;
    let config = SimConfig {
        width: s.width,
        height: s.height,
        frames: frames.max(300),
        seed: s.seed,
        ..SimConfig::new(s.scene)
    };
    let mut sim = Simulator::new(config)?;
    let k = sim.intrinsics();
    let mut images = Vec::new();
    let mut poses = Vec::new();
    let mut times = Vec::new();
    for f in 0..s.keyframes {
        let index = s.first + f * s.stride;
        let mut img = Image::new(s.width, s.height);
        let world_from_camera = sim.render(index, &mut img);
        poses.push(world_from_camera.inverse());
        times.push(sim.time_s(index));
        images.push(img);
    }
    let n = s.width * s.height;
    let mut oracle = SimulatedEmbeddings::random(s.embed_dim.max(1), s.seed);
    let mut keyframes: Vec<Keyframe> = Vec::new();
    for (f, img) in images.iter().enumerate() {
        let embeddings = if s.embed_dim > 0 {
            let mut chw = vec![0.0; s.embed_dim * n];
            oracle.embed_cells(img, 1, f as u64, &mut chw)?;
            // Channel-major to pixel-major.
            let mut hwc = vec![0.0; s.embed_dim * n];
            for c in 0..s.embed_dim {
                for u in 0..n {
                    hwc[u * s.embed_dim + c] = chw[c * n + u];
                }
            }
            Some(Embeddings {
                dim: s.embed_dim,
                data: hwc,
            })
        } else {
            None
        };
        keyframes.push(Keyframe {
            camera_from_world: poses[f],
            disparity: img.depth_m.iter().map(|&d| 1.0 / d as f64).collect(),
            disparity_prior: None,
            embeddings,
        });
    }
    let mut edges = Vec::new();
    let (mut weighted, mut dynamic) = (0usize, 0usize);
    let mut pairs: Vec<(usize, usize)> = (0..s.keyframes)
        .flat_map(|i| (0..s.keyframes).map(move |j| (i, j)))
        .filter(|&(i, j)| i != j && i.abs_diff(j) <= s.radius)
        .collect();
    pairs.sort_by_key(|&(i, j)| (i.abs_diff(j), i, j));
    pairs.truncate(s.max_edges);
    pairs.sort();
    for (i, j) in pairs {
        {
            let mut target = vec![[0.0f32; 2]; n];
            let mut weight = vec![[0.0f32; 2]; n];
            let camera_from_world_i = poses[i];
            let camera_from_world_j = poses[j];
            for u in 0..n {
                let uv = Vector2::new((u % s.width) as f64, (u / s.width) as f64);
                let depth = images[i].depth_m[u] as f64;
                let mut point_world = camera_from_world_i
                    .inverse()
                    .transform_point(&(k.unproject(&uv, 1.0).xyz() * depth));
                let instance = images[i].instance_id[u];
                let is_person = images[i].class_id[u] == class::PERSON;
                if is_person && s.drop_dynamic {
                    continue;
                }
                if is_person {
                    let world = sim.world();
                    let (Some(a), Some(b)) = (
                        world.agent_position(instance, times[i]),
                        world.agent_position(instance, times[j]),
                    ) else {
                        continue;
                    };
                    point_world += b - a;
                }
                let p = camera_from_world_j.transform_point(&point_world);
                if p.z < 0.1 {
                    continue;
                }
                let mu = Vector2::new(k.fx * p.x / p.z + k.cx, k.fy * p.y / p.z + k.cy);
                if !(mu.x >= 0.0
                    && mu.y >= 0.0
                    && mu.x <= (s.width - 1) as f64
                    && mu.y <= (s.height - 1) as f64)
                {
                    continue;
                }
                // Occluded in j: the surface there is clearly nearer than this point.
                let (x, y) = (mu.x.round() as usize, mu.y.round() as usize);
                let seen = images[j].depth_m[y * s.width + x] as f64;
                if p.z > seen * 1.05 + 0.02 {
                    continue;
                }
                target[u] = [mu.x as f32, mu.y as f32];
                weight[u] = [1.0, 1.0];
                weighted += 1;
                dynamic += is_person as usize;
            }
            edges.push(Edge {
                i,
                j,
                target,
                weight,
            });
        }
    }
    let disparity = keyframes.iter().map(|k| k.disparity.clone()).collect();
    Ok(Truth {
        graph: Graph {
            width: s.width,
            height: s.height,
            intrinsics: k,
            keyframes,
            edges,
        },
        poses,
        disparity,
        intrinsics: k,
        dynamic_share: dynamic as f64 / weighted.max(1) as f64,
    })
}

/// Perturbs every pose but the first `fixed` and every disparity.
pub fn perturb(graph: &mut Graph, fixed: usize, pose_sigma: f64, disparity_rel: f64, seed: u64) {
    let mut rng = Rng::new(seed);
    for (k, kf) in graph.keyframes.iter_mut().enumerate() {
        if k >= fixed {
            let xi = Vector6::from_fn(|r, _| {
                rng.gaussian() * if r < 3 { pose_sigma } else { pose_sigma * 0.5 }
            });
            kf.camera_from_world = Se3::exp(&xi) * kf.camera_from_world;
        }
        for d in kf.disparity.iter_mut() {
            *d *= 1.0 + disparity_rel * rng.gaussian();
        }
    }
}

/// Adds Gaussian noise of `sigma_px` (grid pixels) to every target.
pub fn add_target_noise(graph: &mut Graph, sigma_px: f64, seed: u64) {
    let mut rng = Rng::new(seed);
    for e in graph.edges.iter_mut() {
        for t in e.target.iter_mut() {
            t[0] += (sigma_px * rng.gaussian()) as f32;
            t[1] += (sigma_px * rng.gaussian()) as f32;
        }
    }
}

/// Largest translation (m) and rotation (deg) error of the poses against the truth.
pub fn pose_error(graph: &Graph, truth: &[Se3]) -> (f64, f64) {
    graph
        .keyframes
        .iter()
        .zip(truth)
        .map(|(k, t)| {
            // Compare camera centres and orientations.
            let e = k.camera_from_world * t.inverse();
            let centre = k.camera_from_world.inverse().translation - t.inverse().translation;
            (centre.norm(), e.rotation.angle().to_degrees())
        })
        .fold((0.0, 0.0), |a, b| (a.0.max(b.0), a.1.max(b.1)))
}

/// Largest relative disparity error over pixels observed by at least one edge.
pub fn disparity_error(graph: &Graph, truth: &[Vec<f64>]) -> f64 {
    let mut observed = vec![vec![false; graph.pixels()]; graph.keyframes.len()];
    for e in &graph.edges {
        for (u, w) in e.weight.iter().enumerate() {
            observed[e.i][u] |= w[0] > 0.0;
        }
    }
    let mut worst = 0.0f64;
    for (k, (kf, t)) in graph.keyframes.iter().zip(truth).enumerate() {
        for (u, (d, dt)) in kf.disparity.iter().zip(t).enumerate() {
            if observed[k][u] {
                worst = worst.max(((d - dt) / dt).abs());
            }
        }
    }
    worst
}

/// A walking scene: people's pixels follow the people (35% of the weighted
/// correspondences), embeddings are the simulator's SIMULATED oracle (64-d); and the
/// same window without the people's correspondences.
pub fn walking_window() -> Result<(Truth, Truth), Box<dyn std::error::Error + Send + Sync>> {
    let setup = Setup {
        scene: SceneName::WalkingXyz,
        keyframes: 6,
        stride: 12,
        first: 10,
        embed_dim: 64,
        width: 80,
        height: 60,
        ..Setup::default()
    };
    let truth = build(&setup)?;
    let clean = build(&Setup {
        drop_dynamic: true,
        ..setup
    })?;
    if truth.dynamic_share < 0.2 {
        return Err(format!("people's share {} below 0.2", truth.dynamic_share).into());
    }
    Ok((truth, clean))
}

/// The BA settings of the simulator-window tests: 15 iterations, the two oldest poses
/// fixed, no embedding term, one thread.
pub fn ba_test_config() -> BaConfig {
    BaConfig {
        iterations: 15,
        fixed_poses: 2,
        #[cfg(feature = "embedding-residual")]
        gamma_embed: 0.0,
        parallel: false,
        ..BaConfig::default()
    }
}

/// The pose error (m) of `graph` solved from a perturbed start (the two oldest poses
/// kept, 1% pose and 5% disparity noise) with 1/16 grid px of target noise: three
/// `optimize` calls under `config`, with the stability field `field` if given.
pub fn solve_perturbed(
    graph: &Graph,
    truth: &[Se3],
    config: BaConfig,
    field: Option<Vec<Vec<f64>>>,
) -> Result<f64, BaError> {
    let mut g = graph.clone();
    perturb(&mut g, 2, 0.01, 0.05, 9);
    add_target_noise(&mut g, 0.5 / 8.0, 10);
    let mut ba = BundleAdjuster::new(config);
    ba.set_stability(field);
    for _ in 0..3 {
        ba.optimize(&mut g)?;
    }
    Ok(pose_error(&g, truth).0)
}
