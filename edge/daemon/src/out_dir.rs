//! The output folder of a run or a backend: a folder holding an earlier run is never
//! overwritten by accident. The newest segment's files lie in the folder itself; an
//! earlier run kept by a new segment moves, file by file, into `segments/NNN/`.

use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

/// The files a run writes into its output folder.
pub const RUN_FILES: &[&str] = &[
    "trajectory.txt",
    "keyframes.txt",
    "intrinsics.json",
    "report.json",
    "map.bin",
    "map.ply",
    "groundtruth.txt",
];

/// What to do with an output folder that already holds a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Existing {
    /// An error that says how to keep or replace it (`rvipe run`'s default).
    Refuse,
    /// Its run files are deleted (`--force`).
    Replace,
    /// Its run files move into `segments/NNN/` and the new run starts a segment
    /// (`--resume`; a restarted backend, a restarted capture).
    NewSegment,
}

/// Makes `out` ready for a new run; returns the segment folder the earlier run moved
/// to, if one was kept. Temporary files a killed writer left (`*.tmp`) are removed.
pub fn claim(out: &Path, existing: Existing) -> Result<Option<PathBuf>> {
    std::fs::create_dir_all(out)
        .with_context(|| format!("cannot create output folder {}", out.display()))?;
    remove_leftover_temporaries(out)?;
    let present: Vec<&str> = RUN_FILES
        .iter()
        .copied()
        .filter(|name| out.join(name).exists())
        .collect();
    if present.is_empty() {
        return Ok(None);
    }
    match existing {
        Existing::Refuse => bail!(
            "{} holds an earlier run ({}): --resume keeps it (moved into {}) and starts a \
             new segment, --force replaces it",
            out.display(),
            present.join(", "),
            out.join("segments").join("NNN").display()
        ),
        Existing::Replace => {
            for name in present {
                let path = out.join(name);
                std::fs::remove_file(&path)
                    .with_context(|| format!("cannot remove {}", path.display()))?;
            }
            Ok(None)
        }
        Existing::NewSegment => {
            let segment = next_segment(out)?;
            for name in present {
                let (from, to) = (out.join(name), segment.join(name));
                std::fs::rename(&from, &to).with_context(|| {
                    format!("cannot move {} to {}", from.display(), to.display())
                })?;
            }
            tracing::info!(
                "the earlier run in {} kept as {}",
                out.display(),
                segment.display()
            );
            Ok(Some(segment))
        }
    }
}

/// `out/segments/NNN`, the first number not taken, created.
fn next_segment(out: &Path) -> Result<PathBuf> {
    let root = out.join("segments");
    for n in 0..100_000 {
        let dir = root.join(format!("{n:03}"));
        if dir.exists() {
            continue;
        }
        std::fs::create_dir_all(&dir)
            .with_context(|| format!("cannot create {}", dir.display()))?;
        return Ok(dir);
    }
    bail!("{}: no free segment number", root.display())
}

fn remove_leftover_temporaries(out: &Path) -> Result<()> {
    let entries =
        std::fs::read_dir(out).with_context(|| format!("cannot list {}", out.display()))?;
    for entry in entries.flatten() {
        let path = entry.path();
        let name = entry.file_name();
        let name = name.to_string_lossy();
        let is_ours = RUN_FILES.iter().any(|f| name.starts_with(f)) && name.ends_with(".tmp");
        if is_ours && path.is_file() {
            tracing::info!("removing {} (left by an interrupted write)", path.display());
            let _ = std::fs::remove_file(&path);
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn folder(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("rvipe-out-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn an_earlier_run_is_refused_replaced_or_kept_as_a_segment() {
        let out = folder("claim");
        assert_eq!(claim(&out, Existing::Refuse).unwrap(), None, "empty");
        std::fs::write(out.join("trajectory.txt"), "run 1\n").unwrap();
        std::fs::write(out.join("map.bin.tmp"), "partial").unwrap();
        std::fs::write(out.join("notes.txt"), "the user's").unwrap();
        let e = claim(&out, Existing::Refuse).unwrap_err().to_string();
        assert!(
            e.contains("--resume") && e.contains("trajectory.txt"),
            "{e}"
        );
        assert!(!out.join("map.bin.tmp").exists(), "leftover removed");
        let kept = claim(&out, Existing::NewSegment).unwrap().unwrap();
        assert_eq!(kept, out.join("segments/000"));
        assert_eq!(
            std::fs::read_to_string(kept.join("trajectory.txt")).unwrap(),
            "run 1\n"
        );
        std::fs::write(out.join("trajectory.txt"), "run 2\n").unwrap();
        let kept = claim(&out, Existing::NewSegment).unwrap().unwrap();
        assert_eq!(kept, out.join("segments/001"));
        std::fs::write(out.join("report.json"), "{}").unwrap();
        assert_eq!(claim(&out, Existing::Replace).unwrap(), None);
        assert!(!out.join("report.json").exists());
        assert!(out.join("notes.txt").exists(), "not a run file: left alone");
        assert!(out.join("segments/000/trajectory.txt").exists());
        let _ = std::fs::remove_dir_all(&out);
    }
}
