//! The direct driver of the optimised backend: the panel driver's matrix
//! products ([`super::panel`]: the same pair words, the same unpacked
//! weights, the same requantization) with the inputs' pair words read in
//! place instead of gathered for every strip.
//!
//! A *band* of input rows is laid out once, centred and zero-padded, as
//! rows of pair words in which every word a strip reads is in place:
//!
//! * Down (stride-2 convolution): word `j` of a row holds input columns
//!   `2j - 1` and `2j`, so output `x`'s word `h` of a kernel row (taps
//!   `kx = 2h`, `2h + 1`, input columns `2x - 1 + kx`) is word `x + h`;
//! * Up (stride-2 transposed convolution): word `j` holds input columns
//!   `j - 1` and `j`, so class `(py, px)`'s word of class column `M`
//!   (input columns `M + px - 1`, `M + px`) is word `M + px`.
//!
//! The words of consecutive output pixels of one row are then consecutive
//! words of the band, and each pair word `k` of the reduction is one
//! offset from a strip's first word: the register block ([`DirectMicro`])
//! loads [`LANES`] (or 8) words at each offset. Rows of at least 16
//! outputs are taken a strip at a time; rows of 8 to 15 two rows a strip
//! (8 lanes of each: the block's second 8 lanes read one row stride on);
//! narrower rows (the innermost layers) as one run of words across the
//! rows, whose words between one row's last output and the next row's
//! first are lanes like the others, their sums not stored: a transposed
//! convolution's class rows are consecutive band rows, and a convolution's
//! band holds its even padded rows, then its odd ones, so that consecutive
//! output rows read consecutive rows there too. A strip's spare lanes past
//! the band's last row read its [`WIDE`] spare words. A layer of one output
//! channel (the last) computes [`WIDE`] lanes of it a strip where its rows
//! are that wide.
//!
//! The band holds every input channel's rows: as many rows as fit in
//! [`BAND`] words (a convolution needs its kernel's rows at least, a
//! transposed one two); a layer for which not even those fit, or with more
//! than [`super::panel::MAX_DEPTH`] pair words per pixel, is left to the
//! caller (`None`, nothing written).
//!
//! # Memory
//!
//! No heap: the band lives in storage the caller passes (up to [`BAND`]
//! words of it are used; its contents on entry do not matter, since a band
//! writes every word of its rows before reading them and the spare words'
//! lanes are never stored, so storage kept from call to call is never
//! cleared); the offsets of the reduction ([`MAX_DEPTH`] `u16`s) and the
//! panel driver's block of weights and accumulators live on the stack,
//! about 80 KiB on 64-bit targets. Only the x86-64 AVX2 build runs this
//! driver (with one band storage per thread).

use super::panel::{
    down_taps, output_byte, pair_words, up_rows, up_taps, Acc, Block, Group, CLASSES, LANES,
    MAX_DEPTH, MR,
};
use super::ConvLayer;
use crate::config::StageKind;
use crate::fixed::Requantizer;

/// Pair words of the band: 128 KiB.
pub const BAND: usize = 32768;
/// Lanes of the wide register block: one output channel's accumulators,
/// all four rows of an [`Acc`] (a layer of one output channel).
pub const WIDE: usize = MR * LANES;

/// A pair word: two centred inputs.
pub type Word = [i16; 2];

/// The offsets of a strip's pair words from its first word, with their
/// largest (so that a register block checks its reads once).
#[derive(Clone, Copy, Debug)]
pub struct Offsets<'a> {
    offsets: &'a [u16],
    max: usize,
}

// Every offset is inside a band, so it fits a `u16`.
const _: () = assert!(BAND <= 1 << 16);

impl<'a> Offsets<'a> {
    /// The offsets `offsets`.
    pub fn new(offsets: &'a [u16]) -> Self {
        Offsets {
            offsets,
            max: offsets.iter().copied().max().map_or(0, usize::from),
        }
    }

    /// The offsets.
    pub fn get(&self) -> &'a [u16] {
        self.offsets
    }

    /// Whether `lanes` words from every offset are inside `words` words.
    pub fn fit(&self, words: usize, lanes: usize) -> bool {
        self.offsets.is_empty() || self.max + lanes <= words
    }
}

/// The direct register block: `acc[j][i] += q[o_k + p_i][0] w[k][j][0] +
/// q[o_k + p_i][1] w[k][j][1]` summed over the offsets `o_k` (as many as
/// `w` has words) for the first `channels` channels `j` of the group (the
/// others may be computed) and at least the first `lanes` lanes `i` (8 or
/// [`LANES`]; the others may be computed), lane `i` reading word `p_i = i`
/// for the first 8 lanes and `p_i = half + i - 8` for the next 8 (`half`
/// 8 for a run of 16 words, a row's stride for 8 lanes of each of two
/// rows). With one channel and [`WIDE`] lanes, the accumulators are that
/// channel's [`WIDE`] lanes in order (`acc` flattened; `half` unused). `q`
/// has room for `half + 8` words ([`WIDE`] when wide) from every offset
/// ([`Offsets::fit`]; a block panics where it has not).
pub trait DirectMicro:
    Fn(&[Word], Offsets<'_>, &[Group], &mut Acc, usize, usize, usize) + Copy
{
}

impl<F: Fn(&[Word], Offsets<'_>, &[Group], &mut Acc, usize, usize, usize) + Copy> DirectMicro
    for F
{
}

/// Where [`Requantize`] writes a strip's bytes.
pub enum Out<'o> {
    /// 16 consecutive bytes, lane `i` at byte `i`.
    Run(&'o mut [u8; LANES]),
    /// Lane `i` at byte `2 i` of 32, the odd bytes kept (a transposed
    /// convolution's output row, whose other column class is in them).
    Spaced(&'o mut [u8; 2 * LANES]),
}

/// The requantization of a strip: the output bytes of the accumulators
/// `acc` of one channel by `r` and the output zero point `zp`
/// (`saturate_i8(r.apply(a) + zp)`, as [`super::panel`] stores them),
/// written to `out` (the output itself where a whole strip goes to one
/// run of a row), and the clipped lanes (bit `i` for lane `i`).
pub trait Requantize: Fn(&Requantizer, i32, &[i32; LANES], Out<'_>) -> u32 + Copy {}

impl<F: Fn(&Requantizer, i32, &[i32; LANES], Out<'_>) -> u32 + Copy> Requantize for F {}

/// The portable definition of [`Requantize`].
///
/// ```
/// use cat_int8::fixed::Requantizer;
/// use cat_int8::kernels::direct::{requantize, Out};
/// let mut acc = [0i32; 16];
/// (acc[0], acc[1], acc[2]) = (1000, -1000, 1 << 20);
/// let r = Requantizer::new(1 << 30, 35);
/// // acc / 32, rounded, plus 3
/// let mut bytes = [0u8; 16];
/// let clipped = requantize(&r, 3, &acc, Out::Run(&mut bytes));
/// let bytes = bytes.map(|b| b as i8);
/// assert_eq!(bytes[..4], [34, -28, 127, 3]);
/// assert_eq!(clipped, 0b100);
/// // Every other byte.
/// let mut row = [9u8; 32];
/// requantize(&r, 3, &acc, Out::Spaced(&mut row));
/// assert_eq!(row[..5], [34, 9, (-28i8) as u8, 9, 127]);
/// ```
pub fn requantize(r: &Requantizer, zp: i32, acc: &[i32; LANES], out: Out<'_>) -> u32 {
    let (out, step) = match out {
        Out::Run(o) => (&mut o[..], 1),
        Out::Spaced(o) => (&mut o[..], 2),
    };
    let mut clipped = 0;
    for (i, (b, &a)) in out.iter_mut().step_by(step).zip(acc).enumerate() {
        let clip;
        (*b, clip) = output_byte(r, a, zp);
        clipped |= u32::from(clip) << i;
    }
    clipped
}

/// Whether a [`DirectMicro`] call of `channels` channels and `lanes` lanes
/// is the wide one ([`WIDE`] lanes of one channel), once it is checked that
/// `q` holds the words it reads from every offset (`half + 8`, [`WIDE`]
/// when wide).
///
/// # Panics
/// Where `q` does not hold them.
#[inline(always)]
pub fn checked_wide(
    q: &[Word],
    offsets: Offsets<'_>,
    channels: usize,
    lanes: usize,
    half: usize,
) -> bool {
    let wide = channels == 1 && lanes == WIDE;
    let words = if wide { WIDE } else { half + LANES / 2 };
    assert!(
        offsets.fit(q.len(), words),
        "a strip's words inside the band"
    );
    wide
}

/// The portable definition of the direct register block (every lane, every
/// channel of the group).
///
/// ```
/// use cat_int8::kernels::direct::{micro, Offsets};
/// use cat_int8::kernels::panel::{Acc, Group, LANES, MR};
/// let mut q = [[0i16; 2]; 40];
/// q[5 + 3] = [2, -5];
/// let mut w: Group = [[0; 2]; MR];
/// w[1] = [7, 1];
/// let mut acc: Acc = [[0; LANES]; MR];
/// micro(&q, Offsets::new(&[5]), &[w], &mut acc, MR, LANES, 8);
/// assert_eq!(acc[1][3], 14 - 5);
/// // Lanes 8.. from word 20 on: lane 8 reads q[5 + 20].
/// q[5 + 20] = [1, 1];
/// let mut acc: Acc = [[0; LANES]; MR];
/// micro(&q, Offsets::new(&[5]), &[w], &mut acc, MR, LANES, 20);
/// assert_eq!((acc[1][3], acc[1][8]), (9, 8));
/// ```
pub fn micro(
    q: &[Word],
    offsets: Offsets<'_>,
    w: &[Group],
    acc: &mut Acc,
    channels: usize,
    lanes: usize,
    half: usize,
) {
    let wide = checked_wide(q, offsets, channels, lanes, half);
    let (lanes, half) = if wide {
        (WIDE, WIDE / 2)
    } else {
        (LANES, half)
    };
    // Channel j's lanes from j * LANES of the flattened accumulators (one
    // channel of WIDE lanes when wide); the second half of the lanes from
    // word `half`.
    let acc = acc.as_flattened_mut();
    let rows = if wide { 1 } else { MR };
    for (&o, ws) in offsets.get().iter().zip(w) {
        let q = &q[usize::from(o)..];
        let xs = q[..lanes / 2].iter().chain(&q[half..][..lanes / 2]);
        for (j, &[w0, w1]) in ws.iter().enumerate().take(rows) {
            for (v, &[x0, x1]) in acc[j * LANES..][..lanes].iter_mut().zip(xs.clone()) {
                *v = v.wrapping_add(x0 as i32 * w0 as i32 + x1 as i32 * w1 as i32);
            }
        }
    }
}

/// The band: `[input channel][row][word]`, `rows` rows of `stride` words a
/// channel, [`WIDE`] spare words after the last (whatever the storage
/// held: the lanes that read them are not stored).
struct Band<'b> {
    words: &'b mut [Word],
    stride: usize,
    rows: usize,
}

impl<'b> Band<'b> {
    /// A band in `storage` (at most [`BAND`] words of it) of as many rows
    /// of `stride` words of `channels` channels as fit, at most `most`;
    /// `None` when fewer than `least` fit.
    fn new(
        storage: &'b mut [Word],
        channels: usize,
        stride: usize,
        least: usize,
        most: usize,
    ) -> Option<Self> {
        let row = (channels * stride).max(1);
        let words = storage.len().min(BAND);
        let rows = (words.checked_sub(WIDE)? / row).min(most);
        (rows >= least).then_some(Band {
            words: &mut storage[..words],
            stride,
            rows,
        })
    }
}

impl Band<'_> {
    /// Words per channel.
    fn plane(&self) -> usize {
        self.rows * self.stride
    }

    /// Lays out input rows `first - 1 ..` (padded row `first` onwards) of
    /// every channel of `input` (`channels` planes of `height` rows of
    /// `width` bytes), centred by `zp` and 0 outside the input: word `j` of
    /// a row holds the input columns `step j - 1` and `step j` (`step` 2:
    /// Down's words; 1: Up's). Inlined, so that the build's instructions
    /// (AVX2) copy the rows.
    #[inline(always)]
    fn fill(
        &mut self,
        input: &[u8],
        (height, width): (usize, usize),
        first: usize,
        zp: i16,
        step: usize,
    ) {
        let (stride, plane) = (self.stride, self.plane());
        for (c, dst) in self.words[..input.len() / (height * width).max(1) * plane]
            .chunks_exact_mut(plane)
            .enumerate()
        {
            let channel = &input[c * height * width..][..height * width];
            let half = self.rows / 2;
            for (i, row) in dst.chunks_exact_mut(stride).enumerate() {
                // Down's rows by parity: the even padded rows, then the odd
                // ones (a band of Down has an even number of rows).
                let r = if step == 2 {
                    i % half * 2 + i / half
                } else {
                    i
                };
                let y = (first + r).wrapping_sub(1);
                if y >= height {
                    row.fill([0; 2]);
                    continue;
                }
                let src = &channel[y * width..][..width];
                let c = |b: u8| b as i8 as i16 - zp;
                // Every word of the row written once.
                if step == 2 {
                    // The row's centred bytes in order, from column -1.
                    let flat = row.as_flattened_mut();
                    let n = width.min(flat.len() - 1);
                    flat[0] = 0;
                    for (v, &b) in flat[1..1 + n].iter_mut().zip(src) {
                        *v = c(b);
                    }
                    flat[1 + n..].fill(0);
                } else {
                    // Word j: columns j - 1 and j.
                    row[0] = [0, src.first().map_or(0, |&b| c(b))];
                    // Words 1 .. width: slices of one length, which the
                    // compiler vectorises.
                    let n = width.min(row.len()).saturating_sub(1);
                    let (a, b) = (&src[..n], &src[1..][..n]);
                    for ((w, &a), &b) in row[1..][..n].iter_mut().zip(a).zip(b) {
                        *w = [c(a), c(b)];
                    }
                    row[1 + n..].fill([0; 2]);
                    if let (Some(w), Some(&a)) = (row.get_mut(width), src.last()) {
                        w[0] = c(a);
                    }
                }
            }
        }
    }
}

/// Either convolution of `layer` (its kind's: [`StageKind::Down`] or
/// [`StageKind::Up`]; contract of [`crate::kernels`]) with the direct
/// register block `micro` and the requantization `requantize`, the weights
/// as [`super::panel::lay_out`] laid them out where `layout` is given, its
/// band in `storage`; `None` (nothing written) for a layer the driver does
/// not take (see the module documentation).
#[inline(always)]
pub fn run(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    micro: impl DirectMicro,
    requantize: impl Requantize,
    layout: Option<&[Group]>,
    storage: &mut [Word],
) -> Option<u64> {
    match layer.shape.kind {
        StageKind::Down => conv(layer, input, output, micro, requantize, layout, storage),
        StageKind::Up => conv_transposed(layer, input, output, micro, requantize, layout, storage),
    }
}

/// Stride-2 pad-1 convolution of [`run`].
#[inline(always)]
fn conv(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    micro: impl DirectMicro,
    requantize: impl Requantize,
    layout: Option<&[Group]>,
    storage: &mut [Word],
) -> Option<u64> {
    let sh = &layer.shape;
    let (kh, _) = sh.kernel;
    let (ih, iw, oh, ow) = (sh.in_height, sh.in_width, sh.out_height, sh.out_width);
    let depth = pair_words(sh);
    let size = Block::size(sh, depth)?;
    // Words 0 ..= ow of a row: output x reads words x and x + 1. The band's
    // rows by parity (`Band::fill`), so that kernel row ky of output row y0
    // + t is row t + ky / 2 of its parity's half, and consecutive output
    // rows are consecutive rows there.
    let stride = ow + 1;
    let mut band = Band::new(
        storage,
        sh.in_channels,
        stride,
        kh.max(2).next_multiple_of(2),
        ih + 3,
    )?;
    band.rows -= band.rows % 2;
    let half = band.rows / 2;
    let mut offsets = [0u16; MAX_DEPTH];
    let (plane, rs) = (band.plane(), band.stride);
    for (k, o) in offsets[..depth].iter_mut().enumerate() {
        let (c, word) = (k / (2 * kh), k % (2 * kh));
        let [(ky, kx), _] = down_taps(word);
        *o = (c * plane + (ky % 2 * half + ky / 2) * rs + kx / 2) as u16;
    }
    let offsets = Offsets::new(&offsets[..depth]);
    let zp = layer.input_zero_point as i16;
    let zp_out = layer.output_zero_point;
    let mut block = Block::new(depth, layout);
    let mut clipped = 0u32;
    let mut y0 = 0;
    while y0 < oh {
        // Output rows y0 .. y1: row t = y - y0 reads rows t .. t + (kh - 1)
        // / 2 of the halves.
        let y1 = (y0 + half - (kh - 1) / 2).min(oh);
        band.fill(input, (ih, iw), 2 * y0, zp, 2);
        block.rewind();
        for first in (0..sh.out_channels).step_by(size) {
            let count = size.min(sh.out_channels - first);
            block.load(layer, first, count, down_taps);
            let at = |t: usize, x: usize| (y0 + t) * ow + x;
            for f0 in Strips::new(y1 - y0, rs, 0, ow, count == 1) {
                multiply(&mut block, &band.words[f0.f..], offsets, f0, micro);
                let out = (&mut *output, oh * ow);
                clipped += store(&block, f0, (rs, ow, 1), at, requantize, zp_out, out);
            }
        }
        y0 = y1;
    }
    Some(u64::from(clipped))
}

/// Stride-2 pad-1 transposed convolution of [`run`], one parity class at a
/// time.
#[inline(always)]
fn conv_transposed(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    micro: impl DirectMicro,
    requantize: impl Requantize,
    layout: Option<&[Group]>,
    storage: &mut [Word],
) -> Option<u64> {
    let sh = &layer.shape;
    let (ih, iw, oh, ow) = (sh.in_height, sh.in_width, sh.out_height, sh.out_width);
    let depth = pair_words(sh);
    let size = Block::size(sh, depth)?;
    // Words 0 ..= (ow + 1) / 2: class column M reads word M + px.
    let stride = ow.div_ceil(2) + 1;
    let mut band = Band::new(storage, sh.in_channels, stride, 2, ih + 2)?;
    let (plane, rs) = (band.plane(), band.stride);
    // Word r of a channel reads input row Y + up_rows(py)[r].1, padded row
    // s + up_rows(py)[r].1 + 1 - py from a strip's row s = Y + py: s + 1
    // (r = 0) or s (r = 1), whatever the class.
    let mut offsets = [0u16; MAX_DEPTH];
    for (k, o) in offsets[..depth].iter_mut().enumerate() {
        let row = (up_rows(0)[k % 2].1 + 1) as usize;
        *o = (k / 2 * plane + row * rs) as u16;
    }
    let offsets = Offsets::new(&offsets[..depth]);
    let zp = layer.input_zero_point as i16;
    let zp_out = layer.output_zero_point;
    let mut block = Block::new(depth, layout);
    let mut clipped = 0u32;
    // Output row o (class row Y = (o - py) / 2) reads padded rows s(o) and
    // s(o) + 1, s(o) = Y + py = (o + 1) / 2.
    let s = |o: usize| o.div_ceil(2);
    let mut o0 = 0;
    while o0 < oh {
        let b0 = s(o0);
        let o1 = (o0..oh).find(|&o| s(o) + 2 > b0 + band.rows).unwrap_or(oh);
        band.fill(input, (ih, iw), b0, zp, 1);
        block.rewind();
        for first in (0..sh.out_channels).step_by(size) {
            let count = size.min(sh.out_channels - first);
            for (py, px) in CLASSES {
                block.load(layer, first, count, |r| up_taps(py, px, r));
                let nx = (ow + 1 - px) / 2;
                // The band rows of this class's rows in the band (one
                // class row a band row); class column M of band row r is
                // word r rs + M + px.
                let mut rows = (o0..o1).filter(|o| o % 2 == py).map(|o| s(o) - b0);
                let (Some(ra), Some(rb)) = (rows.clone().next(), rows.next_back()) else {
                    continue;
                };
                let at = |r: usize, m: usize| (2 * (ra + r + b0 - py) + py) * ow + 2 * m + px;
                let words = &band.words[ra * rs..];
                for f0 in Strips::new(rb + 1 - ra, rs, px, nx, count == 1) {
                    multiply(&mut block, &words[f0.f..], offsets, f0, micro);
                    let out = (&mut *output, oh * ow);
                    clipped += store(&block, f0, (rs, nx, 2), at, requantize, zp_out, out);
                }
            }
        }
        o0 = o1;
    }
    Some(u64::from(clipped))
}

/// Starts `block`'s accumulators at the biases and adds the products of
/// every group for strip `s`, whose first word is `q[0]`.
#[inline(always)]
fn multiply(
    block: &mut Block<'_>,
    q: &[Word],
    offsets: Offsets<'_>,
    s: StripAt,
    micro: impl DirectMicro,
) {
    block.start();
    for (acc, w, channels) in block.groups() {
        micro(q, offsets, w, acc, channels, s.lanes, s.half);
    }
}

/// A strip of [`Strips`]: its first word `f`, the lanes its register block
/// computes (8, [`LANES`] or [`WIDE`]) and `n` of them stored at most, the
/// row `r` and column `m` of its first lane (in the strips' grid; a strip
/// of a run across rows may start past a row's last output), and the word
/// `half` of lane 8 from lane 0's: 8, or the row stride where `pair` (lanes
/// 8.. are the next row's outputs of the same columns, `n` of each row).
#[derive(Clone, Copy, Debug)]
struct StripAt {
    f: usize,
    lanes: usize,
    n: usize,
    r: usize,
    m: usize,
    half: usize,
    pair: bool,
}

/// The strips of `rows` rows of `width` outputs whose words start at word
/// `skip` of each row (`stride` words a row): those of each row apart
/// where a row has at least 16 outputs (16 lanes a strip; [`WIDE`] from
/// [`WIDE`] outputs where `wide`), of two rows at a time where it has 8 to
/// 15 (8 lanes of each: the register block's second half reads the next
/// row; a last row alone takes 8 lanes), else one run of words across the
/// rows (the words between the rows' outputs are lanes whose sums are not
/// stored; 16 lanes a strip unless the run has at most 8 words).
struct Strips {
    rows: usize,
    stride: usize,
    skip: usize,
    width: usize,
    across: bool,
    paired: bool,
    lanes: usize,
    /// The outputs of a row a strip takes.
    cols: usize,
    /// The current row (the first of a pair), its run's first word, the
    /// next strip's and the run's end.
    r: usize,
    start: usize,
    f: usize,
    end: usize,
}

impl Strips {
    #[inline(always)]
    fn new(rows: usize, stride: usize, skip: usize, width: usize, wide: bool) -> Self {
        const HALF: usize = LANES / 2;
        let across = width < HALF;
        let paired = !across && width < LANES;
        let run = rows.saturating_sub(1) * stride + width;
        let lanes = if wide && width >= WIDE {
            WIDE
        } else if width >= LANES || (across && run > HALF) {
            LANES
        } else {
            HALF
        };
        let mut strips = Strips {
            rows,
            stride,
            skip,
            width,
            across,
            paired,
            lanes,
            cols: if paired { HALF } else { lanes },
            r: 0,
            start: 0,
            f: 0,
            end: 0,
        };
        if rows > 0 {
            strips.begin();
        }
        strips
    }

    /// Starts the run of row `r` (of all rows when across).
    #[inline(always)]
    fn begin(&mut self) {
        let last = if self.across { self.rows - 1 } else { self.r };
        self.start = self.r * self.stride + self.skip;
        self.end = last * self.stride + self.skip + self.width;
        self.f = self.start;
    }
}

impl Iterator for Strips {
    type Item = StripAt;

    #[inline(always)]
    fn next(&mut self) -> Option<StripAt> {
        if self.f >= self.end {
            self.r += if self.paired { 2 } else { 1 };
            if self.across || self.r >= self.rows {
                return None;
            }
            self.begin();
        }
        let f = self.f;
        self.f += self.cols;
        let (r, m) = if self.across {
            ((f - self.skip) / self.stride, (f - self.skip) % self.stride)
        } else {
            (self.r, f - self.start)
        };
        let pair = self.paired && r + 1 < self.rows;
        let (lanes, half) = if pair {
            (LANES, self.stride)
        } else {
            (self.lanes, LANES / 2)
        };
        Some(StripAt {
            f,
            lanes,
            n: self.cols.min(self.end - f),
            r,
            m,
            half,
            pair,
        })
    }
}

/// Requantizes and stores strip `s` of `block`'s channels (in `output`,
/// planes of `plane` bytes):
/// `(stride, width, step)` of [`Place::new`], output `(r, m)` of the grid
/// at `at(r, m)` of its plane; returns the clipped count. A [`WIDE`] strip
/// (one channel) is its accumulators' four rows of [`LANES`] lanes.
#[inline(always)]
fn store(
    block: &Block<'_>,
    s: StripAt,
    (stride, width, step): (usize, usize, usize),
    at: impl Fn(usize, usize) -> usize + Copy,
    requantize: impl Requantize,
    zp: i32,
    (output, plane): (&mut [u8], usize),
) -> u32 {
    let (first, count) = block.channels();
    let mut clipped = 0;
    for part in 0..s.lanes.div_ceil(LANES) {
        let n = s.n.saturating_sub(part * LANES).min(LANES);
        if n == 0 {
            break;
        }
        let sub = StripAt {
            f: s.f + part * LANES,
            lanes: LANES,
            n,
            m: s.m + part * LANES,
            ..s
        };
        let place = Place::new(sub, stride, width, step, at);
        for j in 0..count {
            let (r, acc) = (block.requant(j), block.lanes(j + part));
            let out = &mut output[(first + j) * plane..][..plane];
            clipped += match place {
                // A whole strip of one row: straight into the output.
                Place::Row {
                    at,
                    n: LANES,
                    step: 1,
                } => {
                    let run = <&mut [u8; LANES]>::try_from(&mut out[at..][..LANES]);
                    requantize(r, zp, acc, Out::Run(run.expect("16 bytes"))).count_ones()
                }
                Place::Row {
                    at,
                    n: LANES,
                    step: 2,
                } if at + 2 * LANES <= out.len() => {
                    let row = <&mut [u8; 2 * LANES]>::try_from(&mut out[at..][..2 * LANES]);
                    requantize(r, zp, acc, Out::Spaced(row.expect("32 bytes"))).count_ones()
                }
                _ => {
                    let mut bytes = [0u8; LANES];
                    let clip = requantize(r, zp, acc, Out::Run(&mut bytes));
                    place.put(out, &bytes, clip)
                }
            };
        }
    }
    clipped
}

/// Where a strip's lanes go: a run of one row, or each lane on its own (a
/// run across rows, a strip of two rows).
enum Place {
    /// `n` outputs from `at`, `step` bytes apart.
    Row { at: usize, n: usize, step: usize },
    /// Lane `i` to `at[i]` where bit `i` of `stored` is set.
    Lanes { at: [usize; LANES], stored: u32 },
}

impl Place {
    /// The place of strip `s` of [`Strips`] (same `stride` and `width`);
    /// output `(r, m)` (row, column of the strips' grid) at `at(r, m)`,
    /// consecutive columns `step` bytes apart.
    #[inline(always)]
    fn new(
        s: StripAt,
        stride: usize,
        width: usize,
        step: usize,
        at: impl Fn(usize, usize) -> usize,
    ) -> Place {
        let StripAt {
            n, mut r, mut m, ..
        } = s;
        if s.pair {
            // Lanes 0..n of row r, 8..8 + n of row r + 1.
            let (mut put, mut stored) = ([0usize; LANES], 0u32);
            for (h, row) in put.chunks_exact_mut(LANES / 2).enumerate() {
                let first = at(r + h, m);
                for (i, put) in row.iter_mut().enumerate().take(n) {
                    *put = first + i * step;
                }
                stored |= low_bits(n) << (h * LANES / 2);
            }
            return Place::Lanes { at: put, stored };
        }
        if m + n <= width {
            return Place::Row {
                at: at(r, m),
                n,
                step,
            };
        }
        let (mut put, mut stored) = ([0usize; LANES], 0u32);
        for (i, put) in put.iter_mut().enumerate().take(n) {
            if m < width {
                *put = at(r, m);
                stored |= 1 << i;
            }
            m += 1;
            if m == stride {
                (r, m) = (r + 1, 0);
            }
        }
        Place::Lanes { at: put, stored }
    }

    /// Stores the strip's `bytes` of one channel's `plane`; returns the
    /// clipped count of the stored lanes (`clip`: bit `i` for lane `i`).
    #[inline(always)]
    fn put(&self, plane: &mut [u8], bytes: &[u8; LANES], clip: u32) -> u32 {
        match *self {
            Place::Row { at, n, step: 1 } => {
                plane[at..][..n].copy_from_slice(&bytes[..n]);
                (clip & low_bits(n)).count_ones()
            }
            Place::Row { at, n, step } => {
                let out = &mut plane[at..][..step * (n - 1) + 1];
                for (o, &b) in out.iter_mut().step_by(step).zip(&bytes[..n]) {
                    *o = b;
                }
                (clip & low_bits(n)).count_ones()
            }
            Place::Lanes { at, stored } => {
                for (i, (&at, &b)) in at.iter().zip(bytes).enumerate() {
                    if stored >> i & 1 != 0 {
                        plane[at] = b;
                    }
                }
                (clip & stored).count_ones()
            }
        }
    }
}

/// The lowest `n` bits set (`n` at most 32).
fn low_bits(n: usize) -> u32 {
    u32::MAX.checked_shr(32 - n as u32).unwrap_or(0)
}
