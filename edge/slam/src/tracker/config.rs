//! The tracker's parameters and their defaults, in sections. A `--config FILE` sets any
//! of them by name under `[tracker.SECTION]` (`config/default.toml` lists every one with
//! its default); the kernel and known intrinsics come from the command line
//! (`--kernel`, `--intrinsics`). Why each default is what it is, with the runs that
//! chose it: `docs/tracker-parameters.md`.

use crate::kernel::Kernel;
use rvipe_calib::Pinhole;

/// Parameters of the [`Tracker`](super::Tracker), one section each.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// When a frame becomes a keyframe.
    pub keyframes: KeyframeConfig,
    /// The sliding window and the edges between its keyframes.
    pub window: WindowConfig,
    /// Keyframes kept after they leave the window, linked again on a return.
    pub anchors: AnchorConfig,
    /// The intrinsics: given, seeded, or found in the warm-up.
    pub calibration: CalibrationConfig,
    /// The BA's disparity prior (where keyframes have a depth prior) and the map's use of it.
    pub priors: PriorConfig,
    /// The flow operator.
    pub flow: FlowConfig,
    /// The BA solves and the frames' pose solve.
    pub ba: SolveConfig,
    /// The keyframes' dense features.
    pub features: FeatureConfig,
}

/// `[tracker.keyframes]`: when a frame becomes a keyframe.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct KeyframeConfig {
    /// Mean flow of the confident cells against the last keyframe, grid pixels (1/8
    /// resolution), > 0, past which a frame becomes a keyframe.
    pub flow: f32,
    /// Share of the flow a rotation explains that counts towards `flow` once a frame has
    /// a pose (0–1; 1: the plain mean flow; the rest is the parallax left after the
    /// frame's estimated rotation is taken out).
    pub rotation_share: f32,
    /// Frames measured against the newest keyframe after which one with at least half of
    /// `flow` becomes a keyframe (slow motion); 0: only the flow threshold decides.
    pub max_gap: usize,
    /// Frames measured against the newest keyframe after which the next becomes a
    /// keyframe whatever its flow (a still camera keeps a warm-up and a stability field);
    /// 0: a still camera makes one keyframe.
    pub still_gap: usize,
}

/// `[tracker.window]`: the sliding window and the edges between its keyframes.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WindowConfig {
    /// Keyframes in the sliding window, ≥ `warmup` and ≥ 3.
    pub size: usize,
    /// Each keyframe is linked (both ways) to this many previous keyframes, ≥ 1.
    pub neighbours: usize,
    /// Keyframes collected before the first (initialising) solve, ≥ 2.
    pub warmup: usize,
    /// Edges in the window at most (co-visibility edges are not added past it).
    pub max_edges: usize,
    /// Co-visibility edges go to window keyframes at least this many keyframes back.
    pub covis_gap: usize,
    /// Cosine of two keyframes' global descriptors (normalised mean of the features),
    /// in [-1, 1], above which they are linked.
    pub covis_threshold: f64,
    /// Co-visible keyframes linked to each new keyframe at most (0: none).
    pub covis_max: usize,
    /// Proximity edges go to window keyframes (not neighbours) whose flow distance — the
    /// mean grid-pixel motion of a cell between the two, both ways averaged — is below
    /// this, > 0.
    pub proximity_flow: f64,
    /// Proximity-linked keyframes per new keyframe at most (0: none).
    pub proximity_max: usize,
    /// No two links of a new keyframe go to keyframes within this many of each other
    /// (co-visibility links count).
    pub proximity_nms: usize,
}

/// `[tracker.anchors]`: keyframes kept after leaving the window (`anchors.rs`).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AnchorConfig {
    /// Anchors stored at most (0: none).
    pub count: usize,
    /// A new keyframe is linked to the nearest anchor whose flow distance (grid pixels,
    /// as for `window.proximity_flow`) is below this, > 0.
    pub flow: f64,
    /// No anchor is stored where one lies within this flow distance already (grid
    /// pixels, > 0): the oldest view of a place stays its reference.
    pub spacing: f64,
    /// Anchor links live at most (the oldest goes).
    pub links: usize,
}

/// `[tracker.calibration]`: the intrinsics.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CalibrationConfig {
    /// Initial horizontal field of view, degrees, in (0, 179).
    pub initial_fov_deg: f64,
    /// Initial intrinsics at full resolution (an intrinsics model's estimate) in place of
    /// `initial_fov_deg` at the image centre; the focal sweep, when it runs, searches
    /// from the centre as before.
    #[serde(skip)]
    pub initial_intrinsics: Option<Pinhole>,
    /// Known intrinsics at full resolution: used as given and never optimised.
    #[serde(skip)]
    pub intrinsics: Option<Pinhole>,
    /// Without known intrinsics, the warm-up first sweeps the focal length (see
    /// [`FocalSweep`](super::FocalSweep)); off: it starts from `initial_fov_deg`.
    pub focal_sweep: bool,
    /// Without known intrinsics, once the window is first full, a camera turning in place
    /// takes its intrinsics from a rotation-only fit ([`RotationCheck`](super::RotationCheck)).
    pub rotation_check: bool,
    /// Where the rotation check applies, its intrinsics are then refined by the full
    /// window's BA score (translation and depth free), as the sweep's are.
    pub rotation_refine: bool,
    /// GN iterations of each candidate's solve in the focal sweep, ≥ 1.
    pub sweep_iterations: usize,
    /// Scale (grid pixels, > 0) of the Geman–McClure kernel of the focal sweep's solves.
    pub sweep_scale_px: f64,
    /// The sweep's score then refines the focal length and the principal point together
    /// (off: the principal point stays at the image centre).
    pub refine_principal_point: bool,
}

/// `[tracker.priors]`: the BA's disparity prior and the map's use of it.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PriorConfig {
    /// Weight α_disp of the BA's disparity prior, ≥ 0.
    pub weight: f64,
    /// Huber threshold of the disparity prior, a fraction of the prior's value, > 0.
    pub huber: f64,
    /// Cells of stability below this (in [0, 1]) get no disparity prior; keyframes
    /// without features are not judged by it.
    pub min_stability: f64,
    /// Cells whose confident correspondences agree with their reprojections on fewer than
    /// this fraction (in [0, 1]) of their edges get no disparity prior.
    pub min_agreement: f64,
    /// The residual (grid pixels, > 0) within which a correspondence agrees for
    /// `min_agreement`.
    pub agreement_px: f64,
    /// A retiring keyframe's cells are mapped at its disparity prior where no edge weighed
    /// them or the BA's disparity lies further than `map_prior_band` from it.
    pub map_prior: bool,
    /// See `map_prior`: a fraction of the prior, ≥ 0 (`inf`: only unweighed cells).
    pub map_prior_band: f64,
}

/// `[tracker.flow]`: the flow operator.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FlowConfig {
    /// Pyramid levels, ≥ 1.
    pub levels: usize,
    /// The per-frame motion check aligns every `motion_stride`-th cell in each
    /// direction, ≥ 1.
    pub motion_stride: usize,
    /// Gauss–Newton iterations of the patch alignment once tracking, `[finest level,
    /// each coarser one]`, each ≥ 1 (the warm-up keeps the operator's 12 and 12).
    pub iterations: [usize; 2],
    /// A refresh keeps a cell's previous target where the current estimate reprojects it
    /// within this many grid pixels, ≥ 0 (0: every refresh measures every cell).
    pub refresh_keep_px: f32,
}

/// `[tracker.ba]`: the BA solves and the frames' pose solve.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolveConfig {
    /// Robust kernel of the BA (from `--kernel`).
    #[serde(skip)]
    pub kernel: Kernel,
    /// GN iterations per solve after the warm-up, ≥ 1.
    pub iterations: usize,
    /// Flow refresh + BA rounds for each keyframe after the warm-up, ≥ 1.
    pub refine_rounds: usize,
    /// A solve ends once an accepted step lowers its energy by less than this fraction,
    /// ≥ 0 (0: every iteration runs); not applied to the focal sweep.
    pub min_decrease: f64,
    /// Initial disparity of a keyframe's cells, 1/map unit, > 0.
    pub initial_disparity: f64,
    /// Geman–McClure scale (grid pixels, ≥ 0) of the warm-up's first solve (0: the BA's
    /// kernel throughout).
    pub warmup_gm_px: f64,
    /// Huber threshold (grid pixels, > 0) of the frames' pose solve between keyframes.
    pub frame_delta_px: f64,
    /// Weigh each cell in the BA and the frames' pose solve by the evidence that it
    /// moves (`tracker/dynamic.rs`); what it calls moving is not fused into the map.
    pub dynamic_cells: bool,
    /// Weight γ_embed of the embedding term, ≥ 0 (0: features feed the stability and the
    /// map only); above 0 only in a build with the `embedding-residual` feature.
    pub embed_weight: f64,
}

/// `[tracker.features]`: the keyframes' dense features.
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FeatureConfig {
    /// PCA components stored per keyframe, ≥ 1 (capped at the features' dimension).
    pub components: usize,
    /// Samples the PCA fit uses at most, ≥ 1.
    pub pca_samples: usize,
}

impl Default for KeyframeConfig {
    fn default() -> Self {
        Self {
            flow: 2.0,
            rotation_share: 1.0,
            max_gap: 20,
            still_gap: 24,
        }
    }
}

impl Default for WindowConfig {
    fn default() -> Self {
        Self {
            size: 16,
            neighbours: 2,
            warmup: 6,
            max_edges: 80,
            covis_gap: 3,
            covis_threshold: 0.5,
            covis_max: 4,
            proximity_flow: 8.0,
            proximity_max: 2,
            proximity_nms: 1,
        }
    }
}

impl Default for AnchorConfig {
    fn default() -> Self {
        Self {
            count: 32,
            flow: 8.0,
            spacing: 2.0,
            links: 4,
        }
    }
}

impl Default for CalibrationConfig {
    fn default() -> Self {
        Self {
            initial_fov_deg: 60.0,
            initial_intrinsics: None,
            intrinsics: None,
            focal_sweep: true,
            rotation_check: true,
            rotation_refine: true,
            sweep_iterations: 10,
            sweep_scale_px: 0.25,
            refine_principal_point: true,
        }
    }
}

impl Default for PriorConfig {
    fn default() -> Self {
        Self {
            weight: 100.0,
            huber: 0.02,
            min_stability: 0.9,
            min_agreement: 1.0,
            agreement_px: 0.3,
            map_prior: true,
            map_prior_band: 0.05,
        }
    }
}

impl Default for FlowConfig {
    fn default() -> Self {
        Self {
            levels: 4,
            motion_stride: 2,
            iterations: [6, 4],
            refresh_keep_px: 0.25,
        }
    }
}

impl Default for SolveConfig {
    fn default() -> Self {
        Self {
            kernel: Kernel::Huber { delta_px: 0.5 },
            iterations: 6,
            refine_rounds: 2,
            min_decrease: 1e-3,
            initial_disparity: 0.5,
            warmup_gm_px: 1.0,
            frame_delta_px: 0.05,
            dynamic_cells: true,
            embed_weight: 0.0,
        }
    }
}

impl Default for FeatureConfig {
    fn default() -> Self {
        Self {
            components: 256,
            pca_samples: 16384,
        }
    }
}

impl TrackerConfig {
    /// Says which parameter (`section.name`) is out of its range, if one is.
    pub fn validate(&self) -> Result<(), String> {
        let (k, w, a, c, p, f, b, e) = (
            &self.keyframes,
            &self.window,
            &self.anchors,
            &self.calibration,
            &self.priors,
            &self.flow,
            &self.ba,
            &self.features,
        );
        let positive = [
            ("keyframes.flow", f64::from(k.flow)),
            ("calibration.initial_fov_deg", c.initial_fov_deg),
            ("calibration.sweep_scale_px", c.sweep_scale_px),
            ("ba.initial_disparity", b.initial_disparity),
            ("ba.frame_delta_px", b.frame_delta_px),
            ("window.proximity_flow", w.proximity_flow),
            ("anchors.flow", a.flow),
            ("anchors.spacing", a.spacing),
            ("priors.huber", p.huber),
            ("priors.agreement_px", p.agreement_px),
        ];
        if !(-1.0..=1.0).contains(&w.covis_threshold) {
            return Err(format!(
                "window.covis_threshold must lie in [-1, 1], not {}",
                w.covis_threshold
            ));
        }
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be a positive number, not {v}"));
            }
        }
        if p.map_prior_band.is_nan() || p.map_prior_band < 0.0 {
            return Err(format!(
                "priors.map_prior_band must be a non-negative number or inf, not {}",
                p.map_prior_band
            ));
        }
        if !(0.0..=1.0).contains(&k.rotation_share) {
            return Err(format!(
                "keyframes.rotation_share must lie in [0, 1], not {}",
                k.rotation_share
            ));
        }
        if c.initial_fov_deg >= 179.0 {
            return Err("calibration.initial_fov_deg must be below 179".into());
        }
        for (name, v) in [
            ("ba.warmup_gm_px", b.warmup_gm_px),
            ("ba.embed_weight", b.embed_weight),
            ("ba.min_decrease", b.min_decrease),
            ("priors.weight", p.weight),
            ("priors.min_stability", p.min_stability),
            ("priors.min_agreement", p.min_agreement),
            ("flow.refresh_keep_px", f64::from(f.refresh_keep_px)),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be a non-negative number, not {v}"));
            }
        }
        let counts = [
            ("flow.levels", f.levels),
            ("flow.motion_stride", f.motion_stride),
            ("flow.iterations[0]", f.iterations[0]),
            ("flow.iterations[1]", f.iterations[1]),
            ("window.neighbours", w.neighbours),
            ("ba.iterations", b.iterations),
            ("ba.refine_rounds", b.refine_rounds),
            ("features.components", e.components),
            ("features.pca_samples", e.pca_samples),
            ("calibration.sweep_iterations", c.sweep_iterations),
        ];
        for (name, v) in counts {
            if v == 0 {
                return Err(format!("{name} must be at least 1"));
            }
        }
        if cfg!(not(feature = "embedding-residual")) && b.embed_weight > 0.0 {
            return Err(format!(
                "ba.embed_weight is {}, but this build has no embedding term (build with \
                 --features embedding-residual, or set it to 0)",
                b.embed_weight
            ));
        }
        if w.warmup < 2 || w.size < w.warmup.max(3) {
            return Err(format!(
                "window.warmup must be at least 2 and window.size at least warmup and 3 \
                 (warmup {}, size {})",
                w.warmup, w.size
            ));
        }
        Ok(())
    }
}
