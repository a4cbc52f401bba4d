//! `rvipe eval semantic`: a map against a labelled sequence (the simulator writes
//! `labels/`, `depth/`, `groundtruth.txt`, `classes.json`, `intrinsics_gt.json`),
//! following the RayFronts protocol (see `rvipe_slam::semantic`).
//!
//! Ground truth: every `frame_stride`-th frame's depth back-projected with the true
//! intrinsics and pose (every `pixel_stride`-th pixel), voxelised at `voxel` m by
//! majority label; people are left out of it (they are not part of the map: a map
//! that holds them is penalised where they vote onto the room, and their share of the
//! map is reported apart). Predictions: each map voxel, moved into the ground-truth frame by the
//! similarity that best maps the map's keyframe poses onto the true ones (rotation from
//! the orientations — a short trajectory's positions alone leave it ill-conditioned —,
//! then scale and translation from the positions), takes the class whose
//! prompt-averaged text embedding it scores highest; `k` nearest predictions within
//! `radius` vote onto each ground-truth voxel.

use crate::grounding::Grounder;
use anyhow::{Context, Result, bail};
use nalgebra::Vector3;
use rvipe_calib::StampedPose;
use rvipe_eval::{Alignment, Similarity, associate, evaluate};
use rvipe_slam::semantic::{LabelledVoxel, SemanticMetrics, knn_vote, metrics, voxelize_majority};
use std::path::Path;

/// Prompt templates averaged per class (prompt denoising).
pub const TEMPLATES: [&str; 4] = [
    "{}",
    "a photo of a {}.",
    "a {} in a room.",
    "there is a {} in the scene.",
];

/// One class of a labelled sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct ClassSpec {
    /// Label value.
    pub id: u8,
    /// Name queried.
    pub name: String,
    /// Wall, floor, ceiling.
    pub background: bool,
}

/// Protocol parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalParams {
    /// Ground-truth voxel side, metres.
    pub voxel: f64,
    /// Every n-th frame is used for the ground truth.
    pub frame_stride: usize,
    /// Every n-th pixel (both axes).
    pub pixel_stride: usize,
    /// Neighbours voting.
    pub k: usize,
    /// Neighbour search radius, metres.
    pub radius: f32,
    /// Map voxels seen by fewer keyframes are left out (transients: a walking person's
    /// voxels are seen from one keyframe each, the room's from many).
    pub min_keyframes: u32,
    /// The map is metric (a metric depth prior held its scale): it is aligned with
    /// scale 1, rotation and translation only, which one keyframe determines. A
    /// camera that turns in place gives its positions no spread to fit a scale to.
    pub metric: bool,
}

impl Default for EvalParams {
    fn default() -> Self {
        Self {
            voxel: 0.05,
            frame_stride: 5,
            pixel_stride: 4,
            k: 5,
            radius: 0.1,
            min_keyframes: 1,
            metric: false,
        }
    }
}

/// Classes from `classes.json`.
pub fn read_classes(seq: &Path) -> Result<Vec<ClassSpec>> {
    let path = seq.join("classes.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("{}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text)?;
    v["classes"]
        .as_array()
        .context("classes.json: no \"classes\" list")?
        .iter()
        .map(|c| {
            Ok(ClassSpec {
                id: c["id"].as_u64().context("class without id")? as u8,
                name: c["name"]
                    .as_str()
                    .context("class without name")?
                    .to_string(),
                background: c["background"].as_bool().unwrap_or(false),
            })
        })
        .collect()
}

/// The voxelised ground truth of a labelled sequence.
pub fn gt_voxels(
    seq: &Path,
    params: &EvalParams,
    classes: usize,
    transient: &[u8],
) -> Result<Vec<LabelledVoxel>> {
    let k_path = seq.join("intrinsics_gt.json");
    let k: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&k_path).with_context(|| format!("{}", k_path.display()))?,
    )?;
    let f = |key: &str| {
        k[key]
            .as_f64()
            .with_context(|| format!("intrinsics_gt.json: no {key}"))
    };
    let (fx, fy, cx, cy) = (f("fx")?, f("fy")?, f("cx")?, f("cy")?);
    let sequence = rvipe_formats::tum::TumSequence::open(seq)?;
    let mut points = Vec::new();
    let frames = sequence.frames(0.02);
    for frame in frames.iter().step_by(params.frame_stride.max(1)) {
        let (Some(d), Some(l), Some(pose)) = (&frame.depth, &frame.labels, frame.world_from_camera)
        else {
            continue;
        };
        let depth = rvipe_formats::tum::read_depth(d)?;
        let labels = rvipe_formats::tum::read_u8(l)?;
        if (depth.width, depth.height) != (labels.width, labels.height) {
            bail!("{}: depth and labels differ in size", d.display());
        }
        let s = params.pixel_stride.max(1);
        for y in (0..depth.height).step_by(s) {
            for x in (0..depth.width).step_by(s) {
                let z = depth.data[y * depth.width + x] as f64;
                if !(z.is_finite() && z > 0.0) {
                    continue;
                }
                let p = Vector3::new((x as f64 - cx) / fx * z, (y as f64 - cy) / fy * z, z);
                let w = pose.transform_point(&p);
                let label = labels.data[y * labels.width + x];
                if !transient.contains(&label) {
                    points.push(([w.x, w.y, w.z], label));
                }
            }
        }
    }
    if points.is_empty() {
        bail!("{}: no frames with depth, labels and pose", seq.display());
    }
    Ok(voxelize_majority(points, params.voxel, classes))
}

/// Where the map's scale comes from in [`pose_alignment`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum MapScale {
    /// The map is metric: scale 1 (one pose aligns it).
    Metric,
    /// Least squares on the keyframe positions (meaningless for a camera that turns in
    /// place: its positions have no spread).
    FromPositions,
    /// Measured otherwise (the true depths: [`crate::map_scale::depth_scale`]).
    Given(f64),
}

/// The similarity `gt ≈ s·R·est + t` from associated keyframe poses: `R` the rotation
/// nearest `Σ R_gt R_estᵀ`, `s` as `scale` says, then `t` from the mean positions.
pub fn pose_alignment(
    gt: &[StampedPose],
    est: &[StampedPose],
    max_diff_s: f64,
    scale: MapScale,
) -> Result<Similarity> {
    let metric = scale != MapScale::FromPositions;
    let stamps = |t: &[StampedPose]| t.iter().map(|p| p.timestamp_s).collect::<Vec<_>>();
    let pairs = associate(&stamps(gt), &stamps(est), max_diff_s);
    if pairs.len() < if metric { 1 } else { 2 } {
        bail!("{} associated poses: too few to align the map", pairs.len());
    }
    let mut m = nalgebra::Matrix3::zeros();
    let (mut ma, mut mb) = (Vector3::zeros(), Vector3::zeros());
    for &(i, j) in &pairs {
        m += gt[i].world_from_camera.rotation_matrix()
            * est[j].world_from_camera.rotation_matrix().transpose();
        ma += est[j].world_from_camera.translation;
        mb += gt[i].world_from_camera.translation;
    }
    let n = pairs.len() as f64;
    (ma, mb) = (ma / n, mb / n);
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u.context("SVD")?, svd.v_t.context("SVD")?);
    let mut d = nalgebra::Matrix3::identity();
    if (u * v_t).determinant() < 0.0 {
        d[(2, 2)] = -1.0;
    }
    let rotation = u * d * v_t;
    if let MapScale::Metric | MapScale::Given(_) = scale {
        let s = match scale {
            MapScale::Given(s) => s,
            _ => 1.0,
        };
        return Ok(Similarity {
            rotation,
            translation: mb - s * rotation * ma,
            scale: s,
        });
    }
    let (mut num, mut den) = (0.0, 0.0);
    for &(i, j) in &pairs {
        let a = rotation * (est[j].world_from_camera.translation - ma);
        num += (gt[i].world_from_camera.translation - mb).dot(&a);
        den += a.norm_squared();
    }
    if den < 1e-12 {
        bail!("the keyframes did not move: the map's scale cannot be aligned");
    }
    let scale = num / den;
    Ok(Similarity {
        rotation,
        translation: mb - scale * rotation * ma,
        scale,
    })
}

/// Each map voxel's class (highest cosine to the prompt-averaged class embedding),
/// positioned by `align`.
pub fn predicted_voxels(
    g: &mut Grounder,
    classes: &[ClassSpec],
    align: &Similarity,
) -> Result<Vec<LabelledVoxel>> {
    let d = g.field.dim;
    let mut class_vectors = vec![0.0f32; classes.len() * d];
    for (c, spec) in classes.iter().enumerate() {
        let prompts: Vec<String> = TEMPLATES
            .iter()
            .map(|t| t.replace("{}", &spec.name))
            .collect();
        let prompts: Vec<&str> = prompts.iter().map(String::as_str).collect();
        let e = g.embed_texts(&prompts)?;
        let row = &mut class_vectors[c * d..(c + 1) * d];
        for p in e.chunks(d) {
            row.iter_mut().zip(p).for_each(|(a, b)| *a += b);
        }
        let n = row.iter().map(|v| v * v).sum::<f32>().sqrt().max(1e-12);
        row.iter_mut().for_each(|v| *v /= n);
    }
    let mut f = vec![0.0f32; d];
    Ok((0..g.map.len())
        .map(|v| {
            g.field.vector(v, &mut f);
            let cos = |c: usize| -> f32 {
                f.iter()
                    .zip(&class_vectors[c * d..(c + 1) * d])
                    .map(|(x, y)| x * y)
                    .sum()
            };
            let best = (0..classes.len())
                .max_by(|&a, &b| cos(a).total_cmp(&cos(b)))
                .unwrap_or(0);
            let p = g.map.voxel(v).position;
            let q = align.apply(&Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            LabelledVoxel {
                position: [q.x as f32, q.y as f32, q.z as f32],
                class: classes[best].id,
            }
        })
        .collect())
}

fn metrics_json(m: &SemanticMetrics, classes: &[ClassSpec]) -> serde_json::Value {
    serde_json::json!({
        "miou": m.miou, "fmiou": m.fmiou, "acc": m.accuracy, "voxels": m.voxels,
        "per_class": m.per_class.iter().map(|(c, iou, n)| serde_json::json!({
            "class": classes.iter().find(|s| s.id == *c).map_or("?", |s| s.name.as_str()),
            "iou": iou, "gt_voxels": n,
        })).collect::<Vec<_>>(),
    })
}

/// Scores predicted voxels against ground-truth voxels: all classes and without the
/// background ones.
pub fn score_maps(
    truth: &[LabelledVoxel],
    predicted: &[LabelledVoxel],
    classes: &[ClassSpec],
    params: &EvalParams,
) -> (SemanticMetrics, SemanticMetrics, serde_json::Value) {
    let votes = knn_vote(truth, predicted, params.k, params.radius);
    let all: Vec<u8> = classes.iter().map(|c| c.id).collect();
    let objects: Vec<u8> = classes
        .iter()
        .filter(|c| !c.background)
        .map(|c| c.id)
        .collect();
    let (a, o) = (
        metrics(truth, &votes, &all),
        metrics(truth, &votes, &objects),
    );
    // Ground-truth voxels with no prediction within the radius: a misplaced map (rather
    // than a mislabelled one) shows here.
    let unvoted = votes.iter().filter(|v| v.is_none()).count();
    let json = serde_json::json!({
        "unvoted_share": unvoted as f64 / votes.len().max(1) as f64,
        "with_background": metrics_json(&a, classes),
        "without_background": metrics_json(&o, classes),
        "gt_voxels": truth.len(), "predicted_voxels": predicted.len(),
    });
    (a, o, json)
}

/// A run's `intrinsics.json`, pixels of its input frames.
fn read_intrinsics(out: &Path) -> Result<rvipe_calib::Pinhole> {
    let path = out.join("intrinsics.json");
    let text = std::fs::read_to_string(&path).with_context(|| format!("{}", path.display()))?;
    let k: crate::outputs::IntrinsicsFile =
        serde_json::from_str(&text).with_context(|| format!("{}", path.display()))?;
    Ok(rvipe_calib::Pinhole::new(k.fx, k.fy, k.cx, k.cy))
}

/// The whole protocol for a sequence folder and a run's output folder.
pub fn evaluate_run(
    seq: &Path,
    out: &Path,
    manifest: Option<&Path>,
    params: &EvalParams,
) -> Result<serde_json::Value> {
    let classes = read_classes(seq)?;
    let people: Vec<u8> = classes
        .iter()
        .filter(|c| c.name == "person")
        .map(|c| c.id)
        .collect();
    let truth = gt_voxels(
        seq,
        params,
        classes.iter().map(|c| c.id as usize + 1).max().unwrap_or(0),
        &people,
    )?;
    let gt_traj = rvipe_formats::tum::read_trajectory(&seq.join("groundtruth.txt"))?;
    let est_traj = crate::outputs::read_keyframe_trajectory(out)?;
    let mut g = Grounder::open(out, manifest)?;
    // Without a metric prior the scale comes from the true depths where the sequence has
    // them (a map of the ground-truth poses is already in metres).
    // (Measured for a metric map too: its depths' spread.)
    let depth_scale = read_intrinsics(out)
        .and_then(|k| crate::map_scale::depth_scale(seq, &est_traj, &g.map, &k))
        .map_err(|e| tracing::info!("semantic eval: no scale from the true depths ({e:#})"))
        .ok();
    let scale = match (params.metric, depth_scale) {
        (true, _) => MapScale::Metric,
        (false, Some(s)) => MapScale::Given(s.scale),
        (false, None) => MapScale::FromPositions,
    };
    let align = pose_alignment(&gt_traj, &est_traj, 0.02, scale)?;
    // A metric map of one keyframe has no trajectory error to report.
    let alignment = if params.metric {
        Alignment::Se3
    } else {
        Alignment::Sim3
    };
    let e = match evaluate(&gt_traj, &est_traj, alignment, 0.02) {
        Ok(e) => Some(e),
        Err(_) if params.metric && est_traj.len() < 2 => None,
        Err(err) => return Err(err.into()),
    };
    let mut predicted = predicted_voxels(&mut g, &classes, &align)?;
    // Transient voxels (carved by later keyframes) and rarely seen ones are left out.
    let keep: Vec<bool> = g
        .map
        .voxels()
        .map(|v| v.keyframes >= params.min_keyframes && !v.is_transient())
        .collect();
    let mut k = keep.iter();
    predicted.retain(|_| *k.next().unwrap_or(&false));
    let transient = g.map.voxels().filter(|v| v.is_transient()).count();
    let (_, _, mut json) = score_maps(&truth, &predicted, &classes, params);
    // Share of the map's voxels given each class (e.g. how much "person" was fused).
    let share: serde_json::Map<String, serde_json::Value> = classes
        .iter()
        .map(|c| {
            let n = predicted.iter().filter(|p| p.class == c.id).count();
            (
                c.name.clone(),
                serde_json::json!(n as f64 / predicted.len().max(1) as f64),
            )
        })
        .collect();
    json["predicted_share"] = serde_json::Value::Object(share);
    json["transient_voxels"] = serde_json::json!(transient);
    json["alignment"] = serde_json::json!({
        "map_scale": align.scale, "trajectory_ate_rmse_m": e.as_ref().map(|e| e.ate_m.rmse),
        "pairs": e.as_ref().map_or(est_traj.len(), |e| e.pairs),
        "depth_within_10pct": depth_scale.map(|s| s.within_10pct),
        "method": match scale {
            MapScale::Metric => "metric: rotation from orientations, translation from positions, scale 1",
            MapScale::Given(_) => "rotation from orientations, scale from the true depths, translation from positions",
            MapScale::FromPositions => "rotation from orientations, scale and translation from positions",
        },
    });
    json["features"] = serde_json::json!(g.map.features());
    json["protocol"] = serde_json::json!({
        "gt_voxel_m": params.voxel, "frame_stride": params.frame_stride, "pixel_stride": params.pixel_stride,
        "k": params.k, "radius_m": params.radius, "templates": TEMPLATES,
        "min_keyframes": params.min_keyframes,
        "ground_truth_leaves_out": "person (transient)",
    });
    Ok(json)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector6;
    use rvipe_calib::Se3;

    /// A camera turning in place (positions within a millimetre) and its estimate in
    /// another metric frame.
    fn turning(poses: usize) -> (Vec<StampedPose>, Vec<StampedPose>, Se3) {
        let est_from_gt = Se3::exp(&Vector6::new(0.4, -0.2, 1.1, 0.3, -0.5, 0.2));
        let gt: Vec<StampedPose> = (0..poses)
            .map(|k| StampedPose {
                timestamp_s: k as f64,
                world_from_camera: Se3::exp(&Vector6::new(
                    1.0 + 1e-3 * (k as f64).sin(),
                    2.0,
                    1.5,
                    0.0,
                    0.3 * k as f64,
                    0.05 * k as f64,
                )),
            })
            .collect();
        let est = gt
            .iter()
            .map(|p| StampedPose {
                world_from_camera: est_from_gt * p.world_from_camera,
                ..*p
            })
            .collect();
        (gt, est, est_from_gt)
    }

    #[test]
    fn a_metric_map_is_aligned_with_scale_one_from_as_little_as_one_keyframe() {
        for poses in [1, 6] {
            let (gt, est, est_from_gt) = turning(poses);
            let a = pose_alignment(&gt, &est, 0.02, MapScale::Metric).expect("metric alignment");
            assert_eq!(a.scale, 1.0);
            // A point of the estimated map lands where the ground truth has it.
            let p_gt = Vector3::new(0.7, -1.2, 3.4);
            let p_est = est_from_gt.transform_point(&p_gt);
            assert!((a.apply(&p_est) - p_gt).norm() < 1e-9, "{poses} poses");
        }
        // Without the metric scale one keyframe does not determine the map's alignment.
        let (gt, est, _) = turning(1);
        assert!(pose_alignment(&gt, &est, 0.02, MapScale::FromPositions).is_err());
    }
}
