//! int8 inference of the canonical appearance transformation (CAT) U-Net,
//! bit-identical on every platform, `no_std` and allocation-free.
//!
//! The CAT (Clement & Kelly 2018) maps an image taken under any illumination
//! to the scene's canonical appearance; this crate runs it on a Cortex-M7 in
//! int8, and gives the host the float reference and the quantizer that make
//! the int8 model.
//!
//! # Modules
//!
//! * [`config`]: [`UNetConfig`] and the shapes, MACs and parameter counts it
//!   implies (all `const fn`).
//! * [`plan`]: where every activation lives in the caller's arena;
//!   [`plan::arena_bytes`] and [`plan::weight_bytes`].
//! * [`format`]: the int8 blob (`.cat8`) and its checked zero-copy view
//!   [`Model`]; [`crc32`] is the checksum shared by the project's file formats.
//! * [`fixed`]: requantization, the integer reciprocal square root and
//!   LeakyReLU, explained bit by bit.
//! * [`kernels`]: the contract every backend meets exactly, and the
//!   backends: [`kernels::generic`] (the scalar reference), [`kernels::fast`]
//!   (optimised portable, with AVX2 and AVX-512 VNNI builds on x86-64),
//!   [`kernels::prepared`] (the optimised backend with a model's weights
//!   laid out once in the caller's storage), [`kernels::dsp`] (Cortex-M dual
//!   16-bit MACs, inline assembly on Armv7E-M) and [`kernels::mve`] (Helium
//!   int8 dot products, inline assembly on Armv8.1-M with MVE).
//! * [`conformance`]: the layer shapes the conformance suites check every
//!   backend on (for a new [`kernels::Kernels`] implementation too).
//! * [`mod@run`]: one inference, `run(&model, &input, &mut output, &mut arena)`.
//! * With the `std` feature: `float` (the float model file `.catf`, seeded
//!   initialisation, the f32 reference forward pass), `quant` (post-training
//!   quantization from calibration frames, and the per-stage comparison of an
//!   int8 model with its float model) and `bench` (timing helpers of the
//!   benchmarks, the time of every stage of an inference).
//!
//! The byte layouts of both model files are in `docs/model-format.md`.
//!
//! # Example
//!
//! ```
//! # #[cfg(feature = "std")] {
//! use cat_int8::{float::FloatModel, quant, run, Model, UNetConfig};
//! let mut config = UNetConfig::micro();
//! config.height = 24; // a small image keeps the example quick
//! config.width = 32;
//! config.levels = 4;
//! let float = FloatModel::random(config, 7).unwrap();
//! let frame = vec![0.5f32; config.input_len()];
//! let q = quant::quantize(&float, &[frame], &quant::QuantOptions::default()).unwrap();
//! let model = Model::parse(&q.blob).unwrap();
//! let mut arena = vec![0u8; model.arena_bytes()];
//! let mut output = vec![0u8; config.output_len()];
//! run(&model, &vec![128u8; config.input_len()], &mut output, &mut arena).unwrap();
//! # }
//! ```
#![no_std]
// Only these modules may use `unsafe`: the `tract-linalg` backend (its API
// is `unsafe`), the DSP backend's inline assembly on Armv7E-M, the Helium
// backend's on Armv8.1-M with MVE, and the optimised backend's AVX2 and
// AVX-512 VNNI builds on x86-64 hosts (their calls and vector loads).
#![cfg_attr(
    not(any(
        feature = "tract",
        cat_int8_dsp_asm,
        cat_int8_mve_asm,
        all(feature = "std", target_arch = "x86_64")
    )),
    forbid(unsafe_code)
)]
#![cfg_attr(
    any(
        feature = "tract",
        cat_int8_dsp_asm,
        cat_int8_mve_asm,
        all(feature = "std", target_arch = "x86_64")
    ),
    deny(unsafe_code)
)]
#![deny(missing_docs)]

#[cfg(feature = "std")]
extern crate std;

pub mod config;
pub mod conformance;
/// CRC-32 (IEEE 802.3: reflected polynomial `0xEDB88320`, initial value and final XOR
/// `0xFFFFFFFF`; check value `0xCBF43926`), the checksum of the model files.
pub use crc32fast::hash as crc32;
pub mod fixed;
pub mod format;
pub mod kernels;
pub mod plan;
pub mod rng;
pub mod run;

#[cfg(feature = "std")]
pub mod bench;
#[cfg(feature = "std")]
pub mod float;
#[cfg(feature = "std")]
pub mod quant;

pub use config::{ConfigError, UNetConfig};
pub use format::{FormatError, Model};
pub use plan::{arena_bytes, weight_bytes};
pub use run::{run, run_observed, run_with, RunError, Stats};
