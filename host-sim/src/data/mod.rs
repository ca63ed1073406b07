//! Dataset input and output: calibration, images, trajectories and the TUM RGB-D layout.

pub mod camera;
pub mod image;
pub mod preprocess;
pub mod trajectory;
pub mod tum;
