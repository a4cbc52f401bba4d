//! `rvipe backend`: takes features in order from `{prefix}/features`, tracks, fuses the
//! map, publishes a pose per frame on `{prefix}/poses`, answers queries on
//! `{prefix}/query`, and writes its trajectory after every keyframe (atomic renames: a
//! crash loses nothing already estimated). Until full-rate poses land, a non-keyframe's
//! published pose is its reference keyframe's (marked `keyframe: -1`).

use super::notify::Notifier;
use super::{Meter, too_old};
use crate::features::{DESCRIPTOR_LABEL, ORACLE_LABEL};
use crate::grounding::LiveAnswerer;
use crate::mapping::MapBuilder;
use crate::outputs::{write_groundtruth, write_intrinsics, write_report, write_trajectories};
use anyhow::{Context, Result};
use rvipe_ipc::clock::monotonic_ns;
use rvipe_ipc::query::QueryServer;
use rvipe_ipc::shm::{ShmFeaturesSubscriber, ShmMessagePublisher, ShmNode, SliceServiceConfig};
use rvipe_ipc::{
    FeaturesHeader, FeaturesSubscriber, MessagePublisher, PoseMessage, StatsMessage,
    feature_source, feature_status, tracking_state,
};
use rvipe_slam::kernel::Kernel;
use rvipe_slam::tracker::{BaBudget, Tracker, TrackerConfig, TrackingState};
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

/// What `rvipe backend` takes.
#[derive(Debug, Clone)]
pub struct BackendOptions {
    /// Service prefix.
    pub prefix: String,
    /// Output folder (created).
    pub out: PathBuf,
    /// Robust kernel name.
    pub kernel: String,
    /// Tracker parameters (the kernel is set from `kernel`).
    pub tracker: TrackerConfig,
    /// Map voxel side; by default a fraction of the first keyframe's depth.
    pub voxel: Option<f64>,
    /// Save the map after this many fused keyframes (0: only at the end).
    pub save_every: usize,
    /// Features older than this at intake are skipped, milliseconds (0: never).
    pub max_age_ms: f64,
    /// The capture's input, for `groundtruth.txt` of `sim:` inputs.
    pub input: Option<String>,
    /// `models.toml` for the text side of live queries.
    pub models: Option<PathBuf>,
    /// Stop after this many processed frames.
    pub frames: Option<usize>,
    /// Stop after this many seconds without input, once input was seen (0: never).
    pub idle_exit_s: f64,
    /// Time box of each keyframe's BA from the start of its processing, milliseconds
    /// (0: none); see [`rvipe_slam::tracker::BaBudget`].
    pub ba_budget_ms: f64,
}

fn label_of(source: u32) -> &'static str {
    match source {
        feature_source::DESCRIPTOR => DESCRIPTOR_LABEL,
        feature_source::ORACLE => ORACLE_LABEL,
        feature_source::MODEL => "model: named by the inference stage's manifest",
        _ => "none",
    }
}

/// The backend's work on one features message at a time, over any transport.
#[derive(Debug)]
pub struct Backend {
    opts: BackendOptions,
    kernel: Kernel,
    tracker: Option<Tracker>,
    size: (u32, u32),
    builder: Option<MapBuilder>,
    /// `(seq, timestamp)` of every processed frame.
    frames: Vec<(u64, f64)>,
    last_seq: Option<u64>,
    feature_failures_in: u64,
    rejected_local: u64,
    /// The current frame's BA deadline, monotonic nanoseconds (read by the tracker's budget).
    deadline_ns: Arc<AtomicU64>,
    /// Counters and latencies.
    pub meter: Meter,
}

impl Backend {
    /// A backend writing into `opts.out` (created).
    pub fn new(opts: BackendOptions) -> Result<Self> {
        let kernel = Kernel::parse(&opts.kernel).with_context(|| {
            format!(
                "unknown kernel '{}' (off, l2, huber, ark, ark-cauchy)",
                opts.kernel
            )
        })?;
        std::fs::create_dir_all(&opts.out)
            .with_context(|| format!("cannot create output folder {}", opts.out.display()))?;
        Ok(Self {
            opts,
            kernel,
            tracker: None,
            size: (0, 0),
            builder: None,
            frames: Vec::new(),
            last_seq: None,
            feature_failures_in: 0,
            rejected_local: 0,
            deadline_ns: Arc::new(AtomicU64::new(u64::MAX)),
            meter: Meter::new("backend"),
        })
    }

    /// Frames processed so far.
    pub fn processed(&self) -> usize {
        self.frames.len()
    }

    /// The fused map so far.
    pub fn map(&self) -> Option<&rvipe_slam::map::VoxelMap> {
        self.builder.as_ref().and_then(|b| b.map())
    }

    /// Processes the oldest queued message on `features`, publishing its pose on
    /// `poses`; returns whether one was processed.
    pub fn step(
        &mut self,
        features: &mut dyn FeaturesSubscriber,
        poses: &mut dyn MessagePublisher<PoseMessage>,
    ) -> Result<bool> {
        let mut result = Ok(false);
        features.next(&mut |h, payload| result = self.message(h, payload, poses))?;
        self.meter.counts().rejected = features.rejected() + self.rejected_local;
        result
    }

    /// One features message.
    pub fn message(
        &mut self,
        h: &FeaturesHeader,
        payload: &[f32],
        poses: &mut dyn MessagePublisher<PoseMessage>,
    ) -> Result<bool> {
        let t0 = Instant::now();
        if self.tracker.is_none() {
            let config = TrackerConfig {
                kernel: self.kernel,
                ..self.opts.tracker
            };
            let mut tracker = Tracker::new(config, h.width as usize, h.height as usize);
            if self.opts.ba_budget_ms > 0.0 {
                let deadline = Arc::clone(&self.deadline_ns);
                tracker.set_ba_budget(Some(BaBudget(Box::new(move || {
                    monotonic_ns() >= deadline.load(Ordering::Relaxed)
                }))));
            }
            self.tracker = Some(tracker);
            self.size = (h.width, h.height);
            self.builder = Some(MapBuilder::new(
                &self.opts.out,
                self.opts.voxel,
                label_of(h.source),
                self.opts.save_every,
            ));
            eprintln!(
                "backend: {}×{} frames, features: {}",
                h.width,
                h.height,
                label_of(h.source)
            );
        }
        let intensity = h.intensity(payload);
        if (h.width, h.height) != self.size || intensity.iter().any(|v| !v.is_finite()) {
            // Another size than the stream started with, or a broken image.
            self.rejected_local += 1;
            return Ok(false);
        }
        if let Some(last) = self.last_seq
            && h.seq > last + 1
        {
            self.meter.counts().dropped += h.seq - last - 1;
        }
        if self.last_seq.is_some_and(|last| h.seq <= last) {
            // A restarted capture starts again at 0: a new stretch of the same stream.
            eprintln!(
                "backend: sequence restarted at {} (after {:?})",
                h.seq, self.last_seq
            );
        }
        self.last_seq = Some(h.seq);
        if too_old(h.capture_time_ns, self.opts.max_age_ms) {
            self.meter.counts().skipped_stale += 1;
            return Ok(false);
        }
        if h.status == feature_status::FAILED {
            self.feature_failures_in += 1;
        }
        let tracker = self.tracker.as_mut().context("tracker")?;
        let budget_ns = (self.opts.ba_budget_ms * 1e6) as u64;
        self.deadline_ns
            .store(monotonic_ns().saturating_add(budget_ns), Ordering::Relaxed);
        let colours = h.colours(payload);
        let mut cell_colours = || {
            colours
                .chunks_exact(3)
                .map(|c| [c[0] as u8, c[1] as u8, c[2] as u8])
                .collect::<Vec<[u8; 3]>>()
        };
        let feats = h.features(payload);
        let dim = h.dim as usize;
        let mut copy = |out: &mut Vec<f32>| {
            out.clear();
            out.extend_from_slice(feats);
            Ok(dim)
        };
        let with =
            (h.status == feature_status::OK).then_some(&mut copy as rvipe_slam::tracker::FeatureFn);
        let result =
            match tracker.process_intensity(intensity, h.timestamp_s, &mut cell_colours, with) {
                Ok(r) => r,
                Err(e) => {
                    self.meter.counts().errors += 1;
                    eprintln!("backend: frame {} not tracked: {e}", h.seq);
                    return Ok(false);
                }
            };
        self.frames.push((h.seq, h.timestamp_s));
        if result.keyframe {
            self.meter.counts().keyframes += 1;
            write_trajectories(&self.opts.out, tracker)?;
            if let Some(b) = self.builder.as_mut() {
                b.fuse_retired(tracker)?;
            }
        }
        let newest = tracker.latest_pose();
        let mut pose = PoseMessage {
            seq: h.seq,
            capture_time_ns: h.capture_time_ns,
            timestamp_s: h.timestamp_s,
            state: tracking_state::INITIALISING,
            keyframe: if result.keyframe {
                tracker.keyframe_count() as i64 - 1
            } else {
                -1
            },
            ..Default::default()
        };
        if let Some(p) = newest {
            let t = p.world_from_camera.translation;
            let q = p.world_from_camera.rotation;
            pose.translation = [t.x, t.y, t.z];
            pose.rotation_xyzw = [q.i, q.j, q.k, q.w];
            // Lost: the pose sent is the last one tracked.
            pose.state = match result.state {
                TrackingState::Initialising => tracking_state::INITIALISING,
                TrackingState::Tracking => tracking_state::TRACKING,
                TrackingState::Lost => tracking_state::LOST,
            };
        }
        poses.send(&pose)?;
        self.meter.processed(
            t0.elapsed().as_secs_f64() * 1e3,
            rvipe_ipc::clock::age_ms(h.capture_time_ns),
        );
        Ok(true)
    }

    /// Retires the window into the map and writes every output; returns the report.
    pub fn finish(&mut self) -> Result<serde_json::Value> {
        let out = self.opts.out.clone();
        let (w, h) = (self.size.0 as usize, self.size.1 as usize);
        let mut keyframes = 0;
        if let Some(tracker) = self.tracker.as_mut() {
            tracker.finish()?;
            if let Some(b) = self.builder.as_mut() {
                b.fuse_retired(tracker)?;
                b.save()?;
            }
            keyframes = write_trajectories(&out, tracker)?;
            write_intrinsics(&out, tracker, w, h)?;
            if let Some(input) = &self.opts.input {
                write_groundtruth(&out, input, w, h, &self.frames)?;
            }
        }
        let s = self.meter.snapshot();
        let map = self.map();
        let report = serde_json::json!({
            "stage": "backend", "prefix": self.opts.prefix, "kernel": self.opts.kernel,
            "frames": self.frames.len(), "keyframes": keyframes,
            "fps": s.processed as f64 / s.uptime_s.max(1e-9),
            "dropped_frames": s.dropped, "skipped_stale": s.skipped_stale,
            "rejected": s.rejected, "errors": s.errors,
            "feature_failures_upstream": self.feature_failures_in,
            "feature_failures": self.tracker.as_ref().map(|t| t.feature_failures()),
            "ba_budget_ms": self.opts.ba_budget_ms,
            "ba_cut_keyframes": self.tracker.as_ref().map(|t| t.ba_cut_keyframes()),
            "map": map.map(|m| serde_json::json!({"voxels": m.len(), "fused_keyframes": m.fused_keyframes()})),
            "latency": self.meter.report(),
            "focal_sweep": self.tracker.as_ref().and_then(|t| t.focal_sweep()),
            "trajectory": "every frame (camera-to-world); keyframes.txt: the keyframes",
        });
        write_report(&out, &report)?;
        Ok(report)
    }
}

/// Runs until SIGTERM (or `frames` / `idle_exit_s`), then writes everything.
pub fn run(opts: BackendOptions) -> Result<serde_json::Value> {
    let node = ShmNode::create("rvipe-backend")?;
    if node.cleaned_dead_nodes > 0 {
        eprintln!(
            "backend: cleaned up after {} dead node(s)",
            node.cleaned_dead_nodes
        );
    }
    let prefix = opts.prefix.clone();
    let (limit, idle_exit) = (opts.frames.unwrap_or(usize::MAX), opts.idle_exit_s);
    let mut answerer = LiveAnswerer::new(opts.models.clone());
    let mut backend = Backend::new(opts)?;
    // Subscribers need no payload size; the queue length must match the publisher's.
    let mut features = ShmFeaturesSubscriber::create(
        &prefix,
        SliceServiceConfig {
            max_len: 0,
            subscriber_buffer: super::infer::FEATURES_QUEUE,
            max_ports: 4,
        },
    )?;
    let mut poses = ShmMessagePublisher::<PoseMessage>::create(&prefix)?;
    let mut stats = ShmMessagePublisher::<StatsMessage>::create(&prefix)?;
    let mut queries = QueryServer::create(&prefix)?;
    let mut notifier = Notifier::from_env();
    notifier.ready("waiting for features");
    // A first report at once: `rvipe stats` (and a supervisor) see the stage is up.
    stats.send(&backend.meter.snapshot())?;
    eprintln!("backend: on {prefix}/features → {prefix}/poses, queries on {prefix}/query");
    let mut last_input = Instant::now();
    while backend.processed() < limit {
        let worked = backend.step(&mut features, &mut poses)?;
        backend.meter.counts().queue_depth = features.queue_depth() as u32;
        if worked {
            last_input = Instant::now();
        }
        queries.serve(&mut |req| answerer.reply(req, backend.map()))?;
        if let Some(s) = backend.meter.due() {
            stats.send(&s)?;
        }
        notifier.alive();
        if idle_exit > 0.0
            && backend.processed() > 0
            && last_input.elapsed().as_secs_f64() > idle_exit
        {
            eprintln!("backend: no input for {idle_exit} s, finishing");
            break;
        }
        if !node.wait(if worked {
            Duration::ZERO
        } else {
            Duration::from_millis(2)
        }) {
            eprintln!("backend: termination requested, draining");
            break;
        }
    }
    notifier.stopping();
    let report = backend.finish()?;
    stats.send(&backend.meter.snapshot())?;
    eprintln!(
        "backend: {} frames ({} keyframes) into {}",
        report["frames"],
        report["keyframes"],
        backend.opts.out.display()
    );
    Ok(report)
}
