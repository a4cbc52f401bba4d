//! The TUM RGB-D sequence layout: reading (`rgb.txt`, `depth.txt`, `groundtruth.txt`,
//! association by nearest timestamp), trajectories (read and write) and the layout's
//! PNG images.

mod images;

use crate::atomic::write_atomic;
use crate::error::{FileError, io_err};
pub use images::{
    DEPTH_FACTOR, Decoded, MAX_IMAGE_SIDE, encode_depth, read_depth, read_rgb, read_u8, read_u16,
    write_grey, write_png,
};
use rvipe_calib::{Se3, StampedPose};
use std::fmt::Write as _;
use std::fs;
use std::path::{Path, PathBuf};

/// Reads a whole text file.
fn read_text(path: &Path) -> Result<String, FileError> {
    fs::read_to_string(path).map_err(io_err(path))
}

/// Data lines of a TUM text file: `(1-based line number, fields)`, comments and blank
/// lines skipped. Fields may be separated by spaces, tabs or commas.
fn data_lines(text: &str) -> impl Iterator<Item = (usize, Vec<&str>)> {
    text.lines().enumerate().filter_map(|(i, l)| {
        let l = l.trim();
        if l.is_empty() || l.starts_with('#') {
            return None;
        }
        let fields = l
            .split(|c: char| c.is_whitespace() || c == ',')
            .filter(|f| !f.is_empty())
            .collect();
        Some((i + 1, fields))
    })
}

fn parse_f64(path: &Path, line: usize, field: &str) -> Result<f64, FileError> {
    match field.parse::<f64>() {
        Ok(x) if x.is_finite() => Ok(x),
        _ => Err(FileError::Parse {
            path: path.to_path_buf(),
            line,
            message: format!("'{field}' is not a finite number"),
        }),
    }
}

/// Parses a trajectory (`timestamp tx ty tz qx qy qz qw` per line). `path` only names
/// the source in errors.
pub fn parse_trajectory(text: &str, path: &Path) -> Result<Vec<StampedPose>, FileError> {
    let mut out = Vec::new();
    for (line, fields) in data_lines(text) {
        if fields.len() != 8 {
            return Err(FileError::Parse {
                path: path.to_path_buf(),
                line,
                message: format!(
                    "expected 8 fields (timestamp tx ty tz qx qy qz qw), found {}",
                    fields.len()
                ),
            });
        }
        let mut v = [0.0; 8];
        for (x, f) in v.iter_mut().zip(&fields) {
            *x = parse_f64(path, line, f)?;
        }
        let qn = (v[4] * v[4] + v[5] * v[5] + v[6] * v[6] + v[7] * v[7]).sqrt();
        if qn.is_nan() || qn <= 1e-6 {
            return Err(FileError::Parse {
                path: path.to_path_buf(),
                line,
                message: "quaternion has zero norm".into(),
            });
        }
        out.push(StampedPose {
            timestamp_s: v[0],
            world_from_camera: Se3::from_translation_quaternion(
                [v[1], v[2], v[3]],
                [v[4], v[5], v[6], v[7]],
            ),
        });
    }
    Ok(out)
}

/// Reads a trajectory file.
pub fn read_trajectory(path: &Path) -> Result<Vec<StampedPose>, FileError> {
    parse_trajectory(&read_text(path)?, path)
}

/// Formats one trajectory line with round-trip precision (the file reads back to the
/// same bits).
pub fn format_pose_line(out: &mut String, timestamp: &str, world_from_camera: &Se3) {
    let t = world_from_camera.translation;
    let q = world_from_camera.quaternion_xyzw();
    let _ = writeln!(
        out,
        "{timestamp} {} {} {} {} {} {} {}",
        t.x, t.y, t.z, q[0], q[1], q[2], q[3]
    );
}

/// The first line of a trajectory file [`write_trajectory`] writes.
pub const TRAJECTORY_HEADER: &str = "# timestamp tx ty tz qx qy qz qw\n";

/// Appends one trajectory line per pose to `out`, timestamps with six decimals.
pub fn push_trajectory_lines(out: &mut String, poses: &[StampedPose]) {
    for p in poses {
        format_pose_line(out, &format!("{:.6}", p.timestamp_s), &p.world_from_camera);
    }
}

/// Writes a trajectory file atomically, timestamps with six decimals.
pub fn write_trajectory(path: &Path, poses: &[StampedPose]) -> Result<(), FileError> {
    let mut s = String::from(TRAJECTORY_HEADER);
    push_trajectory_lines(&mut s, poses);
    write_atomic(path, s.as_bytes())
}

/// Parses a file list (`timestamp filename` per line, stamps strictly increasing: a
/// duplicate or an earlier stamp is an error naming its line).
pub fn parse_file_list(text: &str, path: &Path) -> Result<Vec<(f64, String)>, FileError> {
    let mut out: Vec<(f64, String)> = Vec::new();
    for (line, fields) in data_lines(text) {
        let parse_error = |message: String| FileError::Parse {
            path: path.to_path_buf(),
            line,
            message,
        };
        if fields.len() < 2 {
            return Err(parse_error("expected 'timestamp filename'".into()));
        }
        let t = parse_f64(path, line, fields[0])?;
        if let Some((before, _)) = out.last()
            && t <= *before
        {
            return Err(parse_error(format!(
                "stamp {t} is not after the line before's {before} (a duplicate or out of order)"
            )));
        }
        out.push((t, fields[1].to_string()));
    }
    Ok(out)
}

/// Associates two stamp lists like the TUM benchmark's `associate.py`: every pair within
/// `max_diff_s`, taken greedily from the smallest difference, each stamp used once.
/// Returns index pairs sorted by the first list.
pub fn associate_unique(a: &[f64], b: &[f64], max_diff_s: f64) -> Vec<(usize, usize)> {
    let mut candidates = Vec::new();
    for (i, &ta) in a.iter().enumerate() {
        for (j, &tb) in b.iter().enumerate() {
            let d = (ta - tb).abs();
            if d < max_diff_s {
                candidates.push((d, i, j));
            }
        }
    }
    candidates.sort_by(|x, y| x.0.total_cmp(&y.0).then(x.1.cmp(&y.1)).then(x.2.cmp(&y.2)));
    let (mut used_a, mut used_b) = (vec![false; a.len()], vec![false; b.len()]);
    let mut out = Vec::new();
    for (_, i, j) in candidates {
        if !used_a[i] && !used_b[j] {
            used_a[i] = true;
            used_b[j] = true;
            out.push((i, j));
        }
    }
    out.sort();
    out
}

/// One associated frame of a sequence.
#[derive(Debug, Clone, PartialEq)]
pub struct TumFrame {
    /// Colour image timestamp, seconds.
    pub timestamp_s: f64,
    /// Colour image.
    pub rgb: PathBuf,
    /// Depth image, when `depth.txt` has one within the window.
    pub depth: Option<PathBuf>,
    /// Class label image (simulated sequences).
    pub labels: Option<PathBuf>,
    /// Ground-truth `world_from_camera`, when `groundtruth.txt` has one within the window.
    pub world_from_camera: Option<Se3>,
}

/// A TUM RGB-D sequence on disk.
#[derive(Debug, Clone)]
pub struct TumSequence {
    root: PathBuf,
    rgb: Vec<(f64, String)>,
    depth: Vec<(f64, String)>,
    labels: Vec<(f64, String)>,
    groundtruth: Vec<StampedPose>,
}

impl TumSequence {
    /// Opens the sequence in `root`: `rgb.txt` is required; `depth.txt`, `labels.txt`
    /// and `groundtruth.txt` are read when present.
    pub fn open(root: &Path) -> Result<Self, FileError> {
        let list = |name: &str| -> Result<Vec<(f64, String)>, FileError> {
            let p = root.join(name);
            if p.exists() {
                parse_file_list(&read_text(&p)?, &p)
            } else {
                Ok(Vec::new())
            }
        };
        let rgb_path = root.join("rgb.txt");
        let rgb = parse_file_list(&read_text(&rgb_path)?, &rgb_path)?;
        let gt_path = root.join("groundtruth.txt");
        let groundtruth = if gt_path.exists() {
            read_trajectory(&gt_path)?
        } else {
            Vec::new()
        };
        Ok(Self {
            root: root.to_path_buf(),
            rgb,
            depth: list("depth.txt")?,
            labels: list("labels.txt")?,
            groundtruth,
        })
    }

    /// The folder.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// Ground-truth trajectory as listed.
    pub fn groundtruth(&self) -> &[StampedPose] {
        &self.groundtruth
    }

    /// Every colour frame with the depth, labels and pose associated within `max_diff_s`.
    pub fn frames(&self, max_diff_s: f64) -> Vec<TumFrame> {
        let stamps = |l: &[(f64, String)]| l.iter().map(|x| x.0).collect::<Vec<_>>();
        let rgb_t = stamps(&self.rgb);
        let matched = |other: &[(f64, String)]| -> Vec<Option<PathBuf>> {
            let mut m = vec![None; self.rgb.len()];
            for (i, j) in associate_unique(&rgb_t, &stamps(other), max_diff_s) {
                m[i] = Some(self.root.join(&other[j].1));
            }
            m
        };
        let depth = matched(&self.depth);
        let labels = matched(&self.labels);
        let gt_t: Vec<f64> = self.groundtruth.iter().map(|p| p.timestamp_s).collect();
        let mut poses = vec![None; self.rgb.len()];
        for (i, j) in associate_unique(&rgb_t, &gt_t, max_diff_s) {
            poses[i] = Some(self.groundtruth[j].world_from_camera);
        }
        self.rgb
            .iter()
            .enumerate()
            .map(|(i, (t, f))| TumFrame {
                timestamp_s: *t,
                rgb: self.root.join(f),
                depth: depth[i].clone(),
                labels: labels[i].clone(),
                world_from_camera: poses[i],
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn trajectory_parse_reports_line_and_cause() {
        let p = Path::new("t.txt");
        let ok = "# c\n\n1.0 0 0 0 0 0 0 1\n2.0\t1 2 3 0 0 0 1\n";
        assert_eq!(parse_trajectory(ok, p).expect("valid").len(), 2);
        let err = parse_trajectory("1.0 0 0 0 0 0 1\n", p).expect_err("7 fields");
        assert!(
            err.to_string().starts_with("t.txt:1: expected 8 fields"),
            "{err}"
        );
        let err = parse_trajectory("# x\n1.0 0 0 nan 0 0 0 1\n", p).expect_err("nan");
        assert!(err.to_string().contains("t.txt:2"), "{err}");
        assert!(parse_trajectory("1 0 0 0 0 0 0 0\n", p).is_err());
    }

    #[test]
    fn association_is_unique_and_nearest() {
        let a = [1.0, 1.1, 1.2];
        let b = [1.01, 1.09, 1.5];
        assert_eq!(associate_unique(&a, &b, 0.02), vec![(0, 0), (1, 1)]);
        // Two candidates for one stamp: the nearer wins, the other stays unmatched.
        assert_eq!(associate_unique(&[1.0, 1.015], &[1.01], 0.02), vec![(1, 0)]);
    }

    #[test]
    fn depth_encoding_saturates_and_marks_invalid() {
        assert_eq!(encode_depth(1.0), 5000);
        assert_eq!(encode_depth(100.0), 65535);
        assert_eq!(encode_depth(f32::NAN), 0);
        assert_eq!(encode_depth(-1.0), 0);
    }
}
