//! The host side of the CAT localization system: dataset readers and the synthetic
//! renderer, the runner that feeds dataset frames to `tracker-core`, the paper's
//! metrics, and the reports. Every command of the `host-sim` binary is a thin
//! function over this library, so tests call the same code the CLI runs.
#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod cat;
pub mod convert;
pub mod data;
pub mod demo;
pub mod error;
pub mod metrics;
pub mod progress;
pub mod quantize;
pub mod relight;
pub mod reloc;
pub mod report;
#[cfg(feature = "train")]
pub mod speed;
pub mod stream;
pub mod study;
pub mod synth;
pub mod tables;
#[cfg(feature = "train")]
pub mod train;
pub mod vo;

pub use error::{Error, Result};

/// A rigid transform in double precision on the host; trajectories are camera-to-world.
pub type Pose = nalgebra::Isometry3<f64>;
