//! The optimised backend's AVX-512 VNNI build (x86-64 hosts with `std`):
//! both convolutions as int8 matrix products by `VPDPBUSD`, picked at run
//! time where the CPU has AVX-512 F, BW, VL, VNNI and VBMI.
//!
//! `VPDPBUSD` adds, in each of a vector's 16 `i32` lanes, four products of
//! an unsigned byte by a signed byte: 64 multiply-accumulates per
//! instruction, twice the AVX2 build's `VPMADDWD` per bit of vector. What
//! it multiplies and how the zero point is folded into the biases is in
//! [`layout`]; this module is the instructions:
//!
//! * **Strips.** The four input bytes of a group for 16 consecutive output
//!   pixels of a row are one masked load of the input row (the bytes outside
//!   the row read as the zero point: the padding) and one byte permutation
//!   (`VPERMB`: dword `i` takes bytes `2i .. 2i + 3` for a convolution;
//!   `VPERMT2B` over two rows for a transposed one). A strip that crosses
//!   rows (outputs narrower than 16) is built row piece by row piece, each
//!   merged under a lane mask.
//! * **Pixels in the lanes** ([`layout::Tiling::Pixels`]): `mr` channels x
//!   `nv` strips of accumulators stay in registers over the reduction; per
//!   group, each channel's four weights are broadcast from memory into the
//!   `VPDPBUSD` of every strip.
//! * **Channels in the lanes** ([`layout::Tiling::Channels`]): `mv` vectors
//!   of 16 channels' weights per group are loaded once and meet each
//!   pixel's group broadcast from the strip (`16 / mv` pixels at a time).
//! * **Few output channels** (a transposed convolution to at most eight
//!   channels, the U-Net's last two layers: [`single`]): the four parity
//!   classes at once, the input interleaved four channels a pixel so that a
//!   group is four input channels of one tap and each group vector one
//!   plain load.
//! * **Requantization** of 16 accumulators at once: two `VPMULDQ` (even
//!   and odd lanes, exact 64-bit products), rounding half away from zero as
//!   `(p + (p >> 63) + 2^(s-1)) >> s` (arithmetic 64-bit shifts by each
//!   lane's own `s`, the identity [`crate::fixed::Requantizer`] derives),
//!   the zero point and the int8 clamp in 64 bits, the clipped lanes counted
//!   from the compare masks, and `VPMOVDB` to bytes. A layer with a shift
//!   past 62 (none a quantizer writes) is requantized by the scalar
//!   [`Requantizer`] instead. Each block's requantizations are made once
//!   per call and each strip's place once for all its channels; a strip of
//!   16 pixels within one output row is stored by one instruction.
//!
//! The weights are laid out per call into a 64 KiB stack buffer (as many
//! channel blocks at a time as fit), or read from a layout made once per
//! model ([`crate::kernels::prepared`]). A layer whose one block does not
//! fit the buffer, or that [`layout::Problem::new`] does not take, is left
//! to the AVX2 build (`None`, nothing written).
//!
//! Calling a function built for features the CPU lacks would be undefined
//! behaviour: the one `unsafe` call of the build is made after
//! `is_x86_feature_detected!` said yes to all of them (cached by `std`);
//! the others are the loads and stores of vectors, each within the slice
//! it reads or writes (masked lanes are not accessed).

pub(crate) mod layout;
pub(crate) mod norm;
mod single;

use crate::config::StageKind;
use crate::fixed::Requantizer;
use crate::kernels::panel::{segments, segments_from};
use crate::kernels::ConvLayer;
use core::arch::x86_64::*;
use core::mem::MaybeUninit;
use layout::{Problem, Product, Tiling, LANES};

/// Whether this CPU runs the VNNI build.
#[inline]
pub(crate) fn detected() -> bool {
    std::is_x86_feature_detected!("avx512f")
        && std::is_x86_feature_detected!("avx512bw")
        && std::is_x86_feature_detected!("avx512dq")
        && std::is_x86_feature_detected!("avx512vl")
        && std::is_x86_feature_detected!("avx512vnni")
        && std::is_x86_feature_detected!("avx512vbmi")
        && std::is_x86_feature_detected!("popcnt")
}

/// Bytes of the per-call weight buffer.
const BUFFER: usize = 64 * 1024;
/// Vectors of built strips (32 KiB).
const STRIPS: usize = 512;

/// Storage of built strips (only the part a product uses is initialised,
/// by [`zeroed`]).
type Strips = [MaybeUninit<__m512i>; STRIPS];

/// The first `n` vectors of `strips`, zeroed.
#[target_feature(enable = "avx512f")]
fn zeroed(strips: &mut Strips, n: usize) -> &mut [__m512i] {
    let part = &mut strips[..n];
    for v in part.iter_mut() {
        v.write(_mm512_setzero_si512());
    }
    // SAFETY: every element of `part` was just initialised, and
    // `MaybeUninit<T>` has `T`'s layout.
    unsafe { &mut *(core::ptr::from_mut(part) as *mut [__m512i]) }
}

/// A 64-byte aligned byte buffer.
#[repr(C, align(64))]
struct Aligned([u8; BUFFER]);

/// The VNNI convolution or transposed convolution of `layer` (its kind),
/// with the weights laid out in `laid` (every product of the layer, as
/// [`layout::Problem::bytes`] counts them, 64-byte aligned) or per call;
/// `None` (nothing written) where the CPU lacks the features or the build
/// does not take the layer.
pub(crate) fn conv(
    layer: &ConvLayer<'_>,
    input: &[u8],
    output: &mut [u8],
    laid: Option<&[u8]>,
) -> Option<u64> {
    if !detected() {
        return None;
    }
    if single::takes(layer) {
        assert!(input.len() >= layer.shape.input_len() && output.len() >= layer.shape.output_len());
        // SAFETY: the CPU runs every feature `single::conv` enables
        // (`detected`).
        return Some(unsafe { single::conv(layer, input, output) });
    }
    let problem = Problem::new(layer)?;
    match laid {
        Some(l) => assert!(l.len() >= problem.bytes(), "a laid-out layer"),
        None => {
            if problem
                .products()
                .iter()
                .any(|p| p.bias_bytes(1) + p.block_bytes() > BUFFER)
            {
                return None;
            }
        }
    }
    assert!(input.len() >= layer.shape.input_len() && output.len() >= layer.shape.output_len());
    // SAFETY: the CPU runs every feature `conv_vnni` enables (`detected`).
    Some(unsafe { conv_vnni(layer, &problem, input, output, laid) })
}

#[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
fn conv_vnni(
    layer: &ConvLayer<'_>,
    problem: &Problem,
    input: &[u8],
    output: &mut [u8],
    laid: Option<&[u8]>,
) -> u64 {
    let vector = (0..layer.shape.out_channels).all(|o| layer.requant(o).1 <= 62);
    let mut clipped = 0u64;
    let mut strips = [MaybeUninit::<__m512i>::uninit(); STRIPS];
    let mut offset = 0;
    for p in problem.products() {
        let run = Run {
            layer,
            kind: problem.kind,
            product: p,
            input,
            vector,
            zp: _mm512_set1_epi8(layer.input_zero_point as i8),
        };
        match laid {
            Some(laid) => {
                let data = &laid[offset..][..p.bytes()];
                offset += p.bytes();
                let (bias, blocks) = data.split_at(p.bias_bytes(p.blocks()));
                clipped += run.blocks(0, p.blocks(), bias, blocks, output, &mut strips);
            }
            None => {
                let mut buffer = Aligned([0; BUFFER]);
                // As many blocks at a time as fit the buffer.
                let fit = (1..=p.blocks())
                    .take_while(|&n| p.bias_bytes(n) + n * p.block_bytes() <= BUFFER)
                    .last()
                    .unwrap_or(1);
                for first in (0..p.blocks()).step_by(fit) {
                    let count = fit.min(p.blocks() - first);
                    layout::lay_out(layer, problem.kind, p, first, count, &mut buffer.0);
                    let (bias, blocks) = buffer.0.split_at(p.bias_bytes(count));
                    clipped += run.blocks(first, count, bias, blocks, output, &mut strips);
                }
            }
        }
    }
    clipped
}

/// One product of a layer being computed.
struct Run<'a> {
    layer: &'a ConvLayer<'a>,
    kind: StageKind,
    product: &'a Product,
    input: &'a [u8],
    /// Whether the vector requantization holds for every channel.
    vector: bool,
    /// The input zero point in every byte.
    zp: __m512i,
}

/// Bits `lo .. hi` of a `u64` (`hi <= 64`).
#[inline(always)]
pub(crate) fn bits(lo: usize, hi: usize) -> u64 {
    if hi <= lo {
        0
    } else {
        (u64::MAX >> (64 - (hi - lo))) << lo
    }
}

impl Run<'_> {
    /// Blocks `first .. first + count` of the product, whose folded biases
    /// and weights are `bias` and `blocks`; returns the clipped count.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    fn blocks(
        &self,
        first: usize,
        count: usize,
        bias: &[u8],
        blocks: &[u8],
        output: &mut [u8],
        strips: &mut Strips,
    ) -> u64 {
        let b = (first, count, bias, blocks);
        match self.product.tiling {
            Tiling::Pixels { mr: 1, .. } => self.pixels::<1, 4>(b, output, strips),
            Tiling::Pixels { mr: 2, .. } => self.pixels::<2, 8>(b, output, strips),
            Tiling::Pixels { mr: 4, .. } => self.pixels::<4, 4>(b, output, strips),
            Tiling::Pixels { .. } => self.pixels::<8, 2>(b, output, strips),
            Tiling::Channels { mv: 1 } => self.channels::<1, 16>(b, output, strips),
            Tiling::Channels { mv: 2 } => self.channels::<2, 8>(b, output, strips),
            Tiling::Channels { mv: 3 } => self.channels::<3, 4>(b, output, strips),
            Tiling::Channels { .. } => self.channels::<4, 4>(b, output, strips),
        }
    }

    /// Where the row piece `(y, col, lane, run)` of a strip reads the groups
    /// of `count` channels from channel `first`.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    #[inline]
    fn source(
        &self,
        (y, col, lane, run): (usize, usize, usize, usize),
        first: usize,
        count: usize,
    ) -> Source {
        let p = self.product;
        let sh = &self.layer.shape;
        let (ih, iw, kh) = (sh.in_height, sh.in_width, sh.kernel.0);
        let plane = ih * iw;
        // The input bytes this piece reads, from column `c0`, and the
        // permutation that spreads them over its lanes.
        let (c0, need) = match self.kind {
            StageKind::Down => (2 * col as isize - 1, 2 * run + 2),
            StageKind::Up => ((col + p.px) as isize - 1, run + 1),
        };
        let lo = (-c0).max(0) as usize;
        let hi = ((iw as isize - c0).max(0) as usize).min(need);
        let load = bits(lo, hi);
        // Row `iy` of the channels `first .. first + count`, checked once.
        let row = |iy: isize| -> Row {
            if iy < 0 || iy as usize >= ih || count == 0 {
                return Row {
                    at: self.input.as_ptr().cast(),
                    stride: 0,
                    load: 0,
                };
            }
            let start = first * plane + iy as usize * iw;
            // The kept bytes of every row lie inside the input.
            assert!(start + (count - 1) * plane + iw <= self.input.len());
            Row {
                at: self.input[start..]
                    .as_ptr()
                    .wrapping_offset(c0)
                    .cast::<i8>(),
                stride: plane,
                load,
            }
        };
        let shift = _mm512_set1_epi8(lane as i8);
        let (idx, rows) = match self.kind {
            StageKind::Down => {
                let mut rows = [row(-1); 4];
                for (ky, r) in rows.iter_mut().enumerate().take(kh) {
                    *r = row((2 * y + ky) as isize - 1);
                }
                (
                    _mm512_sub_epi8(DOWN.vector(), _mm512_add_epi8(shift, shift)),
                    rows,
                )
            }
            StageKind::Up => {
                let iy = (y + p.py) as isize;
                (
                    _mm512_sub_epi8(UP.vector(), shift),
                    [row(iy - 1), row(iy), row(-1), row(-1)],
                )
            }
        };
        Source {
            whole: lane == 0 && run == LANES,
            lanes: bits(4 * lane, 4 * (lane + run)),
            narrow: need <= 32,
            idx,
            rows,
        }
    }

    /// The input bytes of `row` for its channel `c` (the zero point in the
    /// padding and outside the row), by a 256-bit load if `narrow`.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    #[inline]
    fn read(&self, row: &Row, c: usize, narrow: bool) -> __m512i {
        let at = row.at.wrapping_add(c * row.stride);
        // SAFETY: `source` checked that the bytes the mask keeps (columns
        // `c0 + lo .. c0 + hi` of the row of channel `c`) lie inside the
        // input; the others are not read (a padding row keeps none).
        unsafe {
            if narrow {
                _mm512_castsi256_si512(_mm256_mask_loadu_epi8(
                    _mm512_castsi512_si256(self.zp),
                    row.load as u32,
                    at,
                ))
            } else {
                _mm512_mask_loadu_epi8(self.zp, row.load, at)
            }
        }
    }

    /// The group vector (`u = q + 128` bytes) of channel `c` (counted from
    /// the source's first) and kernel row `ky` of a convolution.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    #[inline]
    fn group_down(&self, src: &Source, c: usize, ky: usize) -> __m512i {
        let w = _mm512_permutexvar_epi8(src.idx, self.read(&src.rows[ky], c, src.narrow));
        _mm512_xor_si512(w, _mm512_set1_epi8(-128))
    }

    /// The group vector of channel `c` of a transposed convolution.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    #[inline]
    fn group_up(&self, src: &Source, c: usize) -> __m512i {
        let (a, b) = (
            self.read(&src.rows[0], c, src.narrow),
            self.read(&src.rows[1], c, src.narrow),
        );
        let w = _mm512_permutex2var_epi8(a, src.idx, b);
        _mm512_xor_si512(w, _mm512_set1_epi8(-128))
    }

    /// Builds strip `s`'s vectors of groups `g0 .. g0 + n` into
    /// `x[(g - g0) * stride + v]`.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    fn build(&self, s: usize, g0: usize, n: usize, x: &mut [__m512i], stride: usize, v: usize) {
        let p = self.product;
        let kh = self.layer.shape.kernel.0;
        let p0 = LANES * s;
        let x = &mut x[..n * stride];
        let put = |xs: &mut __m512i, src: &Source, w: __m512i| {
            *xs = if src.whole {
                w
            } else {
                _mm512_mask_mov_epi8(*xs, src.lanes, w)
            };
        };
        for piece in segments(p0, LANES.min(p.pixels() - p0), p.nx) {
            match self.kind {
                StageKind::Down => {
                    let (first, last) = (g0 / kh, (g0 + n - 1) / kh);
                    let src = self.source(piece, first, last + 1 - first);
                    let (mut c, mut ky) = (0, g0 % kh);
                    for xs in x.chunks_exact_mut(stride) {
                        put(&mut xs[v], &src, self.group_down(&src, c, ky));
                        ky += 1;
                        if ky == kh {
                            (c, ky) = (c + 1, 0);
                        }
                    }
                }
                StageKind::Up => {
                    let src = self.source(piece, g0, n);
                    for (c, xs) in x.chunks_exact_mut(stride).enumerate() {
                        put(&mut xs[v], &src, self.group_up(&src, c));
                    }
                }
            }
        }
    }

    /// The pixels-in-lanes product for `MR` channels a block, `NV` strips.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    fn pixels<const MR: usize, const NV: usize>(
        &self,
        (first, count, bias, blocks): (usize, usize, &[u8], &[u8]),
        output: &mut [u8],
        x: &mut Strips,
    ) -> u64 {
        let p = self.product;
        let groups = p.groups;
        let chunk = (STRIPS / NV).min(groups);
        let single = chunk == groups;
        let strips = p.pixels().div_ceil(LANES);
        let x = zeroed(x, chunk * NV);
        let mut clipped = 0u64;
        // One block's requantizations, made once.
        let single_rq = (count == 1).then(|| self.uniform::<MR>(first));
        for s0 in (0..strips).step_by(NV) {
            let ns = NV.min(strips - s0);
            let starts: [Start; NV] = core::array::from_fn(|v| self.start(s0 + v));
            // Vectors used by one block of one channel, or of a short
            // reduction, are made where they are used (a round trip through
            // the strip buffer costs more there than it saves).
            let fuse = count == 1 && (MR == 1 || groups <= 8);
            if fuse
                && single
                && ns == NV
                && starts.iter().all(|s| s.n == LANES && s.x + LANES <= p.nx)
            {
                let rq = single_rq.as_ref().expect("one block");
                clipped += self.fused::<MR, NV>(&starts, first, rq, bias, blocks, output);
                continue;
            }
            if single {
                for v in 0..ns {
                    self.build(s0 + v, 0, groups, x, NV, v);
                }
            }
            for b in 0..count {
                let w = &blocks[b * p.block_bytes()..][..p.block_bytes()];
                let mut acc = start::<MR, NV>(bias, b);
                for g0 in (0..groups).step_by(chunk) {
                    let n = chunk.min(groups - g0);
                    if !single {
                        for v in 0..ns {
                            self.build(s0 + v, g0, n, x, NV, v);
                        }
                    }
                    pixel_block::<MR, NV>(&x[..n * NV], &w[4 * MR * g0..][..4 * MR * n], &mut acc);
                }
                let made;
                let rq = match &single_rq {
                    Some(rq) => rq,
                    None => {
                        made = self.uniform::<MR>(first + b);
                        &made
                    }
                };
                for (j, (a, rq)) in acc.iter().zip(rq).enumerate() {
                    let o = (first + b) * MR + j;
                    if o >= p.channels {
                        break;
                    }
                    for (&acc, start) in a.iter().zip(&starts).take(ns) {
                        clipped += self.store_strip(o, start, acc, rq, output);
                    }
                }
            }
        }
        clipped
    }

    /// [`Run::pixels`] for `NV` strips of 16 pixels of one row each: each
    /// group vector made and used at once, in registers.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    fn fused<const MR: usize, const NV: usize>(
        &self,
        starts: &[Start; NV],
        first: usize,
        rq: &[Rq; MR],
        bias: &[u8],
        blocks: &[u8],
        output: &mut [u8],
    ) -> u64 {
        let p = self.product;
        let kh = self.layer.shape.kernel.0;
        let channels = self.layer.shape.in_channels;
        let source = |v: usize| self.source((starts[v].y, starts[v].x, 0, LANES), 0, channels);
        let mut sources = [source(0); NV];
        for (v, src) in sources.iter_mut().enumerate().skip(1) {
            *src = source(v);
        }
        let mut clipped = 0u64;
        let w = &blocks[..p.block_bytes()];
        let mut acc = start::<MR, NV>(bias, 0);
        // Each group vector meets the block's `MR` weight words at once.
        let flip = _mm512_set1_epi8(-128);
        let idx = sources[0].idx;
        let narrow = sources[0].narrow;
        let mut ws = w.chunks_exact(4 * MR);
        let mac = |acc: &mut [[__m512i; NV]; MR], v: usize, x: __m512i, ws: &[[u8; 4]]| {
            for (aj, wj) in acc.iter_mut().zip(ws) {
                aj[v] = _mm512_dpbusd_epi32(
                    aj[v],
                    _mm512_xor_si512(x, flip),
                    _mm512_set1_epi32(i32::from_le_bytes(*wj)),
                );
            }
        };
        match self.kind {
            StageKind::Down => {
                for c in 0..channels {
                    for ky in 0..kh {
                        let (wg, _) = ws.next().unwrap_or_default().as_chunks::<4>();
                        for (v, src) in sources.iter().enumerate() {
                            let x = self.read(&src.rows[ky], c, false);
                            mac(&mut acc, v, _mm512_permutexvar_epi8(idx, x), wg);
                        }
                    }
                }
            }
            StageKind::Up => {
                for c in 0..channels {
                    let (wg, _) = ws.next().unwrap_or_default().as_chunks::<4>();
                    for (v, src) in sources.iter().enumerate() {
                        let a = self.read(&src.rows[0], c, narrow);
                        let b = self.read(&src.rows[1], c, narrow);
                        mac(&mut acc, v, _mm512_permutex2var_epi8(a, idx, b), wg);
                    }
                }
            }
        }
        for (j, (a, rq)) in acc.iter().zip(rq).enumerate() {
            let o = first * MR + j;
            if o >= p.channels {
                break;
            }
            for (&acc, start) in a.iter().zip(starts) {
                clipped += self.store_strip(o, start, acc, rq, output);
            }
        }
        clipped
    }

    /// The channels-in-lanes product for `MV` vectors of 16 channels a
    /// block, `NP` pixels at a time (`NP` divides 16).
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    fn channels<const MV: usize, const NP: usize>(
        &self,
        (first, count, bias, blocks): (usize, usize, &[u8], &[u8]),
        output: &mut [u8],
        x: &mut Strips,
    ) -> u64 {
        let p = self.product;
        let groups = p.groups;
        let chunk = STRIPS.min(groups);
        let single = chunk == groups;
        let width = LANES * MV;
        let x = zeroed(x, chunk);
        let mut clipped = 0u64;
        for s in 0..p.pixels().div_ceil(LANES) {
            let n = LANES.min(p.pixels() - LANES * s);
            if single {
                self.build(s, 0, groups, x, 1, 0);
            }
            for b in 0..count {
                let w = &blocks[b * p.block_bytes()..][..p.block_bytes()];
                let o0 = (first + b) * width;
                let rq: [Rq; MV] = core::array::from_fn(|m| {
                    let o = |l: usize| (o0 + LANES * m + l).min(p.channels - 1);
                    let mults = core::array::from_fn(|l| self.layer.requant(o(l)).0);
                    let shifts = core::array::from_fn(|l| self.layer.requant(o(l)).1);
                    Rq::new(&mults, &shifts, self.layer.output_zero_point)
                });
                for p0 in (0..n).step_by(NP) {
                    let mut acc = [[_mm512_setzero_si512(); NP]; MV];
                    for (m, a) in acc.iter_mut().enumerate() {
                        let at = 4 * (b * width + LANES * m);
                        // SAFETY: 64 bytes of `bias` (checked by the slice).
                        let v = unsafe { _mm512_loadu_si512(bias[at..at + 64].as_ptr().cast()) };
                        *a = [v; NP];
                    }
                    for g0 in (0..groups).step_by(chunk) {
                        let gn = chunk.min(groups - g0);
                        if !single {
                            self.build(s, g0, gn, x, 1, 0);
                        }
                        let w = &w[4 * width * g0..][..4 * width * gn];
                        channel_block::<MV, NP>(&x[..gn], p0, w, &mut acc);
                    }
                    for (m, a) in acc.iter().enumerate() {
                        let base = o0 + LANES * m;
                        if base >= p.channels {
                            break;
                        }
                        let valid = LANES.min(p.channels - base);
                        for (i, &acc) in a.iter().enumerate().take(n - p0) {
                            let pixel = LANES * s + p0 + i;
                            clipped += self.store_pixel(base, valid, pixel, acc, &rq[m], output);
                        }
                    }
                }
            }
        }
        clipped
    }

    /// Where strip `s` of the product starts, and its pixels (none past the
    /// last strip).
    #[inline(always)]
    fn start(&self, s: usize) -> Start {
        let p = self.product;
        let p0 = LANES * s;
        Start {
            y: p0 / p.nx,
            x: p0 % p.nx,
            n: LANES.min(p.pixels().saturating_sub(p0)),
        }
    }

    /// The requantizations of block `b`'s `MR` channels (the last channel's
    /// for those past it).
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn uniform<const MR: usize>(&self, b: usize) -> [Rq; MR] {
        core::array::from_fn(|j| {
            let o = (b * MR + j).min(self.product.channels - 1);
            let (m, s) = self.layer.requant(o);
            Rq::uniform(m, s, self.layer.output_zero_point)
        })
    }

    /// Output byte index of pixel `(y, x)` of the product's grid in channel `o`.
    #[inline(always)]
    fn at(&self, o: usize, y: usize, x: usize) -> usize {
        let sh = &self.layer.shape;
        let (oh, ow) = (sh.out_height, sh.out_width);
        let p = self.product;
        match self.kind {
            StageKind::Down => o * oh * ow + y * ow + x,
            StageKind::Up => o * oh * ow + (2 * y + p.py) * ow + 2 * x + p.px,
        }
    }

    /// Requantizes the strip that starts at `s` of channel `o` (16 pixels
    /// in `acc`) into the output; returns the clipped count.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    #[inline]
    fn store_strip(&self, o: usize, s: &Start, acc: __m512i, rq: &Rq, output: &mut [u8]) -> u64 {
        if self.vector && s.x + LANES <= self.product.nx {
            // A whole strip within one row (so 16 pixels): one store.
            let (bytes, clipped) = rq.apply(acc);
            let at = self.at(o, s.y, s.x);
            match self.kind {
                StageKind::Down => {
                    let dst = &mut output[at..][..LANES];
                    // SAFETY: 16 bytes into a 16-byte slice.
                    unsafe { _mm_storeu_si128(dst.as_mut_ptr().cast(), bytes) };
                }
                StageKind::Up => {
                    // Byte `t` to `2t`, every other column of the row.
                    let dst = &mut output[at..][..2 * LANES - 1];
                    // SAFETY: the mask keeps bytes 0, 2, .., 30, all in
                    // `dst`; the others are not written.
                    unsafe {
                        _mm256_mask_storeu_epi8(
                            dst.as_mut_ptr().cast(),
                            0x5555_5555,
                            _mm256_cvtepu8_epi16(bytes),
                        )
                    };
                }
            }
            return u64::from(clipped.count_ones());
        }
        self.store_pieces(o, s, acc, rq, output)
    }

    /// [`Run::store_strip`] row piece by row piece.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    #[inline(never)]
    fn store_pieces(&self, o: usize, s: &Start, acc: __m512i, rq: &Rq, output: &mut [u8]) -> u64 {
        let p = self.product;
        let n = s.n;
        let (bytes, clipped) = self.requantize(acc, rq, n, |_| o);
        let up = self.kind == StageKind::Up;
        for (y, x, lane, run) in segments_from((s.y, s.x), n, p.nx) {
            let start = self.at(o, y, x);
            let step = if up { 2 } else { 1 };
            let dst = &mut output[start..][..step * (run - 1) + 1];
            if up {
                // Bytes to even positions: byte t at 2t.
                let wide = _mm256_cvtepu8_epi16(bytes);
                let mask = (bits(2 * lane, 2 * (lane + run)) & 0x5555_5555) as u32;
                // SAFETY: the mask keeps bytes `2 lane .. 2 (lane + run)`
                // of the vector, which land on `dst`; the others are not
                // written.
                unsafe {
                    _mm256_mask_storeu_epi8(
                        dst.as_mut_ptr().wrapping_sub(2 * lane).cast(),
                        mask,
                        wide,
                    )
                }
            } else {
                // SAFETY: as above, bytes `lane .. lane + run` on `dst`.
                unsafe {
                    _mm_mask_storeu_epi8(
                        dst.as_mut_ptr().wrapping_sub(lane).cast(),
                        bits(lane, lane + run) as u16,
                        bytes,
                    )
                }
            }
        }
        clipped
    }

    /// Requantizes pixel `pixel` of channels `base .. base + valid` (the
    /// lanes of `acc`) into the output; returns the clipped count.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    fn store_pixel(
        &self,
        base: usize,
        valid: usize,
        pixel: usize,
        acc: __m512i,
        rq: &Rq,
        output: &mut [u8],
    ) -> u64 {
        let (bytes, clipped) = self.requantize(acc, rq, valid, |l| base + l);
        let mut out = [0u8; LANES];
        // SAFETY: 16 bytes into a 16-byte array.
        unsafe { _mm_storeu_si128(out.as_mut_ptr().cast(), bytes) };
        let plane = self.layer.shape.out_height * self.layer.shape.out_width;
        let nx = self.product.nx;
        let first = self.at(base, pixel / nx, pixel % nx);
        for (l, &b) in out.iter().enumerate().take(valid) {
            output[first + l * plane] = b;
        }
        clipped
    }

    /// The 16 output bytes of `acc` and how many of the first `n` lanes
    /// were clipped; lane `l` is channel `channel(l)` for the scalar path.
    #[target_feature(enable = "avx512f,avx512bw,avx512dq,avx512vl,avx512vnni,avx512vbmi,popcnt")]
    fn requantize(
        &self,
        acc: __m512i,
        rq: &Rq,
        n: usize,
        channel: impl Fn(usize) -> usize,
    ) -> (__m128i, u64) {
        if self.vector {
            let (bytes, clipped) = rq.apply(acc);
            return (bytes, u64::from((clipped & bits(0, n) as u16).count_ones()));
        }
        let mut lanes = [0i32; LANES];
        // SAFETY: 64 bytes into a 16-lane `i32` array.
        unsafe { _mm512_storeu_si512(lanes.as_mut_ptr().cast(), acc) };
        let zp = self.layer.output_zero_point;
        let mut out = [0u8; LANES];
        let mut clipped = 0;
        for (l, (o, &a)) in out.iter_mut().zip(&lanes).enumerate().take(n) {
            let (m, s) = self.layer.requant(channel(l));
            let v = Requantizer::new(m, s).apply(a).saturating_add(zp);
            let q = v.clamp(-128, 127);
            clipped += u64::from(q != v);
            *o = q as i8 as u8;
        }
        // SAFETY: 16 bytes from a 16-byte array.
        (unsafe { _mm_loadu_si128(out.as_ptr().cast()) }, clipped)
    }
}

/// Where a strip starts on its product's grid (row `y`, column `x`), and
/// its pixels `n` (16 but for the last).
struct Start {
    y: usize,
    x: usize,
    n: usize,
}

/// One input row of a piece: its first channel's bytes, the bytes from one
/// channel's row to the next's, and the bytes a load keeps (a padding row
/// keeps none: it reads as the zero point, and never touches memory).
#[derive(Clone, Copy)]
struct Row {
    at: *const i8,
    stride: usize,
    load: u64,
}

/// Where one row piece of a strip reads its groups (see [`Run::source`]).
#[derive(Clone, Copy)]
struct Source {
    /// Whether the piece is the whole strip (no merge).
    whole: bool,
    /// The piece's lanes' bytes.
    lanes: u64,
    /// Whether the bytes a row reads fit a 256-bit load.
    narrow: bool,
    /// The permutation from the loaded bytes to the lanes.
    idx: __m512i,
    /// Kernel rows 0 to 3 (down), or the upper and the lower input row (up).
    rows: [Row; 4],
}

/// The pixels-in-lanes accumulators of block `b` at its channels' folded
/// biases (little-endian `i32`s of `bias`).
#[target_feature(enable = "avx512f")]
#[inline]
fn start<const MR: usize, const NV: usize>(bias: &[u8], b: usize) -> [[__m512i; NV]; MR] {
    let mut acc = [[_mm512_setzero_si512(); NV]; MR];
    for (j, a) in acc.iter_mut().enumerate() {
        let at = 4 * (b * MR + j);
        let v = i32::from_le_bytes([bias[at], bias[at + 1], bias[at + 2], bias[at + 3]]);
        *a = [_mm512_set1_epi32(v); NV];
    }
    acc
}

/// A byte permutation table.
#[repr(C, align(64))]
struct Table([u8; 64]);

impl Table {
    #[inline(always)]
    fn vector(&self) -> __m512i {
        // SAFETY: 64 bytes, 64-byte aligned.
        unsafe { _mm512_load_si512(self.0.as_ptr().cast()) }
    }
}

/// Down strips: dword `i` takes bytes `2i .. 2i + 3` (less twice the
/// piece's first lane, subtracted at run time).
static DOWN: Table = Table({
    let mut t = [0u8; 64];
    let mut b = 0;
    while b < 64 {
        t[b] = (2 * (b / 4) + b % 4) as u8;
        b += 1;
    }
    t
});

/// Up strips: dword `i` takes bytes `i`, `i + 1` of the first row and of
/// the second (indices 64 and up), less the piece's first lane.
static UP: Table = Table({
    let mut t = [0u8; 64];
    let mut b = 0;
    while b < 64 {
        let i = b / 4;
        t[b] = match b % 4 {
            0 => i,
            1 => i + 1,
            2 => 64 + i,
            _ => 65 + i,
        } as u8;
        b += 1;
    }
    t
});

/// The pixels-in-lanes register block: `acc[j][v] += x[g][v] . w[g][j]`
/// (four byte products a lane) over the groups `g` of `x` (`NV` strip
/// vectors each) and `w` (`MR` words of four weights each).
#[target_feature(enable = "avx512f,avx512vnni")]
#[inline]
fn pixel_block<const MR: usize, const NV: usize>(
    x: &[__m512i],
    w: &[u8],
    acc: &mut [[__m512i; NV]; MR],
) {
    let mut a = *acc;
    for (xs, ws) in x.chunks_exact(NV).zip(w.chunks_exact(4 * MR)) {
        let (ws, _) = ws.as_chunks::<4>();
        for (aj, wj) in a.iter_mut().zip(ws) {
            let wv = _mm512_set1_epi32(i32::from_le_bytes(*wj));
            for (v, xv) in aj.iter_mut().zip(xs) {
                *v = _mm512_dpbusd_epi32(*v, *xv, wv);
            }
        }
    }
    *acc = a;
}

/// The channels-in-lanes register block: `acc[m][i] += x[g][p0 + i] . w[g][m]`
/// over the groups `g` of `x` (one strip vector each, pixel `p0 + i` its
/// lane) and `w` (`MV` vectors of 16 channels' four weights each).
#[target_feature(enable = "avx512f,avx512vnni")]
#[inline]
fn channel_block<const MV: usize, const NP: usize>(
    x: &[__m512i],
    p0: usize,
    w: &[u8],
    acc: &mut [[__m512i; NP]; MV],
) {
    assert!(p0 + NP <= LANES);
    let mut a = *acc;
    for (xg, wg) in x.iter().zip(w.chunks_exact(64 * MV)) {
        let mut wv = [_mm512_setzero_si512(); MV];
        for (m, v) in wv.iter_mut().enumerate() {
            // SAFETY: 64 of the `64 MV` bytes of `wg`.
            *v = unsafe { _mm512_loadu_si512(wg[64 * m..][..64].as_ptr().cast()) };
        }
        let lanes = (xg as *const __m512i).cast::<i32>();
        for i in 0..NP {
            // SAFETY: lane `p0 + i < 16` of the vector `xg`.
            let b = _mm512_set1_epi32(unsafe { lanes.add(p0 + i).read() });
            for (am, &wm) in a.iter_mut().zip(&wv) {
                am[i] = _mm512_dpbusd_epi32(am[i], b, wm);
            }
        }
    }
    *acc = a;
}

/// A vector requantization: each lane's multiplier and shift (as even and
/// odd 64-bit lanes, and for the common shifts 33 to 62 as the 32-bit
/// constants of [`Requantizer`]'s high-word form), the output zero point.
struct Rq {
    multiplier: __m512i,
    shift: [__m512i; 2],
    half: [__m512i; 2],
    sign: [__m512i; 2],
    zero_point: __m512i,
    /// Whether every lane's shift is 33 to 62.
    high: bool,
    /// `2^(shift - 33)` and `shift - 32` per `i32` lane (when `high`).
    round: __m512i,
    shift32: __m512i,
    zero_point32: __m512i,
}

impl Rq {
    /// Every lane requantizes by `(multiplier, shift)`.
    #[target_feature(enable = "avx512f")]
    fn uniform(multiplier: i32, shift: i32, zero_point: i32) -> Rq {
        let high = (33..=62).contains(&shift);
        let half = if (1..=62).contains(&shift) {
            1i64 << (shift - 1)
        } else {
            0
        };
        Rq {
            multiplier: _mm512_set1_epi32(multiplier),
            shift: [_mm512_set1_epi64(shift as i64); 2],
            half: [_mm512_set1_epi64(half); 2],
            sign: [_mm512_set1_epi64(-i64::from(shift > 0)); 2],
            zero_point: _mm512_set1_epi64(zero_point as i64),
            high,
            round: _mm512_set1_epi32(if high { 1 << (shift - 33) } else { 0 }),
            shift32: _mm512_set1_epi32(if high { shift - 32 } else { 0 }),
            zero_point32: _mm512_set1_epi32(zero_point),
        }
    }

    /// Lane `l` requantizes by `(multipliers[l], shifts[l])`, shifts 0 to 62.
    #[target_feature(enable = "avx512f")]
    #[inline]
    fn new(multipliers: &[i32; LANES], shifts: &[i32; LANES], zero_point: i32) -> Rq {
        let half = |k: usize| {
            let s = shifts[k];
            if (1..=62).contains(&s) {
                1i64 << (s - 1)
            } else {
                0
            }
        };
        let pick = |parity: usize, f: &dyn Fn(usize) -> i64| {
            let v: [i64; 8] = core::array::from_fn(|k| f(2 * k + parity));
            // SAFETY: 64 bytes from an 8-lane `i64` array.
            unsafe { _mm512_loadu_si512(v.as_ptr().cast()) }
        };
        let lanes = |f: &dyn Fn(i32) -> i32| {
            let v: [i32; LANES] = core::array::from_fn(|l| f(shifts[l]));
            // SAFETY: 64 bytes from a 16-lane `i32` array.
            unsafe { _mm512_loadu_si512(v.as_ptr().cast()) }
        };
        let high = shifts.iter().all(|s| (33..=62).contains(s));
        Rq {
            // SAFETY: 64 bytes from a 16-lane `i32` array.
            multiplier: unsafe { _mm512_loadu_si512(multipliers.as_ptr().cast()) },
            shift: [0, 1].map(|p| pick(p, &|k| shifts[k] as i64)),
            half: [0, 1].map(|p| pick(p, &half)),
            sign: [0, 1].map(|p| pick(p, &|k| -i64::from(shifts[k] > 0))),
            zero_point: _mm512_set1_epi64(zero_point as i64),
            high,
            round: lanes(&|s| if high { 1 << (s - 33) } else { 0 }),
            shift32: lanes(&|s| if high { s - 32 } else { 0 }),
            zero_point32: _mm512_set1_epi32(zero_point),
        }
    }

    /// The int8 bytes of the 16 lanes of `acc`, and the clipped lanes.
    #[target_feature(enable = "avx512f,avx512bw")]
    #[inline]
    fn apply(&self, acc: __m512i) -> (__m128i, u16) {
        let products = [
            _mm512_mul_epi32(acc, self.multiplier),
            _mm512_mul_epi32(
                _mm512_srli_epi64::<32>(acc),
                _mm512_srli_epi64::<32>(self.multiplier),
            ),
        ];
        // P = p + (p >> 63): rounding half away from zero is then one
        // floor of (P + 2^(s-1)) / 2^s.
        let corrected = |k: usize| {
            let p = products[k];
            _mm512_add_epi64(
                p,
                _mm512_and_si512(_mm512_srai_epi64::<63>(p), self.sign[k]),
            )
        };
        if self.high {
            // floor(P / 2^32) in each lane (the sign is kept: every shift
            // is positive here), then Requantizer's 32-bit steps.
            let high = _mm512_mask_blend_epi32(
                0xAAAA,
                _mm512_srli_epi64::<32>(corrected(0)),
                corrected(1),
            );
            let r = _mm512_srav_epi32(_mm512_add_epi32(high, self.round), self.shift32);
            let v = _mm512_add_epi32(r, self.zero_point32);
            let c = _mm512_min_epi32(
                _mm512_max_epi32(v, _mm512_set1_epi32(-128)),
                _mm512_set1_epi32(127),
            );
            return (_mm512_cvtepi32_epi8(c), _mm512_cmpneq_epi32_mask(v, c));
        }
        let (lo, hi) = (_mm512_set1_epi64(-128), _mm512_set1_epi64(127));
        let ones = _mm512_set1_epi64(-1);
        let mut out = [_mm512_setzero_si512(); 2];
        let mut flags = [_mm512_setzero_si512(); 2];
        for k in 0..2 {
            let t = _mm512_add_epi64(corrected(k), self.half[k]);
            let v = _mm512_add_epi64(_mm512_srav_epi64(t, self.shift[k]), self.zero_point);
            let c = _mm512_min_epi64(_mm512_max_epi64(v, lo), hi);
            flags[k] = _mm512_maskz_mov_epi64(_mm512_cmpneq_epi64_mask(v, c), ones);
            out[k] = c;
        }
        let interleave =
            |v: [__m512i; 2]| _mm512_mask_blend_epi32(0xAAAA, v[0], _mm512_slli_epi64::<32>(v[1]));
        let f = interleave(flags);
        (
            _mm512_cvtepi32_epi8(interleave(out)),
            _mm512_test_epi32_mask(f, f),
        )
    }
}
