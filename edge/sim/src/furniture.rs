//! The furniture of the simulated room: table, monitor, two chairs (one of which is
//! moved halfway through), sofa, bookshelf, cabinet and plant, as groups of primitives.

use crate::primitives::{Shape, class, tex};
use nalgebra::Vector3;

#[derive(Debug, Clone)]
pub(crate) struct Part {
    pub(crate) shape: Shape,
    pub(crate) texture: usize,
    pub(crate) class: u8,
}

/// A furniture object made of parts that move together.
#[derive(Debug, Clone)]
pub(crate) struct Object {
    pub(crate) parts: Vec<Part>,
    pub(crate) instance: u16,
    /// Moved to `position + displacement` around the sequence midpoint.
    pub(crate) displacement: Option<Vector3<f64>>,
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

/// Every furniture object; instance ids from 10 (the moved chair is 12).
pub(crate) fn furniture() -> Vec<Object> {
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
    objects
}
