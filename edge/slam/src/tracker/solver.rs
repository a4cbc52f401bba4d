//! The window's BA solve as a part of its own: the bundle adjuster, the caller's time
//! box, the newest report and the dynamic signal's cell weights; and [`WindowSolve`],
//! the window, its flow refresh and the solver borrowed together, which the warm-up's
//! calibration solves (`bootstrap.rs`, `rotation.rs`) drive.

use super::config::TrackerConfig;
use super::dynamic::DynamicCells;
use super::error::TrackError;
use super::keyframe_window::KeyframeWindow;
use super::refresh::EdgeRefresh;
use crate::ba::{BaConfig, BaReport, BundleAdjuster, Graph};
use crate::kernel::Kernel;

/// Says when the caller's time for the current keyframe's BA is spent (the backend
/// checks a clock; the tracker itself has none). Asked before every GN iteration after
/// a solve's first and before the second flow refresh of a keyframe, so each keyframe
/// gets at least one refresh and one iteration. The warm-up solve is never cut.
pub struct BaBudget(pub Box<dyn FnMut() -> bool + Send>);

impl std::fmt::Debug for BaBudget {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("BaBudget(..)")
    }
}

/// What one window solve runs with.
#[derive(Debug, Clone, Copy)]
pub(super) struct SolveRequest {
    /// Gauss–Newton iterations at most.
    pub iterations: usize,
    /// Window keyframes held, pose and disparities, after the anchors.
    pub fixed: usize,
    /// Anchors attached in front of the window (held too).
    pub anchors: usize,
    /// Whether the depth priors weigh in (not during the warm-up's calibration).
    pub priors: bool,
    /// The robust kernel: the BA's, or the warm-up's and the sweep's redescending one.
    pub kernel: Kernel,
    /// Relative energy decrease below which the solve stops (0: every iteration runs).
    pub min_decrease: f64,
    /// Whether the dynamic signal weighs the cells and is updated after the solve.
    pub dynamic_cells: bool,
    /// Whether [`BaBudget`] may cut it.
    pub budgeted: bool,
}

impl SolveRequest {
    /// The BA's settings from `config` for `iterations` with `fixed` keyframes held,
    /// `anchors` attached, the priors on once `initialised`; not budgeted.
    pub fn new(
        config: &TrackerConfig,
        anchors: usize,
        initialised: bool,
        iterations: usize,
        fixed: usize,
    ) -> Self {
        Self {
            iterations,
            fixed,
            anchors,
            priors: initialised,
            kernel: config.ba.kernel,
            min_decrease: config.ba.min_decrease,
            dynamic_cells: config.ba.dynamic_cells,
            budgeted: false,
        }
    }

    /// The bundle adjuster's configuration for this solve.
    pub fn ba_config(&self, config: &TrackerConfig) -> BaConfig {
        BaConfig {
            iterations: self.iterations,
            // Anchors in front of the window are held, pose and disparities.
            fixed_poses: self.fixed + self.anchors,
            frozen_disparities: self.anchors,
            #[cfg(feature = "embedding-residual")]
            gamma_embed: config.ba.embed_weight,
            // The warm-up calibrates without the priors (a metric prior there pulls the
            // focal length with the scale); they are adopted after it.
            alpha_disp: if self.priors {
                config.priors.weight
            } else {
                0.0
            },
            prior_huber: config.priors.huber,
            prior_min_stability: config.priors.min_stability,
            prior_min_agreement: config.priors.min_agreement,
            prior_agreement_px: config.priors.agreement_px,
            kernel: self.kernel,
            min_relative_decrease: self.min_decrease,
            ..BaConfig::default()
        }
    }
}

/// The window's bundle adjuster and what its solves leave behind.
#[derive(Debug)]
pub(super) struct WindowSolver {
    ba: BundleAdjuster,
    budget: Option<BaBudget>,
    /// Keyframes whose solves the budget cut.
    cut_keyframes: usize,
    last_report: Option<BaReport>,
    /// The BA's cell weights from the dynamic signal, reused between solves.
    cell_weights: Vec<Vec<f32>>,
}

impl Default for WindowSolver {
    fn default() -> Self {
        Self {
            ba: BundleAdjuster::new(BaConfig::default()),
            budget: None,
            cut_keyframes: 0,
            last_report: None,
            cell_weights: Vec::new(),
        }
    }
}

impl WindowSolver {
    /// Sets (or removes) the time box of each keyframe's BA.
    pub fn set_budget(&mut self, budget: Option<BaBudget>) {
        self.budget = budget;
    }

    /// Whether a budget is set and says the keyframe's time is spent.
    pub fn budget_spent(&mut self) -> bool {
        self.budget.as_mut().is_some_and(|b| (b.0)())
    }

    /// Counts a keyframe whose solves the budget cut.
    pub fn count_cut(&mut self, cut: bool) {
        self.cut_keyframes += usize::from(cut);
    }

    /// Keyframes whose solves the budget cut.
    pub fn cut_keyframes(&self) -> usize {
        self.cut_keyframes
    }

    /// The report of the newest solve.
    pub fn last_report(&self) -> Option<&BaReport> {
        self.last_report.as_ref()
    }

    /// One solve of `graph` under `config` as `request` says, the dynamic signal
    /// weighing the cells and updated after it where the request has it. Returns
    /// whether the budget cut it.
    pub fn solve(
        &mut self,
        graph: &mut Graph,
        dynamic: &mut DynamicCells,
        config: &TrackerConfig,
        request: SolveRequest,
    ) -> Result<bool, TrackError> {
        self.ba.set_config(request.ba_config(config));
        let offset = request.anchors;
        let ark = matches!(request.kernel, Kernel::Ark(_));
        if request.dynamic_cells && ark {
            // ARK takes its shape per cell from the signal instead of weights.
            let field = dynamic.stability(graph, offset);
            self.ba.set_stability(Some(field));
        } else if request.dynamic_cells {
            let mut weights = std::mem::take(&mut self.cell_weights);
            dynamic.weights_into(graph, offset, &mut weights);
            self.ba.set_cell_weights(Some(weights));
        }
        let report = match (&mut self.budget, request.budgeted) {
            (Some(BaBudget(exhausted)), true) => self.ba.optimize_within(graph, exhausted.as_mut()),
            _ => self.ba.optimize(graph),
        };
        if let Some(weights) = self.ba.take_cell_weights() {
            self.cell_weights = weights;
        }
        if request.dynamic_cells {
            dynamic.update(graph, offset);
        }
        let report = report?;
        let cut = report.cut;
        self.last_report = Some(report);
        Ok(cut)
    }
}

/// The window, its refresh and the solver borrowed together with the settings of the
/// tracker's solves: what a calibration solve over the window needs.
pub(super) struct WindowSolve<'a> {
    pub window: &'a mut KeyframeWindow,
    pub refresh: &'a mut EdgeRefresh,
    pub solver: &'a mut WindowSolver,
    pub dynamic: &'a mut DynamicCells,
    pub config: &'a TrackerConfig,
    /// Anchors attached in front of the window.
    pub anchors: usize,
    /// Whether the warm-up has run (the priors weigh in).
    pub initialised: bool,
    /// Input frame size, pixels.
    pub width: usize,
    pub height: usize,
}

impl WindowSolve<'_> {
    /// The tracker's settings for a solve of `iterations` with `fixed` keyframes held.
    pub fn request(&self, iterations: usize, fixed: usize) -> SolveRequest {
        SolveRequest::new(
            self.config,
            self.anchors,
            self.initialised,
            iterations,
            fixed,
        )
    }

    /// One solve of the window as `request` says; returns whether the budget cut it.
    pub fn solve(&mut self, request: SolveRequest) -> Result<bool, TrackError> {
        self.solver
            .solve(&mut self.window.graph, self.dynamic, self.config, request)
    }
}
