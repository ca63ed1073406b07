//! Dataset input and output: calibration, images, trajectories, the dataset readers (TUM
//! RGB-D layout, ETHL, Virtual KITTI, KITTI odometry), stereo matching and the `--dataset`
//! option that loads any of them.

pub mod camera;
pub mod ethl;
pub mod image;
pub mod kitti;
pub mod preprocess;
pub mod spec;
pub mod stereo;
pub mod trajectory;
pub mod tum;
pub mod vkitti;
