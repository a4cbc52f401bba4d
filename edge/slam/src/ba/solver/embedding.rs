//! The [`BundleAdjuster`]'s embedding-residual state: the packed grids and cell products
//! it refreshes once per solve, and the counts of its terms (built with the
//! `embedding-residual` feature only).

use super::BundleAdjuster;
use crate::ba::BaReport;
use crate::ba::embed::{CellDots, EmbeddingModel};
use crate::ba::graph::Graph;
use crate::ba::pixels::{cell_grams, compact_embeddings};

impl BundleAdjuster {
    /// Packs the leading `embed_k` components of every keyframe's grid and their cell
    /// Gram matrices (buffers reused).
    pub(super) fn pack_embeddings(&mut self, graph: &Graph) {
        compact_embeddings(graph, &self.config, &mut self.packed);
        cell_grams(graph, &self.config, &self.packed, &mut self.grams);
    }

    /// Drops every pixel's embedding model and kept cell products: the next
    /// linearisation is exact and computes every product (a solve's embeddings may not
    /// be the last one's).
    pub(super) fn forget_embedding_models(&mut self) {
        for el in self.kf.iter_mut().flat_map(|k| k.edges.iter_mut()) {
            el.embed_model.fill(EmbeddingModel::NONE);
            el.embed_dots.fill(CellDots::NONE);
        }
    }

    /// Embedding terms of the last linearisation: `(linearised exactly, counted by
    /// their model)` (see `BaConfig::embed_reuse_px`).
    pub fn embedding_counts(&self) -> (usize, usize) {
        self.kf
            .iter()
            .flat_map(|k| k.edges.iter())
            .fold((0, 0), |(e, r), el| {
                (e + el.embed_counts.0, r + el.embed_counts.1)
            })
    }

    /// Of the last linearisation's exact embedding terms, those whose target cell's
    /// products were kept from an earlier one of the solve (`O(k)` work saved, the same
    /// numbers).
    pub fn embedding_cells_kept(&self) -> usize {
        self.kf
            .iter()
            .flat_map(|k| k.edges.iter())
            .map(|el| el.embed_counts.2)
            .sum()
    }

    /// Adds the last linearisation's embedding counts to `report`.
    pub(super) fn count_embedding_terms(&self, report: &mut BaReport) {
        let (exact, reused) = self.embedding_counts();
        report.embedding_exact += exact;
        report.embedding_reused += reused;
        report.embedding_cells_kept += self.embedding_cells_kept();
    }
}
