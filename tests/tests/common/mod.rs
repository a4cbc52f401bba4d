//! What the tracking tests share: a short simulated stream and a tracker for it.

use rvipe_sim::{SceneName, SimConfig};
use rvipe_slam::tracker::{Tracker, TrackerConfig};

/// A 320×240 stream of `scene`, its simulator (for the truth) and a tracker made with
/// `config`.
pub fn setup(
    scene: SceneName,
    config: TrackerConfig,
) -> (rvipe_capture::SimSource, rvipe_sim::Simulator, Tracker) {
    let (w, h) = (320, 240);
    let sim_config = SimConfig {
        width: w,
        height: h,
        ..SimConfig::new(scene)
    };
    let source = rvipe_capture::SimSource::new(sim_config).unwrap();
    let sim = rvipe_sim::Simulator::new(sim_config).unwrap();
    (source, sim, Tracker::new(config, w, h))
}
