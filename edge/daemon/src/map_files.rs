//! The map's files: `map.bin` (synced to disk, then renamed into place) and `map.ply`
//! (renamed into place), from the map's in-memory encodings (`rvipe_slam::map`).

use anyhow::{Context, Result, anyhow};
use rvipe_slam::map::VoxelMap;
use std::path::Path;

/// Writes `map` to `path` as `map.bin`.
pub fn save_map(path: &Path, map: &VoxelMap) -> Result<()> {
    rvipe_formats::write_atomic_durable(path, &map.encode())?;
    Ok(())
}

/// Reads a `map.bin`; the error names the file and what is wrong with it.
pub fn load_map(path: &Path) -> Result<VoxelMap> {
    let bytes = std::fs::read(path).with_context(|| path.display().to_string())?;
    VoxelMap::decode(&bytes)
        .map_err(|detail| anyhow!("{}: not a radio-vipe map ({detail})", path.display()))
}

/// Writes `map` to `path` as an ASCII PLY, with a per-voxel `score` if given.
pub fn save_ply(path: &Path, map: &VoxelMap, scores: Option<&[f32]>) -> Result<()> {
    rvipe_formats::write_atomic(path, map.ply(scores).as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_saved_map_loads_and_a_damaged_one_is_named() {
        let dir = std::env::temp_dir().join(format!("rvipe-map-files-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("map.bin");
        let mut map = VoxelMap::new(rvipe_slam::map::MapConfig::default(), 0);
        map.set_features("test");
        save_map(&path, &map).unwrap();
        assert_eq!(load_map(&path).unwrap().features(), "test");
        std::fs::write(&path, b"RVIPEMAP").unwrap();
        let e = load_map(&path).unwrap_err().to_string();
        assert!(e.contains("map.bin: not a radio-vipe map"), "{e}");
        assert!(load_map(&dir.join("absent.bin")).is_err());
        save_ply(&dir.join("map.ply"), &map, None).unwrap();
        let ply = std::fs::read_to_string(dir.join("map.ply")).unwrap();
        assert!(ply.starts_with("ply\n"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
