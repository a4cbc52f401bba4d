//! `rvipe run`: frames from a source through the tracker, keyframe features, the fused
//! map; trajectory, intrinsics, map and a report written into the output folder, after
//! every keyframe and on every way out (end of input, frame limit, SIGINT or SIGTERM,
//! an error).

use crate::features::{FeatureChoice, FeatureSource};
use crate::out_dir::Existing;
use crate::outputs::write_report;
use crate::report::{Intake, Latency, MemoryReport, Percentiles, Producer, Report};
use crate::session::{Session, SessionOptions};
use crate::viewer::{Viewer, ViewerTarget};
use anyhow::{Result, anyhow, bail};
use rvipe_slam::map::VoxelMap;
use rvipe_slam::tracker::{SolveConfig, TrackerConfig};
use std::path::{Path, PathBuf};

/// The tracker's robust kernel unless `--kernel` names another: Huber at 0.3 grid
/// pixels (2.4 px at full resolution; why: docs/tracker-parameters.md).
pub const DEFAULT_KERNEL: &str = "huber:0.3";

/// Unreadable frames in a row that end a run unless `--max-bad-frames` says otherwise.
pub const DEFAULT_MAX_BAD_FRAMES: usize = 30;

/// Everything `rvipe run` takes.
#[derive(Debug, Clone)]
pub struct RunOptions {
    /// `sim:SCENE[:WxH][:seed=N]`, `images:DIR`, `tum:DIR` or `v4l2:/dev/videoN[...]`.
    pub input: String,
    /// Output folder (created).
    pub out: PathBuf,
    /// Frame limit (simulated inputs default to 300).
    pub frames: Option<usize>,
    /// Robust kernel name.
    pub kernel: String,
    /// Keyframe features.
    pub features: FeatureChoice,
    /// `models.toml`, when given.
    pub models: Option<PathBuf>,
    /// Voxel side (map units); by default 5 cm with a metric depth prior, else a fraction
    /// of the first keyframe's depth.
    pub voxel: Option<f64>,
    /// The most voxels the map keeps (`MapConfig::max_voxels`).
    pub map_max_voxels: usize,
    /// Save the map after this many fused keyframes (0: only at the end).
    pub save_every: usize,
    /// Answer queries over iceoryx2 on `{live}/query` while running.
    pub live: Option<String>,
    /// Tracker parameters (the kernel is set from `kernel`).
    pub tracker: TrackerConfig,
    /// Keyframe depth priors.
    pub depth: crate::depth_prior::DepthChoice,
    /// What to do with an output folder that holds an earlier run.
    pub existing: Existing,
    /// Unreadable frames in a row (each skipped, counted and logged) that end the run.
    pub max_bad_frames: usize,
    /// Record for the rerun viewer.
    pub viewer: Option<ViewerTarget>,
    /// Write each keyframe's dynamic-region mask into `OUT/masks/` (`--debug-masks`).
    pub debug_masks: bool,
}

impl RunOptions {
    /// Defaults for `input` into `out`.
    pub fn new(input: &str, out: &Path) -> Self {
        Self {
            input: input.to_string(),
            out: out.to_path_buf(),
            frames: None,
            kernel: DEFAULT_KERNEL.into(),
            features: FeatureChoice::Auto,
            models: None,
            voxel: None,
            map_max_voxels: rvipe_slam::map::MapConfig::default().max_voxels,
            save_every: 10,
            live: None,
            tracker: TrackerConfig::default(),
            depth: crate::depth_prior::DepthChoice::None,
            existing: Existing::Refuse,
            max_bad_frames: DEFAULT_MAX_BAD_FRAMES,
            viewer: None,
            debug_masks: false,
        }
    }
}

/// How a run's frame loop ended.
#[derive(Debug)]
enum Ended {
    /// The input has no more frames.
    Input,
    /// `--frames` were tracked.
    FrameLimit,
    /// SIGINT or SIGTERM.
    Interrupted,
    /// An error; everything tracked before it is written, then the run fails with it.
    Error(anyhow::Error),
}

impl Ended {
    fn label(&self) -> String {
        match self {
            Ended::Input => "end of input".into(),
            Ended::FrameLimit => "frame limit".into(),
            Ended::Interrupted => "interrupted".into(),
            Ended::Error(e) => format!("error: {e:#}"),
        }
    }
}

/// Per-frame latencies (ms) and counters of a run, for its report.
#[derive(Debug, Default)]
struct RunStats {
    read_ms: Vec<f64>,
    frame_ms: Vec<f64>,
    keyframe_ms: Vec<f64>,
    feature_ms: Vec<f64>,
    /// Frames that could not be read (skipped, logged).
    skipped_frames: usize,
    /// Report updates that failed (logged; the next one writes everything again).
    write_failures: usize,
}

impl RunStats {
    fn latency(&self) -> Latency {
        let p = |v: &[f64]| Some(Percentiles::of(&mut v.to_vec()));
        Latency {
            read: p(&self.read_ms),
            track_non_keyframe: p(&self.frame_ms),
            track_keyframe: p(&self.keyframe_ms),
            features: p(&self.feature_ms),
            ..Latency::default()
        }
    }
}

/// What the report says that the frame loop collected.
struct ReportInputs<'a> {
    opts: &'a RunOptions,
    session: &'a Session,
    stats: &'a RunStats,
    keyframes: usize,
    seconds: f64,
    features: &'a str,
    depth: &'a str,
    memory: MemoryReport,
    live_answered: Option<usize>,
    /// `None` while the run goes on.
    ended: Option<&'a Ended>,
    segment_kept: Option<&'a Path>,
}

fn report_of(r: ReportInputs) -> Report {
    let frames = r.session.frames();
    let report = Report {
        complete: r.ended.is_some(),
        ended: r.ended.map(Ended::label),
        input: Some(r.opts.input.clone()),
        kernel: r.opts.kernel.clone(),
        features: Some(r.features.to_string()),
        depth_prior: Some(r.depth.to_string()),
        frames,
        keyframes: r.keyframes,
        seconds: r.seconds,
        fps: frames as f64 / r.seconds.max(1e-9),
        intake: Intake {
            skipped_frames: r.stats.skipped_frames,
            write_failures: r.stats.write_failures,
            ..Intake::default()
        },
        latency: r.stats.latency(),
        memory: Some(r.memory),
        live_queries_answered: r.live_answered,
        earlier_run_kept_in: r.segment_kept.map(|p| p.display().to_string()),
        ..Report::new(Producer::Run)
    };
    r.session.fill_report(report)
}

/// Runs the pipeline; returns the report (also written to `OUT/report.json`). The
/// outputs are brought up to date after every keyframe and written whole however the
/// frame loop ends; an error that ended it is returned after that.
pub fn run(opts: &RunOptions) -> Result<Report> {
    let kernel = crate::args::kernel(&opts.kernel).map_err(|e| anyhow!(e))?;
    // Read (decoded, rendered) two frames ahead on a thread of its own.
    let mut source = rvipe_capture::ReadAhead::new(rvipe_capture::open(&opts.input)?, 2);
    let simulated = opts.input.starts_with("sim:");
    let limit = opts
        .frames
        .unwrap_or(if simulated { 300 } else { usize::MAX });
    let (w, h) = source.frame_size();

    let manifest = match &opts.models {
        Some(path) => rvipe_models::Manifest::load(path)?,
        None => rvipe_models::Manifest::default(),
    };
    let mut models = rvipe_models::Models::open(&manifest)?;
    for note in &models.notes {
        tracing::info!("models: {note}");
    }
    let model_name = manifest
        .embeddings
        .as_ref()
        .map(|e| e.file.display().to_string());
    let mut features =
        FeatureSource::choose(opts.features, &opts.input, w, h, &mut models, model_name)?;
    let label = features.label();
    tracing::info!("features: {label}");
    let mut depth =
        crate::depth_prior::DepthSource::choose(opts.depth, &opts.input, w, h, &mut models)?;
    tracing::info!("depth prior: {}", depth.label());
    let depth_label = depth.label();
    let recording = opts
        .viewer
        .as_ref()
        .map(|t| t.claim(opts.existing))
        .transpose()?;
    // Every option is taken: only now is the output folder touched.
    let segment_kept = crate::out_dir::claim(&opts.out, opts.existing)?;
    let viewer = recording
        .map(|t| Viewer::open(&t, "rvipe run"))
        .transpose()?;
    // Installs the SIGINT / SIGTERM handlers: from here a signal ends the frame loop.
    rvipe_ipc::shm::termination_requested();

    let session_options = SessionOptions {
        out: opts.out.clone(),
        tracker: TrackerConfig {
            ba: SolveConfig {
                kernel,
                ..opts.tracker.ba
            },
            ..opts.tracker
        },
        voxel: opts
            .voxel
            .or_else(|| depth.is_metric().then_some(crate::mapping::METRIC_VOXEL_M)),
        map_max_voxels: opts.map_max_voxels,
        save_every: opts.save_every,
        features_label: label.clone(),
        ba_budget_ms: 0.0,
        mapping: None,
        viewer,
        debug_masks: opts.debug_masks,
    };
    // Made at the first frame, which an intrinsics model may seed the intrinsics from.
    let mut session: Option<Session> = None;
    let wanted = features.is_some();
    let mut live = match &opts.live {
        Some(prefix) => {
            tracing::info!("answering queries on {prefix}/query");
            Some((
                rvipe_ipc::query::QueryServer::create(prefix)?,
                crate::grounding::LiveAnswerer::new(opts.models.clone()),
            ))
        }
        None => None,
    };
    let mut pixels = vec![0u8; 3 * w * h];
    let mut stats = RunStats::default();
    let mut memory = crate::memory::MemoryTrace::new(std::time::Duration::from_secs(10));
    let start = std::time::Instant::now();
    let progress = source
        .total_frames()
        .map(|n| n.min(limit))
        .filter(|_| std::io::IsTerminal::is_terminal(&std::io::stderr()));
    // The report from the run as it stands (`ended`: none while it goes on).
    macro_rules! report {
        ($session:expr, $keyframes:expr, $ended:expr) => {
            report_of(ReportInputs {
                opts,
                session: $session,
                stats: &stats,
                keyframes: $keyframes,
                seconds: start.elapsed().as_secs_f64(),
                features: &label,
                depth: &depth_label,
                memory: memory.report(),
                live_answered: live.as_ref().map(|(_, a)| a.answered),
                ended: $ended,
                segment_kept: segment_kept.as_deref(),
            })
        };
    }
    let (mut bad_in_row, mut waiting) = (0usize, 0u64);
    let ended = loop {
        let tracked = session.as_ref().map_or(0, Session::frames);
        if tracked >= limit {
            break Ended::FrameLimit;
        }
        if rvipe_ipc::shm::termination_requested() {
            tracing::info!("run: termination requested; writing what is tracked");
            break Ended::Interrupted;
        }
        let t0 = std::time::Instant::now();
        let meta = match source.next_into(&mut pixels) {
            Ok(Some(meta)) => meta,
            Ok(None) => break Ended::Input,
            Err(e) if e.is_bad_frame() => {
                stats.skipped_frames += 1;
                bad_in_row += 1;
                tracing::warn!(
                    "run: {e} ({bad_in_row} in a row, {} in all)",
                    stats.skipped_frames
                );
                if bad_in_row > opts.max_bad_frames {
                    break Ended::Error(anyhow!(
                        "{bad_in_row} unreadable frames in a row (--max-bad-frames {}); the last: {e}",
                        opts.max_bad_frames
                    ));
                }
                continue;
            }
            Err(e) if e.is_transient() => {
                // A camera reconnecting: its source waits between tries.
                waiting += 1;
                if waiting.is_power_of_two() {
                    tracing::warn!("run: {e} ({waiting} in a row)");
                }
                continue;
            }
            Err(e) => break Ended::Error(e.into()),
        };
        (bad_in_row, waiting) = (0, 0);
        let t1 = std::time::Instant::now();
        memory.tick();
        let index = tracked;
        let s = match session.as_mut() {
            Some(s) => s,
            None => {
                let seed = models
                    .intrinsics
                    .as_mut()
                    .filter(|_| session_options.tracker.calibration.intrinsics.is_none())
                    .and_then(|m| match m.estimate(&pixels, w, h) {
                        Ok(k) => Some(k),
                        Err(e) => {
                            tracing::warn!(
                                "intrinsics: model failed on the first frame ({e}); focal sweep"
                            );
                            None
                        }
                    });
                match Session::new(&session_options, w, h, seed) {
                    Ok(s) => session.insert(s),
                    Err(e) => break Ended::Error(e),
                }
            }
        };
        let mut spent = 0.0;
        let mut compute = |out: &mut Vec<f32>| {
            let t = std::time::Instant::now();
            let r = features.compute(&pixels, w, h, index, out);
            spent = t.elapsed().as_secs_f64() * 1e3;
            r
        };
        let with = if wanted {
            Some(&mut compute as rvipe_slam::tracker::FeatureFn)
        } else {
            None
        };
        let has_prior = depth.is_some();
        let mut prior = |out: &mut Vec<f32>| depth.compute(&pixels, w, h, index, out);
        let with_prior = if has_prior {
            Some(&mut prior as rvipe_slam::tracker::DepthFn)
        } else {
            None
        };
        let frame = rvipe_slam::tracker::Frame::rgb(&pixels, meta.timestamp_s)
            .features(with)
            .depth(with_prior);
        let outcome = match s.frame(index as u64, frame) {
            Ok(outcome) => outcome,
            Err(e) => break Ended::Error(e),
        };
        let ms = t1.elapsed().as_secs_f64() * 1e3;
        stats.read_ms.push((t1 - t0).as_secs_f64() * 1e3);
        if outcome.result.keyframe {
            stats.keyframe_ms.push(ms);
            if spent > 0.0 {
                stats.feature_ms.push(spent);
            }
            // What is tracked so far is on disk should the run be stopped.
            let keyframes = s.keyframes().unwrap_or(0);
            let report = report!(s, keyframes, None);
            if let Err(e) = write_report(&opts.out, &report) {
                stats.write_failures += 1;
                tracing::warn!(
                    "run: report not updated ({e:#}); {} failures",
                    stats.write_failures
                );
            }
        } else {
            stats.frame_ms.push(ms);
        }
        if let Some((server, answerer)) = live.as_mut()
            && let Err(e) = server.serve(&mut |req| s.with_map(|m| answerer.reply(req, m)))
        {
            break Ended::Error(e.into());
        }
        let done = s.frames();
        let keyframes = s.keyframes().unwrap_or(0);
        match progress {
            // File input on a terminal: one line rewritten in place.
            Some(total) if done % 5 == 0 || done == total => {
                let done = done.min(total);
                let bar = "#".repeat(30 * done / total.max(1));
                eprint!(
                    "\r[{bar:<30}] {done}/{total} frames, {keyframes} keyframes, {:.1} FPS ",
                    done as f64 / start.elapsed().as_secs_f64().max(1e-9)
                );
                if done == total {
                    eprintln!();
                }
            }
            None if done % 50 == 0 => tracing::info!("{done} frames, {keyframes} keyframes"),
            _ => {}
        }
    };
    let Some(mut session) = session.filter(|s| s.frames() > 0) else {
        return Err(match ended {
            Ended::Error(e) => e,
            _ => anyhow!("{}: no frames", opts.input),
        });
    };
    let (keyframes, ended) = match session.finish(Some(&opts.input)) {
        Ok(k) => (k, ended),
        Err(f) => {
            let ended = match ended {
                Ended::Error(e) => {
                    tracing::warn!("run: the outputs could not be written either: {f:#}");
                    Ended::Error(e)
                }
                _ => Ended::Error(f),
            };
            (session.keyframes().unwrap_or(0), ended)
        }
    };
    let seconds = start.elapsed().as_secs_f64();
    let report = report!(&session, keyframes, Some(&ended));
    let written = write_report(&opts.out, &report);
    if let Ended::Error(e) = ended {
        tracing::warn!("run: {keyframes} keyframes written before the error");
        return Err(e);
    }
    written?;
    let frames = session.frames();
    if !session.initialised() {
        bail!(
            "{}: too short to track: {frames} frames made {keyframes} keyframe, the warm-up needs 2 \
             (a camera that moves by keyframe_flow = {} grid px, or a still one for \
             keyframe_still_gap = {} frames); {} holds the unsolved poses",
            opts.input,
            opts.tracker.keyframes.flow,
            opts.tracker.keyframes.still_gap,
            opts.out.display()
        );
    }
    tracing::info!(
        "tracked {frames} frames ({keyframes} keyframes) at {:.1} FPS into {}{}; map: {} voxels",
        frames as f64 / seconds,
        opts.out.display(),
        match ended {
            Ended::Interrupted => " (interrupted)",
            _ => "",
        },
        session.with_map(|m| m.map_or(0, VoxelMap::len))
    );
    Ok(report)
}
