//! `report.json`: what a run (`rvipe run`) or an edge backend (`rvipe backend`) did, one
//! versioned schema for both. Sections a producer has nothing for are `null`.

use rvipe_slam::map::Dropped;
use rvipe_slam::tracker::{FocalSweep, TrackerStats};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::Path;

/// The schema's version; a change to a field's meaning or name raises it.
pub const SCHEMA_VERSION: u32 = 3;

/// Which command wrote the report.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Producer {
    /// `rvipe run`: one process, every frame read in order.
    #[default]
    Run,
    /// `rvipe backend`: the daemon's last stage, fed over iceoryx2.
    Backend,
}

/// A run's report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Report {
    /// [`SCHEMA_VERSION`] of the writer.
    pub schema: u32,
    /// Which command wrote it.
    pub producer: Producer,
    /// False while the run goes on (the report is rewritten as it runs).
    pub complete: bool,
    /// Why the run ended (`input ended`, `frame limit`, `interrupted`, `error: …`).
    pub ended: Option<String>,
    /// The input (`sim:…`, `v4l2:…`, …); for a backend the capture's, where given.
    pub input: Option<String>,
    /// The daemon's iceoryx2 prefix (backend only).
    pub prefix: Option<String>,
    /// Robust kernel, as given (`huber:0.3`).
    pub kernel: String,
    /// Keyframe features (label of the source).
    pub features: Option<String>,
    /// Keyframe depth prior (label of the source).
    pub depth_prior: Option<String>,
    /// Frames tracked.
    pub frames: usize,
    /// Keyframes made.
    pub keyframes: usize,
    /// Wall-clock seconds of the frame loop.
    pub seconds: f64,
    /// Frames tracked per second.
    pub fps: f64,
    /// Frames that reached the process and were not tracked, and failed writes.
    pub intake: Intake,
    /// Where the intrinsics came from.
    pub intrinsics: IntrinsicsSource,
    /// The tracker's counters (null before a tracker started).
    pub tracking: Option<Tracking>,
    /// The features' PCA (null before it is fitted).
    pub pca: Option<PcaSummary>,
    /// The fused map (null before the first keyframe is fused).
    pub map: Option<MapSummary>,
    /// Latencies of the frame loop or the frame path.
    pub latency: Latency,
    /// The backend's mapping thread (null inline and for `rvipe run`).
    pub mapping_thread: Option<MappingThread>,
    /// Process memory over the run (null while it runs in the daemon).
    pub memory: Option<MemoryReport>,
    /// Live queries answered (`--live`; null without).
    pub live_queries_answered: Option<usize>,
    /// Where an earlier run in the output folder was kept (`segments/NNN/`).
    pub earlier_run_kept_in: Option<String>,
    /// Times the capture restarted (a new segment each; backend only).
    pub capture_restarts: u64,
    /// The rerun recording (null without `--rerun` / `--rerun-connect`).
    pub viewer: Option<ViewerSummary>,
    /// The dynamic-region signal over the keyframes that left the window (null when
    /// `ba.dynamic_cells` is off).
    pub dynamic: Option<DynamicSummary>,
}

/// What the dynamic-region signal did (`tracker/dynamic.rs`).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct DynamicSummary {
    /// Keyframes with a signal.
    pub keyframes: usize,
    /// Share of their cells weighed less than fully, 0–1.
    pub down_weighted_share: f64,
    /// Share of their cells weighed 0 (kept out of the BA and the map), 0–1.
    pub excluded_share: f64,
    /// The disagreement threshold at the end, grid pixels.
    pub threshold_px: f64,
    /// Masks written (`--debug-masks`, `OUT/masks/`).
    pub masks_written: usize,
    /// Masks that could not be written.
    pub mask_failures: usize,
}

impl DynamicSummary {
    /// Of `masks`, with the tracker's last threshold; `None` without any signal.
    pub fn of(masks: &crate::masks::DynamicMasks, threshold_px: f64) -> Option<Self> {
        let share = |n: u64| n as f64 / masks.cells.max(1) as f64;
        (masks.keyframes > 0).then(|| Self {
            keyframes: masks.keyframes,
            down_weighted_share: share(masks.down_weighted),
            excluded_share: share(masks.excluded),
            threshold_px,
            masks_written: masks.written,
            mask_failures: masks.failures,
        })
    }
}

/// Where the session recorded for the rerun viewer.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct ViewerSummary {
    /// The `.rrd` file or the viewer's address.
    pub recording: String,
    /// Items the recording refused (logged; the run went on).
    pub errors: usize,
}

/// Frames not tracked and outputs not written, each counted where it happened.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Intake {
    /// Unreadable frames skipped (`rvipe run`).
    pub skipped_frames: usize,
    /// Sequence gaps: frames the capture published that never reached the backend.
    pub dropped_frames: u64,
    /// Input older than `--max-age-ms` at intake, skipped (backend).
    pub skipped_stale: u64,
    /// Messages whose header did not describe their payload (backend).
    pub rejected: u64,
    /// Inputs whose processing failed (backend).
    pub errors: u64,
    /// Output updates that failed (logged; the next one writes everything again).
    pub write_failures: usize,
}

/// Where the intrinsics came from.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct IntrinsicsSource {
    /// `--intrinsics` gave them.
    pub given: bool,
    /// An intrinsics model's horizontal field of view, degrees.
    pub seeded_fov_deg: Option<f64>,
    /// An intrinsics model's principal point, pixels, where taken.
    pub seeded_principal_point: Option<[f64; 2]>,
    /// The warm-up's focal sweep (null with given or seeded intrinsics).
    pub focal_sweep: Option<FocalSweep>,
}

/// The tracker's counters at the report.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Tracking {
    /// Frames with a pose.
    pub poses: usize,
    /// The warm-up has run.
    pub initialised: bool,
    /// Keyframes of a warm-up cut short by the end of the input.
    pub short_warm_up_keyframes: Option<usize>,
    /// The tracker's own counters (`Tracker::stats`), as fields of this section.
    #[serde(flatten)]
    pub counts: TrackerStats,
    /// Frames whose features the inference stage could not compute (backend).
    pub feature_failures_upstream: u64,
    /// The map's median disparity over a metric prior's, per keyframe (1: metric).
    pub prior_scale: Option<Spread>,
    /// Per-keyframe BA budget, milliseconds (backend; null without one).
    pub ba_budget_ms: Option<f64>,
}

/// Quantiles of a per-keyframe ratio.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Keyframes measured.
    pub keyframes: usize,
    /// 10th percentile.
    pub p10: f64,
    /// Median.
    pub median: f64,
    /// 90th percentile.
    pub p90: f64,
}

impl Spread {
    /// Of `values` (none when empty).
    pub fn of(values: &[f64]) -> Option<Self> {
        let mut v = values.to_vec();
        v.sort_by(f64::total_cmp);
        let at = |q: f64| v[((v.len() as f64 - 1.0) * q).round() as usize];
        (!v.is_empty()).then(|| Self {
            keyframes: v.len(),
            p10: at(0.1),
            median: at(0.5),
            p90: at(0.9),
        })
    }
}

/// The PCA that compresses the features.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct PcaSummary {
    /// Feature dimension before the PCA.
    pub input_dim: usize,
    /// Components kept.
    pub components: usize,
    /// Explained variance share, 0–1.
    pub explained: f64,
}

/// The fused map.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MapSummary {
    /// Voxels in the map.
    pub voxels: usize,
    /// Voxel side, map units.
    pub voxel_size: f64,
    /// Keyframes fused into it.
    pub fused_keyframes: u32,
    /// Points left out as unstable.
    pub skipped_unstable_points: u64,
    /// Memory it holds, bytes.
    pub memory_bytes: usize,
    /// Voxels dropped (carved, over the budget).
    pub dropped_voxels: Dropped,
    /// Keyframes that could not be fused, and periodic saves that failed.
    pub failed_keyframes: usize,
    /// Periodic saves that failed (retried at the next).
    pub failed_saves: usize,
}

/// `count` samples' median and 99th percentile, milliseconds (null without samples);
/// `mean_ms` for the keyframe split's parts.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Percentiles {
    /// Samples.
    pub count: usize,
    /// Median, milliseconds.
    pub p50_ms: Option<f64>,
    /// 99th percentile, milliseconds.
    pub p99_ms: Option<f64>,
    /// Mean, milliseconds.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mean_ms: Option<f64>,
}

impl Percentiles {
    /// Of `v` (sorted in place).
    pub fn of(v: &mut [f64]) -> Self {
        v.sort_by(f64::total_cmp);
        let at = |q: f64| {
            v.get(((v.len() as f64 * q) as usize).min(v.len().saturating_sub(1)))
                .copied()
        };
        Self {
            count: v.len(),
            p50_ms: at(0.5),
            p99_ms: at(0.99),
            mean_ms: None,
        }
    }
}

/// Latencies, milliseconds. `rvipe run` times each step of the frame loop; a backend
/// its work per frame and the frames' age from capture to pose.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct Latency {
    /// Reading (decoding, rendering) a frame.
    pub read: Option<Percentiles>,
    /// Tracking a frame that is no keyframe.
    pub track_non_keyframe: Option<Percentiles>,
    /// Tracking a keyframe (its whole keyframe work).
    pub track_keyframe: Option<Percentiles>,
    /// Computing a keyframe's features.
    pub features: Option<Percentiles>,
    /// Per part of a keyframe's work (`insert`, `refresh`, `solve`, …).
    pub keyframe_split: Option<BTreeMap<String, Percentiles>>,
    /// Backend: work per frame on the frame path.
    pub work: Option<Percentiles>,
    /// Backend: capture → pose age.
    pub age: Option<Percentiles>,
}

/// The backend's mapping thread.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MappingThread {
    /// Its queue's capacity, frames, and the deepest it got.
    pub queue: usize,
    /// The deepest its queue got, frames.
    pub max_queue_depth: u64,
    /// Keyframe proposals queued or being committed at most (`usize::MAX`: no limit).
    pub keyframes_in_flight: usize,
    /// Frames dropped because the queue was full (missing from `trajectory.txt`).
    pub dropped_frames: u64,
    /// Keyframe proposals committed as plain frames: as many keyframes were in flight
    /// as allowed (the keyframe rate fell to what the mapping thread sustains).
    pub deferred_keyframes: u64,
    /// Keyframe work that failed.
    pub errors: u64,
    /// A keyframe's whole work, and per part.
    pub keyframe_work: Option<Percentiles>,
    /// Per part of the keyframe work.
    pub keyframe_split: Option<BTreeMap<String, Percentiles>>,
}

/// Process memory sampled over the run, MiB (one decimal; null where unknown).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct MemoryReport {
    /// Sampling period, seconds.
    pub period_s: f64,
    /// The columns of each sample.
    pub columns: Vec<String>,
    /// Every sample, in `columns` order.
    pub samples: Vec<[Option<f64>; 5]>,
    /// The newest sample.
    pub last: Option<[Option<f64>; 5]>,
    /// The largest of each column.
    pub max: MemoryMax,
}

/// The largest of each memory column, MiB.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct MemoryMax {
    /// Resident size.
    pub rss_mib: Option<f64>,
    /// Allocator bytes in use.
    pub in_use_mib: Option<f64>,
    /// Allocator bytes free.
    pub free_mib: Option<f64>,
}

impl Tracking {
    /// The counters of `t`.
    pub fn of(t: &rvipe_slam::tracker::Tracker) -> Self {
        Self {
            poses: t.trajectory().len(),
            initialised: t.initialised(),
            short_warm_up_keyframes: t.short_warm_up(),
            counts: t.stats(),
            feature_failures_upstream: 0,
            prior_scale: Spread::of(t.prior_scales()),
            ba_budget_ms: None,
        }
    }
}

impl PcaSummary {
    /// Of `pca`.
    pub fn of(pca: &rvipe_slam::pca::Pca) -> Self {
        Self {
            input_dim: pca.input_dim,
            components: pca.components(),
            explained: pca.explained(),
        }
    }
}

impl MapSummary {
    /// Of `map`, with the builder's failures.
    pub fn of(map: &rvipe_slam::map::VoxelMap, builder: &crate::mapping::MapBuilder) -> Self {
        Self {
            voxels: map.len(),
            voxel_size: map.config().voxel,
            fused_keyframes: map.fused_keyframes(),
            skipped_unstable_points: map.skipped_unstable(),
            memory_bytes: map.memory_bytes(),
            dropped_voxels: map.dropped(),
            failed_keyframes: builder.failures,
            failed_saves: builder.save_failures,
        }
    }
}

impl Report {
    /// An empty report of `producer` at this schema.
    pub fn new(producer: Producer) -> Self {
        Self {
            schema: SCHEMA_VERSION,
            producer,
            ..Self::default()
        }
    }

    /// Reads `OUT/report.json` (or the file `path`).
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        use anyhow::Context;
        let file = if path.is_dir() {
            path.join("report.json")
        } else {
            path.to_path_buf()
        };
        let bytes = std::fs::read(&file).with_context(|| format!("{}", file.display()))?;
        serde_json::from_slice(&bytes).with_context(|| format!("{}", file.display()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_report_reads_back_as_written() {
        let mut r = Report::new(Producer::Backend);
        r.frames = 7;
        r.latency.age = Some(Percentiles::of(&mut [3.0, 1.0, 2.0]));
        r.tracking = Some(Tracking {
            prior_scale: Spread::of(&[1.0, 0.9, 1.1]),
            ..Tracking::default()
        });
        let json = serde_json::to_string(&r).unwrap();
        assert!(json.contains(r#""producer":"backend""#), "{json}");
        assert_eq!(serde_json::from_str::<Report>(&json).unwrap(), r);
        let spread = r.tracking.unwrap().prior_scale.unwrap();
        assert_eq!((spread.p10, spread.median, spread.p90), (0.9, 1.0, 1.1));
        assert_eq!(r.latency.age.unwrap().p50_ms, Some(2.0));
    }

    #[test]
    fn an_older_or_partial_report_still_reads() {
        let r: Report = serde_json::from_str(r#"{"frames": 3, "complete": true}"#).unwrap();
        assert_eq!((r.frames, r.complete, r.schema), (3, true, 0));
    }
}
