//! Dense correspondence on the flow grid: the [`FlowOperator`] trait and the built-in
//! classical operator, coarse-to-fine inverse-compositional alignment of the patch
//! behind each grid cell ([`PatchAligner`]).
//!
//! Grid convention: grid pixel `(x, y)` is the cell whose centre is full-resolution
//! pixel `(c·x + (c−1)/2, c·y + (c−1)/2)` for cells of `c` pixels (as
//! [`rvipe_calib::Pinhole::scaled`] places it); targets are in grid pixels of the
//! destination frame.

mod fill;
mod pyramid;

pub use pyramid::{GrayLevel, GrayPyramid, PyramidError, rgb_to_intensity};

/// Targets and per-axis confidences for every grid pixel of a source frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FlowField {
    /// Grid width.
    pub width: usize,
    /// Grid height.
    pub height: usize,
    /// Where each source cell is seen in the destination, grid pixels.
    pub target: Vec<[f32; 2]>,
    /// Confidence per axis in `[0, 1]` (0: no correspondence).
    pub weight: Vec<[f32; 2]>,
}

impl FlowField {
    /// A field for a `width × height` grid (zero weights).
    pub fn new(width: usize, height: usize) -> Self {
        Self {
            width,
            height,
            target: vec![[0.0; 2]; width * height],
            weight: vec![[0.0; 2]; width * height],
        }
    }
}

/// Why a flow computation cannot run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FlowError {
    /// Source and destination pyramids differ in size or depth.
    #[error("source and destination pyramids differ ({0})")]
    Mismatch(&'static str),
    /// The prior or output does not match the grid of the source image.
    #[error("{what} has {got} cells, the {width}×{height} grid needs {expected}")]
    BadGrid {
        /// Which buffer.
        what: &'static str,
        /// Cells given.
        got: usize,
        /// Cells needed.
        expected: usize,
        /// Grid width.
        width: usize,
        /// Grid height.
        height: usize,
    },
}

/// Computes dense correspondences between two frames, started from a prior.
pub trait FlowOperator {
    /// For every grid cell of `src`, where it is seen in `dst`, starting from
    /// `prior` (a target per cell, grid pixels); writes `out` (resized as needed).
    fn flow(
        &mut self,
        src: &GrayPyramid,
        dst: &GrayPyramid,
        prior: &[[f32; 2]],
        out: &mut FlowField,
    ) -> Result<(), FlowError>;

    /// A re-measurement of the pair `out` already holds (same grid): like
    /// [`flow`](Self::flow), except that the cells with `keep[cell]` set may keep their
    /// targets and weights in `out` (a caller sets it where the new prior lands on the
    /// previous target, so measuring again would find the same). The default measures
    /// every cell.
    fn update(
        &mut self,
        src: &GrayPyramid,
        dst: &GrayPyramid,
        prior: &[[f32; 2]],
        keep: &[bool],
        out: &mut FlowField,
    ) -> Result<(), FlowError> {
        let _ = keep;
        self.flow(src, dst, prior, out)
    }
}

/// Parameters of [`PatchAligner`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AlignerConfig {
    /// Cell side at full resolution, pixels (8: the H/8 grid).
    pub cell_px: usize,
    /// Patch side in samples at every pyramid level.
    pub patch: usize,
    /// Coarsest pyramid level used (0 = full resolution only).
    pub top_level: usize,
    /// Gauss–Newton iterations at the finest level, 1–64 (the tracker uses fewer once
    /// initialised: `flow.iterations`; why: docs/design-notes.md).
    pub iterations: usize,
    /// Gauss–Newton iterations at each coarser level.
    pub coarse_iterations: usize,
    /// Stop the finest level when the update is below this (pixels of that level).
    pub tolerance_px: f32,
    /// The same for the coarser levels, whose result only starts the next finer one
    /// (0.1 against 0.01 everywhere: a third less time on Castle-simu and Middlebury,
    /// end-point errors no worse).
    pub coarse_tolerance_px: f32,
    /// Residual scale for the photometric confidence (intensity, 0–1).
    pub residual_scale: f32,
    /// Structure-tensor scale for the per-axis confidence (sum of squared gradients).
    pub texture_scale: f32,
    /// Forward–backward disagreement scale for the confidence, full-resolution pixels.
    pub fb_scale_px: f32,
    /// Run the forward–backward check (off: half the work, confidence from the
    /// residual and texture only).
    pub forward_backward: bool,
    /// Cells below this confidence are re-aligned from the median of their confident
    /// neighbours (within `fill_radius` cells); 0 switches that pass off.
    pub fill_radius: usize,
    /// A cell's re-alignment is skipped when its neighbours' prediction lies within
    /// this many grid pixels of its own prior: started there it would end where its
    /// first alignment did (the cell still takes the prediction as its target).
    pub fill_min_shift: f32,
    /// Align only every `cell_stride`-th cell in each direction (the others keep their
    /// prior with zero weight): for a motion estimate that needs no dense field.
    pub cell_stride: usize,
    /// Predict an unconfident cell by the affine flow that best explains every aligned
    /// cell within the fill radius, weighed by their structure tensors, before the
    /// confident cells' prediction. Off by default (measured: docs/design-notes.md).
    pub structure_fill: bool,
}

impl Default for AlignerConfig {
    fn default() -> Self {
        Self {
            cell_px: 8,
            patch: 8,
            top_level: 3,
            iterations: 12,
            coarse_iterations: 12,
            tolerance_px: 0.01,
            coarse_tolerance_px: 0.1,
            residual_scale: 0.05,
            texture_scale: 0.003,
            fb_scale_px: 1.0,
            forward_backward: true,
            fill_radius: 2,
            fill_min_shift: 0.25,
            cell_stride: 1,
            structure_fill: false,
        }
    }
}

/// The built-in flow operator: per cell, translation-only inverse-compositional
/// Lucas–Kanade of the `patch × patch` samples around the cell centre, coarse to fine
/// from the prior; confidence from the final residual, the patch's structure tensor
/// (per axis) and a forward–backward check.
#[derive(Debug, Clone, Default)]
pub struct PatchAligner {
    /// Parameters.
    pub config: AlignerConfig,
    /// Template intensity, x and y gradients, one block each (`patch²`).
    template: [Vec<f32>; 3],
    /// The destination's samples at the current estimate.
    warped: Vec<f32>,
    confident: Vec<bool>,
    neighbours: Vec<f32>,
    scratch: Vec<f32>,
    /// Per cell of the field being measured, the smaller axis's texture factor of its
    /// first alignment (NaN where it was not aligned or its forward alignment failed):
    /// a bound on its confidence from any start, which the fill pass reads.
    texture: Vec<f32>,
    /// That factor of the last [`Self::cell`] call.
    last_texture: f32,
    /// Per cell, the information of its first alignment's displacement: its structure
    /// tensor `(Σgx², Σgxgy, Σgy²)` at full resolution times its photometric and
    /// forward–backward factors (zero where it was not aligned or failed), which the
    /// fill pass weighs its measurement by.
    information: Vec<[f32; 3]>,
    /// That of the last [`Self::cell`] call.
    last_information: [f32; 3],
    /// The targets as measured, before the fill pass replaces some.
    measured: Vec<[f32; 2]>,
    /// Scratch of the fill pass's structure-weighted fit.
    fit: Vec<[f64; 7]>,
}

/// Confidence above which a cell seeds its neighbours.
const SEED_CONFIDENCE: f32 = 0.5;

/// Result of aligning one patch.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Aligned {
    /// Position in the destination, full-resolution pixels.
    position: [f32; 2],
    /// RMS intensity residual at level 0.
    residual: f32,
    /// Structure tensor at level 0 `(Σgx², Σgx·gy, Σgy²)`.
    structure: [f32; 3],
}

impl PatchAligner {
    /// An aligner with `config`.
    pub fn new(config: AlignerConfig) -> Self {
        Self {
            config,
            ..Self::default()
        }
    }

    /// Aligns the patch around full-resolution point `p` of `src` into `dst`, starting
    /// at `q` (full resolution). `None` when the patch leaves the image or the system
    /// is degenerate.
    fn align(
        &mut self,
        src: &GrayPyramid,
        dst: &GrayPyramid,
        p: [f32; 2],
        q: [f32; 2],
    ) -> Option<Aligned> {
        let cfg = self.config;
        let top = cfg.top_level.min(src.levels.len() - 1);
        let n = cfg.patch * cfg.patch;
        for t in &mut self.template {
            t.resize(n, 0.0);
        }
        self.warped.resize(n, 0.0);
        // Level l coordinates: x_l = (x_0 + 0.5) / 2^l − 0.5.
        let to_level = |v: f32, l: usize| (v + 0.5) / (1 << l) as f32 - 0.5;
        let mut q_l = [to_level(q[0], top), to_level(q[1], top)];
        let mut result = None;
        for l in (0..=top).rev() {
            match self.align_level(src, dst, l, [to_level(p[0], l), to_level(p[1], l)], q_l) {
                Some(a) if l == 0 => result = Some(a),
                Some(a) => q_l = a.position,
                // A coarse level that does not fit (image border) is skipped.
                None if l > 0 => {}
                None => return None,
            }
            if l > 0 {
                q_l = [2.0 * (q_l[0] + 0.5) - 0.5, 2.0 * (q_l[1] + 0.5) - 0.5];
            }
        }
        result
    }

    /// Gauss–Newton at one level from `q` (level coordinates).
    fn align_level(
        &mut self,
        src: &GrayPyramid,
        dst: &GrayPyramid,
        l: usize,
        pl: [f32; 2],
        q: [f32; 2],
    ) -> Option<Aligned> {
        let cfg = self.config;
        let half = (cfg.patch as f32 - 1.0) * 0.5;
        let n = cfg.patch * cfg.patch;
        let (ls, ld) = (&src.levels[l], &dst.levels[l]);
        let side = cfg.patch;
        // Template and its gradients: one block each inside the image, else point by
        // point (None when a sample leaves the image).
        let [tv, tgx, tgy] = &mut self.template;
        let (x0, y0) = (pl[0] - half, pl[1] - half);
        let inside = ls.sample_block(&ls.data, x0, y0, side, tv)
            && ls.sample_block(&ls.gx, x0, y0, side, tgx)
            && ls.sample_block(&ls.gy, x0, y0, side, tgy);
        if !inside {
            for k in 0..n {
                let (x, y) = (x0 + (k % side) as f32, y0 + (k / side) as f32);
                tv[k] = ls.sample(&ls.data, x, y)?;
                tgx[k] = ls.sample(&ls.gx, x, y)?;
                tgy[k] = ls.sample(&ls.gy, x, y)?;
            }
        }
        // Hessian of the translation warp.
        let (mut hxx, mut hxy, mut hyy) = (0f32, 0f32, 0f32);
        for (gx, gy) in tgx.iter().zip(tgy.iter()) {
            hxx += gx * gx;
            hxy += gx * gy;
            hyy += gy * gy;
        }
        let det = hxx * hyy - hxy * hxy;
        if det.is_nan() || det <= 1e-12 {
            return None;
        }
        let (ixx, ixy, iyy) = (hyy / det, -hxy / det, hxx / det);
        let mut q = q;
        let mut residual = f32::INFINITY;
        let iterations = if l > 0 {
            cfg.coarse_iterations
        } else {
            cfg.iterations
        };
        for _ in 0..iterations {
            let (qx, qy) = (q[0] - half, q[1] - half);
            if !ld.sample_block(&ld.data, qx, qy, side, &mut self.warped) {
                for (k, v) in self.warped.iter_mut().enumerate() {
                    *v = ld.sample(&ld.data, qx + (k % side) as f32, qy + (k / side) as f32)?;
                }
            }
            let [bx, by, r2] = steepest_descent(&self.warped, tv, tgx, tgy);
            residual = (r2 / n as f32).sqrt();
            let (dx, dy) = (ixx * bx + ixy * by, ixy * bx + iyy * by);
            q = [q[0] - dx, q[1] - dy];
            let tolerance = if l > 0 {
                cfg.coarse_tolerance_px
            } else {
                cfg.tolerance_px
            };
            if dx * dx + dy * dy < tolerance * tolerance {
                break;
            }
        }
        Some(Aligned {
            position: q,
            residual,
            structure: [hxx, hxy, hyy],
        })
    }
}

/// `[Σ gx·e, Σ gy·e, Σ e²]` with `e = warped − template`, accumulated in 8 lanes (which
/// LLVM turns into SIMD registers; a single running sum it must keep scalar).
#[inline]
fn steepest_descent(warped: &[f32], tv: &[f32], tgx: &[f32], tgy: &[f32]) -> [f32; 3] {
    const L: usize = 8;
    let n = warped.len().min(tv.len()).min(tgx.len()).min(tgy.len());
    let full = n / L * L;
    let (mut bx, mut by, mut r2) = ([0f32; L], [0f32; L], [0f32; L]);
    let chunks = warped[..full]
        .chunks_exact(L)
        .zip(tv[..full].chunks_exact(L))
        .zip(tgx[..full].chunks_exact(L).zip(tgy[..full].chunks_exact(L)));
    for ((w, t), (gx, gy)) in chunks {
        for l in 0..L {
            let e = w[l] - t[l];
            bx[l] += gx[l] * e;
            by[l] += gy[l] * e;
            r2[l] += e * e;
        }
    }
    let mut out = [bx, by, r2].map(|lanes| lanes.iter().sum::<f32>());
    for k in full..n {
        let e = warped[k] - tv[k];
        out[0] += tgx[k] * e;
        out[1] += tgy[k] * e;
        out[2] += e * e;
    }
    out
}

impl PatchAligner {
    /// Aligns one cell centred at full-resolution `p` from `q0`: its target (grid
    /// pixels) and per-axis confidence, or `None` when alignment fails — or, with a
    /// `floor`, when the confidence cannot lie above it on both axes (known after the
    /// forward alignment: the forward–backward factor is at most 1, so that check is
    /// skipped then).
    fn cell(
        &mut self,
        src: &GrayPyramid,
        dst: &GrayPyramid,
        p: [f32; 2],
        q0: [f32; 2],
        floor: Option<f32>,
    ) -> Option<([f32; 2], [f32; 2])> {
        let cfg = self.config;
        let c = cfg.cell_px.max(1) as f32;
        let offset = (c - 1.0) * 0.5;
        let texture = |h: f32| h / (h + cfg.texture_scale);
        self.last_texture = f32::NAN;
        self.last_information = [0.0; 3];
        let fwd = self.align(src, dst, p, q0)?;
        let [hxx, _, hyy] = fwd.structure;
        // The source patch alone sets it: the same from wherever the alignment starts.
        self.last_texture = texture(hxx).min(texture(hyy));
        let photo = 1.0 / (1.0 + (fwd.residual / cfg.residual_scale).powi(2));
        if floor.is_some_and(|f| photo * self.last_texture <= f) {
            return None;
        }
        let agree = if cfg.forward_backward {
            let back = self.align(dst, src, fwd.position, p)?;
            let fb = ((back.position[0] - p[0]).powi(2) + (back.position[1] - p[1]).powi(2)).sqrt();
            (-(fb / cfg.fb_scale_px).powi(2)).exp()
        } else {
            1.0
        };
        self.last_information = fwd.structure.map(|h| h * photo * agree);
        Some((
            [
                (fwd.position[0] - offset) / c,
                (fwd.position[1] - offset) / c,
            ],
            [photo * agree * texture(hxx), photo * agree * texture(hyy)],
        ))
    }
}

impl PatchAligner {
    /// The grid of `src` after checking that the pyramids match and that `prior` (and
    /// `keep`) cover it.
    fn grid(
        &self,
        src: &GrayPyramid,
        dst: &GrayPyramid,
        prior: &[[f32; 2]],
        keep: Option<&[bool]>,
    ) -> Result<(usize, usize), FlowError> {
        let (Some(s0), Some(d0)) = (src.levels.first(), dst.levels.first()) else {
            return Err(FlowError::Mismatch("empty pyramid"));
        };
        if s0.width != d0.width || s0.height != d0.height {
            return Err(FlowError::Mismatch("image size"));
        }
        if src.levels.len() != dst.levels.len() {
            return Err(FlowError::Mismatch("level count"));
        }
        let c = self.config.cell_px.max(1);
        let (gw, gh) = (s0.width / c, s0.height / c);
        for (what, got) in [
            ("prior", Some(prior.len())),
            ("keep", keep.map(<[bool]>::len)),
        ] {
            match got {
                Some(got) if got != gw * gh => {
                    return Err(FlowError::BadGrid {
                        what,
                        got,
                        expected: gw * gh,
                        width: gw,
                        height: gh,
                    });
                }
                _ => {}
            }
        }
        Ok((gw, gh))
    }

    /// Every cell not kept, then the fill.
    fn measure(
        &mut self,
        src: &GrayPyramid,
        dst: &GrayPyramid,
        prior: &[[f32; 2]],
        keep: Option<&[bool]>,
        gw: usize,
        out: &mut FlowField,
    ) {
        let c = self.config.cell_px.max(1);
        let offset = (c as f32 - 1.0) * 0.5;
        let to_full = |g: f32| g * c as f32 + offset;
        let stride = self.config.cell_stride.max(1);
        self.texture.clear();
        self.texture.resize(prior.len(), f32::NAN);
        self.information.clear();
        self.information.resize(prior.len(), [0.0; 3]);
        for (cell, start) in prior.iter().enumerate() {
            if keep.is_some_and(|k| k[cell]) {
                continue;
            }
            if stride > 1
                && (!(cell % gw).is_multiple_of(stride) || !(cell / gw).is_multiple_of(stride))
            {
                out.target[cell] = *start;
                out.weight[cell] = [0.0; 2];
                continue;
            }
            let p = [to_full((cell % gw) as f32), to_full((cell / gw) as f32)];
            let q0 = [to_full(start[0]), to_full(start[1])];
            let (target, weight) = self
                .cell(src, dst, p, q0, None)
                .unwrap_or((*start, [0.0; 2]));
            self.texture[cell] = self.last_texture;
            self.information[cell] = self.last_information;
            out.target[cell] = target;
            out.weight[cell] = weight;
        }
        self.fill(src, dst, prior, keep, out);
    }
}

impl FlowOperator for PatchAligner {
    fn flow(
        &mut self,
        src: &GrayPyramid,
        dst: &GrayPyramid,
        prior: &[[f32; 2]],
        out: &mut FlowField,
    ) -> Result<(), FlowError> {
        let (gw, gh) = self.grid(src, dst, prior, None)?;
        if out.width != gw || out.height != gh || out.target.len() != gw * gh {
            *out = FlowField::new(gw, gh);
        }
        self.measure(src, dst, prior, None, gw, out);
        Ok(())
    }

    fn update(
        &mut self,
        src: &GrayPyramid,
        dst: &GrayPyramid,
        prior: &[[f32; 2]],
        keep: &[bool],
        out: &mut FlowField,
    ) -> Result<(), FlowError> {
        let (gw, gh) = self.grid(src, dst, prior, Some(keep))?;
        let cells = gw * gh;
        if out.width != gw
            || out.height != gh
            || out.target.len() != cells
            || out.weight.len() != cells
        {
            return Err(FlowError::BadGrid {
                what: "previous field",
                got: out.target.len().min(out.weight.len()),
                expected: cells,
                width: gw,
                height: gh,
            });
        }
        self.measure(src, dst, prior, Some(keep), gw, out);
        Ok(())
    }
}
