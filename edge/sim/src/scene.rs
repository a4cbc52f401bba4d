//! The synthetic indoor world: a 6 m × 5 m × 2.8 m room with furniture, posters, people
//! who walk or sway, and one chair that is moved halfway through (quasi-static change).
//!
//! World frame: `x` along the room's width, `y` into the room (away from the default
//! camera position), `z` up; metres.

use crate::furniture::{Object, furniture};
use crate::movers::{Board, Crowd};
use crate::people::person;
use crate::photos::photo;
use crate::primitives::tex;
pub use crate::primitives::{Primitive, Shape, class};
use crate::rng::Rng;
use crate::rooms::{RoomLook, dress};
use crate::texture::{Pattern, Texture};
use nalgebra::Vector3;

/// Room extent, metres: `[0, ROOM.x] × [0, ROOM.y] × [0, ROOM.z]`.
pub const ROOM: Vector3<f64> = Vector3::new(6.0, 5.0, 2.8);

/// One semantic class of the world.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ClassInfo {
    /// Label value in the class images.
    pub id: u8,
    /// Name used by language queries and metrics.
    pub name: &'static str,
    /// Background classes (wall, floor, ceiling) are reported apart in the metrics.
    pub background: bool,
}

/// Every class the simulator renders, indexed by id.
pub const CLASSES: [ClassInfo; 15] = [
    ClassInfo {
        id: 0,
        name: "wall",
        background: true,
    },
    ClassInfo {
        id: 1,
        name: "floor",
        background: true,
    },
    ClassInfo {
        id: 2,
        name: "ceiling",
        background: true,
    },
    ClassInfo {
        id: 3,
        name: "table",
        background: false,
    },
    ClassInfo {
        id: 4,
        name: "chair",
        background: false,
    },
    ClassInfo {
        id: 5,
        name: "sofa",
        background: false,
    },
    ClassInfo {
        id: 6,
        name: "bookshelf",
        background: false,
    },
    ClassInfo {
        id: 7,
        name: "cabinet",
        background: false,
    },
    ClassInfo {
        id: 8,
        name: "monitor",
        background: false,
    },
    ClassInfo {
        id: 9,
        name: "plant",
        background: false,
    },
    ClassInfo {
        id: 10,
        name: "person",
        background: false,
    },
    ClassInfo {
        id: 11,
        name: "poster",
        background: false,
    },
    ClassInfo {
        id: 12,
        name: "astronaut",
        background: false,
    },
    ClassInfo {
        id: 13,
        name: "cat",
        background: false,
    },
    ClassInfo {
        id: 14,
        name: "coffee",
        background: false,
    },
];

/// A poster: a textured rectangle flush with a wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Poster {
    /// Which wall: axis (0 = x, 1 = y) and side (`false` at 0, `true` at the far side).
    pub wall_axis: usize,
    /// `true` for the wall at `ROOM[axis]`.
    pub far_side: bool,
    /// Extent along the wall's horizontal axis, metres.
    pub h_range: (f64, f64),
    /// Extent along `z`, metres.
    pub z_range: (f64, f64),
    /// Texture index.
    pub texture: usize,
    /// Class id.
    pub class: u8,
    /// Instance id.
    pub instance: u16,
}

/// What moves in a scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Agents {
    /// Nothing moves but the camera.
    None,
    /// Two people walk across the room.
    Walking,
    /// Two people sit and sway in place.
    Sitting,
    /// Two people pace across the view 1–2 m in front of the camera.
    Crowd,
    /// A board carrying a photo slides through the view about 0.9 m in front of the
    /// camera from the first frame.
    Board,
}

/// The world: static layout, textures and the motion of people and moved objects.
#[derive(Debug, Clone)]
pub struct World {
    /// Textures, indexed by [`Primitive::texture`].
    pub textures: Vec<Texture>,
    /// Posters on the walls.
    pub posters: Vec<Poster>,
    /// Texture per room face: `-x, +x, -y, +y, floor, ceiling`.
    pub face_textures: [usize; 6],
    objects: Vec<Object>,
    agents: Agents,
    /// Start and end of the quasi-static change, seconds from the sequence start.
    displace_window_s: (f64, f64),
    agent_phase: [f64; 2],
    crowd: Crowd,
    board: Option<Board>,
}

impl World {
    /// Builds the world for a sequence of `duration_s` seconds with walls and ceiling
    /// dressed as `look`; `seed` varies textures and the people's phases.
    pub fn new(agents: Agents, look: RoomLook, duration_s: f64, seed: u64) -> Self {
        let mut rng = Rng::stream(seed, 1);
        let looks: [(Pattern, [f32; 3]); 17] = [
            (Pattern::Plaster, [0.78, 0.74, 0.66]),
            (Pattern::Wallpaper, [0.62, 0.70, 0.76]),
            (Pattern::Planks, [0.55, 0.38, 0.22]),
            (Pattern::Plaster, [0.85, 0.85, 0.82]),
            (Pattern::Wood, [0.50, 0.33, 0.18]),
            (Pattern::Fabric, [0.30, 0.36, 0.55]),
            (Pattern::Books, [0.6, 0.5, 0.4]),
            (Pattern::Wood, [0.75, 0.72, 0.66]),
            (Pattern::Dark, [0.10, 0.11, 0.13]),
            (Pattern::Foliage, [0.15, 0.42, 0.12]),
            (Pattern::Plaster, [0.62, 0.32, 0.20]),
            (Pattern::Skin, [0.85, 0.64, 0.50]),
            (Pattern::Cloth, [0.70, 0.15, 0.12]),
            (Pattern::Cloth, [0.20, 0.50, 0.30]),
            (Pattern::Picture, [0.9, 0.8, 0.3]),
            (Pattern::Picture, [0.2, 0.5, 0.9]),
            (Pattern::Wood, [0.35, 0.22, 0.12]),
        ];
        let mut textures: Vec<Texture> = looks
            .iter()
            .map(|&(p, c)| Texture::generate(p, c, &mut rng))
            .collect();

        let objects = furniture();

        let poster = |axis, far, h_range, z_range, texture, class, instance| Poster {
            wall_axis: axis,
            far_side: far,
            h_range,
            z_range,
            texture,
            class,
            instance,
        };
        // One procedural picture (class "poster"); PICTURE_A stays generated so the
        // random stream of the other textures does not change.
        let mut posters = vec![poster(
            0,
            true,
            (1.2, 2.2),
            (1.2, 1.9),
            tex::PICTURE_B,
            class::POSTER,
            101,
        )];
        // Real photos (3:2) whose class names say what they show. The far wall's `u` (x)
        // runs left to right as seen from the room, the +x wall's (y) right to left.
        let photos = [
            (
                "astronaut",
                tex::PHOTO_ASTRONAUT,
                class::ASTRONAUT,
                1,
                (2.0, 3.2),
                (1.35, 2.15),
                100,
            ),
            (
                "cat",
                tex::PHOTO_CAT,
                class::CAT,
                1,
                (3.6, 4.65),
                (1.45, 2.15),
                102,
            ),
            (
                "coffee",
                tex::PHOTO_COFFEE,
                class::COFFEE,
                0,
                (2.6, 3.5),
                (1.3, 1.9),
                103,
            ),
        ];
        for (name, texture, class, axis, h, z, instance) in photos {
            let size = [h.1 - h.0, z.1 - z.0];
            let look = match photo(name) {
                Some(p) => Texture::from_photo(&p.rgb, p.width, p.height, size, axis == 0),
                None => Texture::generate(Pattern::Picture, [0.5, 0.5, 0.5], &mut rng),
            };
            debug_assert_eq!(textures.len(), texture);
            textures.push(look);
            posters.push(poster(axis, true, h, z, texture, class, instance));
        }
        let mid = 0.5 * duration_s;
        // Drawn after every other scene's draws, so that their worlds stay as they were.
        let agent_phase = [rng.range(0.0, 1.0), rng.range(0.0, 1.0)];
        let crowd = Crowd::draw(&mut rng);
        let board = (agents == Agents::Board).then(|| {
            let k = (rng.next_u64() % 3) as usize;
            let name = ["astronaut", "cat", "coffee"][k];
            let classes = [class::ASTRONAUT, class::CAT, class::COFFEE];
            let look = match photo(name) {
                Some(p) => Texture::from_photo(&p.rgb, p.width, p.height, Board::SIZE_M, false),
                None => Texture::generate(Pattern::Picture, [0.5, 0.5, 0.5], &mut rng),
            };
            textures.push(look);
            Board::draw(textures.len() - 1, classes[k], &mut rng)
        });
        let face_textures = match dress(look, seed, &mut textures) {
            Some(faces) => faces,
            None => [
                tex::WALL_B,
                tex::WALL_B,
                tex::WALL_A,
                tex::WALL_A,
                tex::FLOOR,
                tex::CEILING,
            ],
        };
        Self {
            textures,
            posters,
            face_textures,
            objects,
            agents,
            displace_window_s: (mid - 0.5, mid + 0.5),
            agent_phase,
            crowd,
            board,
        }
    }

    /// Makes the sliding board (if any) travel with the camera on `path`.
    pub fn board_follows(&mut self, path: &crate::motion::CameraPath) {
        if let Some(board) = &mut self.board {
            board.follow(path.clone());
        }
    }

    /// Whether instance `instance` is moving at `t_s` (people, the board, the chair
    /// while it is moved): the ground truth of a dynamic-region mask.
    pub fn is_moving(&self, instance: u16, t_s: f64) -> bool {
        let people = self.agents != Agents::None
            && self.agents != Agents::Board
            && (Self::FIRST_AGENT_INSTANCE..Self::FIRST_AGENT_INSTANCE + 2).contains(&instance);
        let board = self.board.is_some() && instance == Board::INSTANCE;
        let (a, b) = self.displace_window_s;
        let chair = instance == Self::DISPLACED_INSTANCE && (a..=b).contains(&t_s);
        people || board || chair
    }

    /// Instance ids of the room's faces (`-x, +x, -y, +y, floor, ceiling`).
    pub const FACE_INSTANCES: [u16; 6] = [1, 2, 3, 4, 5, 6];

    /// Instance id of the chair that is moved halfway through.
    pub const DISPLACED_INSTANCE: u16 = 12;

    /// Fraction of the displacement applied at time `t_s` (0 before, 1 after, smooth).
    pub fn displacement_progress(&self, t_s: f64) -> f64 {
        let (a, b) = self.displace_window_s;
        let x = ((t_s - a) / (b - a)).clamp(0.0, 1.0);
        x * x * (3.0 - 2.0 * x)
    }

    /// Appends every primitive of the world at time `t_s` to `out` (cleared first).
    pub fn primitives_at(&self, t_s: f64, out: &mut Vec<Primitive>) {
        out.clear();
        let progress = self.displacement_progress(t_s);
        for object in &self.objects {
            let offset = object
                .displacement
                .map_or(Vector3::zeros(), |d| d * progress);
            for part in &object.parts {
                out.push(Primitive {
                    shape: part.shape.translated(offset),
                    texture: part.texture,
                    anchor: offset,
                    heading: 0.0,
                    class: part.class,
                    instance: object.instance,
                });
            }
        }
        match self.agents {
            Agents::None => {}
            Agents::Walking => {
                for k in 0..2 {
                    let (pos, heading, stride) = self.walker(k, t_s);
                    let instance = Self::FIRST_AGENT_INSTANCE + k as u16;
                    person(out, pos, heading, stride, false, instance, k);
                }
            }
            Agents::Sitting => {
                let headings = [0.0, std::f64::consts::PI];
                for (k, heading) in headings.into_iter().enumerate() {
                    let pos = self.sitter(k, t_s);
                    let instance = Self::FIRST_AGENT_INSTANCE + k as u16;
                    person(out, pos, heading, 0.0, true, instance, k);
                }
            }
            Agents::Crowd => {
                for k in 0..2 {
                    let (pos, heading, stride) = self.crowd.walker(k, t_s);
                    let instance = Self::FIRST_AGENT_INSTANCE + k as u16;
                    person(out, pos, heading, stride, false, instance, k);
                }
            }
            Agents::Board => {
                if let Some(board) = &self.board {
                    out.push(board.primitive(t_s));
                }
            }
        }
    }

    /// Instance ids of the people (agent `k` has `FIRST_AGENT_INSTANCE + k`).
    pub const FIRST_AGENT_INSTANCE: u16 = 200;

    /// Where the body of agent `instance` is at `t_s` (its reference point on the floor),
    /// or `None` when no such agent exists in this world.
    pub fn agent_position(&self, instance: u16, t_s: f64) -> Option<Vector3<f64>> {
        let k = instance.checked_sub(Self::FIRST_AGENT_INSTANCE)? as usize;
        if k >= 2 {
            return None;
        }
        match self.agents {
            Agents::None | Agents::Board => None,
            Agents::Crowd => Some(self.crowd.walker(k, t_s).0),
            Agents::Walking => Some(self.walker(k, t_s).0),
            Agents::Sitting => Some(self.sitter(k, t_s)),
        }
    }

    fn sitter(&self, k: usize, t_s: f64) -> Vector3<f64> {
        let seats = [Vector3::new(0.62, 2.7, 0.0), Vector3::new(4.42, 2.95, 0.0)];
        let phase = self.agent_phase[k] * std::f64::consts::TAU;
        let sway = 0.06 * (std::f64::consts::TAU * t_s / 3.0 + phase).sin();
        seats[k] + Vector3::new(sway, 0.5 * sway, 0.0)
    }

    /// Position, heading and stride phase of walker `k` at `t_s`.
    fn walker(&self, k: usize, t_s: f64) -> (Vector3<f64>, f64, f64) {
        let phase = self.agent_phase[k];
        let tau = std::f64::consts::TAU;
        if k == 0 {
            // Back and forth across the room in front of the table.
            let (x0, x1, speed) = (1.0, 5.0, 0.7);
            let period = 2.0 * (x1 - x0) / speed;
            let s = ((t_s / period + phase) % 1.0) * 2.0;
            let (x, heading) = if s < 1.0 {
                (x0 + (x1 - x0) * s, 0.0)
            } else {
                (x1 - (x1 - x0) * (s - 1.0), std::f64::consts::PI)
            };
            (Vector3::new(x, 2.5, 0.0), heading, t_s * speed / 0.6 * tau)
        } else {
            // A loop around the table.
            let (rx, ry, speed) = (2.0, 1.3, 0.6);
            let period = tau * 0.5 * (rx + ry) / speed;
            let a = (t_s / period + phase) * tau;
            let pos = Vector3::new(3.0 + rx * a.cos(), 3.2 + ry * a.sin(), 0.0);
            let heading = (ry * a.cos()).atan2(-rx * a.sin());
            (pos, heading, t_s * speed / 0.6 * tau)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn classes_are_indexed_by_id() {
        for (i, c) in CLASSES.iter().enumerate() {
            assert_eq!(c.id as usize, i);
        }
    }

    #[test]
    fn the_chair_moves_only_around_the_midpoint() {
        let w = World::new(Agents::None, RoomLook::Procedural, 10.0, 1);
        let chair_x = |t: f64| {
            let mut prims = Vec::new();
            w.primitives_at(t, &mut prims);
            let p = prims
                .iter()
                .find(|p| p.instance == World::DISPLACED_INSTANCE)
                .expect("chair");
            p.shape.bounds().0.x
        };
        assert_eq!(chair_x(0.0), chair_x(4.4));
        assert_eq!(chair_x(5.6), chair_x(10.0));
        assert!((chair_x(0.0) - chair_x(10.0) - 0.55).abs() < 1e-12);
    }

    #[test]
    fn walkers_stay_in_the_room_and_move() {
        let w = World::new(Agents::Walking, RoomLook::Procedural, 10.0, 5);
        let mut prims = Vec::new();
        let mut last = None;
        for k in 0..300 {
            w.primitives_at(k as f64 / 30.0, &mut prims);
            let people: Vec<_> = prims.iter().filter(|p| p.class == class::PERSON).collect();
            assert!(!people.is_empty());
            for p in &people {
                let (lo, hi) = p.shape.bounds();
                assert!(
                    lo.x > 0.0 && lo.y > 0.0 && hi.x < ROOM.x && hi.y < ROOM.y && hi.z < ROOM.z
                );
            }
            let head = people.last().expect("person").shape.bounds().0;
            if let Some(prev) = last {
                let step: Vector3<f64> = head - prev;
                assert!(
                    step.norm() > 1e-3 && step.norm() < 0.1,
                    "step {}",
                    step.norm()
                );
            }
            last = Some(head);
        }
    }
}
