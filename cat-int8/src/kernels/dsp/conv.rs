//! Both convolutions as products of packed pairs (see the parent module for
//! the pairs and the reasons).
//!
//! Both run the 2 x 2 register block: two output pixels times two output
//! channels, the weights of the two channels unpacked once into `i16` pairs
//! interleaved by channel (`w[k][j]` at `2 k + j`), the block's four
//! accumulators in registers over the whole reduction.
//!
//! * Down: the centred input pairs of a chunk of output pixels are gathered
//!   into the scratch, interleaved by pixel (`x[q][k][i]` at
//!   `(q depth + k) 2 + i` for pixel pair `q`), then every channel pair runs
//!   over them ([`block`]).
//! * Up: a window of input rows is centred into a band of `i16` rows in
//!   (row, channel) order; an output pixel's reduction is then `2 C`
//!   consecutive band rows at one column, which the block reads in place
//!   ([`band_block`]).

use super::{band_block, block, pack, ssub16, sxtb16};
use crate::config::StageKind;
use crate::fixed::Requantizer;
use crate::kernels::ConvLayer;

/// Words of a convolution's scratch (pixel pairs and weight pairs): 16 KiB.
pub const SCRATCH: usize = 4096;
/// Halfwords of a transposed convolution's band of centred input rows
/// (12 KiB).
pub const BAND: usize = 6144;
/// Words of a transposed convolution's weight pairs (4 KiB).
pub const UP_WEIGHTS: usize = 1024;
/// Most pair words per output pixel of a convolution (its weight pairs for
/// two channels take a quarter of the scratch): 256 input channels with a
/// 4-row kernel.
pub const MAX_DEPTH: usize = SCRATCH / 8;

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

    /// Stores the block `[p0 c0, p1 c0, p0 c1, p1 c1]` at output indices
    /// `at[i]` of channel 0 (`None`: no second pixel) and `at + plane` of
    /// channel 1; returns the clipped count.
    #[inline(always)]
    fn store(
        &self,
        acc: [i32; 4],
        at: (usize, Option<usize>),
        plane: usize,
        zp: i32,
        output: &mut [u8],
    ) -> u32 {
        let mut clipped = 0;
        let [r0, r1] = &self.requant;
        output[at.0] = store(acc[0], r0, zp, &mut clipped);
        if let Some(next) = at.1 {
            output[next] = store(acc[1], r0, zp, &mut clipped);
        }
        if self.two {
            output[at.0 + plane] = store(acc[2], r1, zp, &mut clipped);
            if let Some(next) = at.1 {
                output[next + plane] = store(acc[3], r1, zp, &mut clipped);
            }
        }
        clipped
    }
}

/// Requantizes `acc`, adds the zero point and saturates, counting clips.
#[inline(always)]
fn store(acc: i32, r: &Requantizer, zp: i32, clipped: &mut u32) -> u8 {
    // Saturating the sum changes no comparison with [-128, 127].
    let v = r.apply(acc).saturating_add(zp);
    let q = v.clamp(-128, 127);
    *clipped += u32::from(q != v);
    q as i8 as u8
}

/// The four bytes at `at` as a little-endian word (one unaligned load).
#[inline(always)]
fn word(bytes: &[u8], at: usize) -> u32 {
    let b = &bytes[at..at + 4];
    u32::from_le_bytes([b[0], b[1], b[2], b[3]])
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
    let (w, x) = scratch.split_at_mut(2 * depth);
    let pairs_per_chunk = x.len() / (2 * depth);
    let zp = layer.output_zero_point;
    let mut clipped = 0u32;
    for p0 in (0..pixels).step_by(2 * pairs_per_chunk) {
        let n = (pixels - p0).min(2 * pairs_per_chunk);
        let pairs = n.div_ceil(2);
        for (q, dst) in x.chunks_exact_mut(2 * depth).take(pairs).enumerate() {
            down.gather(p0 + 2 * q, dst);
        }
        for o in (0..s.out_channels).step_by(2) {
            let ch = Channels::new(layer, o);
            down.weights(o, w);
            if ch.two {
                down.weights(o + 1, &mut w[1..]);
            } else {
                w.iter_mut().skip(1).step_by(2).for_each(|v| *v = 0);
            }
            let at = o * pixels;
            for (q, xs) in x.chunks_exact(2 * depth).take(pairs).enumerate() {
                let p = at + p0 + 2 * q;
                let second = (p0 + 2 * q + 1 < pixels).then_some(p + 1);
                let acc = block(xs, w, ch.start());
                clipped += ch.store(acc, (p, second), pixels, zp, output);
            }
        }
    }
    Some(u64::from(clipped))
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
        let (y, x) = (p / ow, p % ow);
        // Both pixels in one row, the six columns 2x - 1 .. 2x + 4 inside.
        if x == 0 || x + 1 >= ow || 2 * x + 5 > iw {
            self.gather_one(p, dst);
            if p + 1 < s.out_height * ow {
                self.gather_one(p + 1, &mut dst[1..]);
            } else {
                dst.iter_mut().skip(1).step_by(2).for_each(|v| *v = 0);
            }
            return;
        }
        let plane = ih * iw;
        for ky in 0..kh {
            let iy = (2 * y + ky) as isize - 1;
            let pairs = dst.chunks_exact_mut(4).skip(ky).step_by(kh);
            if iy < 0 || iy as usize >= ih {
                pairs.for_each(|d| d.fill(0));
                continue;
            }
            let start = iy as usize * iw + 2 * x - 1;
            for (c, d) in pairs.enumerate() {
                let at = c * plane + start;
                let (a, b) = (word(self.input, at), word(self.input, at + 2));
                d[0] = ssub16(sxtb16::<0>(a), self.zp);
                d[1] = ssub16(sxtb16::<0>(b), self.zp);
                d[2] = ssub16(sxtb16::<8>(a), self.zp);
                d[3] = ssub16(sxtb16::<8>(b), self.zp);
            }
        }
    }

    /// Pixel `p` alone into `dst[2 k]`, any position (padding as zeros).
    fn gather_one(&self, p: usize, dst: &mut [u32]) {
        let s = &self.layer.shape;
        let (ih, iw, kh) = (s.in_height, s.in_width, s.kernel.0);
        let plane = ih * iw;
        let (y, x) = (p / s.out_width, p % s.out_width);
        let col = 2 * x as isize - 1;
        let zp = self.zp as u8;
        for ky in 0..kh {
            let iy = (2 * y + ky) as isize - 1;
            let inside = iy >= 0 && (iy as usize) < ih;
            for (c, d) in dst.chunks_mut(4).skip(ky).step_by(kh).enumerate() {
                if !inside {
                    d[0] = 0;
                    d[2] = 0;
                    continue;
                }
                let row = &self.input[c * plane + iy as usize * iw..][..iw];
                let byte = |i: isize| {
                    let at = col + i;
                    if at >= 0 && (at as usize) < iw {
                        row[at as usize]
                    } else {
                        zp
                    }
                };
                let v = u32::from_le_bytes([byte(0), byte(1), byte(2), byte(3)]);
                d[0] = ssub16(sxtb16::<0>(v), self.zp);
                d[2] = ssub16(sxtb16::<8>(v), self.zp);
            }
        }
    }

    /// Writes the weight pairs of output channel `o` to `dst[2 k]`.
    #[inline]
    fn weights(&self, o: usize, dst: &mut [u32]) {
        let s = &self.layer.shape;
        let (kh, kw) = s.kernel;
        let len = s.in_channels * kh * kw;
        let w = &self.layer.weights[o * len..(o + 1) * len];
        let pairs = dst.chunks_mut(4);
        if kw == 4 {
            for (row, d) in w.chunks_exact(4).zip(pairs) {
                let v = u32::from_le_bytes([row[0], row[1], row[2], row[3]]);
                d[0] = sxtb16::<0>(v);
                d[2] = sxtb16::<8>(v);
            }
        } else {
            for (row, d) in w.chunks_exact(kw).zip(pairs) {
                let v = short_word(row);
                d[0] = sxtb16::<0>(v);
                d[2] = sxtb16::<8>(v);
            }
        }
    }
}

/// Stride-2 pad-1 transposed convolution; `None` (nothing written) when the
/// band cannot hold two input rows or the weight pairs do not fit.
///
/// The input rows are centred into a band of `i16` rows in (row, channel)
/// order, each padded with a zero column on either side; the padding rows
/// above and below the input are zero rows. Output `(2Y + py, 2M + px)`
/// (parity class `(py, px)`, see `kernels/tile.rs`) takes, per input channel,
/// the columns `M + px - 1` and `M + px` of input row `Y + py - 1` with the
/// weights of kernel row `3 - py`, columns `3 - px` and `1 - px`, and the
/// same columns of input row `Y + py` with kernel row `1 - py`: the `2 C`
/// consecutive band rows from row `(Y + py - 1, 0)`, one stride apart, at one
/// column, one `i16` pair each. (A kernel row past a short kernel is left
/// out.) The band holds a window of input rows; consecutive windows share a
/// row, and each class row is computed in the window that holds both of its
/// input rows.
///
/// A second pixel past the end of a class row reads the halfword after the
/// row (the next row's first): its sums are dropped, and the band keeps one
/// halfword spare after its last row.
pub(super) fn conv_transposed(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
) -> Option<u64> {
    let s = &layer.shape;
    debug_assert_eq!(s.kind, StageKind::Up);
    let (ih, iw, oh, ow) = (s.in_height, s.in_width, s.out_height, s.out_width);
    let (channels, (kh, kw)) = (s.in_channels, s.kernel);
    let pw = iw + 2;
    let per_row = channels * pw;
    let fit = (BAND - 1) / per_row;
    if fit < 2 || 4 * channels > UP_WEIGHTS {
        return None;
    }
    let zp = layer.input_zero_point as i16;
    let out_zp = layer.output_zero_point;
    let per_channel = kh * kw;
    let plane = oh * ow;
    let mut band = [0u16; BAND];
    let mut w = [0u32; UP_WEIGHTS];
    let mut clipped = 0u32;
    // The window holds input rows a .. a + rows, from the padding row -1 to
    // the padding row ih.
    let mut a = -1isize;
    loop {
        let rows = fit.min((ih as isize - a + 1) as usize);
        for (i, block) in band.chunks_exact_mut(per_row).take(rows).enumerate() {
            let iy = a + i as isize;
            if iy < 0 || iy as usize >= ih {
                block.fill(0);
                continue;
            }
            for (c, dst) in block.chunks_exact_mut(pw).enumerate() {
                let src = &input[(c * ih + iy as usize) * iw..][..iw];
                dst[0] = 0;
                for (d, &b) in dst[1..].iter_mut().zip(src) {
                    *d = (b as i8 as i16 - zp) as u16;
                }
                dst[iw + 1] = 0;
            }
        }
        for (py, px) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            let (ny, nx) = ((oh + 1 - py) / 2, (ow + 1 - px) / 2);
            // Class rows whose input rows Y + py - 1 and Y + py are here.
            let first = (a + 1 - py as isize).max(0) as usize;
            let end = (a + rows as isize - py as isize).min(ny as isize);
            if end <= first as isize {
                continue;
            }
            let taps = [(3 - py < kh, 3 - py), (1 - py < kh, 1 - py)];
            let skip = usize::from(!taps[0].0);
            let depth = channels * taps.iter().filter(|t| t.0).count();
            let w = &mut w[..2 * depth];
            for o in (0..s.out_channels).step_by(2) {
                let ch = Channels::new(layer, o);
                for j in 0..2 {
                    let mut pairs = w.chunks_exact_mut(2);
                    if j == 1 && !ch.two {
                        pairs.for_each(|d| d[1] = 0);
                        continue;
                    }
                    let filters = &layer.weights[(o + j) * channels * per_channel..]
                        [..channels * per_channel];
                    for &(_, ky) in taps.iter().filter(|t| t.0) {
                        // Kernel columns (3 - px, 1 - px): bytes (3, 1) of
                        // the row's word, or (2, 0); zero past the kernel.
                        // (`filters` first: `zip` then stops without taking a pair.)
                        for (f, d) in filters.chunks_exact(per_channel).zip(pairs.by_ref()) {
                            let v = if kw == 4 {
                                word(f, 4 * ky)
                            } else {
                                short_word(&f[ky * kw..][..kw])
                            };
                            d[j] = if px == 0 {
                                sxtb16::<24>(v)
                            } else {
                                sxtb16::<16>(v)
                            };
                        }
                    }
                }
                for y in first..end as usize {
                    let top = ((y + py) as isize - 1 - a) as usize + skip;
                    let out_row = (o * oh + 2 * y + py) * ow + px;
                    for m in (0..nx).step_by(2) {
                        let start = top * per_row + m + px;
                        let acc = band_block(&band, start, pw, w, ch.start());
                        let at = out_row + 2 * m;
                        let second = (m + 1 < nx).then_some(at + 2);
                        clipped += ch.store(acc, (at, second), plane, out_zp, output);
                    }
                }
            }
        }
        if a + rows as isize > ih as isize {
            return Some(u64::from(clipped));
        }
        a += rows as isize - 1;
    }
}
