//! The synthetic indoor world: a 6 m × 5 m × 2.8 m room with furniture, posters, people
//! who walk or sway, and one chair that is moved halfway through (quasi-static change).
//!
//! World frame: `x` along the room's width, `y` into the room (away from the default
//! camera position), `z` up; metres.

use crate::rng::Rng;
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
pub const CLASSES: [ClassInfo; 12] = [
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
];

/// Class ids by name, for readable scene code.
pub mod class {
    #![allow(missing_docs)]
    pub const WALL: u8 = 0;
    pub const FLOOR: u8 = 1;
    pub const CEILING: u8 = 2;
    pub const TABLE: u8 = 3;
    pub const CHAIR: u8 = 4;
    pub const SOFA: u8 = 5;
    pub const BOOKSHELF: u8 = 6;
    pub const CABINET: u8 = 7;
    pub const MONITOR: u8 = 8;
    pub const PLANT: u8 = 9;
    pub const PERSON: u8 = 10;
    pub const POSTER: u8 = 11;
}

/// Geometry of one primitive, in world coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shape {
    /// Axis-aligned box.
    Aabb {
        /// Lower corner.
        min: Vector3<f64>,
        /// Upper corner.
        max: Vector3<f64>,
    },
    /// Vertical cylinder with caps.
    Cylinder {
        /// Axis position in `x, y`; `z` is ignored.
        center: Vector3<f64>,
        /// Radius.
        radius: f64,
        /// Bottom height.
        z0: f64,
        /// Top height.
        z1: f64,
    },
    /// Sphere.
    Sphere {
        /// Centre.
        center: Vector3<f64>,
        /// Radius.
        radius: f64,
    },
}

impl Shape {
    /// World-space bounding box `(min, max)`.
    pub fn bounds(&self) -> (Vector3<f64>, Vector3<f64>) {
        match *self {
            Shape::Aabb { min, max } => (min, max),
            Shape::Cylinder {
                center,
                radius,
                z0,
                z1,
            } => (
                Vector3::new(center.x - radius, center.y - radius, z0),
                Vector3::new(center.x + radius, center.y + radius, z1),
            ),
            Shape::Sphere { center, radius } => (
                center - Vector3::repeat(radius),
                center + Vector3::repeat(radius),
            ),
        }
    }

    fn translated(&self, d: Vector3<f64>) -> Self {
        match *self {
            Shape::Aabb { min, max } => Shape::Aabb {
                min: min + d,
                max: max + d,
            },
            Shape::Cylinder {
                center,
                radius,
                z0,
                z1,
            } => Shape::Cylinder {
                center: center + d,
                radius,
                z0: z0 + d.z,
                z1: z1 + d.z,
            },
            Shape::Sphere { center, radius } => Shape::Sphere {
                center: center + d,
                radius,
            },
        }
    }
}

/// A renderable primitive: geometry, look and labels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Primitive {
    /// Geometry.
    pub shape: Shape,
    /// Index into [`World::textures`].
    pub texture: usize,
    /// Texture coordinates are taken relative to this point, so textures move with
    /// moving objects.
    pub anchor: Vector3<f64>,
    /// Rotation of cylinder texture coordinates about the vertical axis (radians).
    pub heading: f64,
    /// Class id.
    pub class: u8,
    /// Instance id (unique per object in the world).
    pub instance: u16,
}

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
}

#[derive(Debug, Clone)]
struct Part {
    shape: Shape,
    texture: usize,
    class: u8,
}

/// A furniture object made of parts that move together.
#[derive(Debug, Clone)]
struct Object {
    parts: Vec<Part>,
    instance: u16,
    /// Moved to `position + displacement` around the sequence midpoint.
    displacement: Option<Vector3<f64>>,
}

/// Texture indices of the world's looks.
mod tex {
    pub const WALL_A: usize = 0;
    pub const WALL_B: usize = 1;
    pub const FLOOR: usize = 2;
    pub const CEILING: usize = 3;
    pub const WOOD: usize = 4;
    pub const FABRIC: usize = 5;
    pub const BOOKS: usize = 6;
    pub const CABINET: usize = 7;
    pub const SCREEN: usize = 8;
    pub const FOLIAGE: usize = 9;
    pub const POT: usize = 10;
    pub const SKIN: usize = 11;
    pub const CLOTH_A: usize = 12;
    pub const CLOTH_B: usize = 13;
    pub const PICTURE_A: usize = 14;
    pub const PICTURE_B: usize = 15;
    pub const CHAIR: usize = 16;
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
}

fn aabb(min: [f64; 3], max: [f64; 3]) -> Shape {
    Shape::Aabb {
        min: Vector3::from(min),
        max: Vector3::from(max),
    }
}

/// Four legs of width `w` under the rectangle `[x0, x1] × [y0, y1]`, up to height `h`.
fn legs(
    (x0, x1): (f64, f64),
    (y0, y1): (f64, f64),
    h: f64,
    w: f64,
    texture: usize,
    class: u8,
) -> Vec<Part> {
    [(x0, y0), (x1 - w, y0), (x0, y1 - w), (x1 - w, y1 - w)]
        .iter()
        .map(|&(x, y)| Part {
            shape: aabb([x, y, 0.0], [x + w, y + w, h]),
            texture,
            class,
        })
        .collect()
}

fn chair(x: f64, y: f64, texture: usize) -> Vec<Part> {
    let mut p = legs(
        (x, x + 0.45),
        (y, y + 0.45),
        0.43,
        0.04,
        texture,
        class::CHAIR,
    );
    p.push(Part {
        shape: aabb([x, y, 0.43], [x + 0.45, y + 0.45, 0.47]),
        texture,
        class: class::CHAIR,
    });
    p.push(Part {
        shape: aabb([x, y + 0.41, 0.47], [x + 0.45, y + 0.45, 0.95]),
        texture,
        class: class::CHAIR,
    });
    p
}

impl World {
    /// Builds the world for a sequence of `duration_s` seconds; `seed` varies textures
    /// and the people's phases.
    pub fn new(agents: Agents, duration_s: f64, seed: u64) -> Self {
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
        let textures = looks
            .iter()
            .map(|&(p, c)| Texture::generate(p, c, &mut rng))
            .collect();

        let mut objects = Vec::new();
        let mut instance = 10u16;
        let mut add = |parts: Vec<Part>, displacement: Option<Vector3<f64>>| {
            objects.push(Object {
                parts,
                instance,
                displacement,
            });
            instance += 1;
        };
        // Table with a monitor on it.
        let mut table = legs((2.2, 3.8), (2.8, 3.6), 0.72, 0.06, tex::WOOD, class::TABLE);
        table.push(Part {
            shape: aabb([2.2, 2.8, 0.72], [3.8, 3.6, 0.77]),
            texture: tex::WOOD,
            class: class::TABLE,
        });
        add(table, None);
        add(
            vec![
                Part {
                    shape: aabb([2.65, 3.30, 0.85], [3.35, 3.36, 1.25]),
                    texture: tex::SCREEN,
                    class: class::MONITOR,
                },
                Part {
                    shape: aabb([2.95, 3.36, 0.77], [3.05, 3.42, 0.85]),
                    texture: tex::SCREEN,
                    class: class::MONITOR,
                },
            ],
            None,
        );
        // The chair that is moved halfway through, and one that stays.
        add(
            chair(1.5, 2.2, tex::CHAIR),
            Some(Vector3::new(-0.55, -0.6, 0.0)),
        );
        add(chair(4.2, 2.9, tex::CHAIR), None);
        // Sofa along the left wall.
        let sofa = vec![
            Part {
                shape: aabb([0.02, 1.8, 0.0], [0.95, 3.8, 0.45]),
                texture: tex::FABRIC,
                class: class::SOFA,
            },
            Part {
                shape: aabb([0.02, 1.8, 0.45], [0.3, 3.8, 0.95]),
                texture: tex::FABRIC,
                class: class::SOFA,
            },
            Part {
                shape: aabb([0.3, 1.8, 0.45], [0.95, 2.0, 0.65]),
                texture: tex::FABRIC,
                class: class::SOFA,
            },
            Part {
                shape: aabb([0.3, 3.6, 0.45], [0.95, 3.8, 0.65]),
                texture: tex::FABRIC,
                class: class::SOFA,
            },
        ];
        add(sofa, None);
        add(
            vec![Part {
                shape: aabb([0.6, 4.62, 0.0], [1.8, 4.98, 2.0]),
                texture: tex::BOOKS,
                class: class::BOOKSHELF,
            }],
            None,
        );
        add(
            vec![Part {
                shape: aabb([5.4, 2.4, 0.0], [5.98, 3.7, 0.9]),
                texture: tex::CABINET,
                class: class::CABINET,
            }],
            None,
        );
        add(
            vec![
                Part {
                    shape: Shape::Cylinder {
                        center: Vector3::new(4.9, 4.5, 0.0),
                        radius: 0.18,
                        z0: 0.0,
                        z1: 0.4,
                    },
                    texture: tex::POT,
                    class: class::PLANT,
                },
                Part {
                    shape: Shape::Sphere {
                        center: Vector3::new(4.9, 4.5, 0.78),
                        radius: 0.4,
                    },
                    texture: tex::FOLIAGE,
                    class: class::PLANT,
                },
            ],
            None,
        );

        let posters = vec![
            Poster {
                wall_axis: 1,
                far_side: true,
                h_range: (2.3, 3.5),
                z_range: (1.35, 2.15),
                texture: tex::PICTURE_A,
                class: class::POSTER,
                instance: 100,
            },
            Poster {
                wall_axis: 0,
                far_side: true,
                h_range: (1.2, 2.2),
                z_range: (1.2, 1.9),
                texture: tex::PICTURE_B,
                class: class::POSTER,
                instance: 101,
            },
        ];
        let mid = 0.5 * duration_s;
        Self {
            textures,
            posters,
            face_textures: [
                tex::WALL_B,
                tex::WALL_B,
                tex::WALL_A,
                tex::WALL_A,
                tex::FLOOR,
                tex::CEILING,
            ],
            objects,
            agents,
            displace_window_s: (mid - 0.5, mid + 0.5),
            agent_phase: [rng.range(0.0, 1.0), rng.range(0.0, 1.0)],
        }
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
                let seats = [Vector3::new(0.62, 2.7, 0.0), Vector3::new(4.42, 2.95, 0.0)];
                let headings = [0.0, std::f64::consts::PI];
                for k in 0..2 {
                    let phase = self.agent_phase[k] * std::f64::consts::TAU;
                    let sway = 0.06 * (std::f64::consts::TAU * t_s / 3.0 + phase).sin();
                    let lean = Vector3::new(sway, 0.5 * sway, 0.0);
                    person(
                        out,
                        seats[k] + lean,
                        headings[k],
                        0.0,
                        true,
                        200 + k as u16,
                        k,
                    );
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
            Agents::None => None,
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

/// Appends a person standing (or sitting) at `pos` facing `heading`.
fn person(
    out: &mut Vec<Primitive>,
    pos: Vector3<f64>,
    heading: f64,
    stride: f64,
    sitting: bool,
    instance: u16,
    look: usize,
) {
    let forward = Vector3::new(heading.cos(), heading.sin(), 0.0);
    let side = Vector3::new(-heading.sin(), heading.cos(), 0.0);
    let cloth = if look == 0 {
        tex::CLOTH_A
    } else {
        tex::CLOTH_B
    };
    let mut push = |shape: Shape, texture: usize| {
        out.push(Primitive {
            shape,
            texture,
            anchor: pos,
            heading,
            class: class::PERSON,
            instance,
        })
    };
    let cyl = |c: Vector3<f64>, radius: f64, z0: f64, z1: f64| Shape::Cylinder {
        center: c,
        radius,
        z0,
        z1,
    };
    let hip = if sitting { 0.48 } else { 0.85 };
    if sitting {
        // Thighs forward on the seat, shins down.
        for s in [-1.0, 1.0] {
            let knee = pos + forward * 0.42 + side * (0.1 * s);
            push(
                cyl(pos + forward * 0.2 + side * (0.1 * s), 0.08, 0.42, 0.55),
                cloth,
            );
            push(cyl(knee, 0.07, 0.0, 0.5), cloth);
        }
    } else {
        for s in [-1.0, 1.0] {
            let swing = 0.16 * (stride + if s > 0.0 { 0.0 } else { std::f64::consts::PI }).sin();
            push(
                cyl(pos + forward * swing + side * (0.1 * s), 0.075, 0.0, hip),
                cloth,
            );
        }
    }
    let top = hip + 0.6;
    push(cyl(pos, 0.19, hip, top), cloth);
    for s in [-1.0, 1.0] {
        let swing = if sitting {
            0.0
        } else {
            -0.1 * (stride + if s > 0.0 { 0.0 } else { std::f64::consts::PI }).sin()
        };
        push(
            cyl(
                pos + forward * swing + side * (0.25 * s),
                0.05,
                top - 0.55,
                top - 0.05,
            ),
            tex::SKIN,
        );
    }
    push(
        Shape::Sphere {
            center: pos + Vector3::new(0.0, 0.0, top + 0.16),
            radius: 0.12,
        },
        tex::SKIN,
    );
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
        let w = World::new(Agents::None, 10.0, 1);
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
        let w = World::new(Agents::Walking, 10.0, 5);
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
