//! Semantic map metrics following the RayFronts / Replica protocol: the ground truth is
//! voxelised by majority label, every predicted voxel carries the class whose (prompt
//! averaged) text embedding it scores highest, the predictions vote onto the ground
//! truth voxels by k nearest neighbours, and the confusion gives per-class IoU, mIoU,
//! frequency-weighted mIoU (f-mIoU) and accuracy, with and without the background
//! classes. Pure: points and labels in, numbers out.

use std::collections::HashMap;

/// A labelled voxel: centre and class.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LabelledVoxel {
    /// Position.
    pub position: [f32; 3],
    /// Class id.
    pub class: u8,
}

/// Voxelises labelled points (side `voxel`) and keeps each voxel's majority class
/// (ties: the lower id); positions are voxel centres. `classes` bounds the ids (larger
/// ones are ignored).
pub fn voxelize_majority(
    points: impl IntoIterator<Item = ([f64; 3], u8)>,
    voxel: f64,
    classes: usize,
) -> Vec<LabelledVoxel> {
    let mut votes: HashMap<[i32; 3], Vec<u32>> = HashMap::new();
    for (p, c) in points {
        if (c as usize) >= classes || !p.iter().all(|x| x.is_finite()) {
            continue;
        }
        let key = p.map(|x| (x / voxel).floor() as i32);
        votes.entry(key).or_insert_with(|| vec![0; classes])[c as usize] += 1;
    }
    let mut out: Vec<LabelledVoxel> = votes
        .into_iter()
        .map(|(key, v)| {
            let class = (0..classes)
                .max_by_key(|&c| (v[c], std::cmp::Reverse(c)))
                .unwrap_or(0);
            LabelledVoxel {
                position: key.map(|k| ((k as f64 + 0.5) * voxel) as f32),
                class: class as u8,
            }
        })
        .collect();
    out.sort_by(|a, b| {
        a.position
            .partial_cmp(&b.position)
            .unwrap_or(std::cmp::Ordering::Equal)
    });
    out
}

/// For every ground-truth position, the majority class of its `k` nearest predictions
/// within `radius` (ties: the nearest); `None` when no prediction is that close.
pub fn knn_vote(
    truth: &[LabelledVoxel],
    predicted: &[LabelledVoxel],
    k: usize,
    radius: f32,
) -> Vec<Option<u8>> {
    let cell = radius.max(1e-6);
    let key = |p: [f32; 3]| p.map(|x| (x / cell).floor() as i32);
    let mut grid: HashMap<[i32; 3], Vec<usize>> = HashMap::new();
    for (i, p) in predicted.iter().enumerate() {
        grid.entry(key(p.position)).or_default().push(i);
    }
    let mut near: Vec<(f32, u8)> = Vec::new();
    truth
        .iter()
        .map(|t| {
            near.clear();
            let [x, y, z] = key(t.position);
            for dz in -1..=1 {
                for dy in -1..=1 {
                    for dx in -1..=1 {
                        for &i in grid.get(&[x + dx, y + dy, z + dz]).into_iter().flatten() {
                            let p = predicted[i].position;
                            let d2 = (0..3).map(|a| (p[a] - t.position[a]).powi(2)).sum::<f32>();
                            if d2 <= radius * radius {
                                near.push((d2, predicted[i].class));
                            }
                        }
                    }
                }
            }
            if near.is_empty() {
                return None;
            }
            near.sort_by(|a, b| a.0.total_cmp(&b.0));
            near.truncate(k.max(1));
            let mut counts: HashMap<u8, (usize, usize)> = HashMap::new();
            for (rank, &(_, c)) in near.iter().enumerate() {
                let e = counts.entry(c).or_insert((0, rank));
                e.0 += 1;
            }
            counts
                .into_iter()
                .max_by_key(|&(_, (n, first))| (n, std::cmp::Reverse(first)))
                .map(|(c, _)| c)
        })
        .collect()
}

/// Per-class and summary figures.
#[derive(Debug, Clone, PartialEq)]
pub struct SemanticMetrics {
    /// Mean IoU over the classes present in the ground truth.
    pub miou: f64,
    /// IoU weighted by each class's share of the ground-truth voxels.
    pub fmiou: f64,
    /// Share of ground-truth voxels whose predicted class is right.
    pub accuracy: f64,
    /// Ground-truth voxels counted.
    pub voxels: usize,
    /// `(class, IoU, ground-truth voxels)` for every class present in the ground truth.
    pub per_class: Vec<(u8, f64, usize)>,
}

/// Metrics over the ground-truth voxels whose class is in `classes` (others are left
/// out entirely, as RayFronts does for background); a prediction outside `classes` or
/// missing counts as wrong.
pub fn metrics(
    truth: &[LabelledVoxel],
    predicted: &[Option<u8>],
    classes: &[u8],
) -> SemanticMetrics {
    let mut tp: HashMap<u8, usize> = HashMap::new();
    let mut fp: HashMap<u8, usize> = HashMap::new();
    let mut gt: HashMap<u8, usize> = HashMap::new();
    let (mut correct, mut total) = (0usize, 0usize);
    for (t, p) in truth.iter().zip(predicted) {
        if !classes.contains(&t.class) {
            continue;
        }
        total += 1;
        *gt.entry(t.class).or_default() += 1;
        match p {
            Some(c) if *c == t.class => {
                correct += 1;
                *tp.entry(*c).or_default() += 1;
            }
            Some(c) if classes.contains(c) => *fp.entry(*c).or_default() += 1,
            _ => {}
        }
    }
    let mut per_class: Vec<(u8, f64, usize)> = gt
        .iter()
        .map(|(&c, &n)| {
            let t = tp.get(&c).copied().unwrap_or(0);
            let union = n + fp.get(&c).copied().unwrap_or(0);
            (c, t as f64 / union.max(1) as f64, n)
        })
        .collect();
    per_class.sort_by_key(|x| x.0);
    let miou = per_class.iter().map(|x| x.1).sum::<f64>() / per_class.len().max(1) as f64;
    let fmiou = per_class.iter().map(|x| x.1 * x.2 as f64).sum::<f64>() / total.max(1) as f64;
    SemanticMetrics {
        miou,
        fmiou,
        accuracy: correct as f64 / total.max(1) as f64,
        voxels: total,
        per_class,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f32, class: u8) -> LabelledVoxel {
        LabelledVoxel {
            position: [x, 0.0, 0.0],
            class,
        }
    }

    #[test]
    fn majority_voxelisation_and_knn_vote() {
        let pts = [
            ([0.01, 0.0, 0.0], 1),
            ([0.02, 0.0, 0.0], 1),
            ([0.03, 0.0, 0.0], 2),
            ([0.31, 0.0, 0.0], 2),
        ];
        let vox = voxelize_majority(pts, 0.1, 4);
        assert_eq!(vox.len(), 2);
        assert_eq!(vox[0].class, 1);
        assert!((vox[0].position[0] - 0.05).abs() < 1e-6);
        assert_eq!(vox[1].class, 2);
        let pred = [v(0.0, 1), v(0.1, 1), v(0.2, 3), v(0.32, 2)];
        let votes = knn_vote(&vox, &pred, 3, 0.11);
        assert_eq!(votes, vec![Some(1), Some(2)]);
        assert_eq!(knn_vote(&[v(5.0, 0)], &pred, 3, 0.1), vec![None]);
    }

    #[test]
    fn iou_accuracy_and_frequency_weighting() {
        // GT: four of class 1, two of class 2; predictions: 3 right of class 1, one
        // class-1 voxel called 2, one class-2 right, one missing.
        let truth = [
            v(0.0, 1),
            v(1.0, 1),
            v(2.0, 1),
            v(3.0, 1),
            v(4.0, 2),
            v(5.0, 2),
        ];
        let pred = [Some(1), Some(1), Some(1), Some(2), Some(2), None];
        let m = metrics(&truth, &pred, &[1, 2]);
        // IoU(1) = 3 / 4; IoU(2) = 1 / (2 + 1).
        assert!((m.per_class[0].1 - 0.75).abs() < 1e-12);
        assert!((m.per_class[1].1 - 1.0 / 3.0).abs() < 1e-12);
        assert!((m.miou - (0.75 + 1.0 / 3.0) / 2.0).abs() < 1e-12);
        assert!((m.fmiou - (0.75 * 4.0 + 2.0 / 3.0) / 6.0).abs() < 1e-12);
        assert!((m.accuracy - 4.0 / 6.0).abs() < 1e-12);
        // Without class 2 (as background is dropped): only class 1 counts.
        let m = metrics(&truth, &pred, &[1]);
        assert_eq!(m.voxels, 4);
        assert!((m.accuracy - 0.75).abs() < 1e-12);
        assert!((m.miou - 0.75).abs() < 1e-12);
    }
}
