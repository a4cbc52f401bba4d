//! The `sim:` input of every command: `sim:SCENE[:WxH][:seed=N]`, parsed in one place.

use crate::{SceneName, SimConfig, SimError};

/// A `sim:` input, `SCENE[:WxH][:seed=N]` (after the `sim:`): the scene, the image
/// size if given (else 640×480, or what the caller has) and the seed (default 0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SimSpec {
    /// Scene.
    pub scene: SceneName,
    /// Image size, pixels, if given.
    pub size: Option<(usize, usize)>,
    /// Seed of textures, camera path phases, people and noise.
    pub seed: u64,
}

impl SimSpec {
    /// Parses `SCENE[:WxH][:seed=N]`.
    pub fn parse(spec: &str) -> Result<Self, SimError> {
        let bad = || SimError::BadSpec(spec.to_string());
        let mut parts = spec.split(':');
        let scene: SceneName = parts.next().ok_or_else(bad)?.parse()?;
        let (mut size, mut seed) = (None, None);
        for part in parts {
            if let Some(n) = part.strip_prefix("seed=") {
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
        })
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
        let spec = Self::parse(rest)?;
        Ok(Some(SimConfig {
            width,
            height,
            seed: spec.seed,
            ..SimConfig::new(spec.scene)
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
