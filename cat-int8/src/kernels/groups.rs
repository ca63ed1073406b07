//! Both convolutions as int8 dot products of raw input bytes, the form of
//! the instructions that multiply four or sixteen signed or unsigned bytes
//! and add the products to 32 bits (x86's `VPDPBUSD`, Arm Helium's
//! `VMLADAV`): the taps of an output in *groups* of four, the input zero
//! point folded into the bias. Shared by the optimised backend's VNNI build
//! (`fast/vnni.rs`) and the Helium backend ([`super::mve`]).
//!
//! * Down (stride-2 convolution): group `g = c kh + ky` of output `(y, x)`
//!   is kernel row `ky` of input channel `c`: input columns `2x - 1 .. 2x +
//!   2` of row `2y - 1 + ky` (kernel columns 0 to 3, weight 0 past the
//!   kernel), four consecutive input bytes.
//! * Up (stride-2 transposed convolution), parity class `(py, px)` (output
//!   `(2Y + py, 2M + px)`, as in [`super::panel`]): group `g = c` of class
//!   output `(Y, M)` is input columns `M + px - 1` and `M + px` (kernel
//!   columns `3 - px`, `1 - px`) of input rows `Y + py - 1` (kernel row
//!   `3 - py`) and `Y + py` (kernel row `1 - py`), in that order.
//!
//! A tap in the padding reads the input zero point `zp` itself: its term
//! `w (zp - zp)` is then 0, as the reference's skipped tap. So
//! `sum w (q - zp) = sum w q - zp sum w` over every tap of the groups, and
//! each output channel's bias becomes `bias - zp sum w` (one number per
//! channel and class, which each backend sums as it lays out the weights). A backend that multiplies unsigned
//! bytes `u = q + 128` (the byte with its top bit flipped) uses
//! `zp + 128` in place of `zp` (a padding byte is then `zp + 128` as well).
//! Every product is at most `128 * 255` in magnitude, and sums taken modulo
//! `2^32` end at the reference's exact sum, which fits `i32`.

use crate::config::StageKind;
use crate::kernels::ConvLayer;

/// Groups per output: `in_channels * kernel rows` down, `in_channels` up.
#[inline]
pub(crate) fn groups(layer: &ConvLayer<'_>) -> usize {
    let s = &layer.shape;
    match s.kind {
        StageKind::Down => s.in_channels * s.kernel.0,
        StageKind::Up => s.in_channels,
    }
}

/// The four weights of group `g` of output channel `o` in parity class
/// `(py, px)` (`(0, 0)` for a convolution); 0 for taps past the kernel.
#[inline]
pub(crate) fn weight_word(
    layer: &ConvLayer<'_>,
    kind: StageKind,
    (py, px): (usize, usize),
    g: usize,
    o: usize,
) -> [u8; 4] {
    let s = &layer.shape;
    let (kh, kw) = s.kernel;
    let filter = &layer.weights[o * s.in_channels * kh * kw..][..s.in_channels * kh * kw];
    let tap = |c: usize, ky: usize, kx: usize| {
        if ky < kh && kx < kw {
            filter[(c * kh + ky) * kw + kx]
        } else {
            0
        }
    };
    match kind {
        StageKind::Down => {
            let (c, ky) = (g / kh, g % kh);
            if kw == 4 {
                let at = (c * kh + ky) * 4;
                [filter[at], filter[at + 1], filter[at + 2], filter[at + 3]]
            } else {
                [tap(c, ky, 0), tap(c, ky, 1), tap(c, ky, 2), tap(c, ky, 3)]
            }
        }
        StageKind::Up => {
            let (top, bottom) = (3 - py, 1 - py);
            let (left, right) = (3 - px, 1 - px);
            [
                tap(g, top, left),
                tap(g, top, right),
                tap(g, bottom, left),
                tap(g, bottom, right),
            ]
        }
    }
}

/// The parity classes of `layer` with their grids `(py, px, rows, columns)`:
/// one, `(0, 0)` and the output grid, for a convolution; the four with
/// outputs for a transposed convolution.
pub(crate) fn classes(layer: &ConvLayer<'_>) -> ([(usize, usize, usize, usize); 4], usize) {
    let s = &layer.shape;
    let mut out = [(0, 0, 0, 0); 4];
    match s.kind {
        StageKind::Down => {
            out[0] = (0, 0, s.out_height, s.out_width);
            (out, 1)
        }
        StageKind::Up => {
            let mut n = 0;
            for (py, px) in [(0, 0), (0, 1), (1, 0), (1, 1)] {
                let (ny, nx) = ((s.out_height + 1 - py) / 2, (s.out_width + 1 - px) / 2);
                if ny * nx > 0 {
                    out[n] = (py, px, ny, nx);
                    n += 1;
                }
            }
            (out, n)
        }
    }
}
