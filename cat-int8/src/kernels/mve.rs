//! The Helium backend: Armv8.1-M's M-profile Vector Extension (MVE, on the
//! Cortex-M55 and M85), whose `VMLADAVA.S8` multiplies 16 signed bytes by 16
//! and adds the sum to a 32-bit register: 16 multiply-accumulates an
//! instruction.
//!
//! Both convolutions are dot products of raw int8 input bytes with the
//! weights, the input zero point folded into the biases and read in the
//! padding ([`super::groups`]):
//!
//! * The input bytes of four output pixels are copied into a *patch*,
//!   `[chunk][pixel][16]`: 16 consecutive bytes of each pixel's reduction
//!   (its groups of four taps in order), the four pixels one after the
//!   other, zeros past the reduction's end.
//! * A convolution with 4-column kernels reads its weights in place (an
//!   output channel's weights `[in][rows][4]` are its groups in order); any
//!   other convolution has each class's weights laid out in that order in a
//!   stack buffer first ([`UP_WEIGHTS`] bytes).
//! * The register block ([`block`]) keeps eight 32-bit sums: two output
//!   channels times the patch's four pixels. Per chunk of 16 taps it loads
//!   the patch's four vectors and the two channels' weight vectors and does
//!   eight `VMLADAVA`s: 128 multiply-accumulates in 14 instructions.
//! * The sums are requantized by [`Requantizer`], as every backend does.
//!
//! Instance normalisation is the DSP backend's ([`super::dsp`]).
//!
//! On Armv8.1-M with MVE (`thumbv8m.main` built with `-C
//! target-cpu=cortex-m55` or `cortex-m85`; `build.rs` sets
//! `cfg(cat_int8_mve_asm)`) [`block`] is inline assembly (`mve/asm.rs`);
//! everywhere else it is its portable definition ([`portable::block`]), so
//! the host tests check the backend's arithmetic and the `cat-int8/m55`
//! program checks the assembly against the definition on a Cortex-M55 in
//! QEMU.
//!
//! # Memory
//!
//! No heap and no caller scratch: the patch ([`MAX_TAPS`] bytes for each
//! of four pixels, 8 KiB), the laid-out weights (16 KiB) and the folded
//! biases (8 KiB) live on the stack. A layer with more taps per output, or
//! whose class weights do not fit, runs the optimised backend [`Fast`].

pub mod portable;

#[cfg(cat_int8_mve_asm)]
#[allow(unsafe_code)]
mod asm;

#[cfg(cat_int8_mve_asm)]
pub use asm::{block, gather, gather_interleave, sum};
#[cfg(not(cat_int8_mve_asm))]
pub use portable::{block, gather, gather_interleave, sum};

use super::dsp;
use super::fast::Fast;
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
pub const MAX_CHANNELS: usize = 2048;
/// Bytes of the band of padded input rows (16 KiB).
pub const BAND: usize = 16 * 1024;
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
        dsp::Dsp.norm_act(layer, data)
    }
}

/// A patch: `[chunk][pixel][16]` bytes.
type Patch = [u8; PIXELS * MAX_TAPS];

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
    let rows = match s.kind {
        StageKind::Down => 4,
        StageKind::Up => 2,
    };
    // One column of padding on the left, three on the right (a kernel
    // narrower than 4 reads past its last tap, with weight 0).
    let width = s.in_width + 4;
    if s.in_channels * rows * width > BAND {
        return None;
    }
    let mut band = Band {
        bytes: [0; BAND],
        first: None,
        rows,
        width,
    };
    let mut patch: Patch = [0; PIXELS * MAX_TAPS];
    let mut laid = [0u8; UP_WEIGHTS];
    let mut bias = [0i32; MAX_CHANNELS];
    let mut clipped = 0u64;
    let (grids, count) = classes(layer);
    for &(py, px, ny, nx) in &grids[..count] {
        let class = (py, px);
        let weights: &[u8] = if in_place {
            layer.weights
        } else {
            lay_out(layer, class, taps, &mut laid);
            &laid[..s.out_channels * taps]
        };
        for (o, b) in bias.iter_mut().enumerate().take(s.out_channels) {
            let w = sum(&weights[o * taps..][..taps]);
            *b = layer
                .bias(o)
                .wrapping_sub(layer.input_zero_point.wrapping_mul(w));
        }
        let pixels = ny * nx;
        for p0 in (0..pixels).step_by(PIXELS) {
            let n = PIXELS.min(pixels - p0);
            build(
                layer,
                input,
                &mut band,
                class,
                (p0, n, nx),
                taps,
                &mut patch,
            );
            let patch = &patch[..PIXELS * taps.next_multiple_of(16)];
            for o in (0..s.out_channels).step_by(2) {
                let second = (o + 1).min(s.out_channels - 1);
                let (b0, b1) = (bias[o], bias[second]);
                let acc = block(
                    patch,
                    &weights[o * taps..][..taps],
                    &weights[second * taps..][..taps],
                    [b0, b0, b0, b0, b1, b1, b1, b1],
                );
                for (j, sums) in acc.chunks_exact(PIXELS).enumerate().take(1 + second - o) {
                    clipped += store(layer, class, (p0, nx), o + j, &sums[..n], output);
                }
            }
        }
    }
    Some(clipped)
}

/// Lays out every output channel's weights of class `class` in group order
/// (`taps` bytes each) into `dst`: for 4 x 4 kernels four input channels'
/// taps by one gather, else word by word.
fn lay_out(layer: &ConvLayer<'_>, (py, px): (usize, usize), taps: usize, dst: &mut [u8]) {
    let s = &layer.shape;
    let kind = s.kind;
    let c = s.in_channels;
    let square = s.kernel == (4, 4);
    // Taps (3 - py, 3 - px), (3 - py, 1 - px), (1 - py, 3 - px), (1 - py,
    // 1 - px) of four channels' 16-byte kernels.
    let at = [
        (3 - py) * 4 + 3 - px,
        (3 - py) * 4 + 1 - px,
        (1 - py) * 4 + 3 - px,
        (1 - py) * 4 + 1 - px,
    ];
    let offsets: [u8; 16] = core::array::from_fn(|l| (16 * (l / 4) + at[l % 4]) as u8);
    for (o, row) in dst.chunks_exact_mut(taps).take(s.out_channels).enumerate() {
        let first = if kind == StageKind::Up && square {
            let filter = &layer.weights[o * 16 * c..][..16 * c];
            gather::<16>(filter, 64, &offsets, row, c / 4);
            4 * (c / 4)
        } else {
            0
        };
        for (g, word) in row.chunks_exact_mut(4).enumerate().skip(first) {
            word.copy_from_slice(&weight_word(layer, kind, (py, px), g, o));
        }
    }
}

/// Input rows of every channel with their padding: `[channel][row][col]`,
/// `col` the input column plus one (`width` columns), the input zero point
/// around the rows and in the rows outside the input.
struct Band {
    bytes: [u8; BAND],
    /// The first input row held (`None`: none yet).
    first: Option<isize>,
    rows: usize,
    width: usize,
}

impl Band {
    /// Holds input rows `first .. first + rows` (no copy if it does).
    fn hold(&mut self, layer: &ConvLayer<'_>, input: &[u8], first: isize) {
        if self.first == Some(first) {
            return;
        }
        self.first = Some(first);
        let s = &layer.shape;
        let (ih, iw) = (s.in_height, s.in_width);
        let zp = layer.input_zero_point as u8;
        let plane = self.rows * self.width;
        for (c, rows) in self.bytes[..s.in_channels * plane]
            .chunks_exact_mut(self.width)
            .enumerate()
        {
            let (c, r) = (c / self.rows, c % self.rows);
            let iy = first + r as isize;
            if iy < 0 || iy as usize >= ih {
                rows.fill(zp);
                continue;
            }
            let src = &input[(c * ih + iy as usize) * iw..][..iw];
            rows[0] = zp;
            rows[1..=iw].copy_from_slice(src);
            rows[iw + 1..].fill(zp);
        }
    }

    /// Bytes from one channel's rows to the next's.
    fn plane(&self) -> usize {
        self.rows * self.width
    }
}

/// Copies the input bytes of pixels `p0 .. p0 + n` of the class grid (`nx`
/// columns) into `patch` through `band`, zeros after each pixel's `taps`
/// bytes (to the chunk's end). A convolution's pixel with a 4 x 4 kernel
/// gathers each channel's 16 bytes at once (rows of up to 82 columns), and
/// so does a transposed convolution with four pixels of one row each quad
/// of channels (rows of up to 247 columns); the others are copied word by
/// word.
fn build(
    layer: &ConvLayer<'_>,
    input: &[u8],
    band: &mut Band,
    (py, px): (usize, usize),
    (p0, n, nx): (usize, usize, usize),
    taps: usize,
    patch: &mut Patch,
) {
    let s = &layer.shape;
    let c = s.in_channels;
    let w = band.width;
    let word = |k: usize, i: usize| (k / 16) * 16 * PIXELS + i * 16 + k % 16;
    match s.kind {
        StageKind::Down => {
            let kh = s.kernel.0;
            let offsets: [u8; 16] = core::array::from_fn(|l| ((l / 4) * w + l % 4) as u8);
            for i in 0..n {
                let (y, x) = ((p0 + i) / nx, (p0 + i) % nx);
                band.hold(layer, input, 2 * y as isize - 1);
                let plane = band.plane();
                if s.kernel == (4, 4) && w <= 84 {
                    gather::<64>(
                        &band.bytes[2 * x..],
                        plane,
                        &offsets,
                        &mut patch[16 * i..],
                        c,
                    );
                    continue;
                }
                for g in 0..c * kh {
                    let at = (g / kh) * plane + (g % kh) * w + 2 * x;
                    let k = word(4 * g, i);
                    patch[k..k + 4].copy_from_slice(&band.bytes[at..at + 4]);
                }
            }
        }
        StageKind::Up => {
            let (y, x) = (p0 / nx, p0 % nx);
            band.hold(layer, input, (y + py) as isize - 1);
            let plane = band.plane();
            let mut first = 0;
            if n == PIXELS && x + PIXELS <= nx && w <= 251 {
                let offsets: [u8; 16] =
                    core::array::from_fn(|l| ([0, 1, w, w + 1][l % 4] + l / 4) as u8);
                gather_interleave(&band.bytes[x + px..], plane, &offsets, patch, c / 4);
                first = 4 * (c / 4);
            }
            for i in 0..n {
                let (y, x) = ((p0 + i) / nx, (p0 + i) % nx);
                band.hold(layer, input, (y + py) as isize - 1);
                for g in first..c {
                    let at = g * plane + x + px;
                    let b = &band.bytes;
                    let k = word(4 * g, i);
                    patch[k..k + 4].copy_from_slice(&[b[at], b[at + 1], b[at + w], b[at + w + 1]]);
                }
            }
        }
    }
    for i in 0..n {
        for k in taps..taps.next_multiple_of(16) {
            patch[word(k, i)] = 0;
        }
    }
}

/// Requantizes the sums of pixels `p0 ..` (of the class grid, `nx` columns)
/// of output channel `o`; returns the clipped count.
fn store(
    layer: &ConvLayer<'_>,
    (py, px): (usize, usize),
    (p0, nx): (usize, usize),
    o: usize,
    sums: &[i32],
    output: &mut [u8],
) -> u64 {
    let s = &layer.shape;
    let (m, shift) = layer.requant(o);
    let r = Requantizer::new(m, shift);
    let zp = layer.output_zero_point;
    let plane = &mut output[o * s.out_height * s.out_width..][..s.out_height * s.out_width];
    let mut clipped = 0;
    for (i, &acc) in sums.iter().enumerate() {
        let p = p0 + i;
        let (y, x) = (p / nx, p % nx);
        let at = match s.kind {
            StageKind::Down => y * s.out_width + x,
            StageKind::Up => (2 * y + py) * s.out_width + 2 * x + px,
        };
        // Saturating the sum changes no comparison with [-128, 127].
        let v = r.apply(acc).saturating_add(zp);
        let q = v.clamp(-128, 127);
        clipped += u64::from(q != v);
        plane[at] = q as i8 as u8;
    }
    clipped
}
