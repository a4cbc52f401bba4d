//! Recordings for the rerun viewer: the camera per frame (pose and pinhole, so the
//! frustum shows), keyframe images, the map's voxels, latency and keyframe counts, the
//! trajectories at the end (and the ground truth of a `sim:` input), a query's scores
//! and hits. Into a `.rrd` file (`--rerun FILE`) or a running viewer
//! (`--rerun-connect [ADDR]`); the `viewer` cargo feature (on by default) builds it.
//!
//! Entity paths (the first camera's frame is the world: x right, y down, z forward):
//! `world/camera` (transform), `world/camera/image` (pinhole, keyframe images),
//! `world/map` (voxels), `world/trajectory/estimate`, `world/trajectory/ground_truth`,
//! `world/query/hits` (boxes), `metrics/track_ms`, `metrics/keyframes`.

use crate::out_dir::Existing;
use anyhow::{Result, bail};
use rvipe_calib::{Pinhole, Se3};
use std::path::{Path, PathBuf};

#[cfg(not(feature = "viewer"))]
mod off;
#[cfg(feature = "viewer")]
mod record;
#[cfg(not(feature = "viewer"))]
pub use off::Viewer;
#[cfg(feature = "viewer")]
pub use record::Viewer;

/// Whether this build records for the viewer (the `viewer` cargo feature).
pub const AVAILABLE: bool = cfg!(feature = "viewer");

/// A running viewer's address unless `--rerun-connect ADDR` names another.
pub const DEFAULT_ADDR: &str = "rerun+http://127.0.0.1:9876/proxy";

/// `--rerun FILE` and `--rerun-connect [ADDR]`, shared by `run`, `backend` and `query`.
#[derive(clap::Args, Debug, Clone, Default)]
pub struct ViewerArgs {
    /// Record for the rerun viewer into this .rrd file (`rerun FILE` opens it).
    #[arg(long, value_name = "FILE.rrd")]
    pub rerun: Option<PathBuf>,
    /// Stream to a running rerun viewer (default rerun+http://127.0.0.1:9876/proxy).
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = DEFAULT_ADDR, conflicts_with = "rerun")]
    pub rerun_connect: Option<String>,
}

impl ViewerArgs {
    /// The target the flags name, if any; an error in a build without the viewer.
    pub fn target(&self) -> Result<Option<ViewerTarget>> {
        let target = match (&self.rerun, &self.rerun_connect) {
            (Some(file), _) => Some(ViewerTarget::File(file.clone())),
            (None, Some(addr)) => Some(ViewerTarget::Connect(addr.clone())),
            (None, None) => None,
        };
        if target.is_some() && !AVAILABLE {
            bail!("this rvipe was built without the `viewer` feature: --rerun is not available");
        }
        if let Some(ViewerTarget::Connect(addr)) = &target {
            let scheme = ["rerun://", "rerun+http://", "rerun+https://"];
            if !scheme.iter().any(|s| addr.starts_with(s)) || !addr.ends_with("/proxy") {
                bail!("--rerun-connect {addr}: expected rerun+http://HOST:PORT/proxy");
            }
        }
        Ok(target)
    }
}

/// Where a recording goes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum ViewerTarget {
    /// A `.rrd` file.
    File(PathBuf),
    /// A running viewer's gRPC proxy (`rerun+http://HOST:PORT/proxy`).
    Connect(String),
}

impl ViewerTarget {
    /// The target with a recording file made ready like an output folder: an existing
    /// file is refused ([`Existing::Refuse`]), replaced, or kept while the recording
    /// goes to the first free `NAME.N.rrd` ([`Existing::NewSegment`]).
    pub fn claim(&self, existing: Existing) -> Result<Self> {
        let Self::File(path) = self else {
            return Ok(self.clone());
        };
        if !path.exists() {
            return Ok(self.clone());
        }
        match existing {
            Existing::Refuse => bail!(
                "{} exists: --force replaces it, or name another file",
                path.display()
            ),
            Existing::Replace => Ok(self.clone()),
            Existing::NewSegment => Ok(Self::File(free_name(path)?)),
        }
    }

    /// The target as a report names it.
    pub fn label(&self) -> String {
        match self {
            Self::File(path) => path.display().to_string(),
            Self::Connect(addr) => addr.clone(),
        }
    }
}

/// The first `STEM.N.EXT` beside `path` that does not exist, N from 1.
fn free_name(path: &Path) -> Result<PathBuf> {
    let stem = path
        .file_stem()
        .map_or_else(String::new, |s| s.to_string_lossy().into_owned());
    let ext = path
        .extension()
        .map_or_else(|| "rrd".into(), |e| e.to_string_lossy().into_owned());
    for n in 1..10_000 {
        let candidate = path.with_file_name(format!("{stem}.{n}.{ext}"));
        if !candidate.exists() {
            return Ok(candidate);
        }
    }
    bail!("{}: no free numbered name beside it", path.display())
}

/// A frame's pixels as the viewer shows a keyframe.
#[derive(Debug, Clone, Copy)]
pub enum FramePixels<'a> {
    /// RGB, 8 bits per channel.
    Rgb(&'a [u8]),
    /// Intensity per pixel, 0–1 (a backend's prepared frame).
    Intensity(&'a [f32]),
}

/// What the viewer is told about one tracked frame.
#[derive(Debug, Clone, Copy)]
pub struct FrameView<'a> {
    /// The frame's sequence number (the `frame` timeline).
    pub seq: u64,
    /// Its time stamp, seconds (the `time` timeline).
    pub timestamp_s: f64,
    /// Its pose (the newest keyframe's where it has none yet).
    pub world_from_camera: Option<Se3>,
    /// The current intrinsics, pixels of the input frames.
    pub intrinsics: Option<Pinhole>,
    /// Frame size, pixels.
    pub size: (usize, usize),
    /// Keyframes so far.
    pub keyframes: usize,
    /// Time the session spent on the frame, milliseconds.
    pub track_ms: f64,
    /// The pixels, given for a keyframe only.
    pub keyframe_pixels: Option<FramePixels<'a>>,
}

/// Colour of a score in `[lo, hi]`: blue (low) through green to red (high).
pub fn score_colour(score: f32, lo: f32, hi: f32) -> [u8; 3] {
    let t = if hi > lo && score.is_finite() {
        ((score - lo) / (hi - lo)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let ramp = |x: f32| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    [
        ramp(2.0 * t - 1.0),
        ramp(1.0 - (2.0 * t - 1.0).abs()),
        ramp(1.0 - 2.0 * t),
    ]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scores_run_from_blue_to_red() {
        assert_eq!(score_colour(0.0, 0.0, 1.0), [0, 0, 255]);
        assert_eq!(score_colour(0.5, 0.0, 1.0), [0, 255, 0]);
        assert_eq!(score_colour(1.0, 0.0, 1.0), [255, 0, 0]);
        assert_eq!(score_colour(f32::NAN, 0.0, 1.0), [0, 0, 255]);
        assert_eq!(score_colour(3.0, 1.0, 1.0), [0, 0, 255]);
    }

    #[test]
    fn an_existing_recording_is_refused_replaced_or_kept() {
        let dir = std::env::temp_dir().join(format!("rvipe-viewer-claim-{}", std::process::id()));
        std::fs::create_dir_all(&dir).expect("temp dir");
        let file = dir.join("run.rrd");
        let target = ViewerTarget::File(file.clone());
        assert_eq!(target.claim(Existing::Refuse).expect("free"), target);
        std::fs::write(&file, b"earlier").expect("write");
        assert!(target.claim(Existing::Refuse).is_err());
        assert_eq!(target.claim(Existing::Replace).expect("replace"), target);
        let kept = target.claim(Existing::NewSegment).expect("new name");
        assert_eq!(kept, ViewerTarget::File(dir.join("run.1.rrd")));
        let args = |addr: &str| ViewerArgs {
            rerun: None,
            rerun_connect: Some(addr.into()),
        };
        assert!(args("rerun+http://127.0.0.1:9").target().is_err());
        assert!(args("127.0.0.1:9876/proxy").target().is_err());
        let connect = ViewerTarget::Connect(DEFAULT_ADDR.into());
        assert_eq!(connect.claim(Existing::Refuse).expect("no file"), connect);
        std::fs::remove_dir_all(&dir).ok();
    }
}
