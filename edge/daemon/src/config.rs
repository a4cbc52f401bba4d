//! The tracker's parameters from a `--config` file (`[tracker.SECTION]`, by name; every
//! one with its default in `config/default.toml`) and the command line's overrides,
//! shared by `rvipe run`, `rvipe backend` and the benches.

use anyhow::{Result, bail};

/// A `--config` file: `[tracker.SECTION]` parameters by name.
#[derive(serde::Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct ConfigFile {
    #[serde(default)]
    tracker: rvipe_slam::tracker::TrackerConfig,
}

/// The tracker's parameters: defaults, then the `--config` file's `[tracker.*]` tables,
/// then the command line's `--keyframe-flow` and `--intrinsics`.
pub fn tracker_config(
    config: Option<&std::path::Path>,
    keyframe_flow: Option<f32>,
    intrinsics: Option<&str>,
) -> Result<rvipe_slam::tracker::TrackerConfig> {
    let mut tracker = match config {
        Some(path) => {
            let text = std::fs::read_to_string(path)
                .map_err(|e| anyhow::anyhow!("--config {}: {e}", path.display()))?;
            let file: ConfigFile = toml::from_str(&text).map_err(|e| {
                anyhow::anyhow!("--config {}: {}{}", path.display(), e.message(), hint(&e))
            })?;
            file.tracker
        }
        None => rvipe_slam::tracker::TrackerConfig::default(),
    };
    if let Some(f) = keyframe_flow {
        if !(f.is_finite() && f > 0.0) {
            bail!("--keyframe-flow must be a positive number of grid pixels");
        }
        tracker.keyframes.flow = f;
    }
    if let Some(s) = intrinsics {
        let v: Vec<f64> = s
            .split(',')
            .map(|x| x.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| anyhow::anyhow!("--intrinsics '{s}': {e}; expected fx,fy,cx,cy"))?;
        let [fx, fy, cx, cy] = v[..] else {
            bail!("--intrinsics '{s}': expected four numbers fx,fy,cx,cy");
        };
        if !(fx > 0.0 && fy > 0.0 && [fx, fy, cx, cy].iter().all(|v| v.is_finite())) {
            bail!("--intrinsics '{s}': focal lengths must be positive, all values finite");
        }
        tracker.calibration.intrinsics = Some(rvipe_calib::Pinhole::new(fx, fy, cx, cy));
    }
    tracker
        .validate()
        .map_err(|e| anyhow::anyhow!("tracker parameters: {e}"))?;
    Ok(tracker)
}

/// For an unknown name directly under `[tracker]` (a file from before the parameters
/// sat in sections): where they are now.
fn hint(e: &toml::de::Error) -> &'static str {
    let flat = e.message().contains("expected one of `keyframes`");
    if flat {
        " (the tracker's parameters sit in sections, [tracker.keyframes], [tracker.window], \
         ...: config/default.toml lists each one under its section)"
    } else {
        ""
    }
}

/// Seeds `tracker` for `width × height` frames from an intrinsics model's estimate
/// `[fx, fy, cx, cy]` (pixels): the focal lengths in place of the warm-up's sweep, and
/// the principal point (which a camera that translates without turning cannot give:
/// docs/measurements.md) where it lies inside the image, else the image centre. Returns the
/// seeded horizontal field of view (degrees) and principal point, if it was taken.
pub fn seed_intrinsics(
    tracker: &mut rvipe_slam::tracker::TrackerConfig,
    [fx, fy, cx, cy]: [f64; 4],
    width: usize,
    height: usize,
) -> IntrinsicsSeed {
    let (w, h) = (width as f64, height as f64);
    let fov = 2.0 * (0.5 * w / fx).atan().to_degrees();
    let inside = (0.0..w).contains(&cx) && (0.0..h).contains(&cy);
    if !inside {
        tracing::warn!(
            "intrinsics: the model's principal point ({cx:.1}, {cy:.1}) lies outside the \
             {width}×{height} image; the image centre instead"
        );
    }
    let seeded = inside.then_some([cx, cy]);
    let [px, py] = seeded.unwrap_or([0.5 * (w - 1.0), 0.5 * (h - 1.0)]);
    tracker.calibration.focal_sweep = false;
    tracker.calibration.initial_intrinsics = Some(rvipe_calib::Pinhole::new(fx, fy, px, py));
    tracing::info!(
        "intrinsics: seeded fx {fx:.1}, fy {fy:.1} px ({fov:.1}° horizontal), principal \
         point ({px:.1}, {py:.1})"
    );
    IntrinsicsSeed {
        fov_deg: fov,
        principal_point: seeded,
    }
}

/// What an intrinsics model's estimate seeded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntrinsicsSeed {
    /// Horizontal field of view, degrees.
    pub fov_deg: f64,
    /// Principal point, pixels, where it was taken (inside the image).
    pub principal_point: Option<[f64; 2]>,
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;

    #[test]
    fn the_shipped_config_lists_every_default() {
        let path =
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/default.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let file: ConfigFile = toml::from_str(&text).unwrap();
        assert_eq!(file.tracker, rvipe_slam::tracker::TrackerConfig::default());
        // Every section and field is written out but those the command line or a model
        // sets (`#[serde(skip)]`: the kernel and the intrinsics).
        let table: toml::Table = toml::from_str(&text).unwrap();
        let sections = table["tracker"].as_table().unwrap();
        let fields: Vec<(&str, usize)> = sections
            .iter()
            .map(|(name, s)| (name.as_str(), s.as_table().unwrap().len()))
            .collect();
        let expected = [
            ("anchors", 4),
            ("ba", 8),
            ("calibration", 7),
            ("features", 2),
            ("flow", 4),
            ("keyframes", 4),
            ("priors", 7),
            ("window", 10),
        ];
        assert_eq!(fields, expected);
        let c = tracker_config(Some(&path), Some(1.0), Some("500,500,319.5,239.5")).unwrap();
        assert_eq!(c.keyframes.flow, 1.0);
        assert!(c.calibration.intrinsics.is_some());
    }

    #[test]
    fn a_bad_config_names_what_is_wrong() {
        let dir = std::env::temp_dir().join(format!("rvipe-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for (text, says) in [
            ("[tracker.keyframes]\nflo = 2.0\n", "unknown field `flo`"),
            (
                "[tracker]\nkeyframe_flow = 2.0\n",
                "config/default.toml lists",
            ),
            ("[tracker.window]\nsize = \"ten\"\n", "invalid type"),
            (
                "[tracker.flow]\nlevels = 0\n",
                "flow.levels must be at least 1",
            ),
            (
                "[tracker.ba]\nrefine_rounds = 0\n",
                "ba.refine_rounds must be at least 1",
            ),
            ("[tracker.window]\nwarmup = 20\n", "size at least warmup"),
            (
                "[tracker.priors]\nmap_prior_band = -0.1\n",
                "priors.map_prior_band must be a non-negative number or inf",
            ),
            ("[trackers]\n", "unknown field `trackers`"),
        ] {
            let path = dir.join("c.toml");
            std::fs::write(&path, text).unwrap();
            let e = tracker_config(Some(&path), None, None)
                .unwrap_err()
                .to_string();
            assert!(e.contains(says), "{text:?}: {e}");
        }
        // The embedding term exists only in a build with its feature.
        let path = dir.join("embed.toml");
        std::fs::write(&path, "[tracker.ba]\nembed_weight = 0.1\n").unwrap();
        let embed = tracker_config(Some(&path), None, None);
        if cfg!(feature = "embedding-residual") {
            assert!(embed.is_ok());
        } else {
            let e = embed.unwrap_err().to_string();
            assert!(e.contains("--features embedding-residual"), "{e}");
        }
        let e = tracker_config(Some(&dir.join("missing.toml")), None, None).unwrap_err();
        assert!(e.to_string().contains("missing.toml"));
        let _ = std::fs::remove_dir_all(&dir);
    }
}
