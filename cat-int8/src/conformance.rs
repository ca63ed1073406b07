//! Layer shapes for checking a backend against the reference kernels: the
//! draws the conformance suites share (the host tests in `cat-int8/tests`
//! and the Cortex-M7 program `cat-int8/m7`), for anyone who writes a new
//! [`crate::kernels::Kernels`] implementation.
//!
//! * [`random_shape`]: a random (transposed) convolution of any kernel
//!   1..=4 x 1..=4 within [`Limits`] (small layers for every padding case,
//!   layers larger than the optimised backends' channel groups and pixel
//!   strips, rows wider than a strip);
//! * [`innermost`]: the innermost stages of a U-Net, every kernel on the
//!   bottleneck sizes it meets, down and back up;
//! * [`past_the_buffers`]: layers too deep or too wide for the stack buffers
//!   of the DSP and optimised backends (the ones they hand on), and those the
//!   DSP backend runs on its halfword band;
//! * [`direct_bands`]: layers whose input takes the direct driver several
//!   bands ([`crate::kernels::direct`]), odd kernels and sizes among them.
//!
//! The parameters and inputs are the caller's to draw (the host suites keep
//! them in vectors, the Cortex-M7 program in static buffers).

use crate::config::{StageKind, StageShape};
use crate::kernels::{direct, dsp, panel};
use crate::rng::SplitMix64;

/// Size limits of a random convolution layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Limits {
    /// Most input and output channels.
    pub channels: i64,
    /// Most input rows and columns.
    pub side: i64,
}

impl Limits {
    /// Small layers: every padding case, many per second.
    pub const SMALL: Limits = Limits {
        channels: 6,
        side: 9,
    };
    /// Layers larger than the optimised backends' pixel strips and channel
    /// groups.
    pub const LARGE: Limits = Limits {
        channels: 21,
        side: 40,
    };
    /// Few channels, rows wider than a strip.
    pub const WIDE: Limits = Limits {
        channels: 3,
        side: 150,
    };
}

/// Output size of a `kind` stage along an axis of `n` inputs with kernel side
/// `k` (stride 2, padding 1), `None` when there is none.
pub fn output_side(kind: StageKind, n: usize, k: usize) -> Option<usize> {
    match kind {
        StageKind::Down => (n + 2 >= k).then(|| (n + 2 - k) / 2 + 1),
        StageKind::Up => (2 * n + k).checked_sub(4).filter(|&o| o >= 1),
    }
}

/// A random `kind` layer within `limits`: kernel, channels and input size
/// drawn uniformly (redrawn until the output is not empty).
pub fn random_shape(rng: &mut SplitMix64, kind: StageKind, limits: Limits) -> StageShape {
    loop {
        let kernel = (rng.range_i64(1, 4) as usize, rng.range_i64(1, 4) as usize);
        let in_channels = rng.range_i64(1, limits.channels) as usize;
        let out_channels = rng.range_i64(1, limits.channels) as usize;
        let (ih, iw) = (
            rng.range_i64(1, limits.side) as usize,
            rng.range_i64(1, limits.side) as usize,
        );
        if let (Some(oh), Some(ow)) = (
            output_side(kind, ih, kernel.0),
            output_side(kind, iw, kernel.1),
        ) {
            return StageShape {
                kind,
                level: 0,
                norm: None,
                in_channels,
                in_height: ih,
                in_width: iw,
                out_channels,
                out_height: oh,
                out_width: ow,
                kernel,
            };
        }
    }
}

/// The innermost stages: every kernel 1..=4 x 1..=4 on the bottleneck sizes a
/// U-Net meets (the paper's 3 x 4, square, odd, a single pixel), with 14 to 21
/// channels (not a multiple of a channel group), and the transposed
/// convolution back from each where there is one. `check` gets the generator
/// back (to draw the layer's parameters) and each shape; the first error
/// stops the walk.
pub fn innermost<E>(
    rng: &mut SplitMix64,
    mut check: impl FnMut(&mut SplitMix64, StageShape) -> Result<(), E>,
) -> Result<(), E> {
    for kh in 1..=4usize {
        for kw in 1..=4usize {
            for (ih, iw) in [(3usize, 4usize), (2, 2), (5, 7), (1, 1)] {
                let (Some(oh), Some(ow)) = (
                    output_side(StageKind::Down, ih, kh),
                    output_side(StageKind::Down, iw, kw),
                ) else {
                    continue;
                };
                let down = StageShape {
                    kind: StageKind::Down,
                    level: 5,
                    norm: None,
                    in_channels: rng.range_i64(14, 21) as usize,
                    in_height: ih,
                    in_width: iw,
                    out_channels: rng.range_i64(14, 21) as usize,
                    out_height: oh,
                    out_width: ow,
                    kernel: (kh, kw),
                };
                check(rng, down)?;
                // Back up: the output size is 2 (m - 1) - 2 + k.
                if let (Some(uh), Some(uw)) = (
                    output_side(StageKind::Up, oh, kh),
                    output_side(StageKind::Up, ow, kw),
                ) {
                    check(
                        rng,
                        StageShape {
                            kind: StageKind::Up,
                            in_channels: down.out_channels,
                            in_height: oh,
                            in_width: ow,
                            out_channels: down.in_channels,
                            out_height: uh,
                            out_width: uw,
                            ..down
                        },
                    )?;
                }
            }
        }
    }
    Ok(())
}

/// A `kind` layer with a 4 x 4 kernel, `c` input channels of `side` (rows,
/// columns) and `o` output channels of `out`.
pub const fn square(
    kind: StageKind,
    c: usize,
    side: (usize, usize),
    o: usize,
    out: (usize, usize),
) -> StageShape {
    StageShape {
        kind,
        level: 0,
        norm: None,
        in_channels: c,
        in_height: side.0,
        in_width: side.1,
        out_channels: o,
        out_height: out.0,
        out_width: out.1,
        kernel: (4, 4),
    }
}

/// Layers past the backends' stack buffers, 4 x 4 kernels: a convolution
/// deeper than the DSP backend's pair buffers ([`dsp::MAX_DEPTH`]), a
/// transposed convolution with more input channels than its weight buffer
/// ([`dsp::UP_WEIGHTS`]) and one whose input rows are too wide for two of them
/// to fit its band ([`dsp::BAND`]), all of which it hands to the optimised
/// backend; a convolution deeper than the optimised backend's weight
/// block ([`panel::MAX_DEPTH`]), which it hands to the reference; and two
/// transposed convolutions that the DSP backend runs on its halfword band
/// rather than its band of pair words: rows that fit the first but not, at
/// their padded stride, the second ([`dsp::PAIR_BAND`]), and rows wider than
/// the widest pair stride.
pub fn past_the_buffers() -> [StageShape; 6] {
    let shape = square;
    let shapes = [
        shape(StageKind::Down, 70, (6, 6), 5, (3, 3)),
        shape(StageKind::Up, 130, (3, 3), 3, (6, 6)),
        shape(StageKind::Up, 40, (4, 120), 3, (8, 240)),
        shape(StageKind::Down, panel::MAX_DEPTH / 8 + 2, (4, 4), 6, (2, 2)),
        shape(StageKind::Up, 100, (3, 38), 3, (6, 76)),
        shape(StageKind::Up, 4, (2, 260), 3, (4, 520)),
    ];
    debug_assert!(2 * shapes[0].in_channels * 4 > dsp::MAX_DEPTH);
    debug_assert!(16 * shapes[1].in_channels > dsp::UP_WEIGHTS);
    debug_assert!(2 * shapes[2].in_channels * (shapes[2].in_width + 2) > dsp::BAND - 1);
    debug_assert!(2 * shapes[3].in_channels * 4 > panel::MAX_DEPTH);
    // 100 rows of 40 halfwords fit twice; at the pair stride 48, not.
    debug_assert!(2 * shapes[4].in_channels * 48 > dsp::PAIR_BAND);
    debug_assert!(2 * shapes[4].in_channels * (shapes[4].in_width + 2) < dsp::BAND);
    debug_assert!(shapes[5].in_width + 2 > 255);
    shapes
}

/// Layers that the direct driver ([`direct`]) takes in more than one band:
/// convolutions of 4 x 4 and 3 x 4 kernels, transposed convolutions of
/// 4 x 4 and 3 x 3, even and odd sizes, 3 to 5 output channels (not a
/// multiple of a channel group), and one output channel in rows that take
/// the wide register block ([`direct::WIDE`] lanes).
pub fn direct_bands() -> [StageShape; 5] {
    let with = |mut s: StageShape, kernel| {
        s.kernel = kernel;
        s
    };
    let shapes = [
        square(StageKind::Down, 16, (64, 130), 5, (32, 65)),
        with(square(StageKind::Down, 20, (61, 99), 3, (31, 49)), (3, 4)),
        square(StageKind::Up, 16, (40, 64), 3, (80, 128)),
        with(square(StageKind::Up, 24, (45, 37), 4, (89, 73)), (3, 3)),
        square(StageKind::Up, 16, (40, 70), 1, (80, 140)),
    ];
    for s in &shapes {
        // Every padded input row of every channel does not fit one band.
        let stride = match s.kind {
            StageKind::Down => s.out_width + 1,
            StageKind::Up => s.out_width.div_ceil(2) + 1,
        };
        debug_assert!(s.in_channels * stride * (s.in_height + 2) > direct::BAND);
    }
    shapes
}
