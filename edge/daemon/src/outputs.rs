//! The files a run or a backend writes into its output folder, each with an atomic
//! rename: a crash or a full disk leaves the previous complete version, never a torn
//! or shorter file.

use anyhow::{Context, Result};
use rvipe_calib::StampedPose;
use rvipe_formats::tum::{TRAJECTORY_HEADER, push_trajectory_lines, write_trajectory};
use rvipe_formats::write_atomic;
use rvipe_slam::tracker::{FinalCursor, Tracker};
use std::io::{Seek, SeekFrom, Write};
use std::path::Path;

/// `trajectory.txt` (every frame with a pose, TUM, camera-to-world) and
/// `keyframes.txt` (the keyframes' stamps); returns how many keyframes.
pub fn write_trajectories(out: &Path, tracker: &Tracker) -> Result<usize> {
    write_trajectory(&out.join("trajectory.txt"), &tracker.trajectory())?;
    let keyframes = tracker.keyframe_trajectory();
    let stamps: String = keyframes
        .iter()
        .map(|p| format!("{:.6}\n", p.timestamp_s))
        .collect();
    write_atomic(&out.join("keyframes.txt"), stamps.as_bytes())?;
    Ok(keyframes.len())
}

/// `trajectory.txt` and `keyframes.txt` kept up to date while a run goes on, each
/// update a new file renamed over the old one, so a reader never sees either torn or
/// shorter: the poses that will not change again ([`Tracker::final_poses_since`]) are
/// formatted once and kept as the file's first part, which the kernel copies
/// (`std::fs::copy`) into the new file before the window's poses
/// ([`Tracker::live_poses`]) are written after them; the keyframe stamps are appended
/// the same way. Should the tracker ever hand over poses out of time order, the writer
/// falls back to rewriting both files whole.
#[derive(Debug, Default)]
pub struct TrajectoryWriter {
    /// The final poses written so far.
    cursor: FinalCursor,
    /// Bytes of `trajectory.txt` that hold its header and final poses.
    final_bytes: u64,
    /// The newest final pose's stamp (none written yet: none).
    final_until_s: Option<f64>,
    keyframes_written: usize,
    /// Bytes of `keyframes.txt` written so far.
    stamp_bytes: u64,
    /// Whether each file was started (a stale one from an earlier run cut to nothing).
    started: bool,
    stamps_started: bool,
    /// Out of time order once: both files rewritten whole from then on.
    whole: bool,
    /// Bytes the last update wrote.
    last_bytes: usize,
    text: String,
}

/// Replaces `path` by its first `kept` bytes (none: nothing of it) followed by `text`,
/// through `PATH.tmp` and a rename; a failed write (a full disk) leaves `path` as it
/// was and no temporary file.
fn replace_keeping(path: &Path, kept: Option<u64>, text: &str) -> std::io::Result<()> {
    let mut tmp = path.as_os_str().to_owned();
    tmp.push(".tmp");
    let tmp = std::path::PathBuf::from(tmp);
    let written = (|| {
        let mut file = match kept {
            Some(bytes) => {
                std::fs::copy(path, &tmp)?;
                let file = std::fs::OpenOptions::new().write(true).open(&tmp)?;
                file.set_len(bytes)?;
                file
            }
            None => std::fs::File::create(&tmp)?,
        };
        file.seek(SeekFrom::End(0))?;
        file.write_all(text.as_bytes())?;
        std::fs::rename(&tmp, path)
    })();
    if written.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    written
}

/// Whether final poses `fresh` and then the window's `live` (each in time order) all
/// come after the final poses written up to `final_until_s`, and `live` after `fresh`:
/// the file's final part can then stay as it is.
fn continues(final_until_s: Option<f64>, fresh: &[StampedPose], live: &[StampedPose]) -> bool {
    let after = |poses: &[StampedPose], t: Option<f64>| {
        t.is_none_or(|t| poses.first().is_none_or(|p| p.timestamp_s > t))
    };
    let until = fresh.last().map(|p| p.timestamp_s).or(final_until_s);
    after(fresh, final_until_s) && after(live, until)
}

impl TrajectoryWriter {
    /// Brings both files in `out` up to `tracker`'s estimate; returns how many
    /// keyframes. Nothing counts as written unless the update succeeds (a failed one
    /// is redone in full by the next).
    pub fn update(&mut self, out: &Path, tracker: &Tracker) -> Result<usize> {
        if self.whole {
            return write_trajectories(out, tracker);
        }
        let mut cursor = self.cursor;
        let fresh = tracker.final_poses_since(&mut cursor);
        let live = tracker.live_poses();
        let until = fresh.last().map(|p| p.timestamp_s).or(self.final_until_s);
        if !continues(self.final_until_s, &fresh, &live) {
            tracing::warn!("outputs: poses out of time order; rewriting the trajectory whole");
            self.whole = true;
            return write_trajectories(out, tracker);
        }
        self.text.clear();
        if !self.started {
            self.text.push_str(TRAJECTORY_HEADER);
        }
        push_trajectory_lines(&mut self.text, &fresh);
        let final_len = self.text.len() as u64;
        push_trajectory_lines(&mut self.text, &live);
        let path = out.join("trajectory.txt");
        let kept = self.started.then_some(self.final_bytes);
        replace_keeping(&path, kept, &self.text).with_context(|| format!("{}", path.display()))?;
        (self.cursor, self.final_until_s) = (cursor, until);
        self.final_bytes += final_len;
        self.last_bytes = self.text.len();
        // The trajectory's part stands whatever happens to the stamps.
        self.started = true;
        self.text.clear();
        let count = tracker.keyframe_count();
        for t in (self.keyframes_written..count).filter_map(|n| tracker.keyframe_stamp(n)) {
            self.text.push_str(&format!("{t:.6}\n"));
        }
        let list = out.join("keyframes.txt");
        let kept = self.stamps_started.then_some(self.stamp_bytes);
        replace_keeping(&list, kept, &self.text).with_context(|| format!("{}", list.display()))?;
        self.stamps_started = true;
        self.stamp_bytes += self.text.len() as u64;
        self.last_bytes += self.text.len();
        self.keyframes_written = count;
        Ok(count)
    }

    /// Bytes the last [`Self::update`] wrote (both files).
    pub fn last_bytes(&self) -> usize {
        self.last_bytes
    }
}

/// The keyframes' poses of a run's output folder: the lines of `trajectory.txt` whose
/// stamps `keyframes.txt` lists (every line where there is no `keyframes.txt`). The map
/// was fused from the keyframes, so it is aligned by them.
pub fn read_keyframe_trajectory(out: &Path) -> Result<Vec<rvipe_calib::StampedPose>> {
    let mut poses = rvipe_formats::tum::read_trajectory(&out.join("trajectory.txt"))?;
    let list = out.join("keyframes.txt");
    if list.exists() {
        let text = std::fs::read_to_string(&list).with_context(|| format!("{}", list.display()))?;
        let stamps: Vec<f64> = text
            .lines()
            .filter(|l| !l.trim().is_empty())
            .map(|l| l.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .with_context(|| format!("{}: a stamp per line", list.display()))?;
        poses.retain(|p| stamps.iter().any(|t| (t - p.timestamp_s).abs() < 1e-5));
    }
    Ok(poses)
}

/// `intrinsics.json`: the estimate in use, full-resolution pixels, and how well it is
/// known.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct IntrinsicsFile {
    /// Focal lengths, pixels.
    pub fx: f64,
    /// See `fx`.
    pub fy: f64,
    /// Principal point, pixels.
    pub cx: f64,
    /// See `cx`.
    pub cy: f64,
    /// Image size, pixels.
    pub width: usize,
    /// See `width`.
    pub height: usize,
    /// One standard deviation of `fx` (and `fy`), pixels; null where unknown (given,
    /// seeded, or a score that does not curve).
    #[serde(default)]
    pub fx_sigma: Option<f64>,
    /// One standard deviation of `cx` and of `cy`, pixels: the calibration's score
    /// curvature, or the prior's where it kept the image centre; null where unknown
    /// (given or seeded).
    #[serde(default)]
    pub cx_sigma: Option<f64>,
    /// See `cx_sigma`.
    #[serde(default)]
    pub cy_sigma: Option<f64>,
    /// What determined the focal length: `given`, `seeded`, `motion`, `rotation`,
    /// `lines` (the warm-up's straight lines, where the motion did not) or `prior`
    /// (neither did: the default field of view is kept).
    #[serde(default)]
    pub source: String,
}

impl IntrinsicsFile {
    /// What `tracker` uses now at `width × height`.
    pub fn of(tracker: &Tracker, width: usize, height: usize) -> Self {
        let k = tracker.intrinsics();
        let sweep = tracker.focal_sweep();
        let pp_sigma = sweep.and_then(|s| s.principal_point_sigma);
        let source = match sweep {
            _ if tracker.config().calibration.intrinsics.is_some() => "given".to_string(),
            Some(s) => s.observed_by.name().to_string(),
            None if tracker.config().calibration.initial_intrinsics.is_some() => {
                "seeded".to_string()
            }
            None => "prior".to_string(),
        };
        Self {
            fx: k.fx,
            fy: k.fy,
            cx: k.cx,
            cy: k.cy,
            width,
            height,
            fx_sigma: sweep.and_then(|s| s.focal_sigma(k.fx)),
            cx_sigma: pp_sigma.map(|s| s[0]),
            cy_sigma: pp_sigma.map(|s| s[1]),
            source,
        }
    }
}

/// Writes [`IntrinsicsFile`] of `tracker` into `out`.
pub fn write_intrinsics(out: &Path, tracker: &Tracker, width: usize, height: usize) -> Result<()> {
    let mut json = serde_json::to_string_pretty(&IntrinsicsFile::of(tracker, width, height))?;
    json.push('\n');
    write_atomic(&out.join("intrinsics.json"), json.as_bytes())?;
    Ok(())
}

/// The end of a run (`rvipe run` or a backend): the window solved and retired into the
/// map, every output written whole, each tried even when one before it failed (a full
/// disk: the trajectory comes first); returns how many keyframes, or the first failure.
/// `frames` are the `(sequence number, stamp)` of the frames tracked (for the ground
/// truth of a `sim:` input).
pub fn finish_outputs(
    out: &Path,
    tracker: &mut Tracker,
    builder: Option<&mut crate::mapping::MapBuilder>,
    input: Option<&str>,
    frames: &[(u64, f64)],
    (w, h): (usize, usize),
) -> Result<usize> {
    let finished = tracker.finish();
    if let Some(k) = tracker.short_warm_up() {
        tracing::warn!(
            "the input ended during the warm-up: initialised at the end on {k} keyframes \
             (of {}): focal length and depth from less motion than the warm-up's",
            tracker.config().window.warmup
        );
    }
    let keyframes = write_trajectories(out, tracker);
    let rest = [
        write_intrinsics(out, tracker, w, h),
        input.map_or(Ok(()), |input| {
            crate::simulated::write_groundtruth(out, input, w, h, frames)
        }),
        builder.map_or(Ok(()), |b| b.fuse_retired(tracker).and_then(|()| b.save())),
        finished.map_err(anyhow::Error::from),
    ];
    let keyframes = keyframes?;
    rest.into_iter().collect::<Result<Vec<()>>>()?;
    Ok(keyframes)
}

/// `report.json`.
pub fn write_report(out: &Path, report: &crate::report::Report) -> Result<()> {
    let mut json = serde_json::to_string_pretty(report)?;
    json.push('\n');
    write_atomic(&out.join("report.json"), json.as_bytes())?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rvipe_capture::FrameSource;
    use rvipe_sim::{SceneName, SimConfig};
    use rvipe_slam::tracker::{KeyframeConfig, TrackerConfig, WindowConfig};

    #[test]
    fn the_final_part_stays_only_while_the_poses_come_in_time_order() {
        let at = |t: f64| StampedPose {
            timestamp_s: t,
            world_from_camera: rvipe_calib::Se3::identity(),
        };
        let (a, b, c) = (at(1.0), at(2.0), at(3.0));
        assert!(continues(None, &[], &[]));
        assert!(continues(None, &[a, b], &[c]));
        assert!(continues(Some(0.5), &[a], &[b, c]));
        assert!(continues(Some(1.0), &[], &[b]));
        // A final pose at or before what was written, or a window pose before a final one.
        assert!(!continues(Some(1.0), &[a], &[c]));
        assert!(!continues(Some(2.5), &[], &[b]));
        assert!(!continues(None, &[b], &[a]));
    }

    #[test]
    fn the_trajectory_written_as_a_run_goes_on_is_the_whole_one_and_rewrites_only_its_window() {
        let dir = std::env::temp_dir().join(format!("rvipe-trajectory-{}", std::process::id()));
        let (whole, live) = (dir.join("whole"), dir.join("live"));
        for d in [&whole, &live] {
            std::fs::create_dir_all(d).unwrap();
        }
        // A stale file from an earlier run is replaced, not appended to.
        std::fs::write(live.join("trajectory.txt"), "stale\n".repeat(1000)).unwrap();
        let (w, h) = (320, 240);
        let config = SimConfig {
            width: w,
            height: h,
            ..SimConfig::new(SceneName::StaticXyz)
        };
        let tracker_config = TrackerConfig {
            keyframes: KeyframeConfig {
                flow: 1.0,
                ..Default::default()
            },
            window: WindowConfig {
                size: 6,
                ..Default::default()
            },
            ..TrackerConfig::default()
        };
        let mut tracker = Tracker::new(tracker_config, w, h);
        let mut source = rvipe_capture::SimSource::new(config).unwrap();
        let mut pixels = vec![0u8; 3 * w * h];
        let mut writer = TrajectoryWriter::default();
        let (mut updates, mut retired) = (0, 0);
        // A reader polling the file the whole time: every version it sees parses whole
        // and holds no fewer poses than the one before.
        let done = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
        let reader = {
            let (done, path) = (std::sync::Arc::clone(&done), live.join("trajectory.txt"));
            std::thread::spawn(move || {
                let (mut reads, mut most) = (0usize, 0usize);
                while !done.load(std::sync::atomic::Ordering::Relaxed) {
                    let Ok(text) = std::fs::read_to_string(&path) else {
                        continue;
                    };
                    if !text.starts_with("stale") {
                        let poses = rvipe_formats::tum::parse_trajectory(&text, &path)
                            .unwrap_or_else(|e| panic!("torn: {e}"));
                        assert!(poses.len() >= most, "{} poses after {most}", poses.len());
                        most = poses.len();
                        reads += 1;
                    }
                }
                reads
            })
        };
        for _ in 0..220 {
            let meta = source.next_frame(&mut pixels).unwrap().unwrap();
            if !tracker
                .process(rvipe_slam::tracker::Frame::rgb(&pixels, meta.timestamp_s))
                .unwrap()
                .keyframe
            {
                continue;
            }
            retired += tracker.take_retired().len();
            let keyframes = writer.update(&live, &tracker).unwrap();
            write_trajectories(&whole, &tracker).unwrap();
            for name in ["trajectory.txt", "keyframes.txt"] {
                let read = |d: &Path| std::fs::read_to_string(d.join(name)).unwrap();
                assert_eq!(
                    read(&live),
                    read(&whole),
                    "{name} after keyframe {keyframes}"
                );
            }
            let size = std::fs::metadata(live.join("trajectory.txt"))
                .unwrap()
                .len() as usize;
            if retired > 6 {
                // Well past the window: the final part is kept, not written again.
                assert!(
                    writer.last_bytes() < size * 3 / 4,
                    "{} bytes written of {size}",
                    writer.last_bytes()
                );
            }
            updates += 1;
        }
        assert!(
            retired > 6 && updates > 12,
            "{retired} retired, {updates} updates"
        );
        done.store(true, std::sync::atomic::Ordering::Relaxed);
        let reads = reader.join().unwrap();
        assert!(reads > updates, "{reads} reads");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
