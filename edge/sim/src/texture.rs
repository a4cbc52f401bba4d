//! Procedural, tileable surface textures with detail at every scale a dense flow
//! operator looks at (from a few pixels to a few hundred).

use crate::rng::Rng;

/// Side of every texture tile, texels (a power of two so wrapping is a mask).
pub const TEXTURE_SIZE: usize = 256;
/// Texels per metre of surface (1 cm texels: a 2.56 m tile).
pub const TEXELS_PER_M: f64 = 100.0;
const MASK: i64 = TEXTURE_SIZE as i64 - 1;

/// The look of a surface.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Pattern {
    /// Mottled plaster.
    Plaster,
    /// Wallpaper with vertical stripes.
    Wallpaper,
    /// Floor boards running along the tile's `u`.
    Planks,
    /// Woven fabric.
    Fabric,
    /// Wood grain.
    Wood,
    /// Rows of book spines.
    Books,
    /// Colourful blobs, a picture on a wall.
    Picture,
    /// Leaves.
    Foliage,
    /// Skin.
    Skin,
    /// Clothing with a coarse print.
    Cloth,
    /// A dark, lightly speckled surface (screens, metal).
    Dark,
}

/// A tileable RGB texture, `TEXTURE_SIZE²` texels, row-major.
#[derive(Debug, Clone)]
pub struct Texture {
    rgb: Vec<[f32; 3]>,
    /// Texels per metre along `u` and `v`.
    texels_per_m: [f64; 2],
}

/// Periodic value noise over the tile with lattice spacing `spacing` texels, in [-1, 1].
fn value_noise(rng: &mut Rng, spacing: usize, out: &mut [f32], weight: f32) {
    let cells = (TEXTURE_SIZE / spacing).max(1);
    let lattice: Vec<f32> = (0..cells * cells)
        .map(|_| rng.uniform() as f32 * 2.0 - 1.0)
        .collect();
    let at = |x: usize, y: usize| lattice[(y % cells) * cells + (x % cells)];
    for y in 0..TEXTURE_SIZE {
        let fy = y as f32 / spacing as f32;
        let (y0, ty) = (fy.floor() as usize, fy.fract());
        let sy = ty * ty * (3.0 - 2.0 * ty);
        for x in 0..TEXTURE_SIZE {
            let fx = x as f32 / spacing as f32;
            let (x0, tx) = (fx.floor() as usize, fx.fract());
            let sx = tx * tx * (3.0 - 2.0 * tx);
            let top = at(x0, y0) * (1.0 - sx) + at(x0 + 1, y0) * sx;
            let bottom = at(x0, y0 + 1) * (1.0 - sx) + at(x0 + 1, y0 + 1) * sx;
            out[y * TEXTURE_SIZE + x] += weight * (top * (1.0 - sy) + bottom * sy);
        }
    }
}

/// Fractal noise with roughly equal energy from 2-texel to 64-texel wavelengths.
fn fractal(rng: &mut Rng) -> Vec<f32> {
    let mut n = vec![0.0; TEXTURE_SIZE * TEXTURE_SIZE];
    for (spacing, weight) in [
        (64, 0.45),
        (32, 0.4),
        (16, 0.35),
        (8, 0.35),
        (4, 0.3),
        (2, 0.25),
    ] {
        value_noise(rng, spacing, &mut n, weight);
    }
    n
}

fn mix(a: [f32; 3], b: [f32; 3], t: f32) -> [f32; 3] {
    let t = t.clamp(0.0, 1.0);
    [
        a[0] + (b[0] - a[0]) * t,
        a[1] + (b[1] - a[1]) * t,
        a[2] + (b[2] - a[2]) * t,
    ]
}

fn scale(c: [f32; 3], s: f32) -> [f32; 3] {
    [c[0] * s, c[1] * s, c[2] * s]
}

/// A random saturated colour from the generator.
fn palette(rng: &mut Rng) -> [f32; 3] {
    let h = rng.uniform() as f32 * 6.0;
    let x = 1.0 - (h % 2.0 - 1.0).abs();
    let c = match h as u32 {
        0 => [1.0, x, 0.0],
        1 => [x, 1.0, 0.0],
        2 => [0.0, 1.0, x],
        3 => [0.0, x, 1.0],
        4 => [x, 0.0, 1.0],
        _ => [1.0, 0.0, x],
    };
    mix([0.5, 0.5, 0.5], c, 0.75)
}

impl Texture {
    /// Generates a texture of `pattern` with base colour `base` (linear 0–1).
    pub fn generate(pattern: Pattern, base: [f32; 3], rng: &mut Rng) -> Self {
        let n = fractal(rng);
        let n2 = fractal(rng);
        let mut rgb = vec![[0.0; 3]; TEXTURE_SIZE * TEXTURE_SIZE];
        // Per-band colours for the striped patterns.
        let bands: Vec<([f32; 3], f32)> = (0..64)
            .map(|_| (palette(rng), rng.range(0.75, 1.2) as f32))
            .collect();
        for y in 0..TEXTURE_SIZE {
            for x in 0..TEXTURE_SIZE {
                let i = y * TEXTURE_SIZE + x;
                let (a, b) = (n[i], n2[i]);
                let c = match pattern {
                    Pattern::Plaster => scale(base, 1.0 + 0.35 * a),
                    Pattern::Wallpaper => {
                        let stripe = ((x / 16) % 2) as f32;
                        scale(mix(base, scale(base, 0.7), stripe * 0.8), 1.0 + 0.3 * a)
                    }
                    Pattern::Planks => {
                        let board = y / 20;
                        let (_, tone) = bands[board % bands.len()];
                        let seam = if y % 20 == 0 { 0.55 } else { 1.0 };
                        let grain = 0.25 * (x as f32 * 0.35 + 6.0 * b).sin();
                        scale(base, tone * seam * (1.0 + 0.25 * a + grain))
                    }
                    Pattern::Fabric => {
                        let weave = if (x + y) % 4 < 2 { 1.08 } else { 0.92 };
                        scale(base, weave * (1.0 + 0.4 * a))
                    }
                    Pattern::Wood => {
                        let grain = 0.3 * ((y as f32 + 20.0 * a) * 0.25).sin();
                        scale(base, 1.0 + grain + 0.2 * b)
                    }
                    Pattern::Books => {
                        let shelf = y / 32;
                        let spine = (x + shelf * 7) / 5;
                        let (c, tone) = bands[(spine + shelf * 11) % bands.len()];
                        let gap = if y % 32 < 3 { 0.35 } else { 1.0 };
                        scale(c, tone * gap * (1.0 + 0.2 * a))
                    }
                    Pattern::Picture => {
                        let k = ((a + 1.0) * 3.0) as usize;
                        let (c, _) = bands[k.min(bands.len() - 1)];
                        scale(mix(c, base, 0.5 + 0.5 * b), 1.0 + 0.3 * b)
                    }
                    Pattern::Foliage => {
                        let leaf = (0.5 + 0.5 * (6.0 * a).sin()) * 0.6;
                        scale(mix(base, [0.6, 0.8, 0.3], leaf), 1.0 + 0.35 * b)
                    }
                    Pattern::Skin => scale(base, 1.0 + 0.15 * a),
                    Pattern::Cloth => {
                        let check = (((x / 12) + (y / 12)) % 2) as f32;
                        scale(mix(base, scale(base, 0.6), check), 1.0 + 0.35 * a)
                    }
                    Pattern::Dark => scale(base, 1.0 + 0.5 * a),
                };
                rgb[i] = c;
            }
        }
        Self {
            rgb,
            texels_per_m: [TEXELS_PER_M; 2],
        }
    }

    /// A bare painted surface of colour `base`: two octaves of smooth noise with
    /// wavelengths of 64–128 texels (0.6–1.3 m), ±4 % brightness at most.
    pub fn bare(base: [f32; 3], rng: &mut Rng) -> Self {
        let mut n = vec![0.0; TEXTURE_SIZE * TEXTURE_SIZE];
        value_noise(rng, 128, &mut n, 0.025);
        value_noise(rng, 64, &mut n, 0.015);
        Self {
            rgb: n.iter().map(|a| scale(base, 1.0 + a)).collect(),
            texels_per_m: [TEXELS_PER_M; 2],
        }
    }

    /// A photo (RGB8, row-major, top row first) stretched over a `width_m × height_m`
    /// rectangle whose `v` runs upwards (posters: `v` is height above the bottom edge);
    /// `mirror` flips it left–right (for walls whose `u` runs right to left as seen from
    /// the room). The photo is resampled to the tile; outside the rectangle it wraps.
    pub fn from_photo(
        rgb8: &[u8],
        width: usize,
        height: usize,
        [width_m, height_m]: [f64; 2],
        mirror: bool,
    ) -> Self {
        let n = TEXTURE_SIZE;
        let mut rgb = vec![[0.0f32; 3]; n * n];
        if width > 0 && height > 0 && rgb8.len() == width * height * 3 {
            for (i, texel) in rgb.iter_mut().enumerate() {
                let (tx, ty) = (if mirror { n - 1 - i % n } else { i % n }, i / n);
                // Texel rows run upwards, photo rows downwards.
                let sx = ((tx as f64 + 0.5) * width as f64 / n as f64 - 0.5)
                    .clamp(0.0, (width - 1) as f64);
                let sy = ((n - 1 - ty) as f64 + 0.5) * height as f64 / n as f64 - 0.5;
                let sy = sy.clamp(0.0, (height - 1) as f64);
                let (x0, y0) = (sx.floor() as usize, sy.floor() as usize);
                let (x1, y1) = ((x0 + 1).min(width - 1), (y0 + 1).min(height - 1));
                let (fx, fy) = ((sx - x0 as f64) as f32, (sy - y0 as f64) as f32);
                for (c, out) in texel.iter_mut().enumerate() {
                    let at = |x: usize, y: usize| rgb8[(y * width + x) * 3 + c] as f32 / 255.0;
                    let top = at(x0, y0) + (at(x1, y0) - at(x0, y0)) * fx;
                    let bottom = at(x0, y1) + (at(x1, y1) - at(x0, y1)) * fx;
                    *out = top + (bottom - top) * fy;
                }
            }
        }
        Self {
            rgb,
            texels_per_m: [n as f64 / width_m.max(1e-6), n as f64 / height_m.max(1e-6)],
        }
    }

    /// Bilinear, wrapping lookup at surface coordinates in metres; returns linear RGB.
    #[inline]
    pub fn sample(&self, u_m: f64, v_m: f64) -> [f32; 3] {
        let fx = u_m * self.texels_per_m[0];
        let fy = v_m * self.texels_per_m[1];
        let (x0, y0) = (fx.floor(), fy.floor());
        let (tx, ty) = ((fx - x0) as f32, (fy - y0) as f32);
        let (x0, y0) = (x0 as i64, y0 as i64);
        let (xa, xb) = ((x0 & MASK) as usize, ((x0 + 1) & MASK) as usize);
        let (ya, yb) = (
            (y0 & MASK) as usize * TEXTURE_SIZE,
            ((y0 + 1) & MASK) as usize * TEXTURE_SIZE,
        );
        let (p00, p10, p01, p11) = (
            self.rgb[ya + xa],
            self.rgb[ya + xb],
            self.rgb[yb + xa],
            self.rgb[yb + xb],
        );
        let mut out = [0.0; 3];
        for c in 0..3 {
            let top = p00[c] + (p10[c] - p00[c]) * tx;
            let bottom = p01[c] + (p11[c] - p01[c]) * tx;
            out[c] = top + (bottom - top) * ty;
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn textures_have_detail_at_flow_scales() {
        let mut rng = Rng::new(3);
        let t = Texture::generate(Pattern::Plaster, [0.7, 0.7, 0.65], &mut rng);
        // Contrast within every 8×8-texel patch (8 cm): a flow patch always sees texture.
        let mut weakest = f32::INFINITY;
        for py in (0..TEXTURE_SIZE).step_by(8) {
            for px in (0..TEXTURE_SIZE).step_by(8) {
                let vals: Vec<f32> = (0..64)
                    .map(|k| t.rgb[(py + k / 8) * TEXTURE_SIZE + px + k % 8][1])
                    .collect();
                let mean = vals.iter().sum::<f32>() / 64.0;
                let sd = (vals.iter().map(|v| (v - mean).powi(2)).sum::<f32>() / 64.0).sqrt();
                weakest = weakest.min(sd / mean.max(1e-3));
            }
        }
        assert!(weakest > 0.01, "weakest patch contrast {weakest}");
    }

    #[test]
    fn a_bare_surface_has_almost_no_contrast() {
        let base = [0.8, 0.78, 0.74];
        let t = Texture::bare(base, &mut Rng::new(5));
        let g: Vec<f32> = t.rgb.iter().map(|c| c[1] / base[1]).collect();
        let (lo, hi) = g
            .iter()
            .fold((f32::MAX, f32::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
        assert!(lo > 0.96 && hi < 1.04 && hi - lo > 0.01, "{lo} {hi}");
        // Across any 8 texels (8 cm) the brightness changes by under 0.8 %.
        let step = (0..TEXTURE_SIZE * (TEXTURE_SIZE - 8))
            .map(|i| (g[i + 8 * TEXTURE_SIZE] - g[i]).abs())
            .fold(0.0f32, f32::max);
        assert!(step < 0.008, "{step}");
    }

    #[test]
    fn sampling_wraps_and_interpolates() {
        let mut rng = Rng::new(4);
        let t = Texture::generate(Pattern::Wood, [0.6, 0.4, 0.2], &mut rng);
        let period = TEXTURE_SIZE as f64 / TEXELS_PER_M;
        let a = t.sample(0.123, 0.456);
        let b = t.sample(0.123 + period, 0.456 - 3.0 * period);
        assert!((a[0] - b[0]).abs() < 1e-4);
        let mid = t.sample(0.005, 0.0);
        let expect = 0.5 * (t.rgb[0][0] + t.rgb[1][0]);
        assert!((mid[0] - expect).abs() < 1e-4);
    }
}
