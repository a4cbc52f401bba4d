//! The map's encodings, in memory: `map.bin` (little-endian, versioned, with the PCA
//! that decodes the features, closed by a CRC-32 of everything before it) and an ASCII
//! PLY. Files are the caller's (the daemon writes them atomically).

use super::{MapConfig, VoxelMap};
use crate::pca::Pca;

const MAGIC: &[u8; 8] = b"RVIPEMAP";
/// The version written: 3 closes the file with a CRC-32 (IEEE) of the bytes before it.
const VERSION: u32 = 3;
/// The version before the checksum, still read.
const VERSION_UNCHECKED: u32 = 2;

impl VoxelMap {
    /// The map's `map.bin` bytes.
    pub fn encode(&self) -> Vec<u8> {
        let mut b = Vec::with_capacity(64 + self.len() * (48 + 4 * self.dim));
        b.extend_from_slice(MAGIC);
        put_u32(&mut b, VERSION);
        for x in [
            self.config.voxel,
            self.config.min_stability,
            self.config.max_depth,
            self.config.min_depth,
            self.config.carve_margin,
        ] {
            b.extend_from_slice(&x.to_le_bytes());
        }
        put_u32(&mut b, self.dim as u32);
        put_u32(&mut b, self.features.len() as u32);
        b.extend_from_slice(self.features.as_bytes());
        put_u32(&mut b, self.fused_keyframes);
        b.extend_from_slice(&self.skipped_unstable.to_le_bytes());
        match &self.pca {
            Some(p) => {
                put_u32(&mut b, p.input_dim as u32);
                put_u32(&mut b, p.components() as u32);
                b.extend_from_slice(&p.total_variance.to_le_bytes());
                put_u32(&mut b, p.samples_used as u32);
                p.mean
                    .iter()
                    .for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
                p.basis
                    .iter()
                    .for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
                p.variance
                    .iter()
                    .for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
            }
            None => {
                put_u32(&mut b, 0);
                put_u32(&mut b, 0);
            }
        }
        put_u32(&mut b, self.len() as u32);
        for v in 0..self.len() {
            self.keys[v]
                .iter()
                .for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
            self.position_sum[v]
                .iter()
                .for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
            self.colour_sum[v].iter().for_each(|&x| put_u32(&mut b, x));
            put_u32(&mut b, self.points[v]);
            put_u32(&mut b, self.keyframes[v]);
            put_u32(&mut b, self.misses[v]);
            b.extend_from_slice(&self.stability_sum[v].to_le_bytes());
            self.feature_sum[v * self.dim..][..self.dim]
                .iter()
                .for_each(|x| b.extend_from_slice(&x.to_le_bytes()));
        }
        let crc = crc32fast::hash(&b);
        put_u32(&mut b, crc);
        b
    }

    /// Reads a map from the bytes of a `map.bin`; the error says what is wrong.
    pub fn decode(bytes: &[u8]) -> Result<Self, String> {
        let format = |detail: &str| detail.to_string();
        let mut r = Reader { b: bytes, at: 0 };
        if r.take(8).ok_or_else(|| format("too short"))? != MAGIC {
            return Err(format("wrong magic"));
        }
        let version = r.u32().ok_or_else(|| format("truncated header"))?;
        let bytes = match version {
            VERSION => {
                let body = bytes
                    .len()
                    .checked_sub(4)
                    .ok_or_else(|| format("truncated"))?;
                let (body, trailer) = bytes.split_at(body);
                let stored = u32::from_le_bytes([trailer[0], trailer[1], trailer[2], trailer[3]]);
                if crc32fast::hash(body) != stored {
                    return Err(format("checksum mismatch: the file is damaged"));
                }
                body
            }
            VERSION_UNCHECKED => bytes,
            _ => {
                return Err(format!(
                    "version {version}, this build reads {VERSION_UNCHECKED} and {VERSION}"
                ));
            }
        };
        r.b = bytes;
        let trunc = || format("truncated");
        let config = MapConfig {
            voxel: r.f64().ok_or_else(trunc)?,
            min_stability: r.f64().ok_or_else(trunc)?,
            max_depth: r.f64().ok_or_else(trunc)?,
            min_depth: r.f64().ok_or_else(trunc)?,
            carve_margin: r.f64().ok_or_else(trunc)?,
            ..MapConfig::default()
        };
        if !(config.voxel.is_finite() && config.voxel > 0.0) {
            return Err(format("voxel size not positive"));
        }
        let dim = r.u32().ok_or_else(trunc)? as usize;
        let mut map = Self::new(config, dim);
        let label_len = r.u32().ok_or_else(trunc)? as usize;
        map.features = String::from_utf8(r.take(label_len).ok_or_else(trunc)?.to_vec())
            .map_err(|_| format("feature label is not UTF-8"))?;
        map.fused_keyframes = r.u32().ok_or_else(trunc)?;
        map.skipped_unstable = r.u64().ok_or_else(trunc)?;
        let (input_dim, components) = (
            r.u32().ok_or_else(trunc)? as usize,
            r.u32().ok_or_else(trunc)? as usize,
        );
        if components > 0 {
            let total = r.f64().ok_or_else(trunc)?;
            let used = r.u32().ok_or_else(trunc)? as usize;
            if input_dim.saturating_mul(components) > bytes.len() {
                return Err(format("PCA larger than the file"));
            }
            let mean = r.f32s(input_dim).ok_or_else(trunc)?;
            let basis = r.f32s(input_dim * components).ok_or_else(trunc)?;
            let variance = (0..components)
                .map(|_| r.f64())
                .collect::<Option<Vec<_>>>()
                .ok_or_else(trunc)?;
            map.pca = Some(
                Pca::from_parts(mean, basis, variance, total, used)
                    .map_err(|e| format(&e.to_string()))?,
            );
        }
        let count = r.u32().ok_or_else(trunc)? as usize;
        if count.saturating_mul(52 + 4 * dim) > bytes.len() {
            return Err(format("more voxels than the file holds"));
        }
        for _ in 0..count {
            let key = [
                r.i32().ok_or_else(trunc)?,
                r.i32().ok_or_else(trunc)?,
                r.i32().ok_or_else(trunc)?,
            ];
            let v = map.voxel_index(key);
            if v + 1 != map.len() {
                return Err(format("duplicate voxel"));
            }
            let p = r.f32s(3).ok_or_else(trunc)?;
            map.position_sum[v] = [p[0], p[1], p[2]];
            for c in 0..3 {
                map.colour_sum[v][c] = r.u32().ok_or_else(trunc)?;
            }
            map.points[v] = r.u32().ok_or_else(trunc)?;
            map.keyframes[v] = r.u32().ok_or_else(trunc)?;
            map.misses[v] = r.u32().ok_or_else(trunc)?;
            map.stability_sum[v] = r.f32().ok_or_else(trunc)?;
            let f = r.f32s(dim).ok_or_else(trunc)?;
            map.feature_sum[v * dim..][..dim].copy_from_slice(&f);
        }
        if r.at != bytes.len() {
            return Err(format("trailing bytes"));
        }
        Ok(map)
    }

    /// An ASCII PLY of the voxels (mean position and colour) with an optional
    /// per-voxel `score` property.
    pub fn ply(&self, scores: Option<&[f32]>) -> String {
        let mut s = String::with_capacity(64 * self.len() + 256);
        s.push_str("ply\nformat ascii 1.0\ncomment radio-vipe voxel map\n");
        s.push_str(&format!("element vertex {}\n", self.len()));
        s.push_str("property float x\nproperty float y\nproperty float z\n");
        s.push_str("property uchar red\nproperty uchar green\nproperty uchar blue\n");
        if scores.is_some() {
            s.push_str("property float score\n");
        }
        s.push_str("end_header\n");
        for v in 0..self.len() {
            let vx = self.voxel(v);
            let [x, y, z] = vx.position;
            let [r, g, b] = vx.colour;
            s.push_str(&format!("{x} {y} {z} {r} {g} {b}"));
            if let Some(sc) = scores {
                s.push_str(&format!(" {}", sc.get(v).copied().unwrap_or(0.0)));
            }
            s.push('\n');
        }
        s
    }
}

fn put_u32(b: &mut Vec<u8>, x: u32) {
    b.extend_from_slice(&x.to_le_bytes());
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl Reader<'_> {
    fn take(&mut self, n: usize) -> Option<&[u8]> {
        let s = self.b.get(self.at..self.at.checked_add(n)?)?;
        self.at += n;
        Some(s)
    }
    fn arr<const N: usize>(&mut self) -> Option<[u8; N]> {
        self.take(N).and_then(|s| s.try_into().ok())
    }
    fn u32(&mut self) -> Option<u32> {
        self.arr().map(u32::from_le_bytes)
    }
    fn i32(&mut self) -> Option<i32> {
        self.arr().map(i32::from_le_bytes)
    }
    fn u64(&mut self) -> Option<u64> {
        self.arr().map(u64::from_le_bytes)
    }
    fn f32(&mut self) -> Option<f32> {
        self.arr().map(f32::from_le_bytes)
    }
    fn f64(&mut self) -> Option<f64> {
        self.arr().map(f64::from_le_bytes)
    }
    fn f32s(&mut self, n: usize) -> Option<Vec<f32>> {
        let s = self.take(n.checked_mul(4)?)?;
        Some(
            s.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        )
    }
}
