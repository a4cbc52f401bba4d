//! Resampling between frames, model inputs and the SLAM grid. Sample positions use
//! pixel centres: output pixel `x` reads the input at `(x + 0.5)·in/out − 0.5`, clamped,
//! so equal sizes copy exactly.

use crate::{DenseLayout, ModelError};

#[inline]
fn source(x: usize, scale: f32, len: usize) -> (usize, usize, f32) {
    let s = ((x as f32 + 0.5) * scale - 0.5).clamp(0.0, (len - 1) as f32);
    let i0 = s.floor() as usize;
    let i1 = (i0 + 1).min(len - 1);
    (i0, i1, s - i0 as f32)
}

/// Resizes an RGB8 frame (`width × height × 3`, row-major) bilinearly to
/// `out_width × out_height` and writes `(rgb / 255 − mean) / std` as `[3, H, W]` into `out`.
#[allow(clippy::too_many_arguments)]
pub fn resize_normalize_nchw(
    rgb: &[u8],
    width: usize,
    height: usize,
    out_width: usize,
    out_height: usize,
    mean: [f32; 3],
    std: [f32; 3],
    out: &mut [f32],
) -> Result<(), ModelError> {
    ModelError::check_len("RGB frame", width * height * 3, rgb.len())?;
    ModelError::check_len("model input", out_width * out_height * 3, out.len())?;
    if width == 0 || height == 0 {
        return Err(ModelError::Buffer {
            what: "RGB frame (empty)",
            expected: 1,
            got: 0,
        });
    }
    let (sx, sy) = (
        width as f32 / out_width as f32,
        height as f32 / out_height as f32,
    );
    let plane = out_width * out_height;
    let scale: [f32; 3] = std::array::from_fn(|c| 1.0 / (255.0 * std[c]));
    let offset: [f32; 3] = std::array::from_fn(|c| mean[c] / std[c]);
    for y in 0..out_height {
        let (y0, y1, fy) = source(y, sy, height);
        for x in 0..out_width {
            let (x0, x1, fx) = source(x, sx, width);
            for c in 0..3 {
                let at = |xx: usize, yy: usize| rgb[(yy * width + xx) * 3 + c] as f32;
                let top = at(x0, y0) + (at(x1, y0) - at(x0, y0)) * fx;
                let bottom = at(x0, y1) + (at(x1, y1) - at(x0, y1)) * fx;
                let v = top + (bottom - top) * fy;
                out[c * plane + y * out_width + x] = v * scale[c] - offset[c];
            }
        }
    }
    Ok(())
}

/// Resamples a `channels`-deep grid of `src_width × src_height` (laid out as `layout`,
/// batch 1) bilinearly to `dst_width × dst_height`, written pixel-major
/// (`channels` values per cell) into `out`.
#[allow(clippy::too_many_arguments)]
pub fn resample_channels(
    src: &[f32],
    layout: DenseLayout,
    channels: usize,
    src_width: usize,
    src_height: usize,
    dst_width: usize,
    dst_height: usize,
    out: &mut [f32],
) -> Result<(), ModelError> {
    ModelError::check_len("model output", channels * src_width * src_height, src.len())?;
    ModelError::check_len("grid buffer", channels * dst_width * dst_height, out.len())?;
    if src_width == 0 || src_height == 0 {
        return Err(ModelError::Buffer {
            what: "model output grid (empty)",
            expected: 1,
            got: 0,
        });
    }
    let plane = src_width * src_height;
    let at = |c: usize, x: usize, y: usize| match layout {
        DenseLayout::Nchw => src[c * plane + y * src_width + x],
        DenseLayout::Nhwc => src[(y * src_width + x) * channels + c],
    };
    let (sx, sy) = (
        src_width as f32 / dst_width as f32,
        src_height as f32 / dst_height as f32,
    );
    for y in 0..dst_height {
        let (y0, y1, fy) = source(y, sy, src_height);
        for x in 0..dst_width {
            let (x0, x1, fx) = source(x, sx, src_width);
            let cell = &mut out[(y * dst_width + x) * channels..][..channels];
            for (c, v) in cell.iter_mut().enumerate() {
                let top = at(c, x0, y0) + (at(c, x1, y0) - at(c, x0, y0)) * fx;
                let bottom = at(c, x0, y1) + (at(c, x1, y1) - at(c, x0, y1)) * fx;
                *v = top + (bottom - top) * fy;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn same_size_is_an_exact_normalised_copy() {
        let (w, h) = (5, 3);
        let rgb: Vec<u8> = (0..w * h * 3).map(|i| (i * 17 % 256) as u8).collect();
        let mut out = vec![0.0; w * h * 3];
        let (mean, std) = ([0.1, 0.2, 0.3], [0.5, 0.25, 2.0]);
        resize_normalize_nchw(&rgb, w, h, w, h, mean, std, &mut out).unwrap();
        for y in 0..h {
            for x in 0..w {
                for c in 0..3 {
                    let want = (rgb[(y * w + x) * 3 + c] as f32 / 255.0 - mean[c]) / std[c];
                    assert!((out[c * w * h + y * w + x] - want).abs() < 1e-5);
                }
            }
        }
    }

    #[test]
    fn downsampling_by_two_averages_pixel_pairs() {
        // A horizontal ramp: halving the width samples between pixel pairs.
        let (w, h) = (8, 2);
        let rgb: Vec<u8> = (0..w * h).flat_map(|i| [(i % w * 10) as u8; 3]).collect();
        let mut out = vec![0.0; 4 * 2 * 3];
        resize_normalize_nchw(&rgb, w, h, 4, 2, [0.0; 3], [1.0 / 255.0; 3], &mut out).unwrap();
        assert_eq!(&out[..4], &[5.0, 25.0, 45.0, 65.0]);
    }

    #[test]
    fn wrong_sizes_are_errors() {
        let mut out = vec![0.0; 12];
        assert!(resize_normalize_nchw(&[0; 5], 2, 2, 2, 2, [0.0; 3], [1.0; 3], &mut out).is_err());
        assert!(resample_channels(&[0.0; 8], DenseLayout::Nchw, 2, 2, 2, 3, 3, &mut out).is_err());
    }

    #[test]
    fn layouts_resample_to_the_same_pixel_major_grid() {
        let (c, w, h) = (3, 4, 2);
        let nchw: Vec<f32> = (0..c * w * h).map(|i| i as f32).collect();
        let mut nhwc = vec![0.0; nchw.len()];
        for ch in 0..c {
            for p in 0..w * h {
                nhwc[p * c + ch] = nchw[ch * w * h + p];
            }
        }
        let (mut a, mut b) = (vec![0.0; c * 6], vec![0.0; c * 6]);
        resample_channels(&nchw, DenseLayout::Nchw, c, w, h, 3, 2, &mut a).unwrap();
        resample_channels(&nhwc, DenseLayout::Nhwc, c, w, h, 3, 2, &mut b).unwrap();
        assert_eq!(a, b);
        // Identity when the sizes agree.
        let mut same = vec![0.0; nchw.len()];
        resample_channels(&nchw, DenseLayout::Nchw, c, w, h, w, h, &mut same).unwrap();
        assert_eq!(same, nhwc);
    }
}
