//! A ray caster for the synthetic world: one ray per pixel centre, exact depth, labels and
//! Lambertian shading under a fixed light (so brightness is view independent, as dense
//! flow assumes). Allocation-free after the first frame.

use crate::scene::{Poster, Primitive, ROOM, Shape, World};
use nalgebra::Vector3;
use rvipe_calib::{Pinhole, Se3};

/// Hits nearer than this along the optical axis are ignored (metres).
const NEAR_M: f64 = 0.01;

/// One rendered frame in caller-owned buffers, row-major, pixel centres at integer
/// coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Interleaved 8-bit RGB, `3 · width · height`.
    pub rgb: Vec<u8>,
    /// Depth along the optical axis (`z` in the camera), metres.
    pub depth_m: Vec<f32>,
    /// Class id per pixel (see [`crate::CLASSES`]).
    pub class_id: Vec<u8>,
    /// Instance id per pixel.
    pub instance_id: Vec<u16>,
    /// The surface point in its object's own frame (metres; the world frame for the
    /// room), so quantities attached to surfaces follow moving objects.
    pub surface_m: Vec<[f32; 3]>,
}

impl Image {
    /// Buffers for a `width × height` frame.
    pub fn new(width: usize, height: usize) -> Self {
        let n = width * height;
        Self {
            width,
            height,
            rgb: vec![0; 3 * n],
            depth_m: vec![0.0; n],
            class_id: vec![0; n],
            instance_id: vec![0; n],
            surface_m: vec![[0.0; 3]; n],
        }
    }

    /// The median depth (metres) of every `cell × cell` block, row-major, into `out`
    /// (`width/cell · height/cell` values): the SIMULATED oracle depth prior on the
    /// tracker's grid. `scratch` holds one block.
    pub fn grid_depth(&self, cell: usize, out: &mut Vec<f32>, scratch: &mut Vec<f32>) {
        let (gw, gh) = (self.width / cell, self.height / cell);
        out.clear();
        for gy in 0..gh {
            for gx in 0..gw {
                scratch.clear();
                for y in gy * cell..(gy + 1) * cell {
                    let row = &self.depth_m[y * self.width + gx * cell..][..cell];
                    scratch.extend_from_slice(row);
                }
                let mid = scratch.len() / 2;
                out.push(*scratch.select_nth_unstable_by(mid, f32::total_cmp).1);
            }
        }
    }
}

#[derive(Debug, Clone, Copy)]
enum Prepared {
    /// Box corners relative to the ray origin.
    Aabb { lo: Vector3<f64>, hi: Vector3<f64> },
    /// Axis offset `origin − centre` in `x, y`, `ex² + ey² − r²`, cap heights relative to
    /// the origin.
    Cylinder {
        ex: f64,
        ey: f64,
        c: f64,
        r2: f64,
        z0: f64,
        z1: f64,
    },
    /// `origin − centre` and `|e|² − r²`.
    Sphere { e: Vector3<f64>, c: f64 },
}

#[derive(Debug, Clone, Copy)]
struct Culled {
    prim: usize,
    prepared: Prepared,
    x0: i32,
    x1: i32,
    y0: i32,
    y1: i32,
}

#[derive(Debug, Clone, Copy)]
enum Surface {
    /// Room face `0..6` (`-x, +x, -y, +y, floor, ceiling`).
    Room(usize),
    /// Box face along `axis`, normal sign `positive`.
    BoxFace {
        prim: usize,
        axis: usize,
        positive: bool,
    },
    CylinderSide(usize),
    CylinderCap {
        prim: usize,
        top: bool,
    },
    Sphere(usize),
}

/// Renders [`World`] frames. Holds scratch buffers reused between frames.
#[derive(Debug, Default)]
pub struct Renderer {
    prims: Vec<Primitive>,
    culled: Vec<Culled>,
    active: Vec<usize>,
}

fn light_dir() -> Vector3<f64> {
    Vector3::new(0.3, -0.5, 0.8).normalize()
}

impl Renderer {
    /// A renderer with empty scratch space.
    pub fn new() -> Self {
        Self::default()
    }

    /// Renders `world` at time `t_s` seen by `camera` at `world_from_camera` into `out`.
    /// `out` must have been made by [`Image::new`] (its size is the image size).
    pub fn render(
        &mut self,
        world: &World,
        t_s: f64,
        camera: &Pinhole,
        world_from_camera: &Se3,
        out: &mut Image,
    ) {
        world.primitives_at(t_s, &mut self.prims);
        let origin = world_from_camera.translation;
        self.cull(camera, world_from_camera, out.width, out.height);

        let r = world_from_camera.rotation_matrix();
        let step_u: Vector3<f64> = r.column(0) / camera.fx;
        let light = light_dir();
        for v in 0..out.height {
            self.active.clear();
            for (k, c) in self.culled.iter().enumerate() {
                if c.y0 <= v as i32 && v as i32 <= c.y1 {
                    self.active.push(k);
                }
            }
            let y_cam = (v as f64 - camera.cy) / camera.fy;
            let row0: Vector3<f64> = r.column(2) + r.column(1) * y_cam - step_u * camera.cx;
            for u in 0..out.width {
                let d = row0 + step_u * u as f64;
                let (t, surface) = self.trace(&origin, &d, u as i32);
                let p = origin + d * t;
                let (rgb, normal, class, instance) = self.shade(world, &p, surface);
                let lambert = 0.55 + 0.45 * normal.dot(&light).max(0.0) as f32;
                let i = v * out.width + u;
                for (dst, c) in out.rgb[3 * i..3 * i + 3].iter_mut().zip(rgb) {
                    *dst = (c * lambert * 255.0).clamp(0.0, 255.0) as u8;
                }
                out.depth_m[i] = t as f32;
                out.class_id[i] = class;
                out.instance_id[i] = instance;
                let q = self.local_point(&p, surface);
                out.surface_m[i] = [q.x as f32, q.y as f32, q.z as f32];
            }
        }
    }

    /// Screen-space bounding rectangles of every primitive, and the per-frame constants
    /// of its intersection test.
    fn cull(&mut self, camera: &Pinhole, world_from_camera: &Se3, w: usize, h: usize) {
        let camera_from_world = world_from_camera.inverse();
        let o = world_from_camera.translation;
        self.culled.clear();
        // Sized for every primitive once, so later frames never grow them.
        self.culled.reserve(self.prims.len());
        self.active.reserve(self.prims.len());
        for (k, prim) in self.prims.iter().enumerate() {
            let (lo, hi) = prim.shape.bounds();
            let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
            let mut behind = false;
            for corner in 0..8 {
                let p = Vector3::new(
                    if corner & 1 == 0 { lo.x } else { hi.x },
                    if corner & 2 == 0 { lo.y } else { hi.y },
                    if corner & 4 == 0 { lo.z } else { hi.z },
                );
                let c = camera_from_world.transform_point(&p);
                if c.z <= NEAR_M {
                    behind = true;
                    break;
                }
                let (u, v) = (
                    camera.fx * c.x / c.z + camera.cx,
                    camera.fy * c.y / c.z + camera.cy,
                );
                x0 = x0.min(u);
                x1 = x1.max(u);
                y0 = y0.min(v);
                y1 = y1.max(v);
            }
            let (x0, x1, y0, y1) = if behind {
                (0, w as i32 - 1, 0, h as i32 - 1)
            } else {
                let clamp = |x: f64, n: usize| x.clamp(-2.0, n as f64 + 1.0) as i32;
                (
                    clamp(x0.floor() - 1.0, w),
                    clamp(x1.ceil() + 1.0, w),
                    clamp(y0.floor() - 1.0, h),
                    clamp(y1.ceil() + 1.0, h),
                )
            };
            if x1 < 0 || y1 < 0 || x0 >= w as i32 || y0 >= h as i32 {
                continue;
            }
            let prepared = match prim.shape {
                Shape::Aabb { min, max } => Prepared::Aabb {
                    lo: min - o,
                    hi: max - o,
                },
                Shape::Cylinder {
                    center,
                    radius,
                    z0,
                    z1,
                } => {
                    let (ex, ey) = (o.x - center.x, o.y - center.y);
                    Prepared::Cylinder {
                        ex,
                        ey,
                        c: ex * ex + ey * ey - radius * radius,
                        r2: radius * radius,
                        z0: z0 - o.z,
                        z1: z1 - o.z,
                    }
                }
                Shape::Sphere { center, radius } => {
                    let e = o - center;
                    Prepared::Sphere {
                        e,
                        c: e.norm_squared() - radius * radius,
                    }
                }
            };
            self.culled.push(Culled {
                prim: k,
                prepared,
                x0,
                x1,
                y0,
                y1,
            });
        }
    }

    /// The nearest hit along `origin + t·d` (`d` has unit camera-`z`, so `t` is depth).
    #[inline]
    fn trace(&self, o: &Vector3<f64>, d: &Vector3<f64>, u: i32) -> (f64, Surface) {
        // The room's interior: the exit through the nearest face.
        let mut best = f64::INFINITY;
        let mut surface = Surface::Room(4);
        for a in 0..3 {
            let (t, face) = if d[a] > 1e-12 {
                ((ROOM[a] - o[a]) / d[a], 2 * a + 1)
            } else if d[a] < -1e-12 {
                (-o[a] / d[a], 2 * a)
            } else {
                continue;
            };
            if t < best {
                best = t;
                surface = Surface::Room(face);
            }
        }
        let inv = Vector3::new(1.0 / d.x, 1.0 / d.y, 1.0 / d.z);
        for &k in &self.active {
            let c = &self.culled[k];
            if u < c.x0 || u > c.x1 {
                continue;
            }
            match c.prepared {
                Prepared::Aabb { lo, hi } => {
                    let mut tn = f64::MIN;
                    let mut tf = f64::MAX;
                    let mut axis = 0;
                    for a in 0..3 {
                        let (t1, t2) = (lo[a] * inv[a], hi[a] * inv[a]);
                        let (near, far) = if t1 < t2 { (t1, t2) } else { (t2, t1) };
                        if near > tn {
                            tn = near;
                            axis = a;
                        }
                        tf = tf.min(far);
                    }
                    if tn <= tf && tn > NEAR_M && tn < best {
                        best = tn;
                        surface = Surface::BoxFace {
                            prim: c.prim,
                            axis,
                            positive: d[axis] < 0.0,
                        };
                    }
                }
                Prepared::Cylinder {
                    ex,
                    ey,
                    c: cc,
                    r2,
                    z0,
                    z1,
                } => {
                    let a = d.x * d.x + d.y * d.y;
                    let b = d.x * ex + d.y * ey;
                    let disc = b * b - a * cc;
                    if disc >= 0.0 && a > 1e-12 {
                        let t = (-b - disc.sqrt()) / a;
                        let z = t * d.z;
                        if t > NEAR_M && t < best && z >= z0 && z <= z1 {
                            best = t;
                            surface = Surface::CylinderSide(c.prim);
                        }
                    }
                    for (zc, top) in [(z1, true), (z0, false)] {
                        if d.z.abs() < 1e-12 {
                            break;
                        }
                        let t = zc * inv.z;
                        if t > NEAR_M && t < best {
                            let (x, y) = (ex + t * d.x, ey + t * d.y);
                            if x * x + y * y <= r2 {
                                best = t;
                                surface = Surface::CylinderCap { prim: c.prim, top };
                            }
                        }
                    }
                }
                Prepared::Sphere { e, c: cc } => {
                    let a = d.norm_squared();
                    let b = d.dot(&e);
                    let disc = b * b - a * cc;
                    if disc >= 0.0 {
                        let t = (-b - disc.sqrt()) / a;
                        if t > NEAR_M && t < best {
                            best = t;
                            surface = Surface::Sphere(c.prim);
                        }
                    }
                }
            }
        }
        (best, surface)
    }

    /// World point `p` in the frame of the object it lies on.
    #[inline]
    fn local_point(&self, p: &Vector3<f64>, surface: Surface) -> Vector3<f64> {
        let prim = match surface {
            Surface::Room(_) => return *p,
            Surface::BoxFace { prim, .. }
            | Surface::CylinderSide(prim)
            | Surface::CylinderCap { prim, .. }
            | Surface::Sphere(prim) => &self.prims[prim],
        };
        let q = p - prim.anchor;
        let (s, c) = prim.heading.sin_cos();
        Vector3::new(c * q.x + s * q.y, -s * q.x + c * q.y, q.z)
    }

    /// Texture colour, normal and labels at world point `p` on `surface`.
    #[inline]
    fn shade(
        &self,
        world: &World,
        p: &Vector3<f64>,
        surface: Surface,
    ) -> ([f32; 3], Vector3<f64>, u8, u16) {
        match surface {
            Surface::Room(face) => {
                let axis = face / 2;
                let far = face % 2 == 1;
                let mut normal = Vector3::zeros();
                normal[axis] = if far { -1.0 } else { 1.0 };
                let (h, vert) = match axis {
                    0 => (p.y, p.z),
                    1 => (p.x, p.z),
                    _ => (p.x, p.y),
                };
                if axis < 2
                    && let Some(poster) = poster_at(&world.posters, axis, far, h, vert)
                {
                    let rgb = world.textures[poster.texture]
                        .sample(h - poster.h_range.0, vert - poster.z_range.0);
                    return (rgb, normal, poster.class, poster.instance);
                }
                let class = match face {
                    4 => crate::scene::class::FLOOR,
                    5 => crate::scene::class::CEILING,
                    _ => crate::scene::class::WALL,
                };
                let rgb = world.textures[world.face_textures[face]].sample(h, vert);
                (rgb, normal, class, World::FACE_INSTANCES[face])
            }
            Surface::BoxFace {
                prim,
                axis,
                positive,
            } => {
                let pr = &self.prims[prim];
                let q = p - pr.anchor;
                let mut normal = Vector3::zeros();
                normal[axis] = if positive { 1.0 } else { -1.0 };
                let (a, b) = match axis {
                    0 => (q.y, q.z),
                    1 => (q.x, q.z),
                    _ => (q.x, q.y),
                };
                (
                    world.textures[pr.texture].sample(a, b),
                    normal,
                    pr.class,
                    pr.instance,
                )
            }
            Surface::CylinderSide(prim) => {
                let pr = &self.prims[prim];
                let Shape::Cylinder { center, radius, .. } = pr.shape else {
                    return ([0.0; 3], Vector3::z(), pr.class, pr.instance);
                };
                let normal = Vector3::new(p.x - center.x, p.y - center.y, 0.0) / radius;
                let angle = normal.y.atan2(normal.x) - pr.heading;
                let rgb = world.textures[pr.texture].sample(angle * radius, p.z - pr.anchor.z);
                (rgb, normal, pr.class, pr.instance)
            }
            Surface::CylinderCap { prim, top } => {
                let pr = &self.prims[prim];
                let q = p - pr.anchor;
                let normal = if top { Vector3::z() } else { -Vector3::z() };
                (
                    world.textures[pr.texture].sample(q.x, q.y),
                    normal,
                    pr.class,
                    pr.instance,
                )
            }
            Surface::Sphere(prim) => {
                let pr = &self.prims[prim];
                let Shape::Sphere { center, radius } = pr.shape else {
                    return ([0.0; 3], Vector3::z(), pr.class, pr.instance);
                };
                let normal = (p - center) / radius;
                let angle = normal.y.atan2(normal.x) - pr.heading;
                let rgb = world.textures[pr.texture]
                    .sample(angle * radius, normal.z.clamp(-1.0, 1.0).asin() * radius);
                (rgb, normal, pr.class, pr.instance)
            }
        }
    }
}

fn poster_at(posters: &[Poster], axis: usize, far: bool, h: f64, z: f64) -> Option<&Poster> {
    posters.iter().find(|p| {
        p.wall_axis == axis
            && p.far_side == far
            && (p.h_range.0..p.h_range.1).contains(&h)
            && (p.z_range.0..p.z_range.1).contains(&z)
    })
}
