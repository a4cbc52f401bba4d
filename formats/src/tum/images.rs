//! The layout's PNG images: colour, 16-bit depth and 8-bit labels, read with the
//! header checked before anything is allocated, and written.

use crate::error::{FileError, img_err, io_err};
use std::fs;
use std::io::BufWriter;
use std::path::Path;

/// Depth PNG value per metre (TUM convention).
pub const DEPTH_FACTOR: f64 = 5000.0;

/// A decoded image: size and samples (interleaved channels).
#[derive(Debug, Clone, PartialEq)]
pub struct Decoded<T> {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// Samples, row-major.
    pub data: Vec<T>,
}

/// The largest image side read, pixels: the header is checked before anything is
/// allocated (16384² RGBA16 is 2 GiB).
pub const MAX_IMAGE_SIDE: usize = 16384;

fn decode(path: &Path) -> Result<(png::OutputInfo, Vec<u8>), FileError> {
    let file = fs::File::open(path).map_err(io_err(path))?;
    let decoder = png::Decoder::new(std::io::BufReader::new(file));
    let mut reader = decoder.read_info().map_err(|e| img_err(path, e))?;
    let (w, h) = (reader.info().width as usize, reader.info().height as usize);
    if w > MAX_IMAGE_SIDE || h > MAX_IMAGE_SIDE {
        return Err(img_err(
            path,
            format!("{w}×{h} is larger than {MAX_IMAGE_SIDE} pixels a side"),
        ));
    }
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| img_err(path, "image too large"))?;
    let mut buf = vec![0; size];
    let info = reader.next_frame(&mut buf).map_err(|e| img_err(path, e))?;
    buf.truncate(info.buffer_size());
    Ok((info, buf))
}

/// Reads a colour PNG as 8-bit RGB (grey and RGBA are converted).
pub fn read_rgb(path: &Path) -> Result<Decoded<u8>, FileError> {
    let (info, buf) = decode(path)?;
    if info.bit_depth != png::BitDepth::Eight {
        return Err(img_err(
            path,
            format!("expected 8-bit colour, found {:?}", info.bit_depth),
        ));
    }
    let data = match info.color_type {
        png::ColorType::Rgb => buf,
        png::ColorType::Rgba => buf
            .chunks_exact(4)
            .flat_map(|p| [p[0], p[1], p[2]])
            .collect(),
        png::ColorType::Grayscale => buf.iter().flat_map(|&g| [g, g, g]).collect(),
        other => return Err(img_err(path, format!("unsupported colour type {other:?}"))),
    };
    Ok(Decoded {
        width: info.width as usize,
        height: info.height as usize,
        data,
    })
}

/// Reads a 16-bit single-channel PNG.
pub fn read_u16(path: &Path) -> Result<Decoded<u16>, FileError> {
    let (info, buf) = decode(path)?;
    if info.bit_depth != png::BitDepth::Sixteen || info.color_type != png::ColorType::Grayscale {
        return Err(img_err(path, "expected a 16-bit grey PNG"));
    }
    Ok(Decoded {
        width: info.width as usize,
        height: info.height as usize,
        data: buf
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect(),
    })
}

/// Reads a TUM depth PNG as metres (0 where invalid).
pub fn read_depth(path: &Path) -> Result<Decoded<f32>, FileError> {
    let raw = read_u16(path)?;
    Ok(Decoded {
        width: raw.width,
        height: raw.height,
        data: raw
            .data
            .iter()
            .map(|&d| (d as f64 / DEPTH_FACTOR) as f32)
            .collect(),
    })
}

/// Reads an 8-bit single-channel PNG (class labels).
pub fn read_u8(path: &Path) -> Result<Decoded<u8>, FileError> {
    let (info, buf) = decode(path)?;
    if info.bit_depth != png::BitDepth::Eight || info.color_type != png::ColorType::Grayscale {
        return Err(img_err(path, "expected an 8-bit grey PNG"));
    }
    Ok(Decoded {
        width: info.width as usize,
        height: info.height as usize,
        data: buf,
    })
}

/// Writes a PNG with fast compression.
pub fn write_png(
    path: &Path,
    width: usize,
    height: usize,
    color: png::ColorType,
    depth: png::BitDepth,
    data: &[u8],
) -> Result<(), FileError> {
    let file = fs::File::create(path).map_err(io_err(path))?;
    let mut enc = png::Encoder::new(BufWriter::new(file), width as u32, height as u32);
    enc.set_color(color);
    enc.set_depth(depth);
    enc.set_compression(png::Compression::Fast);
    let mut w = enc.write_header().map_err(|e| img_err(path, e))?;
    w.write_image_data(data).map_err(|e| img_err(path, e))?;
    w.finish().map_err(|e| img_err(path, e))
}

/// Writes an 8-bit single-channel PNG (`width · height` values, row-major).
pub fn write_grey(path: &Path, width: usize, height: usize, data: &[u8]) -> Result<(), FileError> {
    write_png(
        path,
        width,
        height,
        png::ColorType::Grayscale,
        png::BitDepth::Eight,
        data,
    )
}

/// Depth in metres to TUM's 16-bit encoding (0 = invalid, saturating at 13.1 m).
pub fn encode_depth(depth_m: f32) -> u16 {
    if depth_m.is_finite() && depth_m > 0.0 {
        (depth_m as f64 * DEPTH_FACTOR).round().min(65535.0) as u16
    } else {
        0
    }
}
