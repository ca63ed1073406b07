//! Memory planning: where every activation tensor lives in the caller's arena.
//!
//! The runner keeps all activations as int8 in one byte arena. The plan is a
//! `const fn` of the configuration, so the arena can be a `static` sized at
//! build time:
//!
//! ```
//! use cat_int8::{plan, UNetConfig};
//! const ARENA: usize = match plan::arena_bytes(&UNetConfig::micro()) {
//!     Ok(n) => n,
//!     Err(_) => panic!("invalid configuration"),
//! };
//! static mut _ARENA: [u8; ARENA] = [0; ARENA];
//! assert_eq!(ARENA, 73_728);
//! ```
//!
//! # Schedule
//!
//! With `|d_j|` the size of the down stage outputs and `p_j = |d_0| + ... +
//! |d_(j-1)|`, the down outputs are packed from offset 0: `d_j` lives at
//! `p_j` until the up path has consumed it.
//!
//! * Down stage 0 reads the image, copied to `[p_1, p_1 + |x|)`, and writes `d_0`.
//! * Down stage `i >= 1` copies `d_(i-1)` to `[p_i + |d_i|, ...)`, normalises
//!   and activates the copy in place (the skip keeps the original), and
//!   convolves it into `d_i` at `p_i`.
//! * The innermost up stage normalises `d_(L-1)` in place (it is not a skip)
//!   and writes `u_(L-1)` just after it, then moves it to `p_(L-1)`, right
//!   after `d_(L-2)`.
//! * Up level `i` finds `[d_i, u_(i+1)]` contiguous at `p_i`: the skip
//!   concatenation costs nothing. It normalises both parts in place (each
//!   channel only needs itself), writes `u_i` after them and moves it to
//!   `p_i`, right after `d_(i-1)`.
//! * Up level 0 writes the pre-`tanh` output after `[d_0, u_1]`; the `tanh`
//!   table maps it into the caller's output buffer.
//!
//! No tensor is ever written while a tensor it overlaps is still needed: the
//! peak is reached by up level 1, which needs `p_1 + 2 |d_1| + |d_0|` bytes,
//! and no step of this kind can use less, since a transposed convolution's
//! output cannot overlap its input.

use crate::config::{tri, ConfigError, Shapes, UNetConfig, LIMIT, MAX_STAGES};

/// A byte range of the arena.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Region {
    /// First byte.
    pub offset: usize,
    /// Length in bytes.
    pub len: usize,
}

impl Region {
    /// One past the last byte.
    pub const fn end(&self) -> usize {
        self.offset + self.len
    }

    /// The range `offset..end`.
    pub const fn range(&self) -> core::ops::Range<usize> {
        self.offset..self.offset + self.len
    }

    /// Whether the two regions share a byte.
    pub const fn overlaps(&self, other: &Region) -> bool {
        self.offset < other.end() && other.offset < self.end()
    }
}

/// What the runner does for one stage, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct StagePlan {
    /// Copy this tensor into `norm` first (down path: the skip must survive).
    pub copy_from: Option<Region>,
    /// Normalise and activate this region in place.
    pub norm: Option<Region>,
    /// The convolution's input.
    pub input: Region,
    /// The convolution's output.
    pub output: Region,
    /// Afterwards, move the output to this offset (next to its skip partner).
    pub move_to: Option<usize>,
}

impl StagePlan {
    const EMPTY: StagePlan = StagePlan {
        copy_from: None,
        norm: None,
        input: Region { offset: 0, len: 0 },
        output: Region { offset: 0, len: 0 },
        move_to: None,
    };
}

/// The arena layout of a validated configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Plan {
    shapes: Shapes,
    stages: [StagePlan; MAX_STAGES],
    input: Region,
    output: Region,
    arena_bytes: usize,
}

impl Plan {
    /// Validates `config` and plans its arena.
    ///
    /// # Errors
    /// The configuration's [`ConfigError`], or [`ConfigError::TooLarge`] when
    /// the arena would exceed 2^31 bytes.
    pub const fn new(config: &UNetConfig) -> Result<Plan, ConfigError> {
        let shapes = tri!(config.shapes());
        let levels = config.levels as usize;
        let all = shapes.stages();
        // Sizes and offsets in u64 first: the sum of valid tensors may still be
        // too large for a 32-bit target.
        let mut d = [0u64; MAX_STAGES];
        let mut p = [0u64; MAX_STAGES + 1];
        let mut j = 0;
        while j < levels {
            d[j] = all[j].output_len() as u64;
            p[j + 1] = p[j] + d[j];
            j += 1;
        }
        let image = config.input_len() as u64;
        let out = config.output_len() as u64;
        // Peak: every region end below is at most one of these.
        let mut peak = d[0] + image;
        let mut i = 1;
        while i < levels {
            let end = p[i] + d[i] + d[i - 1];
            if end > peak {
                peak = end;
            }
            i += 1;
        }
        let mut i = 1;
        while i + 1 < levels {
            let end = p[i] + 2 * d[i] + d[i - 1];
            if end > peak {
                peak = end;
            }
            i += 1;
        }
        let innermost = p[levels - 1] + d[levels - 1] + d[levels - 2];
        if innermost > peak {
            peak = innermost;
        }
        if 2 * d[0] + out > peak {
            peak = 2 * d[0] + out;
        }
        if peak > LIMIT {
            return Err(ConfigError::TooLarge);
        }

        // Everything fits in 31 bits now.
        let mut stages = [StagePlan::EMPTY; MAX_STAGES];
        let input = region(d[0], image);
        stages[0] = StagePlan {
            copy_from: None,
            norm: None,
            input,
            output: region(0, d[0]),
            move_to: None,
        };
        let mut i = 1;
        while i < levels {
            let temp = region(p[i] + d[i], d[i - 1]);
            stages[i] = StagePlan {
                copy_from: Some(region(p[i - 1], d[i - 1])),
                norm: Some(temp),
                input: temp,
                output: region(p[i], d[i]),
                move_to: None,
            };
            i += 1;
        }
        let inner = region(p[levels - 1], d[levels - 1]);
        stages[levels] = StagePlan {
            copy_from: None,
            norm: Some(inner),
            input: inner,
            output: region(p[levels - 1] + d[levels - 1], d[levels - 2]),
            move_to: Some(p[levels - 1] as usize),
        };
        let mut level = levels - 2;
        while level >= 1 {
            let cat = region(p[level], 2 * d[level]);
            stages[2 * levels - 1 - level] = StagePlan {
                copy_from: None,
                norm: Some(cat),
                input: cat,
                output: region(p[level] + 2 * d[level], d[level - 1]),
                move_to: Some(p[level] as usize),
            };
            level -= 1;
        }
        let cat = region(0, 2 * d[0]);
        let output = region(2 * d[0], out);
        stages[2 * levels - 1] = StagePlan {
            copy_from: None,
            norm: Some(cat),
            input: cat,
            output,
            move_to: None,
        };
        Ok(Plan {
            shapes,
            stages,
            input,
            output,
            arena_bytes: peak as usize,
        })
    }

    /// The validated stage shapes.
    pub const fn shapes(&self) -> &Shapes {
        &self.shapes
    }

    /// The per-stage steps, in execution order.
    pub const fn stages(&self) -> &[StagePlan] {
        self.stages.split_at(self.shapes.len()).0
    }

    /// Where the image is copied (as int8) before the first stage.
    pub const fn input(&self) -> Region {
        self.input
    }

    /// Where the last stage writes its pre-`tanh` output.
    pub const fn output(&self) -> Region {
        self.output
    }

    /// Bytes of arena the run needs (the peak of live activations).
    pub const fn arena_bytes(&self) -> usize {
        self.arena_bytes
    }
}

/// A region from 64-bit offsets already checked against [`LIMIT`].
const fn region(offset: u64, len: u64) -> Region {
    Region {
        offset: offset as usize,
        len: len as usize,
    }
}

/// Peak arena bytes of a configuration (see [`Plan`]).
///
/// # Errors
/// The configuration's [`ConfigError`].
pub const fn arena_bytes(config: &UNetConfig) -> Result<usize, ConfigError> {
    match Plan::new(config) {
        Ok(p) => Ok(p.arena_bytes),
        Err(e) => Err(e),
    }
}

/// Bytes of int8 convolution weights of a configuration (the bulk of the
/// flash; the whole blob is [`crate::format::blob_bytes`]).
///
/// # Errors
/// The configuration's [`ConfigError`].
pub const fn weight_bytes(config: &UNetConfig) -> Result<usize, ConfigError> {
    match config.weight_count() {
        Ok(n) if n <= LIMIT => Ok(n as usize),
        Ok(_) => Err(ConfigError::TooLarge),
        Err(e) => Err(e),
    }
}

/// Flash and RAM footprint of a configuration, printable.
///
/// ```
/// use cat_int8::{plan::MemoryReport, UNetConfig};
/// let r = MemoryReport::new(&UNetConfig::micro()).unwrap();
/// assert_eq!(r.arena_bytes, 73_728);
/// println!("{r}");
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct MemoryReport {
    /// The configuration.
    pub config: UNetConfig,
    /// Float parameters (weights, biases, norm scales and shifts).
    pub parameters: u64,
    /// Multiply-accumulates per inference.
    pub macs: u64,
    /// int8 weight bytes.
    pub weight_bytes: usize,
    /// Whole int8 blob bytes (flash).
    pub blob_bytes: usize,
    /// Activation arena bytes (RAM).
    pub arena_bytes: usize,
    /// Input image bytes (u8, caller's buffer).
    pub input_bytes: usize,
    /// Output image bytes (u8, caller's buffer).
    pub output_bytes: usize,
}

impl MemoryReport {
    /// Computes the report.
    ///
    /// # Errors
    /// The configuration's [`ConfigError`].
    pub const fn new(config: &UNetConfig) -> Result<Self, ConfigError> {
        Ok(Self {
            config: *config,
            parameters: tri!(config.parameter_count()),
            macs: tri!(config.macs()),
            weight_bytes: tri!(weight_bytes(config)),
            blob_bytes: tri!(crate::format::blob_bytes(config)),
            arena_bytes: tri!(arena_bytes(config)),
            input_bytes: config.input_len(),
            output_bytes: config.output_len(),
        })
    }
}

impl core::fmt::Display for MemoryReport {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let c = &self.config;
        write!(
            f,
            "{} levels, {} features (cap {}), {} -> {} channels, {} x {}: {} parameters, \
             {:.1} M MACs; flash {} B ({} B weights); RAM {} B arena + {} B input + {} B output",
            c.levels,
            c.base_features,
            c.feature_cap,
            c.in_channels,
            c.out_channels,
            c.height,
            c.width,
            self.parameters,
            self.macs as f64 / 1e6,
            self.blob_bytes,
            self.weight_bytes,
            self.arena_bytes,
            self.input_bytes,
            self.output_bytes
        )
    }
}
