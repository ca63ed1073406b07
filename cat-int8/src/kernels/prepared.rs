//! The optimised backend with a model's weights laid out once, in storage
//! the caller provides (no allocation).
//!
//! [`Fast`] lays out each layer's weights in the form its widest build
//! multiplies every time the layer runs. [`Prepared`] does it once per
//! model, into a byte buffer of [`Prepared::bytes`], and then runs as
//! [`Fast`] with that layout: the same bytes out, fewer instructions.
//!
//! ```
//! # #[cfg(feature = "std")] {
//! use cat_int8::kernels::prepared::Prepared;
//! use cat_int8::{float::FloatModel, quant, run_with, Model, UNetConfig};
//! let mut config = UNetConfig::micro();
//! (config.height, config.width, config.levels) = (24, 32, 4);
//! let float = FloatModel::random(config, 7).unwrap();
//! let q = quant::quantize(&float, &[vec![0.5f32; config.input_len()]], &Default::default()).unwrap();
//! let model = Model::parse(&q.blob).unwrap();
//! let mut storage = vec![0u8; Prepared::bytes(&model)];
//! let prepared = Prepared::new(&model, &mut storage).unwrap();
//! let mut arena = vec![0u8; model.arena_bytes()];
//! let mut output = vec![0u8; config.output_len()];
//! run_with(&prepared, &model, &vec![128u8; config.input_len()], &mut output, &mut arena).unwrap();
//! # }
//! ```
//!
//! Which layout, and so how many bytes, depends on the build the CPU runs:
//! with the AVX-512 VNNI build (x86-64 hosts with `std`), every
//! convolution's int8 weights in `VPDPBUSD` order and its biases with the
//! input zero point folded in (`fast/vnni/layout.rs`), about the size of
//! the blob's weights; with the AVX2 build, the `i16` pair words the panel
//! and direct drivers unpack for each block of channels and parity class
//! ([`super::panel::lay_out`]), about twice that; every other build has no
//! prepared layout yet (0 bytes: [`Prepared`] then runs exactly as
//! [`Fast`]).
//!
//! A layer is found by identity: the prepared layout is used for a layer
//! whose weight and bias slices are the very ones of the model it was made
//! from (and whose input zero point is the same); any other layer runs as
//! [`Fast`] runs it. The storage is borrowed for as long as the
//! [`Prepared`] lives, so it cannot change under it.

use super::fast::Fast;
use super::{ConvLayer, Kernels, NormLayer};
use crate::config::MAX_STAGES;
use crate::format::Model;

/// Alignment of the layout in the storage (the vector loads' width).
const ALIGN: usize = 64;

/// The storage given to [`Prepared::new`] is too small.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct StorageTooSmall {
    /// Bytes needed ([`Prepared::bytes`]).
    pub needed: usize,
    /// Bytes given.
    pub found: usize,
}

impl core::fmt::Display for StorageTooSmall {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "weight layout storage has {} bytes, the model needs {}",
            self.found, self.needed
        )
    }
}

impl core::error::Error for StorageTooSmall {}

/// One laid-out convolution: the slices it was made from, and its layout.
#[derive(Clone, Copy, Debug)]
struct Laid<'a> {
    weights: &'a [u8],
    bias: &'a [u8],
    zero_point: i32,
    #[cfg_attr(not(all(feature = "std", target_arch = "x86_64")), allow(dead_code))]
    data: &'a [u8],
}

impl Laid<'_> {
    /// Whether `layer` is the layer this was made from.
    fn is(&self, layer: &ConvLayer<'_>) -> bool {
        core::ptr::eq(self.weights, layer.weights)
            && core::ptr::eq(self.bias, layer.bias)
            && self.zero_point == layer.input_zero_point
    }
}

/// The optimised backend with the weights of one model laid out in the
/// caller's storage (see the module documentation).
#[derive(Clone, Copy, Debug)]
pub struct Prepared<'a> {
    layers: [Option<Laid<'a>>; MAX_STAGES],
}

/// Bytes of the layout of stage `s`'s convolution of `model` on this CPU (0
/// where none is made).
fn layer_bytes(model: &Model<'_>, s: usize) -> usize {
    #[cfg(all(feature = "std", target_arch = "x86_64"))]
    if let Some(layer) = model.conv_layer(s) {
        if super::fast::vnni::detected() {
            if let Some(p) = super::fast::vnni::layout::Problem::new(&layer) {
                return p.bytes();
            }
        } else if super::fast::avx2::detected() {
            return super::panel::layout_groups(&layer.shape)
                .map_or(0, |n| n * core::mem::size_of::<super::panel::Group>());
        }
    }
    let _ = (model, s);
    0
}

impl<'a> Prepared<'a> {
    /// Bytes of storage [`Prepared::new`] needs for `model` on this CPU
    /// (the layout and room to align it; 0 where there is no layout).
    pub fn bytes(model: &Model<'_>) -> usize {
        let laid: usize = (0..model.stage_count())
            .map(|s| layer_bytes(model, s))
            .sum();
        if laid == 0 {
            0
        } else {
            laid + ALIGN - 1
        }
    }

    /// Lays out `model`'s weights in `storage` (its contents on entry do not
    /// matter).
    ///
    /// # Errors
    /// [`StorageTooSmall`] when `storage` has fewer than
    /// [`Prepared::bytes`] bytes; checked before anything is written.
    pub fn new(model: &Model<'a>, storage: &'a mut [u8]) -> Result<Prepared<'a>, StorageTooSmall> {
        let needed = Prepared::bytes(model);
        if storage.len() < needed {
            return Err(StorageTooSmall {
                needed,
                found: storage.len(),
            });
        }
        let mut layers = [None; MAX_STAGES];
        if needed == 0 {
            return Ok(Prepared { layers });
        }
        let skip = storage.as_ptr().align_offset(ALIGN).min(ALIGN - 1);
        let mut rest: &'a mut [u8] = &mut storage[skip..];
        for (s, slot) in layers.iter_mut().enumerate().take(model.stage_count()) {
            let n = layer_bytes(model, s);
            let Some(layer) = model.conv_layer(s).filter(|_| n > 0) else {
                continue;
            };
            let (data, tail) = core::mem::take(&mut rest).split_at_mut(n);
            rest = tail;
            lay_out(&layer, data);
            *slot = Some(Laid {
                weights: layer.weights,
                bias: layer.bias,
                zero_point: layer.input_zero_point,
                data,
            });
        }
        Ok(Prepared { layers })
    }

    /// How many of the model's convolutions have a prepared layout.
    pub fn laid_out(&self) -> usize {
        self.layers.iter().flatten().count()
    }

    /// The layout of `layer`, if it is one of the model's.
    fn find(&self, layer: &ConvLayer<'_>) -> Option<&Laid<'a>> {
        self.layers.iter().flatten().find(|l| l.is(layer))
    }

    /// The convolution of either kind with the prepared layout, `None` when
    /// `layer` has none.
    fn laid_conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> Option<u64> {
        let laid = self.find(layer)?;
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        {
            use super::fast::avx2;
            if super::fast::vnni::detected() {
                return super::fast::vnni::conv(layer, input, output, Some(laid.data));
            }
            avx2::conv(layer, input, output, avx2::groups(laid.data))
        }
        #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
        {
            let _ = (laid, input, output);
            None
        }
    }
}

/// Lays out the products of `layer` in `data` (their bytes exactly).
#[cfg(all(feature = "std", target_arch = "x86_64"))]
fn lay_out(layer: &ConvLayer<'_>, data: &mut [u8]) {
    use super::fast::vnni::layout;
    if !super::fast::vnni::detected() {
        if let Some(groups) = super::fast::avx2::groups_mut(data) {
            super::panel::lay_out(layer, groups);
        }
        return;
    }
    if let Some(problem) = layout::Problem::new(layer) {
        let mut rest = data;
        for p in problem.products() {
            let (d, tail) = core::mem::take(&mut rest).split_at_mut(p.bytes());
            rest = tail;
            layout::lay_out(layer, problem.kind, p, 0, p.blocks(), d);
        }
    }
}

/// No layout on this target (nothing has bytes to lay out).
#[cfg(not(all(feature = "std", target_arch = "x86_64")))]
fn lay_out(_: &ConvLayer<'_>, _: &mut [u8]) {}

impl Kernels for Prepared<'_> {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        self.laid_conv(layer, input, output)
            .unwrap_or_else(|| Fast.conv(layer, input, output))
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        self.laid_conv(layer, input, output)
            .unwrap_or_else(|| Fast.conv_transposed(layer, input, output))
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        Fast.norm_act(layer, data)
    }
}
