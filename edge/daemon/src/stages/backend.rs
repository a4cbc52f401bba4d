//! `rvipe backend`: takes features in order from `{prefix}/features`, tracks, fuses the
//! map, publishes a pose per frame on `{prefix}/poses`, answers queries on
//! `{prefix}/query`, and writes its trajectory after every keyframe (atomic renames: a
//! crash loses nothing already estimated). Each frame's pose is published when it is
//! measured (`keyframe`: the keyframe number it proposes, else −1); the keyframe work
//! runs on the mapping thread ([`super::mapper`]) unless `mapping_thread` is off.

use super::mapper::{MapperLimits, ThreadedMapper};
use super::notify::Notifier;
use super::{Meter, too_old};
use crate::features::{DESCRIPTOR_LABEL, ORACLE_LABEL};
use crate::grounding::LiveAnswerer;
use crate::memory::MemoryTrace;
use crate::out_dir::{Existing, claim};
use crate::outputs::write_report;
use crate::report::{Intake, Latency, Producer, Report};
use crate::session::{Session, SessionOptions};
use crate::viewer::{Viewer, ViewerTarget};
use anyhow::{Context, Result, anyhow};
use rvipe_ipc::query::QueryServer;
use rvipe_ipc::shm::{ShmFeaturesSubscriber, ShmMessagePublisher, ShmNode, SliceServiceConfig};
use rvipe_ipc::{
    FeaturesHeader, FeaturesSubscriber, MessagePublisher, PoseMessage, StatsMessage,
    feature_source, feature_status, tracking_state,
};
use rvipe_slam::kernel::Kernel;
use rvipe_slam::tracker::{FeatureFn, Frame, Pixels, SolveConfig, TrackerConfig, TrackingState};
use std::path::PathBuf;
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
    /// The most voxels the map keeps (`MapConfig::max_voxels`).
    pub map_max_voxels: usize,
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
    /// The keyframe work on its own thread ([`super::mapper`]), so that a frame's pose
    /// never waits for it; else inline, each frame tracked to the end before the next
    /// (the same results as `rvipe run`).
    pub mapping_thread: bool,
    /// Record for the rerun viewer (one recording over every segment).
    pub viewer: Option<ViewerTarget>,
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
    /// Made at the first frame of a segment (its size and intrinsics seed come with it).
    session: Option<Session>,
    last_seq: Option<u64>,
    feature_failures_in: u64,
    rejected_local: u64,
    /// Where the run found in the output folder at start went, if it held one.
    segment_kept: Option<PathBuf>,
    /// New segments started because the capture restarted.
    segments: u64,
    /// Counters and latencies.
    pub meter: Meter,
    /// Resident and allocator memory over the run.
    pub memory: MemoryTrace,
    viewer: Option<Viewer>,
}

impl Backend {
    /// A backend writing into `opts.out` (created).
    pub fn new(opts: BackendOptions) -> Result<Self> {
        let kernel = crate::args::kernel(&opts.kernel).map_err(|e| anyhow!(e))?;
        // A backend restarted on its folder keeps the killed run as a segment.
        let segment_kept = claim(&opts.out, Existing::NewSegment)?;
        let viewer = opts
            .viewer
            .as_ref()
            .map(|t| Viewer::open(&t.claim(Existing::NewSegment)?, "rvipe backend"))
            .transpose()?;
        Ok(Self {
            viewer,
            segment_kept,
            segments: 0,
            opts,
            kernel,
            session: None,
            last_seq: None,
            feature_failures_in: 0,
            rejected_local: 0,
            meter: Meter::new("backend"),
            memory: MemoryTrace::new(Duration::from_secs(10)),
        })
    }

    /// Frames processed so far.
    pub fn processed(&self) -> usize {
        self.session.as_ref().map_or(0, Session::frames)
    }

    /// Frames queued for the mapping thread or being committed there.
    pub fn mapping_depth(&self) -> u64 {
        self.session
            .as_ref()
            .and_then(Session::mapper)
            .map_or(0, ThreadedMapper::depth)
    }

    /// `f` of the fused map so far (none before the first keyframe leaves the window).
    pub fn with_map<R>(&self, f: impl FnOnce(Option<&rvipe_slam::map::VoxelMap>) -> R) -> R {
        match self.session.as_ref() {
            Some(s) => s.with_map(f),
            None => f(None),
        }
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
        if self.last_seq.is_some_and(|last| h.seq <= last) {
            // A restarted capture numbers from 0 again: its frames are a new stretch,
            // never sorted into the one before.
            tracing::warn!(
                "backend: the capture restarted (frame {} after {:?}): the run so far is \
                 written and kept as a segment, a new one starts",
                h.seq,
                self.last_seq
            );
            self.new_segment()?;
        }
        if self.session.is_none() {
            let (w, hh) = (h.width as usize, h.height as usize);
            let seed = (h.intrinsics != [0.0; 4]).then(|| h.intrinsics.map(f64::from));
            let options = SessionOptions {
                out: self.opts.out.clone(),
                tracker: TrackerConfig {
                    ba: SolveConfig {
                        kernel: self.kernel,
                        ..self.opts.tracker.ba
                    },
                    ..self.opts.tracker
                },
                voxel: self.opts.voxel,
                map_max_voxels: self.opts.map_max_voxels,
                save_every: self.opts.save_every,
                features_label: label_of(h.source).to_string(),
                ba_budget_ms: self.opts.ba_budget_ms,
                mapping: self.opts.mapping_thread.then(MapperLimits::default),
                viewer: self.viewer.clone(),
                debug_masks: false,
            };
            self.session = Some(Session::new(&options, w, hh, seed)?);
            tracing::info!(
                "backend: {}×{} frames, features: {}",
                h.width,
                h.height,
                label_of(h.source)
            );
        }
        let session = self.session.as_mut().context("session")?;
        let intensity = h.intensity(payload);
        let size = (h.width as usize, h.height as usize);
        if size != session.size() || intensity.iter().any(|v| !v.is_finite()) {
            // Another size than the stream started with, or a broken image.
            self.rejected_local += 1;
            return Ok(false);
        }
        if let Some(last) = self.last_seq
            && h.seq > last + 1
        {
            self.meter.counts().dropped += h.seq - last - 1;
        }
        self.last_seq = Some(h.seq);
        if too_old(h.capture_time_ns, self.opts.max_age_ms) {
            self.meter.counts().skipped_stale += 1;
            return Ok(false);
        }
        if h.status == feature_status::FAILED {
            self.feature_failures_in += 1;
        }
        let colours = h.colours(payload);
        let mut cell_colours = || {
            colours
                .chunks_exact(3)
                .map(|c| [c[0] as u8, c[1] as u8, c[2] as u8])
                .collect::<Vec<[u8; 3]>>()
        };
        let features = (h.status == feature_status::OK).then(|| h.features(payload));
        let mut copy = |out: &mut Vec<f32>| {
            out.clear();
            out.extend_from_slice(features.unwrap_or_default());
            Ok(h.dim as usize)
        };
        let with = features.is_some().then_some(&mut copy as FeatureFn);
        let pixels = Pixels::Intensity {
            intensity,
            colours: &mut cell_colours,
        };
        let tracked = session.frame(h.seq, Frame::of(pixels, h.timestamp_s).features(with));
        let outcome = match tracked {
            Ok(o) => o,
            // No mapping thread, no map: exit (non-zero), for the supervisor to restart.
            Err(e) if session.mapper_is_gone() => {
                return Err(e.context("the backend's mapping thread ended"));
            }
            Err(e) => {
                self.meter.counts().errors += 1;
                tracing::warn!("backend: frame {} not tracked: {e:#}", h.seq);
                return Ok(false);
            }
        };
        if outcome.result.keyframe {
            self.meter.counts().keyframes += 1;
        }
        let mut pose = PoseMessage {
            seq: h.seq,
            capture_time_ns: h.capture_time_ns,
            timestamp_s: h.timestamp_s,
            state: tracking_state::INITIALISING,
            keyframe: outcome.keyframe_number.map_or(-1, |k| k as i64),
            ..Default::default()
        };
        if let Some(p) = outcome.world_from_camera {
            let t = p.translation;
            let q = p.rotation;
            pose.translation = [t.x, t.y, t.z];
            pose.rotation_xyzw = [q.i, q.j, q.k, q.w];
            // Lost: the pose sent is the last one tracked.
            pose.state = match outcome.result.state {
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

    /// Finishes the current segment (every output written) and moves it into
    /// `segments/NNN/`; the next frame starts a new tracker, map and trajectory.
    fn new_segment(&mut self) -> Result<()> {
        self.finish()?;
        self.segment_kept = claim(&self.opts.out, Existing::NewSegment)?;
        self.segments += 1;
        self.session = None;
        self.last_seq = None;
        Ok(())
    }

    /// The report's fields every backend report has: the frame path's counters in `s`.
    fn report_base(&self, s: &StatsMessage) -> Report {
        Report {
            input: self.opts.input.clone(),
            prefix: Some(self.opts.prefix.clone()),
            kernel: self.opts.kernel.clone(),
            frames: self.processed(),
            keyframes: s.keyframes as usize,
            fps: f64::from(s.fps),
            intake: Intake {
                dropped_frames: s.dropped,
                skipped_stale: s.skipped_stale,
                rejected: s.rejected,
                errors: s.errors,
                ..Intake::default()
            },
            earlier_run_kept_in: self.segment_kept.as_ref().map(|p| p.display().to_string()),
            capture_restarts: self.segments,
            ..Report::new(Producer::Backend)
        }
    }

    /// `report.json` while the backend runs: the frame path's counters in `s`.
    pub fn write_running_report(&self, s: &StatsMessage) -> Result<()> {
        write_report(&self.opts.out, &self.report_base(s))
    }

    /// Retires the window into the map and writes every output; returns the report.
    pub fn finish(&mut self) -> Result<Report> {
        let mut keyframes = 0;
        if let Some(session) = self.session.as_mut() {
            keyframes = session.finish(self.opts.input.as_deref())?;
            if !session.initialised() {
                tracing::warn!("backend: stopped before a second keyframe: the poses are unsolved");
            }
        }
        let s = self.meter.snapshot();
        let stage = self.meter.report();
        let report = Report {
            complete: true,
            keyframes,
            seconds: stage.seconds,
            fps: s.processed as f64 / s.uptime_s.max(1e-9),
            latency: Latency {
                work: Some(stage.work),
                age: Some(stage.age),
                ..Latency::default()
            },
            memory: Some(self.memory.report()),
            ..self.report_base(&s)
        };
        let mut report = match self.session.as_ref() {
            Some(session) => session.fill_report(report),
            None => report,
        };
        if let Some(t) = report.tracking.as_mut() {
            t.feature_failures_upstream = self.feature_failures_in;
            t.ba_budget_ms = (self.opts.ba_budget_ms > 0.0).then_some(self.opts.ba_budget_ms);
        }
        write_report(&self.opts.out, &report)?;
        Ok(report)
    }
}

/// Runs until SIGTERM (or `frames` / `idle_exit_s`), then writes everything.
pub fn run(opts: BackendOptions) -> Result<Report> {
    let node = ShmNode::create("rvipe-backend")?;
    if node.cleaned_dead_nodes > 0 {
        tracing::warn!(
            "backend: cleaned up after {} dead node(s)",
            node.cleaned_dead_nodes
        );
    }
    if opts.mapping_thread {
        super::mapper::lower_pool_priority();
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
    tracing::info!("backend: on {prefix}/features → {prefix}/poses, queries on {prefix}/query");
    let mut last_input = Instant::now();
    // An error ends the loop, but everything tracked is written first.
    let mut failure: Option<anyhow::Error> = None;
    while backend.processed() < limit {
        let worked = match backend.step(&mut features, &mut poses) {
            Ok(worked) => worked,
            Err(e) => {
                failure = Some(e);
                break;
            }
        };
        let mapping_depth = backend.mapping_depth();
        let counts = backend.meter.counts();
        counts.queue_depth = features.queue_depth() as u32;
        counts.mapping_queue_depth = u32::try_from(mapping_depth).unwrap_or(u32::MAX);
        if worked {
            last_input = Instant::now();
        }
        if let Err(e) = queries.serve(&mut |req| backend.with_map(|m| answerer.reply(req, m))) {
            failure = Some(e.into());
            break;
        }
        if let Some(s) = backend.meter.due() {
            if let Err(e) = stats.send(&s) {
                tracing::warn!("backend: stats not sent: {e}");
            }
            if let Err(e) = backend.write_running_report(&s) {
                tracing::warn!("backend: report.json not updated: {e:#}");
            }
        }
        notifier.alive();
        backend.memory.tick();
        if idle_exit > 0.0
            && backend.processed() > 0
            && last_input.elapsed().as_secs_f64() > idle_exit
        {
            tracing::info!("backend: no input for {idle_exit} s, finishing");
            break;
        }
        if !node.wait(if worked {
            Duration::ZERO
        } else {
            Duration::from_millis(2)
        }) {
            tracing::info!("backend: termination requested, draining");
            break;
        }
    }
    notifier.stopping();
    let report = backend.finish();
    if let Some(e) = failure {
        if let Err(f) = report {
            tracing::warn!("backend: the outputs could not be written either: {f:#}");
        }
        return Err(e);
    }
    let report = report?;
    stats.send(&backend.meter.snapshot())?;
    tracing::info!(
        "backend: {} frames ({} keyframes) into {}",
        report.frames,
        report.keyframes,
        backend.opts.out.display()
    );
    Ok(report)
}
