//! Both convolutions as products of packed pairs (see the parent module for
//! the pairs and the reasons).
//!
//! Both run register blocks whose accumulators stay in registers over the
//! whole reduction: the 4 x 2 [`quad_blocks`] where four channels (or
//! pixels) are left, else the 2 x 2 block (two pixels, two channels), the
//! weights unpacked once into `i16` pairs interleaved by channel (`w[k][j]`
//! at `4 k + j` for four channels, `2 k + j` for two).
//!
//! * Down: the centred input pairs of a chunk of output pixels are gathered
//!   into the scratch, interleaved by pixel (`x[q][k][i]` at
//!   `(q depth + k) 2 + i` for pixel pair `q`), then every four channels run
//!   over them ([`quad_blocks`], the weights its `a`), the channels left
//!   two at a time ([`block`]).
//! * Up: a window of input rows is centred into a band in (row, channel)
//!   order; an output pixel's reduction is then `2 C` consecutive band rows
//!   at one column, which the block reads in place: a band of pair words
//!   ([`Pairs`]; four pixels of two channels a block, [`quad_blocks`], or of a
//!   single channel, [`pair_block4`], then two pixels, [`pair_block`]) where
//!   a row fits one of [`PAIR_STRIDES`] and two rows of every channel fit,
//!   else one of `i16` rows ([`Halves`], [`band_block`]).

use super::{
    band_block, block, gather_columns, gather_rows, pack, pair_block, pair_block4, quad_blocks,
    requantize_row, ssub16, sxtb16, unpack_columns, unpack_rows,
};
use crate::config::StageKind;
use crate::fixed::Requantizer;
use crate::kernels::ConvLayer;

/// Words of a convolution's scratch (pixel pairs and weight pairs): 32 KiB,
/// no more stack than a transposed convolution's band and weights take,
/// and the more pixels a chunk, the fewer times the weight pairs are
/// unpacked.
pub const SCRATCH: usize = 8192;
/// Most pair words per output pixel of a convolution (its weight pairs for
/// four channels take a quarter of the scratch): 256 input channels with a
/// 4-row kernel.
pub const MAX_DEPTH: usize = SCRATCH / 16;
/// Halfwords of a transposed convolution's band of centred input rows
/// (16 KiB).
pub const BAND: usize = 8192;
/// Words of a transposed convolution's band of pair words (32 KiB: about as
/// many rows as [`BAND`]'s, each word a pair, so that the weight pairs,
/// unpacked once per window, serve as many output rows).
pub const PAIR_BAND: usize = 8192;
/// Words of a transposed convolution's weight pairs, two channels of all
/// four parity classes (8 KiB): up to 128 input channels.
pub const UP_WEIGHTS: usize = 2048;
/// Most output pixels whose accumulators one pass keeps (2 KiB for two
/// channels) before requantizing them.
const ROW: usize = 256;

/// Whether a reduction of `rows` pair rows runs in [`quad_blocks`]'
/// assembly loop (a non-zero multiple of eight; everywhere else the 2 x 2
/// blocks are the faster).
fn quad_rows(rows: usize) -> bool {
    rows > 0 && rows.is_multiple_of(8)
}

/// A pair of output channels: biases and requantizations (the second a copy
/// of the first, unused, when `o` is the last channel).
struct Channels {
    two: bool,
    bias: [i32; 2],
    requant: [Requantizer; 2],
}

impl Channels {
    fn new(layer: &ConvLayer<'_>, o: usize) -> Self {
        let two = o + 1 < layer.shape.out_channels;
        let r = |o: usize| {
            let (m, s) = layer.requant(o);
            Requantizer::new(m, s)
        };
        let second = if two { o + 1 } else { o };
        Channels {
            two,
            bias: [layer.bias(o), layer.bias(second)],
            requant: [r(o), r(second)],
        }
    }

    /// The block's accumulators at the biases.
    fn start(&self) -> [i32; 4] {
        let [b0, b1] = self.bias;
        [b0, b0, b1, b1]
    }
}

/// Accumulators of `C` channels for up to [`ROW`] pixels (and two spare:
/// a pair's second pixel past the end lands there).
struct Sums<const C: usize>([[i32; ROW + 2]; C]);

impl<const C: usize> Sums<C> {
    fn new() -> Self {
        Sums([[0; ROW + 2]; C])
    }

    /// Keeps block `[p0 c0, p1 c0, p0 c1, p1 c1]` as pixels `i` and
    /// `i + step` of channels 0 and 1.
    #[inline(always)]
    fn put(&mut self, i: usize, step: usize, acc: [i32; 4]) {
        let [a, b, c, d] = acc;
        self.0[0][i] = a;
        self.0[0][i + step] = b;
        self.0[1][i] = c;
        self.0[1][i + step] = d;
    }

    /// Keeps a single channel's block of four pixels as pixels `i`, `i + 2`,
    /// `i + 4` and `i + 6` of channel 0.
    #[inline(always)]
    fn put4(&mut self, i: usize, acc: [i32; 4]) {
        for (k, v) in acc.into_iter().enumerate() {
            self.0[0][i + 2 * k] = v;
        }
    }

    /// Requantizes the sums of channel `j` by `r` into `out` (as many as it
    /// has bytes); returns the clipped count. (Not inlined: in a loop of its
    /// own it keeps its operands in registers.)
    #[inline(never)]
    fn store(&self, j: usize, r: Requantizer, zp: i32, out: &mut [u8]) -> u32 {
        // The common shifts in one pass; where it clipped, a clipped value
        // is one whose byte is an end of the int8 range, so only those
        // values are requantized again to count them.
        if let Some(form) = r.high_word() {
            if !requantize_row(&self.0[j], out, form, zp) {
                return 0;
            }
            let ends = out
                .iter()
                .zip(&self.0[j])
                .filter(|(&o, _)| o == 0x7F || o == 0x80);
            return ends
                .map(|(_, &acc)| {
                    u32::from(!(-128..=127).contains(&r.apply(acc).saturating_add(zp)))
                })
                .sum();
        }
        let mut clipped = 0;
        for (o, &acc) in out.iter_mut().zip(&self.0[j]) {
            // Saturating the sum changes no comparison with [-128, 127].
            let v = r.apply(acc).saturating_add(zp);
            let q = v.clamp(-128, 127);
            clipped += u32::from(q != v);
            *o = q as i8 as u8;
        }
        clipped
    }
}

/// The four bytes at `at` as a little-endian word (one unaligned load).
#[inline(always)]
fn word(bytes: &[u8], at: usize) -> u32 {
    let b: [u8; 4] = bytes[at..at + 4].try_into().expect("four bytes");
    u32::from_le_bytes(b)
}

/// Up to four bytes as a little-endian word, zeros past them.
#[inline(always)]
fn short_word(bytes: &[u8]) -> u32 {
    bytes
        .iter()
        .take(4)
        .enumerate()
        .fold(0, |v, (i, &b)| v | (b as u32) << (8 * i))
}

/// Kernel row `ky` of a channel's filter `f` (`kh x kw` bytes) as a word,
/// zeros past the kernel's columns.
#[inline(always)]
fn kernel_row(f: &[u8], ky: usize, kw: usize) -> u32 {
    if kw == 4 {
        word(f, 4 * ky)
    } else {
        short_word(&f[ky * kw..][..kw])
    }
}

/// Stride-2 pad-1 convolution; `None` (nothing written) when a pixel's
/// reduction has more than [`MAX_DEPTH`] pair words.
///
/// Pair `k = 2 (c kh + ky) + h` of output `(y, x)` is `(b0, b2)` (`h = 0`)
/// or `(b1, b3)` (`h = 1`) of the centred bytes at columns `2x - 1 .. 2x + 2`
/// of input row `2y - 1 + ky` of channel `c`, and of the weights
/// `w[o][c][ky][0..4]`.
pub(super) fn conv(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> Option<u64> {
    let s = &layer.shape;
    debug_assert_eq!(s.kind, StageKind::Down);
    let down = Down {
        layer,
        input,
        zp: pack(layer.input_zero_point as i16, layer.input_zero_point as i16),
    };
    let depth = 2 * s.in_channels * s.kernel.0;
    if depth > MAX_DEPTH {
        return None;
    }
    let pixels = s.out_height * s.out_width;
    let mut scratch = [0u32; SCRATCH];
    // Room for four channels' weight pairs.
    let (w, x) = scratch.split_at_mut(4 * depth);
    let pairs_per_chunk = (x.len() / (2 * depth)).min(ROW / 2);
    let zp = layer.output_zero_point;
    let mut sums = Sums::<4>::new();
    let mut clipped = 0u32;
    for p0 in (0..pixels).step_by(2 * pairs_per_chunk) {
        let n = (pixels - p0).min(2 * pairs_per_chunk);
        for (q, dst) in x
            .chunks_exact_mut(2 * depth)
            .take(n.div_ceil(2))
            .enumerate()
        {
            down.gather(p0 + 2 * q, dst);
        }
        let pairs = || x.chunks_exact(2 * depth).take(n.div_ceil(2)).enumerate();
        let mut o = 0;
        while o < s.out_channels {
            // Four channels a block while four are left (and the reduction
            // suits quad_blocks' loop), then two, then one.
            let four = o + 4 <= s.out_channels && quad_rows(depth);
            let chs = [
                Channels::new(layer, o),
                Channels::new(layer, o + 2 * usize::from(four)),
            ];
            if four {
                down.weights4(o, w);
                let [[b0, b1], [b2, b3]] = chs.each_ref().map(|c| c.bias);
                let start = [b0, b1, b2, b3, b0, b1, b2, b3];
                let out = sums.0.as_flattened_mut();
                quad_blocks::<4, { ROW + 2 }, false>(
                    w,
                    0,
                    x,
                    2 * depth,
                    depth,
                    n.div_ceil(2),
                    &start,
                    out,
                );
            } else {
                let w = &mut w[..2 * depth];
                down.weights(o, chs[0].two, w);
                for (q, xs) in pairs() {
                    sums.put(2 * q, 1, block(xs, w, chs[0].start()));
                }
            }
            let count = if four { 4 } else { 1 + usize::from(chs[0].two) };
            for j in 0..count {
                let out = &mut output[(o + j) * pixels + p0..][..n];
                clipped += sums.store(j, chs[j / 2].requant[j % 2], zp, out);
            }
            o += count;
        }
    }
    Some(u64::from(clipped))
}

/// Where a pixel's four input columns `col .. col + 4` fall in a row.
#[derive(Clone, Copy)]
enum Columns {
    /// All inside: one word load.
    Inside(usize),
    /// `col = -1`: the padding, then the row's first three bytes.
    Left,
    /// `col = width - 3`: the row's last three bytes, then the padding.
    Right,
    /// Anything else (rows narrower than 4): byte by byte.
    Bytes(isize),
}

impl Columns {
    fn new(col: isize, width: usize) -> Self {
        if col >= 0 && col as usize + 4 <= width {
            Columns::Inside(col as usize)
        } else if width >= 4 && col == -1 {
            Columns::Left
        } else if width >= 4 && col == width as isize - 3 {
            Columns::Right
        } else {
            Columns::Bytes(col)
        }
    }

    /// The four bytes of `row`, the zero point `zp` in the padding.
    #[inline(always)]
    fn fetch(self, row: &[u8], zp: u8) -> u32 {
        match self {
            Columns::Inside(at) => word(row, at),
            Columns::Left => (word(row, 0) << 8) | zp as u32,
            Columns::Right => (word(row, row.len() - 4) >> 8) | (zp as u32) << 24,
            Columns::Bytes(col) => {
                let byte = |i: isize| {
                    let at = col + i;
                    if at >= 0 && (at as usize) < row.len() {
                        row[at as usize]
                    } else {
                        zp
                    }
                };
                u32::from_le_bytes([byte(0), byte(1), byte(2), byte(3)])
            }
        }
    }
}

/// The gather and weights of a convolution.
struct Down<'a> {
    layer: &'a ConvLayer<'a>,
    input: &'a [u8],
    /// The input zero point in both halves.
    zp: u32,
}

impl Down<'_> {
    /// Writes the pairs of pixels `p` (slot 0) and `p + 1` (slot 1, zeros
    /// past the last pixel) to `dst[2 k + slot]`.
    #[inline]
    fn gather(&self, p: usize, dst: &mut [u32]) {
        let s = &self.layer.shape;
        let (ih, iw, kh, ow) = (s.in_height, s.in_width, s.kernel.0, s.out_width);
        let plane = ih * iw;
        let zp8 = self.zp as u8;
        let (y, x) = (p / ow, p % ow);
        if x + 1 >= ow {
            // The second pixel is on the next row, or past the last one.
            self.gather_one(p, 0, dst);
            if p + 1 < s.out_height * ow {
                self.gather_one(p + 1, 1, dst);
            } else {
                dst.iter_mut().skip(1).step_by(2).for_each(|v| *v = 0);
            }
            return;
        }
        let col = 2 * x as isize - 1;
        let (first, second) = (Columns::new(col, iw), Columns::new(col + 2, iw));
        let top = 2 * y as isize - 1;
        if let (Columns::Inside(i), Columns::Inside(_)) = (first, second) {
            if top >= 0 && top as usize + kh <= ih {
                // Every row and column inside (the common case).
                let at = top as usize * iw + i;
                gather_rows(self.input, at, iw, plane, kh, self.zp, dst);
                return;
            }
        }
        for ky in 0..kh {
            let iy = (2 * y + ky) as isize - 1;
            let pairs = dst.chunks_exact_mut(4).skip(ky).step_by(kh);
            if iy < 0 || iy as usize >= ih {
                pairs.for_each(|d| d.fill(0));
                continue;
            }
            let rows = self.input[iy as usize * iw..].chunks(plane).zip(pairs);
            let zp = zp8 as u32;
            // A loop per case of the columns, each with its words' loads known.
            match (first, second) {
                (Columns::Inside(i), Columns::Inside(_)) => {
                    // Both inside (the common case): two word loads a channel.
                    let at = iy as usize * iw + i;
                    gather_columns(self.input, at, plane, self.zp, &mut dst[4 * ky..], 4 * kh);
                }
                (Columns::Left, Columns::Inside(j)) if iw >= 4 => {
                    self.put_rows(rows, iw, |r| ((word(r, 0) << 8) | zp, word(r, j)));
                }
                (Columns::Inside(i), Columns::Right) => {
                    let right = |r: &[u8]| (word(r, iw - 4) >> 8) | zp << 24;
                    self.put_rows(rows, iw, |r| (word(r, i), right(r)));
                }
                _ => self.put_rows(rows, iw, |r| (first.fetch(r, zp8), second.fetch(r, zp8))),
            }
        }
    }

    /// For each channel's input row (`iw` bytes at the start of each) and its
    /// four pair words: the pairs of the two pixels' words `words(row)`.
    #[inline(always)]
    fn put_rows<'r>(
        &self,
        rows: impl Iterator<Item = (&'r [u8], &'r mut [u32])>,
        iw: usize,
        words: impl Fn(&[u8]) -> (u32, u32),
    ) {
        for (row, d) in rows {
            let (a, b) = words(&row[..iw]);
            d.copy_from_slice(&[
                ssub16(sxtb16::<0>(a), self.zp),
                ssub16(sxtb16::<0>(b), self.zp),
                ssub16(sxtb16::<8>(a), self.zp),
                ssub16(sxtb16::<8>(b), self.zp),
            ]);
        }
    }

    /// Pixel `p` alone into `dst[2 k + slot]`.
    fn gather_one(&self, p: usize, slot: usize, dst: &mut [u32]) {
        let s = &self.layer.shape;
        let (ih, iw, kh) = (s.in_height, s.in_width, s.kernel.0);
        let plane = ih * iw;
        let (y, x) = (p / s.out_width, p % s.out_width);
        let cols = Columns::new(2 * x as isize - 1, iw);
        for ky in 0..kh {
            let iy = (2 * y + ky) as isize - 1;
            let inside = iy >= 0 && (iy as usize) < ih;
            for (c, d) in dst.chunks_exact_mut(4).skip(ky).step_by(kh).enumerate() {
                if !inside {
                    d[slot] = 0;
                    d[slot + 2] = 0;
                    continue;
                }
                let row = &self.input[c * plane + iy as usize * iw..][..iw];
                let v = cols.fetch(row, self.zp as u8);
                d[slot] = ssub16(sxtb16::<0>(v), self.zp);
                d[slot + 2] = ssub16(sxtb16::<8>(v), self.zp);
            }
        }
    }

    /// Writes the weight pairs of output channels `o` to `o + 3` (all
    /// present) to `dst[4 k + j]`, [`quad_blocks`]' `a` for them.
    #[inline]
    fn weights4(&self, o: usize, dst: &mut [u32]) {
        let s = &self.layer.shape;
        let (kh, kw) = s.kernel;
        let len = s.in_channels * kh * kw;
        let f = |j: usize| &self.layer.weights[(o + j) * len..][..len];
        if kw == 4 {
            unpack_rows::<8>(f(0), f(1), dst);
            unpack_rows::<8>(f(2), f(3), &mut dst[2..]);
            return;
        }
        for j in 0..4 {
            for (r, row) in f(j).chunks_exact(kw).enumerate() {
                let a = short_word(row);
                dst[8 * r + j] = sxtb16::<0>(a);
                dst[8 * r + 4 + j] = sxtb16::<8>(a);
            }
        }
    }

    /// Writes the weight pairs of output channels `o` and `o + 1` (zeros
    /// unless `two`) to `dst[2 k + j]`.
    #[inline]
    fn weights(&self, o: usize, two: bool, dst: &mut [u32]) {
        let s = &self.layer.shape;
        let (kh, kw) = s.kernel;
        let len = s.in_channels * kh * kw;
        let f0 = &self.layer.weights[o * len..][..len];
        let (f1, mask) = if two {
            (&self.layer.weights[(o + 1) * len..][..len], u32::MAX)
        } else {
            (f0, 0)
        };
        if kw == 4 && two {
            unpack_rows::<4>(f0, f1, dst);
            return;
        }
        let rows = f0.chunks_exact(kw).zip(f1.chunks_exact(kw));
        for ((r0, r1), d) in rows.zip(dst.chunks_exact_mut(4)) {
            let (a, b) = if kw == 4 {
                (word(r0, 0), word(r1, 0) & mask)
            } else {
                (short_word(r0), short_word(r1) & mask)
            };
            d.copy_from_slice(&[
                sxtb16::<0>(a),
                sxtb16::<0>(b),
                sxtb16::<8>(a),
                sxtb16::<8>(b),
            ]);
        }
    }
}

/// Stride-2 pad-1 transposed convolution; `None` (nothing written) when the
/// band cannot hold two input rows or the weight pairs do not fit.
///
/// The input rows are centred into a band of rows in (row, channel) order,
/// each padded with a zero column on either side. Output
/// `(2Y + py, 2M + px)` (parity class `(py, px)`, see `kernels/panel.rs`)
/// takes, per input channel, the
/// columns `M + px - 1` and `M + px` of input row `Y + py - 1` with the
/// weights of kernel row `3 - py`, columns `3 - px` and `1 - px`, and the
/// same columns of input row `Y + py` with kernel row `1 - py`: the `2 C`
/// consecutive band rows from row `(Y + py - 1, 0)`, one stride apart, at
/// one column, one `i16` pair each. (A kernel row past a short kernel, and
/// one on the padding rows above and below the input, which are zeros and
/// add nothing, are left out.) The band holds a window of input rows;
/// consecutive windows share a row, and each class row is computed in the
/// window whose own rows hold the last row it reads (the first window's are
/// all of its rows, a later one's all but the shared first). Per window and
/// pair of output channels, the weight pairs of all four classes are
/// unpacked in one pass over the filters.
///
/// The band is one of pair words ([`Pairs`]: each column's pair already
/// made, rows a fixed stride apart) where a row fits one of
/// [`PAIR_STRIDES`] and two input rows fit, else one of halfwords
/// ([`Halves`]).
pub(super) fn conv_transposed(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
) -> Option<u64> {
    let s = &layer.shape;
    debug_assert_eq!(s.kind, StageKind::Up);
    let (channels, pw) = (s.in_channels, s.in_width + 2);
    // Each class's weight pairs: two channels, at most two taps.
    if 16 * channels > UP_WEIGHTS {
        return None;
    }
    match PAIR_STRIDES.iter().find(|&&st| st >= pw) {
        Some(&stride) if PAIR_BAND / (channels * stride) >= 2 => {
            Some(with_pairs(layer, input, output, stride))
        }
        _ if (BAND - 1) / (channels * pw) >= 2 => Some(with_halves(layer, input, output)),
        _ => None,
    }
}

/// [`transposed`] with a band of pair words, rows `stride` words apart.
#[inline(never)]
fn with_pairs(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8], stride: usize) -> u64 {
    let pw = layer.shape.in_width + 2;
    let mut band = Pairs {
        data: [0; PAIR_BAND],
        pw,
        stride,
    };
    transposed(layer, input, output, &mut band)
}

/// [`transposed`] with a band of halfwords.
#[inline(never)]
fn with_halves(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
    let pw = layer.shape.in_width + 2;
    let mut band = Halves {
        data: [0; BAND],
        pw,
    };
    transposed(layer, input, output, &mut band)
}

/// A band of centred input rows, one band row per input row and channel,
/// each padded with a zero column on either side.
trait Band {
    /// Window rows (band rows of every channel) that fit.
    fn fit(&self, channels: usize) -> usize;

    /// Writes band row `r`: `src` centred (the zero point `zp` in both halves
    /// of a word) between its zero columns.
    fn put(&mut self, r: usize, src: &[u8], zp: u32);

    /// Runs the blocks of one segment of a class row: output columns `px`,
    /// `px + 4`, ... below `n` of the segment (pixels `i` and `i + 2` a
    /// block), the first reading band row `top` at column `col` and each
    /// block two columns on, their sums into `sums`.
    #[allow(clippy::too_many_arguments)]
    fn row(
        &self,
        top: usize,
        col: usize,
        w: &[u32],
        ch: &Channels,
        px: usize,
        n: usize,
        sums: &mut Sums<2>,
    );
}

/// Input row `src` centred into `dst`, between zero columns.
fn centre(src: &[u8], zp: u32, dst: &mut [u16]) {
    let iw = src.len();
    dst[0] = 0;
    dst[iw + 1] = 0;
    let (body, tail) = dst[1..=iw].split_at_mut(iw / 4 * 4);
    for (d, b) in body.chunks_exact_mut(4).zip(src.chunks_exact(4)) {
        let v = word(b, 0);
        let (even, odd) = (ssub16(sxtb16::<0>(v), zp), ssub16(sxtb16::<8>(v), zp));
        d.copy_from_slice(&[
            even as u16,
            odd as u16,
            (even >> 16) as u16,
            (odd >> 16) as u16,
        ]);
    }
    for (d, &b) in tail.iter_mut().zip(&src[iw / 4 * 4..]) {
        *d = (b as i8 as i16).wrapping_sub(zp as i16) as u16;
    }
}

/// A band of `i16` rows `pw` halfwords apart: a block's pixel pairs are
/// the words at halfwords 0 and 1 of a row ([`band_block`]), and one
/// halfword is kept spare after the last row (a second pixel past the end of
/// a class row reads the halfword after the row; its sums are dropped).
struct Halves {
    data: [u16; BAND],
    pw: usize,
}

impl Band for Halves {
    fn fit(&self, channels: usize) -> usize {
        (BAND - 1) / (channels * self.pw)
    }

    fn put(&mut self, r: usize, src: &[u8], zp: u32) {
        centre(src, zp, &mut self.data[r * self.pw..][..self.pw]);
    }

    fn row(
        &self,
        top: usize,
        col: usize,
        w: &[u32],
        ch: &Channels,
        px: usize,
        n: usize,
        sums: &mut Sums<2>,
    ) {
        let start = top * self.pw + col;
        for (j, x) in (px..n).step_by(4).enumerate() {
            let acc = band_block(&self.data, start + 2 * j, self.pw, w, ch.start());
            sums.put(x, 2, acc);
        }
    }
}

/// A band of pair words, rows `stride` words apart (one of
/// [`PAIR_STRIDES`], at least `pw`): word `m` of a row is the pair of
/// columns `m` and `m + 1` (the last with a zero), so a block's pixels read
/// two consecutive words ([`pair_block`]), and a single channel's block of
/// four pixels four ([`pair_block4`]). The stride is a constant of the
/// loops: the row step is the loads' own.
struct Pairs {
    data: [u32; PAIR_BAND],
    pw: usize,
    stride: usize,
}

impl Band for Pairs {
    fn fit(&self, channels: usize) -> usize {
        PAIR_BAND / (channels * self.stride)
    }

    /// Word `m` of the row is the pair of centred columns `(m - 1, m)` of
    /// `src` (0 outside it): made from four bytes at a time, their even and
    /// odd pairs repacked (`PKHBT`, `PKHTB`).
    fn put(&mut self, r: usize, src: &[u8], zp: u32) {
        let row = &mut self.data[r * self.stride..][..self.pw];
        let iw = src.len();
        let (body, tail) = row[..iw].split_at_mut(iw / 4 * 4);
        // The last column so far in the low half.
        let mut prev = 0u32;
        for (d, b) in body.chunks_exact_mut(4).zip(src.chunks_exact(4)) {
            let v = word(b, 0);
            let (even, odd) = (ssub16(sxtb16::<0>(v), zp), ssub16(sxtb16::<8>(v), zp));
            d.copy_from_slice(&[
                (prev & 0xFFFF) | (even << 16),
                (even & 0xFFFF) | (odd << 16),
                (odd & 0xFFFF) | (even & 0xFFFF_0000),
                (even >> 16) | (odd & 0xFFFF_0000),
            ]);
            prev = odd >> 16;
        }
        for (d, &b) in tail.iter_mut().zip(&src[iw / 4 * 4..]) {
            let x = (b as i8 as i16).wrapping_sub(zp as i16) as u16 as u32;
            *d = prev | (x << 16);
            prev = x;
        }
        row[iw] = prev;
        row[iw + 1] = 0;
    }

    fn row(
        &self,
        top: usize,
        col: usize,
        w: &[u32],
        ch: &Channels,
        px: usize,
        n: usize,
        sums: &mut Sums<2>,
    ) {
        pair_row_with(
            self.stride,
            &self.data,
            top * self.stride + col,
            w,
            ch,
            (px, n),
            sums,
        );
    }
}

/// Defines [`PAIR_STRIDES`] and the dispatch from a stride to its
/// [`pair_row`].
macro_rules! pair_strides {
    ($($s:literal)*) => {
        /// The row strides of a pair band, in words (at most 255: `LDRD`
        /// steps up to 1020 bytes); a band's is the first at least its
        /// padded row.
        const PAIR_STRIDES: &[usize] = &[$($s),*];

        /// [`pair_row`] with `stride`, one of [`PAIR_STRIDES`].
        fn pair_row_with(
            stride: usize,
            x: &[u32],
            start: usize,
            w: &[u32],
            ch: &Channels,
            pixels: (usize, usize),
            sums: &mut Sums<2>,
        ) {
            match stride {
                $($s => pair_row::<$s>(x, start, w, ch, pixels, sums),)*
                _ => unreachable!("the strides are those of PAIR_STRIDES"),
            }
        }
    };
}

pair_strides!(4 6 8 10 12 16 18 24 34 48 66 96 130 192 255);

/// [`Band::row`] on a pair band of stride `S`, its first block at word
/// `start`, for output columns `pixels = (px, n)`: blocks of four pixels
/// while four fit (of both channels, [`quad_blocks`], or of a single one,
/// [`pair_block4`]), then blocks of two.
#[inline(never)]
fn pair_row<const S: usize>(
    x: &[u32],
    start: usize,
    w: &[u32],
    ch: &Channels,
    (px, n): (usize, usize),
    sums: &mut Sums<2>,
) {
    // Four-pixel blocks at columns px + 8 j with px + 8 j + 6 < n (of two
    // channels where the reduction suits quad_blocks' loop).
    let quad = ch.two && quad_rows(w.len() / 2);
    let fours = if n <= px + 6 || (ch.two && !quad) {
        0
    } else {
        (n - px - 7) / 8 + 1
    };
    if quad {
        let [b0, b1] = ch.bias;
        let acc = [b0, b0, b0, b0, b1, b1, b1, b1];
        let out = &mut sums.0.as_flattened_mut()[px..];
        quad_blocks::<S, { ROW + 2 }, true>(&x[start..], 4, w, 0, w.len() / 2, fours, &acc, out);
    } else {
        pair_block4::<S>(x, start, 4, w, ch.start(), fours, |j, acc| {
            sums.put4(px + 8 * j, acc)
        });
    }
    // Then two-pixel blocks at columns i, i + 4, ... below n.
    let i = px + 8 * fours;
    let twos = n.saturating_sub(i).div_ceil(4);
    pair_block::<S>(x, start + 4 * fours, 2, w, ch.start(), twos, |j, acc| {
        sums.put(i + 4 * j, 2, acc)
    });
}

/// The transposed convolution over `band` (see [`conv_transposed`]), which
/// fits two window rows; the clipped count.
fn transposed(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8], band: &mut impl Band) -> u64 {
    let s = &layer.shape;
    let (ih, iw, oh, ow) = (s.in_height, s.in_width, s.out_height, s.out_width);
    let (channels, (kh, kw)) = (s.in_channels, s.kernel);
    let fit = band.fit(channels);
    let class_words = 4 * channels;
    let zp = pack(layer.input_zero_point as i16, layer.input_zero_point as i16);
    let out_zp = layer.output_zero_point;
    let per_channel = kh * kw;
    let mut w = [0u32; UP_WEIGHTS];
    let mut sums = Sums::<2>::new();
    let mut clipped = 0u32;
    // Per class row parity py: its kernel rows (upper, lower) if inside the
    // kernel, and the pair words per pixel.
    let taps = |py: usize| {
        [
            (3 - py < kh).then_some(3 - py),
            (1 - py < kh).then_some(1 - py),
        ]
    };
    let depth = |py: usize| 2 * channels * taps(py).iter().flatten().count();
    // Of class row y of parity py, which reads input rows Y + py - 1 (the
    // upper tap) and Y + py (the lower), leaving out a tap past the kernel or
    // on a padding row: the first and last input rows read, and where its
    // taps' weight pairs start among its class's and how many they are.
    let tap = 2 * channels;
    let reads = |py: usize, y: usize| {
        let [upper, lower] = taps(py).map(|t| t.is_some());
        let upper_in = upper && y + py >= 1;
        let lower_in = lower && y + py < ih;
        let (first, last) = match (upper_in, lower_in) {
            (true, true) => (y + py - 1, y + py),
            (true, false) => (y + py - 1, y + py - 1),
            (false, true) => (y + py, y + py),
            // None: where the rows around it are (every class row's last row
            // is then Y + py - 1 or Y + py, within the input: never falling
            // as Y grows).
            (false, false) => {
                let r = (y + py).saturating_sub(1).min(ih - 1);
                (r, r)
            }
        };
        let from = if upper && !upper_in { tap } else { 0 };
        (
            first,
            last,
            from,
            tap * (usize::from(upper_in) + usize::from(lower_in)),
        )
    };
    // The window holds input rows a .. a + rows (the padding rows above and
    // below the input, all zeros, add nothing and are left out); consecutive
    // windows share a row.
    let mut a = 0;
    loop {
        let rows = fit.min(ih - a);
        for i in 0..rows {
            for c in 0..channels {
                band.put(i * channels + c, &input[(c * ih + a + i) * iw..][..iw], zp);
            }
        }
        // The window's own rows: a class row is computed in the window of the
        // last input row it reads (a contiguous run of each parity's rows).
        let own = if a == 0 { 0 } else { a + 1 }..a + rows;
        let class_rows = [0, 1].map(|py| {
            let mut ys = (0..(oh + 1 - py) / 2).filter(|&y| own.contains(&reads(py, y).1));
            let first = ys.next();
            first.map_or(0..0, |f| f..ys.next_back().unwrap_or(f) + 1)
        });
        for o in (0..s.out_channels).step_by(2) {
            let ch = Channels::new(layer, o);
            // Weight pairs of class (py, px) at (2 py + px) class_words: both
            // column parities and both channels from one load of each
            // channel's kernel row. Kernel columns (3 - px, 1 - px) are
            // bytes (3, 1) of the row's word, or (2, 0).
            let filters =
                |o: usize| &layer.weights[o * channels * per_channel..][..channels * per_channel];
            let (f0, f1, mask) = if ch.two {
                (filters(o), filters(o + 1), u32::MAX)
            } else {
                (filters(o), filters(o), 0)
            };
            for py in 0..2 {
                let (w0, w1) = w[2 * py * class_words..].split_at_mut(class_words);
                let (w0, w1) = (&mut w0[..depth(py)], &mut w1[..depth(py)]);
                if kw == 4 && ch.two {
                    // Each tap's words for all channels, the filters'
                    // kernel rows `per_channel` bytes apart.
                    let mut k = 0;
                    for ky in taps(py).into_iter().flatten() {
                        let (w0, w1) = (&mut w0[k..][..2 * channels], &mut w1[k..][..2 * channels]);
                        unpack_columns(&f0[4 * ky..], &f1[4 * ky..], per_channel, w0, w1);
                        k += 2 * channels;
                    }
                    continue;
                }
                let mut pairs = w0.chunks_exact_mut(2).zip(w1.chunks_exact_mut(2));
                for ky in taps(py).into_iter().flatten() {
                    // (The filters first: `zip` then stops without taking a
                    // pair.)
                    let rows = f0
                        .chunks_exact(per_channel)
                        .zip(f1.chunks_exact(per_channel));
                    for ((a, b), (d0, d1)) in rows.zip(pairs.by_ref()) {
                        let (a, b) = (kernel_row(a, ky, kw), kernel_row(b, ky, kw) & mask);
                        d0.copy_from_slice(&[sxtb16::<24>(a), sxtb16::<24>(b)]);
                        d1.copy_from_slice(&[sxtb16::<16>(a), sxtb16::<16>(b)]);
                    }
                }
            }
            for py in 0..2 {
                for y in class_rows[py].clone() {
                    let (first, _, from, len) = reads(py, y);
                    let top = first - a;
                    // Output row 2y + py, both column parities, ROW columns
                    // (an even number) at a time: column 2M + px of the
                    // segment reads band column M + px.
                    for x0 in (0..ow).step_by(ROW) {
                        let n = (ow - x0).min(ROW);
                        for px in 0..2 {
                            let w = &w[(2 * py + px) * class_words + from..][..len];
                            band.row(top * channels, x0 / 2 + px, w, &ch, px, n, &mut sums);
                        }
                        for j in 0..1 + usize::from(ch.two) {
                            let row = (o + j) * oh + 2 * y + py;
                            let out = &mut output[row * ow + x0..][..n];
                            clipped += sums.store(j, ch.requant[j], out_zp, out);
                        }
                    }
                }
            }
        }
        if a + rows >= ih {
            return u64::from(clipped);
        }
        a += rows - 1;
    }
}
