//! What the tracker found out about the intrinsics: the warm-up's focal sweep, the
//! rotation check's verdict on it, and whether the warm-up ran on a short input.

use super::bootstrap::FocalSweep;
use super::config::TrackerConfig;
use super::observability::ObservedBy;
use super::rotation::RotationCheck;

/// The intrinsics' history over a run (empty when they were given).
#[derive(Debug, Default)]
pub(super) struct Calibration {
    sweep: Option<FocalSweep>,
    short_warm_up: Option<usize>,
}

impl Calibration {
    /// Keeps what the warm-up's focal sweep tried and chose.
    pub fn swept(&mut self, sweep: FocalSweep) {
        self.sweep = Some(sweep);
    }

    /// The focal sweep, once it ran.
    pub fn sweep(&self) -> Option<&FocalSweep> {
        self.sweep.as_ref()
    }

    /// Whether the rotation check is due: once, when the window of `keyframes`
    /// keyframes is first full after a sweep ran, with the check on in `config`.
    pub fn rotation_check_due(&self, config: &TrackerConfig, keyframes: usize) -> bool {
        let unchecked = self
            .sweep
            .as_ref()
            .is_some_and(|s| s.rotation_check.is_none());
        unchecked && config.calibration.rotation_check && keyframes >= config.window.size
    }

    /// Records the rotation check's verdict; the sweep's estimate is then observed by
    /// the rotation where the check replaced it.
    pub fn checked(&mut self, check: RotationCheck) {
        if let Some(sweep) = &mut self.sweep {
            if check.applied {
                sweep.observed_by = ObservedBy::Rotation;
            }
            sweep.rotation_check = Some(check);
        }
    }

    /// Records that the warm-up ran at the end of the input on `keyframes` keyframes.
    pub fn warmed_up_short(&mut self, keyframes: usize) {
        self.short_warm_up = Some(keyframes);
    }

    /// `Some(k)` when the warm-up ran at the end of the input on `k` keyframes.
    pub fn short_warm_up(&self) -> Option<usize> {
        self.short_warm_up
    }
}
