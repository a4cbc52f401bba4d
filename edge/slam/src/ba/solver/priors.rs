//! Which cells' disparity priors count in a solve.

use super::super::{StabilityCells, agreement_field, stability_field};
use super::BundleAdjuster;
use crate::ba::graph::Graph;

impl BundleAdjuster {
    /// Switches the disparity prior off on the cells whose stability is below
    /// `prior_min_stability`, judged by the map's stability field (every cell whose
    /// reprojection lands counts, a correspondence away from its reprojection as
    /// disagreeing), not the ARK field, which counts confident correspondences only and
    /// leaves most cells of a walking person unknown (measured in `TrackerConfig::
    /// prior_min_stability`; keyframes without embeddings are not judged by it), and on
    /// the cells whose correspondences agree with their reprojections (within
    /// `prior_agreement_px`) less often than `prior_min_agreement`.
    pub(super) fn gate_priors(&mut self, graph: &Graph) {
        let (min, min_agree) = (
            self.config.prior_min_stability,
            self.config.prior_min_agreement,
        );
        let priors = graph.keyframes.iter().any(|k| k.disparity_prior.is_some());
        let features = graph.keyframes.iter().any(|k| k.embeddings.is_some());
        let field = (priors && features && min > 0.0)
            .then(|| stability_field(graph, &self.config, StabilityCells::MAP));
        let agreement = (priors && min_agree > 0.0)
            .then(|| agreement_field(graph, self.config.prior_agreement_px));
        for (i, kl) in self.kf.iter_mut().enumerate() {
            kl.prior_on.fill(true);
            // Keyframes without embeddings have no stability to judge by.
            if let Some(field) = &field
                && graph.keyframes[i].embeddings.is_some()
            {
                for (on, s) in kl.prior_on.iter_mut().zip(&field[i]) {
                    *on &= *s >= min;
                }
            }
            if let Some(agreement) = &agreement {
                for (on, a) in kl.prior_on.iter_mut().zip(&agreement[i]) {
                    *on &= *a >= min_agree;
                }
            }
        }
    }
}
