//! A build without the `viewer` feature: no recording can be opened, so none of these
//! methods is ever reached.

use super::{FrameView, ViewerTarget};
use anyhow::{Result, bail};
use rvipe_slam::map::VoxelMap;
use rvipe_slam::query::Hit;
use std::convert::Infallible;
use std::path::Path;

/// Stands for a recording stream in a build that has none.
#[derive(Debug, Clone)]
pub struct Viewer {
    never: Infallible,
}

impl Viewer {
    /// Always an error: this build has no viewer.
    pub fn open(_target: &ViewerTarget, _app: &'static str) -> Result<Self> {
        bail!("this rvipe was built without the `viewer` feature")
    }

    /// The file or address recorded into.
    pub fn label(&self) -> &str {
        match self.never {}
    }

    /// Items the recording refused.
    pub fn errors(&self) -> usize {
        match self.never {}
    }

    /// One tracked frame.
    pub fn frame(&mut self, _f: &FrameView) {
        match self.never {}
    }

    /// The map's voxels.
    pub fn map(&mut self, _map: &VoxelMap) {
        match self.never {}
    }

    /// The trajectories of an output folder.
    pub fn trajectories(&mut self, _out: &Path) {
        match self.never {}
    }

    /// A query's scores and hits.
    pub fn query(&mut self, _map: &VoxelMap, _scores: &[f32], _hits: &[Hit]) {
        match self.never {}
    }

    /// Waits until everything logged is written.
    pub fn flush(&self) {
        match self.never {}
    }
}
