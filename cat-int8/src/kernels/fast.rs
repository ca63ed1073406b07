//! The optimised backend: plain Rust, no allocation, shaped so that the
//! compiler vectorises it, and built again for AVX2 and for AVX-512 VNNI on
//! x86-64 hosts, the widest the CPU runs picked at run time.
//!
//! * Convolutions go through the panel driver ([`super::panel`]): packed
//!   `i16` pair words, `MR` output channels times `LANES` output pixels of
//!   accumulators in registers over the reduction, the pattern SSE2/AVX2's
//!   `PMADDWD` and NEON's widening multiply-accumulates are made for (the
//!   portable build leaves the instructions to the compiler; on x86-64's
//!   SSE2 baseline it runs at about a third of the AVX2 build's speed). A
//!   layer too deep for its stack buffers (see
//!   [`super::panel::MAX_DEPTH`]) runs the reference kernels instead.
//! * On x86-64 with the `std` feature there is a second build for AVX2
//!   (`fast/avx2.rs`): the register block in AVX2 instructions over the
//!   direct driver ([`super::direct`]: inputs laid out once per band and
//!   read in place) where it takes the layer, the panel driver elsewhere;
//!   the requantization of a strip and the normalisation's tables eight
//!   values at a time in AVX2; the rest the same source compiled with AVX2
//!   enabled.
//! * And a third for AVX-512 with VNNI and VBMI (`fast/vnni.rs`): both
//!   convolutions as int8 dot products by `VPDPBUSD` (64 multiply-
//!   accumulates an instruction) on raw input bytes, the zero point folded
//!   into the biases, output pixels or, for the deep layers with small
//!   outputs, output channels in the vector lanes (a transposed convolution
//!   to at most eight channels, the last two layers, with its four parity
//!   classes at once and four input channels a lane); the requantization and
//!   the normalisation in AVX-512 vectors too (for small channels with the
//!   channels in the vector lanes, and the multipliers' roots and quotients
//!   8 channels at a time). Its weights are laid out per
//!   call, or once per model by [`super::prepared::Prepared`].
//! * Each build runs when the CPU reports its features
//!   (`is_x86_feature_detected!`, checked once and cached by `std`), the
//!   widest first ([`Fast::widest`]); all compute the same exact integer
//!   sums. [`Limited`] caps the build (the conformance tests run each one
//!   against the reference) and [`Baseline`] is the baseline build alone.
//! * Instance normalisation maps each channel through a table: after the
//!   channel's moments are known its output is a function of the input byte
//!   alone, so each distinct byte value between the channel's smallest and
//!   largest is normalised once (by the same integer steps as the
//!   reference, the requantization by [`crate::fixed::Requantizer`]) and the
//!   pixels are looked up; a channel with fewer pixels than that range is
//!   normalised pixel by pixel.
//!
//! Bit-identical to [`super::generic::Reference`] by construction: the same
//! exact integer sums, the same requantization.

use super::generic::{self, NormChannel};
use super::panel::{self, Group, Micro};
use super::{ConvLayer, Kernels, NormLayer};
use crate::config::{Activation, StageKind};
use crate::fixed::{leaky_relu, Requantizer, NORM_FRACTION_BITS};

#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[allow(unsafe_code)]
pub(crate) mod avx2;
#[cfg(all(feature = "std", target_arch = "x86_64"))]
#[allow(unsafe_code)]
pub(crate) mod vnni;

/// The optimised backend (see the module documentation): the widest build
/// the CPU runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Fast;

/// The optimised backend as built for the target's baseline instruction set,
/// even where a wider one is detected (for tests and comparisons: the output
/// is [`Fast`]'s). The same as `Limited(InstructionSet::Baseline)`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Baseline;

/// The builds of the optimised backend, narrowest first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum InstructionSet {
    /// The target's baseline (SSE2 on x86-64; NEON on aarch64).
    Baseline,
    /// x86-64 AVX2: the panel driver's register block in `VPMADDWD`.
    Avx2,
    /// x86-64 AVX-512 with VNNI and VBMI: int8 matrix products by
    /// `VPDPBUSD` (`fast/vnni.rs`).
    Avx512Vnni,
}

impl InstructionSet {
    /// Its name as the reports print it.
    pub const fn name(self) -> &'static str {
        match self {
            InstructionSet::Baseline => "baseline",
            InstructionSet::Avx2 => "avx2",
            InstructionSet::Avx512Vnni => "avx512-vnni",
        }
    }

    /// Whether this CPU runs the build (the baseline always).
    pub fn detected(self) -> bool {
        match self {
            InstructionSet::Baseline => true,
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            InstructionSet::Avx2 => avx2::detected(),
            #[cfg(all(feature = "std", target_arch = "x86_64"))]
            InstructionSet::Avx512Vnni => vnni::detected(),
            #[cfg(not(all(feature = "std", target_arch = "x86_64")))]
            _ => false,
        }
    }
}

/// The optimised backend limited to builds up to the given one (for tests
/// and comparisons; the output is [`Fast`]'s): `Limited(InstructionSet::Avx2)`
/// is the AVX2 build even on a CPU with VNNI.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limited(pub InstructionSet);

impl Fast {
    /// The widest build [`Fast`]'s convolutions run with on this CPU.
    pub fn widest() -> InstructionSet {
        [InstructionSet::Avx512Vnni, InstructionSet::Avx2]
            .into_iter()
            .find(|i| i.detected())
            .unwrap_or(InstructionSet::Baseline)
    }

    /// The name of [`Fast::widest`]: `"avx512-vnni"`, `"avx2"` or `"baseline"`.
    pub fn instruction_set() -> &'static str {
        Fast::widest().name()
    }
}

impl Kernels for Fast {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        Limited(InstructionSet::Avx512Vnni).conv(layer, input, output)
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        Limited(InstructionSet::Avx512Vnni).conv_transposed(layer, input, output)
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        Limited(InstructionSet::Avx512Vnni).norm_act(layer, data)
    }
}

impl Kernels for Limited {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        {
            if self.0 >= InstructionSet::Avx512Vnni {
                if let Some(clipped) = vnni::conv(layer, input, output, None) {
                    return clipped;
                }
            }
            if self.0 >= InstructionSet::Avx2 {
                if let Some(clipped) = avx2::conv(layer, input, output, None) {
                    return clipped;
                }
            }
        }
        Baseline.conv(layer, input, output)
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        // Every build takes either kind by the layer's.
        self.conv(layer, input, output)
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        #[cfg(all(feature = "std", target_arch = "x86_64"))]
        {
            if self.0 >= InstructionSet::Avx512Vnni {
                if let Some(clipped) = vnni::norm::norm_act(layer, data) {
                    return clipped;
                }
            }
            if self.0 >= InstructionSet::Avx2 {
                if let Some(clipped) = avx2::norm_act(layer, data) {
                    return clipped;
                }
            }
        }
        Baseline.norm_act(layer, data)
    }
}

impl Kernels for Baseline {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        panel_with(layer, input, output, panel::micro, None)
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        panel_with(layer, input, output, panel::micro, None)
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        norm_act(layer, data)
    }
}

/// The panel driver's convolution of either kind (the layer's) with the
/// register block `micro` (and the layer's weights as [`panel::lay_out`]
/// laid them out, where given), the reference's for a layer too deep for
/// it.
#[inline(always)]
fn panel_with(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    micro: impl Micro,
    layout: Option<&[Group]>,
) -> u64 {
    match layer.shape.kind {
        StageKind::Down => panel::conv(layer, input, output, micro, layout)
            .unwrap_or_else(|| generic::conv(layer, input, output)),
        StageKind::Up => panel::conv_transposed(layer, input, output, micro, layout)
            .unwrap_or_else(|| generic::conv_transposed(layer, input, output)),
    }
}

/// Instance normalisation + activation through a per-channel table (see the
/// module documentation); same contract as the reference.
///
/// # Panics
/// If the slices do not match the layer (`channels * pixels` bytes of data).
pub fn norm_act(layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
    let steps = NormSteps {
        moments,
        root: crate::fixed::isqrt,
        fill: Channel::fill,
        apply: Channel::apply_all,
    };
    norm_act_with(layer, data, steps)
}

/// The moments of one channel's raw int8 values `q`: `sum q`, `sum q^2`,
/// and bounds `lo <= q <= hi` of every value (the table is built for
/// `lo..=hi`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Moments {
    pub(crate) sum: i64,
    pub(crate) squares: i64,
    pub(crate) lo: i8,
    pub(crate) hi: i8,
}

/// The [`Moments`] of `values` with their exact smallest and largest, in
/// `i32` parts of `2^16` values (exact: `q^2 <= 2^14`).
#[inline(always)]
pub(crate) fn moments(values: &[u8]) -> Moments {
    let mut m = Moments {
        sum: 0,
        squares: 0,
        lo: i8::MAX,
        hi: i8::MIN,
    };
    for part in values.chunks(1 << 16) {
        // Two passes over cached bytes: each loop vectorises on its own.
        let (mut sum, mut squares) = (0i32, 0i32);
        for &b in part {
            let q = b as i8 as i32;
            sum += q;
            squares += q * q;
        }
        let (mut lo, mut hi) = (i8::MAX, i8::MIN);
        for &b in part {
            lo = lo.min(b as i8);
            hi = hi.max(b as i8);
        }
        m.sum += sum as i64;
        m.squares += squares as i64;
        m.lo = m.lo.min(lo);
        m.hi = m.hi.max(hi);
    }
    m
}

/// The steps of [`norm_act_with`] that a build may do its own way, each
/// with the same result as the portable one.
pub(crate) struct NormSteps<M, R, F, A> {
    /// The channel's [`Moments`] ([`moments`]).
    pub(crate) moments: M,
    /// The integer square root ([`crate::fixed::isqrt`]).
    pub(crate) root: R,
    /// The table of the values `lo..=hi` ([`Channel::fill`]).
    pub(crate) fill: F,
    /// Every value of a channel of fewer values than its range, and the
    /// clipped count ([`Channel::apply_all`]).
    pub(crate) apply: A,
}

/// [`norm_act`] by the steps `steps`.
#[inline(always)]
pub(crate) fn norm_act_with(
    layer: &NormLayer<'_>,
    data: &mut [u8],
    steps: NormSteps<
        impl Fn(&[u8]) -> Moments,
        impl Fn(u64) -> u64,
        impl Fn(&Channel, i32, i32, &mut [u16; 256]),
        impl Fn(&Channel, &mut [u8]) -> u32,
    >,
) -> u64 {
    let NormSteps {
        moments,
        root,
        fill,
        apply,
    } = steps;
    let n = layer.pixels;
    let mut saturated = 0;
    let mut table = [0u16; 256];
    for c in 0..layer.channels {
        let values = &mut data[c * n..(c + 1) * n];
        let m = moments(values);
        let channel = NormChannel::with_root(layer, c, m.sum, m.squares, &root);
        saturated += u64::from(normalise(&channel, m, values, &mut table, (&fill, &apply)));
    }
    saturated
}

/// Normalises one channel's `values` (moments `m`) in place, through
/// `table` (scratch) when it has more values than the byte range spans;
/// returns the clipped count.
#[inline(always)]
pub(crate) fn normalise(
    channel: &NormChannel,
    m: Moments,
    values: &mut [u8],
    table: &mut [u16; 256],
    (fill, apply): (
        impl Fn(&Channel, i32, i32, &mut [u16; 256]),
        impl Fn(&Channel, &mut [u8]) -> u32,
    ),
) -> u32 {
    let channel = Channel::new(channel);
    let mut count = 0u32;
    if values.len() <= (m.hi as i32 - m.lo as i32) as usize {
        count = apply(&channel, values);
    } else {
        fill(&channel, m.lo as i32, m.hi as i32, table);
        for b in values.iter_mut() {
            let t = table[*b as usize];
            count += u32::from(t >> 8);
            *b = t as u8;
        }
    }
    count
}

/// [`NormChannel::apply`] with the requantization by [`Requantizer`] (the
/// same function, fewer instructions).
pub(crate) struct Channel {
    n: i32,
    sum: i32,
    requant: Requantizer,
    beta: i32,
    activation: Activation,
    zero_point: i32,
}

impl Channel {
    fn new(c: &NormChannel) -> Self {
        Channel {
            n: c.n,
            sum: c.sum,
            requant: Requantizer::new(c.multiplier, c.shift),
            beta: c.beta,
            activation: c.activation,
            zero_point: c.zero_point as i32,
        }
    }

    /// The table entries of the raw values `lo..=hi`: indexed by the input
    /// byte, the output byte in bits 0 to 7, 1 in bit 8 when clipped.
    #[inline(always)]
    pub(crate) fn fill(&self, lo: i32, hi: i32, table: &mut [u16; 256]) {
        for q in lo..hi + 1 {
            let (out, clip) = self.apply(q as u8);
            table[q as u8 as usize] = u16::from(out) | u16::from(clip) << 8;
        }
    }

    /// Normalises every value of `values` in place; returns the clipped
    /// count.
    #[inline(always)]
    pub(crate) fn apply_all(&self, values: &mut [u8]) -> u32 {
        let mut count = 0;
        for b in values.iter_mut() {
            let (out, clip) = self.apply(*b);
            count += u32::from(clip);
            *b = out;
        }
        count
    }

    /// The output byte for the raw input byte `b`, and whether it was clipped.
    #[inline(always)]
    fn apply(&self, b: u8) -> (u8, bool) {
        let centred = self.n * (b as i8 as i32) - self.sum;
        // saturate_i32(requantize(..) + beta), as the reference adds in i64.
        let v = self.requant.apply(centred).saturating_add(self.beta);
        let v = match self.activation {
            Activation::Relu => v.max(0),
            Activation::LeakyRelu => leaky_relu(v),
        };
        // rounding_shift_right(v, 16) in 32 bits (|v| + 2^15 < 2^32), then
        // the zero point: |q| <= 2^15 + 128.
        let r = ((v.unsigned_abs() + (1 << (NORM_FRACTION_BITS - 1))) >> NORM_FRACTION_BITS) as i32;
        let q = if v < 0 { -r } else { r } + self.zero_point;
        let clipped = q.clamp(-128, 127);
        (clipped as i8 as u8, clipped != q)
    }
}
