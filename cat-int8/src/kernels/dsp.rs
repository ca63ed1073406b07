//! The Cortex-M DSP backend: dual 16-bit multiply-accumulates (`SMLAD`).
//!
//! The Armv7E-M DSP extension (Cortex-M4, M7) multiplies the two signed
//! 16-bit halves of one register by those of another and adds both products
//! to an accumulator in one instruction (`SMLAD`); `SXTB16` sign-extends
//! bytes 0 and 2 of a word (rotated: 1 and 3, 2 and 0, 3 and 1) into its two
//! halves and `SSUB16` subtracts halfword by halfword. Both convolutions are
//! lowered to products of such packed pairs (`dsp/conv.rs`):
//!
//! * the input side is centred (`x - zp`, 0 where a tap falls in the
//!   padding: a centred 0 adds nothing, exactly as the reference's skipped
//!   taps) and packed as `i16` pairs, one word per pair of taps;
//! * the weights of four (or two) output channels are unpacked into the matching pair
//!   layout, once per chunk of pixels (a window of input rows), straight
//!   from the blob's int8 words;
//! * a 4 x 2 register block runs over the whole reduction with its eight
//!   accumulators in registers ([`quad_blocks`]): four output channels of two
//!   pixels in a convolution, four pixels of two channels in a transposed
//!   one. Per pair of taps it loads four words of one side and two of the
//!   other (three `LDRD`s) and does eight `SMLAD`s (sixteen
//!   multiply-accumulates). Channels and pixels left over take a 2 x 2 block
//!   (two pixels, two channels: two `LDRD`s, four `SMLAD`s) or, for a
//!   single channel, four pixels of it;
//! * each output row of accumulators is requantized with
//!   [`crate::fixed::Requantizer`] (its common shifts by [`requantize_row`]:
//!   `SMLAL`, `SSAT`, the clipping seen by the `Q` flag and only then
//!   counted one by one).
//!
//! Down (stride-2 convolution): kernel row `ky` of input channel `c` reads
//! four input bytes `b0..b3` at columns `2x - 1 .. 2x + 2` (one unaligned
//! word); `SXTB16` makes the pairs `(b0, b2)` and `(b1, b3)`, and of the
//! weights `w[o][c][ky][0..4]` (four consecutive bytes of the blob) the
//! matching `(w0, w2)` and `(w1, w3)`. The pairs of a chunk of output pixels
//! are gathered once ([`gather_rows`] where all of a pixel pair's rows are
//! inside, [`gather_columns`] a row) and used by every pair of channels.
//! Kernels narrower than 4 get zero weights for the missing columns.
//!
//! Up (stride-2 transposed convolution): output `(2Y + py, 2M + px)` takes,
//! per input channel, columns `M + px - 1` and `M + px` of input rows
//! `Y + py - 1` and `Y + py` with kernel rows `3 - py` and `1 - py` and
//! kernel columns `3 - px` and `1 - px` (the parity classes of
//! `kernels/panel.rs`): with the input centred into a band of rows in
//! (row, channel) order, that is one pair at one column of `2 C`
//! consecutive band rows, read in place. The band holds pair words (word `m`
//! of a row the pair of columns `m - 1` and `m`), rows one of a few fixed
//! strides apart, so that a block's two pixels are one `LDRD` that also
//! steps to the next row ([`pair_block`], and [`pair_block4`] for four
//! pixels of a single channel); rows wider than the widest stride, or too
//! wide for two rows of every channel to fit, take a band of `i16` rows
//! read by two unaligned loads ([`band_block`]).
//!
//! Every product `w * (x - zp)` is exact in 32 bits and the sums are exact
//! in `i32` ([`crate::kernels`]); `SMLAD` adds modulo `2^32` without
//! saturating (it only sets the sticky `Q` flag, which nothing reads), so
//! whatever the order of accumulation the result is the exact sum, bit for
//! bit the reference's.
//!
//! Instance normalisation is [`super::fast`]'s table-driven algorithm, with
//! the channel moments summed by `SMLAD` four values at a time and the
//! bytes' bounds kept by `SSUB8`/`SEL` in the same loop ([`moments_words`]:
//! the table covers only the values present, and a channel of more values
//! than its range takes it), and each value's steps written for a 32-bit
//! core (`dsp/norm.rs`).
//!
//! # Cost
//!
//! On a Cortex-M7 (QEMU `-icount`, counting instructions) the micro CAT
//! takes 19.32 M instructions a frame (1.20 per multiply-accumulate): its
//! 4 x 4 convolutions about 1.16 instructions per multiply-accumulate and its
//! 4 x 4 transposed convolutions about 0.97, gathering, unpacking and
//! requantization included (the 4 x 2 block loop itself 0.71 per product it
//! computes; a convolution's taps in the padding among them, a transposed
//! convolution's on padding rows left out), against about 6 for the
//! optimised portable backend and 25 for the scalar reference, and the
//! normalisations 2.2 M instructions a frame (with 2 x 2 blocks throughout
//! the CAT took 22.3 M, 1.39 per multiply-accumulate);
//! `cargo test -p tests --test cortex_m7 -- --nocapture` prints the counts
//! by layer type.
//!
//! # Memory
//!
//! No heap and no caller scratch: a convolution keeps its pixel and weight
//! pairs in a [`SCRATCH`]-word stack array (32 KiB), a transposed
//! convolution its band in [`PAIR_BAND`] words (32 KiB) or [`BAND`]
//! halfwords (16 KiB) and its weight pairs in [`UP_WEIGHTS`] words (8 KiB);
//! they keep 4 KiB and 2 KiB of accumulators (the micro CAT's inference peaks at
//! about 44 KiB of stack). A layer too deep for them (over [`MAX_DEPTH`]
//! pair words per pixel: more than 256 input channels with a 4-row kernel;
//! a transposed convolution with more than 128 input channels or whose band
//! cannot hold two input rows) runs the optimised backend [`Fast`] instead.
//!
//! # The instructions
//!
//! [`portable`] defines each instruction, and the loops written in assembly
//! (the blocks, the gathers, the weights' unpacking, the moments and the
//! requantization of a row), exactly in plain Rust; those definitions run on every target but Armv7E-M, so the
//! host tests and the conformance suite against the reference check the very
//! arithmetic of the backend. On Armv7E-M (`thumbv7em-*`, where `build.rs`
//! sets `cfg(cat_int8_dsp_asm)`) the same functions are inline assembly, in
//! the one small `unsafe` module `dsp/asm.rs`; the `cat-int8/m7` program
//! checks them against their definitions, and the backends against the
//! reference, on a Cortex-M7 in QEMU (`tests/tests/cortex_m7.rs`).

mod conv;
mod norm;
pub mod portable;

#[cfg(cat_int8_dsp_asm)]
#[allow(unsafe_code)]
mod asm;

#[cfg(cat_int8_dsp_asm)]
pub use asm::{
    band_block, block, gather_columns, gather_rows, moments_words, pair_block, pair_block4,
    quad_blocks, requantize_row, smlad, ssub16, sxtb16, unpack_columns, unpack_rows,
};
#[cfg(not(cat_int8_dsp_asm))]
pub use portable::{
    band_block, block, gather_columns, gather_rows, moments_words, pair_block, pair_block4,
    quad_blocks, requantize_row, smlad, ssub16, sxtb16, unpack_columns, unpack_rows,
};

#[cfg(all(cat_int8_dsp_asm, target_abi = "eabihf"))]
pub use asm::vsqrt;
#[cfg(not(all(cat_int8_dsp_asm, target_abi = "eabihf")))]
pub use portable::vsqrt;

pub use conv::{BAND, MAX_DEPTH, PAIR_BAND, SCRATCH, UP_WEIGHTS};
pub(super) use norm::{norm_act_with, Line};

use super::fast::{Fast, Moments};
use super::{ConvLayer, Kernels, NormLayer};

/// Packs two signed 16-bit values into a word, `low` in bits 0 to 15 (the
/// little-endian memory order of `[low, high]`).
///
/// ```
/// use cat_int8::kernels::dsp::{pack, smlad};
/// assert_eq!(smlad(pack(3, -4), pack(5, 6), 100), 100 + 15 - 24);
/// ```
#[inline(always)]
pub const fn pack(low: i16, high: i16) -> u32 {
    (low as u16 as u32) | ((high as u16 as u32) << 16)
}

/// The DSP backend.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Dsp;

impl Kernels for Dsp {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        conv::conv(layer, input, output).unwrap_or_else(|| Fast.conv(layer, input, output))
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        conv::conv_transposed(layer, input, output)
            .unwrap_or_else(|| Fast.conv_transposed(layer, input, output))
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        norm::norm_act(layer, data)
    }
}

/// The fewest values of a channel whose bounds [`moments`] finds.
const BOUNDED: usize = 64;

/// The [`Moments`] of raw int8 values `q`, four at a time
/// ([`moments_words`]: `SXTB16` makes two pairs of a word, `SMLAD` of a
/// pair with itself adds two squares and with `(1, 1)` two values, `SSUB8`
/// and `SEL` keep the bytes' bounds). The `i32` sums are exact for up to
/// `2^17` values (`q^2 <= 2^14`); longer data is summed in parts. The
/// bounds, the range of the channel's table, make it one of the values
/// present rather than of all 256 (a channel's are mostly a few dozen
/// apart), and a table cheaper than normalising each value of a channel of
/// more values than its range. Channels of fewer than [`BOUNDED`] values
/// get the whole int8 range (their values are normalised one by one: the
/// bounds would not pay).
fn moments(values: &[u8]) -> Moments {
    let (mut sum, mut squares) = (0i64, 0i64);
    let (mut hi, mut lo) = (0x8080_8080u32, 0x7F7F_7F7Fu32);
    for part in values.chunks(1 << 16) {
        let (s, q, h, l) = moments_words(part, hi, lo);
        (sum, squares, hi, lo) = (sum + s as i64, squares + q as i64, h, l);
        for &b in &part[part.len() / 4 * 4..] {
            let v = b as i8 as i64;
            sum += v;
            squares += v * v;
        }
    }
    if values.len() < BOUNDED {
        // Normalised value by value whatever the bounds.
        return Moments {
            sum,
            squares,
            lo: i8::MIN,
            hi: i8::MAX,
        };
    }
    // Every lane has seen a word: the least of all lanes and the tail is
    // the least value, the greatest the greatest.
    let (hi, lo) = (hi.to_le_bytes(), lo.to_le_bytes());
    let tail = &values[values.len() / 4 * 4..];
    let bytes = || hi.iter().chain(&lo).chain(tail).map(|&b| b as i8);
    let (lo, hi) = (bytes().min(), bytes().max());
    Moments {
        sum,
        squares,
        lo: lo.unwrap_or(i8::MIN),
        hi: hi.unwrap_or(i8::MAX),
    }
}
