//! Host simulator for the ADR-MVS kernel: synthetic aerial scenes, WHU / LuoJia dataset IO,
//! benchmark metrics, pictures and point clouds, and baselines. The `adr-mvs` binary is a thin
//! command line over these modules.

pub mod baseline;
pub mod camera;
pub mod cli;
pub mod dataset;
pub mod error;
pub mod legend;
pub mod metrics;
pub mod pfm;
pub mod pictures;
pub mod pointcloud;
pub mod profile;
pub mod report;
pub mod seams;
pub mod synth;
pub mod tiling;

pub use error::{Result, SimError};
