//! The world's building blocks: class ids, primitive shapes and texture indices, which
//! the scene, its furniture and its people share.

use nalgebra::Vector3;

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
    pub const ASTRONAUT: u8 = 12;
    pub const CAT: u8 = 13;
    pub const COFFEE: u8 = 14;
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

    pub(crate) fn translated(&self, d: Vector3<f64>) -> Self {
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
    /// Index into the world's textures (`World::textures`).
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

/// Texture indices of the world's looks.
pub(crate) mod tex {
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
    // 14: a second procedural picture, generated but no longer hung.
    pub const PICTURE_B: usize = 15;
    pub const CHAIR: usize = 16;
    pub const PHOTO_ASTRONAUT: usize = 17;
    pub const PHOTO_CAT: usize = 18;
    pub const PHOTO_COFFEE: usize = 19;
}
