//! The runner: one inference of a parsed [`Model`] in a caller-provided arena.
//!
//! The image enters as u8 pixels, planar CHW, and is mapped to int8 by
//! `q = p - 128` (real value `(q + 0.5) / 127.5`, i.e. exactly the network's
//! `(p / 255 - 0.5) / 0.5`; the quantizer folds the half step into the first
//! bias). The stages run as [`crate::plan`] schedules them; the pre-`tanh`
//! int8 output goes through the blob's `tanh` table straight to u8 output
//! pixels, or, for a residual model, through its correction table, added to
//! the input pixels ([`crate::format::OutputTable`]): the same code after the
//! last stage for every backend. No allocation, no floating point.

use crate::config::StageKind;
use crate::format::Model;
use crate::kernels::{generic::Reference, Kernels};
use crate::plan::Region;

/// What one run did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stats {
    /// Multiply-accumulates executed.
    pub macs: u64,
    /// Outputs of all kernels clipped to `[-128, 127]` (a quantization health
    /// indicator: a well-calibrated model clips a tiny fraction).
    pub saturated: u64,
}

/// A caller buffer of the wrong size. Nothing else can make a run fail.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum RunError {
    /// The input is not `in_channels * height * width` bytes.
    InputLength {
        /// Bytes expected.
        expected: usize,
        /// Bytes given.
        found: usize,
    },
    /// The output is not `out_channels * height * width` bytes.
    OutputLength {
        /// Bytes expected.
        expected: usize,
        /// Bytes given.
        found: usize,
    },
    /// The arena is smaller than [`Model::arena_bytes`].
    ArenaTooSmall {
        /// Bytes needed.
        needed: usize,
        /// Bytes given.
        found: usize,
    },
}

impl core::fmt::Display for RunError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            RunError::InputLength { expected, found } => {
                write!(f, "input has {found} values, the model takes {expected}")
            }
            RunError::OutputLength { expected, found } => {
                write!(
                    f,
                    "output has room for {found} values, the model makes {expected}"
                )
            }
            RunError::ArenaTooSmall { needed, found } => {
                write!(f, "arena has {found} bytes, the model needs {needed}")
            }
        }
    }
}

impl core::error::Error for RunError {}

/// Runs `model` on `input` (u8 pixels, planar CHW) into `output` with the
/// reference kernels. `arena` needs at least [`Model::arena_bytes`] bytes; its
/// contents on entry do not matter and are garbage on exit.
///
/// # Errors
/// [`RunError`] when a buffer has the wrong size; checked before any work.
pub fn run(
    model: &Model<'_>,
    input: &[u8],
    output: &mut [u8],
    arena: &mut [u8],
) -> Result<Stats, RunError> {
    run_with(&Reference, model, input, output, arena)
}

/// [`run`] with the given backend.
///
/// # Errors
/// As [`run`].
pub fn run_with<K: Kernels + ?Sized>(
    kernels: &K,
    model: &Model<'_>,
    input: &[u8],
    output: &mut [u8],
    arena: &mut [u8],
) -> Result<Stats, RunError> {
    run_observed(kernels, model, input, output, arena, |_, _, _| {})
}

/// [`run_with`], calling `observer(stage, conv_input, conv_output)` after
/// each stage's convolution with the int8 bytes of its input (the image as
/// `p - 128` for stage 0, the normalised, activated tensor for the others)
/// and of its output, as the float model's `forward_observed` (std) does
/// for the float network; [`Model::conv_output_quant`] and
/// [`Model::norm_output_quant`] give their scales. The output is the same.
///
/// # Errors
/// As [`run`].
pub fn run_observed<K: Kernels + ?Sized, O: FnMut(usize, &[u8], &[u8])>(
    kernels: &K,
    model: &Model<'_>,
    input: &[u8],
    output: &mut [u8],
    arena: &mut [u8],
    mut observer: O,
) -> Result<Stats, RunError> {
    let config = model.config();
    if input.len() != config.input_len() {
        return Err(RunError::InputLength {
            expected: config.input_len(),
            found: input.len(),
        });
    }
    if output.len() != config.output_len() {
        return Err(RunError::OutputLength {
            expected: config.output_len(),
            found: output.len(),
        });
    }
    let plan = model.plan();
    if arena.len() < plan.arena_bytes() {
        return Err(RunError::ArenaTooSmall {
            needed: plan.arena_bytes(),
            found: arena.len(),
        });
    }
    let arena = &mut arena[..plan.arena_bytes()];
    // q = p - 128 is the byte p with its top bit flipped.
    for (q, &p) in arena[plan.input().range()].iter_mut().zip(input) {
        *q = p ^ 0x80;
    }
    let mut stats = Stats::default();
    for (s, (step, shape)) in plan.stages().iter().zip(plan.shapes().stages()).enumerate() {
        if let (Some(from), Some(to)) = (step.copy_from, step.norm) {
            arena.copy_within(from.range(), to.offset);
        }
        if let (Some(region), Some(layer)) = (step.norm, model.norm_layer(s)) {
            stats.saturated += kernels.norm_act(&layer, &mut arena[region.range()]);
        }
        if let Some(layer) = model.conv_layer(s) {
            let (src, dst) = split(arena, step.input, step.output);
            stats.saturated += match shape.kind {
                StageKind::Down => kernels.conv(&layer, src, dst),
                StageKind::Up => kernels.conv_transposed(&layer, src, dst),
            };
            stats.macs += shape.macs();
            observer(s, &arena[step.input.range()], &arena[step.output.range()]);
        }
        if let Some(to) = step.move_to {
            arena.copy_within(step.output.range(), to);
        }
    }
    model
        .output_table()
        .apply(input, &arena[plan.output().range()], output);
    Ok(stats)
}

/// Borrows two disjoint regions of the arena, the first shared, the second
/// mutable. The plan guarantees they do not overlap.
fn split(arena: &mut [u8], input: Region, output: Region) -> (&[u8], &mut [u8]) {
    if input.end() <= output.offset {
        let (low, high) = arena.split_at_mut(output.offset);
        (&low[input.range()], &mut high[..output.len])
    } else {
        let (low, high) = arena.split_at_mut(input.offset);
        (&high[..input.len], &mut low[output.range()])
    }
}
