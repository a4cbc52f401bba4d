//! The radio-vipe pipeline behind the `rvipe` command: tracking with keyframe features
//! ([`features`]), the fused map ([`mapping`]), grounding queries ([`grounding`]) and
//! the semantic map metrics ([`semantic_eval`]).

pub mod args;
pub mod config;
pub mod depth_prior;
pub mod features;
pub mod grounding;
#[cfg(feature = "sim")]
pub mod gt_map;
pub mod log;
pub mod map_files;
pub mod map_scale;
pub mod mapping;
pub mod masks;
pub mod memory;
pub mod out_dir;
pub mod outputs;
pub mod pipeline;
pub mod report;
pub mod semantic_eval;
pub mod session;
pub mod simulated;
pub mod stages;
pub mod viewer;
