//! The hard scenes' moving objects: people who walk close in front of the camera
//! (1–2 m away, each a fifth to a third of the view) and a flat board carrying a real
//! photo that slides through the view from the first frame.

use crate::motion::CameraPath;
use crate::primitives::{Primitive, Shape};
use crate::rng::Rng;
use nalgebra::Vector3;
use std::f64::consts::{PI, TAU};

/// Two people pacing across the view at fixed distances from the camera's start.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Crowd {
    /// `y` of each walker's line, metres (the default camera stands at `y = 0.7`).
    lane_y: [f64; 2],
    /// Half the length of each walker's pacing line, metres.
    half_span: [f64; 2],
    /// Walking speed, m/s.
    speed: [f64; 2],
    /// Phase of each walker along its line, `[0, 1)`.
    phase: [f64; 2],
}

impl Crowd {
    /// Lanes 1.1–1.5 m and 1.6–2.0 m in front of the camera's start, speeds and phases
    /// drawn from `rng`.
    pub(crate) fn draw(rng: &mut Rng) -> Self {
        Self {
            lane_y: [0.7 + rng.range(1.1, 1.5), 0.7 + rng.range(1.6, 2.0)],
            half_span: [rng.range(0.5, 0.8), rng.range(0.6, 0.9)],
            speed: [rng.range(0.4, 0.6), rng.range(0.5, 0.7)],
            phase: [rng.range(0.0, 1.0), rng.range(0.0, 1.0)],
        }
    }

    /// Position, heading and stride phase of walker `k` at `t_s`: back and forth along
    /// `x` around the room's middle (`x = 3`), the two in opposite directions.
    pub(crate) fn walker(&self, k: usize, t_s: f64) -> (Vector3<f64>, f64, f64) {
        let (half, speed) = (self.half_span[k], self.speed[k]);
        let period = 4.0 * half / speed;
        let s = ((t_s / period + self.phase[k]) % 1.0) * 2.0;
        let sign = if k == 0 { 1.0 } else { -1.0 };
        let (offset, heading) = if s < 1.0 {
            (-half + 2.0 * half * s, if k == 0 { 0.0 } else { PI })
        } else {
            (half - 2.0 * half * (s - 1.0), if k == 0 { PI } else { 0.0 })
        };
        let pos = Vector3::new(3.0 + sign * offset, self.lane_y[k], 0.0);
        (pos, heading, t_s * speed / 0.6 * TAU)
    }
}

/// A 0.6 m × 0.4 m board carrying a photo, facing the camera 0.8–1.0 m in front of
/// it, travelling with the camera and sliding sideways across its view (in view at
/// `t = 0`), as something carried past the camera would.
#[derive(Debug, Clone)]
pub(crate) struct Board {
    /// The photo's texture index.
    pub(crate) texture: usize,
    /// Class id of what the photo shows.
    pub(crate) class: u8,
    /// Distance in front of the camera's start, metres.
    distance_m: f64,
    /// Sideways amplitude, metres.
    amplitude: f64,
    /// Period of one slide there and back, seconds.
    period_s: f64,
    /// Phase of the slide, radians.
    phase: f64,
    /// The camera it travels with.
    path: Option<CameraPath>,
}

impl Board {
    /// Board width and height, metres.
    pub(crate) const SIZE_M: [f64; 2] = [0.6, 0.4];
    /// Instance id of the board.
    pub(crate) const INSTANCE: u16 = 300;

    /// A board with photo `texture` (class `class`) whose slide is drawn from `rng`.
    pub(crate) fn draw(texture: usize, class: u8, rng: &mut Rng) -> Self {
        Self {
            texture,
            class,
            distance_m: rng.range(0.8, 1.0),
            amplitude: rng.range(0.3, 0.45),
            period_s: rng.range(5.0, 8.0),
            // Within ±0.5 rad of the centre of the view at the start.
            phase: rng.range(-0.5, 0.5),
            path: None,
        }
    }

    /// Makes the board travel with the camera on `path`.
    pub(crate) fn follow(&mut self, path: CameraPath) {
        self.path = Some(path);
    }

    /// The board at `t_s` (its texture anchored at its lower left corner).
    pub(crate) fn primitive(&self, t_s: f64) -> Primitive {
        let eye = self.path.as_ref().map_or(Vector3::new(3.0, 0.7, 1.5), |p| {
            p.world_from_camera(t_s).translation
        });
        let x = eye.x + self.amplitude * (TAU * t_s / self.period_s + self.phase).sin();
        let [w, h] = Self::SIZE_M;
        let y = eye.y + self.distance_m;
        let min = Vector3::new(x - 0.5 * w, y, eye.z - 0.5 * h);
        let max = Vector3::new(x + 0.5 * w, y + 0.02, eye.z + 0.5 * h);
        Primitive {
            shape: Shape::Aabb { min, max },
            texture: self.texture,
            anchor: min,
            heading: 0.0,
            class: self.class,
            instance: Self::INSTANCE,
        }
    }
}

#[cfg(test)]
mod tests {
    use crate::render::Image;
    use crate::{SceneName, SimConfig, Simulator};

    /// Share of the pixels of `frame` on something moving, per frame of `frames`.
    fn moving_share(scene: SceneName, seed: u64, frames: &[usize]) -> Vec<f64> {
        let mut sim = Simulator::new(SimConfig {
            width: 128,
            height: 96,
            seed,
            ..SimConfig::new(scene)
        })
        .expect("simulator");
        let mut img = Image::new(128, 96);
        frames
            .iter()
            .map(|&k| {
                sim.render(k, &mut img);
                let t = sim.time_s(k);
                let moving = img
                    .instance_id
                    .iter()
                    .filter(|&&i| sim.world().is_moving(i, t))
                    .count();
                moving as f64 / img.instance_id.len() as f64
            })
            .collect()
    }

    #[test]
    fn the_crowd_covers_a_fifth_to_a_third_of_the_view_on_average() {
        let frames: Vec<usize> = (0..300).step_by(10).collect();
        for seed in 0..5 {
            let share = moving_share(SceneName::CrowdXyz, seed, &frames);
            let mean = share.iter().sum::<f64>() / share.len() as f64;
            assert!(
                (0.15..0.40).contains(&mean),
                "seed {seed}: {mean:.3} {share:.2?}"
            );
        }
    }

    #[test]
    fn the_board_is_in_view_from_the_first_frame_and_slides() {
        for seed in 0..5 {
            let share = moving_share(SceneName::OccluderXyz, seed, &[0, 30, 60, 90, 120]);
            assert!((0.15..0.5).contains(&share[0]), "seed {seed}: {share:.3?}");
            let mean = share.iter().sum::<f64>() / share.len() as f64;
            assert!(
                share.iter().all(|&s| s > 0.03) && mean > 0.1,
                "seed {seed}: {share:.3?}"
            );
        }
    }
}
