//! File formats at the edge of the system, apart from the estimation core and the
//! simulator: the TUM RGB-D layout (file lists, trajectories, its PNG images) and
//! atomic whole-file writes. The map's own codec lives beside the map
//! (`rvipe_slam::map`, over `Read`/`Write`); the files are opened by the daemon.

pub mod atomic;
mod error;
pub mod tum;

pub use atomic::{write_atomic, write_atomic_durable};
pub use error::FileError;
