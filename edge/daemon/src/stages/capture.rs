//! `rvipe capture`: frames from a source written straight into loaned shared-memory
//! samples on `{prefix}/frames`, paced at `--rate` (the source's own pace for a camera),
//! never blocking on consumers.

use super::Meter;
use super::notify::Notifier;
use anyhow::{Context, Result};
use rvipe_ipc::clock::monotonic_ns;
use rvipe_ipc::shm::{FrameServiceConfig, ShmFramePublisher, ShmMessagePublisher, ShmNode};
use rvipe_ipc::{FrameHeader, MessagePublisher, SlicePublisher, StatsMessage, pixel_format};
use std::time::{Duration, Instant};

/// The longest wait between frames, seconds (a rate below one frame a day waits a day).
const MAX_PERIOD_S: f64 = 86_400.0;

/// What `rvipe capture` takes.
#[derive(Debug, Clone)]
pub struct CaptureOptions {
    /// `sim:SCENE[:WxH][:seed=N]`, `images:DIR`, `tum:DIR` or `v4l2:/dev/videoN[:WxH@FPS]`.
    pub input: String,
    /// Service prefix.
    pub prefix: String,
    /// Frames per second (0: as fast as the source gives them; a camera always sets its
    /// own pace).
    pub rate: f64,
    /// Stop after this many frames.
    pub frames: Option<usize>,
    /// Consecutive read failures after which the stage gives up (a camera that is
    /// reconnecting and skipped buffers do not count).
    pub max_failures: usize,
}

/// Runs until the source ends, `frames` are sent or SIGTERM; returns a summary.
pub fn run(opts: &CaptureOptions) -> Result<serde_json::Value> {
    let node = ShmNode::create("rvipe-capture")?;
    if node.cleaned_dead_nodes > 0 {
        tracing::warn!(
            "capture: cleaned up after {} dead node(s)",
            node.cleaned_dead_nodes
        );
    }
    let mut source = rvipe_capture::open(&opts.input)?;
    let (w, h) = source.frame_size();
    let len = 3 * w * h;
    let mut frames = ShmFramePublisher::create(
        &opts.prefix,
        FrameServiceConfig {
            max_len: len,
            ..FrameServiceConfig::default()
        },
    )?;
    let mut stats = ShmMessagePublisher::<StatsMessage>::create(&opts.prefix)?;
    let period = (opts.rate > 0.0 && !source.paces_itself())
        .then(|| Duration::from_secs_f64((1.0 / opts.rate).min(MAX_PERIOD_S)));
    let mut meter = Meter::new("capture");
    let mut notifier = Notifier::from_env();
    notifier.ready(&format!("capturing {} at {w}×{h}", opts.input));
    // A first report at once: `rvipe stats` (and a supervisor) see the stage is up.
    stats.send(&meter.snapshot())?;
    tracing::info!(
        "capture: {} ({w}×{h}) on {}/frames at {}",
        opts.input,
        opts.prefix,
        if let Some(p) = period {
            format!("{:.1} FPS", 1.0 / p.as_secs_f64())
        } else {
            "the source's pace".into()
        }
    );
    let mut next_due = Instant::now();
    let mut failures = 0usize;
    let mut transient = 0u64;
    let limit = opts.frames.unwrap_or(usize::MAX);
    let mut ended = false;
    while (meter.counts().processed as usize) < limit {
        let t0 = Instant::now();
        let mut error = None;
        let sent = frames
            .publish_with(len, &mut |pixels| match source.next_frame(pixels) {
                Ok(Some(meta)) => Some(FrameHeader {
                    seq: meta.seq,
                    capture_time_ns: monotonic_ns(),
                    timestamp_s: meta.timestamp_s,
                    width: w as u32,
                    height: h as u32,
                    pixel_format: pixel_format::RGB8,
                    stride: 3 * w as u32,
                }),
                Ok(None) => None,
                Err(e) => {
                    error = Some(e);
                    None
                }
            })
            .context("publishing a frame")?;
        if let Some(e) = error {
            meter.counts().errors += 1;
            if e.is_transient() {
                // A camera reconnecting (the source backs off) or one bad buffer: never
                // fatal, logged at 1, 2, 4, ... in a row so a long outage does not flood.
                transient += 1;
                if transient.is_power_of_two() {
                    tracing::warn!("capture: {e} ({transient} in a row)");
                }
            } else {
                failures += 1;
                tracing::warn!("capture: frame not read ({e}); {failures} in a row");
                if failures >= opts.max_failures {
                    anyhow::bail!("capture: {failures} failed reads in a row, giving up: {e}");
                }
            }
        } else if !sent {
            ended = true;
            break;
        } else {
            if transient > 0 {
                tracing::info!("capture: frames again after {transient} transient failure(s)");
            }
            failures = 0;
            transient = 0;
            meter.processed(t0.elapsed().as_secs_f64() * 1e3, 0.0);
        }
        if let Some(s) = meter.due() {
            stats.send(&s)?;
        }
        notifier.alive();
        let keep_going = match period {
            Some(p) => {
                next_due += p;
                let now = Instant::now();
                if next_due < now {
                    // Behind: do not try to catch up with a burst.
                    next_due = now;
                }
                node.wait(next_due - now)
            }
            None => node.wait(Duration::ZERO),
        };
        if !keep_going {
            tracing::info!("capture: termination requested");
            break;
        }
    }
    notifier.stopping();
    let s = meter.snapshot();
    stats.send(&s)?;
    tracing::info!(
        "capture: {} frames sent{}",
        s.processed,
        if ended { " (end of input)" } else { "" }
    );
    Ok(
        serde_json::json!({"stage": "capture", "frames": s.processed, "errors": s.errors, "ended": ended}),
    )
}
