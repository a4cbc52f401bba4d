//! What `sim:` inputs add, behind the `sim` feature: the SIMULATED oracle features and
//! depth (the simulator re-rendering the input's frame) and the ground truth trajectory.
//! Without the feature the types are empty and `sim:` inputs are refused when opened.

#[cfg(feature = "sim")]
mod with_sim {
    use anyhow::{Context, Result};
    use rvipe_models::TextEncoder;
    use rvipe_sim::oracle::SimulatedEmbeddings;
    use rvipe_sim::{Image, SimConfig, SimSpec, Simulator};
    use std::path::Path;

    /// The simulation behind `input` at `width × height` (none unless it is `sim:`).
    pub fn sim_config(input: &str, width: usize, height: usize) -> Result<Option<SimConfig>> {
        Ok(SimSpec::config_of(input, width, height)?)
    }

    /// SIMULATED embeddings of the simulator's own frames: the real MiniLM
    /// embeddings of the class names, plus surface variation, noise and blur.
    #[derive(Debug)]
    pub struct OracleFeatures {
        sim: Simulator,
        embeddings: SimulatedEmbeddings,
        image: Image,
        channel_major: Vec<f32>,
    }

    impl OracleFeatures {
        /// The oracle of `input` (a `sim:` input) at `width × height`, its class
        /// vectors from `text`.
        pub fn new(
            input: &str,
            width: usize,
            height: usize,
            text: &mut TextEncoder,
        ) -> Result<Self> {
            let config =
                sim_config(input, width, height)?.context("oracle features need a sim: input")?;
            Self::of(config, text)
        }

        /// The oracle of `config`.
        pub fn of(config: SimConfig, text: &mut TextEncoder) -> Result<Self> {
            let dim = text.dim();
            let embeddings =
                SimulatedEmbeddings::from_class_names(dim, config.seed + 11, |names, out| {
                    text.encode(names, out).map_err(anyhow::Error::from)
                })?;
            Ok(Self {
                sim: Simulator::new(config)?,
                embeddings,
                image: Image::new(config.width, config.height),
                channel_major: Vec::new(),
            })
        }

        /// Values per cell.
        pub fn dim(&self) -> usize {
            self.embeddings.dim()
        }

        /// Frame `index`'s embeddings into `out`, pixel-major on the 8-pixel grid.
        pub fn compute(&mut self, index: usize, out: &mut Vec<f32>) -> Result<usize, String> {
            let dim = self.embeddings.dim();
            let cells = (self.image.width / 8) * (self.image.height / 8);
            self.sim.render(index, &mut self.image);
            self.channel_major.resize(dim * cells, 0.0);
            self.embeddings
                .embed(&self.image, index as u64, &mut self.channel_major)
                .map_err(|e| e.to_string())?;
            out.resize(dim * cells, 0.0);
            for c in 0..cells {
                for k in 0..dim {
                    out[c * dim + k] = self.channel_major[k * cells + c];
                }
            }
            Ok(dim)
        }
    }

    /// The simulator's metric depth of its own frames (SIMULATED oracle depth).
    #[derive(Debug)]
    pub struct OracleDepth {
        sim: Simulator,
        image: Image,
        block: Vec<f32>,
    }

    impl OracleDepth {
        /// The oracle of `input` (a `sim:` input) at `width × height`.
        pub fn new(input: &str, width: usize, height: usize) -> Result<Self> {
            let config = sim_config(input, width, height)?
                .context("--depth-prior oracle needs a sim: input")?;
            Ok(Self {
                sim: Simulator::new(config)?,
                image: Image::new(width, height),
                block: Vec::new(),
            })
        }

        /// Frame `index`'s depth, metres, on the 8-pixel grid into `out`.
        pub fn compute(&mut self, index: usize, out: &mut Vec<f32>) {
            self.sim.render(index, &mut self.image);
            self.image.grid_depth(8, out, &mut self.block);
        }
    }

    /// `OUT/groundtruth.txt` for a `sim:` input: the true pose of each `(seq, stamp)`
    /// in `frames` (nothing for other inputs).
    pub fn write_groundtruth(
        out: &Path,
        input: &str,
        width: usize,
        height: usize,
        frames: &[(u64, f64)],
    ) -> Result<()> {
        let Some(config) = sim_config(input, width, height)? else {
            return Ok(());
        };
        let sim = Simulator::new(config)?;
        let truth: Vec<rvipe_calib::StampedPose> = frames
            .iter()
            .map(|&(seq, t)| rvipe_calib::StampedPose {
                timestamp_s: t,
                world_from_camera: sim.world_from_camera(seq as usize),
            })
            .collect();
        rvipe_formats::tum::write_trajectory(&out.join("groundtruth.txt"), &truth)?;
        Ok(())
    }
}

#[cfg(not(feature = "sim"))]
mod without_sim {
    use anyhow::{Result, bail};
    use rvipe_models::TextEncoder;
    use std::path::Path;

    fn refused<T>(input: &str) -> Result<T> {
        bail!("'{input}': this build has no simulator (built without the `sim` feature)")
    }

    /// No simulation in this build: an error for a `sim:` input, else none.
    pub fn sim_config(input: &str, _width: usize, _height: usize) -> Result<Option<()>> {
        if input.starts_with("sim:") {
            return refused(input);
        }
        Ok(None)
    }

    /// Oracle features: none in this build.
    #[derive(Debug)]
    pub enum OracleFeatures {}

    impl OracleFeatures {
        /// An error: this build has no simulator.
        pub fn new(input: &str, _: usize, _: usize, _: &mut TextEncoder) -> Result<Self> {
            refused(input)
        }

        /// Never called (no value exists).
        pub fn dim(&self) -> usize {
            match *self {}
        }

        /// Never called (no value exists).
        pub fn compute(&mut self, _: usize, _: &mut Vec<f32>) -> Result<usize, String> {
            match *self {}
        }
    }

    /// Oracle depth: none in this build.
    #[derive(Debug)]
    pub enum OracleDepth {}

    impl OracleDepth {
        /// An error: this build has no simulator.
        pub fn new(input: &str, _: usize, _: usize) -> Result<Self> {
            refused(input)
        }

        /// Never called (no value exists).
        pub fn compute(&mut self, _: usize, _: &mut Vec<f32>) {
            match *self {}
        }
    }

    /// Nothing to write: no input of this build has a ground truth.
    pub fn write_groundtruth(
        _: &Path,
        _: &str,
        _: usize,
        _: usize,
        _: &[(u64, f64)],
    ) -> Result<()> {
        Ok(())
    }
}

#[cfg(feature = "sim")]
pub use with_sim::*;
#[cfg(not(feature = "sim"))]
pub use without_sim::*;
