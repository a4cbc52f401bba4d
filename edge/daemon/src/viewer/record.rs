//! The recording itself, through the `rerun` crate.

use super::{FramePixels, FrameView, ViewerTarget, score_colour};
use anyhow::{Context, Result};
use rvipe_calib::{Se3, StampedPose};
use rvipe_slam::map::VoxelMap;
use rvipe_slam::query::Hit;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};

/// A recording stream; clones log into the same recording.
#[derive(Clone)]
pub struct Viewer {
    stream: rerun::RecordingStream,
    /// The pinhole last logged `(fx, fy, cx, cy, width, height)`: logged again on change.
    pinhole: Option<[f32; 6]>,
    /// Items the stream refused (logged; the run goes on).
    errors: Arc<AtomicUsize>,
    /// The file or address, as the report names it.
    label: String,
}

impl std::fmt::Debug for Viewer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Viewer")
            .field("errors", &self.errors())
            .finish_non_exhaustive()
    }
}

impl Viewer {
    /// A recording named `app` into `target` (a file is created now; a viewer is
    /// connected to in the background and buffered for until it answers).
    pub fn open(target: &ViewerTarget, app: &'static str) -> Result<Self> {
        let builder = rerun::RecordingStreamBuilder::new(app);
        let stream = match target {
            ViewerTarget::File(path) => builder
                .save(path)
                .with_context(|| format!("recording into {}", path.display()))?,
            ViewerTarget::Connect(addr) => builder
                .connect_grpc_opts(addr.as_str())
                .with_context(|| format!("connecting to the viewer at {addr}"))?,
        };
        let viewer = Self {
            stream,
            pinhole: None,
            errors: Arc::new(AtomicUsize::new(0)),
            label: target.label(),
        };
        viewer.log_static("world", &rerun::ViewCoordinates::RDF());
        Ok(viewer)
    }

    /// The file or address recorded into.
    pub fn label(&self) -> &str {
        &self.label
    }

    /// Items the recording refused so far.
    pub fn errors(&self) -> usize {
        self.errors.load(Ordering::Relaxed)
    }

    fn counted(&self, what: &str, r: rerun::RecordingStreamResult<()>) {
        if let Err(e) = r {
            let n = self.errors.fetch_add(1, Ordering::Relaxed);
            if n.is_power_of_two() || n == 0 {
                tracing::warn!("viewer: {what} not recorded ({e}); {} so far", n + 1);
            }
        }
    }

    fn log(&self, path: &str, item: &impl rerun::AsComponents) {
        self.counted(path, self.stream.log(path, item));
    }

    fn log_static(&self, path: &str, item: &impl rerun::AsComponents) {
        self.counted(path, self.stream.log_static(path, item));
    }

    /// One tracked frame: the camera's pose, the pinhole where it changed, the
    /// keyframe image, the latency and keyframe count.
    pub fn frame(&mut self, f: &FrameView) {
        self.stream.set_time_sequence("frame", f.seq as i64);
        self.stream.set_duration_secs("time", f.timestamp_s);
        if let Some(pose) = f.world_from_camera {
            self.log("world/camera", &transform(&pose));
        }
        let (w, h) = f.size;
        if let Some(k) = f.intrinsics {
            let pinhole = [k.fx, k.fy, k.cx, k.cy, w as f64, h as f64].map(|v| v as f32);
            if self.pinhole != Some(pinhole) {
                self.pinhole = Some(pinhole);
                let item = rerun::Pinhole::from_focal_length_and_resolution(
                    [pinhole[0], pinhole[1]],
                    [pinhole[4], pinhole[5]],
                )
                .with_principal_point([pinhole[2], pinhole[3]]);
                self.log("world/camera/image", &item);
            }
        }
        let resolution = [w as u32, h as u32];
        match f.keyframe_pixels {
            Some(FramePixels::Rgb(rgb)) => {
                self.log(
                    "world/camera/image",
                    &rerun::Image::from_rgb24(rgb.to_vec(), resolution),
                );
            }
            Some(FramePixels::Intensity(intensity)) => {
                let grey: Vec<u8> = intensity
                    .iter()
                    .map(|v| (v.clamp(0.0, 1.0) * 255.0).round() as u8)
                    .collect();
                self.log(
                    "world/camera/image",
                    &rerun::Image::from_l8(grey, resolution),
                );
            }
            None => {}
        }
        self.log("metrics/track_ms", &rerun::Scalars::single(f.track_ms));
        self.log(
            "metrics/keyframes",
            &rerun::Scalars::single(f.keyframes as f64),
        );
    }

    /// The map's voxels (transient ones left out) in their image colour, at the frame
    /// last logged.
    pub fn map(&mut self, map: &VoxelMap) {
        let voxels: Vec<_> = map.voxels().filter(|v| !v.is_transient()).collect();
        let item = rerun::Points3D::new(voxels.iter().map(|v| v.position))
            .with_colors(
                voxels
                    .iter()
                    .map(|v| rerun::Color::from_rgb(v.colour[0], v.colour[1], v.colour[2])),
            )
            .with_radii([0.5 * map.config().voxel as f32]);
        self.log("world/map", &item);
    }

    /// The estimated trajectory from `out/trajectory.txt` and, where `out` has one, the
    /// ground truth (`groundtruth.txt`) aligned onto it by Sim(3), as line strips.
    pub fn trajectories(&mut self, out: &Path) {
        let Ok(estimate) = rvipe_formats::tum::read_trajectory(&out.join("trajectory.txt")) else {
            return;
        };
        let positions = |poses: &[StampedPose], map: &dyn Fn(&Se3) -> [f32; 3]| -> Vec<[f32; 3]> {
            poses.iter().map(|p| map(&p.world_from_camera)).collect()
        };
        let at = |p: &Se3| p.translation.map(|v| v as f32).into();
        let strip = positions(&estimate, &at);
        self.log(
            "world/trajectory/estimate",
            &rerun::LineStrips3D::new([strip]).with_colors([rerun::Color::from_rgb(255, 160, 0)]),
        );
        let Ok(truth) = rvipe_formats::tum::read_trajectory(&out.join("groundtruth.txt")) else {
            return;
        };
        let Ok(e) = rvipe_eval::evaluate(&truth, &estimate, rvipe_eval::Alignment::Sim3, 0.02)
        else {
            tracing::warn!("viewer: the ground truth could not be aligned with the estimate");
            return;
        };
        // reference = s·R·estimate + t, so estimate = Rᵀ(reference − t) / s.
        let a = e.alignment;
        let onto = |p: &Se3| {
            let q = a.rotation.transpose() * (p.translation - a.translation) / a.scale;
            [q.x as f32, q.y as f32, q.z as f32]
        };
        let strip = positions(&truth, &onto);
        self.log(
            "world/trajectory/ground_truth",
            &rerun::LineStrips3D::new([strip]).with_colors([rerun::Color::from_rgb(0, 200, 255)]),
        );
    }

    /// A query's answer: every voxel coloured by its score (blue low, red high) and the
    /// hits as boxes labelled with their rank and score.
    pub fn query(&mut self, map: &VoxelMap, scores: &[f32], hits: &[Hit]) {
        let finite = scores.iter().copied().filter(|s| s.is_finite());
        let lo = finite.clone().fold(f32::INFINITY, f32::min);
        let hi = finite.fold(f32::NEG_INFINITY, f32::max);
        let item = rerun::Points3D::new(map.voxels().map(|v| v.position))
            .with_colors(scores.iter().map(|&s| {
                let [r, g, b] = score_colour(s, lo, hi);
                rerun::Color::from_rgb(r, g, b)
            }))
            .with_radii([0.5 * map.config().voxel as f32]);
        self.log_static("world/map", &item);
        let sizes = hits
            .iter()
            .map(|h| [0, 1, 2].map(|i| (h.max[i] - h.min[i]).max(map.config().voxel as f32)));
        let boxes = rerun::Boxes3D::from_mins_and_sizes(hits.iter().map(|h| h.min), sizes)
            .with_labels(
                hits.iter()
                    .enumerate()
                    .map(|(i, h)| format!("#{} {:.3}", i + 1, h.score)),
            );
        self.log_static("world/query/hits", &boxes);
    }

    /// Waits until everything logged is written or sent.
    pub fn flush(&self) {
        if let Err(e) = self.stream.flush_blocking() {
            tracing::warn!("viewer: the recording could not be flushed ({e})");
        }
    }
}

fn transform(pose: &Se3) -> rerun::Transform3D {
    let [x, y, z, w] = pose.quaternion_xyzw().map(|v| v as f32);
    let t = pose.translation.map(|v| v as f32);
    rerun::Transform3D::from_translation_rotation(
        [t.x, t.y, t.z],
        rerun::Quaternion::from_xyzw([x, y, z, w]),
    )
}
