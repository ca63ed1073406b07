//! The host side of the CAT localization system, in layers along the data path; each layer
//! uses only the layers before it (and the support modules):
//!
//! 1. [`data`]: dataset files to frames. Calibration, images, trajectories, the paper's
//!    preprocessing, one reader per dataset behind [`data::SequenceReader`], the dataset
//!    families and their facts ([`data::DatasetKind`]), which conditions are evaluated
//!    together ([`data::plan`]), the synthetic renderer ([`data::synth`]), the relighting
//!    of a real teach run from its own depth ([`data::relight`]) and the firmware's frame
//!    stream ([`data::stream`]).
//! 2. [`pipeline`]: frames to the tracker's results. A [`pipeline::Variant`] (without CAT,
//!    affine, float CAT, int8 CAT) with its model ([`pipeline::cat`]) and tracker preset
//!    turns frames into the tracker's input and runs visual odometry, mapping or
//!    relocalization.
//! 3. [`runs`]: what a run leaves on disk (trajectory, ground truth, per-frame CSV,
//!    metrics), written in one place.
//! 4. [`eval`]: the paper's metrics of a trajectory, what a run reports
//!    ([`eval::run::RunReport`]), and every variant over a dataset's conditions
//!    ([`eval::dataset`]).
//! 5. [`report`]: the paper's tables as Markdown and CSV, plots, the demo's report, the
//!    relighting's example panels.
//! 6. [`commands`]: the `host-sim` command line; every command is a thin function over the
//!    layers above, so tests call the same code the CLI runs.
//!
//! Beside the path: `train` (feature `train`) trains the CAT with burn, and
//! `host-sim quantize` ([`commands::quantize`]) makes the int8 model the firmware runs.
//! Support: [`error`] (the one error type), [`convert`] (host and core types, option
//! parsers), [`progress`] (progress bars), [`rng`] (the one seeded generator).
//!
//! ```text
//! host_sim
//! ├── data        dataset readers, DatasetKind, plans, synth renderer, relight, frame stream
//! ├── pipeline    Variant, Cat (float / int8 engine), Pipeline: input, vo, map, reloc
//! ├── runs        RunDir: trajectory.txt, groundtruth.txt, frames.csv, metrics.json
//! ├── eval        trajectory metrics, RunReport, dataset evaluation (Tables I and II)
//! ├── report      tables (Markdown, CSV), plots, demo report, relight panels
//! ├── commands    demo, tables, vo, map, reloc, cat, synth, relight, eval, quantize, study, train
//! ├── train       (feature `train`) the U-Net in burn, training, export to .catf
//! └── error, convert, progress, rng
//! ```
#![deny(missing_docs)]
#![forbid(unsafe_code)]

pub mod commands;
pub mod convert;
pub mod data;
pub mod error;
pub mod eval;
pub mod pipeline;
pub mod progress;
pub mod report;
pub mod rng;
pub mod runs;
#[cfg(feature = "train")]
pub mod train;

pub use error::{Error, Result};

/// A rigid transform in double precision on the host; trajectories are camera-to-world.
pub type Pose = nalgebra::Isometry3<f64>;
