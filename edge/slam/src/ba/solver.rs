//! Linearisation, Schur complement, damped Cholesky solve and the Levenberg–Marquardt
//! loop of dense bundle adjustment. All scratch space lives in [`BundleAdjuster`] and
//! is sized when the graph's structure changes, so steady-state iterations only reuse
//! it.

#[cfg(feature = "embedding-residual")]
use super::embed::CellGram;
use super::graph::Graph;
use super::linearize::linearize_keyframe;
use super::pixels::{
    DIAGONAL_FLOOR, EdgeLin, KeyframeLin, LOCAL, PixelContext, block_slots, energy_keyframe,
};
use super::schur::{Scratch, back_substitute, schur_keyframe};
use super::{BaConfig, BaError, BaReport, StabilityCells, stability_field};
use crate::kernel::Kernel;
use faer::dyn_stack::{MemStack, StackReq};
use faer::linalg::cholesky::llt;
use nalgebra::Vector6;
use rayon::prelude::*;
use rvipe_calib::{Pinhole, Se3};

#[cfg(feature = "embedding-residual")]
mod embedding;
mod given;
mod priors;

/// Dense bundle adjustment with reusable scratch space.
#[derive(Debug, Clone)]
pub struct BundleAdjuster {
    config: BaConfig,
    pose_slot: Vec<Option<usize>>,
    k_slot: Option<usize>,
    n_c: usize,
    structure: Vec<(usize, usize)>,
    pixels: usize,
    kf: Vec<KeyframeLin>,
    h: Vec<f64>,
    g: Vec<f64>,
    s: faer::Mat<f64>,
    rhs: faer::Mat<f64>,
    /// Scratch of the in-place Cholesky factorisation and solve.
    cholesky_scratch: Scratch,
    delta_c: Vec<f64>,
    stability: Option<Vec<Vec<f64>>>,
    /// Leading embedding components packed per keyframe (see `compact_embeddings`),
    /// refreshed by [`Self::prepare`].
    #[cfg(feature = "embedding-residual")]
    packed: Vec<Vec<f32>>,
    /// The packed embeddings' cell Gram matrices (see `cell_grams`), refreshed with them.
    #[cfg(feature = "embedding-residual")]
    grams: Vec<Vec<CellGram>>,
    /// A stability field given by the caller, used instead of the embedding-based one.
    given_stability: Option<Vec<Vec<f64>>>,
    /// Per keyframe and cell, the caller's weight on its residuals (see
    /// [`Self::set_cell_weights`]).
    cell_weights: Option<Vec<Vec<f32>>>,
    backup_poses: Vec<Se3>,
    backup_k: Pinhole,
    principal_centre: (f64, f64),
}

/// Where local parameter `p` of an edge lands in the camera vector.
#[inline]
fn local_slot(p: usize, si: Option<usize>, sj: Option<usize>, sk: Option<usize>) -> Option<usize> {
    match p {
        0..6 => si.map(|s| s + p),
        6..12 => sj.map(|s| s + p - 6),
        _ => sk.map(|s| s + p - 12),
    }
}

impl BundleAdjuster {
    /// An adjuster for `config`; scratch space is sized on first use.
    pub fn new(config: BaConfig) -> Self {
        Self {
            config,
            pose_slot: Vec::new(),
            k_slot: None,
            n_c: 0,
            structure: Vec::new(),
            pixels: 0,
            kf: Vec::new(),
            h: Vec::new(),
            g: Vec::new(),
            s: faer::Mat::zeros(0, 0),
            rhs: faer::Mat::zeros(0, 1),
            cholesky_scratch: Scratch::new(StackReq::EMPTY),
            delta_c: Vec::new(),
            stability: None,
            #[cfg(feature = "embedding-residual")]
            packed: Vec::new(),
            #[cfg(feature = "embedding-residual")]
            grams: Vec::new(),
            given_stability: None,
            cell_weights: None,
            backup_poses: Vec::new(),
            backup_k: Pinhole::new(1.0, 1.0, 0.0, 0.0),
            principal_centre: (0.0, 0.0),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &BaConfig {
        &self.config
    }

    /// Replaces the configuration (the scratch space is kept).
    pub fn set_config(&mut self, config: BaConfig) {
        self.config = config;
        self.structure.clear();
    }

    /// Dimension of the reduced camera system (6 per free pose, 4 for intrinsics).
    pub fn reduced_dimension(&self) -> usize {
        self.n_c
    }

    /// Whether the layout and scratch space were sized for `graph`'s structure (its
    /// edges, pixels and keyframes).
    fn same_layout(&self, graph: &Graph) -> bool {
        self.structure.len() == graph.edges.len()
            && self
                .structure
                .iter()
                .zip(&graph.edges)
                .all(|(s, e)| *s == (e.i, e.j))
            && self.pixels == graph.pixels()
            && self.pose_slot.len() == graph.keyframes.len()
    }

    /// Sizes the layout and scratch space for `graph` when its structure changed, and
    /// packs the embeddings BA samples.
    fn prepare(&mut self, graph: &Graph) -> Result<(), BaError> {
        graph.validate()?;
        #[cfg(feature = "embedding-residual")]
        self.pack_embeddings(graph);
        if self.same_layout(graph) {
            return Ok(());
        }
        let n = graph.pixels();
        let nk = graph.keyframes.len();
        self.pose_slot = (0..nk)
            .map(|k| {
                (k >= self.config.fixed_poses)
                    .then_some(6 * (k.saturating_sub(self.config.fixed_poses)))
            })
            .collect();
        let free = nk.saturating_sub(self.config.fixed_poses);
        self.k_slot = self.config.optimize_intrinsics.then_some(6 * free);
        self.n_c = 6 * free
            + if self.config.optimize_intrinsics {
                4
            } else {
                0
            };
        self.h = vec![0.0; self.n_c * self.n_c];
        self.g = vec![0.0; self.n_c];
        self.s = faer::Mat::zeros(self.n_c, self.n_c);
        self.rhs = faer::Mat::zeros(self.n_c, 1);
        let par = faer::Par::Seq;
        self.cholesky_scratch = Scratch::new(
            llt::factor::cholesky_in_place_scratch::<f64>(self.n_c, par, Default::default())
                .or(llt::solve::solve_in_place_scratch::<f64>(self.n_c, 1, par)),
        );
        self.delta_c = vec![0.0; self.n_c];
        // The buffers of the previous layout are refilled (a new keyframe changes the
        // layout, so each keyframe's first solve would otherwise allocate them all).
        let mut spare_kf = std::mem::take(&mut self.kf);
        let mut spare_edges: Vec<EdgeLin> = spare_kf
            .iter_mut()
            .flat_map(|k| k.edges.drain(..))
            .collect();
        self.kf = (0..nk)
            .map(|i| {
                let mut kl = spare_kf.pop().unwrap_or_default();
                let mut edges = std::mem::take(&mut kl.edges);
                edges.extend(
                    graph
                        .edges
                        .iter()
                        .enumerate()
                        .filter(|(_, e)| e.i == i)
                        .map(|(k, e)| {
                            let mut lin = spare_edges.pop().unwrap_or_else(EdgeLin::empty);
                            lin.reset(k, e.j, n);
                            lin
                        }),
                );
                let l = 10 + 6 * edges.len();
                let nr = 6 * edges.len()
                    + if self.config.optimize_intrinsics {
                        4
                    } else {
                        0
                    };
                kl.reset(edges, n, (l, nr), i < self.config.frozen_disparities);
                let mut active = std::mem::take(&mut kl.active);
                active.extend(
                    block_slots(i, &kl, &self.pose_slot, self.k_slot)
                        .enumerate()
                        .filter_map(|(p, slot)| slot.map(|s| (p, s))),
                );
                kl.active = active;
                kl
            })
            .collect();
        self.backup_poses = vec![Se3::identity(); nk];
        self.structure = graph.edges.iter().map(|e| (e.i, e.j)).collect();
        self.pixels = n;
        self.principal_centre = (
            0.5 * (graph.width as f64 - 1.0),
            0.5 * (graph.height as f64 - 1.0),
        );
        Ok(())
    }

    /// Linearises every term at the current estimate, every embedding term exactly (as
    /// a solve starts); returns the energy. Robust weights are recomputed here (IRLS)
    /// and frozen until the next call.
    pub fn linearize(&mut self, graph: &Graph) -> Result<f64, BaError> {
        self.prepare(graph)?;
        #[cfg(feature = "embedding-residual")]
        self.forget_embedding_models();
        self.linearize_both(graph).map(|(now, _)| now)
    }

    /// [`Self::linearize`] as each iteration of [`Self::optimize`] runs it: with the
    /// layout and the packed embeddings of the last [`Self::linearize`] or
    /// [`Self::optimize`] (the leading `embed_k` components are copied once per solve,
    /// not per iteration), so the keyframes' embeddings must not have changed since. A
    /// graph whose structure changed is prepared (and packed) first.
    pub fn linearize_again(&mut self, graph: &Graph) -> Result<f64, BaError> {
        if !self.same_layout(graph) {
            self.prepare(graph)?;
        }
        self.linearize_both(graph).map(|(now, _)| now)
    }

    /// [`Self::linearize`], also returning the energy of the current state under the
    /// previous linearisation's robust weights — what [`Self::energy`] would have
    /// returned before this call — so a step can be judged without a separate pass.
    /// The graph's structure and embeddings are those of the last [`Self::prepare`].
    fn linearize_both(&mut self, graph: &Graph) -> Result<(f64, f64), BaError> {
        let config = self.config;
        let stability = self.stability.as_deref();
        let cell_weights = self.cell_weights.as_deref();
        #[cfg(feature = "embedding-residual")]
        let (packed, grams) = (&self.packed, &self.grams);
        let work = |(i, kl): (usize, &mut KeyframeLin)| {
            let ctx = PixelContext {
                graph,
                config: &config,
                stability,
                cell_weights,
                #[cfg(feature = "embedding-residual")]
                compact: packed,
                #[cfg(feature = "embedding-residual")]
                grams,
            };
            linearize_keyframe(&ctx, i, kl)
        };
        let add = |a: (f64, f64), b: (f64, f64)| (a.0 + b.0, a.1 + b.1);
        let (energy, mut previous) = if config.parallel {
            // One task per keyframe: their edge counts differ (1 to 4 in the bench's
            // window), and halves split once left one core idle for a third of the pass.
            self.kf
                .par_iter_mut()
                .enumerate()
                .with_max_len(1)
                .map(work)
                .reduce(|| (0.0, 0.0), add)
        } else {
            self.kf
                .iter_mut()
                .enumerate()
                .map(work)
                .fold((0.0, 0.0), add)
        };
        // Assemble the camera system from the edges' local blocks.
        self.h.fill(0.0);
        self.g.fill(0.0);
        let n_c = self.n_c;
        for (i, kl) in self.kf.iter().enumerate() {
            for el in &kl.edges {
                let (si, sj, sk) = (self.pose_slot[i], self.pose_slot[el.j], self.k_slot);
                for p in 0..LOCAL {
                    let Some(a) = local_slot(p, si, sj, sk) else {
                        continue;
                    };
                    self.g[a] += el.g[p];
                    for q in 0..LOCAL {
                        if let Some(b) = local_slot(q, si, sj, sk) {
                            let (lo, hi) = if p <= q { (p, q) } else { (q, p) };
                            self.h[a * n_c + b] += el.h[lo * LOCAL + hi];
                        }
                    }
                }
            }
        }
        let mut energy = energy + self.kf.iter().map(|k| k.prior_energy).sum::<f64>();
        if let Some(sk) = self.k_slot {
            let w = config.principal_point_prior;
            let (cx0, cy0) = self.principal_centre;
            let k = graph.intrinsics;
            for (off, value, centre) in [(2, k.cx, cx0), (3, k.cy, cy0)] {
                let a = sk + off;
                self.h[a * n_c + a] += w;
                self.g[a] += w * (centre - value);
                energy += w * (value - centre).powi(2);
                previous += w * (value - centre).powi(2);
            }
        }
        if !energy.is_finite() || self.h.iter().any(|x| !x.is_finite()) {
            return Err(BaError::NonFinite("linearised system"));
        }
        Ok((energy, previous))
    }

    /// The camera-block gradient `Jᵀ W r` of the last linearisation (layout: 6 per
    /// free pose, oldest first, then `fx, fy, cx, cy` when optimised). It equals
    /// `−½ ∂E/∂δ` of [`Self::energy`] for left pose perturbations `δ`.
    pub fn camera_gradient(&self) -> &[f64] {
        &self.g
    }

    /// Adds the last linearisation's embedding counts to `report`.
    fn count_linearization(&self, report: &mut BaReport) {
        report.linearizations += 1;
        #[cfg(feature = "embedding-residual")]
        self.count_embedding_terms(report);
    }

    /// Pixel–edge flow residuals used by the last linearisation.
    pub fn residual_count(&self) -> usize {
        self.kf
            .iter()
            .flat_map(|k| k.edges.iter())
            .map(|e| e.residuals)
            .sum()
    }

    /// Eliminates the disparities (Schur complement), solves the damped reduced system
    /// by Cholesky and back-substitutes: the step is kept for [`Self::apply_step`].
    pub fn solve_step(&mut self, lambda: f64) -> Result<(), BaError> {
        let n_c = self.n_c;
        for a in 0..n_c {
            for b in 0..n_c {
                self.s[(a, b)] = self.h[a * n_c + b];
            }
            self.s[(a, a)] += lambda * self.h[a * n_c + a] + DIAGONAL_FLOOR;
            self.rhs[(a, 0)] = self.g[a];
        }
        let schur = |kl: &mut KeyframeLin| schur_keyframe(kl, lambda);
        if self.config.parallel {
            self.kf.par_iter_mut().with_max_len(1).for_each(schur);
        } else {
            self.kf.iter_mut().for_each(schur);
        }
        for kl in &self.kf {
            let l = kl.schur_rhs.len();
            for &(p, a) in &kl.active {
                self.rhs[(a, 0)] -= kl.schur_rhs[p];
                for &(q, b) in &kl.active {
                    self.s[(a, b)] -= kl.schur[p * l + q];
                }
            }
        }
        if n_c > 0 {
            // In place, in preallocated scratch: no allocation per iteration.
            let par = faer::Par::Seq;
            let stack = MemStack::new(&mut self.cholesky_scratch.buffer);
            llt::factor::cholesky_in_place(
                self.s.as_mut(),
                Default::default(),
                par,
                stack,
                Default::default(),
            )
            .map_err(|_| BaError::NotPositiveDefinite)?;
            let stack = MemStack::new(&mut self.cholesky_scratch.buffer);
            llt::solve::solve_in_place_with_conj(
                self.s.as_ref(),
                faer::Conj::No,
                self.rhs.as_mut(),
                par,
                stack,
            );
            for a in 0..n_c {
                self.delta_c[a] = self.rhs[(a, 0)];
            }
            if self.delta_c.iter().any(|x| !x.is_finite()) {
                return Err(BaError::NonFinite("camera step"));
            }
        }
        let delta_c = &self.delta_c;
        let back = |kl: &mut KeyframeLin| back_substitute(kl, delta_c);
        if self.config.parallel {
            self.kf.par_iter_mut().with_max_len(1).for_each(back);
        } else {
            self.kf.iter_mut().for_each(back);
        }
        Ok(())
    }

    /// Applies the last solved step to `graph` (saving the state for a rollback).
    pub fn apply_step(&mut self, graph: &mut Graph) {
        self.backup_k = graph.intrinsics;
        for (k, kf) in graph.keyframes.iter_mut().enumerate() {
            self.backup_poses[k] = kf.camera_from_world;
            let kl = &mut self.kf[k];
            kl.backup_disparity.copy_from_slice(&kf.disparity);
            if let Some(s) = self.pose_slot[k] {
                let xi = Vector6::from_column_slice(&self.delta_c[s..s + 6]);
                kf.camera_from_world = Se3::exp(&xi) * kf.camera_from_world;
            }
            for (d, dd) in kf.disparity.iter_mut().zip(&kl.delta_d) {
                *d = (*d + dd).max(self.config.min_disparity);
            }
        }
        if let Some(s) = self.k_slot {
            let mut k = graph.intrinsics.to_array();
            k.iter_mut()
                .zip(&self.delta_c[s..s + 4])
                .for_each(|(k, d)| *k += d);
            graph.intrinsics = Pinhole::from_array(k);
        }
    }

    /// Undoes the last [`Self::apply_step`].
    pub fn rollback(&self, graph: &mut Graph) {
        graph.intrinsics = self.backup_k;
        for (k, kf) in graph.keyframes.iter_mut().enumerate() {
            kf.camera_from_world = self.backup_poses[k];
            kf.disparity.copy_from_slice(&self.kf[k].backup_disparity);
        }
    }

    /// The energy of the current state with the robust weights (and the packed
    /// embeddings) of the last linearisation.
    pub fn energy(&self, graph: &Graph) -> f64 {
        let config = self.config;
        let ctx = PixelContext {
            graph,
            config: &config,
            stability: None,
            cell_weights: None,
            #[cfg(feature = "embedding-residual")]
            compact: &self.packed,
            #[cfg(feature = "embedding-residual")]
            grams: &self.grams,
        };
        let work = |(i, kl): (usize, &KeyframeLin)| energy_keyframe(&ctx, i, kl);
        let mut e: f64 = if config.parallel {
            self.kf
                .par_iter()
                .enumerate()
                .with_max_len(1)
                .map(work)
                .sum()
        } else {
            self.kf.iter().enumerate().map(work).sum()
        };
        if self.k_slot.is_some() {
            let (cx0, cy0) = self.principal_centre;
            let k = graph.intrinsics;
            e += config.principal_point_prior * ((k.cx - cx0).powi(2) + (k.cy - cy0).powi(2));
        }
        e
    }

    /// Runs damped Gauss–Newton for `config.iterations` linearisations, rolling back
    /// steps that raise the energy, or until a step lowers it by less than
    /// `config.min_relative_decrease`.
    pub fn optimize(&mut self, graph: &mut Graph) -> Result<BaReport, BaError> {
        self.optimize_within(graph, &mut || false)
    }

    /// [`Self::optimize`], stopping before any iteration after the first once
    /// `exhausted()` says the caller's time (or other budget) is spent; the state is
    /// then the last accepted one, consistently linearised (`BaReport::cut`).
    pub fn optimize_within(
        &mut self,
        graph: &mut Graph,
        exhausted: &mut dyn FnMut() -> bool,
    ) -> Result<BaReport, BaError> {
        self.prepare(graph)?;
        self.stability = match self.config.kernel {
            Kernel::Ark(_) => Some(match &self.given_stability {
                Some(field) => field.clone(),
                None => stability_field(graph, &self.config, StabilityCells::Confident),
            }),
            _ => None,
        };
        self.gate_priors(graph);
        // Every solve starts from exact embedding linearisations.
        #[cfg(feature = "embedding-residual")]
        self.forget_embedding_models();
        let mut report = BaReport::default();
        let mut e0 = self.linearize_both(graph)?.0;
        self.count_linearization(&mut report);
        report.initial_energy = e0;
        report.residuals = self.residual_count();
        if report.residuals == 0 {
            return Err(BaError::Empty {
                free_poses: self.pose_slot.iter().flatten().count(),
                residuals: 0,
            });
        }
        let mut lambda = self.config.lambda_init;
        'outer: for it in 0..self.config.iterations {
            if e0 <= 1e-15 * report.initial_energy {
                break; // converged to rounding
            }
            if it > 0 && exhausted() {
                report.cut = true;
                break;
            }
            let last = it + 1 == self.config.iterations;
            loop {
                match self.solve_step(lambda) {
                    Ok(()) => {}
                    Err(BaError::NotPositiveDefinite) => {
                        lambda *= 4.0;
                        if lambda > self.config.lambda_max {
                            break 'outer;
                        }
                        continue;
                    }
                    Err(e) => return Err(e),
                }
                self.apply_step(graph);
                // Judge the step by its energy under the current robust weights: on the
                // last iteration by a separate pass, otherwise while re-linearising.
                let (e1, relinearized) = if last {
                    (self.energy(graph), None)
                } else {
                    let (now, under_previous) = self.linearize_both(graph)?;
                    self.count_linearization(&mut report);
                    (under_previous, Some(now))
                };
                if e1.is_finite() && e1 < e0 {
                    report.accepted += 1;
                    lambda = if e1 < 0.999 * e0 {
                        (lambda * 0.5).max(self.config.lambda_min)
                    } else {
                        (lambda * 3.0).min(self.config.lambda_max)
                    };
                    let decrease = (e0 - e1) / e0;
                    e0 = relinearized.unwrap_or(e1);
                    report.residuals = self.residual_count();
                    if decrease < self.config.min_relative_decrease {
                        report.converged = true;
                        break 'outer;
                    }
                    break;
                }
                self.rollback(graph);
                report.rejected += 1;
                if relinearized.is_some() {
                    // The linearisation was of the rejected state: redo it here.
                    e0 = self.linearize_both(graph)?.0;
                    self.count_linearization(&mut report);
                }
                lambda *= 4.0;
                if lambda > self.config.lambda_max {
                    break 'outer;
                }
            }
        }
        report.final_energy = e0;
        report.lambda = lambda;
        Ok(report)
    }
}
