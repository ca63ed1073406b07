//! The U-Net configuration and every shape it implies.
//!
//! A [`UNetConfig`] names the network: how many down-sampling levels, how many
//! features, the image size. [`UNetConfig::shapes`] turns it into the list of
//! *stages* the network executes, in order, with every tensor shape; it is a
//! `const fn`, so shapes, MAC counts and buffer sizes can be computed at build
//! time (`const ARENA: usize = ...`).
//!
//! # The network
//!
//! The CAT network is the paper's pix2pix-style U-Net (the generator of its reference
//! implementation, in the pre-activation order described here).
//! With `L = levels` and `f(i) = min(base_features * 2^i, feature_cap)`:
//!
//! * down stage `i` (`0 <= i < L`) produces `d_i` with `f(i)` channels at half the
//!   resolution of its input. Stage 0 is a bare convolution of the image; deeper
//!   stages first apply instance normalisation (affine) and LeakyReLU(0.2) to
//!   `d_(i-1)` ("pre-activation" order). The innermost stage (`i = L - 1`) uses
//!   the configured innermost kernel, every other one a 4 x 4 kernel; all use
//!   stride 2 and padding 1.
//! * up stage for level `i` (`i = L - 1` down to `0`) normalises (affine) and
//!   applies ReLU to its input, then a transposed convolution (same kernel as
//!   down level `i`, stride 2, padding 1) restores the resolution of level `i`'s
//!   input. Its input is `d_(L-1)` for the innermost level and otherwise the skip
//!   concatenation `[d_i, u_(i+1)]` (channels of `d_i` first), so it has
//!   `2 f(i)` channels. Up level 0 outputs `out_channels` channels, followed by
//!   `tanh`; the others output `f(i - 1)` channels (`u_i`). The image is
//!   `tanh(z) * 0.5 + 0.5`, or with a residual output
//!   ([`UNetConfig::residual`]) the input plus the correction `tanh(z)`,
//!   clamped to `[0, 1]`.
//!
//! Stage `s` of the execution order is down stage `s` for `s < L` and up level
//! `2L - 1 - s` otherwise. Every file format in this crate stores stages in this
//! order.

/// Most down-sampling levels a configuration may have.
pub const MAX_LEVELS: usize = 10;
/// Most stages a network may have (a down and an up stage per level).
pub const MAX_STAGES: usize = 2 * MAX_LEVELS;
/// Most features (channels) of a level. Together with [`MAX_INNER_KERNEL`] it
/// bounds every int32 accumulator (see [`crate::kernels`]).
pub const MAX_FEATURES: u16 = 1024;
/// Most channels of the input or output image.
pub const MAX_IMAGE_CHANNELS: u8 = 4;
/// Largest image height or width, in pixels.
pub const MAX_SIDE: u16 = 4096;
/// Largest innermost kernel side.
pub const MAX_INNER_KERNEL: u8 = 4;
/// Largest tensor, buffer or blob size in bytes (`2^31 - 1`).
pub const LIMIT: u64 = (1 << 31) - 1;
/// Kernel side of every stage but the innermost.
pub const KERNEL: usize = 4;
/// Stride of every (transposed) convolution.
pub const STRIDE: usize = 2;
/// Zero padding of every (transposed) convolution, on each side.
pub const PADDING: usize = 1;

/// Evaluates a `Result` inside a `const fn`, returning its error early (`?` is
/// not available in `const fn`).
macro_rules! tri {
    ($e:expr) => {
        match $e {
            Ok(v) => v,
            Err(e) => return Err(e),
        }
    };
}
pub(crate) use tri;

/// Configuration of the CAT U-Net.
///
/// Every field is validated by [`UNetConfig::shapes`]; a configuration that
/// fails validation cannot be run, stored or planned.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
#[non_exhaustive]
pub struct UNetConfig {
    /// Number of down-sampling levels `L` (2 to [`MAX_LEVELS`]); the network has
    /// `2L` stages.
    pub levels: u8,
    /// Features of the first level (`ngf`); each deeper level doubles them.
    pub base_features: u16,
    /// Upper bound on the features of any level (at most [`MAX_FEATURES`]).
    pub feature_cap: u16,
    /// Channels of the input image (1 gray, 3 RGB; at most [`MAX_IMAGE_CHANNELS`]).
    pub in_channels: u8,
    /// Channels of the output image (at most [`MAX_IMAGE_CHANNELS`]).
    pub out_channels: u8,
    /// Input (and output) image height, pixels.
    pub height: u16,
    /// Input (and output) image width, pixels.
    pub width: u16,
    /// Kernel of the innermost stage, `(rows, cols)`, each 1 to
    /// [`MAX_INNER_KERNEL`]. The paper's 3 x 4 input at the innermost level
    /// needs `(3, 4)` so that the transposed convolution restores 3 rows.
    pub innermost_kernel: (u8, u8),
    /// Residual output: the network predicts a correction of its input, and
    /// the output is `clamp(x + tanh(z), 0, 1)` for the input `x` in `[0, 1]`
    /// instead of `clamp(tanh(z) * 0.5 + 0.5, 0, 1)`. Where the input needs no
    /// change (`z = 0`) the image passes through unchanged. Needs
    /// `in_channels == out_channels`. `false` in [`UNetConfig::paper`] and
    /// [`UNetConfig::micro`] and in every file without the flag.
    pub residual: bool,
}

impl Default for UNetConfig {
    /// The paper's configuration, [`UNetConfig::paper`].
    fn default() -> Self {
        Self::paper()
    }
}

impl UNetConfig {
    /// The paper's network: 7 levels, 64 features capped at 512, RGB to RGB,
    /// 192 x 256 pixels, innermost kernel (3, 4); about 39.7 M parameters and a
    /// 512 x 2 x 2 bottleneck.
    pub const fn paper() -> Self {
        Self {
            levels: 7,
            base_features: 64,
            feature_cap: 512,
            in_channels: 3,
            out_channels: 3,
            height: 192,
            width: 256,
            innermost_kernel: (3, 4),
            residual: false,
        }
    }

    /// A microcontroller-sized network: 6 levels, 8 features capped at 64, gray to
    /// gray, 96 x 128 pixels, innermost kernel (3, 4).
    ///
    /// It is the paper's network at half resolution with one level less and an
    /// eighth of the features, so it keeps the paper's 3 x 4 -> 2 x 2 innermost
    /// shape. Its numbers (checked by the tests): 16.06 M MACs per frame,
    /// 425 985 float parameters, 424 320 int8 weights (a 435 172-byte blob)
    /// and a 73 728-byte (72 KiB) activation arena.
    pub const fn micro() -> Self {
        Self {
            levels: 6,
            base_features: 8,
            feature_cap: 64,
            in_channels: 1,
            out_channels: 1,
            height: 96,
            width: 128,
            innermost_kernel: (3, 4),
            residual: false,
        }
    }

    /// Features of level `level`: `min(base_features * 2^level, feature_cap)`.
    pub const fn features(&self, level: usize) -> usize {
        let mut f = self.base_features as usize;
        let cap = self.feature_cap as usize;
        let mut i = 0;
        while i < level && f < cap {
            f *= 2;
            i += 1;
        }
        if f > cap {
            cap
        } else {
            f
        }
    }

    /// Number of stages, `2 * levels`.
    pub const fn stage_count(&self) -> usize {
        2 * self.levels as usize
    }

    /// Checks the configuration; `Ok` exactly when [`UNetConfig::shapes`] is.
    ///
    /// # Errors
    /// See [`UNetConfig::shapes`].
    pub const fn validate(&self) -> Result<(), ConfigError> {
        match self.shapes() {
            Ok(_) => Ok(()),
            Err(e) => Err(e),
        }
    }

    /// Validates the configuration and lists its stages in execution order.
    ///
    /// # Errors
    /// A [`ConfigError`] naming the first field out of range, or the level and
    /// dimension at which a stride-2 convolution cannot be undone exactly by the
    /// transposed convolution: the down size `m = (n + 2 - k) / 2 + 1` must map
    /// back to `2 (m - 1) - 2 + k = n` (so a 4 x 4 kernel needs an even `n`).
    pub const fn shapes(&self) -> Result<Shapes, ConfigError> {
        let levels = self.levels as usize;
        if self.levels < 2 || levels > MAX_LEVELS {
            return Err(ConfigError::Levels(self.levels));
        }
        if self.base_features == 0
            || self.feature_cap < self.base_features
            || self.feature_cap > MAX_FEATURES
        {
            return Err(ConfigError::Features {
                base: self.base_features,
                cap: self.feature_cap,
            });
        }
        if self.in_channels == 0
            || self.in_channels > MAX_IMAGE_CHANNELS
            || self.out_channels == 0
            || self.out_channels > MAX_IMAGE_CHANNELS
        {
            return Err(ConfigError::Channels {
                input: self.in_channels,
                output: self.out_channels,
            });
        }
        if self.residual && self.in_channels != self.out_channels {
            return Err(ConfigError::Residual {
                input: self.in_channels,
                output: self.out_channels,
            });
        }
        if self.height == 0 || self.width == 0 || self.height > MAX_SIDE || self.width > MAX_SIDE {
            return Err(ConfigError::Size {
                height: self.height,
                width: self.width,
            });
        }
        let (kr, kc) = self.innermost_kernel;
        if kr == 0 || kc == 0 || kr > MAX_INNER_KERNEL || kc > MAX_INNER_KERNEL {
            return Err(ConfigError::InnermostKernel(self.innermost_kernel));
        }

        // Spatial size of the input of each level (index L is the bottleneck).
        let mut rows = [0usize; MAX_LEVELS + 1];
        let mut cols = [0usize; MAX_LEVELS + 1];
        rows[0] = self.height as usize;
        cols[0] = self.width as usize;
        let mut i = 0;
        while i < levels {
            let (kh, kw) = self.kernel(i);
            rows[i + 1] = tri!(down_size(rows[i], kh, i, "height"));
            cols[i + 1] = tri!(down_size(cols[i], kw, i, "width"));
            i += 1;
        }

        let mut shapes = Shapes {
            stages: [StageShape::EMPTY; MAX_STAGES],
            count: 2 * levels,
        };
        let mut i = 0;
        while i < levels {
            let f = self.features(i);
            let in_ch = if i == 0 {
                self.in_channels as usize
            } else {
                self.features(i - 1)
            };
            let norm = if i == 0 {
                None
            } else {
                Some(NormShape {
                    channels: in_ch,
                    split: in_ch,
                    pixels: rows[i] * cols[i],
                    activation: Activation::LeakyRelu,
                })
            };
            shapes.stages[i] = StageShape {
                kind: StageKind::Down,
                level: i as u8,
                norm,
                in_channels: in_ch,
                in_height: rows[i],
                in_width: cols[i],
                out_channels: f,
                out_height: rows[i + 1],
                out_width: cols[i + 1],
                kernel: self.kernel(i),
            };
            let up_in = if i == levels - 1 { f } else { 2 * f };
            let up_out = if i == 0 {
                self.out_channels as usize
            } else {
                self.features(i - 1)
            };
            shapes.stages[2 * levels - 1 - i] = StageShape {
                kind: StageKind::Up,
                level: i as u8,
                norm: Some(NormShape {
                    channels: up_in,
                    split: f,
                    pixels: rows[i + 1] * cols[i + 1],
                    activation: Activation::Relu,
                }),
                in_channels: up_in,
                in_height: rows[i + 1],
                in_width: cols[i + 1],
                out_channels: up_out,
                out_height: rows[i],
                out_width: cols[i],
                kernel: self.kernel(i),
            };
            i += 1;
        }
        // Every tensor must be addressable with 31 bits on any target, so that
        // the `usize` arithmetic on shapes can never overflow (32-bit MCUs).
        let mut s = 0;
        while s < shapes.count {
            let st = &shapes.stages[s];
            let input = st.in_channels as u64 * st.in_height as u64 * st.in_width as u64;
            let output = st.out_channels as u64 * st.out_height as u64 * st.out_width as u64;
            let weights = st.out_channels as u64
                * st.in_channels as u64
                * st.kernel.0 as u64
                * st.kernel.1 as u64;
            if input > LIMIT || output > LIMIT || weights > LIMIT {
                return Err(ConfigError::TooLarge);
            }
            s += 1;
        }
        Ok(shapes)
    }

    /// Kernel `(rows, cols)` of level `level`'s down and up stages.
    pub const fn kernel(&self, level: usize) -> (usize, usize) {
        if level + 1 == self.levels as usize {
            (
                self.innermost_kernel.0 as usize,
                self.innermost_kernel.1 as usize,
            )
        } else {
            (KERNEL, KERNEL)
        }
    }

    /// Number of float parameters: weights, biases and the affine
    /// normalisations' scales and shifts (the paper's network has 39 741 443).
    ///
    /// # Errors
    /// The configuration's [`ConfigError`].
    pub const fn parameter_count(&self) -> Result<u64, ConfigError> {
        let shapes = tri!(self.shapes());
        let mut total = 0u64;
        let mut s = 0;
        while s < shapes.count {
            total += shapes.stages[s].parameters();
            s += 1;
        }
        Ok(total)
    }

    /// Number of convolution weights (the int8 weights of a blob).
    ///
    /// # Errors
    /// The configuration's [`ConfigError`].
    pub const fn weight_count(&self) -> Result<u64, ConfigError> {
        let shapes = tri!(self.shapes());
        let mut total = 0u64;
        let mut s = 0;
        while s < shapes.count {
            total += shapes.stages[s].weight_len() as u64;
            s += 1;
        }
        Ok(total)
    }

    /// Multiply-accumulates of one inference, counting only taps that fall
    /// inside the input (padding taps are skipped by every kernel).
    ///
    /// # Errors
    /// The configuration's [`ConfigError`].
    pub const fn macs(&self) -> Result<u64, ConfigError> {
        let shapes = tri!(self.shapes());
        let mut total = 0u64;
        let mut s = 0;
        while s < shapes.count {
            total += shapes.stages[s].macs();
            s += 1;
        }
        Ok(total)
    }

    /// Number of input bytes (u8 pixels, planar CHW).
    pub const fn input_len(&self) -> usize {
        self.in_channels as usize * self.height as usize * self.width as usize
    }

    /// Number of output bytes (u8 pixels, planar CHW).
    pub const fn output_len(&self) -> usize {
        self.out_channels as usize * self.height as usize * self.width as usize
    }
}

/// Output size of a stride-2, pad-1 convolution with kernel `k` on `n` pixels,
/// provided the transposed convolution maps it back to exactly `n`.
const fn down_size(
    n: usize,
    k: usize,
    level: usize,
    dimension: &'static str,
) -> Result<usize, ConfigError> {
    let err = ConfigError::NotReconstructible {
        level: level as u8,
        dimension,
        size: n,
        kernel: k,
    };
    if n + 2 * PADDING < k {
        return Err(err);
    }
    let out = (n + 2 * PADDING - k) / STRIDE + 1;
    // Transposed convolution output: (out - 1) * stride - 2 * pad + k.
    if (out - 1) * STRIDE + k != n + 2 * PADDING {
        return Err(err);
    }
    Ok(out)
}

/// Activation applied after an instance normalisation.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Activation {
    /// LeakyReLU with slope 0.2 for negative inputs (down path).
    LeakyRelu,
    /// ReLU (up path).
    Relu,
}

/// Whether a stage is a strided convolution or a transposed convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum StageKind {
    /// Down path: (norm, LeakyReLU,) convolution, kernel 4 (or innermost), stride 2, pad 1.
    Down,
    /// Up path: norm, ReLU, transposed convolution, kernel 4 (or innermost), stride 2, pad 1.
    Up,
}

/// The instance normalisation (and activation) that precedes a convolution.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct NormShape {
    /// Channels normalised (the convolution's input channels).
    pub channels: usize,
    /// Channels of the first part: equal to `channels` for a single input, or
    /// the channels of the skip tensor `d_i` when the input is the concatenation
    /// `[d_i, u_(i+1)]`, whose two parts carry different quantization scales.
    pub split: usize,
    /// Pixels per channel (the statistics' population).
    pub pixels: usize,
    /// Activation applied after the affine normalisation.
    pub activation: Activation,
}

impl NormShape {
    /// 1 for a single input tensor, 2 for a skip concatenation.
    pub const fn parts(&self) -> usize {
        if self.split < self.channels {
            2
        } else {
            1
        }
    }
}

/// Shape of one stage: the optional normalisation and the (transposed)
/// convolution that follows it. Tensors are planar CHW.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct StageShape {
    /// Convolution or transposed convolution.
    pub kind: StageKind,
    /// Level of the U-Net this stage belongs to (0 = full resolution).
    pub level: u8,
    /// Normalisation and activation applied to the input first (`None` only for
    /// the first down stage).
    pub norm: Option<NormShape>,
    /// Input channels.
    pub in_channels: usize,
    /// Input rows.
    pub in_height: usize,
    /// Input columns.
    pub in_width: usize,
    /// Output channels.
    pub out_channels: usize,
    /// Output rows.
    pub out_height: usize,
    /// Output columns.
    pub out_width: usize,
    /// Kernel `(rows, cols)`.
    pub kernel: (usize, usize),
}

/// `Down 1x96x128 -> 8x48x64, 4x4`: kind, input and output (channels x rows x
/// columns), kernel.
impl core::fmt::Display for StageShape {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "{:?} {}x{}x{} -> {}x{}x{}, {}x{}",
            self.kind,
            self.in_channels,
            self.in_height,
            self.in_width,
            self.out_channels,
            self.out_height,
            self.out_width,
            self.kernel.0,
            self.kernel.1
        )
    }
}

impl StageShape {
    const EMPTY: StageShape = StageShape {
        kind: StageKind::Down,
        level: 0,
        norm: None,
        in_channels: 0,
        in_height: 0,
        in_width: 0,
        out_channels: 0,
        out_height: 0,
        out_width: 0,
        kernel: (0, 0),
    };

    /// Elements of the input tensor.
    pub const fn input_len(&self) -> usize {
        self.in_channels * self.in_height * self.in_width
    }

    /// Elements of the output tensor.
    pub const fn output_len(&self) -> usize {
        self.out_channels * self.out_height * self.out_width
    }

    /// Elements of the weight tensor.
    pub const fn weight_len(&self) -> usize {
        self.out_channels * self.in_channels * self.kernel.0 * self.kernel.1
    }

    /// Float parameters: weights, biases, and the normalisation's scale and shift.
    pub const fn parameters(&self) -> u64 {
        let norm = match self.norm {
            Some(n) => 2 * n.channels as u64,
            None => 0,
        };
        self.weight_len() as u64 + self.out_channels as u64 + norm
    }

    /// Multiply-accumulates actually executed (taps inside the input only).
    pub const fn macs(&self) -> u64 {
        let (rows, cols) = match self.kind {
            StageKind::Down => (
                conv_taps(self.in_height, self.out_height, self.kernel.0),
                conv_taps(self.in_width, self.out_width, self.kernel.1),
            ),
            StageKind::Up => (
                transposed_taps(self.in_height, self.out_height, self.kernel.0),
                transposed_taps(self.in_width, self.out_width, self.kernel.1),
            ),
        };
        (self.out_channels * self.in_channels) as u64 * rows * cols
    }
}

/// Sum over outputs of the taps of a stride-2 pad-1 convolution (one axis) that
/// land inside the input.
const fn conv_taps(n_in: usize, n_out: usize, k: usize) -> u64 {
    let mut total = 0u64;
    let mut o = 0;
    while o < n_out {
        let mut t = 0;
        while t < k {
            let i = (o * STRIDE + t) as isize - PADDING as isize;
            if i >= 0 && (i as usize) < n_in {
                total += 1;
            }
            t += 1;
        }
        o += 1;
    }
    total
}

/// Sum over outputs of the taps of a stride-2 pad-1 transposed convolution (one
/// axis) that come from an input element.
const fn transposed_taps(n_in: usize, n_out: usize, k: usize) -> u64 {
    let mut total = 0u64;
    let mut o = 0;
    while o < n_out {
        let mut t = 0;
        while t < k {
            let j = (o + PADDING) as isize - t as isize;
            if j >= 0 && j % STRIDE as isize == 0 && ((j as usize) / STRIDE) < n_in {
                total += 1;
            }
            t += 1;
        }
        o += 1;
    }
    total
}

/// The stages of a validated configuration, in execution order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shapes {
    stages: [StageShape; MAX_STAGES],
    count: usize,
}

impl Shapes {
    /// The stages, in execution order.
    pub const fn stages(&self) -> &[StageShape] {
        self.stages.split_at(self.count).0
    }

    /// Number of stages.
    pub const fn len(&self) -> usize {
        self.count
    }

    /// Always false: a valid network has at least four stages.
    pub const fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Stage `index` (execution order), if it exists.
    pub const fn get(&self, index: usize) -> Option<&StageShape> {
        if index < self.count {
            Some(&self.stages[index])
        } else {
            None
        }
    }
}

/// Why a [`UNetConfig`] is not valid.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum ConfigError {
    /// `levels` is outside `2..=MAX_LEVELS`.
    Levels(u8),
    /// `base_features` is 0, the cap is below it, or the cap exceeds [`MAX_FEATURES`].
    Features {
        /// Configured base features.
        base: u16,
        /// Configured feature cap.
        cap: u16,
    },
    /// An image channel count is 0 or above [`MAX_IMAGE_CHANNELS`].
    Channels {
        /// Configured input channels.
        input: u8,
        /// Configured output channels.
        output: u8,
    },
    /// A residual output ([`UNetConfig::residual`]) with different input and
    /// output channel counts.
    Residual {
        /// Configured input channels.
        input: u8,
        /// Configured output channels.
        output: u8,
    },
    /// The image is empty or a side exceeds [`MAX_SIDE`].
    Size {
        /// Configured height.
        height: u16,
        /// Configured width.
        width: u16,
    },
    /// The innermost kernel has a side of 0 or above [`MAX_INNER_KERNEL`].
    InnermostKernel((u8, u8)),
    /// At `level`, a stride-2 pad-1 convolution with `kernel` does not map
    /// `size` pixels to a size the transposed convolution maps back to `size`.
    NotReconstructible {
        /// Level whose input has the size.
        level: u8,
        /// `"height"` or `"width"`.
        dimension: &'static str,
        /// Input size at that level.
        size: usize,
        /// Kernel side along that dimension.
        kernel: usize,
    },
    /// A buffer or the blob would exceed 2^31 bytes.
    TooLarge,
}

impl core::fmt::Display for ConfigError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            ConfigError::Levels(l) => {
                write!(f, "levels must be 2 to {MAX_LEVELS}, not {l}")
            }
            ConfigError::Features { base, cap } => write!(
                f,
                "features must satisfy 1 <= base ({base}) <= cap ({cap}) <= {MAX_FEATURES}"
            ),
            ConfigError::Channels { input, output } => write!(
                f,
                "image channels must be 1 to {MAX_IMAGE_CHANNELS} (input {input}, output {output})"
            ),
            ConfigError::Residual { input, output } => write!(
                f,
                "a residual output adds the input to the correction, so it needs as many \
                 output channels as input channels (input {input}, output {output})"
            ),
            ConfigError::Size { height, width } => write!(
                f,
                "image size {height} x {width} must be 1 to {MAX_SIDE} pixels per side"
            ),
            ConfigError::InnermostKernel((r, c)) => write!(
                f,
                "innermost kernel {r} x {c} must be 1 to {MAX_INNER_KERNEL} per side"
            ),
            ConfigError::NotReconstructible {
                level,
                dimension,
                size,
                kernel,
            } => write!(
                f,
                "level {level} input {dimension} {size} cannot be halved by a stride-2 pad-1 \
                 kernel of size {kernel} and restored exactly by the transposed convolution \
                 (kernel 4 needs an even size; choose the image size or the innermost kernel)"
            ),
            ConfigError::TooLarge => {
                write!(f, "network buffers or blob would exceed 2^31 bytes")
            }
        }
    }
}

impl core::error::Error for ConfigError {}
