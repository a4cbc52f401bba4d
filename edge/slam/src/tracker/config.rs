//! The tracker's parameters and their defaults. A `[tracker]` table of a TOML file
//! (`rvipe run --config FILE`) sets any of them by name (`config/default.toml` lists
//! every one with its default); the kernel and known intrinsics come from the command
//! line (`--kernel`, `--intrinsics`).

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
    /// A frame also becomes a keyframe when this many frames have been measured against
    /// the newest keyframe and its mean flow is at least half of `keyframe_flow` (slow
    /// motion; a camera standing still gets none); 0: only the flow threshold decides.
    /// Measured at 20 against 0 (300 frames, ARK, the built-in descriptor, one run
    /// each): walking_halfsphere ATE 1.61 → 1.35 cm (a stretch of 40 frames without a
    /// keyframe on its orbit), sitting_xyz 1.85 → 1.75, static_xyz 0.46 → 0.41,
    /// walking_xyz, walking_rpy and walking_static unchanged; 0–1 more keyframes.
    pub keyframe_max_gap: usize,
    /// A frame also becomes a keyframe when this many frames have been measured against
    /// the newest keyframe, whatever its flow: a camera standing still keeps making
    /// keyframes, so that its map has a stability field (people walking through its
    /// view are told from the scene by their keyframes disagreeing) and a warm-up; 0:
    /// a still camera makes one keyframe. At 24 (`MAX_HELD_PYRAMIDS`: every frame keeps
    /// both edges) walking_static (300 frames) makes 12 keyframes instead of 1; its map
    /// with the oracle prior scores 0.740 mIoU (0.92 of the GT-pose map; it had none),
    /// its trajectory 1.3 mm against 1.0 (huber:0.3; ℓ2 2.2, ARK 1.8 against 1.0); the
    /// other scenes' keyframes come from the flow first and did not change.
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
    /// Gauss–Newton iterations of the flow's patch alignment once tracking, at the
    /// finest level and at each coarser one (the warm-up, whose flow the focal sweep
    /// scores, keeps the operator's 12 and 12: at 6 and 12 the sweep on walking_rpy at
    /// 320×240 lands 9% low instead of 2.7%). Measured on walking_xyz,
    /// walking_halfsphere and sitting_xyz (300 frames, huber, one run each), 6 and 4
    /// against 12 and 12: ATE 1.04 → 0.58, 1.71 → 1.50, 1.66 → 1.60 cm, 1.1–1.5× the
    /// FPS.
    pub flow_iterations: [usize; 2],
    /// The keyframe flow's fill pass with `AlignerConfig::structure_fill` (measured and
    /// off: see its documentation).
    pub flow_structure_fill: bool,
    /// Weight α_disp of the BA's disparity prior (where keyframes have one), with its
    /// Huber threshold `prior_huber`. Measured with the SIMULATED oracle (metric)
    /// depth, 640×480, huber, against the paper's quadratic prior at 1: trajectory
    /// scale over 300 frames walking_halfsphere 0.836 → 0.984 (Sim(3) ATE 4.0 → 1.7 cm,
    /// SE(3) 20 → 2.4 cm), walking_xyz 0.991 → 0.995 (0.52 → 0.41 cm); over 120 frames
    /// static_xyz 0.998 → 1.002, sitting_xyz 1.003 → 1.004. Quadratic at 100 the prior
    /// held the orbit (1.014) but pulled short runs 1–2% long (static_xyz 1.010,
    /// sitting_xyz 1.014): the cells where the flow and the depth disagree (depth
    /// edges) then outweigh the rest; at 1 and 10 the flow terms outweigh the prior and
    /// the orbit's scale drifts (0.836, 0.859).
    pub prior_weight: f64,
    /// Huber threshold of the disparity prior, as a fraction of the prior's value.
    pub prior_huber: f64,
    /// Cells of stability below this get no disparity prior (`BaConfig::
    /// prior_min_stability`). Measured with the SIMULATED oracle depth, 300 frames of
    /// walking_halfsphere: ARK 1.33 → 0.70 cm Sim(3) (0.99 without a prior; the prior
    /// masked on the simulator's person pixels: 0.66), huber 1.74 → 0.65 cm (0.98); at
    /// 0.6 0.69 / 0.63 cm. The ARK field (confident correspondences only) in its place
    /// made ARK worse: 2.57 cm at 0.35. Raised to 0.9 (a cell keeps its prior only where
    /// every edge's reprojection lands on what it saw, and agrees with its
    /// correspondence): on walking_rpy (a camera turning in place, a person near it;
    /// true intrinsics, 150 frames) the person's cells between 0.35 and 0.9 had turned
    /// the estimate 9.8° too far (orientation drift) and moved it 28 cm (SE(3) ATE);
    /// with the agreement gate at 0.5 px, at 0.9 0.27° and 0.44 cm, at 0.7 still 5.1° /
    /// 16 cm. With the built-in
    /// descriptor, 150 frames of walking_xyz keep the metric scale (0.996 at 0.35,
    /// 0.994 at 0.9). Keyframes without features are not judged by it.
    pub prior_min_stability: f64,
    /// Cells whose confident correspondences agree with their reprojections on fewer
    /// than this fraction of their edges get no disparity prior (`BaConfig::
    /// prior_min_agreement`). It is the gate that works without features: with the
    /// SIMULATED oracle depth, the true intrinsics and `--features none`, 150 frames of
    /// walking_rpy, orientation drift 17.0° → 6.6°, SE(3) ATE 43 → 18 cm (0 → 1.0);
    /// with the oracle features and `prior_min_stability` 0.35, 9.8° → 5.6° (both at
    /// a residual of 0.5 grid pixels; see `prior_agreement_px`).
    pub prior_min_agreement: f64,
    /// The residual (grid pixels; halve it at half the width) within which a
    /// correspondence agrees for `prior_min_agreement`. Measured with the SIMULATED
    /// oracle depth, 150 frames at 640×480, 0.5 → 0.3: walking_rpy SE(3) ATE 10.7 →
    /// 5.8 cm, orientation drift 4.4 → 2.8° (calibration-free), walking_xyz 0.23 →
    /// 0.24, walking_halfsphere 0.50 → 0.51, sitting_xyz 0.67 → 0.68 cm; 0.15: 4.9 cm
    /// and 2.5° on walking_rpy but the others 0.01–0.11 cm worse. At 320×240 (true
    /// intrinsics) walking_rpy drifted 8.1° at 0.5, 2.2° at 0.25 and 0.30° at 0.15.
    pub prior_agreement_px: f64,
    /// A retiring keyframe's cells are mapped at its disparity prior (where it has
    /// one, after the warm-up, and an edge leaves the keyframe to judge their
    /// stability) when no edge
    /// weighed them, or when the BA's disparity lies further than `map_prior_band` of
    /// the prior from it; off: every cell at the BA's disparity, those no edge weighed
    /// left out. Measured with the SIMULATED metric oracle depth (`rvipe-bench
    /// semantic --depth-prior oracle`, 150 frames, 640×480): estimated-pose mIoU
    /// static_xyz 0.774 → 0.851, sitting_xyz 0.711 → 0.835, walking_xyz 0.759 →
    /// 0.860, walking_rpy 0.907 → 0.920, walking_halfsphere 0.675 → 0.832, the person
    /// share of walking_halfsphere's map 1.13 → 0.97%.
    pub map_prior: bool,
    /// See `map_prior`; a fraction of the prior (`inf`: only the cells no edge
    /// weighed). Measured as there: at 0.02 the same mIoU within 0.008; at 0.01 and 0
    /// (every cell at its prior) walking_halfsphere 0.849 and 0.846 but its person
    /// share 1.15 and 1.27%; at inf 0.807 / 0.798 / 0.803 / 0.915 / 0.816 (the flow
    /// followed a walking person: their cells at the BA's disparity reprojected onto
    /// the same person, stable) and 1.70%.
    pub map_prior_band: f64,
    /// Huber threshold (grid pixels) of the pose solve of the frames between keyframes.
    pub frame_delta_px: f64,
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
    /// Measured on walking_xyz (the built-in descriptor, huber:0.3, 640×480, 3000
    /// frames), 0 against 32: Sim(3) ATE 2.58 → 0.56 cm, the scale of each 300-frame
    /// window 1.59 falling to 1.42 → within 1.58–1.61, the map 33,944 → 24,124 voxels.
    pub anchors: usize,
    /// A new keyframe is linked to the nearest anchor whose flow distance (as for
    /// `proximity_flow`) is below this.
    pub anchor_flow: f64,
    /// A retiring keyframe is not stored as an anchor where one lies within this flow
    /// distance already: the oldest view of a place stays its reference.
    pub anchor_spacing: f64,
    /// Anchor links live at most (the oldest goes).
    pub anchor_links: usize,
    /// Edges in the window at most (co-visibility edges are not added past it). 80,
    /// not DROID's 48: with 16 keyframes the neighbour edges alone take ~60, and the
    /// co-visibility edges past them are what holds the scale over the window
    /// (300 frames of sitting_xyz, ARK: 48 edges 2.6 cm, 80 edges 1.7 cm).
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
    /// the image centre). Measured, 100 frames at 640×480: the focal error +2.7 →
    /// +0.3% on walking_halfsphere, whose principal point (as every scene's, TUM fr1's)
    /// lies 10 px from the centre.
    pub refine_principal_point: bool,
    /// Without known intrinsics, the warm-up's solves refine them after the sweep (off
    /// by default: measured, the refinement moved the swept focal length 2–7% away
    /// from the truth on the simulator's scenes, with Huber or Geman–McClure).
    pub refine_intrinsics: bool,
    /// A flow refresh keeps a cell's previous target (and weight) where the current
    /// estimate reprojects the cell within this many grid pixels of it, instead of
    /// aligning it again from nearly the same start (0: every refresh measures every
    /// cell). Measured at 0.25: 40–60% of the refreshed cells kept, ATE within 1%.
    pub refresh_keep_px: f32,
    /// A BA solve ends once an accepted step lowers its energy by less than this
    /// fraction (0: every iteration runs). Not applied to the focal sweep, whose
    /// candidates are compared after equal iterations. Measured (300 frames of
    /// walking_xyz, walking_halfsphere, sitting_xyz, descriptor, huber): at 1e-6 every
    /// keyframe's second solve ran all 6 iterations for a 3–7% lower energy; 1e-3 (and
    /// 1e-2) left the ATE within 0.02 mm (3.58, 3.18, 6.39 mm) and took the solves from
    /// 183–220 to 128–131 ms a keyframe.
    pub ba_min_decrease: f64,
    /// Flow refresh + BA rounds for each keyframe after the warm-up (at least 1; the
    /// second re-measures the cells the first solve moved). Measured (300 frames of
    /// walking_xyz, walking_halfsphere, sitting_xyz, descriptor, huber, one run each):
    /// 1 round against 2 cut the keyframe work p50 by 20–25% (refresh −30%, solve
    /// −40%) for ATE 0.37 / 0.31 / 0.65 cm against 0.36 / 0.32 / 0.64: 2 by default, 1
    /// for a machine whose mapping thread falls behind.
    pub refine_rounds: usize,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            levels: 4,
            keyframe_flow: 2.0,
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
            flow_structure_fill: false,
            frame_delta_px: 0.05,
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
        if self.map_prior_band.is_nan() || self.map_prior_band < 0.0 {
            return Err(format!(
                "map_prior_band must be a non-negative number or inf, not {}",
                self.map_prior_band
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
