//! Finding and loading the ONNX Runtime shared library, once per process.
//!
//! Search order: an explicit path (the manifest's `[runtime] library`), then
//! `ORT_DYLIB_PATH`, then the project's own virtual environment
//! `.data/py/lib/python3.*/site-packages/onnxruntime/capi/libonnxruntime.so.1.*`, looked
//! for upwards from the current directory and from the executable's directory (so both
//! `cargo test` and `./target/release/rvipe` find what `scripts/setup.sh` installed).

use crate::ModelError;
use ort::environment::Environment;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, OnceLock};

static ENVIRONMENT: OnceLock<Environment> = OnceLock::new();
static INIT: Mutex<()> = Mutex::new(());

/// The nearest `rel` (a file or folder) in the current directory, the executable's
/// directory, or any of their parents.
pub fn find_upwards(rel: &str) -> Option<PathBuf> {
    let starts = [
        std::env::current_dir().ok(),
        std::env::current_exe()
            .ok()
            .and_then(|e| e.parent().map(Path::to_path_buf)),
    ];
    starts.into_iter().flatten().find_map(|start| {
        start
            .ancestors()
            .map(|dir| dir.join(rel))
            .find(|candidate| candidate.exists())
    })
}

fn venv_library(venv: &Path) -> Option<PathBuf> {
    let lib = std::fs::read_dir(venv.join("lib")).ok()?;
    let mut found: Vec<PathBuf> = lib
        .flatten()
        .filter(|e| e.file_name().to_string_lossy().starts_with("python3"))
        .filter_map(|e| std::fs::read_dir(e.path().join("site-packages/onnxruntime/capi")).ok())
        .flat_map(|dir| dir.flatten().map(|e| e.path()))
        .filter(|p| {
            p.file_name()
                .and_then(|n| n.to_str())
                .is_some_and(|n| n.starts_with("libonnxruntime.so.1."))
        })
        .collect();
    found.sort();
    found.pop()
}

/// The ONNX Runtime library that would be loaded, or why none is found.
pub fn find_library(explicit: Option<&Path>) -> Result<PathBuf, ModelError> {
    if let Some(path) = explicit {
        return if path.is_file() {
            Ok(path.to_path_buf())
        } else {
            Err(ModelError::RuntimeMissing {
                detail: format!("{} (from the manifest) does not exist", path.display()),
            })
        };
    }
    if let Some(path) = std::env::var_os("ORT_DYLIB_PATH").filter(|p| !p.is_empty()) {
        let path = PathBuf::from(path);
        return if path.is_file() {
            Ok(path)
        } else {
            Err(ModelError::RuntimeMissing {
                detail: format!("ORT_DYLIB_PATH={} does not exist", path.display()),
            })
        };
    }
    find_upwards(".data/py")
        .and_then(|venv| venv_library(&venv))
        .ok_or_else(|| ModelError::RuntimeMissing {
            detail: "no libonnxruntime.so.1.* under .data/py (searched upwards from the current \
                     and the executable's directory)"
                .to_string(),
        })
}

/// The process-wide ONNX Runtime environment, loading the library on first use.
/// Later calls return the same environment whatever `explicit` says.
pub fn environment(explicit: Option<&Path>) -> Result<&'static Environment, ModelError> {
    if let Some(env) = ENVIRONMENT.get() {
        return Ok(env);
    }
    let _guard = INIT.lock().unwrap_or_else(|poisoned| poisoned.into_inner());
    if let Some(env) = ENVIRONMENT.get() {
        return Ok(env);
    }
    let library = find_library(explicit)?;
    let env = ort::init_from(&library)
        .map_err(|e| ModelError::RuntimeMissing {
            detail: format!("{}: {e}", library.display()),
        })?
        .with_name("rvipe")
        .with_telemetry(false)
        .build()
        .map_err(|e| ModelError::RuntimeMissing {
            detail: format!("{}: {e}", library.display()),
        })?;
    Ok(ENVIRONMENT.get_or_init(|| env))
}
