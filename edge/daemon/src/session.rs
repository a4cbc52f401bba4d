//! One tracking session, what `rvipe run` and `rvipe backend` both drive: the tracker
//! (each frame tracked to the end, or its keyframe work on the mapping thread), the
//! fused map, `trajectory.txt` and `intrinsics.json` after every keyframe, the end of
//! the run, and the report's sections that come from them.

use crate::config::{IntrinsicsSeed, seed_intrinsics};
use crate::mapping::MapBuilder;
use crate::outputs::{TrajectoryWriter, finish_outputs, write_intrinsics};
use crate::report::{
    DynamicSummary, IntrinsicsSource, MapSummary, MappingThread, PcaSummary, Report, Tracking,
    ViewerSummary,
};
use crate::stages::SplitStats;
use crate::stages::mapper::{FrameOutcome, MapperLimits, ThreadedMapper};
use crate::viewer::{FramePixels, FrameView, Viewer};
use anyhow::{Context, Result, anyhow};
use rvipe_ipc::clock::monotonic_ns;
use rvipe_slam::map::VoxelMap;
use rvipe_slam::tracker::{BaBudget, Frame, Pixels, Tracker, TrackerConfig};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex, MutexGuard};
use std::time::Instant;

/// What a session is made of.
#[derive(Debug, Clone)]
pub struct SessionOptions {
    /// Output folder (claimed by the caller).
    pub out: PathBuf,
    /// Tracker parameters, the kernel set.
    pub tracker: TrackerConfig,
    /// Map voxel side (map units); none: a fraction of the first keyframe's depth.
    pub voxel: Option<f64>,
    /// The most voxels the map keeps.
    pub map_max_voxels: usize,
    /// Save the map after this many fused keyframes (0: only at the end).
    pub save_every: usize,
    /// What the keyframe features are, for the map's header.
    pub features_label: String,
    /// Time box of each keyframe's BA from the start of its frame, milliseconds (0: none).
    pub ba_budget_ms: f64,
    /// The keyframe work on the mapping thread within these limits; none: every frame
    /// tracked to the end before the next.
    pub mapping: Option<MapperLimits>,
    /// Where the session records for the rerun viewer, if anywhere.
    pub viewer: Option<Viewer>,
    /// Write each retired keyframe's dynamic-region mask into `OUT/masks/`.
    pub debug_masks: bool,
}

/// The viewer gets the map after this many keyframes (and at the end).
const VIEWER_MAP_EVERY: usize = 5;

/// Where the tracker runs.
#[derive(Debug)]
enum Host {
    Inline(Box<Tracker>),
    Threaded(Box<ThreadedMapper>),
}

/// A tracker, its map and its output files, from the first frame to [`Session::finish`].
#[derive(Debug)]
pub struct Session {
    out: PathBuf,
    size: (usize, usize),
    /// `--intrinsics` gave them.
    given: bool,
    seeded: Option<IntrinsicsSeed>,
    /// None only while [`Self::finish`] takes the tracker back from the mapping thread.
    host: Option<Host>,
    builder: Arc<Mutex<MapBuilder>>,
    trajectory: TrajectoryWriter,
    /// `(sequence number, stamp)` of every frame tracked.
    frames: Vec<(u64, f64)>,
    /// The current keyframe's BA deadline, monotonic nanoseconds (read by the budget).
    deadline_ns: Arc<AtomicU64>,
    budget_ns: u64,
    /// Inline keyframe work part by part, and the files and the map after it.
    keyframe_split: SplitStats,
    /// Keyframe-time output updates that failed (logged; the next one writes all again).
    write_failures: usize,
    /// The mapping thread's summary, once it has finished.
    mapping_thread: Option<MappingThread>,
    viewer: Option<Viewer>,
    /// Keyframes proposed and queued so far (what the viewer is told).
    keyframes_seen: usize,
}

impl Session {
    /// A session for `width × height` frames; `seed` (fx, fy, cx, cy, pixels) is an
    /// intrinsics model's estimate, taken unless the options give the intrinsics.
    pub fn new(
        opts: &SessionOptions,
        width: usize,
        height: usize,
        seed: Option<[f64; 4]>,
    ) -> Result<Self> {
        let mut config = opts.tracker;
        let given = config.calibration.intrinsics.is_some();
        let seeded = seed
            .filter(|_| !given)
            .map(|k| seed_intrinsics(&mut config, k, width, height));
        let mut tracker = Tracker::new(config, width, height);
        tracker.set_clock(Some(monotonic_ns));
        let deadline_ns = Arc::new(AtomicU64::new(u64::MAX));
        if opts.ba_budget_ms > 0.0 {
            let deadline = Arc::clone(&deadline_ns);
            tracker.set_ba_budget(Some(BaBudget(Box::new(move || {
                monotonic_ns() >= deadline.load(Ordering::Relaxed)
            }))));
        }
        let mut builder =
            MapBuilder::new(&opts.out, opts.voxel, &opts.features_label, opts.save_every);
        builder.max_voxels = opts.map_max_voxels;
        builder.masks =
            crate::masks::DynamicMasks::new(opts.debug_masks.then(|| opts.out.join("masks")));
        let builder = Arc::new(Mutex::new(builder));
        let host = match opts.mapping {
            Some(limits) => Host::Threaded(Box::new(ThreadedMapper::spawn(
                tracker,
                (width, height),
                limits,
                Arc::clone(&builder),
                opts.out.clone(),
                (Arc::clone(&deadline_ns), opts.ba_budget_ms),
            )?)),
            None => Host::Inline(Box::new(tracker)),
        };
        Ok(Self {
            out: opts.out.clone(),
            size: (width, height),
            given,
            seeded,
            host: Some(host),
            builder,
            trajectory: TrajectoryWriter::default(),
            frames: Vec::new(),
            deadline_ns,
            budget_ns: (opts.ba_budget_ms * 1e6) as u64,
            keyframe_split: SplitStats::default(),
            write_failures: 0,
            mapping_thread: None,
            viewer: opts.viewer.clone(),
            keyframes_seen: 0,
        })
    }

    /// The frame size the session was made for.
    pub fn size(&self) -> (usize, usize) {
        self.size
    }

    /// Frames tracked so far.
    pub fn frames(&self) -> usize {
        self.frames.len()
    }

    /// Keyframe-time output updates that failed so far.
    pub fn write_failures(&self) -> usize {
        self.write_failures
    }

    /// The tracker, where it runs on this thread (inline, or after [`Self::finish`]).
    pub fn tracker(&self) -> Option<&Tracker> {
        match &self.host {
            Some(Host::Inline(t)) => Some(t),
            _ => None,
        }
    }

    /// The mapping thread, while it runs.
    pub fn mapper(&self) -> Option<&ThreadedMapper> {
        match &self.host {
            Some(Host::Threaded(m)) => Some(m),
            _ => None,
        }
    }

    /// Keyframes so far (inline tracker; none while the mapping thread holds it).
    pub fn keyframes(&self) -> Option<usize> {
        self.tracker().map(Tracker::keyframe_count)
    }

    fn builder(&self) -> Result<MutexGuard<'_, MapBuilder>> {
        self.builder
            .lock()
            .map_err(|_| anyhow!("map builder poisoned"))
    }

    /// `f` of the fused map so far (none before the first keyframe leaves the window).
    pub fn with_map<R>(&self, f: impl FnOnce(Option<&VoxelMap>) -> R) -> R {
        match self.builder.lock() {
            Ok(b) => f(b.map()),
            Err(_) => f(None),
        }
    }

    /// Tracks frame `seq`. Inline, a keyframe brings its window work, the trajectory and
    /// intrinsics files (a failed write is counted and logged, the frame still counts)
    /// and the retired keyframes fused into the map; with the mapping thread all of that
    /// happens there.
    pub fn frame(&mut self, seq: u64, frame: Frame) -> Result<FrameOutcome> {
        let timestamp_s = frame.timestamp_s;
        let started = Instant::now();
        let pixels = match frame.pixels {
            Pixels::Rgb(rgb) => FramePixels::Rgb(rgb),
            Pixels::Intensity { intensity, .. } => FramePixels::Intensity(intensity),
        };
        let host = self.host.as_mut().context("the session has ended")?;
        let outcome = match host {
            Host::Threaded(mapper) => mapper.frame(frame)?,
            Host::Inline(tracker) => {
                self.deadline_ns.store(
                    monotonic_ns().saturating_add(self.budget_ns),
                    Ordering::Relaxed,
                );
                let result = tracker.process(frame)?;
                if result.keyframe
                    && let Some(split) = tracker.keyframe_split()
                {
                    self.keyframe_split.push(&split);
                }
                let t0 = Instant::now();
                if result.keyframe {
                    let (w, h) = self.size;
                    let written = self
                        .trajectory
                        .update(&self.out, tracker)
                        .and_then(|_| write_intrinsics(&self.out, tracker, w, h));
                    if let Err(e) = written {
                        // A full disk: the files keep their last complete versions.
                        self.write_failures += 1;
                        tracing::warn!(
                            "outputs not updated ({e:#}); {} failures",
                            self.write_failures
                        );
                    }
                }
                let t1 = Instant::now();
                self.builder
                    .lock()
                    .map_err(|_| anyhow!("map builder poisoned"))?
                    .fuse_retired(tracker)?;
                if result.keyframe {
                    self.keyframe_split
                        .add("write", (t1 - t0).as_secs_f64() * 1e3);
                    self.keyframe_split
                        .add("fuse", t1.elapsed().as_secs_f64() * 1e3);
                }
                FrameOutcome {
                    result,
                    world_from_camera: tracker.latest_pose().map(|p| p.world_from_camera),
                    intrinsics: Some(tracker.intrinsics()),
                    keyframe_number: result.keyframe.then(|| tracker.keyframe_count() - 1),
                }
            }
        };
        self.frames.push((seq, timestamp_s));
        if let Some(n) = outcome.keyframe_number {
            self.keyframes_seen = n + 1;
        }
        if let Some(viewer) = self.viewer.as_mut() {
            let keyframe = outcome.keyframe_number.is_some();
            viewer.frame(&FrameView {
                seq,
                timestamp_s,
                // The first keyframe is the world's origin, before it is committed too.
                world_from_camera: outcome.world_from_camera.or_else(|| {
                    (outcome.keyframe_number == Some(0)).then(rvipe_calib::Se3::identity)
                }),
                intrinsics: outcome.intrinsics,
                size: self.size,
                keyframes: self.keyframes_seen,
                track_ms: started.elapsed().as_secs_f64() * 1e3,
                keyframe_pixels: keyframe.then_some(pixels),
            });
            if keyframe && self.keyframes_seen.is_multiple_of(VIEWER_MAP_EVERY) {
                record_map(viewer, &self.builder);
            }
        }
        Ok(outcome)
    }

    /// Whether the mapping thread has ended (only by a panic before [`Self::finish`]).
    pub fn mapper_is_gone(&self) -> bool {
        self.mapper().is_some_and(ThreadedMapper::is_gone)
    }

    /// Ends the session: everything queued committed, the window solved and retired into
    /// the map, every output written (see [`finish_outputs`]; `input` names a `sim:`
    /// input's ground truth). Returns how many keyframes.
    pub fn finish(&mut self, input: Option<&str>) -> Result<usize> {
        let host = self.host.take().context("the session has ended")?;
        let mut tracker = match host {
            Host::Inline(t) => t,
            Host::Threaded(m) => {
                let (shared, dropped, deferred, max_depth, limits) = (
                    Arc::clone(&m.shared),
                    m.dropped,
                    m.deferred,
                    m.max_depth,
                    m.limits(),
                );
                // Everything queued is committed first.
                let tracker = m.finish()?;
                self.mapping_thread = Some(MappingThread {
                    queue: limits.queue,
                    keyframes_in_flight: limits.keyframes_in_flight,
                    max_queue_depth: max_depth,
                    dropped_frames: dropped,
                    deferred_keyframes: deferred,
                    errors: shared.errors.load(Ordering::Relaxed),
                    keyframe_work: shared.keyframe_ms.lock().map(|r| r.summary()).ok(),
                    keyframe_split: shared.keyframe_split.lock().map(|s| s.summary()).ok(),
                });
                Box::new(tracker)
            }
        };
        let finished = match self.builder.lock() {
            Ok(mut b) => finish_outputs(
                &self.out,
                &mut tracker,
                Some(&mut b),
                input,
                &self.frames,
                self.size,
            ),
            Err(_) => Err(anyhow!("map builder poisoned")),
        };
        self.host = Some(Host::Inline(tracker));
        if let Some(viewer) = self.viewer.as_mut() {
            record_map(viewer, &self.builder);
            viewer.trajectories(&self.out);
            viewer.flush();
        }
        finished
    }

    /// Whether the warm-up has run (false while the mapping thread holds the tracker).
    pub fn initialised(&self) -> bool {
        self.tracker().is_some_and(Tracker::initialised)
    }

    /// `report` with the sections the session knows filled in: where the intrinsics came
    /// from, the tracker's counters, PCA and map, the keyframe work part by part and the
    /// mapping thread.
    pub fn fill_report(&self, report: Report) -> Report {
        let tracker = self.tracker();
        let map = self
            .builder()
            .ok()
            .and_then(|b| b.map().map(|m| MapSummary::of(m, &b)));
        let threshold = tracker.map_or(0.0, |t| t.dynamic_threshold_px());
        let dynamic = self
            .builder()
            .ok()
            .and_then(|b| DynamicSummary::of(&b.masks, threshold));
        let mut report = Report {
            intrinsics: IntrinsicsSource {
                given: self.given,
                seeded_fov_deg: self.seeded.map(|s| s.fov_deg),
                seeded_principal_point: self.seeded.and_then(|s| s.principal_point),
                focal_sweep: tracker.and_then(|t| t.focal_sweep().cloned()),
            },
            tracking: tracker.map(Tracking::of),
            pca: tracker.and_then(|t| t.pca().map(PcaSummary::of)),
            map,
            dynamic,
            mapping_thread: self.mapping_thread.clone(),
            viewer: self.viewer.as_ref().map(|v| ViewerSummary {
                recording: v.label().to_string(),
                errors: v.errors(),
            }),
            ..report
        };
        report.intake.write_failures += self.write_failures;
        if tracker.is_some() && self.mapping_thread.is_none() {
            report.latency.keyframe_split = Some(self.keyframe_split.summary());
        }
        report
    }
}

/// The fused map so far into the viewer (nothing before the first keyframe is fused).
fn record_map(viewer: &mut Viewer, builder: &Mutex<MapBuilder>) {
    if let Ok(b) = builder.lock()
        && let Some(map) = b.map()
    {
        viewer.map(map);
    }
}
