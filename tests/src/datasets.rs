//! Real image pairs with ground-truth flow, installed by `scripts/setup.sh`:
//!
//! - Middlebury "motorcycle" (from the scikit-image wheel): a rectified stereo pair and
//!   its disparity; left → right flow is `(−d, 0)`.
//! - ViSP "Castle-simu" (Debian `visp-images-data`): rendered grey frames with depth and
//!   camera poses; flow from depth and poses. Its depth camera sits 5 cm to the side of
//!   the image camera: the depth is re-projected into the image camera first, and the
//!   side is chosen by photometric consistency.
//!
//! Ground truth is given per cell of the 8-pixel flow grid, at the cell centre, as a
//! full-resolution displacement; cells whose depth (or disparity) is not smooth around
//! the centre, or whose target leaves the image, have none.

use nalgebra::{Matrix3, Matrix4, Vector3, Vector4};
use std::path::{Path, PathBuf};

/// An image pair with ground truth on the cell grid.
#[derive(Debug, Clone)]
pub struct FlowPair {
    /// Name for reports.
    pub name: String,
    /// Image width.
    pub width: usize,
    /// Image height.
    pub height: usize,
    /// Source pixels (grey or RGB, 8-bit).
    pub src: Vec<u8>,
    /// Destination pixels, same layout.
    pub dst: Vec<u8>,
    /// True displacement of each grid cell's centre, full-resolution pixels.
    pub truth: Vec<Option<[f32; 2]>>,
}

/// Errors: a missing file names the setup command.
pub type DataError = Box<dyn std::error::Error + Send + Sync>;

const CELL: usize = 8;

fn data_dir() -> PathBuf {
    std::env::var_os("RVIPE_DATA_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.data"))
}

fn visp_dir() -> PathBuf {
    std::env::var_os("RVIPE_VISP_DIR")
        .map(PathBuf::from)
        .unwrap_or_else(|| {
            PathBuf::from("/usr/share/visp-images-data/ViSP-images/mbt-depth/Castle-simu")
        })
}

fn read(path: &Path) -> Result<Vec<u8>, DataError> {
    std::fs::read(path).map_err(|e| {
        format!(
            "{}: {e} (install the data sets with: bash scripts/setup.sh --deps)",
            path.display()
        )
        .into()
    })
}

/// A binary PGM (`P5`, 8-bit).
fn read_pgm(path: &Path) -> Result<(usize, usize, Vec<u8>), DataError> {
    let bytes = read(path)?;
    let mut fields = Vec::new();
    let mut i = 0;
    while fields.len() < 4 && i < bytes.len() {
        while i < bytes.len() && bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        if i < bytes.len() && bytes[i] == b'#' {
            while i < bytes.len() && bytes[i] != b'\n' {
                i += 1;
            }
            continue;
        }
        let start = i;
        while i < bytes.len() && !bytes[i].is_ascii_whitespace() {
            i += 1;
        }
        fields.push(String::from_utf8_lossy(&bytes[start..i]).to_string());
    }
    if fields.len() < 4 || fields[0] != "P5" || fields[3] != "255" {
        return Err(format!("{}: not an 8-bit binary PGM", path.display()).into());
    }
    let (w, h): (usize, usize) = (fields[1].parse()?, fields[2].parse()?);
    let data = bytes
        .get(i + 1..i + 1 + w * h)
        .ok_or("truncated PGM")?
        .to_vec();
    Ok((w, h, data))
}

/// A little-endian f32 `.npy` array of two dimensions.
fn read_npy_f32(path: &Path) -> Result<(usize, usize, Vec<f32>), DataError> {
    let bytes = read(path)?;
    if bytes.len() < 10 || &bytes[..6] != b"\x93NUMPY" {
        return Err(format!("{}: not a .npy file", path.display()).into());
    }
    let header_len = u16::from_le_bytes([bytes[8], bytes[9]]) as usize;
    let header = String::from_utf8_lossy(&bytes[10..10 + header_len]).to_string();
    if !header.contains("'<f4'") || header.contains("'fortran_order': True") {
        return Err(format!(
            "{}: expected a C-order little-endian f32 array",
            path.display()
        )
        .into());
    }
    let shape = header
        .split("'shape': (")
        .nth(1)
        .and_then(|s| s.split(')').next())
        .ok_or("no shape")?;
    let dims: Vec<usize> = shape
        .split(',')
        .filter_map(|d| d.trim().parse().ok())
        .collect();
    let [h, w] = dims[..] else {
        return Err("expected a 2-d array".into());
    };
    let data = bytes[10 + header_len..]
        .chunks_exact(4)
        .take(w * h)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect::<Vec<_>>();
    if data.len() != w * h {
        return Err("truncated .npy".into());
    }
    Ok((w, h, data))
}

/// The value at a cell centre from its four central pixels, if all are finite and
/// within 2% of each other.
fn at_centre(values: &[f32], w: usize, cx: usize, cy: usize) -> Option<f64> {
    let (x, y) = (cx * CELL + CELL / 2 - 1, cy * CELL + CELL / 2 - 1);
    let v = [
        values[y * w + x],
        values[y * w + x + 1],
        values[(y + 1) * w + x],
        values[(y + 1) * w + x + 1],
    ];
    let (lo, hi) = v
        .iter()
        .fold((f32::MAX, f32::MIN), |(l, u), &d| (l.min(d), u.max(d)));
    (v.iter().all(|d| d.is_finite() && *d > 0.0) && hi <= lo * 1.02)
        .then(|| v.iter().map(|&d| d as f64).sum::<f64>() / 4.0)
}

/// Middlebury motorcycle, left → right.
pub fn middlebury_motorcycle() -> Result<FlowPair, DataError> {
    let dir = data_dir().join("middlebury");
    let png = |name: &str| -> Result<(usize, usize, Vec<u8>), DataError> {
        let img = rvipe_formats::tum::read_rgb(&dir.join(name)).map_err(|e| {
            format!("{e} (install the data sets with: bash scripts/setup.sh --deps)")
        })?;
        Ok((img.width, img.height, img.data))
    };
    let (w, h, src) = png("motorcycle_left.png")?;
    let (w2, h2, dst) = png("motorcycle_right.png")?;
    let (dw, dh, disparity) = read_npy_f32(&dir.join("motorcycle_disp.npy"))?;
    if (w, h) != (w2, h2) || (w, h) != (dw, dh) {
        return Err("motorcycle images and disparity differ in size".into());
    }
    let (gw, gh) = (w / CELL, h / CELL);
    let truth = (0..gw * gh)
        .map(|c| {
            let (cx, cy) = (c % gw, c / gw);
            let d = at_centre(&disparity, w, cx, cy)?;
            let x = (cx * CELL) as f64 + 3.5 - d;
            (x > 8.0).then_some([-d as f32, 0.0])
        })
        .collect();
    Ok(FlowPair {
        name: "middlebury-motorcycle".into(),
        width: w,
        height: h,
        src,
        dst,
        truth,
    })
}

fn castle_pose(n: usize) -> Result<Matrix4<f64>, DataError> {
    let path = visp_dir().join(format!("CameraPose/Camera_{n:03}.txt"));
    let text = String::from_utf8(read(&path)?)?;
    let v: Vec<f64> = text
        .split_whitespace()
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    if v.len() < 16 {
        return Err(format!("{}: expected a 4×4 matrix", path.display()).into());
    }
    Ok(Matrix4::from_row_slice(&v[..16]))
}

fn castle_depth(n: usize) -> Result<(usize, usize, Vec<f32>), DataError> {
    let path = visp_dir().join(format!("Depth/Depth_{n:04}.bin"));
    let b = read(&path)?;
    let h = u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as usize;
    let w = u32::from_le_bytes([b[4], b[5], b[6], b[7]]) as usize;
    let data: Vec<f32> = b[8..]
        .chunks_exact(2)
        .take(w * h)
        .map(|c| u16::from_le_bytes([c[0], c[1]]) as f32 * 0.000030518)
        .collect();
    if data.len() != w * h {
        return Err(format!("{}: truncated", path.display()).into());
    }
    Ok((w, h, data))
}

/// Castle-simu frames `a → b` (1-based, as in the file names).
pub fn castle_simu(a: usize, b: usize) -> Result<FlowPair, DataError> {
    let (w, h, src) = read_pgm(&visp_dir().join(format!("Images/Image_{a:04}.pgm")))?;
    let (_, _, dst) = read_pgm(&visp_dir().join(format!("Images/Image_{b:04}.pgm")))?;
    let (dw, dh, depth) = castle_depth(a)?;
    if (dw, dh) != (w, h) {
        return Err("Castle-simu depth and image sizes differ".into());
    }
    let k = Matrix3::new(700.0, 0.0, 320.0, 0.0, 700.0, 240.0, 0.0, 0.0, 1.0);
    let k_inv = k.try_inverse().ok_or("singular intrinsics")?;
    let b_from_a = castle_pose(b)? * castle_pose(a)?.try_inverse().ok_or("singular pose")?;
    let sample = |img: &[u8], x: f64, y: f64| -> Option<f64> {
        if !(x >= 0.0 && y >= 0.0 && x < (w - 1) as f64 && y < (h - 1) as f64) {
            return None;
        }
        let (x0, y0) = (x as usize, y as usize);
        let (ax, ay) = (x - x0 as f64, y - y0 as f64);
        let at = |x: usize, y: usize| img[y * w + x] as f64;
        Some(
            (at(x0, y0) * (1.0 - ax) + at(x0 + 1, y0) * ax) * (1.0 - ay)
                + (at(x0, y0 + 1) * (1.0 - ax) + at(x0 + 1, y0 + 1) * ax) * ay,
        )
    };
    // Depth re-projected into the image camera, for either side of the 5 cm offset;
    // the side whose flow explains the images better wins.
    let mut best: Option<(f64, Vec<Option<[f32; 2]>>)> = None;
    for side in [-0.05, 0.05] {
        let mut z = vec![f32::INFINITY; w * h];
        for v in 0..h {
            for u in 0..w {
                let d = depth[v * w + u] as f64;
                if d <= 0.0 {
                    continue;
                }
                let p = k_inv * Vector3::new(u as f64, v as f64, 1.0) * d
                    + Vector3::new(side, 0.0, 0.0);
                let q = k * p;
                let (x, y) = ((q.x / q.z).round(), (q.y / q.z).round());
                if x >= 0.0 && y >= 0.0 && (x as usize) < w && (y as usize) < h {
                    let i = y as usize * w + x as usize;
                    z[i] = z[i].min(p.z as f32);
                }
            }
        }
        let (gw, gh) = (w / CELL, h / CELL);
        let (mut err, mut n) = (0.0, 0usize);
        let truth: Vec<Option<[f32; 2]>> = (0..gw * gh)
            .map(|c| {
                let (cx, cy) = (c % gw, c / gw);
                let d = at_centre(&z, w, cx, cy)?;
                let (x, y) = ((cx * CELL) as f64 + 3.5, (cy * CELL) as f64 + 3.5);
                let p = k_inv * Vector3::new(x, y, 1.0) * d;
                let q = b_from_a * Vector4::new(p.x, p.y, p.z, 1.0);
                let r = k * q.xyz();
                let (tx, ty) = (r.x / r.z, r.y / r.z);
                if !(tx > 8.0 && ty > 8.0 && tx < (w - 9) as f64 && ty < (h - 9) as f64) {
                    return None;
                }
                if let (Some(i0), Some(i1)) = (sample(&src, x, y), sample(&dst, tx, ty)) {
                    err += (i0 - i1).abs();
                    n += 1;
                }
                Some([(tx - x) as f32, (ty - y) as f32])
            })
            .collect();
        let score = err / n.max(1) as f64;
        if best.as_ref().is_none_or(|(s, _)| score < *s) {
            best = Some((score, truth));
        }
    }
    let (_, truth) = best.ok_or("no ground truth")?;
    Ok(FlowPair {
        name: format!("castle-simu-{a}-{b}"),
        width: w,
        height: h,
        src,
        dst,
        truth,
    })
}

/// End-point errors of a flow field against a pair's ground truth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FlowScore {
    /// Cells with ground truth.
    pub cells: usize,
    /// Median end-point error over them, pixels.
    pub median_px: f64,
    /// Mean end-point error, pixels.
    pub mean_px: f64,
    /// Cells the operator is confident about (both axes above 0.5).
    pub confident: usize,
    /// Median over the confident cells.
    pub confident_median_px: f64,
    /// Mean over the confident cells.
    pub confident_mean_px: f64,
    /// Mean true displacement, pixels.
    pub mean_motion_px: f64,
}

/// Scores `target`/`weight` (grid pixels, as a flow operator writes them) on `pair`.
pub fn score(pair: &FlowPair, target: &[[f32; 2]], weight: &[[f32; 2]]) -> FlowScore {
    let gw = pair.width / CELL;
    let (mut all, mut conf, mut motion) = (Vec::new(), Vec::new(), 0.0);
    for (c, truth) in pair.truth.iter().enumerate() {
        let Some(t) = truth else { continue };
        let (x, y) = ((c % gw) as f64, (c / gw) as f64);
        let (fx, fy) = (
            (target[c][0] as f64 - x) * CELL as f64,
            (target[c][1] as f64 - y) * CELL as f64,
        );
        let e = (fx - t[0] as f64).hypot(fy - t[1] as f64);
        motion += (t[0] as f64).hypot(t[1] as f64);
        all.push(e);
        if weight[c][0].min(weight[c][1]) > 0.5 {
            conf.push(e);
        }
    }
    let stats = |v: &mut Vec<f64>| {
        if v.is_empty() {
            return (f64::NAN, f64::NAN);
        }
        v.sort_by(f64::total_cmp);
        (v[v.len() / 2], v.iter().sum::<f64>() / v.len() as f64)
    };
    let (cells, confident) = (all.len(), conf.len());
    let (median_px, mean_px) = stats(&mut all);
    let (confident_median_px, confident_mean_px) = stats(&mut conf);
    FlowScore {
        cells,
        median_px,
        mean_px,
        confident,
        confident_median_px,
        confident_mean_px,
        mean_motion_px: motion / cells.max(1) as f64,
    }
}

/// The pair's pyramids (`levels` deep) and the zero-motion prior on its cell grid.
pub fn pyramids_and_prior(
    pair: &FlowPair,
    levels: usize,
) -> Result<
    (
        rvipe_slam::flow::GrayPyramid,
        rvipe_slam::flow::GrayPyramid,
        Vec<[f32; 2]>,
    ),
    DataError,
> {
    let (mut a, mut b) = (
        rvipe_slam::flow::GrayPyramid::new(),
        rvipe_slam::flow::GrayPyramid::new(),
    );
    a.build(&pair.src, pair.width, pair.height, levels)?;
    b.build(&pair.dst, pair.width, pair.height, levels)?;
    let (gw, gh) = (pair.width / CELL, pair.height / CELL);
    let prior = (0..gw * gh)
        .map(|c| [(c % gw) as f32, (c / gw) as f32])
        .collect();
    Ok((a, b, prior))
}
