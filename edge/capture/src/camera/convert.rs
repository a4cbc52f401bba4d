//! Camera pixel formats to packed RGB, written straight into the caller's buffer.
//!
//! YUYV (YUV 4:2:2, `Y0 U Y1 V` per pixel pair) uses the BT.601 limited-range matrix
//! that UVC webcams send; MJPG frames are decoded by zune-jpeg (baseline and
//! progressive; MJPEG streams that carry the `AVI1` marker instead of Huffman tables get
//! the standard tables).

use zune_jpeg::JpegDecoder;
use zune_jpeg::zune_core::colorspace::ColorSpace;
use zune_jpeg::zune_core::options::DecoderOptions;

/// Why a camera buffer could not be turned into a frame.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConvertError {
    /// The buffer holds fewer bytes than its format needs.
    #[error(
        "buffer of {got} bytes, a {width}×{height} YUYV frame with stride {stride} needs {needed}"
    )]
    Short {
        /// Bytes given.
        got: usize,
        /// Bytes needed.
        needed: usize,
        /// Frame width.
        width: usize,
        /// Frame height.
        height: usize,
        /// Bytes per line.
        stride: usize,
    },
    /// The JPEG could not be decoded.
    #[error("MJPG frame not decoded: {0}")]
    Jpeg(String),
    /// The JPEG decodes to another size than the stream's.
    #[error("MJPG frame is {got_w}×{got_h}, the stream is {width}×{height}")]
    JpegSize {
        /// Decoded width.
        got_w: usize,
        /// Decoded height.
        got_h: usize,
        /// Stream width.
        width: usize,
        /// Stream height.
        height: usize,
    },
    /// The device handed over no buffer.
    #[error("the device gave no buffer")]
    NoBuffer,
    /// The destination is not `3·w·h` bytes.
    #[error("destination holds {got} bytes, a frame needs {expected}")]
    Destination {
        /// Bytes needed.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
}

fn check_dst(dst: &[u8], width: usize, height: usize) -> Result<(), ConvertError> {
    if dst.len() == 3 * width * height {
        Ok(())
    } else {
        Err(ConvertError::Destination {
            expected: 3 * width * height,
            got: dst.len(),
        })
    }
}

#[inline]
fn clamp_u8(v: i32) -> u8 {
    v.clamp(0, 255) as u8
}

/// BT.601 limited range, 8-bit fixed point (×256): one pixel from `y` and the pair's
/// chroma terms.
#[inline]
fn yuv_pixel(y: u8, rv: i32, guv: i32, bu: i32, out: &mut [u8]) {
    let c = 298 * (i32::from(y) - 16) + 128;
    out[0] = clamp_u8((c + rv) >> 8);
    out[1] = clamp_u8((c - guv) >> 8);
    out[2] = clamp_u8((c + bu) >> 8);
}

/// YUYV with `stride` bytes per line (at least `2·width`; `width` even) into RGB.
pub fn yuyv_to_rgb(
    src: &[u8],
    width: usize,
    height: usize,
    stride: usize,
    dst: &mut [u8],
) -> Result<(), ConvertError> {
    check_dst(dst, width, height)?;
    let line = 2 * width;
    let needed = if height == 0 {
        0
    } else {
        stride * (height - 1) + line
    };
    if stride < line || src.len() < needed {
        return Err(ConvertError::Short {
            got: src.len(),
            needed: needed.max(line * height),
            width,
            height,
            stride,
        });
    }
    for (row, out) in dst.chunks_exact_mut(3 * width).enumerate() {
        let line = &src[row * stride..row * stride + line];
        for (pair, rgb) in line.chunks_exact(4).zip(out.chunks_exact_mut(6)) {
            let u = i32::from(pair[1]) - 128;
            let v = i32::from(pair[3]) - 128;
            let (rv, guv, bu) = (409 * v, 100 * u + 208 * v, 516 * u);
            let (a, b) = rgb.split_at_mut(3);
            yuv_pixel(pair[0], rv, guv, bu, a);
            yuv_pixel(pair[2], rv, guv, bu, b);
        }
    }
    Ok(())
}

/// RGB into YUYV (BT.601 limited range, chroma averaged over each pixel pair): what a
/// camera would send for `rgb`; the fake camera and the tests use it.
pub fn rgb_to_yuyv(rgb: &[u8], width: usize, height: usize) -> Vec<u8> {
    let mut out = Vec::with_capacity(2 * width * height);
    let luma = |p: &[u8]| {
        let (r, g, b) = (i32::from(p[0]), i32::from(p[1]), i32::from(p[2]));
        clamp_u8(((66 * r + 129 * g + 25 * b + 128) >> 8) + 16)
    };
    for row in rgb.chunks_exact(3 * width).take(height) {
        for px in row.chunks_exact(6) {
            let (p, q) = px.split_at(3);
            let r = i32::from(p[0]) + i32::from(q[0]);
            let g = i32::from(p[1]) + i32::from(q[1]);
            let b = i32::from(p[2]) + i32::from(q[2]);
            let u = clamp_u8(((-38 * r - 74 * g + 112 * b + 256) >> 9) + 128);
            let v = clamp_u8(((112 * r - 94 * g - 18 * b + 256) >> 9) + 128);
            out.extend_from_slice(&[luma(p), u, luma(q), v]);
        }
    }
    out
}

/// One MJPG frame of the stream's `width × height` into RGB.
pub fn mjpg_to_rgb(
    src: &[u8],
    width: usize,
    height: usize,
    dst: &mut [u8],
) -> Result<(), ConvertError> {
    check_dst(dst, width, height)?;
    let options = DecoderOptions::default()
        .jpeg_set_out_colorspace(ColorSpace::RGB)
        .set_max_width(8192)
        .set_max_height(8192);
    let mut decoder = JpegDecoder::new_with_options(src, options);
    decoder
        .decode_headers()
        .map_err(|e| ConvertError::Jpeg(format!("{e:?}")))?;
    let (got_w, got_h) = decoder
        .dimensions()
        .ok_or_else(|| ConvertError::Jpeg("no frame header".into()))?;
    if (got_w, got_h) != (width, height) {
        return Err(ConvertError::JpegSize {
            got_w,
            got_h,
            width,
            height,
        });
    }
    decoder
        .decode_into(dst)
        .map_err(|e| ConvertError::Jpeg(format!("{e:?}")))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yuyv_round_trip_is_close() {
        let (w, h) = (8, 4);
        // Pairs of equal pixels so the chroma average loses nothing.
        let rgb: Vec<u8> = (0..w * h)
            .flat_map(|i| {
                let k = i / 2;
                [
                    (k * 17 % 255) as u8,
                    (255 - k * 29 % 255) as u8,
                    (k * 53 % 255) as u8,
                ]
            })
            .collect();
        let yuyv = rgb_to_yuyv(&rgb, w, h);
        assert_eq!(yuyv.len(), 2 * w * h);
        let mut back = vec![0u8; 3 * w * h];
        yuyv_to_rgb(&yuyv, w, h, 2 * w, &mut back).unwrap();
        let worst = rgb
            .iter()
            .zip(&back)
            .map(|(a, b)| (i32::from(*a) - i32::from(*b)).abs())
            .max()
            .unwrap();
        assert!(worst <= 4, "worst channel error {worst}");
    }

    #[test]
    fn yuyv_reads_padded_lines_and_refuses_short_buffers() {
        let (w, h) = (4, 2);
        let rgb = vec![200u8; 3 * w * h];
        let tight = rgb_to_yuyv(&rgb, w, h);
        let stride = 2 * w + 6;
        let mut padded = vec![0xEEu8; stride * h];
        for row in 0..h {
            padded[row * stride..row * stride + 2 * w]
                .copy_from_slice(&tight[row * 2 * w..(row + 1) * 2 * w]);
        }
        let (mut a, mut b) = (vec![0u8; 3 * w * h], vec![0u8; 3 * w * h]);
        yuyv_to_rgb(&tight, w, h, 2 * w, &mut a).unwrap();
        yuyv_to_rgb(&padded, w, h, stride, &mut b).unwrap();
        assert_eq!(a, b);
        assert!(matches!(
            yuyv_to_rgb(&tight[..tight.len() - 1], w, h, 2 * w, &mut a),
            Err(ConvertError::Short { .. })
        ));
        assert!(matches!(
            yuyv_to_rgb(&tight, w, h, 2 * w, &mut a[..5]),
            Err(ConvertError::Destination { .. })
        ));
    }

    #[test]
    fn garbage_is_not_a_jpeg() {
        let mut dst = vec![0u8; 3 * 16 * 16];
        assert!(matches!(
            mjpg_to_rgb(&[0xFF, 0xD8, 1, 2, 3], 16, 16, &mut dst),
            Err(ConvertError::Jpeg(_))
        ));
        assert!(mjpg_to_rgb(&[], 16, 16, &mut dst).is_err());
    }
}
