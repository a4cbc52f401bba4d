//! The people of the simulated world: bodies made of cylinders and a sphere, standing
//! (with swinging legs and arms) or sitting.

use crate::primitives::{Primitive, Shape, class, tex};
use nalgebra::Vector3;

/// Appends a person standing (or sitting) at `pos` facing `heading`.
pub(crate) fn person(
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
