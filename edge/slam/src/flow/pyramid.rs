//! Grey image pyramids with gradients, built into reused buffers.

/// One grey level: intensity in `[0, 1]` and central-difference gradients.
#[derive(Debug, Default, PartialEq)]
pub struct GrayLevel {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Intensity, row-major.
    pub data: Vec<f32>,
    /// `∂I/∂x`.
    pub gx: Vec<f32>,
    /// `∂I/∂y`.
    pub gy: Vec<f32>,
}

/// `clone_from` copies into the level's own buffers (a derived one would allocate).
impl Clone for GrayLevel {
    fn clone(&self) -> Self {
        Self {
            width: self.width,
            height: self.height,
            data: self.data.clone(),
            gx: self.gx.clone(),
            gy: self.gy.clone(),
        }
    }

    fn clone_from(&mut self, source: &Self) {
        self.width = source.width;
        self.height = source.height;
        self.data.clone_from(&source.data);
        self.gx.clone_from(&source.gx);
        self.gy.clone_from(&source.gy);
    }
}

impl GrayLevel {
    fn resize(&mut self, width: usize, height: usize) {
        let n = width * height;
        self.width = width;
        self.height = height;
        self.data.resize(n, 0.0);
        self.gx.resize(n, 0.0);
        self.gy.resize(n, 0.0);
    }

    fn gradients(&mut self) {
        let (w, h) = (self.width, self.height);
        for y in 0..h {
            let (ym, yp) = (y.saturating_sub(1), (y + 1).min(h - 1));
            for x in 0..w {
                let (xm, xp) = (x.saturating_sub(1), (x + 1).min(w - 1));
                let i = y * w + x;
                self.gx[i] = 0.5 * (self.data[y * w + xp] - self.data[y * w + xm]);
                self.gy[i] = 0.5 * (self.data[yp * w + x] - self.data[ym * w + x]);
            }
        }
    }

    /// Bilinear sample with clamped borders; `None` outside `[0, w−1] × [0, h−1]`.
    #[inline]
    pub fn sample(&self, img: &[f32], x: f32, y: f32) -> Option<f32> {
        if !(x >= 0.0 && y >= 0.0 && x <= (self.width - 1) as f32 && y <= (self.height - 1) as f32)
        {
            return None;
        }
        let x0 = (x as usize).min(self.width.saturating_sub(2));
        let y0 = (y as usize).min(self.height.saturating_sub(2));
        let (ax, ay) = (x - x0 as f32, y - y0 as f32);
        let w = self.width;
        let i = y0 * w + x0;
        let top = img[i] + ax * (img[i + 1] - img[i]);
        let bottom = img[i + w] + ax * (img[i + w + 1] - img[i + w]);
        Some(top + ay * (bottom - top))
    }
}

impl GrayLevel {
    /// Bilinear samples of the `n × n` block whose first sample is at `(x, y)` (unit
    /// spacing, row-major into `out`): what [`Self::sample`] gives at each of those points,
    /// computed with one interpolation weight pair for the whole block. `false` (and
    /// `out` untouched) when the block is not strictly inside the image; the caller then
    /// samples point by point.
    #[inline]
    pub fn sample_block(&self, img: &[f32], x: f32, y: f32, n: usize, out: &mut [f32]) -> bool {
        let (w, h) = (self.width, self.height);
        if !(x >= 0.0 && y >= 0.0) || out.len() < n * n {
            return false;
        }
        let (x0, y0) = (x as usize, y as usize);
        if x0 + n >= w || y0 + n >= h {
            return false;
        }
        let (ax, ay) = (x - x0 as f32, y - y0 as f32);
        if ax == 0.0 && ay == 0.0 {
            // On the sample grid (a cell's own patch): a copy.
            for (r, o) in out.chunks_exact_mut(n).take(n).enumerate() {
                let i = (y0 + r) * w + x0;
                o.copy_from_slice(&img[i..i + n]);
            }
            return true;
        }
        if n == 8 {
            // The flow's patch size: rows of a known width unroll into one vector each.
            bilinear_block::<8>(img, w, (x0, y0), (ax, ay), out);
        } else {
            for (r, o) in out.chunks_exact_mut(n).take(n).enumerate() {
                let i = (y0 + r) * w + x0;
                // Shifted slices instead of indices, so the row vectorises.
                let (a0, a1) = (&img[i..i + n], &img[i + 1..i + n + 1]);
                let (b0, b1) = (&img[i + w..i + w + n], &img[i + w + 1..i + w + n + 1]);
                let rows = a0.iter().zip(a1).zip(b0.iter().zip(b1));
                for (o, ((&a0, &a1), (&b0, &b1))) in o.iter_mut().zip(rows) {
                    let top = a0 + ax * (a1 - a0);
                    let bottom = b0 + ax * (b1 - b0);
                    *o = top + ay * (bottom - top);
                }
            }
        }
        true
    }
}

/// [`GrayLevel::sample_block`]'s interpolation for `N × N` blocks (the same arithmetic,
/// so the same values); the caller has checked the block lies inside the image.
#[inline(always)]
fn bilinear_block<const N: usize>(
    img: &[f32],
    w: usize,
    (x0, y0): (usize, usize),
    (ax, ay): (f32, f32),
    out: &mut [f32],
) {
    for (r, o) in out.chunks_exact_mut(N).take(N).enumerate() {
        let i = (y0 + r) * w + x0;
        let (a, b) = (&img[i..i + N + 1], &img[i + w..i + w + N + 1]);
        for c in 0..N {
            let top = a[c] + ax * (a[c + 1] - a[c]);
            let bottom = b[c] + ax * (b[c + 1] - b[c]);
            o[c] = top + ay * (bottom - top);
        }
    }
}

/// Why an image cannot be used.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PyramidError {
    /// The pixel buffer does not match the stated size.
    #[error("image buffer of {got} bytes for {width}×{height}×{channels}")]
    BadBuffer {
        /// Width.
        width: usize,
        /// Height.
        height: usize,
        /// Channels expected.
        channels: usize,
        /// Bytes given.
        got: usize,
    },
    /// Too small for the requested levels.
    #[error("{width}×{height} is too small for {levels} pyramid levels")]
    TooSmall {
        /// Width.
        width: usize,
        /// Height.
        height: usize,
        /// Levels asked for.
        levels: usize,
    },
}

/// Intensity in `[0, 1]` of interleaved 8-bit RGB (BT.601 luma), one value per pixel,
/// as far as both buffers reach: what [`GrayPyramid::build`] puts into level 0.
pub fn rgb_to_intensity(rgb: &[u8], out: &mut [f32]) {
    for (d, p) in out.iter_mut().zip(rgb.chunks_exact(3)) {
        *d = (0.299 * p[0] as f32 + 0.587 * p[1] as f32 + 0.114 * p[2] as f32) / 255.0;
    }
}

/// A pyramid: level 0 is the full image, each next level half the size (2×2 mean).
#[derive(Debug, Default, PartialEq)]
pub struct GrayPyramid {
    /// Levels, finest first.
    pub levels: Vec<GrayLevel>,
}

/// `clone_from` copies into the pyramid's own buffers, level by level.
impl Clone for GrayPyramid {
    fn clone(&self) -> Self {
        Self {
            levels: self.levels.clone(),
        }
    }

    fn clone_from(&mut self, source: &Self) {
        self.levels.clone_from(&source.levels);
    }
}

impl GrayPyramid {
    /// An empty pyramid; buffers grow on the first build and are reused after.
    pub fn new() -> Self {
        Self::default()
    }

    /// Builds `levels` levels from interleaved 8-bit RGB (`3·w·h` bytes) or grey
    /// (`w·h` bytes).
    pub fn build(
        &mut self,
        pixels: &[u8],
        width: usize,
        height: usize,
        levels: usize,
    ) -> Result<(), PyramidError> {
        let channels = if pixels.len() == 3 * width * height {
            3
        } else if pixels.len() == width * height {
            1
        } else {
            return Err(PyramidError::BadBuffer {
                width,
                height,
                channels: 3,
                got: pixels.len(),
            });
        };
        self.prepare(width, height, levels)?;
        let base = &mut self.levels[0];
        if channels == 3 {
            rgb_to_intensity(pixels, &mut base.data);
        } else {
            for (d, &p) in base.data.iter_mut().zip(pixels) {
                *d = p as f32 / 255.0;
            }
        }
        self.finish();
        Ok(())
    }

    /// Builds `levels` levels from an intensity image in `[0, 1]` (`w·h` values, what
    /// [`GrayPyramid::build`] makes of RGB): the same pyramid as from the pixels.
    pub fn build_from_intensity(
        &mut self,
        intensity: &[f32],
        width: usize,
        height: usize,
        levels: usize,
    ) -> Result<(), PyramidError> {
        if intensity.len() != width * height {
            return Err(PyramidError::BadBuffer {
                width,
                height,
                channels: 1,
                got: intensity.len(),
            });
        }
        self.prepare(width, height, levels)?;
        self.levels[0].data.copy_from_slice(intensity);
        self.finish();
        Ok(())
    }

    fn prepare(&mut self, width: usize, height: usize, levels: usize) -> Result<(), PyramidError> {
        let levels = levels.max(1);
        if (width >> (levels - 1)) < 4 || (height >> (levels - 1)) < 4 {
            return Err(PyramidError::TooSmall {
                width,
                height,
                levels,
            });
        }
        self.levels.resize_with(levels, GrayLevel::default);
        self.levels[0].resize(width, height);
        Ok(())
    }

    /// Gradients of level 0, then the coarser levels.
    fn finish(&mut self) {
        let levels = self.levels.len();
        let base = &mut self.levels[0];
        base.gradients();
        for l in 1..levels {
            let (fine, coarse) = self.levels.split_at_mut(l);
            let fine = &fine[l - 1];
            let coarse = &mut coarse[0];
            let (w, h) = (fine.width / 2, fine.height / 2);
            coarse.resize(w, h);
            for y in 0..h {
                for x in 0..w {
                    let i = 2 * y * fine.width + 2 * x;
                    coarse.data[y * w + x] = 0.25
                        * (fine.data[i]
                            + fine.data[i + 1]
                            + fine.data[i + fine.width]
                            + fine.data[i + fine.width + 1]);
                }
            }
            coarse.gradients();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn levels_halve_and_gradients_follow_a_ramp() {
        let (w, h) = (64, 32);
        let pixels: Vec<u8> = (0..w * h).map(|i| ((i % w) * 2) as u8).collect();
        let mut p = GrayPyramid::new();
        p.build(&pixels, w, h, 3).expect("builds");
        assert_eq!((p.levels[2].width, p.levels[2].height), (16, 8));
        let l0 = &p.levels[0];
        assert!((l0.gx[5 * w + 10] - 2.0 / 255.0).abs() < 1e-6);
        assert!(l0.gy[5 * w + 10].abs() < 1e-6);
        assert!((p.levels[1].gx[3 * 32 + 10] - 4.0 / 255.0).abs() < 1e-6);
        let v = l0.sample(&l0.data, 10.5, 3.0).expect("inside");
        assert!((v - 21.0 / 255.0).abs() < 1e-6);
        assert!(l0.sample(&l0.data, -0.1, 3.0).is_none());
        assert!(p.build(&pixels[1..], w, h, 3).is_err());
        assert!(p.build(&pixels, w, h, 5).is_err());
        let mut q = GrayPyramid::new();
        q.build_from_intensity(&p.levels[0].data, w, h, 3)
            .expect("builds");
        assert_eq!(p, q);
        assert!(
            q.build_from_intensity(&p.levels[0].data[1..], w, h, 3)
                .is_err()
        );
    }

    #[test]
    fn clone_from_copies_into_the_buffers_it_has() {
        let (w, h) = (64, 32);
        let a: Vec<u8> = (0..w * h).map(|i| (i % 251) as u8).collect();
        let b: Vec<u8> = (0..w * h).map(|i| (i % 7 * 30) as u8).collect();
        let (mut src, mut dst) = (GrayPyramid::new(), GrayPyramid::new());
        src.build(&a, w, h, 3).expect("builds");
        dst.build(&b, w, h, 3).expect("builds");
        let buffers: Vec<*const f32> = dst.levels.iter().map(|l| l.gy.as_ptr()).collect();
        dst.clone_from(&src);
        assert_eq!(dst, src);
        let after: Vec<*const f32> = dst.levels.iter().map(|l| l.gy.as_ptr()).collect();
        assert_eq!(buffers, after);
        assert_eq!(src.clone(), src);
    }
}
