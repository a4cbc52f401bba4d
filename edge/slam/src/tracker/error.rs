//! Why a frame could not be tracked.

use crate::ba::BaError;
use crate::flow::{FlowError, PyramidError};
use crate::pca::PcaError;

/// Why a frame could not be processed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TrackError {
    /// The frame does not match the tracker's size or is unreadable.
    #[error(transparent)]
    Image(#[from] PyramidError),
    /// The flow operator failed.
    #[error(transparent)]
    Flow(#[from] FlowError),
    /// BA failed.
    #[error(transparent)]
    Ba(#[from] BaError),
    /// The PCA of the warm-up features failed.
    #[error("PCA of the keyframe features: {0}")]
    Pca(#[from] PcaError),
    /// A frame came to be measured before the first keyframe came back.
    #[error("no keyframe to measure against yet")]
    NoKeyframe,
    /// A measured frame came after a newer keyframe than the one it was measured
    /// against was committed, or a first frame came to a tracker that has keyframes.
    #[error(
        "a measured frame came out of order (measured against keyframe {measured}, newest {newest})"
    )]
    OutOfOrder {
        /// The keyframe number it was measured against.
        measured: usize,
        /// The newest keyframe's number.
        newest: usize,
    },
}
