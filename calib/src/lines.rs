//! Straight line segments of a grey image, found the way LSD finds them: pixels whose
//! gradient is strong enough grow, strongest first, into regions of one gradient
//! direction; a region long, thin and dense enough is a segment along its main axis.
//! Unlike LSD there is no a-contrario test: length and density thresholds stand in.

use std::collections::VecDeque;

/// What [`SegmentDetector::detect`] looks at: an image's gradients, row-major.
#[derive(Debug, Clone, Copy)]
pub struct Gradients<'a> {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// `∂I/∂x` per pixel, intensity units (the image in `[0, 1]`) per pixel.
    pub gx: &'a [f32],
    /// `∂I/∂y` per pixel.
    pub gy: &'a [f32],
}

/// A straight segment between two points, pixels of the image it was found in.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// One end, `[x, y]`.
    pub a: [f64; 2],
    /// The other end.
    pub b: [f64; 2],
}

impl Segment {
    /// Its length, pixels.
    pub fn length(&self) -> f64 {
        (self.b[0] - self.a[0]).hypot(self.b[1] - self.a[1])
    }

    /// The segment with both ends mapped by `x ↦ scale · x + offset` (per coordinate):
    /// from a pyramid level's pixels to the full image's.
    pub fn scaled(&self, scale: f64, offset: f64) -> Self {
        let map = |p: [f64; 2]| p.map(|c| scale * c + offset);
        Self {
            a: map(self.a),
            b: map(self.b),
        }
    }
}

/// The detector's thresholds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentConfig {
    /// Smallest gradient magnitude a pixel needs to take part, intensity units per
    /// pixel (LSD's 5.2 grey levels of 255: 0.02).
    pub min_gradient: f32,
    /// Largest difference between a pixel's gradient direction and its region's, radians
    /// (LSD's 22.5°).
    pub angle_tolerance: f32,
    /// Shortest segment kept, pixels.
    pub min_length: f64,
    /// Smallest share of the segment's rectangle its region fills (LSD's 0.7).
    pub min_density: f64,
    /// Widest segment kept as a share of its length (a thin rectangle).
    pub max_width_share: f64,
}

impl Default for SegmentConfig {
    fn default() -> Self {
        Self {
            min_gradient: 0.02,
            angle_tolerance: 22.5_f32.to_radians(),
            min_length: 12.0,
            min_density: 0.7,
            max_width_share: 0.2,
        }
    }
}

/// Finds segments, reusing its buffers from one image to the next.
#[derive(Debug, Default)]
pub struct SegmentDetector {
    config: SegmentConfig,
    angle: Vec<f32>,
    magnitude: Vec<f32>,
    used: Vec<bool>,
    order: Vec<u32>,
    region: Vec<u32>,
    queue: VecDeque<u32>,
}

/// Gradient magnitudes are sorted into this many bins, strongest first (LSD's
/// pseudo-ordering).
const ORDER_BINS: usize = 1024;

impl SegmentDetector {
    /// A detector with `config`'s thresholds.
    pub fn new(config: SegmentConfig) -> Self {
        Self {
            config,
            ..Self::default()
        }
    }

    /// The segments of the image whose gradients `g` holds, into `out` (cleared first).
    /// Images whose gradient buffers do not match `width × height` give none.
    pub fn detect(&mut self, g: Gradients<'_>, out: &mut Vec<Segment>) {
        out.clear();
        let n = g.width * g.height;
        if g.gx.len() != n || g.gy.len() != n || g.width < 3 || g.height < 3 {
            return;
        }
        self.prepare(g);
        let order = std::mem::take(&mut self.order);
        for &seed in &order {
            if !self.used[seed as usize]
                && let Some(s) = self.grow(seed, g.width, g.height)
            {
                out.push(s);
            }
        }
        self.order = order;
    }

    /// Gradient directions and magnitudes, the border and weak pixels marked used, and
    /// the strong ones in pseudo-order.
    fn prepare(&mut self, g: Gradients<'_>) {
        let n = g.width * g.height;
        self.angle.resize(n, 0.0);
        self.magnitude.resize(n, 0.0);
        self.used.clear();
        self.used.resize(n, true);
        let mut strongest = 0.0_f32;
        for i in 0..n {
            let m = g.gx[i].hypot(g.gy[i]);
            self.magnitude[i] = m;
            self.angle[i] = g.gy[i].atan2(g.gx[i]);
            strongest = strongest.max(m);
        }
        let mut bins = vec![Vec::new(); ORDER_BINS];
        for y in 1..g.height - 1 {
            for x in 1..g.width - 1 {
                let i = y * g.width + x;
                let m = self.magnitude[i];
                if m >= self.config.min_gradient {
                    self.used[i] = false;
                    let b = ((m / strongest) * (ORDER_BINS - 1) as f32) as usize;
                    bins[(ORDER_BINS - 1) - b.min(ORDER_BINS - 1)].push(i as u32);
                }
            }
        }
        self.order.clear();
        self.order.extend(bins.into_iter().flatten());
    }

    /// Grows the region from `seed` and returns its segment if it makes one.
    fn grow(&mut self, seed: u32, width: usize, height: usize) -> Option<Segment> {
        let tolerance = self.config.angle_tolerance;
        self.region.clear();
        self.queue.clear();
        self.used[seed as usize] = true;
        self.queue.push_back(seed);
        let theta = self.angle[seed as usize];
        let (mut sx, mut sy) = (theta.cos(), theta.sin());
        let mut direction = theta;
        while let Some(p) = self.queue.pop_front() {
            self.region.push(p);
            let (x, y) = ((p as usize) % width, (p as usize) / width);
            for (dx, dy) in NEIGHBOURS {
                let (nx, ny) = (x as isize + dx, y as isize + dy);
                if nx < 0 || ny < 0 || nx >= width as isize || ny >= height as isize {
                    continue;
                }
                let q = ny as usize * width + nx as usize;
                if self.used[q] || angle_between(self.angle[q], direction) > tolerance {
                    continue;
                }
                self.used[q] = true;
                sx += self.angle[q].cos();
                sy += self.angle[q].sin();
                direction = sy.atan2(sx);
                self.queue.push_back(q as u32);
            }
        }
        self.fit(width, direction)
    }

    /// The region's segment: its magnitude-weighted main axis, kept where it is long,
    /// thin and dense enough and lies across the region's gradient direction.
    fn fit(&self, width: usize, gradient_direction: f32) -> Option<Segment> {
        let c = &self.config;
        if (self.region.len() as f64) < c.min_length {
            return None;
        }
        let point = |p: u32| ((p as usize % width) as f64, (p as usize / width) as f64);
        let (mut w, mut mx, mut my) = (0.0, 0.0, 0.0);
        for &p in &self.region {
            let m = f64::from(self.magnitude[p as usize]);
            let (x, y) = point(p);
            w += m;
            mx += m * x;
            my += m * y;
        }
        let (mx, my) = (mx / w, my / w);
        let (mut sxx, mut sxy, mut syy) = (0.0, 0.0, 0.0);
        for &p in &self.region {
            let m = f64::from(self.magnitude[p as usize]);
            let (x, y) = point(p);
            sxx += m * (x - mx) * (x - mx);
            sxy += m * (x - mx) * (y - my);
            syy += m * (y - my) * (y - my);
        }
        // The main axis: the covariance's larger eigenvector.
        let axis = 0.5 * (2.0 * sxy).atan2(sxx - syy);
        let (ux, uy) = (axis.cos(), axis.sin());
        let across = f64::from(gradient_direction) - axis;
        if across.sin().abs() < f64::from(c.angle_tolerance.cos()) {
            return None;
        }
        let (mut lo, mut hi) = (f64::MAX, f64::MIN);
        for &p in &self.region {
            let (x, y) = point(p);
            let along = (x - mx) * ux + (y - my) * uy;
            lo = lo.min(along);
            hi = hi.max(along);
        }
        // Across the axis, the width of a uniform band with the region's spread there
        // (`√12 σ`), so that a few stray pixels do not widen it.
        let minor = (0.5 * (sxx + syy) - (0.25 * (sxx - syy).powi(2) + sxy * sxy).sqrt()) / w;
        let length = hi - lo + 1.0;
        let thickness = (12.0 * minor.max(0.0)).sqrt().max(1.0);
        let dense = self.region.len() as f64 >= c.min_density * length * thickness;
        if length < c.min_length || thickness > c.max_width_share * length || !dense {
            return None;
        }
        Some(Segment {
            a: [mx + lo * ux, my + lo * uy],
            b: [mx + hi * ux, my + hi * uy],
        })
    }
}

const NEIGHBOURS: [(isize, isize); 8] = [
    (-1, -1),
    (0, -1),
    (1, -1),
    (-1, 0),
    (1, 0),
    (-1, 1),
    (0, 1),
    (1, 1),
];

/// The absolute difference of two angles, radians in `[0, π]`.
fn angle_between(a: f32, b: f32) -> f32 {
    let d = (a - b).rem_euclid(std::f32::consts::TAU);
    d.min(std::f32::consts::TAU - d)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central-difference gradients of `image` (`w × h`).
    fn gradients(image: &[f32], w: usize, h: usize) -> (Vec<f32>, Vec<f32>) {
        let (mut gx, mut gy) = (vec![0.0; w * h], vec![0.0; w * h]);
        for y in 1..h - 1 {
            for x in 1..w - 1 {
                let i = y * w + x;
                gx[i] = 0.5 * (image[i + 1] - image[i - 1]);
                gy[i] = 0.5 * (image[i + w] - image[i - w]);
            }
        }
        (gx, gy)
    }

    #[test]
    fn a_tilted_edge_gives_one_segment_along_it() {
        let (w, h) = (120, 90);
        // Bright below the line y = 20 + 0.5 x, smoothed over a pixel.
        let image: Vec<f32> = (0..w * h)
            .map(|i| {
                let (x, y) = ((i % w) as f32, (i / w) as f32);
                let d = (y - 20.0 - 0.5 * x) / 1.25_f32.sqrt();
                0.2 + 0.6 / (1.0 + (-2.0 * d).exp())
            })
            .collect();
        let (gx, gy) = gradients(&image, w, h);
        let mut detector = SegmentDetector::new(SegmentConfig::default());
        let mut out = Vec::new();
        detector.detect(
            Gradients {
                width: w,
                height: h,
                gx: &gx,
                gy: &gy,
            },
            &mut out,
        );
        let long: Vec<_> = out.iter().filter(|s| s.length() > 60.0).collect();
        assert_eq!(long.len(), 1, "{out:?}");
        let s = long[0];
        let slope = (s.b[1] - s.a[1]) / (s.b[0] - s.a[0]);
        assert!((slope - 0.5).abs() < 0.02, "slope {slope}");
        let mid = [(s.a[0] + s.b[0]) / 2.0, (s.a[1] + s.b[1]) / 2.0];
        let off = (mid[1] - 20.0 - 0.5 * mid[0]).abs() / 1.25_f64.sqrt();
        assert!(off < 1.0, "{off} px off the edge");
    }

    #[test]
    fn noise_and_bad_buffers_give_no_long_segments() {
        let (w, h) = (80, 60);
        let mut state = 12345_u32;
        let image: Vec<f32> = (0..w * h)
            .map(|_| {
                state = state.wrapping_mul(1_664_525).wrapping_add(1_013_904_223);
                (state >> 8) as f32 / (1 << 24) as f32
            })
            .collect();
        let (gx, gy) = gradients(&image, w, h);
        let mut detector = SegmentDetector::new(SegmentConfig::default());
        let mut out = Vec::new();
        let g = Gradients {
            width: w,
            height: h,
            gx: &gx,
            gy: &gy,
        };
        detector.detect(g, &mut out);
        assert!(out.iter().all(|s| s.length() < 20.0), "{out:?}");
        detector.detect(Gradients { gx: &gx[1..], ..g }, &mut out);
        assert!(out.is_empty());
    }
}
