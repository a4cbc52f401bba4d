//! `rvipe infer`: takes the newest frame, derives what the backend tracks on (the
//! intensity image and the mean colour per 8×8 cell) and the dense features (a model,
//! the SIMULATED oracle or the built-in descriptor), and writes them into a loaned
//! sample on `{prefix}/features`. The frame's pixels are read in place, never copied.

use super::notify::Notifier;
use super::{Meter, too_old};
use crate::features::{FeatureChoice, FeatureSource};
use anyhow::{Context, Result};
use rvipe_ipc::shm::{
    ShmFeaturesPublisher, ShmFrameSubscriber, ShmMessagePublisher, ShmNode, SliceServiceConfig,
};
use rvipe_ipc::{
    FeaturesHeader, FeaturesPublisher, FrameHeader, FrameSubscriber, MessagePublisher,
    StatsMessage, feature_source, feature_status, pixel_format,
};
use rvipe_slam::flow::rgb_to_intensity;
use std::path::PathBuf;
use std::time::{Duration, Instant};

/// Messages the backend's features queue holds.
pub const FEATURES_QUEUE: usize = 4;

/// Where features go: a publisher sized for the largest message, made when the first
/// frame tells the size.
pub trait FeaturesOut {
    /// The publisher for messages of at most `max_len` elements.
    fn publisher(&mut self, max_len: usize) -> Result<&mut dyn FeaturesPublisher>;
}

impl FeaturesOut for rvipe_ipc::local::LocalPublisher<FeaturesHeader, f32> {
    fn publisher(&mut self, _max_len: usize) -> Result<&mut dyn FeaturesPublisher> {
        Ok(self)
    }
}

/// The `{prefix}/features` service, created on the first frame.
#[derive(Debug)]
struct ShmFeaturesOut {
    prefix: String,
    publisher: Option<ShmFeaturesPublisher>,
}

impl FeaturesOut for ShmFeaturesOut {
    fn publisher(&mut self, max_len: usize) -> Result<&mut dyn FeaturesPublisher> {
        if self.publisher.is_none() {
            self.publisher = Some(ShmFeaturesPublisher::create(
                &self.prefix,
                SliceServiceConfig {
                    max_len,
                    subscriber_buffer: FEATURES_QUEUE,
                    max_ports: 4,
                },
            )?);
        }
        Ok(self.publisher.as_mut().context("features publisher")?)
    }
}

/// What `rvipe infer` takes.
#[derive(Debug, Clone)]
pub struct InferOptions {
    /// Service prefix.
    pub prefix: String,
    /// Feature choice.
    pub features: FeatureChoice,
    /// The capture's `--input`: only read for `sim:` inputs, whose SIMULATED oracle
    /// re-renders the scene.
    pub input: Option<String>,
    /// `models.toml`.
    pub models: Option<PathBuf>,
    /// Frames older than this at intake are skipped, milliseconds (0: never).
    pub max_age_ms: f64,
}

/// The inference work on one frame at a time, over any transport.
#[derive(Debug)]
pub struct Infer {
    opts: InferOptions,
    models: rvipe_models::Models,
    model_name: Option<String>,
    features: Option<FeatureSource>,
    source_kind: u32,
    size: Option<(u32, u32)>,
    max_len: usize,
    buf: Vec<f32>,
    rejected_here: u64,
    /// The intrinsics model's estimate (zeros: none, or it failed), once it has run on
    /// the first frame.
    intrinsics: Option<[f32; 4]>,
    /// Counters and latencies.
    pub meter: Meter,
}

impl Infer {
    /// Opens the manifest's models (notes are logged).
    pub fn new(opts: InferOptions) -> Result<Self> {
        let manifest = match &opts.models {
            Some(path) => rvipe_models::Manifest::load(path)?,
            None => rvipe_models::Manifest::default(),
        };
        let models = rvipe_models::Models::open(&manifest)?;
        for note in &models.notes {
            tracing::info!("infer: models: {note}");
        }
        let model_name = manifest
            .embeddings
            .as_ref()
            .map(|e| e.file.display().to_string());
        Ok(Self {
            opts,
            models,
            model_name,
            features: None,
            source_kind: feature_source::NONE,
            size: None,
            max_len: 0,
            buf: Vec::new(),
            rejected_here: 0,
            intrinsics: None,
            meter: Meter::new("infer"),
        })
    }

    /// Chooses the feature source for `w × h` frames (on the first frame).
    fn prepare(&mut self, w: u32, h: u32) -> Result<()> {
        let input = self.opts.input.clone().unwrap_or_default();
        let source = FeatureSource::choose(
            self.opts.features,
            &input,
            w as usize,
            h as usize,
            &mut self.models,
            self.model_name.clone(),
        )?;
        self.source_kind = match &source {
            FeatureSource::None => feature_source::NONE,
            FeatureSource::Descriptor(_) => feature_source::DESCRIPTOR,
            FeatureSource::Oracle(_) => feature_source::ORACLE,
            FeatureSource::Model(..) => feature_source::MODEL,
        };
        tracing::info!("infer: {w}×{h} frames, features: {}", source.label());
        let probe = FeaturesHeader {
            width: w,
            height: h,
            dim: source.dim() as u32,
            ..Default::default()
        };
        self.features = Some(source);
        self.size = Some((w, h));
        self.max_len = rvipe_ipc::Header::payload_len(&probe);
        Ok(())
    }

    /// Processes the newest frame on `frames`, if any, into `out`; returns whether one
    /// was published.
    pub fn step(
        &mut self,
        frames: &mut dyn FrameSubscriber,
        out: &mut dyn FeaturesOut,
    ) -> Result<bool> {
        let mut result = Ok(false);
        let skipped = frames.newest(&mut |h, pixels| result = self.frame(h, pixels, out))?;
        if let Some(n) = skipped {
            self.meter.counts().dropped += n as u64;
        }
        self.meter.counts().rejected = frames.rejected() + self.rejected_here;
        result
    }

    fn frame(&mut self, h: &FrameHeader, pixels: &[u8], out: &mut dyn FeaturesOut) -> Result<bool> {
        let t0 = Instant::now();
        if h.pixel_format != pixel_format::RGB8
            || h.stride != 3 * h.width
            || h.width < 8
            || h.height < 8
        {
            self.rejected_here += 1;
            return Ok(false);
        }
        if self.size.is_none() {
            self.prepare(h.width, h.height)?;
        }
        if self.size != Some((h.width, h.height)) {
            self.rejected_here += 1;
            return Ok(false);
        }
        if too_old(h.capture_time_ns, self.opts.max_age_ms) {
            self.meter.counts().skipped_stale += 1;
            return Ok(false);
        }
        let (w, hh) = (h.width as usize, h.height as usize);
        let intrinsics = *self.intrinsics.get_or_insert_with(|| {
            let Some(m) = self.models.intrinsics.as_mut() else {
                return [0.0; 4];
            };
            match m.estimate(pixels, w, hh) {
                Ok(k) => k.map(|v| v as f32),
                Err(e) => {
                    tracing::warn!("infer: intrinsics model failed on the first frame ({e})");
                    [0.0; 4]
                }
            }
        });
        let features = self.features.as_mut().context("feature source")?;
        let (dim, status) = if features.is_some() {
            match features.compute(pixels, w, hh, h.seq as usize, &mut self.buf) {
                Ok(dim) if self.buf.len() == dim * (w / 8) * (hh / 8) => (dim, feature_status::OK),
                Ok(_) | Err(_) => {
                    self.meter.counts().errors += 1;
                    (0, feature_status::FAILED)
                }
            }
        } else {
            (0, feature_status::NONE)
        };
        let header = FeaturesHeader {
            seq: h.seq,
            capture_time_ns: h.capture_time_ns,
            timestamp_s: h.timestamp_s,
            width: h.width,
            height: h.height,
            dim: dim as u32,
            status,
            infer_ms: (t0.elapsed().as_secs_f64() * 1e3) as f32,
            source: self.source_kind,
            intrinsics,
        };
        let buf = &self.buf;
        out.publisher(self.max_len)?
            .publish(header, &mut |payload| {
                let (intensity, colours, feats) = header.parts_mut(payload);
                rgb_to_intensity(pixels, intensity);
                let gw = w / 8;
                for (c, cell) in colours.chunks_exact_mut(3).enumerate() {
                    let (cx, cy) = (c % gw * 8, c / gw * 8);
                    let mut sum = [0u32; 3];
                    for y in cy..cy + 8 {
                        for px in pixels[(y * w + cx) * 3..(y * w + cx + 8) * 3].chunks_exact(3) {
                            sum.iter_mut().zip(px).for_each(|(s, &v)| *s += v as u32);
                        }
                    }
                    cell.iter_mut()
                        .zip(sum)
                        .for_each(|(o, s)| *o = (s / 64) as f32);
                }
                if status == feature_status::OK {
                    feats.copy_from_slice(buf);
                }
            })?;
        let work = t0.elapsed().as_secs_f64() * 1e3;
        self.meter
            .processed(work, rvipe_ipc::clock::age_ms(h.capture_time_ns));
        Ok(true)
    }
}

/// Runs until SIGTERM; returns a summary.
pub fn run(opts: InferOptions) -> Result<serde_json::Value> {
    let node = ShmNode::create("rvipe-infer")?;
    if node.cleaned_dead_nodes > 0 {
        tracing::warn!(
            "infer: cleaned up after {} dead node(s)",
            node.cleaned_dead_nodes
        );
    }
    let prefix = opts.prefix.clone();
    let mut infer = Infer::new(opts)?;
    let mut frames = ShmFrameSubscriber::create(&prefix, Default::default())?;
    let mut stats = ShmMessagePublisher::<StatsMessage>::create(&prefix)?;
    let mut out = ShmFeaturesOut {
        prefix: prefix.clone(),
        publisher: None,
    };
    let mut notifier = Notifier::from_env();
    notifier.ready("waiting for frames");
    // A first report at once: `rvipe stats` (and a supervisor) see the stage is up.
    stats.send(&infer.meter.snapshot())?;
    tracing::info!("infer: on {prefix}/frames → {prefix}/features");
    loop {
        let worked = infer.step(&mut frames, &mut out)?;
        if let Some(s) = infer.meter.due() {
            stats.send(&s)?;
        }
        notifier.alive();
        if !node.wait(if worked {
            Duration::ZERO
        } else {
            Duration::from_millis(2)
        }) {
            tracing::info!("infer: termination requested");
            break;
        }
    }
    notifier.stopping();
    let s = infer.meter.snapshot();
    stats.send(&s)?;
    Ok(serde_json::json!({"stage": "infer", "report": infer.meter.report()}))
}
