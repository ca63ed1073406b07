//! int8 inference of the canonical appearance transformation (CAT) U-Net.
//!
//! `no_std`, no `alloc`. The model blob format, kernels and quantizer are
//! tracked by the project's int8 issue; this crate currently only reserves
//! its place in the workspace and builds for `thumbv7em-none-eabihf`.
#![no_std]
#![forbid(unsafe_code)]
#![deny(missing_docs)]
