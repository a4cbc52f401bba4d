//! Depth priors for keyframes (paper Sec. III-A item 7): a depth model's prediction (or
//! the simulator's SIMULATED oracle depth) on the 8-pixel grid, turned into the BA's
//! disparity prior `E_reg = α_disp·Σ(d − d_prior)²`.
//!
//! - Metric depth `z` (metres): `d_prior = 1/z`, used as given; after the warm-up a
//!   new keyframe also starts from it.
//! - Relative depth (unknown scale): `1/z` times the scale that matches the keyframe's
//!   current disparities (the median ratio).
//! - Relative inverse depth (unknown scale and shift, as MiDaS / Depth Anything):
//!   `s·v + t` fitted to the current disparities by Huber-reweighted least squares.
//!
//! The warm-up solve runs without the priors (with intrinsics free, a metric prior
//! pulls the focal length along with the scale: docs/design-notes.md).
//! After it the window is rescaled to the metric priors (the median ratio of the SLAM
//! disparities to the priors) or relative priors are aligned again to the solved
//! disparities, one more solve runs with them (intrinsics fixed), and from then on BA
//! uses them. During the warm-up a relative prior is aligned to the keyframe's starting
//! disparities (the first keyframe's: scaled so its median equals the initial
//! disparity). Cells whose value is not usable (non-positive depth, NaN) get no prior
//! (NaN, which the BA skips); a prior with fewer than half its cells usable is
//! rejected.

use crate::ba::Keyframe;

/// What a depth prior callback wrote.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum DepthPriorKind {
    /// Depth in metres.
    Metric,
    /// Depth up to an unknown scale.
    Relative,
    /// Inverse depth up to an unknown scale and shift.
    Inverse,
}

/// Computes a keyframe's depth prior: fills the buffer with one value per grid cell
/// (pixel-major, `width/8 · height/8`) and says what the values are, or says why not.
pub type DepthFn<'a> = &'a mut dyn FnMut(&mut Vec<f32>) -> Result<DepthPriorKind, String>;

/// The disparity prior of `values` (one per cell) of `kind`, aligned to `current`
/// disparities (`None` for the first keyframe: then a relative prior gets median
/// `initial`). Errors say why the prior was rejected.
pub fn disparity_prior(
    values: &[f32],
    kind: DepthPriorKind,
    current: Option<&[f64]>,
    initial: f64,
) -> Result<Vec<f64>, String> {
    let raw: Vec<f64> = values
        .iter()
        .map(|&v| {
            let v = f64::from(v);
            match kind {
                DepthPriorKind::Metric | DepthPriorKind::Relative if v > 0.0 && v.is_finite() => {
                    1.0 / v
                }
                DepthPriorKind::Inverse if v.is_finite() => v,
                _ => f64::NAN,
            }
        })
        .collect();
    let usable = raw.iter().filter(|v| v.is_finite()).count();
    if usable * 2 < raw.len() || usable == 0 {
        return Err(format!(
            "depth prior: only {usable} of {} cells usable",
            raw.len()
        ));
    }
    if let Some(c) = current
        && c.len() != raw.len()
    {
        return Err(format!(
            "depth prior has {} cells, the grid {}",
            raw.len(),
            c.len()
        ));
    }
    let (scale, shift) = match (kind, current) {
        (DepthPriorKind::Metric, _) => (1.0, 0.0),
        (_, None) => (initial / median(raw.iter().copied()).unwrap_or(1.0), 0.0),
        (DepthPriorKind::Relative, Some(c)) => {
            let ratios = c
                .iter()
                .zip(&raw)
                .filter(|(d, r)| r.is_finite() && **r > 0.0 && **d > 0.0)
                .map(|(d, r)| d / r);
            (median(ratios).unwrap_or(1.0), 0.0)
        }
        (DepthPriorKind::Inverse, Some(c)) => fit_affine(&raw, c),
    };
    // A shifted fit can leave some cells at or below zero: those get no prior.
    Ok(raw
        .iter()
        .map(|v| scale * v + shift)
        .map(|v| if v > 0.0 { v } else { f64::NAN })
        .collect())
}

/// The keyframes' depth priors as one part of the tracker: what kind came, the buffer a
/// callback fills, the priors that failed, and the metric scales of the keyframes that
/// left the window.
#[derive(Debug)]
pub(super) struct DepthPriors {
    /// The first keyframe's disparity (1/map unit): a relative prior's median there.
    initial: f64,
    /// What the depth priors are, once one came.
    kind: Option<DepthPriorKind>,
    buf: Vec<f32>,
    /// Keyframes whose depth prior could not be computed or was rejected (kept without).
    failures: usize,
    /// See [`super::Tracker::prior_scales`].
    scales: Vec<f64>,
}

impl DepthPriors {
    /// No prior yet; a relative one on the first keyframe gets median `initial`
    /// (1/map unit, the tracker's `ba.initial_disparity`).
    pub(super) fn new(initial: f64) -> Self {
        Self {
            initial,
            kind: None,
            buf: Vec::new(),
            failures: 0,
            scales: Vec::new(),
        }
    }

    /// Asks `depth` for a new keyframe's prior and turns it into disparities aligned to
    /// `disparity` (the keyframe's starting disparities; `first`: the first keyframe's
    /// constant guess). Returns the starting
    /// disparities — the prior's where it is metric and `initialised` (the warm-up is
    /// done), else `disparity` — and the prior. A failed prior is counted and left out.
    pub(super) fn for_keyframe(
        &mut self,
        depth: Option<DepthFn>,
        mut disparity: Vec<f64>,
        first: bool,
        initialised: bool,
    ) -> (Vec<f64>, Option<Vec<f64>>) {
        let Some(depth) = depth else {
            return (disparity, None);
        };
        let mut values = std::mem::take(&mut self.buf);
        let n = disparity.len();
        let result = depth(&mut values).and_then(|kind| {
            if values.len() != n {
                return Err(format!(
                    "depth prior has {} cells, the grid {n}",
                    values.len()
                ));
            }
            let current = (!first).then_some(&disparity[..]);
            disparity_prior(&values, kind, current, self.initial).map(|p| (kind, p))
        });
        self.buf = values;
        match result {
            Ok((kind, prior)) => {
                self.kind = Some(kind);
                if initialised && kind == DepthPriorKind::Metric {
                    for (d, p) in disparity.iter_mut().zip(&prior) {
                        if p.is_finite() {
                            *d = *p;
                        }
                    }
                }
                (disparity, Some(prior))
            }
            Err(_) => {
                self.failures += 1;
                (disparity, None)
            }
        }
    }

    /// After the warm-up solve: rescales `keyframes` to the metric priors, or aligns the
    /// relative priors again to the solved disparities. Returns whether any prior came.
    pub(super) fn adopt(&self, keyframes: &mut [Keyframe]) -> bool {
        let Some(kind) = self.kind else {
            return false;
        };
        if kind == DepthPriorKind::Metric {
            // Metric depth = k · SLAM depth, k = d_slam / d_prior.
            let ratios = keyframes.iter().flat_map(|kf| {
                let prior = kf.disparity_prior.as_deref().unwrap_or(&[]);
                prior
                    .iter()
                    .zip(&kf.disparity)
                    .filter(|(p, d)| p.is_finite() && **p > 0.0 && **d > 0.0)
                    .map(|(p, d)| d / p)
            });
            let Some(k) = median(ratios).filter(|k| k.is_finite() && *k > 0.0) else {
                return false;
            };
            for kf in keyframes.iter_mut() {
                kf.camera_from_world.translation *= k;
                for d in kf.disparity.iter_mut() {
                    *d /= k;
                }
            }
            return true;
        }
        for kf in keyframes.iter_mut() {
            let Some(prior) = kf.disparity_prior.as_ref() else {
                continue;
            };
            // The aligned prior is an affine (or scaled) image of the raw one: align it.
            let values: Vec<f32> = prior
                .iter()
                .map(|&p| match kind {
                    DepthPriorKind::Relative => (1.0 / p) as f32,
                    _ => p as f32,
                })
                .collect();
            if let Ok(p) = disparity_prior(&values, kind, Some(&kf.disparity), self.initial) {
                kf.disparity_prior = Some(p);
            }
        }
        true
    }

    /// Records the metric scale of keyframe `kf` leaving the window, over the cells
    /// `weighed` (those an edge of it weighs), if its prior is metric: the median of the
    /// map's disparity over the prior's (see [`super::Tracker::prior_scales`]).
    pub(super) fn record_scale(&mut self, kf: &Keyframe, weighed: &[bool]) {
        if self.kind != Some(DepthPriorKind::Metric) {
            return;
        }
        let Some(prior) = kf.disparity_prior.as_deref() else {
            return;
        };
        let scale = median(
            prior
                .iter()
                .zip(&kf.disparity)
                .zip(weighed)
                .filter(|((p, d), w)| **w && p.is_finite() && **p > 0.0 && **d > 0.0)
                .map(|((p, d), _)| d / p),
        );
        self.scales.extend(scale);
    }

    /// The scales recorded, in order.
    pub(super) fn scales(&self) -> &[f64] {
        &self.scales
    }

    /// Keyframes whose depth prior could not be computed or was rejected.
    pub(super) fn failures(&self) -> usize {
        self.failures
    }
}

fn median(values: impl Iterator<Item = f64>) -> Option<f64> {
    let mut v: Vec<f64> = values.filter(|v| v.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    let mid = v.len() / 2;
    Some(*v.select_nth_unstable_by(mid, f64::total_cmp).1)
}

/// `(s, t)` minimising `Σ ρ(s·raw + t − current)` with Huber ρ at 10% of the current
/// median disparity, by iteratively reweighted least squares.
fn fit_affine(raw: &[f64], current: &[f64]) -> (f64, f64) {
    let pairs: Vec<(f64, f64)> = raw
        .iter()
        .zip(current)
        .filter(|(r, d)| r.is_finite() && d.is_finite())
        .map(|(&r, &d)| (r, d))
        .collect();
    let delta = 0.1
        * median(pairs.iter().map(|p| p.1))
            .unwrap_or(1.0)
            .abs()
            .max(1e-9);
    let (mut s, mut t) = (1.0, 0.0);
    for iteration in 0..8 {
        let (mut sw, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for &(x, y) in &pairs {
            let r = (s * x + t - y).abs();
            let w = if iteration == 0 || r <= delta {
                1.0
            } else {
                delta / r
            };
            sw += w;
            sx += w * x;
            sy += w * y;
            sxx += w * x * x;
            sxy += w * x * y;
        }
        let det = sw * sxx - sx * sx;
        if det.abs() < 1e-12 * sw * sw.max(1.0) {
            // A flat prior: match the medians with the scale alone.
            let m = median(pairs.iter().map(|p| p.0)).unwrap_or(1.0);
            return (median(pairs.iter().map(|p| p.1)).unwrap_or(1.0) / m, 0.0);
        }
        s = (sw * sxy - sx * sy) / det;
        t = (sy - s * sx) / sw;
    }
    (s, t)
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn each_kind_becomes_the_disparity_it_stands_for() {
        let depth: Vec<f32> = (0..100).map(|i| 1.0 + 0.03 * i as f32).collect();
        let truth: Vec<f64> = depth.iter().map(|&z| 1.0 / f64::from(z)).collect();
        // Metric: as given, whatever the current disparities.
        let p = disparity_prior(&depth, DepthPriorKind::Metric, None, 0.5).unwrap();
        assert!(p.iter().zip(&truth).all(|(a, b)| (a - b).abs() < 1e-6));
        // Relative (depth ×3): the scale comes from the current disparities (truth / 2).
        let current: Vec<f64> = truth.iter().map(|d| 0.5 * d).collect();
        let scaled: Vec<f32> = depth.iter().map(|z| 3.0 * z).collect();
        let p = disparity_prior(&scaled, DepthPriorKind::Relative, Some(&current), 0.5).unwrap();
        assert!(p.iter().zip(&current).all(|(a, b)| (a - b).abs() < 1e-6));
        // Inverse with scale and shift, and 10% outliers among the current disparities.
        let inverse: Vec<f32> = truth.iter().map(|d| (4.0 * d + 0.2) as f32).collect();
        let mut noisy = current.clone();
        for v in noisy.iter_mut().step_by(10) {
            *v *= 3.0;
        }
        let p = disparity_prior(&inverse, DepthPriorKind::Inverse, Some(&noisy), 0.5).unwrap();
        let worst = p
            .iter()
            .zip(&current)
            .map(|(a, b)| (a / b - 1.0).abs())
            .fold(0.0, f64::max);
        assert!(worst < 0.02, "{worst}");
        // The first keyframe: a relative prior takes the initial median.
        let p = disparity_prior(&scaled, DepthPriorKind::Relative, None, 0.5).unwrap();
        let mid = median(p.iter().copied()).unwrap();
        assert!((mid - 0.5).abs() < 1e-9);
    }

    #[test]
    fn unusable_cells_get_no_prior_and_a_mostly_unusable_prior_is_rejected() {
        let mut depth = vec![2.0f32; 10];
        depth[3] = f32::NAN;
        depth[4] = -1.0;
        let p = disparity_prior(&depth, DepthPriorKind::Metric, None, 0.5).unwrap();
        assert!(p[3].is_nan() && p[4].is_nan() && (p[0] - 0.5).abs() < 1e-12);
        let bad = vec![f32::NAN; 10];
        assert!(disparity_prior(&bad, DepthPriorKind::Metric, None, 0.5).is_err());
        let current = vec![0.5; 9];
        assert!(disparity_prior(&depth, DepthPriorKind::Relative, Some(&current), 0.5).is_err());
    }
}
