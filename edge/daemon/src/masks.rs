//! The dynamic-region masks of the keyframes that leave the tracker's window: the share
//! of cells the signal down-weighted (for `report.json`) and, with `--debug-masks`,
//! each keyframe's evidence as a grey PNG at the input's size (`OUT/masks/STAMP.png`,
//! white = moving, 255 = evidence 1).

use rvipe_slam::tracker::RetiredKeyframe;
use rvipe_slam::tracker::dynamic::static_weight;
use std::path::PathBuf;

/// Input pixels per grid cell side.
const CELL: usize = rvipe_slam::tracker::GRID_CELL_PX as usize;

/// Counts and, where asked, writes the masks.
#[derive(Debug, Default)]
pub struct DynamicMasks {
    /// Where the PNGs go (`OUT/masks`), if they are written.
    dir: Option<PathBuf>,
    /// Keyframes that carried a signal.
    pub keyframes: usize,
    /// Cells of those keyframes.
    pub cells: u64,
    /// Of them, cells weighed less than fully.
    pub down_weighted: u64,
    /// Of them, cells weighed 0 (kept out of the BA and the map).
    pub excluded: u64,
    /// PNGs written.
    pub written: usize,
    /// PNGs that could not be written (counted, logged, skipped).
    pub failures: usize,
    image: Vec<u8>,
}

impl DynamicMasks {
    /// Masks written into `dir` (created when the first comes), or only counted.
    pub fn new(dir: Option<PathBuf>) -> Self {
        Self {
            dir,
            ..Self::default()
        }
    }

    /// Counts `kf`'s signal (nothing without one) and writes its mask where asked.
    pub fn record(&mut self, kf: &RetiredKeyframe) {
        let Some(evidence) = &kf.dynamic else {
            return;
        };
        self.keyframes += 1;
        self.cells += evidence.len() as u64;
        for &d in evidence {
            let w = static_weight(d);
            self.down_weighted += u64::from(w < 1.0);
            self.excluded += u64::from(w == 0.0);
        }
        let Some(dir) = &self.dir else {
            return;
        };
        let gw = kf.grid_width.max(1);
        let gh = evidence.len() / gw;
        let (w, h) = (gw * CELL, gh * CELL);
        self.image.clear();
        self.image.extend((0..w * h).map(|p| {
            let d = evidence[(p / w / CELL) * gw + (p % w) / CELL];
            (d.clamp(0.0, 1.0) * 255.0).round() as u8
        }));
        let path = dir.join(format!("{:.6}.png", kf.timestamp_s));
        let written = std::fs::create_dir_all(dir)
            .map_err(anyhow::Error::from)
            .and_then(|()| {
                rvipe_formats::tum::write_grey(&path, w, h, &self.image).map_err(Into::into)
            });
        match written {
            Ok(()) => self.written += 1,
            Err(e) => {
                self.failures += 1;
                tracing::warn!("mask {} not written: {e:#}", path.display());
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rvipe_calib::Se3;

    #[test]
    fn a_mask_is_counted_and_written_at_the_input_size() {
        let dir = std::env::temp_dir().join(format!("rvipe-masks-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let mut masks = DynamicMasks::new(Some(dir.join("masks")));
        let mut kf = RetiredKeyframe {
            timestamp_s: 1.5,
            world_from_camera: Se3::identity(),
            grid_width: 4,
            disparity: vec![1.0; 12],
            colour: vec![[0; 3]; 12],
            features: None,
            stability: vec![1.0; 12],
            dynamic: None,
        };
        masks.record(&kf);
        assert_eq!((masks.keyframes, masks.written), (0, 0));
        kf.dynamic = Some((0..12).map(|u| if u < 3 { 1.0 } else { 0.0 }).collect());
        masks.record(&kf);
        assert_eq!((masks.keyframes, masks.cells, masks.excluded), (1, 12, 3));
        let png = rvipe_formats::tum::read_u8(&dir.join("masks/1.500000.png")).unwrap();
        assert_eq!((png.width, png.height), (32, 24));
        assert_eq!(
            (png.data[0], png.data[3 * 8 - 1], png.data[3 * 8]),
            (255, 255, 0)
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
