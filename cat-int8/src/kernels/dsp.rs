//! The Cortex-M DSP backend: dual 16-bit multiply-accumulates (`SMLAD`).
//!
//! The Armv7E-M DSP extension (Cortex-M4, M7, M33 with DSP) multiplies the
//! two signed 16-bit halves of one register by those of another and adds both
//! products to an accumulator in one instruction. This backend packs pairs of
//! centred inputs and pairs of weights (int8 sign-extended to `i16`) into
//! `u32` words and does all its multiply-accumulates with [`smlad`]:
//! each group of four taps (see `kernels/tile.rs`) becomes, per pixel, the
//! words `(x0, x1)` and `(x2, x3)` of its centred inputs and, per output
//! channel, the words `(w0, w1)` and `(w2, w3)`: two `SMLAD`s for four
//! multiply-accumulates.
//!
//! The tiling, buffers and requantization are the shared driver's
//! (`kernels/tile.rs`); instance normalisation is [`super::fast::norm_act`].
//!
//! # `SMLAD` in portable Rust
//!
//! [`smlad`] is the instruction's exact definition, used on every target, so
//! the host tests check the very arithmetic the microcontroller runs. For
//! `thumbv7em-none-eabihf` LLVM compiles the kernel's `smlad` calls to the
//! DSP extension's halfword multiply-accumulates (`SMLABB`, `SMLABT`,
//! `SMLATB`: single-cycle on the Cortex-M7, two per `SMLAD`; checked with
//! `RUSTFLAGS=--emit=asm cargo build --release --target thumbv7em-none-eabihf`).
//! No inline assembly is used, so the crate stays `#![forbid(unsafe_code)]`:
//! a hand-written `SMLAD` would halve the multiply instructions, but it
//! needs `unsafe` and `cfg(target_feature = "dsp")`, which stable Rust does
//! not set for that target, so it could never be selected.

use super::fast;
use super::tile::{self, Acc, BlockWeights, Inner, Taps, TILE};
use super::{ConvLayer, Kernels, NormLayer};

/// `SMLAD acc, a, b`: `acc + a[15:0] * b[15:0] + a[31:16] * b[31:16]` with
/// the halves as signed 16-bit numbers, the sum taken modulo `2^32` as the
/// hardware writes it (the instruction also sets the sticky `Q` flag on
/// signed overflow, which nothing here reads; the kernels' sums never
/// overflow).
///
/// ```
/// use cat_int8::kernels::dsp::{pack, smlad};
/// assert_eq!(smlad(pack(3, -4), pack(5, 6), 100), 100 + 15 - 24);
/// // -32768 * -32768 twice is 2^31: wraps to i32::MIN, as the hardware does.
/// assert_eq!(smlad(pack(-32768, -32768), pack(-32768, -32768), 0), i32::MIN);
/// ```
#[inline(always)]
pub const fn smlad(a: u32, b: u32, acc: i32) -> i32 {
    let low = (a as u16 as i16 as i32) * (b as u16 as i16 as i32);
    let high = ((a >> 16) as u16 as i16 as i32) * ((b >> 16) as u16 as i16 as i32);
    acc.wrapping_add(low).wrapping_add(high)
}

/// Packs two signed 16-bit values into a word, `low` in bits 0 to 15 (the
/// little-endian memory order of `[low, high]`).
#[inline(always)]
pub const fn pack(low: i16, high: i16) -> u32 {
    (low as u16 as u32) | ((high as u16 as u32) << 16)
}

/// The DSP backend.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Dsp;

impl Kernels for Dsp {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        tile::conv(&Pairs, layer, input, output)
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        tile::conv_transposed(&Pairs, layer, input, output)
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        fast::norm_act(layer, data)
    }
}

/// The inner step over packed pairs.
struct Pairs;

impl Inner for Pairs {
    #[inline]
    fn group(&self, acc: &mut Acc, taps: &Taps, w: &BlockWeights, count: usize, n: usize) {
        let mut low = [0u32; TILE];
        let mut high = [0u32; TILE];
        let [t0, t1, t2, t3] = taps;
        for i in 0..n {
            low[i] = pack(t0[i], t1[i]);
            high[i] = pack(t2[i], t3[i]);
        }
        for (a, wj) in acc.iter_mut().zip(w).take(count) {
            let (w01, w23) = (pack(wj[0], wj[1]), pack(wj[2], wj[3]));
            for ((v, &l), &h) in a[..n].iter_mut().zip(&low[..n]).zip(&high[..n]) {
                *v = smlad(h, w23, smlad(l, w01, *v));
            }
        }
    }
}
