//! The backend's mapping thread: the keyframe work (flow refresh, BA, the frames'
//! second edges, fusing retired keyframes, writing the trajectory) off the frame path.
//!
//! The frame path measures each frame against a copy of the newest keyframe
//! ([`KeyframeSnapshot`]) and has its pose at once; the measured frame goes to the
//! mapping thread through a bounded queue ([`MAPPER_QUEUE`] frames), which commits the
//! frames in order and hands back a new snapshot after every keyframe. Once a frame
//! proposes a keyframe, the frames after it are measured against that frame
//! ([`FrameFront::accept`]: its measured pose, the last keyframe's disparity) until
//! the committed keyframe's snapshot comes back ([`FrameFront::adopt`]), so tracking goes on
//! however long the keyframe work takes (the warm-up solve: seconds).
//!
//! Where the keyframe work cannot keep up with the camera, keyframes give way, not
//! frames: after the warm-up, a proposal made while [`KEYFRAMES_IN_FLIGHT`] are queued
//! or being committed is committed as a plain frame (counted as `deferred_keyframes`)
//! unless its flow reached [`DEFER_UP_TO_FLOW`] × `keyframes.flow`, and the next frame
//! proposes again, so the keyframe rate falls towards what the mapping thread
//! sustains. A frame that still finds the queue full keeps its published pose but is
//! not committed (counted as `dropped_frames`: it is missing from `trajectory.txt`); a
//! keyframe proposal that finds it full is withdrawn.

use super::{Recent, SplitStats};
use crate::mapping::MapBuilder;
use crate::outputs::{TrajectoryWriter, write_intrinsics};
use anyhow::{Context, Result, anyhow};
use rvipe_calib::{Pinhole, Se3};
use rvipe_ipc::clock::monotonic_ns;
use rvipe_slam::pool::SparePool;
use rvipe_slam::tracker::{
    DepthFn, DepthPriorKind, FeatureFn, Frame, FrameBuffers, FrameFront, FrameResult, GRID_CELL_PX,
    KeyframeSnapshot, Measurement, Pixels, Tracker, cell_colours,
};
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Receiver, SyncSender, TryRecvError, TrySendError};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// Frames the mapping thread may be behind the frame path (about 17 s at 30 FPS: the
/// warm-up solve, the longest keyframe work, takes 4–9 s here).
pub const MAPPER_QUEUE: usize = 512;
/// Keyframe proposals queued or being committed at most; one more is deferred.
pub const KEYFRAMES_IN_FLIGHT: usize = 2;
/// A proposal whose mean flow reaches this many times the tracker's `keyframes.flow` is
/// never deferred: frames measured against an ever older keyframe would lose track.
pub const DEFER_UP_TO_FLOW: f32 = 2.0;

/// Queued frames past this many go without their pyramid (about 5 MB at 640×480):
/// only their edge from the keyframe they were measured against is kept, about 0.1 MB.
pub const QUEUED_PYRAMIDS: u64 = 16;
/// Frame buffers the frame path keeps for reuse at most: as many as the queue holds with
/// their pyramids, and a few. Those a deep queue left behind go once it has stayed
/// shallow for [`rvipe_slam::pool::TRIM_PERIODS`] keyframes, back to the system (buffers
/// this large are mapped on their own: [`crate::memory::pin_mmap_threshold`]).
const SPARE_BUFFERS: usize = QUEUED_PYRAMIDS as usize + 4;
/// The mapping thread's and the BA pool's nice value: the frame path (and the capture
/// and inference processes) come first on a shared CPU.
pub const MAPPER_NICE: i32 = 10;
/// How long the frame path waits for the first keyframe's snapshot.
const FIRST_SNAPSHOT: Duration = Duration::from_secs(10);

/// How far the mapping thread may fall behind the frame path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct MapperLimits {
    /// Frames queued at most ([`MAPPER_QUEUE`] in the backend).
    pub queue: usize,
    /// Keyframe proposals queued or being committed at most ([`KEYFRAMES_IN_FLIGHT`]);
    /// `usize::MAX`: no limit.
    pub keyframes_in_flight: usize,
}

impl Default for MapperLimits {
    fn default() -> Self {
        Self {
            queue: MAPPER_QUEUE,
            keyframes_in_flight: KEYFRAMES_IN_FLIGHT,
        }
    }
}

/// A measured frame with what a keyframe needs.
struct Job {
    m: Measurement,
    /// Mean RGB per cell (filled for keyframe proposals only).
    colours: Vec<[u8; 3]>,
    /// Features and their dimension, or why there are none (keyframe proposals with a
    /// feature source only).
    features: Option<Result<(Vec<f32>, usize), String>>,
    /// The depth prediction and its kind, or why there is none (keyframe proposals with
    /// a depth source only).
    depth: Option<Result<(Vec<f32>, DepthPriorKind), String>>,
}

enum Reply {
    Buffers(FrameBuffers),
    Snapshot(Box<KeyframeSnapshot>),
}

/// What both threads see.
#[derive(Debug, Default)]
pub struct MapperShared {
    /// Frames the mapping thread is done with (committed, or failed and counted).
    pub committed: AtomicU64,
    /// Frames whose commit failed (logged).
    pub errors: AtomicU64,
    /// Milliseconds each keyframe's commit took on the mapping thread.
    pub keyframe_ms: Mutex<Recent>,
    /// The same, part by part: the tracker's parts, then `write` (the trajectory
    /// files) and `fuse` (retired keyframes into the map).
    pub keyframe_split: Mutex<SplitStats>,
}

/// What one frame gave on the frame path.
#[derive(Debug, Clone, Copy)]
pub struct FrameOutcome {
    /// Keyframe proposal, flow, cells, state.
    pub result: FrameResult,
    /// The frame's pose, else the newest keyframe's (as it was copied).
    pub world_from_camera: Option<Se3>,
    /// The intrinsics the frame was measured with, pixels of the input frames.
    pub intrinsics: Option<Pinhole>,
    /// The keyframe number it becomes, for a keyframe proposal.
    pub keyframe_number: Option<usize>,
}

/// The frame path's side of the mapping thread.
pub struct ThreadedMapper {
    front: FrameFront,
    jobs: Option<SyncSender<Job>>,
    replies: Receiver<Reply>,
    spare: SparePool<FrameBuffers>,
    worker: Option<JoinHandle<Tracker>>,
    /// Counters shared with the mapping thread.
    pub shared: Arc<MapperShared>,
    /// Frames measured but not committed: the queue was full.
    pub dropped: u64,
    /// Keyframe proposals committed as plain frames: too many keyframes in flight.
    pub deferred: u64,
    sent: u64,
    /// The deepest the queue was seen.
    pub max_depth: u64,
    size: (usize, usize, usize),
    limits: MapperLimits,
    /// Whether a committed keyframe came back after the warm-up solve (before it,
    /// no proposal is deferred: the frames have no pose to hold them).
    warmed_up: bool,
}

impl std::fmt::Debug for ThreadedMapper {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ThreadedMapper")
            .field("keyframe", &self.front.keyframe().map(|k| k.number))
            .field("dropped", &self.dropped)
            .finish_non_exhaustive()
    }
}

impl ThreadedMapper {
    /// Frames queued or being committed (the channel holds no more than this).
    pub fn depth(&self) -> u64 {
        self.sent - self.shared.committed.load(Ordering::Relaxed)
    }

    /// Starts the mapping thread with `tracker` (fresh: no frame committed yet) for
    /// `width × height` frames within `limits`, which fuses into `builder`, writes the
    /// trajectory into `out` after every keyframe and sets `deadline_ns` (what the
    /// tracker's BA budget reads) from `budget_ms` before each commit.
    pub fn spawn(
        tracker: Tracker,
        (width, height): (usize, usize),
        limits: MapperLimits,
        builder: Arc<Mutex<MapBuilder>>,
        out: PathBuf,
        (deadline_ns, budget_ms): (Arc<AtomicU64>, f64),
    ) -> Result<Self> {
        let front = FrameFront::new(tracker.config());
        let levels = tracker.config().flow.levels;
        let (jobs, queue) = std::sync::mpsc::sync_channel::<Job>(limits.queue);
        let (reply, replies) = std::sync::mpsc::channel();
        let shared = Arc::new(MapperShared::default());
        let inside = Arc::clone(&shared);
        let worker = std::thread::Builder::new()
            .name("rvipe-mapper".into())
            .spawn(move || {
                lower_priority();
                let mut tracker = tracker;
                tracker.set_clock(Some(monotonic_ns));
                let budget_ns = (budget_ms * 1e6) as u64;
                let mut trajectory = TrajectoryWriter::default();
                while let Ok(job) = queue.recv() {
                    deadline_ns.store(monotonic_ns().saturating_add(budget_ns), Ordering::Relaxed);
                    let t0 = Instant::now();
                    match commit(&mut tracker, job) {
                        Ok((result, back)) => {
                            // A gone frame path only means the run is ending.
                            let _ = reply.send(Reply::Buffers(back));
                            inside.committed.fetch_add(1, Ordering::Relaxed);
                            if result.keyframe {
                                if let Some(s) = tracker.keyframe_snapshot() {
                                    let _ = reply.send(Reply::Snapshot(Box::new(s)));
                                }
                                let t1 = Instant::now();
                                let written = trajectory
                                    .update(&out, &tracker)
                                    .and_then(|_| write_intrinsics(&out, &tracker, width, height));
                                let t2 = Instant::now();
                                let fused = fuse(&mut tracker, &builder);
                                for e in [written, fused].into_iter().filter_map(Result::err) {
                                    inside.errors.fetch_add(1, Ordering::Relaxed);
                                    tracing::warn!("backend: mapper: {e:#}");
                                }
                                if let (Some(split), Ok(mut s)) =
                                    (tracker.keyframe_split(), inside.keyframe_split.lock())
                                {
                                    s.push(&split);
                                    s.add("write", (t2 - t1).as_secs_f64() * 1e3);
                                    s.add("fuse", t2.elapsed().as_secs_f64() * 1e3);
                                }
                                if let Ok(mut ms) = inside.keyframe_ms.lock() {
                                    ms.push(t0.elapsed().as_secs_f64() * 1e3);
                                }
                            }
                        }
                        Err(e) => {
                            inside.committed.fetch_add(1, Ordering::Relaxed);
                            inside.errors.fetch_add(1, Ordering::Relaxed);
                            tracing::warn!("backend: mapper: frame not committed: {e}");
                        }
                    }
                }
                tracker
            })
            .context("cannot start the mapping thread")?;
        Ok(Self {
            front,
            jobs: Some(jobs),
            replies,
            spare: SparePool::new(SPARE_BUFFERS),
            worker: Some(worker),
            shared,
            dropped: 0,
            deferred: 0,
            sent: 0,
            max_depth: 0,
            size: (width, height, levels),
            limits,
            warmed_up: false,
        })
    }

    fn take_reply(&mut self, reply: Reply) {
        match reply {
            Reply::Buffers(b) => self.spare.give(b),
            Reply::Snapshot(s) => {
                self.warmed_up |= s.initialised;
                self.front.adopt(*s);
                // A keyframe is a period of the spare pool: buffers a deep queue left
                // behind go once the queue has stayed shallow for a few keyframes.
                self.spare.trim(4);
            }
        }
    }

    /// Measures one frame and queues it for the mapping thread; its colours, features
    /// and depth prior are asked for (on this thread) only when it proposes a keyframe.
    pub fn frame(&mut self, frame: Frame) -> Result<FrameOutcome> {
        let Frame {
            pixels,
            timestamp_s,
            features,
            depth: depth_prior,
        } = frame;
        loop {
            match self.replies.try_recv() {
                Ok(r) => self.take_reply(r),
                Err(TryRecvError::Empty) => break,
                Err(TryRecvError::Disconnected) => {
                    return Err(anyhow!("the mapping thread is gone"));
                }
            }
        }
        let (w, h, levels) = self.size;
        let mut buffers = self.spare.take_or_default();
        match &pixels {
            Pixels::Rgb(rgb) => buffers.pyramid_mut().build(rgb, w, h, levels)?,
            Pixels::Intensity { intensity, .. } => buffers
                .pyramid_mut()
                .build_from_intensity(intensity, w, h, levels)?,
        }
        // The first keyframe has no work behind it: its snapshot is on the way.
        let deadline = Instant::now() + FIRST_SNAPSHOT;
        while self.front.needs_keyframe() {
            let left = deadline.saturating_duration_since(Instant::now());
            let r = self
                .replies
                .recv_timeout(left)
                .map_err(|_| anyhow!("no first keyframe from the mapping thread"))?;
            self.take_reply(r);
        }
        let mut m = self.front.measure(buffers, timestamp_s)?;
        if self.warmed_up
            && self
                .front
                .defer_if_busy(&mut m, self.limits.keyframes_in_flight, DEFER_UP_TO_FLOW)
        {
            self.deferred += 1;
        }
        let result = m.result();
        let newest = self.front.keyframe();
        let world_from_camera = m
            .world_from_camera()
            .or_else(|| newest.map(|s| s.camera_from_world.inverse()));
        let intrinsics = newest.map(|s| s.intrinsics.scaled(GRID_CELL_PX));
        let number = newest.map_or(0, |s| s.number + 1);
        let keyframe_number = result.keyframe.then_some(number);
        let depth = self.depth();
        self.max_depth = self.max_depth.max(depth);
        if depth >= self.limits.queue as u64 {
            self.dropped += 1;
            self.front.withdraw(&m);
            return Ok(FrameOutcome {
                result: FrameResult {
                    keyframe: false,
                    ..result
                },
                world_from_camera,
                intrinsics,
                keyframe_number: None,
            });
        }
        if depth >= QUEUED_PYRAMIDS
            && let Some(p) = m.release_pyramid()
        {
            self.spare.give(FrameBuffers::from_pyramid(p));
        }
        // From the next frame on, measured against the proposal, if it is one.
        self.front.accept(&m);
        let job = if result.keyframe {
            Job {
                colours: match pixels {
                    Pixels::Rgb(rgb) => cell_colours(rgb, w, h),
                    Pixels::Intensity { colours, .. } => colours(),
                },
                features: features.map(computed_features),
                depth: depth_prior.map(computed_depth),
                m,
            }
        } else {
            Job {
                colours: Vec::new(),
                features: None,
                depth: None,
                m,
            }
        };
        let jobs = self.jobs.as_ref().context("mapper finished")?;
        jobs.try_send(job).map_err(|e| match e {
            TrySendError::Full(_) => anyhow!("the mapping queue is full past its count"),
            TrySendError::Disconnected(_) => anyhow!("the mapping thread is gone"),
        })?;
        self.sent += 1;
        Ok(FrameOutcome {
            result,
            world_from_camera,
            intrinsics,
            keyframe_number,
        })
    }

    /// How far it may fall behind.
    pub fn limits(&self) -> MapperLimits {
        self.limits
    }

    /// Whether the mapping thread has ended (it only does when the queue closes, or by
    /// a panic).
    pub fn is_gone(&self) -> bool {
        self.worker.as_ref().is_none_or(|w| w.is_finished())
    }

    /// Lets the mapping thread commit everything queued and returns its tracker.
    pub fn finish(self) -> Result<Tracker> {
        let Self {
            jobs,
            replies,
            worker,
            ..
        } = self;
        // Nobody reads the replies any more: their buffers are freed as they come.
        drop(replies);
        drop(jobs);
        let worker = worker.context("mapper finished")?;
        worker
            .join()
            .map_err(|_| anyhow!("the mapping thread panicked"))
    }
}

/// A keyframe proposal's features, computed on the frame path.
fn computed_features(f: FeatureFn) -> Result<(Vec<f32>, usize), String> {
    let mut values = Vec::new();
    let dim = f(&mut values)?;
    Ok((values, dim))
}

/// A keyframe proposal's depth prediction, computed on the frame path.
fn computed_depth(d: DepthFn) -> Result<(Vec<f32>, DepthPriorKind), String> {
    let mut values = Vec::new();
    let kind = d(&mut values)?;
    Ok((values, kind))
}

/// Commits one queued frame: the tracker asks for what the frame path computed.
fn commit(
    tracker: &mut Tracker,
    job: Job,
) -> Result<(FrameResult, FrameBuffers), rvipe_slam::tracker::TrackError> {
    let mut colours = Some(job.colours);
    let mut cell_colours = || colours.take().unwrap_or_default();
    let mut copy_features = job.features.map(|computed| {
        let mut computed = Some(computed);
        move |out: &mut Vec<f32>| {
            let (values, dim) = computed.take().unwrap_or(Ok((Vec::new(), 0)))?;
            *out = values;
            Ok(dim)
        }
    });
    let mut copy_depth = job.depth.map(|computed| {
        let mut computed = Some(computed);
        move |out: &mut Vec<f32>| {
            let (values, kind) = computed
                .take()
                .unwrap_or_else(|| Err("asked twice".to_string()))?;
            *out = values;
            Ok(kind)
        }
    });
    let features = copy_features.as_mut().map(|c| c as FeatureFn);
    let depth = copy_depth.as_mut().map(|c| c as DepthFn);
    tracker.commit(job.m, &mut cell_colours, features, depth)
}

/// The retired keyframes fused into the map.
fn fuse(tracker: &mut Tracker, builder: &Mutex<MapBuilder>) -> Result<()> {
    let mut b = builder
        .lock()
        .map_err(|_| anyhow!("map builder poisoned"))?;
    b.fuse_retired(tracker)
}

/// Lowers the calling thread's priority to [`MAPPER_NICE`] (logged where refused).
pub fn lower_priority() {
    let tid = rustix::thread::gettid();
    if let Err(e) = rustix::process::setpriority_process(Some(tid), MAPPER_NICE) {
        tracing::warn!("backend: cannot lower the mapping thread's priority: {e}");
    }
}

/// Makes rayon's global pool (where the BA and the flow refresh run) run at
/// [`MAPPER_NICE`]; before anything used it, else it stays as it is (logged).
pub fn lower_pool_priority() {
    let built = rayon::ThreadPoolBuilder::new()
        .start_handler(|_| lower_priority())
        .build_global();
    if let Err(e) = built {
        tracing::warn!("backend: the BA pool keeps its priority: {e}");
    }
}

#[cfg(test)]
#[path = "mapper_tests.rs"]
mod tests;
