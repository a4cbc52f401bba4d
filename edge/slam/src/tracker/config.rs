//! The tracker's parameters and their defaults. A `[tracker]` table of a TOML file
//! (`rvipe run --config FILE`) sets any of them by name (`config/default.toml` lists
//! every one with its default); the kernel and known intrinsics come from the command
//! line (`--kernel`, `--intrinsics`). Why each default is what it is, with the runs
//! that chose it: `docs/tracker-parameters.md`.

use crate::kernel::Kernel;
use rvipe_calib::Pinhole;

/// Parameters of the [`Tracker`](super::Tracker).
#[derive(Debug, Clone, Copy, PartialEq, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrackerConfig {
    /// Pyramid levels of the flow operator.
    pub levels: usize,
    /// A frame becomes a keyframe when the mean flow of the confident cells against the
    /// last keyframe exceeds this many grid pixels (1/8 resolution).
    pub keyframe_flow: f32,
    /// Share of the flow a rotation explains that counts towards `keyframe_flow` once a
    /// frame has a pose (0–1; 1: the plain mean flow): the rest is the parallax left
    /// after the frame's estimated rotation is taken out, so a turning camera makes no
    /// keyframe for flow that gives no baseline.
    pub keyframe_rotation_share: f32,
    /// A frame also becomes a keyframe when this many frames have been measured against
    /// the newest keyframe and its mean flow is at least half of `keyframe_flow` (slow
    /// motion); 0: only the flow threshold decides.
    pub keyframe_max_gap: usize,
    /// A frame also becomes a keyframe when this many frames have been measured against
    /// the newest keyframe, whatever its flow, so a still camera's map gets a stability
    /// field and a warm-up; 0: a still camera makes one keyframe.
    pub keyframe_still_gap: usize,
    /// Keyframes in the sliding window.
    pub window: usize,
    /// Each keyframe is linked (both ways) to this many previous keyframes.
    pub neighbours: usize,
    /// Keyframes collected before the first (initialising) solve.
    pub warmup: usize,
    /// Initial horizontal field of view, degrees.
    pub initial_fov_deg: f64,
    /// Initial intrinsics at full resolution (an intrinsics model's estimate) in place of
    /// `initial_fov_deg` at the image centre: BA starts from them and, as from the
    /// field of view, refines them only where the warm-up is set to. The focal sweep,
    /// when it runs, searches from the centre as before.
    #[serde(skip)]
    pub initial_intrinsics: Option<Pinhole>,
    /// Known intrinsics at full resolution: used as given and never optimised (the
    /// field of view guess and the warm-up's calibration are skipped).
    #[serde(skip)]
    pub intrinsics: Option<Pinhole>,
    /// Initial disparity (1/m).
    pub initial_disparity: f64,
    /// Robust kernel of the BA.
    #[serde(skip)]
    pub kernel: Kernel,
    /// GN iterations per solve after the warm-up.
    pub iterations: usize,
    /// PCA components stored per keyframe (capped at the features' dimension).
    pub feature_components: usize,
    /// Samples the PCA fit uses at most.
    pub pca_samples: usize,
    /// Weight γ_embed of the BA's embedding term (0: features feed the stability and
    /// the map only).
    pub embed_weight: f64,
    /// The per-frame motion check aligns every `motion_stride`-th cell in each direction
    /// (its mean flow needs no dense field; 1: every cell).
    pub motion_stride: usize,
    /// Gauss–Newton iterations of the flow's patch alignment once tracking, `[finest
    /// level, each coarser one]`, each ≥ 1 (the warm-up keeps the operator's 12 and 12).
    pub flow_iterations: [usize; 2],
    /// Weight α_disp of the BA's disparity prior (where keyframes have one), ≥ 0, with
    /// its Huber threshold `prior_huber`.
    pub prior_weight: f64,
    /// Huber threshold of the disparity prior, as a fraction of the prior's value.
    pub prior_huber: f64,
    /// Cells of stability below this (in [0, 1]) get no disparity prior (`BaConfig::
    /// prior_min_stability`); keyframes without features are not judged by it.
    pub prior_min_stability: f64,
    /// Cells whose confident correspondences agree with their reprojections on fewer
    /// than this fraction (in [0, 1]) of their edges get no disparity prior
    /// (`BaConfig::prior_min_agreement`): the gate that works without features.
    pub prior_min_agreement: f64,
    /// The residual (grid pixels, > 0; halve it at half the width) within which a
    /// correspondence agrees for `prior_min_agreement`.
    pub prior_agreement_px: f64,
    /// A retiring keyframe's cells are mapped at its disparity prior (after the warm-up,
    /// where an edge leaves the keyframe) when no edge weighed them or the BA's disparity
    /// lies further than `map_prior_band` from it; off: every cell at the BA's disparity.
    pub map_prior: bool,
    /// See `map_prior`: a fraction of the prior, ≥ 0 (`inf`: only the cells no edge
    /// weighed).
    pub map_prior_band: f64,
    /// Huber threshold (grid pixels) of the pose solve of the frames between keyframes.
    pub frame_delta_px: f64,
    /// Weigh each cell in the BA and the frames' pose solve by the evidence that it
    /// moves (`tracker/dynamic.rs`).
    pub dynamic_cells: bool,
    /// Geman–McClure scale (grid pixels) of the warm-up's first solve (0: the BA's
    /// kernel throughout).
    pub warmup_gm_px: f64,
    /// Co-visibility edges: a new keyframe is linked to older window keyframes at least
    /// this many keyframes back whose global descriptors (normalised mean of the
    /// features) agree with its own above `covis_threshold`.
    pub covis_gap: usize,
    /// Cosine of two global descriptors above which the keyframes are linked.
    pub covis_threshold: f64,
    /// Co-visible keyframes linked to each new keyframe at most (0: none).
    pub covis_max: usize,
    /// Proximity edges: a new keyframe is linked to older window keyframes (not its
    /// neighbours) whose flow distance — the mean grid-pixel motion of a cell between
    /// the two under the current estimate, both ways averaged — is below this.
    pub proximity_flow: f64,
    /// Proximity-linked keyframes per new keyframe at most (0: none).
    pub proximity_max: usize,
    /// No two links of a new keyframe go to keyframes within this many of each other
    /// (non-maximum suppression; co-visibility links count).
    pub proximity_nms: usize,
    /// Anchors (keyframes kept after leaving the window, to be linked again when the
    /// camera comes back; see the tracker's `anchors.rs`) stored at most (0: none).
    pub anchors: usize,
    /// A new keyframe is linked to the nearest anchor whose flow distance (as for
    /// `proximity_flow`) is below this.
    pub anchor_flow: f64,
    /// A retiring keyframe is not stored as an anchor where one lies within this flow
    /// distance already: the oldest view of a place stays its reference.
    pub anchor_spacing: f64,
    /// Anchor links live at most (the oldest goes).
    pub anchor_links: usize,
    /// Edges in the window at most (co-visibility edges are not added past it).
    pub max_edges: usize,
    /// Without known intrinsics, the warm-up first sweeps the focal length (see
    /// [`FocalSweep`](super::FocalSweep)); off: it starts from `initial_fov_deg`.
    pub focal_sweep: bool,
    /// Without known intrinsics, once the window is first full, a camera that turns in
    /// place takes its focal length and principal point from a rotation-only fit of the
    /// window's correspondences (see [`RotationCheck`](super::RotationCheck)); off: the
    /// sweep's stand.
    pub rotation_check: bool,
    /// GN iterations of each candidate's solve in the focal sweep.
    pub sweep_iterations: usize,
    /// Scale (grid pixels) of the Geman–McClure kernel of the focal sweep's solves.
    pub sweep_scale_px: f64,
    /// Without known intrinsics, the sweep's score then refines the focal length and
    /// the principal point together in small steps (off: the principal point stays at
    /// the image centre).
    pub refine_principal_point: bool,
    /// Without known intrinsics, the warm-up's solves refine them after the sweep (off
    /// by default).
    pub refine_intrinsics: bool,
    /// A flow refresh keeps a cell's previous target (and weight) where the current
    /// estimate reprojects the cell within this many grid pixels of it (0: every refresh
    /// measures every cell).
    pub refresh_keep_px: f32,
    /// A BA solve ends once an accepted step lowers its energy by less than this
    /// fraction, ≥ 0 (0: every iteration runs); not applied to the focal sweep.
    pub ba_min_decrease: f64,
    /// Flow refresh + BA rounds for each keyframe after the warm-up, ≥ 1 (the second
    /// re-measures the cells the first solve moved; 1 for a machine whose mapping thread
    /// falls behind).
    pub refine_rounds: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            levels: 4,
            keyframe_flow: 2.0,
            keyframe_rotation_share: 1.0,
            keyframe_max_gap: 20,
            keyframe_still_gap: 24,
            window: 16,
            neighbours: 2,
            warmup: 6,
            initial_fov_deg: 60.0,
            initial_intrinsics: None,
            intrinsics: None,
            initial_disparity: 0.5,
            kernel: Kernel::Huber { delta_px: 0.5 },
            iterations: 6,
            feature_components: 256,
            pca_samples: 16384,
            embed_weight: 0.0,
            motion_stride: 2,
            flow_iterations: [6, 4],
            frame_delta_px: 0.05,
            dynamic_cells: true,
            warmup_gm_px: 1.0,
            prior_weight: 100.0,
            prior_huber: 0.02,
            prior_min_stability: 0.9,
            prior_min_agreement: 1.0,
            prior_agreement_px: 0.3,
            map_prior: true,
            map_prior_band: 0.05,
            covis_gap: 3,
            covis_threshold: 0.5,
            covis_max: 4,
            proximity_flow: 8.0,
            proximity_max: 2,
            proximity_nms: 1,
            max_edges: 80,
            anchors: 32,
            anchor_flow: 8.0,
            anchor_spacing: 2.0,
            anchor_links: 4,
            focal_sweep: true,
            rotation_check: true,
            sweep_iterations: 10,
            sweep_scale_px: 0.25,
            refine_principal_point: true,
            refine_intrinsics: false,
            refresh_keep_px: 0.25,
            ba_min_decrease: 1e-3,
            refine_rounds: 2,
        }
    }
}

impl TrackerConfig {
    /// Says which parameter is out of its range, if one is.
    pub fn validate(&self) -> Result<(), String> {
        let positive = [
            ("keyframe_flow", f64::from(self.keyframe_flow)),
            ("initial_fov_deg", self.initial_fov_deg),
            ("initial_disparity", self.initial_disparity),
            ("frame_delta_px", self.frame_delta_px),
            ("sweep_scale_px", self.sweep_scale_px),
            ("proximity_flow", self.proximity_flow),
            ("anchor_flow", self.anchor_flow),
            ("anchor_spacing", self.anchor_spacing),
            ("prior_huber", self.prior_huber),
            ("prior_agreement_px", self.prior_agreement_px),
        ];
        if !(-1.0..=1.0).contains(&self.covis_threshold) {
            return Err(format!(
                "covis_threshold must lie in [-1, 1], not {}",
                self.covis_threshold
            ));
        }
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{name} must be a positive number, not {v}"));
            }
        }
        if !(self.warmup_gm_px.is_finite() && self.warmup_gm_px >= 0.0) {
            return Err(format!(
                "warmup_gm_px must be a non-negative number, not {}",
                self.warmup_gm_px
            ));
        }
        if self.map_prior_band.is_nan() || self.map_prior_band < 0.0 {
            return Err(format!(
                "map_prior_band must be a non-negative number or inf, not {}",
                self.map_prior_band
            ));
        }
        if !(0.0..=1.0).contains(&self.keyframe_rotation_share) {
            return Err(format!(
                "keyframe_rotation_share must lie in [0, 1], not {}",
                self.keyframe_rotation_share
            ));
        }
        if self.initial_fov_deg >= 179.0 {
            return Err("initial_fov_deg must be below 179".into());
        }
        for (name, v) in [
            ("embed_weight", self.embed_weight),
            ("prior_weight", self.prior_weight),
            ("prior_min_stability", self.prior_min_stability),
            ("prior_min_agreement", self.prior_min_agreement),
            ("refresh_keep_px", f64::from(self.refresh_keep_px)),
            ("ba_min_decrease", self.ba_min_decrease),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{name} must be a non-negative number, not {v}"));
            }
        }
        let counts = [
            ("levels", self.levels),
            ("neighbours", self.neighbours),
            ("iterations", self.iterations),
            ("feature_components", self.feature_components),
            ("pca_samples", self.pca_samples),
            ("motion_stride", self.motion_stride),
            ("sweep_iterations", self.sweep_iterations),
            ("flow_iterations[0]", self.flow_iterations[0]),
            ("flow_iterations[1]", self.flow_iterations[1]),
            ("refine_rounds", self.refine_rounds),
        ];
        for (name, v) in counts {
            if v == 0 {
                return Err(format!("{name} must be at least 1"));
            }
        }
        if self.warmup < 2 || self.window < self.warmup.max(3) {
            return Err(format!(
                "warmup must be at least 2 and window at least warmup and 3 (warmup {}, window {})",
                self.warmup, self.window
            ));
        }
        Ok(())
    }
}
