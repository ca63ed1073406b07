//! The panel driver of the optimised backend ([`super::fast`]): both
//! convolutions as matrix products of packed `i16` pairs, with a register
//! block of [`MR`] output channels times [`LANES`] output pixels.
//!
//! Every tap pair of the reduction is one *pair word*: two centred inputs
//! `x - zp_in` (0 where a tap falls in the padding: a centred 0 adds nothing,
//! exactly as the reference's skipped taps) against the two matching
//! weights, `x0 w0 + x1 w1`, the form of x86's `PMADDWD`, Arm's `SMLAD` and
//! what a compiler makes of two widening multiplies.
//!
//! * The weights of a block of up to 64 output channels are
//!   unpacked once per layer (per parity class for a transposed
//!   convolution) into `[MR-channel group][pair word][channel]`, zeros for
//!   the taps outside the kernel and for the channels past the last.
//! * The output pixels are taken [`LANES`] at a time (a *strip*, in
//!   row-major order across rows, so that small deep layers fill it as well
//!   as wide shallow ones); the reduction a chunk of up to 128 pair
//!   words at a time, gathered into `[pair word][lane]`. The spare lanes of
//!   a short strip keep stale pair words: their sums are never stored.
//! * [`micro`] adds one chunk to the accumulators of `MR` channels by
//!   `LANES` pixels, which it keeps in registers over the chunk.
//! * The accumulators start at the biases and are requantized with
//!   [`Requantizer`] once the reduction is done.
//!
//! # Pair words
//!
//! Down (stride-2 convolution): output `(y, x)` reads input
//! `(2y - 1 + ky, 2x - 1 + kx)`; word `2 (c kh + ky) + h` of a pixel holds
//! its taps `kx = 2h` and `2h + 1` of kernel row `ky` of input channel `c`,
//! two adjacent input columns, so the words of consecutive pixels are
//! consecutive words of the centred input row.
//!
//! Up (stride-2 transposed convolution): tap `(ky, kx)` of input `(iy, ix)`
//! lands on output `(2 iy - 1 + ky, 2 ix - 1 + kx)`. The outputs split into
//! four parity classes `(py, px)`; output `(2Y + py, 2M + px)` takes exactly
//! the kernel rows `1 - py` (input row `Y + py`) and `3 - py` (input row
//! `Y + py - 1`), and of each the kernel columns `3 - px` (input column
//! `M + px - 1`) and `1 - px` (input column `M + px`). Each class is a dense
//! 2 x 2 convolution of the input: word `2c + r` of a pixel holds row `r` of
//! those two (kernel row `1 - py` for `r = 0`), the two columns in that
//! order; the words of consecutive pixels overlap by one input.
//!
//! Every product `w * (x - zp)` is at most `128 * 255 = 32640` in magnitude
//! and the sums are exact in `i32` (see [`crate::kernels`]): the order of
//! accumulation cannot change a bit.
//!
//! # Memory
//!
//! No heap and no caller scratch: the weights ([`WEIGHTS`] pair words), a
//! chunk of pair words (8 KiB) and the accumulators (4 KiB) live on the
//! stack, about 77 KiB on 64-bit targets (hosts, where a larger block of
//! channels saves gathering the same inputs again) and 29 KiB on 32-bit
//! ones (microcontrollers; the micro CAT's inference peaks at about 31 KiB
//! of stack on a Cortex-M7). A layer with more than [`MAX_DEPTH`] pair words
//! per pixel does not fit the weights of one channel group (on 32-bit
//! targets: over 128 input channels with a 4-row kernel, over 512 for a
//! transposed convolution; four times that on 64-bit ones); [`conv`] and
//! [`conv_transposed`] then return `None`.

use super::ConvLayer;
use crate::config::{StageKind, StageShape};
use crate::fixed::Requantizer;

/// Output pixels of a strip: the lanes of [`micro`].
pub const LANES: usize = 16;
/// Output channels [`micro`] computes together.
pub const MR: usize = 4;
/// Most pair words of the reduction gathered at a time.
const CHUNK: usize = 128;
/// Pair words of unpacked weights: 64 KiB on 64-bit targets (every output
/// channel of the micro CAT's deepest layers in one block).
#[cfg(target_pointer_width = "64")]
pub const WEIGHTS: usize = 16384;
/// Pair words of unpacked weights: 16 KiB on 32-bit targets.
#[cfg(not(target_pointer_width = "64"))]
pub const WEIGHTS: usize = 4096;
/// Most output channels whose weights are unpacked at once.
const MAX_BLOCK: usize = 64;
/// Most pair words per input channel (a 4-row kernel).
const MAX_WORDS: usize = 8;
/// Entries of a widened kernel: its taps (at most 16) and zeros after them.
const KERNEL_TABLE: usize = 32;
/// Most pair words per output pixel: one channel group's weights fill
/// [`WEIGHTS`].
pub const MAX_DEPTH: usize = WEIGHTS / MR;

/// One pair word of every lane of a strip: `[lane][2]` as `i16`.
pub type Strip = [[i16; 2]; LANES];
/// One pair word of every channel of a group.
pub type Group = [[i16; 2]; MR];
/// The accumulators of [`micro`]: `[channel][lane]`.
pub type Acc = [[i32; LANES]; MR];

/// The register block: `acc[j][i] += x[k][i][0] w[k][j][0] + x[k][i][1] w[k][j][1]`
/// summed over the pair words `k` (`x` and `w` of the same length), for the
/// first `channels` (1 to [`MR`]) channels `j` of the group; the others
/// (channels past the layer's last, with zero weights) may be skipped or
/// computed, whichever is quicker.
///
/// ```
/// use cat_int8::kernels::panel::{micro, Acc, Group, Strip, LANES, MR};
/// let mut x: Strip = [[0; 2]; LANES];
/// x[3] = [2, -5];
/// let mut w: Group = [[0; 2]; MR];
/// w[1] = [7, 1];
/// let mut acc: Acc = [[0; LANES]; MR];
/// acc[1][3] = 100;
/// micro(&[x], &[w], &mut acc, MR);
/// assert_eq!(acc[1][3], 100 + 14 - 5);
/// assert_eq!(acc[0][3], 0);
/// ```
#[inline(always)]
pub fn micro(x: &[Strip], w: &[Group], acc: &mut Acc, channels: usize) {
    let mut a = *acc;
    for (xs, ws) in x.iter().zip(w) {
        for (aj, &pair) in a.iter_mut().zip(ws).take(channels) {
            // The weight pair repeated across the strip, so that both
            // operands are the same interleaved shape (the form compilers
            // turn into `PMADDWD`).
            let wv = [pair; LANES];
            for ((v, &[x0, x1]), &[w0, w1]) in aj.iter_mut().zip(xs).zip(&wv) {
                // |x0 w0 + x1 w1| <= 2 * 32640: exact; the sum cannot
                // overflow for a valid layer, and `wrapping_add` keeps the
                // stale spare lanes of a short strip well defined anyway.
                *v = v.wrapping_add(x0 as i32 * w0 as i32 + x1 as i32 * w1 as i32);
            }
        }
    }
    *acc = a;
}

/// A register block: what [`micro`] computes, by whatever instructions.
pub trait Micro: Fn(&[Strip], &[Group], &mut Acc, usize) + Copy {}

impl<F: Fn(&[Strip], &[Group], &mut Acc, usize) + Copy> Micro for F {}

/// The centred values of `src[start..start + len]` (`start` may be
/// negative; 0 outside `src`) in `row[..len]`, returned.
#[inline(always)]
fn centred_row<'r, const N: usize>(
    row: &'r mut [i16; N],
    len: usize,
    src: &[u8],
    start: isize,
    zp: i16,
) -> &'r [i16] {
    if start >= 0 && start as usize + len <= src.len() {
        centre_slice(&mut row[..len], &src[start as usize..][..len], zp);
    } else {
        // Edges (or a row of padding: `src` empty): a fixed-size clear, no
        // call.
        *row = [0; N];
        let lo = ((-start).max(0) as usize).min(len);
        let hi = ((src.len() as isize - start).max(0) as usize).clamp(lo, len);
        if lo < hi {
            let from = (start + lo as isize) as usize;
            centre_slice(&mut row[lo..hi], &src[from..from + hi - lo], zp);
        }
    }
    &row[..len]
}

/// `dst[i] = src[i] as i8 - zp` (slices of one length).
#[inline(always)]
fn centre_slice(dst: &mut [i16], src: &[u8], zp: i16) {
    for (d, &b) in dst.iter_mut().zip(src) {
        *d = centred(b, zp);
    }
}

/// The centred input `x - zp` of byte `b`.
#[inline(always)]
fn centred(b: u8, zp: i16) -> i16 {
    b as i8 as i16 - zp
}

/// The pair words of a down row: `near` (taps 0 and 1) and `far` (taps 2
/// and 3) of `near.len() / 2` pixels, from the centred
/// `src[start..start + near.len() + 2]` (0 outside `src`; `row` is scratch
/// for the edges). A whole strip's words are fixed-size arrays, which the
/// compiler vectorises without a remainder loop.
#[inline(always)]
fn adjacent_words(
    near: &mut [i16],
    far: &mut [i16],
    src: &[u8],
    start: isize,
    zp: i16,
    row: &mut [i16; 2 * LANES + 2],
) {
    let len = near.len();
    let inside = start >= 0 && start as usize + len + 2 <= src.len();
    if let (Ok(near), Ok(far)) = (
        <&mut [i16; 2 * LANES]>::try_from(&mut *near),
        <&mut [i16; 2 * LANES]>::try_from(&mut *far),
    ) {
        if inside {
            let src: &[u8; 2 * LANES + 2] = src[start as usize..][..len + 2]
                .try_into()
                .expect("a strip's bytes");
            for t in 0..2 * LANES {
                near[t] = centred(src[t], zp);
                far[t] = centred(src[t + 2], zp);
            }
        } else {
            centred_row(row, len + 2, src, start, zp);
            near.copy_from_slice(&row[..2 * LANES]);
            far.copy_from_slice(&row[2..]);
        }
        return;
    }
    let row = centred_row(row, len + 2, src, start, zp);
    near.copy_from_slice(&row[..len]);
    far.copy_from_slice(&row[2..]);
}

/// The pair words of an up row: `words[t]` holds the centred
/// `src[start + t]` and `src[start + t + 1]` (0 outside `src`; `row` is
/// scratch for the edges). A whole strip's words are fixed-size arrays.
#[inline(always)]
fn overlapping_words(
    words: &mut [[i16; 2]],
    src: &[u8],
    start: isize,
    zp: i16,
    row: &mut [i16; LANES + 1],
) {
    let len = words.len();
    let inside = start >= 0 && (start as usize + len) < src.len();
    if let Ok(words) = <&mut [[i16; 2]; LANES]>::try_from(&mut *words) {
        if inside {
            let src: &[u8; LANES + 1] = src[start as usize..][..len + 1]
                .try_into()
                .expect("a strip's bytes");
            for t in 0..LANES {
                words[t] = [centred(src[t], zp), centred(src[t + 1], zp)];
            }
        } else {
            centred_row(row, len + 1, src, start, zp);
            for t in 0..LANES {
                words[t] = [row[t], row[t + 1]];
            }
        }
        return;
    }
    let row = centred_row(row, len + 1, src, start, zp);
    for ((w, &a), &b) in words.iter_mut().zip(row).zip(&row[1..]) {
        *w = [a, b];
    }
}

/// The runs of a strip over a `width`-wide grid: `(row, first column, first
/// lane, length)` for pixels `p0..p0 + n` in row-major order.
#[inline(always)]
pub(crate) fn segments(
    p0: usize,
    n: usize,
    width: usize,
) -> impl Iterator<Item = (usize, usize, usize, usize)> {
    // One division: the runs after the first start their rows.
    segments_from((p0 / width, p0 % width), n, width)
}

/// [`segments`] of the strip that starts at row `y`, column `x`.
#[inline(always)]
pub(crate) fn segments_from(
    (mut y, mut x): (usize, usize),
    n: usize,
    width: usize,
) -> impl Iterator<Item = (usize, usize, usize, usize)> {
    let mut i = 0;
    core::iter::from_fn(move || {
        if i >= n {
            return None;
        }
        let len = (width - x).min(n - i);
        let seg = (y, x, i, len);
        i += len;
        (y, x) = (y + 1, 0);
        Some(seg)
    })
}

/// A block of output channels: their unpacked weights (or those of a
/// layout made once, [`lay_out`]), biases and requantizations, and the
/// accumulators of one strip.
pub(crate) struct Block<'w> {
    first: usize,
    count: usize,
    depth: usize,
    /// `[group][pair word]`: group `g`'s words from `g * depth` (made the
    /// first time they are unpacked: a block whose weights all come from a
    /// layout never clears them).
    weights: Option<[Group; WEIGHTS / MR]>,
    /// The layer's laid-out weights, all of them, and those not yet taken.
    layout: Option<&'w [Group]>,
    rest: Option<&'w [Group]>,
    /// The block's weights in the layout, where it has them.
    laid: Option<&'w [Group]>,
    bias: [i32; MAX_BLOCK],
    requant: [Requantizer; MAX_BLOCK],
    acc: [Acc; MAX_BLOCK / MR],
}

/// A block's weights: those of its layout `laid`, else those it unpacked.
fn weights_of<'a>(
    laid: Option<&'a [Group]>,
    own: &'a Option<[Group; WEIGHTS / MR]>,
) -> &'a [Group] {
    match (laid, own) {
        (Some(laid), _) => laid,
        (None, Some(own)) => own,
        (None, None) => &[],
    }
}

/// The parity classes `(py, px)` of a transposed convolution's outputs, in
/// the order the drivers run them.
pub(crate) const CLASSES: [(usize, usize); 4] = [(0, 0), (0, 1), (1, 0), (1, 1)];

/// Pair words per output pixel of a layer: two a kernel row of each input
/// channel for a convolution, two an input channel for each parity class
/// of a transposed convolution.
pub(crate) fn pair_words(shape: &StageShape) -> usize {
    match shape.kind {
        StageKind::Down => 2 * shape.kernel.0 * shape.in_channels,
        StageKind::Up => 2 * shape.in_channels,
    }
}

/// Pair-word groups of `shape`'s weights laid out as the drivers take them
/// ([`lay_out`]); `None` for a layer they leave to the reference.
pub fn layout_groups(shape: &StageShape) -> Option<usize> {
    let depth = pair_words(shape);
    let size = Block::size(shape, depth)?;
    let out = shape.out_channels;
    let groups: usize = (0..out)
        .step_by(size)
        .map(|first| size.min(out - first).div_ceil(MR))
        .sum();
    let classes = match shape.kind {
        StageKind::Down => 1,
        StageKind::Up => CLASSES.len(),
    };
    Some(groups * depth * classes)
}

/// Lays out `layer`'s weights once, as the drivers unpack them for each
/// block of channels (and each parity class): [`layout_groups`] groups,
/// given to [`conv`] or [`conv_transposed`] of the same layer for it to
/// unpack nothing. Writes nothing unless `dst` has exactly that many.
pub fn lay_out(layer: &ConvLayer<'_>, dst: &mut [Group]) {
    let sh = &layer.shape;
    let depth = pair_words(sh);
    let (Some(size), Some(n)) = (Block::size(sh, depth), layout_groups(sh)) else {
        return;
    };
    if dst.len() != n {
        return;
    }
    let mut block = Block::new(depth, None);
    let mut rest = dst;
    for first in (0..sh.out_channels).step_by(size) {
        let count = size.min(sh.out_channels - first);
        let n = count.div_ceil(MR) * depth;
        let mut put = |block: &Block<'_>| {
            let (d, tail) = core::mem::take(&mut rest).split_at_mut(n);
            d.copy_from_slice(&block.weights()[..n]);
            rest = tail;
        };
        match sh.kind {
            StageKind::Down => {
                block.load(layer, first, count, down_taps);
                put(&block);
            }
            StageKind::Up => {
                for (py, px) in CLASSES {
                    block.load(layer, first, count, |r| up_taps(py, px, r));
                    put(&block);
                }
            }
        }
    }
}

/// The two `(ky, kx)` taps of pair word `k` of an input channel of a
/// convolution: kernel row `k / 2`, columns `2 (k % 2)` and the next.
#[inline(always)]
pub(crate) fn down_taps(k: usize) -> [(usize, usize); 2] {
    let (ky, h) = (k / 2, k % 2);
    [(ky, 2 * h), (ky, 2 * h + 1)]
}

/// The kernel rows of a transposed convolution's parity class `(py, px)`
/// with the input row offset each reads (see the module documentation):
/// word `r` of a channel reads input row `Y + rows[r].1`.
#[inline(always)]
pub(crate) fn up_rows(py: usize) -> [(usize, isize); 2] {
    [(1 - py, py as isize), (3 - py, py as isize - 1)]
}

/// The two `(ky, kx)` taps of pair word `r` of an input channel in parity
/// class `(py, px)`: kernel row `up_rows(py)[r].0`, columns `3 - px` (input
/// column `M + px - 1`) and `1 - px` (`M + px`).
#[inline(always)]
pub(crate) fn up_taps(py: usize, px: usize, r: usize) -> [(usize, usize); 2] {
    let ky = up_rows(py)[r].0;
    [(ky, 3 - px), (ky, 1 - px)]
}

impl<'w> Block<'w> {
    /// Channels per block of a layer with `depth` pair words per pixel,
    /// `None` when not even one group's weights fit, or for a kernel past
    /// 4 x 4 or a layer without input channels (outside the contract of
    /// [`crate::kernels`]: left to the reference).
    pub(crate) fn size(shape: &StageShape, depth: usize) -> Option<usize> {
        let groups = (WEIGHTS / MR / depth.max(1)).min(MAX_BLOCK / MR);
        let (kh, kw) = shape.kernel;
        (groups > 0 && depth > 0 && kh <= 4 && kw <= 4)
            .then(|| (groups * MR).min(shape.out_channels.next_multiple_of(MR)))
    }

    /// A block of `depth` pair words per pixel, its weights taken from
    /// `layout` (the layer's [`lay_out`]) where given.
    pub(crate) fn new(depth: usize, layout: Option<&'w [Group]>) -> Self {
        Block {
            first: 0,
            count: 0,
            depth,
            weights: None,
            layout,
            rest: layout,
            laid: None,
            bias: [0; MAX_BLOCK],
            requant: [Requantizer::new(0, 0); MAX_BLOCK],
            acc: [[[0; LANES]; MR]; MAX_BLOCK / MR],
        }
    }

    /// Channels `first .. first + count` of `layer`, their weights' pair
    /// words by `taps(t)`: the two `(ky, kx)` taps of word `t` of an input
    /// channel (of the `depth / in_channels` words it has; a tap past the
    /// kernel gets weight 0).
    #[inline(always)]
    pub(crate) fn load(
        &mut self,
        layer: &ConvLayer<'_>,
        first: usize,
        count: usize,
        taps: impl Fn(usize) -> [(usize, usize); 2],
    ) {
        let (kh, kw) = layer.shape.kernel;
        let per_channel = kh * kw;
        let words = self.depth / layer.shape.in_channels;
        // Each word's two offsets in a channel's kernel (`per_channel`, past
        // its end, for a tap past the kernel: weight 0).
        let mut offsets = [[0usize; 2]; MAX_WORDS];
        for (t, o) in offsets.iter_mut().enumerate().take(words) {
            *o = taps(t).map(|(ky, kx)| {
                if ky < kh && kx < kw {
                    ky * kw + kx
                } else {
                    per_channel
                }
            });
        }
        let offsets = &offsets[..words];
        self.first = first;
        self.count = count;
        for j in 0..count {
            self.bias[j] = layer.bias(first + j);
            let (m, s) = layer.requant(first + j);
            self.requant[j] = Requantizer::new(m, s);
        }
        let n = count.div_ceil(MR) * self.depth;
        self.laid = None;
        if let Some((laid, rest)) = self.rest.and_then(|r| r.split_at_checked(n)) {
            (self.laid, self.rest) = (Some(laid), Some(rest));
            return;
        }
        let filter = layer.shape.in_channels * per_channel;
        let weights = self.weights.get_or_insert([[[0; 2]; MR]; WEIGHTS / MR]);
        for (g, dst) in weights[..count.div_ceil(MR) * self.depth]
            .chunks_exact_mut(self.depth)
            .enumerate()
        {
            // The group's filters (`None` past the last channel).
            let filters: [Option<&[u8]>; MR] = core::array::from_fn(|lane| {
                let o = first + g * MR + lane;
                (o < first + count).then(|| &layer.weights[o * filter..][..filter])
            });
            for (c, dst) in dst.chunks_exact_mut(words).enumerate() {
                // The group's kernels of input channel `c`, widened, each
                // followed by zeros (the taps past the kernel); a fixed-size
                // table indexed by a masked offset: no bounds test.
                let mut kernels = [[0i16; KERNEL_TABLE]; MR];
                for (k, f) in kernels.iter_mut().zip(&filters) {
                    if let Some(f) = f {
                        let f = &f[c * per_channel..][..per_channel];
                        for (v, &b) in k.iter_mut().zip(f) {
                            *v = b as i8 as i16;
                        }
                    }
                }
                for (word, &[a, b]) in dst.iter_mut().zip(offsets) {
                    let (a, b) = (a & (KERNEL_TABLE - 1), b & (KERNEL_TABLE - 1));
                    *word = core::array::from_fn(|lane| [kernels[lane][a], kernels[lane][b]]);
                }
            }
        }
    }

    /// Accumulators at the biases (every row of a block of one channel at
    /// its bias: the direct driver's wide strips use them all).
    #[inline(always)]
    pub(crate) fn start(&mut self) {
        for (g, acc) in self
            .acc
            .iter_mut()
            .enumerate()
            .take(self.count.div_ceil(MR))
        {
            for (j, a) in acc.iter_mut().enumerate() {
                let c = if self.count == 1 { 0 } else { g * MR + j };
                a.fill(self.bias.get(c).copied().unwrap_or(0));
            }
        }
    }

    /// The block's weights, `[group][pair word]` (from its layout or
    /// unpacked).
    fn weights(&self) -> &[Group] {
        weights_of(self.laid, &self.weights)
    }

    /// Takes the layout's weights from its start again (for the next band
    /// of a driver that runs the blocks once per band).
    pub(crate) fn rewind(&mut self) {
        self.rest = self.layout;
    }

    /// Each group of the block: its accumulators, its weights (every pair
    /// word) and how many of its channels are the layer's.
    #[inline(always)]
    pub(crate) fn groups(&mut self) -> impl Iterator<Item = (&mut Acc, &[Group], usize)> {
        let (count, depth) = (self.count, self.depth);
        let weights = weights_of(self.laid, &self.weights);
        self.acc
            .iter_mut()
            .zip(weights.chunks_exact(depth))
            .take(count.div_ceil(MR))
            .enumerate()
            .map(move |(g, (acc, w))| (acc, w, (count - g * MR).min(MR)))
    }

    /// Adds the chunk `x` of pair words `k0 .. k0 + x.len()` by `micro`.
    #[inline(always)]
    fn add(&mut self, k0: usize, x: &[Strip], micro: impl Micro) {
        for (acc, w, channels) in self.groups() {
            micro(x, &w[k0..][..x.len()], acc, channels);
        }
    }

    /// The block's first channel and its channel count.
    #[inline(always)]
    pub(crate) fn channels(&self) -> (usize, usize) {
        (self.first, self.count)
    }

    /// The requantization of channel `j` of the block.
    #[inline(always)]
    pub(crate) fn requant(&self, j: usize) -> &Requantizer {
        &self.requant[j]
    }

    /// The accumulators of channel `j` of the block.
    #[inline(always)]
    pub(crate) fn lanes(&self, j: usize) -> &[i32; LANES] {
        &self.acc[j / MR][j % MR]
    }

    /// Requantizes the accumulators of lanes `lane .. lane + out.len()` of
    /// channel `j` into `out` (with `step` bytes between outputs); returns
    /// the clipped count.
    #[inline(always)]
    fn store(&self, j: usize, lane: usize, zp: i32, out: &mut [u8], step: usize) -> u32 {
        let r = self.requant[j];
        let acc = &self.acc[j / MR][j % MR][lane..];
        let mut clipped = 0;
        for (o, &a) in out.iter_mut().step_by(step).zip(acc) {
            let (b, clip) = output_byte(&r, a, zp);
            clipped += u32::from(clip);
            *o = b;
        }
        clipped
    }
}

/// The output byte of accumulator `a`, `saturate_i8(r.apply(a) + zp)`, and
/// whether it was clipped.
#[inline(always)]
pub(crate) fn output_byte(r: &Requantizer, a: i32, zp: i32) -> (u8, bool) {
    // Saturating the sum changes no comparison with [-128, 127].
    let v = r.apply(a).saturating_add(zp);
    let q = v.clamp(-128, 127);
    (q as i8 as u8, q != v)
}

/// Stride-2 pad-1 convolution (contract of [`crate::kernels`]) with the
/// register block `micro`; `None` (nothing written) when a pixel has more
/// than [`MAX_DEPTH`] pair words.
#[inline(always)]
pub fn conv(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    micro: impl Micro,
    layout: Option<&[Group]>,
) -> Option<u64> {
    let sh = &layer.shape;
    let (kh, _) = sh.kernel;
    let (ih, iw, oh, ow) = (sh.in_height, sh.in_width, sh.out_height, sh.out_width);
    let pixels = oh * ow;
    let depth = pair_words(sh);
    let size = Block::size(sh, depth)?;
    let zp = layer.input_zero_point as i16;
    let zp_out = layer.output_zero_point;
    // Whole channels per chunk.
    let per_chunk = (CHUNK / (2 * kh)).max(1);
    let mut block = Block::new(depth, layout);
    let mut x = [[[0i16; 2]; LANES]; CHUNK];
    let mut row = [0i16; 2 * LANES + 2];
    let mut clipped = 0u32;
    for first in (0..sh.out_channels).step_by(size) {
        let count = size.min(sh.out_channels - first);
        block.load(layer, first, count, down_taps);
        for p0 in (0..pixels).step_by(LANES) {
            let n = LANES.min(pixels - p0);
            block.start();
            for c0 in (0..sh.in_channels).step_by(per_chunk) {
                let channels = per_chunk.min(sh.in_channels - c0);
                let chunk = &mut x[..2 * kh * channels];
                for (y, x0, i, len) in segments(p0, n, ow) {
                    for (c, words) in chunk.chunks_exact_mut(2 * kh).enumerate() {
                        let plane = &input[(c0 + c) * ih * iw..][..ih * iw];
                        for (ky, pair) in words.chunks_exact_mut(2).enumerate() {
                            let iy = (2 * y + ky) as isize - 1;
                            let [near, far] = pair else { unreachable!() };
                            let (near, far) = (
                                near[i..i + len].as_flattened_mut(),
                                far[i..i + len].as_flattened_mut(),
                            );
                            // Input columns 2x - 1 .. 2(x + len) + 1 (none
                            // in a padding row).
                            let src = if iy < 0 || iy as usize >= ih {
                                &[]
                            } else {
                                &plane[iy as usize * iw..][..iw]
                            };
                            adjacent_words(near, far, src, 2 * x0 as isize - 1, zp, &mut row);
                        }
                    }
                }
                block.add(2 * kh * c0, chunk, micro);
            }
            for j in 0..count {
                let out = &mut output[(first + j) * pixels + p0..][..n];
                clipped += block.store(j, 0, zp_out, out, 1);
            }
        }
    }
    Some(u64::from(clipped))
}

/// Stride-2 pad-1 transposed convolution (contract of [`crate::kernels`]),
/// one parity class at a time, with the register block `micro`; `None`
/// (nothing written) when a pixel has more than [`MAX_DEPTH`] pair words.
#[inline(always)]
pub fn conv_transposed(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    micro: impl Micro,
    layout: Option<&[Group]>,
) -> Option<u64> {
    let sh = &layer.shape;
    let (ih, iw, oh, ow) = (sh.in_height, sh.in_width, sh.out_height, sh.out_width);
    let depth = pair_words(sh);
    let size = Block::size(sh, depth)?;
    let zp = layer.input_zero_point as i16;
    let zp_out = layer.output_zero_point;
    let per_chunk = CHUNK / 2;
    let mut block = Block::new(depth, layout);
    let mut x = [[[0i16; 2]; LANES]; CHUNK];
    let mut row = [0i16; LANES + 1];
    let mut clipped = 0u32;
    for first in (0..sh.out_channels).step_by(size) {
        let count = size.min(sh.out_channels - first);
        for (py, px) in CLASSES {
            // Word r: kernel row 1 - py (input row Y + py) or 3 - py (Y + py
            // - 1); kernel columns 3 - px (input column M + px - 1), 1 - px.
            let rows = up_rows(py);
            block.load(layer, first, count, |r| up_taps(py, px, r));
            // Class grid: outputs (2Y + py, 2M + px) inside the output.
            let (ny, nx) = ((oh + 1 - py) / 2, (ow + 1 - px) / 2);
            let pixels = ny * nx;
            for p0 in (0..pixels).step_by(LANES) {
                let n = LANES.min(pixels - p0);
                block.start();
                for c0 in (0..sh.in_channels).step_by(per_chunk) {
                    let channels = per_chunk.min(sh.in_channels - c0);
                    let chunk = &mut x[..2 * channels];
                    for (y, x0, i, len) in segments(p0, n, nx) {
                        for (c, pair) in chunk.chunks_exact_mut(2).enumerate() {
                            let plane = &input[(c0 + c) * ih * iw..][..ih * iw];
                            for (words, &(_, dy)) in pair.iter_mut().zip(&rows) {
                                let words = &mut words[i..i + len];
                                // Input columns M + px - 1 .. M + px + len
                                // (none in a padding row).
                                let iy = y as isize + dy;
                                let src = if iy < 0 || iy as usize >= ih {
                                    &[]
                                } else {
                                    &plane[iy as usize * iw..][..iw]
                                };
                                let start = (x0 + px) as isize - 1;
                                overlapping_words(words, src, start, zp, &mut row);
                            }
                        }
                    }
                    block.add(2 * c0, chunk, micro);
                }
                for j in 0..count {
                    let plane = &mut output[(first + j) * oh * ow..][..oh * ow];
                    for (y, x0, i, len) in segments(p0, n, nx) {
                        let out = &mut plane[(2 * y + py) * ow + 2 * x0 + px..][..2 * len - 1];
                        clipped += block.store(j, i, zp_out, out, 2);
                    }
                }
            }
        }
    }
    Some(u64::from(clipped))
}
