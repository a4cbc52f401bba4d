//! The simulator as an endless camera (the `sim` feature).

use crate::{CaptureError, FrameMeta, FrameSource, check_dst};
use rvipe_sim::{Image, SimConfig, Simulator};

/// The simulator as an endless camera.
#[derive(Debug)]
pub struct SimSource {
    sim: Simulator,
    image: Image,
    seq: u64,
}

impl SimSource {
    /// A camera on the simulated `config`.
    pub fn new(config: SimConfig) -> Result<Self, CaptureError> {
        let sim = Simulator::new(config)?;
        Ok(Self {
            image: Image::new(config.width, config.height),
            sim,
            seq: 0,
        })
    }
}

impl FrameSource for SimSource {
    fn frame_size(&self) -> (usize, usize) {
        (self.image.width, self.image.height)
    }

    fn next_frame(&mut self, dst: &mut [u8]) -> Result<Option<FrameMeta>, CaptureError> {
        check_dst(dst, self.image.width, self.image.height)?;
        let k = self.seq as usize;
        self.sim.render(k, &mut self.image);
        dst.copy_from_slice(&self.image.rgb);
        let meta = FrameMeta {
            seq: self.seq,
            timestamp_s: self.sim.timestamp_us(k) as f64 * 1e-6,
        };
        self.seq += 1;
        Ok(Some(meta))
    }
}
