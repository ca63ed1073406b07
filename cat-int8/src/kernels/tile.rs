//! The tiled convolution driver shared by the optimised backends.
//!
//! Both (transposed) convolutions are computed for a block of [`BLOCK`]
//! output channels and a tile of up to [`TILE`] output pixels at a time, with
//! the accumulators in a small stack array (no scratch memory, so the same
//! code runs on a microcontroller):
//!
//! * the accumulators start at the biases;
//! * the taps are taken in *groups* of four, with one weight per tap and
//!   output channel: for each group the driver gathers, for every pixel of
//!   the tile, the four *centred* input values `x - zp_in` the taps read
//!   (0 where a tap falls outside the input: a centred 0 contributes nothing,
//!   exactly as the reference's skipped padding taps), into four contiguous
//!   `i16` arrays;
//! * an [`Inner`] implementation adds `sum over k of w[j][k] * taps[k][i]` to
//!   every accumulator, over contiguous memory with no bounds tests;
//! * the accumulators are requantized and stored.
//!
//! A tile runs over the output pixels in row-major order across rows, so
//! that small deep layers fill it as well as wide shallow ones.
//!
//! Every product `w * (x - zp)` is at most `128 * 255 = 32640` in magnitude,
//! so it is exact in an `i16`, and the sums are exact in `i32` (see
//! [`crate::kernels`]): the order of accumulation cannot change a bit.
//!
//! # Tap groups
//!
//! Down (stride-2 convolution): output `(y, x)` reads input
//! `(2y - 1 + ky, 2x - 1 + kx)`; a group is one kernel row `ky` with its
//! taps `kx = 0..4` (weights past the kernel width are zero).
//!
//! Up (stride-2 transposed convolution): tap `(ky, kx)` of input `(iy, ix)`
//! lands on output `(2 iy - 1 + ky, 2 ix - 1 + kx)`. The outputs split into
//! four parity classes `(py, px)`; output `(2Y + py, 2M + px)` takes exactly
//! the rows `ky = 1 - py` (input row `Y + py`) and `ky = 3 - py` (input row
//! `Y + py - 1`), and likewise for columns. Each class is a dense 2 x 2
//! convolution of the input; its group holds, per input channel, the taps
//! `(ky_r, kx_s)`, `r, s` in `{0, 1}`, as tap `k = 2 r + s` (weights past the
//! kernel are zero).

use super::generic::store;
use super::ConvLayer;

/// Output channels computed together.
pub(crate) const BLOCK: usize = 16;
/// Output pixels per tile.
pub(crate) const TILE: usize = 64;

/// Accumulators of a tile: `[channel][pixel]`.
pub(crate) type Acc = [[i32; TILE]; BLOCK];
/// The centred inputs of a tap group: `[tap][pixel]`.
pub(crate) type Taps = [[i16; TILE]; 4];
/// The weights of a tap group, `[channel][tap]`, as `i16`.
pub(crate) type BlockWeights = [[i16; 4]; BLOCK];

/// The multiply-accumulate step of a backend.
pub(crate) trait Inner {
    /// `acc[j][i] += sum over k < 4 of w[j][k] * taps[k][i]` for `j < count`
    /// and `i < n`.
    fn group(&self, acc: &mut Acc, taps: &Taps, w: &BlockWeights, count: usize, n: usize);
}

/// Fills `dst` with the centred values of `src[start..start + dst.len()]`
/// (`start` may be negative), 0 outside `src`.
#[inline]
fn fill_centred(dst: &mut [i16], src: &[u8], start: isize, zp: i16) {
    let len = dst.len();
    let lo = ((-start).max(0) as usize).min(len);
    let hi = ((src.len() as isize - start).max(0) as usize).clamp(lo, len);
    dst[..lo].fill(0);
    dst[hi..].fill(0);
    if lo < hi {
        let from = (start + lo as isize) as usize;
        for (d, &b) in dst[lo..hi].iter_mut().zip(&src[from..from + hi - lo]) {
            *d = b as i8 as i16 - zp;
        }
    }
}

/// The runs of a tile over a `width`-wide grid: `(row, first column, first
/// tile index, length)` for pixels `p0..p0 + n` in row-major order.
#[inline]
fn segments(
    p0: usize,
    n: usize,
    width: usize,
) -> impl Iterator<Item = (usize, usize, usize, usize)> {
    let mut i = 0;
    core::iter::from_fn(move || {
        if i >= n {
            return None;
        }
        let p = p0 + i;
        let (y, x) = (p / width, p % width);
        let len = (width - x).min(n - i);
        let seg = (y, x, i, len);
        i += len;
        Some(seg)
    })
}

/// Per-block constants: biases and requantization parameters.
struct Block {
    first: usize,
    count: usize,
    bias: [i32; BLOCK],
    requant: [(i32, i32); BLOCK],
}

impl Block {
    fn new(layer: &ConvLayer<'_>, first: usize) -> Self {
        let count = BLOCK.min(layer.shape.out_channels - first);
        let mut bias = [0; BLOCK];
        let mut requant = [(0, 0); BLOCK];
        for j in 0..count {
            bias[j] = layer.bias(first + j);
            requant[j] = layer.requant(first + j);
        }
        Block {
            first,
            count,
            bias,
            requant,
        }
    }

    /// Accumulators at the biases.
    fn start(&self) -> Acc {
        let mut acc = [[0; TILE]; BLOCK];
        for (a, &b) in acc.iter_mut().zip(&self.bias) {
            a.fill(b);
        }
        acc
    }

    /// Weights `(ky, kx)` of input channel `c` for `taps[k] = (ky, kx)`, 0
    /// for taps outside the kernel.
    #[inline]
    fn weights(&self, layer: &ConvLayer<'_>, c: usize, taps: [(usize, usize); 4]) -> BlockWeights {
        let (kh, kw) = layer.shape.kernel;
        let per_out = layer.shape.in_channels * kh * kw;
        let mut w = [[0i16; 4]; BLOCK];
        for (j, wj) in w.iter_mut().enumerate().take(self.count) {
            let base = (self.first + j) * per_out + c * kh * kw;
            for (v, &(ky, kx)) in wj.iter_mut().zip(&taps) {
                if ky < kh && kx < kw {
                    *v = layer.weights[base + ky * kw + kx] as i8 as i16;
                }
            }
        }
        w
    }
}

/// Stride-2 pad-1 convolution through `inner` (contract of [`crate::kernels`]).
pub(crate) fn conv<I: Inner>(
    inner: &I,
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
) -> u64 {
    let sh = &layer.shape;
    let (kh, _) = sh.kernel;
    let (ih, iw, oh, ow) = (sh.in_height, sh.in_width, sh.out_height, sh.out_width);
    let pixels = oh * ow;
    let zp = layer.input_zero_point as i16;
    let zp_out = layer.output_zero_point;
    let mut saturated = 0;
    let mut taps: Taps = [[0; TILE]; 4];
    let mut row = [0i16; 2 * TILE + 2];
    let (mut even, mut odd) = ([0i16; TILE + 1], [0i16; TILE + 1]);
    for first in (0..sh.out_channels).step_by(BLOCK) {
        let block = Block::new(layer, first);
        for p0 in (0..pixels).step_by(TILE) {
            let n = TILE.min(pixels - p0);
            let mut acc = block.start();
            for c in 0..sh.in_channels {
                let plane = &input[c * ih * iw..(c + 1) * ih * iw];
                for ky in 0..kh {
                    let mut any = false;
                    for (y, x, i, len) in segments(p0, n, ow) {
                        let iy = (2 * y + ky) as isize - 1;
                        if iy < 0 || iy as usize >= ih {
                            for t in taps.iter_mut() {
                                t[i..i + len].fill(0);
                            }
                            continue;
                        }
                        any = true;
                        let src = &plane[iy as usize * iw..(iy as usize + 1) * iw];
                        // Input columns 2x - 1 .. 2(x + len), split by parity:
                        // tap kx of pixel t is row[2t + kx].
                        fill_centred(&mut row[..2 * len + 2], src, 2 * x as isize - 1, zp);
                        for ((e, o), pair) in even
                            .iter_mut()
                            .zip(odd.iter_mut())
                            .zip(row.chunks_exact(2))
                            .take(len + 1)
                        {
                            *e = pair[0];
                            *o = pair[1];
                        }
                        let [t0, t1, t2, t3] = &mut taps;
                        t0[i..i + len].copy_from_slice(&even[..len]);
                        t1[i..i + len].copy_from_slice(&odd[..len]);
                        t2[i..i + len].copy_from_slice(&even[1..len + 1]);
                        t3[i..i + len].copy_from_slice(&odd[1..len + 1]);
                    }
                    if any {
                        let w = block.weights(layer, c, [(ky, 0), (ky, 1), (ky, 2), (ky, 3)]);
                        inner.group(&mut acc, &taps, &w, block.count, n);
                    }
                }
            }
            for (j, a) in acc.iter().enumerate().take(block.count) {
                let (m, s) = block.requant[j];
                let start = (block.first + j) * pixels + p0;
                for (out, &v) in output[start..start + n].iter_mut().zip(a) {
                    *out = store(v, m, s, zp_out, &mut saturated);
                }
            }
        }
    }
    saturated
}

/// Stride-2 pad-1 transposed convolution through `inner` (contract of
/// [`crate::kernels`]), one parity class at a time.
pub(crate) fn conv_transposed<I: Inner>(
    inner: &I,
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
) -> u64 {
    let sh = &layer.shape;
    let (ih, iw, oh, ow) = (sh.in_height, sh.in_width, sh.out_height, sh.out_width);
    let zp = layer.input_zero_point as i16;
    let zp_out = layer.output_zero_point;
    let mut saturated = 0;
    let mut taps: Taps = [[0; TILE]; 4];
    let mut row = [0i16; TILE + 1];
    for first in (0..sh.out_channels).step_by(BLOCK) {
        let block = Block::new(layer, first);
        for (py, px) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
            // Class grid: outputs (2Y + py, 2M + px) inside the output.
            let (ny, nx) = ((oh + 1 - py) / 2, (ow + 1 - px) / 2);
            let pixels = ny * nx;
            // Tap rows r of the class: kernel row and input row offset; tap
            // columns s: kernel column (input column offset px - s).
            let rows = [(1 - py, py as isize), (3 - py, py as isize - 1)];
            let cols = [1 - px, 3 - px];
            let kernel_taps = [
                (rows[0].0, cols[0]),
                (rows[0].0, cols[1]),
                (rows[1].0, cols[0]),
                (rows[1].0, cols[1]),
            ];
            for p0 in (0..pixels).step_by(TILE) {
                let n = TILE.min(pixels - p0);
                let mut acc = block.start();
                for c in 0..sh.in_channels {
                    let plane = &input[c * ih * iw..(c + 1) * ih * iw];
                    for (y, x, i, len) in segments(p0, n, nx) {
                        for (r, &(_, dy)) in rows.iter().enumerate() {
                            let iy = y as isize + dy;
                            let [near, far] = &mut taps[2 * r..2 * r + 2] else {
                                unreachable!()
                            };
                            if iy < 0 || iy as usize >= ih {
                                near[i..i + len].fill(0);
                                far[i..i + len].fill(0);
                                continue;
                            }
                            // Columns x + px - 1 .. x + px + len: tap s = 0
                            // reads from the second, s = 1 from the first.
                            let src = &plane[iy as usize * iw..(iy as usize + 1) * iw];
                            fill_centred(&mut row[..len + 1], src, (x + px) as isize - 1, zp);
                            near[i..i + len].copy_from_slice(&row[1..len + 1]);
                            far[i..i + len].copy_from_slice(&row[..len]);
                        }
                    }
                    let w = block.weights(layer, c, kernel_taps);
                    inner.group(&mut acc, &taps, &w, block.count, n);
                }
                for (j, a) in acc.iter().enumerate().take(block.count) {
                    let (m, s) = block.requant[j];
                    let plane = &mut output[(block.first + j) * oh * ow..][..oh * ow];
                    for (y, x, i, len) in segments(p0, n, nx) {
                        let row = &mut plane[(2 * y + py) * ow..][..ow];
                        for (t, &v) in a[i..i + len].iter().enumerate() {
                            row[2 * (x + t) + px] = store(v, m, s, zp_out, &mut saturated);
                        }
                    }
                }
            }
        }
    }
    saturated
}
