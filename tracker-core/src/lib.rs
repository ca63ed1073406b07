//! `tracker-core`: the allocation-free direct visual localization core of the CAT system.
//!
//! It implements the keyframe-based direct RGB-D (or stereo) visual odometry of
//! Clement & Kelly, "How to Train a CAT" (RA-L 2018), Section III, for hosts and boards
//! alike: `no_std`, no `alloc`, all storage provided by the caller and fixed at
//! construction, `f32` arithmetic with `libm` only, so that x86, aarch64 and Cortex-M
//! produce bit-identical poses from the same frames.
//!
//! The modules follow the data path:
//! - [`math`], [`lie`]: 3-vectors, SO(3)/SE(3) with exp/log, adjoint and Jacobians;
//! - [`camera`]: the pinhole model and its inverse, per-level intrinsics, depth or disparity;
//! - [`image`], [`pyramid`]: checked image views, blur-and-halve pyramids;
//! - [`keyframe`]: point selection and the per-keyframe precomputation;
//! - [`align`]: inverse compositional Gauss-Newton with per-pixel covariance and Huber IRLS;
//! - [`vo`]: the tracker (keyframe policy, prediction, tracked/lost decision, recovery,
//!   the presets);
//! - [`map`], [`crc32`]: keyframe maps collected during odometry and their checked file;
//! - [`reloc`]: relocalization against the map keyframes that share the most view with
//!   the predicted camera, with a recovery search after lost frames (teach and repeat).
//!
//! # Panics
//! No public function panics on any input. Sizes are checked once (at construction,
//! per frame): the buffer lengths ([`pyramid::pyramid_len`], [`vo::Buffers::f32_len`],
//! [`vo::Config::points_capacity`]) saturate at `usize::MAX` instead of wrapping, so a
//! size whose storage would overflow `usize` (on a 32-bit target too) is refused with an
//! error; helpers that take caller-given slices check them at entry (or are
//! crate-private), and the inner loops run without checks. The one exception is by
//! contract: [`math::Mat3::row`] and [`math::Mat3::col`] with an index past 2, as
//! indexing an array would.
#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
// Index loops read like the matrix formulas they implement.
#![allow(clippy::needless_range_loop)]
// `!(x <= limit)` is deliberately true when `x` is NaN: a NaN statistic fails its test.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

#[cfg(any(test, feature = "std"))]
extern crate std;

pub mod align;
pub mod camera;
/// CRC-32 (IEEE 802.3: reflected polynomial `0xEDB88320`, initial value and final XOR
/// `0xFFFFFFFF`; check value `0xCBF43926`) of the map file's sections.
pub use crc32fast::hash as crc32;
pub mod image;
pub mod keyframe;
pub mod lie;
pub mod map;
pub mod math;
pub mod pyramid;
pub mod reloc;
pub mod vo;

#[cfg(any(test, feature = "test-util"))]
pub mod test_util;

#[cfg(test)]
mod depth_tests;
#[cfg(test)]
mod recovery_tests;
#[cfg(test)]
mod refine_tests;
#[cfg(test)]
mod reloc_tests;
#[cfg(test)]
mod tests;

pub use align::{Affine, AlignConfig};
pub use camera::{DepthSource, PinholeCamera};
pub use keyframe::{KeyPoint, KeyframeView};
pub use lie::{Se3, So3};
pub use map::{KeyframeMap, MapBuilder, MapError, MapMeta, MapView};
pub use math::{Mat3, Vec3};
pub use pyramid::Gray;
pub use reloc::{RelocError, RelocResult, RelocStats, Relocalizer};
pub use vo::{Buffers, Config, Frame, LostReason, Status, TrackError, TrackResult, Tracker};

/// Version of this crate, for reports and firmware banners.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
