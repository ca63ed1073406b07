//! The Helium backend: Armv8.1-M's M-profile Vector Extension (MVE, on the
//! Cortex-M55 and M85), whose `VMLADAVA.S8` multiplies 16 signed bytes by 16
//! and adds the sum to a 32-bit register: 16 multiply-accumulates an
//! instruction.
//!
//! Both convolutions are dot products of raw int8 input bytes with the
//! weights in groups of four taps, the input zero point folded into the
//! biases and read in the padding (`kernels/groups.rs`, shared with the
//! optimised backend's VNNI build):
//!
//! * The layer's input is copied once into a *band* with a border of the
//!   zero point (or, where the whole padded input passes [`BAND`] bytes, a
//!   window of its rows at a time), so that every tap reads inside it: the
//!   band starts filled with the zero point ([`Buffer::filled`]) and each
//!   channel's input rows go in by one [`copy_rows`].
//! * The input bytes of four output pixels are gathered from the band into a
//!   *patch*, `[chunk][pixel][16]`: 16 consecutive bytes of each pixel's
//!   reduction (its groups of four taps in order), the four pixels one after
//!   the other (the bytes past the reduction's end, which meet zero weights,
//!   left as they are). A convolution with a 4 x 4 kernel gathers each
//!   channel of a pixel by one `VLDRB.U8` with byte offsets ([`gather`]), or
//!   where the rows are too wide for those (the first layer's) by two
//!   `VLDRB.U16` with halfword offsets ([`gather_wide`]); a transposed
//!   convolution four channels of four pixels by four gathers and a `VST4`
//!   interleave ([`gather_interleave`]).
//! * A convolution with 4-column kernels reads its weights in place (an
//!   output channel's weights `[in][rows][4]` are its groups in order); any
//!   other convolution has each class's weights laid out in that order in a
//!   stack buffer first ([`UP_WEIGHTS`] bytes), by predicated gathers.
//! * The register block ([`block`]) keeps eight 32-bit sums: two output
//!   channels times the patch's four pixels. Per chunk of 16 taps it loads
//!   the patch's four vectors and the two channels' weight vectors and does
//!   eight `VMLADAVA`s: 128 multiply-accumulates in 16 instructions with the
//!   loop's.
//! * The sums are requantized four at a time ([`requantize4`]: `VMULH` and
//!   `VMUL` for the exact product's high word, the rounding and the shift
//!   of [`Requantizer`]'s high-word form, a scatter store). For shifts 33 to
//!   62 (what quantizers write) one assembly block takes the patch through
//!   every pair of output channels ([`patch_store`]): the register block
//!   (from zero, the pair's biases added to its sum vectors) and the
//!   requantization of the pair's two channels in one straight pass with
//!   no call between them (the rounding shift by one `VRSHL`, the clamp by
//!   `VQSHL`, the clipped lanes counted in a vector); other shifts are
//!   requantized by [`Requantizer`].
//! * A transposed convolution with one output channel (the last layer's)
//!   puts 16 pixels of a row in the lanes instead ([`pixel_store`]: per tap
//!   four `VLDRB.S32` of four pixels' input bytes, each multiplied by the
//!   weight into its sums by `VMLA`, then requantized and stored in the
//!   same assembly block), so that no half of a pair goes to waste; a 4 x 4
//!   convolution with one input channel (the first layer's, 16 taps: one
//!   chunk a pixel, with a pair's whole overhead) puts 8 pixels of each
//!   output channel in the lanes the same way, its bytes two apart read by
//!   `VLDRB.S32` gathers, each feeding two output channels
//!   ([`pixel_store_down2`], [`pixel_store_down`]).
//!
//! Instance normalisation is the DSP backend's ([`super::dsp`]) with each
//! channel's moments and bounds found 16 values an instruction
//! (`VADDVA`, `VMLADAVA`, `VMINV`, `VMAXV`: [`moments`]), its table built
//! over the values' range only, four entries at a time ([`line_entries`]:
//! the DSP backend's per-value steps in 32-bit lanes, the LeakyReLU slope
//! by `VMULH.U32` of the magnitude), and applied eight values at a time by
//! a halfword gather ([`lookup`]); a channel with fewer than a sixth as
//! many values as its range is normalised value by value.
//!
//! # Cost
//!
//! On a Cortex-M55 (QEMU `mps3-an547`, `-icount`) the micro CAT takes 5.98 M
//! instructions, 2.69 multiply-accumulates an instruction over the whole
//! network (the 4 x 4 convolutions 0.31 instructions per MAC and the 4 x 4
//! transposed ones 0.29, of which the first and last layers alone about 1.2
//! and 0.85; the normalisation 0.81 M); `cargo test -p tests --test
//! cortex_m55 -- --nocapture` prints the counts by layer type.
//! About a third of it is the register block's loop; most of the rest is
//! per patch and per pair of channels (the band, gathers, requantization).
//!
//! On Armv8.1-M with MVE (`thumbv8m.main` built with `-C
//! target-cpu=cortex-m55` or `cortex-m85`; `build.rs` sets
//! `cfg(cat_int8_mve_asm)`) [`block`] and the other kernels above are
//! inline assembly (`mve/asm.rs`); everywhere else they are their portable
//! definitions ([`portable`]), so the host tests check the backend's
//! arithmetic and the `cat-int8/m55` program checks the assembly against
//! the definitions on a Cortex-M55 in QEMU.
//!
//! # Memory
//!
//! No heap and no caller scratch: the band ([`BAND`] bytes), the patch
//! ([`MAX_TAPS`] bytes for each of four pixels, 8 KiB), the laid-out weights
//! ([`UP_WEIGHTS`] bytes), and the channels' folded biases and pairs
//! (15 KiB) live on the stack, in buffers written only as far as the layer
//! uses them (the assembly build's [`Buffer`] is uninitialised until then):
//! the micro CAT's inference peaks at about 121 KiB of stack on the
//! Cortex-M55. A layer with more taps per output, more than
//! [`MAX_CHANNELS`] output channels, a band of one window that does not
//! fit, or class weights that do not fit, runs the optimised backend
//! [`Fast`].

pub mod portable;

#[cfg(cat_int8_mve_asm)]
#[allow(unsafe_code)]
mod asm;

#[cfg(cat_int8_mve_asm)]
pub use asm::{
    block, copy_rows, gather, gather_interleave, gather_wide, line_entries, lookup, max_offset,
    max_wide_offset, moments, patch_store, pixel_store, pixel_store_down, pixel_store_down2,
    requantize4, sum, Buffer,
};
#[cfg(not(cat_int8_mve_asm))]
pub use portable::{
    block, copy_rows, gather, gather_interleave, gather_wide, line_entries, lookup, max_offset,
    max_wide_offset, moments, patch_store, pixel_store, pixel_store_down, pixel_store_down2,
    requantize4, sum, Buffer,
};

use super::dsp;
use super::fast::{Fast, Moments};
use super::groups::{classes, groups, weight_word};
use super::{ConvLayer, Kernels, NormLayer};
use crate::config::StageKind;
use crate::fixed::Requantizer;

/// Most taps (groups of four times four) of one output's reduction.
pub const MAX_TAPS: usize = 2048;
/// Bytes of laid-out weights (a transposed convolution's class, or a
/// convolution with kernels narrower than 4).
pub const UP_WEIGHTS: usize = 32 * 1024;
/// Most output channels (their folded biases live on the stack).
pub const MAX_CHANNELS: usize = 512;
/// Bytes of the band of padded input rows (64 KiB: the whole input of
/// every layer of the micro CAT).
pub const BAND: usize = 64 * 1024;
/// Output pixels of a patch.
pub const PIXELS: usize = 4;

/// The Helium backend.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Mve;

impl Kernels for Mve {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        conv(layer, input, output).unwrap_or_else(|| Fast.conv(layer, input, output))
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        conv(layer, input, output).unwrap_or_else(|| Fast.conv_transposed(layer, input, output))
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        // A table entry costs about a sixth of a value normalised directly.
        dsp::norm_act_with(layer, data, channel_moments, lookup, (entries, 6))
    }
}

/// One channel's normalisation of a raw int8 value as [`line_entries`]
/// takes it (the DSP backend's line, the shift as its negation, the slope
/// of negative values: `LEAKY_SLOPE_Q34` for LeakyReLU, 0 for ReLU). (The
/// assembly reads the fields at their `repr(C)` offsets.)
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LineWords {
    n: i32,
    sum: i32,
    multiplier: i32,
    neg_shift: i32,
    beta: i32,
    slope: u32,
    offset: i32,
}

impl LineWords {
    /// `[n, sum, multiplier]`, the shift `shift` (1 to 30), `beta`, the
    /// negative values' `slope` (Q34) and the `offset` (output zero point
    /// plus 128).
    ///
    /// # Panics
    /// If the shift is outside 1 to 30.
    pub fn from_parts(nsm: [i32; 3], shift: u32, beta: i32, slope: u32, offset: i32) -> LineWords {
        assert!((1..=30).contains(&shift));
        let [n, sum, multiplier] = nsm;
        LineWords {
            n,
            sum,
            multiplier,
            neg_shift: -(shift as i32),
            beta,
            slope,
            offset,
        }
    }

    /// The words of the DSP backend's `line`.
    pub(in crate::kernels) fn new(line: &dsp::Line) -> LineWords {
        let slope = if line.leaky {
            crate::fixed::LEAKY_SLOPE_Q34 as u32
        } else {
            0
        };
        LineWords::from_parts(
            [line.n, line.sum, line.multiplier],
            line.shift,
            line.beta,
            slope,
            line.offset,
        )
    }
}

/// The table entries of raw values `lo ..= hi` of `line` by
/// [`line_entries`]: the negative values' at the table's end, then the
/// others' at its start.
fn entries(line: &dsp::Line, lo: i32, hi: i32, table: &mut [u16; 256]) {
    let words = LineWords::new(line);
    if lo < 0 {
        let end = hi.min(-1);
        line_entries(
            &words,
            lo,
            &mut table[(lo + 256) as usize..(end + 257) as usize],
        );
    }
    if hi >= 0 {
        let start = lo.max(0);
        line_entries(&words, start, &mut table[start as usize..hi as usize + 1]);
    }
}

/// The [`Moments`] of one channel's values, with their exact bounds, by
/// [`moments`] in parts of `2^16` values.
fn channel_moments(values: &[u8]) -> Moments {
    let mut m = Moments {
        sum: 0,
        squares: 0,
        lo: i8::MAX,
        hi: i8::MIN,
    };
    for part in values.chunks(1 << 16) {
        let [sum, squares, lo, hi] = moments(part);
        m.sum += i64::from(sum);
        m.squares += i64::from(squares);
        m.lo = m.lo.min(lo as i8);
        m.hi = m.hi.max(hi as i8);
    }
    m
}

/// A pair of output channels as [`patch_store`] takes it: folded biases,
/// requantizations in the high-word form (shifts 33 to 62), the output
/// zero point and where the channels' planes start in the output. (The
/// assembly reads the fields at their `repr(C)` offsets.)
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Pair {
    bias: [i32; 2],
    multiplier: [i32; 2],
    round: [i32; 2],
    neg_shift: [i32; 2],
    zero_point: i32,
    plane: [u32; 2],
    /// 1 when both channels are stored, 0 for one.
    two: u32,
    /// The planes' bytes.
    plane_len: u32,
}

impl Pair {
    /// Channels `o` and (if `two`) `o + 1` of `layer` with folded biases
    /// `bias`; `None` when a shift is outside 33 to 62 or a plane or its
    /// byte offset does not fit 32 bits.
    pub fn new(layer: &ConvLayer<'_>, o: usize, two: bool, bias: [i32; 2]) -> Option<Pair> {
        let s = &layer.shape;
        let plane_len = u32::try_from(s.out_height * s.out_width).ok()?;
        let second = o + usize::from(two);
        let (r0, r1) = (layer.requant(o), layer.requant(second));
        if ![r0.1, r1.1].iter().all(|s| (33..=62).contains(s)) {
            return None;
        }
        let plane = |o: usize| u32::try_from(o * plane_len as usize).ok();
        Some(Pair {
            bias,
            multiplier: [r0.0, r1.0],
            round: [1 << (r0.1 - 33), 1 << (r1.1 - 33)],
            neg_shift: [32 - r0.1, 32 - r1.1],
            zero_point: layer.output_zero_point,
            plane: [plane(o)?, plane(second)?],
            two: u32::from(two),
            plane_len,
        })
    }

    /// Channels `o` and `o + 1` with biases `[b0, b1]`, multipliers
    /// `[m0, m1]`, shifts `[s0, s1]` (33 to 62), output zero point `zp`, and
    /// planes of `len` bytes at `[p0, p1]` (for tests of [`patch_store`]).
    ///
    /// # Panics
    /// If a shift is outside 33 to 62.
    #[allow(clippy::too_many_arguments)]
    pub fn from_parts(
        bias: [i32; 2],
        multiplier: [i32; 2],
        shift: [i32; 2],
        zp: i32,
        plane: [u32; 2],
        len: u32,
        two: bool,
    ) -> Pair {
        assert!(shift.iter().all(|s| (33..=62).contains(s)));
        Pair {
            bias,
            multiplier,
            round: shift.map(|s| 1 << (s - 33)),
            neg_shift: shift.map(|s| 32 - s),
            zero_point: zp,
            plane,
            two: u32::from(two),
            plane_len: len,
        }
    }

    /// The last byte of output the pair's planes reach, plus one.
    fn end(&self) -> usize {
        self.plane[0].max(self.plane[1]) as usize + self.plane_len as usize
    }
}

/// The pairs of a layer's output channels as [`patch_store`] takes them
/// (channels `2 k` and `2 k + 1` in pair `k`, the last alone when the count
/// is odd), with the largest output byte their planes reach and their
/// planes' bytes.
#[derive(Clone, Debug)]
pub struct Pairs {
    pairs: [Pair; MAX_CHANNELS / 2],
    count: usize,
    /// Output channels: weight rows the pairs read.
    channels: usize,
    end: usize,
    plane_len: u32,
}

impl Pairs {
    /// No pairs.
    pub fn empty() -> Pairs {
        Pairs {
            pairs: [Pair::default(); MAX_CHANNELS / 2],
            count: 0,
            channels: 0,
            end: 0,
            plane_len: 0,
        }
    }

    /// Sets the pairs to the channels of `layer` with folded biases `bias`
    /// (one per output channel, at most [`MAX_CHANNELS`]); false (and no
    /// pairs) where [`Pair::new`] gives none for a pair.
    ///
    /// # Panics
    /// If there are more than [`MAX_CHANNELS`] biases.
    pub fn set(&mut self, layer: &ConvLayer<'_>, bias: &[i32]) -> bool {
        let c = bias.len();
        let count = c.div_ceil(2);
        for (k, pair) in self.pairs[..count].iter_mut().enumerate() {
            let (o, two) = (2 * k, 2 * k + 1 < c);
            match Pair::new(layer, o, two, [bias[o], bias[o + usize::from(two)]]) {
                Some(p) => *pair = p,
                None => {
                    self.set_count(0);
                    return false;
                }
            }
        }
        self.set_count(count);
        true
    }

    /// The first `pairs.len()` pairs `pairs` (for tests of [`patch_store`]).
    ///
    /// # Panics
    /// If there are more than [`MAX_CHANNELS`] / 2, or one but the last
    /// stores one channel only.
    pub fn from_pairs(pairs: &[Pair]) -> Pairs {
        let mut all = Pairs::empty();
        all.pairs[..pairs.len()].copy_from_slice(pairs);
        all.set_count(pairs.len());
        all
    }

    /// Uses the first `count` pairs, and finds their reach.
    fn set_count(&mut self, count: usize) {
        let used = &self.pairs[..count];
        assert!(used.iter().rev().skip(1).all(|p| p.two == 1));
        self.end = used.iter().map(Pair::end).max().unwrap_or(0);
        self.plane_len = used.iter().map(|p| p.plane_len).min().unwrap_or(0);
        self.count = count;
        self.channels = used.last().map_or(0, |p| 2 * count - 1 + p.two as usize);
    }

    /// The pairs.
    pub fn pairs(&self) -> &[Pair] {
        &self.pairs[..self.count]
    }

    /// Output channels: weight rows the pairs read.
    pub fn channels(&self) -> usize {
        self.channels
    }
}

/// The pixels of a patch as [`patch_store`] takes them: their byte offsets
/// in a channel's plane and how many there are.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Pixels {
    offsets: [u32; PIXELS],
    n: u32,
    /// The largest offset of the first `n` plus one.
    reach: u32,
}

impl Pixels {
    /// The first `n` (at most 4) of `offsets`.
    ///
    /// # Panics
    /// If `n > 4`.
    pub fn new(offsets: [u32; PIXELS], n: usize) -> Pixels {
        assert!(n <= PIXELS);
        let reach = offsets[..n].iter().map(|&o| o + 1).max().unwrap_or(0);
        Pixels {
            offsets,
            n: n as u32,
            reach,
        }
    }
}

/// Either convolution (the layer's kind) of `layer`; `None` (nothing
/// written) when it does not fit the buffers or has a kernel past 4 x 4 or
/// an input zero point outside int8.
fn conv(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> Option<u64> {
    let s = &layer.shape;
    let (kh, kw) = s.kernel;
    let taps = 4 * groups(layer);
    let in_place = s.kind == StageKind::Down && kw == 4;
    if !(1..=4).contains(&kh)
        || !(1..=4).contains(&kw)
        || taps == 0
        || taps > MAX_TAPS
        || s.out_channels > MAX_CHANNELS
        || !(-128..=127).contains(&layer.input_zero_point)
        || (!in_place && s.out_channels * taps > UP_WEIGHTS)
    {
        return None;
    }
    let window = match s.kind {
        StageKind::Down => 4,
        StageKind::Up => 2,
    };
    // The buffers are written only as far as this layer uses them.
    let mut band_bytes = Buffer::<BAND>::new();
    let mut band = Band::new(layer, window, &mut band_bytes)?;
    let at = gather_offsets(s.kind, band.width);
    let wide = wide_offsets(s.kind, band.width);
    let mut patch_bytes = Buffer::<{ PIXELS * MAX_TAPS }>::new();
    let patch = patch_bytes.filled(PIXELS * taps.next_multiple_of(16), 0);
    let mut laid_bytes = Buffer::<UP_WEIGHTS>::new();
    let laid = laid_bytes.filled(if in_place { 0 } else { s.out_channels * taps }, 0);
    let mut bias = [0i32; MAX_CHANNELS];
    let mut pairs = Pairs::empty();
    let mut clipped = 0u64;
    let (grids, count) = classes(layer);
    for &(py, px, ny, nx) in &grids[..count] {
        let class = (py, px);
        let weights: &[u8] = if in_place {
            layer.weights
        } else {
            lay_out(layer, class, taps, laid);
            laid
        };
        for (o, b) in bias.iter_mut().enumerate().take(s.out_channels) {
            let w = sum(&weights[o * taps..][..taps]);
            *b = layer
                .bias(o)
                .wrapping_sub(layer.input_zero_point.wrapping_mul(w));
        }
        let paired = pairs.set(layer, &bias[..s.out_channels]);
        // The last pixel block's reads (see `pixel_block`) inside the band.
        let last = (ny - 1 + py) * band.width + (nx - 1) / 16 * 16 + px;
        let reach = (s.in_channels - 1) * band.plane() + band.width + 17 + last;
        let fits = band.whole && reach <= band.bytes.len();
        if paired && s.kind == StageKind::Down && s.kernel == (4, 4) && s.in_channels == 1 {
            // The last block's reads (see `pixel_store_down`) inside the band.
            let last = 2 * (ny - 1) * band.width + 2 * ((nx - 1) / 8 * 8);
            if band.whole && last + 3 * band.width + 18 <= band.bytes.len() {
                clipped += first_layer(layer, (input, output), &mut band, weights, &bias);
                continue;
            }
        }
        if paired && s.kind == StageKind::Up && s.out_channels == 1 && fits {
            let class = (py, px, ny, nx);
            clipped += one_channel_up(layer, (input, output), &mut band, weights, bias[0], class);
            continue;
        }
        let pixels = ny * nx;
        for p0 in (0..pixels).step_by(PIXELS) {
            let n = PIXELS.min(pixels - p0);
            build(
                layer,
                input,
                &mut band,
                (&at, &wide),
                class,
                (p0, n, nx),
                patch,
            );
            let group = patch_pixels(s, class, (p0, n, nx));
            let weights = &weights[..s.out_channels * taps];
            if paired {
                clipped += u64::from(patch_store(patch, weights, taps, &pairs, &group, output));
                continue;
            }
            for (k, w) in weights.chunks(2 * taps).enumerate() {
                // The pair's rows (the last channel twice when it is alone).
                let (w0, w1) = (&w[..taps], &w[w.len() - taps..]);
                let o = 2 * k;
                let second = (o + 1).min(s.out_channels - 1);
                let (b0, b1) = (bias[o], bias[second]);
                let acc = block(patch, w0, w1, [b0, b0, b0, b0, b1, b1, b1, b1]);
                for (j, sums) in acc.chunks_exact(PIXELS).enumerate().take(1 + second - o) {
                    clipped += store(layer, o + j, sums, &group.offsets, n, output);
                }
            }
        }
    }
    Some(clipped)
}

/// Where pixels `p0 .. p0 + n` of class `(py, px)` (a grid of `nx` columns)
/// go in a channel's plane of an output of shape `s` (the last one's again
/// past `n`), with their reach (the largest plus one). Pixels in one row of
/// the grid are a step apart (1, or 2 for a transposed convolution), the
/// last the largest; others are found pixel by pixel.
#[inline]
fn patch_pixels(
    s: &crate::config::StageShape,
    (py, px): (usize, usize),
    (p0, n, nx): (usize, usize, usize),
) -> Pixels {
    let (y, x) = (p0 / nx, p0 % nx);
    let at = |y: usize, x: usize| {
        (match s.kind {
            StageKind::Down => y * s.out_width + x,
            StageKind::Up => (2 * y + py) * s.out_width + 2 * x + px,
        }) as u32
    };
    let mut offsets = [0u32; PIXELS];
    // (Loops, not `array::from_fn`: its closure is not always inlined, and
    // then costs a call a pixel.)
    let reach = if x + n <= nx {
        let (first, step) = (at(y, x), 1 + u32::from(s.kind == StageKind::Up));
        for (i, offset) in offsets.iter_mut().enumerate() {
            *offset = first + step * i.min(n.saturating_sub(1)) as u32;
        }
        offsets[PIXELS - 1] + u32::from(n > 0)
    } else {
        let (mut y, mut x, mut last, mut reach) = (y, x, 0, 0);
        for (i, offset) in offsets.iter_mut().enumerate() {
            if i < n {
                last = at(y, x);
                reach = reach.max(last + 1);
                x += 1;
                if x == nx {
                    (y, x) = (y + 1, 0);
                }
            }
            *offset = last;
        }
        reach
    };
    Pixels {
        offsets,
        n: n as u32,
        reach,
    }
}

/// The class `(py, px)` (a grid of `ny` x `nx` pixels) of a transposed
/// convolution with one output channel, shift 33 to 62 and its whole input
/// in `band` (with room for every block's reads), 16 pixels of a row at a
/// time in the lanes and requantized there ([`pixel_store`], from the
/// folded bias `bias` and the class's laid-out `weights`). Returns the
/// clipped count.
fn one_channel_up(
    layer: &ConvLayer<'_>,
    (input, output): (&[u8], &mut [u8]),
    band: &mut Band<'_>,
    weights: &[u8],
    bias: i32,
    (py, px, ny, nx): (usize, usize, usize, usize),
) -> u64 {
    let s = &layer.shape;
    let (m, shift) = layer.requant(0);
    let requant = [m, 32 - shift, layer.output_zero_point];
    let (plane, band_width) = (band.plane(), band.width);
    let mut clipped = 0;
    for y in 0..ny {
        let base = band.hold(layer, input, (y + py) as isize - 1);
        let row = (2 * y + py) * s.out_width + px;
        for x0 in (0..nx).step_by(16) {
            let band = &band.bytes[base + x0 + px..];
            let pixels = (row + 2 * x0, 16.min(nx - x0));
            let (c, w) = (s.in_channels, (plane, band_width));
            clipped += u64::from(pixel_store(
                band, w, weights, c, bias, &requant, output, pixels,
            ));
        }
    }
    clipped
}

/// A 4 x 4 convolution with stride 2, one input channel (the first layer's)
/// and shifts 33 to 62, its whole input in `band` (with room for every
/// block's reads): for each pair of output channels, eight pixels of a row
/// at a time in the lanes, requantized there ([`pixel_store_down2`]; a last
/// lone channel by [`pixel_store_down`]), from the folded biases `bias` and
/// the channels' `weights` in place. Returns the clipped count.
fn first_layer(
    layer: &ConvLayer<'_>,
    (input, output): (&[u8], &mut [u8]),
    band: &mut Band<'_>,
    weights: &[u8],
    bias: &[i32],
) -> u64 {
    let s = &layer.shape;
    let (oh, ow) = (s.out_height, s.out_width);
    let dims = (band.plane(), band.width);
    let mut clipped = 0;
    for o in (0..s.out_channels).step_by(2) {
        let (m, shift) = layer.requant(o);
        let requant = [m, 32 - shift, layer.output_zero_point];
        let two = o + 1 < s.out_channels;
        let mut params = [bias[o], m, 32 - shift, layer.output_zero_point, 0, 0, -1, 0];
        if two {
            let (m, shift) = layer.requant(o + 1);
            params[4..].copy_from_slice(&[bias[o + 1], m, 32 - shift, layer.output_zero_point]);
        }
        for y in 0..oh {
            let base = band.hold(layer, input, 2 * y as isize - 1);
            let row = &band.bytes[base..];
            for x0 in (0..ow).step_by(8) {
                let (at, n) = (o * oh * ow + y * ow + x0, 8.min(ow - x0));
                let band = &row[2 * x0..];
                clipped += u64::from(if two {
                    let w = &weights[16 * o..][..32];
                    pixel_store_down2(band, dims.1, w, &params, output, (at, at + oh * ow, n))
                } else {
                    let w = &weights[16 * o..][..16];
                    pixel_store_down(band, dims, w, 1, bias[o], &requant, output, (at, n))
                });
            }
        }
    }
    clipped
}

/// Lays out every output channel's weights of class `class` in group order
/// (`taps` bytes each) into `dst`: four input channels' taps by one gather
/// (the taps past a kernel smaller than 4 x 4 predicated off: 0), the
/// channels past the last four word by word.
fn lay_out(layer: &ConvLayer<'_>, (py, px): (usize, usize), taps: usize, dst: &mut [u8]) {
    let s = &layer.shape;
    let kind = s.kind;
    let c = s.in_channels;
    let (kh, kw) = s.kernel;
    let per = kh * kw;
    // Each group's four taps (ky, kx) in a channel's kernel: down kernel row
    // g % kh, columns 0 to 3; up (3 - py, 3 - px), (3 - py, 1 - px),
    // (1 - py, 3 - px), (1 - py, 1 - px).
    let (at, stride, quads) = match kind {
        StageKind::Up => (
            [
                (3 - py, 3 - px),
                (3 - py, 1 - px),
                (1 - py, 3 - px),
                (1 - py, 1 - px),
            ],
            4 * per,
            c / 4,
        ),
        // A channel's kernel rows are consecutive groups: a quad is one
        // channel's four rows when the kernel has four.
        StageKind::Down => (
            [(0, 0), (1, 0), (2, 0), (3, 0)],
            per,
            if kh == 4 { c } else { 0 },
        ),
    };
    let mut offsets = [0u8; 16];
    let mut lanes = 0u16;
    for l in 0..16 {
        let (ky, kx) = match kind {
            StageKind::Up => (at[l % 4].0, at[l % 4].1),
            StageKind::Down => (l / 4, l % 4),
        };
        let channel = match kind {
            StageKind::Up => l / 4,
            StageKind::Down => 0,
        };
        if ky < kh && kx < kw {
            offsets[l] = (channel * per + ky * kw + kx) as u8;
            lanes |= 1 << l;
        }
    }
    for (o, row) in dst.chunks_exact_mut(taps).take(s.out_channels).enumerate() {
        let filter = &layer.weights[o * per * c..][..per * c];
        gather::<16>(filter, stride, &offsets, lanes, row, quads);
        for (g, word) in row.chunks_exact_mut(4).enumerate().skip(4 * quads) {
            word.copy_from_slice(&weight_word(layer, kind, (py, px), g, o));
        }
    }
}

/// Input rows of every channel with their padding: `[channel][row][col]`,
/// `col` the input column plus one (`width` columns), the input zero point
/// around the rows and in the rows outside the input. It holds the whole
/// input (one padding row above, three below) where that fits [`BAND`]
/// bytes, else a window of `rows` rows moved as the outputs go down.
struct Band<'b> {
    bytes: &'b mut [u8],
    /// The first input row held (`None`: none yet).
    first: Option<isize>,
    rows: usize,
    width: usize,
    /// Whether it holds the whole input.
    whole: bool,
}

impl<'b> Band<'b> {
    /// A band for `layer` holding `window` rows at a time, or the whole
    /// input, in `buffer`; `None` when not even the window fits.
    fn new(layer: &ConvLayer<'_>, window: usize, buffer: &'b mut Buffer<BAND>) -> Option<Band<'b>> {
        let s = &layer.shape;
        // One column of padding on the left, three on the right (a kernel
        // narrower than 4 reads past its last tap, with weight 0).
        let width = s.in_width + 4;
        let whole = s.in_channels * (s.in_height + 4) * width <= BAND;
        let rows = if whole { s.in_height + 4 } else { window };
        let len = s.in_channels * rows * width;
        (len <= BAND).then(|| Band {
            bytes: buffer.filled(len, layer.input_zero_point as u8),
            first: None,
            rows,
            width,
            whole,
        })
    }

    /// Holds input rows `first ..` (as many as the window has) and returns
    /// where input row `first` starts in a channel's rows.
    #[must_use]
    #[inline]
    fn hold(&mut self, layer: &ConvLayer<'_>, input: &[u8], first: isize) -> usize {
        let start = if self.whole { -1 } else { first };
        if self.first != Some(start) {
            self.first = Some(start);
            self.fill(layer, input, start);
        }
        (first - start) as usize * self.width
    }

    /// Copies input rows `start .. start + rows` of every channel in (the
    /// band starts filled with the zero point: only the rows outside the
    /// input of a moving window need it again).
    #[inline(never)]
    fn fill(&mut self, layer: &ConvLayer<'_>, input: &[u8], start: isize) {
        let s = &layer.shape;
        let (ih, iw) = (s.in_height, s.in_width);
        let zp = layer.input_zero_point as u8;
        // The rows of the window inside the input.
        let (top, end) = (start.max(0), (start + self.rows as isize).min(ih as isize));
        let (rows, width) = (self.rows, self.width);
        for (c, plane) in self.bytes.chunks_exact_mut(rows * width).enumerate() {
            if top < end {
                let src = &input[(c * ih + top as usize) * iw..];
                let at = (top - start) as usize * width + 1;
                copy_rows(src, iw, &mut plane[at..], width, (end - top) as usize);
            }
            if !self.whole {
                for (r, row) in plane.chunks_exact_mut(width).enumerate() {
                    if !(top..end).contains(&(start + r as isize)) {
                        row.fill(zp);
                    }
                }
            }
        }
    }

    /// Bytes from one channel's rows to the next's.
    fn plane(&self) -> usize {
        self.rows * self.width
    }
}

/// The byte offsets in a band `width` bytes wide of [`build`]'s gathers
/// (used where the rows are narrow enough for them to fit bytes), lane `l`:
/// a convolution's kernel row `l / 4`, column `l % 4`; a transposed
/// convolution's pixel `l / 4` (one column further each) at row and column
/// `(0, 0), (0, 1), (1, 0), (1, 1)` for `l % 4`.
fn gather_offsets(kind: StageKind, width: usize) -> [u8; 16] {
    wide_offsets(kind, width).map(|o| o as u8)
}

/// [`gather_offsets`] as halfwords (for [`gather_wide`], where the rows are
/// too wide for bytes).
fn wide_offsets(kind: StageKind, width: usize) -> [u16; 16] {
    core::array::from_fn(|l| {
        (match kind {
            StageKind::Down => (l / 4) * width + l % 4,
            StageKind::Up => [0, 1, width, width + 1][l % 4] + l / 4,
        }) as u16
    })
}

/// Copies the input bytes of pixels `p0 .. p0 + n` of the class grid (`nx`
/// columns) into `patch` through `band` (not the bytes past a pixel's
/// `taps` to the chunk's end: the register block multiplies them by zero
/// weights). A convolution's pixel with a 4 x 4 kernel
/// gathers each channel's 16 bytes at once (rows of up to 82 columns), and
/// so does a transposed convolution with four pixels of one row each quad
/// of channels (rows of up to 247 columns); the others are copied word by
/// word.
#[allow(clippy::too_many_arguments)]
fn build(
    layer: &ConvLayer<'_>,
    input: &[u8],
    band: &mut Band<'_>,
    (at, wide): (&[u8; 16], &[u16; 16]),
    (py, px): (usize, usize),
    (p0, n, nx): (usize, usize, usize),
    patch: &mut [u8],
) {
    let s = &layer.shape;
    let c = s.in_channels;
    let w = band.width;
    let word = |k: usize, i: usize| (k / 16) * 16 * PIXELS + i * 16 + k % 16;
    match s.kind {
        StageKind::Down => {
            let kh = s.kernel.0;
            for i in 0..n {
                let (y, x) = ((p0 + i) / nx, (p0 + i) % nx);
                let base = band.hold(layer, input, 2 * y as isize - 1) + 2 * x;
                let plane = band.plane();
                if s.kernel == (4, 4) && w <= 84 {
                    gather::<64>(
                        &band.bytes[base..],
                        plane,
                        at,
                        0xFFFF,
                        &mut patch[16 * i..],
                        c,
                    );
                    continue;
                }
                if s.kernel == (4, 4) && w < 21_845 {
                    gather_wide::<64>(&band.bytes[base..], plane, wide, &mut patch[16 * i..], c);
                    continue;
                }
                for g in 0..c * kh {
                    let at = (g / kh) * plane + (g % kh) * w + base;
                    let k = word(4 * g, i);
                    patch[k..k + 4].copy_from_slice(&band.bytes[at..at + 4]);
                }
            }
        }
        StageKind::Up => {
            let (y, x) = (p0 / nx, p0 % nx);
            let base = band.hold(layer, input, (y + py) as isize - 1);
            let plane = band.plane();
            let mut first = 0;
            if n == PIXELS && x + PIXELS <= nx && w <= 251 {
                gather_interleave(&band.bytes[base + x + px..], plane, at, patch, c / 4);
                first = 4 * (c / 4);
            }
            for i in (0..n).take_while(|_| first < c) {
                let (y, x) = ((p0 + i) / nx, (p0 + i) % nx);
                let base = band.hold(layer, input, (y + py) as isize - 1);
                for g in first..c {
                    let at = g * plane + base + x + px;
                    let b = &band.bytes;
                    let k = word(4 * g, i);
                    patch[k..k + 4].copy_from_slice(&[b[at], b[at + 1], b[at + w], b[at + w + 1]]);
                }
            }
        }
    }
}

/// Requantizes the `n` first of the sums `acc` of output channel `o` into
/// its plane at `offsets`: by [`requantize4`] for shifts 33 to 62 (what
/// quantizers write), else by [`Requantizer`]. Returns the clipped count.
fn store(
    layer: &ConvLayer<'_>,
    o: usize,
    acc: &[i32],
    offsets: &[u32; PIXELS],
    n: usize,
    output: &mut [u8],
) -> u64 {
    let s = &layer.shape;
    let plane = s.out_height * s.out_width;
    let plane = &mut output[o * plane..][..plane];
    let (m, shift) = layer.requant(o);
    let zp = layer.output_zero_point;
    if (33..=62).contains(&shift) {
        let acc = [acc[0], acc[1], acc[2], acc[3]];
        return u64::from(requantize4(
            acc,
            m,
            1 << (shift - 33),
            (shift - 32) as u32,
            zp,
            plane,
            offsets,
            n,
        ));
    }
    let r = Requantizer::new(m, shift);
    let mut clipped = 0;
    for (&a, &at) in acc.iter().zip(offsets).take(n) {
        // Saturating the sum changes no comparison with [-128, 127].
        let v = r.apply(a).saturating_add(zp);
        let q = v.clamp(-128, 127);
        clipped += u64::from(q != v);
        plane[at as usize] = q as i8 as u8;
    }
    clipped
}
