//! The `sim:` input of every command: `sim:SCENE[:WxH][:seed=N][:fov=DEG]`, parsed in
//! one place.

use crate::{SceneName, SimConfig, SimError};

/// A `sim:` input, `SCENE[:WxH][:seed=N][:fov=DEG]` (after the `sim:`): the scene, the
/// image size if given (else 640×480, or what the caller has), the seed (default 0) and
/// the camera's horizontal field of view (default about 62°).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimSpec {
    /// Scene.
    pub scene: SceneName,
    /// Image size, pixels, if given.
    pub size: Option<(usize, usize)>,
    /// Seed of textures, camera path phases, people and noise.
    pub seed: u64,
    /// Horizontal field of view, degrees, if given.
    pub fov_deg: Option<f64>,
}

impl SimSpec {
    /// Parses `SCENE[:WxH][:seed=N][:fov=DEG]`.
    pub fn parse(spec: &str) -> Result<Self, SimError> {
        let bad = || SimError::BadSpec(spec.to_string());
        let mut parts = spec.split(':');
        let scene: SceneName = parts.next().ok_or_else(bad)?.parse()?;
        let (mut size, mut seed, mut fov_deg) = (None, None, None);
        for part in parts {
            if let Some(f) = part.strip_prefix("fov=") {
                let f: f64 = f.parse().map_err(|_| bad())?;
                if !(10.0..=170.0).contains(&f) || fov_deg.replace(f).is_some() {
                    return Err(bad());
                }
            } else if let Some(n) = part.strip_prefix("seed=") {
                if seed.replace(n.parse().map_err(|_| bad())?).is_some() {
                    return Err(bad());
                }
            } else {
                let (w, h) = part.split_once('x').ok_or_else(bad)?;
                let wh = (w.parse().map_err(|_| bad())?, h.parse().map_err(|_| bad())?);
                if size.replace(wh).is_some() {
                    return Err(bad());
                }
            }
        }
        Ok(Self {
            scene,
            size,
            seed: seed.unwrap_or(0),
            fov_deg,
        })
    }

    /// The simulation it names (640×480 unless it gives a size).
    pub fn config(&self) -> SimConfig {
        let (width, height) = self.size.unwrap_or((640, 480));
        SimConfig {
            width,
            height,
            seed: self.seed,
            fov_deg: self.fov_deg,
            ..SimConfig::new(self.scene)
        }
    }

    /// The simulation of `sim:INPUT` at `width × height` (the frames' size), or `None`
    /// for an input that is not `sim:`.
    pub fn config_of(
        input: &str,
        width: usize,
        height: usize,
    ) -> Result<Option<SimConfig>, SimError> {
        let Some(rest) = input.strip_prefix("sim:") else {
            return Ok(None);
        };
        Ok(Some(SimConfig {
            width,
            height,
            ..Self::parse(rest)?.config()
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_spec_takes_its_size_and_seed_in_any_order() {
        let s = SimSpec::parse("walking_rpy:320x240:seed=7").unwrap();
        assert_eq!(
            (s.scene, s.size, s.seed),
            (SceneName::WalkingRpy, Some((320, 240)), 7)
        );
        assert_eq!(SimSpec::parse("walking_rpy:seed=7:320x240").unwrap(), s);
        let wide = SimSpec::parse("walking_rpy:fov=90:seed=7:320x240").unwrap();
        assert_eq!(wide.fov_deg, Some(90.0));
        let c = SimSpec::config_of("sim:static_xyz:fov=90", 640, 480)
            .unwrap()
            .unwrap();
        assert!((c.camera().fx - 320.0).abs() < 1e-9, "{:?}", c.camera());
        let plain = SimSpec::parse("static_xyz").unwrap();
        assert_eq!((plain.size, plain.seed), (None, 0));
        let c = SimSpec::config_of("sim:static_xyz:seed=3", 64, 48)
            .unwrap()
            .unwrap();
        assert_eq!((c.width, c.height, c.seed), (64, 48, 3));
        assert_eq!(SimSpec::config_of("images:/x", 64, 48).unwrap(), None);
    }

    #[test]
    fn a_bad_spec_is_an_error_naming_it() {
        for bad in [
            "static_xyz:seed=x",
            "static_xyz:64",
            "static_xyz:seed=1:seed=2",
            "static_xyz:64x48:32x24",
            "static_xyz:",
            "static_xyz:fov=5",
            "static_xyz:fov=wide",
        ] {
            let e = SimSpec::parse(bad).unwrap_err();
            assert!(e.to_string().contains(bad), "{bad}: {e}");
        }
        assert!(matches!(
            SimSpec::parse("kitchen"),
            Err(SimError::UnknownScene(_))
        ));
    }
}
