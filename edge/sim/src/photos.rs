//! Real photos shipped with the simulator (scikit-image's public-domain / CC0 sample
//! photos, see `assets/README.md`), hung on the walls as posters whose class names match
//! what they show, so language queries have real image content to find.

/// One embedded photo, decoded.
#[derive(Debug, Clone)]
pub struct Photo {
    /// Width, pixels.
    pub width: usize,
    /// Height, pixels.
    pub height: usize,
    /// RGB8, row-major, top row first.
    pub rgb: Vec<u8>,
}

/// The embedded photos by name: `astronaut` (Eileen Collins, NASA), `cat` (Chelsea),
/// `coffee` (a cup of coffee); 300 × 200 each.
pub const PHOTOS: [(&str, &[u8]); 3] = [
    ("astronaut", include_bytes!("../assets/astronaut.png")),
    ("cat", include_bytes!("../assets/cat.png")),
    ("coffee", include_bytes!("../assets/coffee.png")),
];

/// Decodes the embedded photo `name`; `None` for an unknown name or a damaged asset
/// (a unit test decodes every asset, so the latter cannot ship).
pub fn photo(name: &str) -> Option<Photo> {
    let bytes = PHOTOS.iter().find(|(n, _)| *n == name)?.1;
    let mut reader = png::Decoder::new(std::io::Cursor::new(bytes))
        .read_info()
        .ok()?;
    let mut buf = vec![0; reader.output_buffer_size()?];
    let info = reader.next_frame(&mut buf).ok()?;
    if info.bit_depth != png::BitDepth::Eight || info.color_type != png::ColorType::Rgb {
        return None;
    }
    buf.truncate(info.buffer_size());
    Some(Photo {
        width: info.width as usize,
        height: info.height as usize,
        rgb: buf,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_asset_decodes_to_a_300_by_200_colour_photo() {
        for (name, _) in PHOTOS {
            let p = photo(name).unwrap_or_else(|| panic!("{name} does not decode"));
            assert_eq!((p.width, p.height, p.rgb.len()), (300, 200, 300 * 200 * 3));
            // A photo, not a flat fill: spread of the green channel.
            let g: Vec<f64> = p.rgb.iter().skip(1).step_by(3).map(|&v| v as f64).collect();
            let mean = g.iter().sum::<f64>() / g.len() as f64;
            let sd = (g.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / g.len() as f64).sqrt();
            assert!(sd > 20.0, "{name}: sd {sd}");
        }
        assert!(photo("rocket").is_none());
    }
}
