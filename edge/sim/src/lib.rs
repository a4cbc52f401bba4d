//! Deterministic synthetic indoor sequences with ground truth, for testing and
//! benchmarking radio-vipe without a camera or a data set.
//!
//! A [`Simulator`] renders a textured room with furniture, people who walk or sway, and a
//! chair moved halfway through, seen by a camera moving like the TUM RGB-D fr3
//! sequences. Each frame comes with RGB, depth, class and instance labels, the pose and
//! the intrinsics. [`oracle`] holds SIMULATED stand-ins for an embedding model and a
//! depth network; [`write_sequence`] writes a sequence in the TUM RGB-D layout.
//!
//! ```
//! use rvipe_sim::{Image, SceneName, SimConfig, Simulator};
//!
//! let config = SimConfig { width: 64, height: 48, ..SimConfig::new(SceneName::WalkingXyz) };
//! let mut sim = Simulator::new(config).unwrap();
//! let mut image = Image::new(64, 48);
//! let world_from_camera = sim.render(0, &mut image);
//! assert!(image.depth_m.iter().all(|d| *d > 0.0));
//! # let _ = world_from_camera;
//! ```

mod furniture;
pub mod motion;
mod movers;
pub mod oracle;
mod people;
pub mod photos;
mod primitives;
pub mod render;
pub mod rng;
mod rooms;
pub mod scene;
mod sequence;
mod spec;
pub mod texture;

pub use motion::{CameraMotion, CameraPath};
pub use render::{Image, Renderer};
pub use rooms::RoomLook;
pub use scene::{Agents, CLASSES, ClassInfo, World};
pub use sequence::write_sequence;
pub use spec::SimSpec;

use rvipe_calib::{Pinhole, Se3};
use std::fmt;
use std::str::FromStr;

/// Timestamp of frame 0, microseconds.
pub const START_US: u64 = 1_000_000_000;

/// The named scenes (after the TUM RGB-D fr3 dynamic-object sequences).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum SceneName {
    /// People walking, camera translating.
    WalkingXyz,
    /// People walking, camera rotating.
    WalkingRpy,
    /// People walking, camera rotating as in `walking_rpy` while it translates ±2.5 cm per axis:
    /// built to break the rotation-only focal length check.
    TurningXyz,
    /// People walking, camera on a half sphere.
    WalkingHalfsphere,
    /// People walking, camera still.
    WalkingStatic,
    /// People sitting and swaying, camera translating.
    SittingXyz,
    /// Nothing moves but the camera (no people, no moved chair).
    StaticXyz,
    /// Two people pacing 1–2 m in front of a translating camera (a fifth to a third of
    /// the view each): built to break the tracker.
    CrowdXyz,
    /// A board carrying a real photo sliding through the view 0.9 m in front of a
    /// translating camera from the first frame: built to break the warm-up.
    OccluderXyz,
    /// The crowd of `crowd_xyz` in a room with bare walls, ceiling and floor: built to
    /// break the flow where only the furniture, the posters and the people carry texture.
    PlainXyz,
    /// The crowd of `crowd_xyz` in a room whose walls and ceiling are real photos.
    PhotoXyz,
}

impl SceneName {
    /// Every scene.
    pub const ALL: [SceneName; 11] = [
        SceneName::WalkingXyz,
        SceneName::WalkingRpy,
        SceneName::WalkingHalfsphere,
        SceneName::WalkingStatic,
        SceneName::SittingXyz,
        SceneName::StaticXyz,
        SceneName::CrowdXyz,
        SceneName::OccluderXyz,
        SceneName::PlainXyz,
        SceneName::PhotoXyz,
        SceneName::TurningXyz,
    ];

    /// The scenes built to break the tracker (moving objects near the camera).
    pub const HARD: [SceneName; 4] = [
        SceneName::CrowdXyz,
        SceneName::OccluderXyz,
        SceneName::PlainXyz,
        SceneName::PhotoXyz,
    ];

    /// The scene's name as used on the command line.
    pub fn as_str(&self) -> &'static str {
        match self {
            SceneName::WalkingXyz => "walking_xyz",
            SceneName::WalkingRpy => "walking_rpy",
            SceneName::WalkingHalfsphere => "walking_halfsphere",
            SceneName::WalkingStatic => "walking_static",
            SceneName::SittingXyz => "sitting_xyz",
            SceneName::StaticXyz => "static_xyz",
            SceneName::CrowdXyz => "crowd_xyz",
            SceneName::OccluderXyz => "occluder_xyz",
            SceneName::PlainXyz => "plain_xyz",
            SceneName::PhotoXyz => "photo_xyz",
            SceneName::TurningXyz => "turning_xyz",
        }
    }

    /// Camera motion of the scene.
    pub fn motion(&self) -> CameraMotion {
        match self {
            SceneName::WalkingXyz
            | SceneName::SittingXyz
            | SceneName::StaticXyz
            | SceneName::CrowdXyz
            | SceneName::OccluderXyz
            | SceneName::PlainXyz
            | SceneName::PhotoXyz => CameraMotion::Xyz,
            SceneName::WalkingRpy => CameraMotion::Rpy,
            SceneName::TurningXyz => CameraMotion::RpyShift,
            SceneName::WalkingHalfsphere => CameraMotion::Halfsphere,
            SceneName::WalkingStatic => CameraMotion::Static,
        }
    }

    /// What moves besides the camera.
    pub fn agents(&self) -> Agents {
        match self {
            SceneName::SittingXyz => Agents::Sitting,
            SceneName::StaticXyz => Agents::None,
            SceneName::CrowdXyz | SceneName::PlainXyz | SceneName::PhotoXyz => Agents::Crowd,
            SceneName::OccluderXyz => Agents::Board,
            _ => Agents::Walking,
        }
    }

    /// Whether the chair is moved halfway through.
    pub fn has_displaced_object(&self) -> bool {
        !matches!(
            self,
            SceneName::StaticXyz
                | SceneName::CrowdXyz
                | SceneName::OccluderXyz
                | SceneName::PlainXyz
                | SceneName::PhotoXyz
        )
    }

    /// How the room's walls, ceiling and floor look.
    pub fn look(&self) -> RoomLook {
        match self {
            SceneName::PlainXyz => RoomLook::Bare,
            SceneName::PhotoXyz => RoomLook::Photos,
            _ => RoomLook::Procedural,
        }
    }
}

impl fmt::Display for SceneName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// Errors of the simulator.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// An unknown scene name.
    #[error(
        "unknown scene '{0}' (expected one of: walking_xyz, walking_rpy, walking_halfsphere, walking_static, sitting_xyz, static_xyz, crowd_xyz, occluder_xyz, plain_xyz, photo_xyz, turning_xyz)"
    )]
    UnknownScene(String),
    /// Image size out of range.
    #[error("image size {width}×{height} out of range (each side 16..=8192 pixels)")]
    BadSize {
        /// Width asked for.
        width: usize,
        /// Height asked for.
        height: usize,
    },
    /// A `sim:` input that does not parse.
    #[error("bad sim input '{0}' (expected SCENE[:WxH][:seed=N])")]
    BadSpec(String),
    /// Frame rate or length out of range.
    #[error("frame rate {fps} must be in (0, 1000] and the sequence at least 1 frame long")]
    BadTiming {
        /// Frame rate asked for.
        fps: f64,
    },
}

impl FromStr for SceneName {
    type Err = SimError;
    fn from_str(s: &str) -> Result<Self, SimError> {
        SceneName::ALL
            .iter()
            .copied()
            .find(|n| n.as_str() == s)
            .ok_or_else(|| SimError::UnknownScene(s.to_string()))
    }
}

/// What to simulate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimConfig {
    /// Scene.
    pub scene: SceneName,
    /// Image width, pixels.
    pub width: usize,
    /// Image height, pixels.
    pub height: usize,
    /// Seed of textures, phases and noise.
    pub seed: u64,
    /// Sequence length in frames: the chair moves at its midpoint.
    pub frames: usize,
    /// Frames per second.
    pub fps: f64,
    /// Horizontal field of view of the camera, degrees (10–170); none: [`true_intrinsics`].
    pub fov_deg: Option<f64>,
}

impl SimConfig {
    /// 640×480 at 30 FPS, 300 frames, seed 0.
    pub fn new(scene: SceneName) -> Self {
        Self {
            scene,
            width: 640,
            height: 480,
            seed: 0,
            frames: 300,
            fps: 30.0,
            fov_deg: None,
        }
    }

    /// The camera's intrinsics: [`true_intrinsics`], with the focal lengths of
    /// `fov_deg` where given (their ratio and the principal point kept).
    pub fn camera(&self) -> Pinhole {
        let k = true_intrinsics(self.width, self.height);
        match self.fov_deg {
            Some(fov) => {
                let fx = 0.5 * self.width as f64 / (0.5 * fov.to_radians()).tan();
                Pinhole::new(fx, fx * k.fy / k.fx, k.cx, k.cy)
            }
            None => k,
        }
    }
}

/// The true intrinsics of a simulated `width × height` camera: a ~62° horizontal field
/// of view, slightly different focal lengths, and a principal point deliberately off
/// the image centre.
pub fn true_intrinsics(width: usize, height: usize) -> Pinhole {
    let (w, h) = (width as f64, height as f64);
    Pinhole::new(
        535.4 * w / 640.0,
        539.2 * h / 480.0,
        0.5 * (w - 1.0) + 0.015 * w,
        0.5 * (h - 1.0) - 0.02 * h,
    )
}

/// A simulated sequence: world, camera path and renderer.
#[derive(Debug)]
pub struct Simulator {
    config: SimConfig,
    world: World,
    path: CameraPath,
    camera: Pinhole,
    renderer: Renderer,
}

impl Simulator {
    /// Builds the sequence described by `config`.
    pub fn new(config: SimConfig) -> Result<Self, SimError> {
        let side = 16..=8192;
        if !side.contains(&config.width) || !side.contains(&config.height) {
            return Err(SimError::BadSize {
                width: config.width,
                height: config.height,
            });
        }
        if !(config.fps > 0.0 && config.fps <= 1000.0) || config.frames == 0 {
            return Err(SimError::BadTiming { fps: config.fps });
        }
        if config.fov_deg.is_some_and(|f| !(10.0..=170.0).contains(&f)) {
            return Err(SimError::BadSpec(format!(
                "fov={:?}: the field of view must be 10–170 degrees",
                config.fov_deg
            )));
        }
        let duration_s = if config.scene.has_displaced_object() {
            config.frames as f64 / config.fps
        } else {
            f64::INFINITY
        };
        let path = CameraPath::new(config.scene.motion(), config.seed);
        let mut world = World::new(
            config.scene.agents(),
            config.scene.look(),
            duration_s,
            config.seed,
        );
        world.board_follows(&path);
        Ok(Self {
            world,
            path,
            camera: config.camera(),
            renderer: Renderer::new(),
            config,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.config
    }

    /// The true intrinsics (for evaluation; the SLAM must not be given them).
    pub fn intrinsics(&self) -> Pinhole {
        self.camera
    }

    /// The world (for ground-truth queries).
    pub fn world(&self) -> &World {
        &self.world
    }

    /// Timestamp of frame `index`, microseconds.
    pub fn timestamp_us(&self, index: usize) -> u64 {
        START_US + (index as f64 * 1e6 / self.config.fps).round() as u64
    }

    /// Seconds from the start of the sequence to frame `index`.
    pub fn time_s(&self, index: usize) -> f64 {
        (self.timestamp_us(index) - START_US) as f64 * 1e-6
    }

    /// The true `world_from_camera` of frame `index`.
    pub fn world_from_camera(&self, index: usize) -> Se3 {
        self.path.world_from_camera(self.time_s(index))
    }

    /// Renders frame `index` into `out` (sized by [`Image::new`] with the configured
    /// size) and returns its true `world_from_camera`.
    pub fn render(&mut self, index: usize, out: &mut Image) -> Se3 {
        let pose = self.world_from_camera(index);
        if out.width != self.config.width || out.height != self.config.height {
            *out = Image::new(self.config.width, self.config.height);
        }
        let t = self.time_s(index);
        self.renderer
            .render(&self.world, t, &self.camera, &pose, out);
        pose
    }
}

/// Formats a microsecond timestamp as TUM does, seconds with six decimals.
pub fn format_timestamp_us(us: u64) -> String {
    format!("{}.{:06}", us / 1_000_000, us % 1_000_000)
}
