//! Frame sources behind one interface: the built-in simulator, folders of PNG images,
//! TUM RGB-D sequences and V4L2 cameras ([`camera`]). A source writes
//! each frame's RGB pixels into a buffer the caller owns — typically a loaned
//! shared-memory sample — and reports its sequence number and timestamp.
//!
//! ```
//! use rvipe_capture::open;
//! let mut source = open("sim:static_xyz:64x48").unwrap();
//! let (w, h) = source.frame_size();
//! let mut pixels = vec![0u8; 3 * w * h];
//! let meta = source.next_frame(&mut pixels).unwrap().unwrap();
//! assert_eq!(meta.seq, 0);
//! ```

pub mod camera;
mod read_ahead;
#[cfg(feature = "sim")]
mod sim_source;

pub use read_ahead::ReadAhead;
#[cfg(feature = "sim")]
pub use sim_source::SimSource;

use rvipe_formats::tum;
use std::path::{Path, PathBuf};

/// Why a source cannot be opened or read.
#[derive(Debug, thiserror::Error)]
pub enum CaptureError {
    /// The `--input` specification is not understood.
    #[error(
        "unknown input '{0}' (expected sim:SCENE[:WxH][:seed=N], images:DIR, tum:DIR or v4l2:/dev/videoN[:WxH[@FPS]])"
    )]
    BadSpec(String),
    /// The simulator refused the scene or size.
    #[cfg(feature = "sim")]
    #[error(transparent)]
    Sim(#[from] rvipe_sim::SimError),
    /// A `sim:` input in a build without the simulator.
    #[cfg(not(feature = "sim"))]
    #[error("'{0}': this build has no simulator (built without the `sim` feature)")]
    NoSimulator(String),
    /// A file could not be read or decoded.
    #[error(transparent)]
    Tum(#[from] rvipe_formats::FileError),
    /// A folder could not be listed.
    #[error("{path}: {source}")]
    Io {
        /// The folder.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// The source holds no frames.
    #[error("{0}: no frames")]
    Empty(String),
    /// A frame's size differs from the first frame's.
    #[error("{path}: {got_w}×{got_h}, but the sequence is {w}×{h}")]
    SizeChanged {
        /// The offending image.
        path: PathBuf,
        /// Its width.
        got_w: usize,
        /// Its height.
        got_h: usize,
        /// The sequence's width.
        w: usize,
        /// The sequence's height.
        h: usize,
    },
    /// One file of an image sequence could not be read; it is skipped (transient).
    #[error("frame skipped: {0}")]
    UnreadableFrame(rvipe_formats::FileError),
    /// A camera cannot be used (absent at start, no usable format, changed its size).
    #[error("camera {device}: {source}")]
    Camera {
        /// The device node.
        device: String,
        /// What it said.
        source: camera::DeviceError,
    },
    /// A camera that streamed is gone for now; the source keeps trying (transient).
    #[error("camera {device} unavailable ({reason}); waited {waited:?}, trying again")]
    CameraUnavailable {
        /// The device node.
        device: String,
        /// Why.
        reason: String,
        /// How long this attempt waited before trying.
        waited: std::time::Duration,
    },
    /// One camera buffer did not convert; it is skipped (transient).
    #[error("camera {device}: buffer skipped: {source}")]
    BadBuffer {
        /// The device node.
        device: String,
        /// Why.
        source: camera::ConvertError,
    },
    /// The thread reading ahead stopped without a word (the source panicked).
    #[error("the frame reader stopped unexpectedly")]
    ReaderStopped,
    /// The destination buffer does not fit the frame.
    #[error("destination holds {got} bytes, a frame needs {expected}")]
    BadDestination {
        /// Bytes needed.
        expected: usize,
        /// Bytes given.
        got: usize,
    },
}

/// What a source says about the frame it just wrote.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameMeta {
    /// Frame number, from 0.
    pub seq: u64,
    /// Source timestamp, seconds (the file's stamp, or `seq / rate`).
    pub timestamp_s: f64,
}

/// A source of RGB frames of one fixed size.
pub trait FrameSource: Send + std::fmt::Debug {
    /// `(width, height)` of every frame.
    fn frame_size(&self) -> (usize, usize);
    /// Writes the next frame (`3·w·h` bytes of RGB) into `dst`; `None` at the end.
    fn next_frame(&mut self, dst: &mut [u8]) -> Result<Option<FrameMeta>, CaptureError>;
    /// Whether the source delivers frames at its own pace (a camera): a consumer then
    /// reads as fast as frames come instead of pacing it, which would only serve frames
    /// that waited in the driver's queue.
    fn paces_itself(&self) -> bool {
        false
    }
    /// How many frames there are in all, for a source of files (`None`: endless or
    /// unknown, e.g. a camera or the simulator).
    fn total_frames(&self) -> Option<usize> {
        None
    }
}

impl CaptureError {
    /// Whether the source may give frames again after this error (a camera reconnecting,
    /// one bad buffer): the caller counts it and reads on.
    pub fn is_transient(&self) -> bool {
        self.is_bad_frame() || matches!(self, Self::CameraUnavailable { .. })
    }

    /// Whether this one frame is bad and the source goes on with the next (a file that
    /// does not decode or has another size, a camera buffer that does not convert): a
    /// consumer counts these in a row against its limit.
    pub fn is_bad_frame(&self) -> bool {
        matches!(
            self,
            Self::UnreadableFrame(_) | Self::SizeChanged { .. } | Self::BadBuffer { .. }
        )
    }
}

pub(crate) fn check_dst(dst: &[u8], w: usize, h: usize) -> Result<(), CaptureError> {
    if dst.len() == 3 * w * h {
        Ok(())
    } else {
        Err(CaptureError::BadDestination {
            expected: 3 * w * h,
            got: dst.len(),
        })
    }
}

/// Opens `spec`: `sim:SCENE[:WxH][:seed=N]` (endless), `images:DIR` (PNG files in name order, 30
/// FPS timestamps), `tum:DIR` (`rgb.txt` and its images only — no calibration, depth
/// or ground truth is read) or `v4l2:/dev/videoN[:WxH[@FPS]]` (a live camera, default
/// 640×480 at 30 FPS; it must start now, and is restarted with back-off if lost later).
pub fn open(spec: &str) -> Result<Box<dyn FrameSource>, CaptureError> {
    let bad = || CaptureError::BadSpec(spec.to_string());
    let (kind, rest) = spec.split_once(':').ok_or_else(bad)?;
    match kind {
        #[cfg(not(feature = "sim"))]
        "sim" => Err(CaptureError::NoSimulator(spec.to_string())),
        #[cfg(feature = "sim")]
        "sim" => {
            let spec = rvipe_sim::SimSpec::parse(rest).map_err(|e| match e {
                rvipe_sim::SimError::BadSpec(_) => bad(),
                e => e.into(),
            })?;
            Ok(Box::new(SimSource::new(spec.config())?))
        }
        "images" => Ok(Box::new(ImageFolder::open(Path::new(rest))?)),
        "tum" => Ok(Box::new(TumSource::open(Path::new(rest))?)),
        "v4l2" => Ok(Box::new(camera::open_v4l2(rest)?)),
        _ => Err(bad()),
    }
}

/// Frames from a list of image files with timestamps.
#[derive(Debug)]
struct FileFrames {
    files: Vec<(f64, PathBuf)>,
    size: (usize, usize),
    next: usize,
}

impl FileFrames {
    fn new(files: Vec<(f64, PathBuf)>, name: &Path) -> Result<Self, CaptureError> {
        let first = files
            .first()
            .ok_or_else(|| CaptureError::Empty(name.display().to_string()))?;
        let img = tum::read_rgb(&first.1)?;
        Ok(Self {
            size: (img.width, img.height),
            files,
            next: 0,
        })
    }

    fn next_frame(&mut self, dst: &mut [u8]) -> Result<Option<FrameMeta>, CaptureError> {
        let (w, h) = self.size;
        check_dst(dst, w, h)?;
        let Some((t, path)) = self.files.get(self.next) else {
            return Ok(None);
        };
        // A bad file is passed: the next call reads the one after it.
        let seq = self.next as u64;
        self.next += 1;
        let img = tum::read_rgb(path).map_err(CaptureError::UnreadableFrame)?;
        if (img.width, img.height) != (w, h) {
            return Err(CaptureError::SizeChanged {
                path: path.clone(),
                got_w: img.width,
                got_h: img.height,
                w,
                h,
            });
        }
        dst.copy_from_slice(&img.data);
        Ok(Some(FrameMeta {
            seq,
            timestamp_s: *t,
        }))
    }
}

/// PNG images of a folder, in file-name order, at 30 frames per second.
#[derive(Debug)]
pub struct ImageFolder(FileFrames);

impl ImageFolder {
    /// Lists `dir`'s `.png` files (other files are ignored).
    pub fn open(dir: &Path) -> Result<Self, CaptureError> {
        let io = |source| CaptureError::Io {
            path: dir.to_path_buf(),
            source,
        };
        let mut names: Vec<PathBuf> = std::fs::read_dir(dir)
            .map_err(io)?
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("png")))
            .collect();
        names.sort();
        let files = names
            .into_iter()
            .enumerate()
            .map(|(k, p)| (k as f64 / 30.0, p))
            .collect();
        Ok(Self(FileFrames::new(files, dir)?))
    }
}

impl FrameSource for ImageFolder {
    fn frame_size(&self) -> (usize, usize) {
        self.0.size
    }
    fn next_frame(&mut self, dst: &mut [u8]) -> Result<Option<FrameMeta>, CaptureError> {
        self.0.next_frame(dst)
    }
    fn total_frames(&self) -> Option<usize> {
        Some(self.0.files.len())
    }
}

/// The colour frames of a TUM RGB-D sequence.
#[derive(Debug)]
pub struct TumSource(FileFrames);

impl TumSource {
    /// Reads `dir/rgb.txt` and nothing else of the sequence.
    pub fn open(dir: &Path) -> Result<Self, CaptureError> {
        let list = dir.join("rgb.txt");
        let text = std::fs::read_to_string(&list).map_err(|source| CaptureError::Io {
            path: list.clone(),
            source,
        })?;
        let files = tum::parse_file_list(&text, &list)?
            .into_iter()
            .map(|(t, name)| (t, dir.join(name)))
            .collect();
        Ok(Self(FileFrames::new(files, dir)?))
    }
}

impl FrameSource for TumSource {
    fn frame_size(&self) -> (usize, usize) {
        self.0.size
    }
    fn next_frame(&mut self, dst: &mut [u8]) -> Result<Option<FrameMeta>, CaptureError> {
        self.0.next_frame(dst)
    }
    fn total_frames(&self) -> Option<usize> {
        Some(self.0.files.len())
    }
}
