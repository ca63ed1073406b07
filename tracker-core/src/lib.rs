//! Allocation-free direct visual odometry core.
#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]

/// Version of this crate, for reports and firmware banners.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
