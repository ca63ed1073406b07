//! The VNNI build's matrix products and weight layout (safe code: what the
//! kernels in the parent module read, and how the weights get there).
//!
//! A convolution is one matrix product, a transposed convolution four (one
//! per parity class, as in [`crate::kernels::panel`]). Each product's
//! reduction is made of *groups* of four taps, the four int8 products
//! `VPDPBUSD` adds into one 32-bit lane, with the input zero point folded
//! into the biases: `kernels/groups.rs` defines both. `VPDPBUSD` multiplies
//! *unsigned* bytes by signed ones, so the input side is `u = q + 128` (the
//! int8 byte with its top bit flipped), a tap in the padding reads the zero
//! point in the same form (`zp + 128`, which needs `-128 <= zp <= 127`),
//! and each output channel's bias becomes `bias - (zp + 128) sum w`.

//! # Tilings
//!
//! * [`Tiling::Pixels`]: 16 output pixels in the lanes of a vector (a
//!   strip), `mr` channels broadcast one group's weights each, `nv` strips
//!   at once: for the wide shallow layers.
//! * [`Tiling::Channels`]: 16 output channels in the lanes, `mv` vectors
//!   of them, each pixel's group broadcast: for the deep layers with small
//!   outputs, whose strips would leave most lanes empty.
//!
//! Either way the weights of a *block* of `width` channels (`mr`, or `16
//! mv`) are `[group][channel][4]` bytes, the blocks one after the other,
//! channels past the last with zero weights (and bias), and the product's
//! folded biases (`i32`, one per channel of its blocks) before them.

use crate::config::StageKind;
use crate::kernels::groups::weight_word;
use crate::kernels::ConvLayer;

/// Lanes of a vector: 16 `i32`.
pub(crate) const LANES: usize = 16;

/// How a product's outputs are spread over the vector lanes.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Tiling {
    /// Pixels in the lanes: blocks of `mr` channels, `nv` strips at once.
    Pixels {
        /// Channels of a block.
        mr: usize,
        /// Strips of 16 pixels computed together.
        nv: usize,
    },
    /// Channels in the lanes: blocks of `mv` vectors of 16 channels.
    Channels {
        /// Vectors of 16 channels of a block.
        mv: usize,
    },
}

/// One matrix product of a layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Product {
    /// Parity class (`(0, 0)` for a convolution).
    pub py: usize,
    /// Parity class column.
    pub px: usize,
    /// Rows of the product's output grid.
    pub ny: usize,
    /// Columns of the product's output grid.
    pub nx: usize,
    /// Groups of four taps per output.
    pub groups: usize,
    /// Output channels.
    pub channels: usize,
    /// The lanes.
    pub tiling: Tiling,
}

impl Product {
    /// Channels per block.
    pub fn width(&self) -> usize {
        match self.tiling {
            Tiling::Pixels { mr, .. } => mr,
            Tiling::Channels { mv } => LANES * mv,
        }
    }

    /// Blocks of channels.
    pub fn blocks(&self) -> usize {
        self.channels.div_ceil(self.width())
    }

    /// Bytes of one block's weights.
    pub fn block_bytes(&self) -> usize {
        4 * self.groups * self.width()
    }

    /// Bytes of the folded biases of `blocks` blocks, rounded up to 64.
    pub fn bias_bytes(&self, blocks: usize) -> usize {
        (4 * blocks * self.width()).next_multiple_of(64)
    }

    /// Bytes of the product laid out: biases, then every block.
    pub fn bytes(&self) -> usize {
        self.bias_bytes(self.blocks()) + (self.blocks() * self.block_bytes()).next_multiple_of(64)
    }

    /// Output pixels.
    pub fn pixels(&self) -> usize {
        self.ny * self.nx
    }
}

/// A layer's products.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Problem {
    /// Convolution or transposed convolution.
    pub kind: StageKind,
    products: [Product; 4],
    count: usize,
}

impl Problem {
    /// The products of `layer`, `None` when the VNNI build does not take it:
    /// a kernel past 4 x 4, no channels, or an input zero point outside int8.
    pub fn new(layer: &ConvLayer<'_>) -> Option<Problem> {
        let s = &layer.shape;
        let (kh, kw) = s.kernel;
        if !(1..=4).contains(&kh)
            || !(1..=4).contains(&kw)
            || s.in_channels == 0
            || s.out_channels == 0
            || !(-128..=127).contains(&layer.input_zero_point)
        {
            return None;
        }
        let m = s.out_channels;
        let product = |py, px, ny, nx, groups| Product {
            py,
            px,
            ny,
            nx,
            groups,
            channels: m,
            tiling: tiling(m, ny * nx, groups),
        };
        let groups = crate::kernels::groups::groups(layer);
        let (grids, count) = crate::kernels::groups::classes(layer);
        let products = grids.map(|(py, px, ny, nx)| product(py, px, ny, nx, groups));
        Some(Problem {
            kind: s.kind,
            products,
            count,
        })
    }

    /// The products.
    pub fn products(&self) -> &[Product] {
        &self.products[..self.count]
    }

    /// Bytes of every product laid out.
    pub fn bytes(&self) -> usize {
        self.products().iter().map(Product::bytes).sum()
    }
}

/// Most bytes of one block's weights: so that a block fits the per-call
/// buffer of the parent module with its biases, up to 1023 groups with 16
/// channels in the lanes.
pub(crate) const BLOCK_BYTES: usize = 64 * 1024 - 64;

/// The tiling of a product with `m` channels, `pixels` outputs and `groups`
/// groups: channels in the lanes where there are at least 16 of them and
/// not many more pixels than four times that (the deep layers), else pixels;
/// with channels in the lanes, at most 4 vectors of them, fewer when their
/// weights would pass [`BLOCK_BYTES`].
fn tiling(m: usize, pixels: usize, groups: usize) -> Tiling {
    if m >= LANES && pixels <= 4 * m {
        let fit = BLOCK_BYTES / (4 * LANES * groups.max(1));
        Tiling::Channels {
            mv: m.div_ceil(LANES).min(4).min(fit).max(1),
        }
    } else {
        let mr = match m {
            1 => 1,
            2 => 2,
            3 | 4 => 4,
            _ => 8,
        };
        Tiling::Pixels { mr, nv: 16 / mr }
    }
}

/// Lays out blocks `first .. first + count` of product `p` of `layer` into
/// `dst` (at least `p.bias_bytes(count) + count * p.block_bytes()` bytes):
/// the folded biases (little-endian `i32`), then the blocks' weights.
///
/// # Panics
/// If `dst` is too short or `layer` does not match the problem.
pub(crate) fn lay_out(
    layer: &ConvLayer<'_>,
    kind: StageKind,
    p: &Product,
    first: usize,
    count: usize,
    dst: &mut [u8],
) {
    let width = p.width();
    let offset = layer.input_zero_point + 128;
    let (bias, weights) = dst.split_at_mut(p.bias_bytes(count));
    let weights = &mut weights[..count * p.block_bytes()];
    for (b, block) in weights.chunks_exact_mut(p.block_bytes()).enumerate() {
        let o0 = (first + b) * width;
        // Each channel's weight sum, for its folded bias.
        let mut sums = [0i32; 4 * LANES];
        for (g, row) in block.chunks_exact_mut(4 * width).enumerate() {
            for (j, word) in row.chunks_exact_mut(4).enumerate() {
                let o = o0 + j;
                let w = if o < p.channels {
                    weight_word(layer, kind, (p.py, p.px), g, o)
                } else {
                    [0; 4]
                };
                word.copy_from_slice(&w);
                sums[j] += w.iter().map(|&v| v as i8 as i32).sum::<i32>();
            }
        }
        for (j, sum) in sums.iter().enumerate().take(width) {
            let o = o0 + j;
            let folded = if o < p.channels {
                layer.bias(o).wrapping_sub(offset.wrapping_mul(*sum))
            } else {
                0
            };
            let at = 4 * (b * width + j);
            bias[at..at + 4].copy_from_slice(&folded.to_le_bytes());
        }
    }
}
