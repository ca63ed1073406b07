//! The int8 model blob (`.cat8`) and its checked, zero-copy view [`Model`].
//!
//! The byte layout is documented field by field in `docs/model-format.md`.
//! In short: a 48-byte header (magic `CAT8`, version, lengths, the
//! configuration), a 48-byte table entry per stage, then for each stage its
//! normalisation section, its convolution parameter section and its int8
//! weights, then the output table and a CRC-32 of everything before it. The
//! output table is the 256-byte `tanh` table, or for a residual model
//! ([`UNetConfig::residual`], a flag of the configuration block) 256 `i16`
//! corrections added to the input pixels ([`OutputTable`]). All numbers are little-endian; every section starts at a multiple of 16
//! bytes from the start of the blob.
//!
//! # Checked view
//!
//! [`Model::parse`] checks the whole blob once: magic, version, length, CRC,
//! the configuration, every table entry against the shapes the configuration
//! implies, zero padding between the sections, and the range of every
//! parameter the kernels rely on (shifts, bias magnitudes, epsilons, exponents). Nothing is copied: the [`Model`]
//! borrows the bytes, so firmware can parse an `include_bytes!` blob in place.
//! Once a blob is accepted, running it cannot fail or panic on the blob's
//! account; only the caller's buffers are checked by [`crate::run::run`].
//! Multi-byte fields are decoded with `from_le_bytes`, so the blob needs no
//! particular alignment.

use crate::config::{
    tri, Activation, ConfigError, StageKind, StageShape, UNetConfig, LIMIT, MAX_STAGES,
};
use crate::crc32;
use crate::fixed::Epsilon;
use crate::kernels::{ConvLayer, NormLayer};
use crate::plan::{Plan, Region};

/// First four bytes of an int8 blob.
pub const MAGIC: [u8; 4] = *b"CAT8";
/// The blob version this crate reads and writes.
pub const VERSION: u16 = 1;
/// Bytes of the header.
pub const HEADER_LEN: usize = 48;
/// Bytes of one stage table entry.
pub const ENTRY_LEN: usize = 48;
/// Alignment of every section, bytes.
pub const ALIGN: usize = 16;
/// Bytes of the `tanh` table.
pub const TANH_LEN: usize = 256;
/// Bytes of the correction table of a residual model (256 `i16`).
pub const CORRECTION_LEN: usize = 512;
/// Largest `|correction|` of a residual model's correction table: a correction
/// moves a pixel at most across the whole u8 range.
pub const MAX_CORRECTION: i16 = 255;
/// Bit of configuration byte 5 (the flags) marking a residual output.
pub const FLAG_RESIDUAL: u8 = 1;
/// Bytes of the configuration block (shared with the float format).
pub const CONFIG_LEN: usize = 16;
/// Bytes before the per-channel arrays of a normalisation section.
pub const NORM_HEADER_LEN: usize = 24;
/// Bytes before the per-channel arrays of a convolution parameter section.
pub const PARAMS_HEADER_LEN: usize = 8;
/// Largest `|bias|` and `|beta|` accepted (keeps every accumulator in `i32`).
pub const MAX_BIAS: i32 = 1 << 30;
/// Largest `|gamma exponent|` accepted.
pub const MAX_GAMMA_EXPONENT: i32 = 64;
/// Largest convolution right shift accepted.
pub const MAX_SHIFT: u8 = 63;

/// Why a blob (int8 or float) was rejected.
#[derive(Clone, Copy, Debug, PartialEq)]
#[non_exhaustive]
pub enum FormatError {
    /// The data ends before `needed` bytes (`found` present).
    Truncated {
        /// Bytes needed to go on.
        needed: usize,
        /// Bytes present.
        found: usize,
    },
    /// The first four bytes are not the format's magic.
    BadMagic {
        /// The bytes found.
        found: [u8; 4],
    },
    /// The version is not the one this crate reads.
    UnsupportedVersion {
        /// The version found.
        found: u16,
    },
    /// There are bytes after the declared end.
    TrailingBytes {
        /// Declared total length.
        declared: usize,
        /// Bytes present.
        found: usize,
    },
    /// The CRC-32 at the end does not match the contents.
    CrcMismatch {
        /// CRC stored in the blob.
        stored: u32,
        /// CRC of the contents.
        computed: u32,
    },
    /// The configuration is invalid.
    Config(ConfigError),
    /// A header field disagrees with the configuration or the format.
    Inconsistent(&'static str),
    /// A stage's table entry or parameter is wrong.
    BadStage {
        /// Stage, in execution order.
        stage: usize,
        /// What is wrong.
        what: &'static str,
    },
}

impl core::fmt::Display for FormatError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match *self {
            FormatError::Truncated { needed, found } => {
                write!(f, "truncated: {found} bytes, at least {needed} needed")
            }
            FormatError::BadMagic { found } => write!(f, "not a CAT model (magic {found:02x?})"),
            FormatError::UnsupportedVersion { found } => {
                write!(f, "unsupported format version {found}")
            }
            FormatError::TrailingBytes { declared, found } => write!(
                f,
                "{found} bytes but the header declares {declared}: trailing data"
            ),
            FormatError::CrcMismatch { stored, computed } => write!(
                f,
                "corrupted: CRC-32 is {computed:08x}, the file says {stored:08x}"
            ),
            FormatError::Config(e) => write!(f, "invalid configuration: {e}"),
            FormatError::Inconsistent(what) => write!(f, "inconsistent header: {what}"),
            FormatError::BadStage { stage, what } => write!(f, "stage {stage}: {what}"),
        }
    }
}

impl core::error::Error for FormatError {}

impl From<ConfigError> for FormatError {
    fn from(e: ConfigError) -> Self {
        FormatError::Config(e)
    }
}

/// Where the sections of one stage lie in the blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct StageSections {
    /// Normalisation section (absent for stage 0).
    pub norm: Option<Region>,
    /// Convolution parameter section.
    pub params: Region,
    /// int8 weights.
    pub weights: Region,
}

/// The canonical section layout of a configuration's blob.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BlobLayout {
    stages: [StageSections; MAX_STAGES],
    count: usize,
    tanh: Region,
    total: usize,
}

impl BlobLayout {
    /// Sections of each stage, in execution order.
    pub const fn stages(&self) -> &[StageSections] {
        self.stages.split_at(self.count).0
    }

    /// The output table: the `tanh` table ([`TANH_LEN`] bytes) or, for a
    /// residual model, the correction table ([`CORRECTION_LEN`] bytes).
    pub const fn tanh(&self) -> Region {
        self.tanh
    }

    /// Total blob length, CRC included.
    pub const fn total(&self) -> usize {
        self.total
    }
}

const fn align(x: u64) -> u64 {
    x.div_ceil(ALIGN as u64) * ALIGN as u64
}

/// Length of a normalisation section with `channels` channels.
pub const fn norm_section_len(channels: usize) -> usize {
    NORM_HEADER_LEN + 9 * channels
}

/// Length of a convolution parameter section with `out_channels` channels.
pub const fn params_section_len(out_channels: usize) -> usize {
    PARAMS_HEADER_LEN + 9 * out_channels
}

/// Computes the section layout of `config`'s blob.
///
/// # Errors
/// The configuration's [`ConfigError`], or [`ConfigError::TooLarge`] when the
/// blob would exceed 2^31 bytes.
pub const fn blob_layout(config: &UNetConfig) -> Result<BlobLayout, ConfigError> {
    let shapes = tri!(config.shapes());
    let empty = Region { offset: 0, len: 0 };
    let mut stages = [StageSections {
        norm: None,
        params: empty,
        weights: empty,
    }; MAX_STAGES];
    let count = shapes.len();
    let mut off = align((HEADER_LEN + ENTRY_LEN * count) as u64);
    let mut s = 0;
    while s < count {
        let st = shapes.stages()[s];
        let norm = match st.norm {
            Some(n) => {
                let len = norm_section_len(n.channels) as u64;
                let r = Region {
                    offset: off as usize,
                    len: len as usize,
                };
                off = align(off + len);
                Some(r)
            }
            None => None,
        };
        let plen = params_section_len(st.out_channels) as u64;
        let params = Region {
            offset: off as usize,
            len: plen as usize,
        };
        off = align(off + plen);
        let wlen = st.weight_len() as u64;
        let weights = Region {
            offset: off as usize,
            len: wlen as usize,
        };
        off = align(off + wlen);
        if off > LIMIT {
            return Err(ConfigError::TooLarge);
        }
        stages[s] = StageSections {
            norm,
            params,
            weights,
        };
        s += 1;
    }
    let table_len = output_table_len(config);
    let tanh = Region {
        offset: off as usize,
        len: table_len,
    };
    let total = off + table_len as u64 + 4;
    if total > LIMIT {
        return Err(ConfigError::TooLarge);
    }
    Ok(BlobLayout {
        stages,
        count,
        tanh,
        total: total as usize,
    })
}

/// Bytes of the output table of `config`'s blob: [`CORRECTION_LEN`] for a
/// residual output, else [`TANH_LEN`].
pub const fn output_table_len(config: &UNetConfig) -> usize {
    if config.residual {
        CORRECTION_LEN
    } else {
        TANH_LEN
    }
}

/// Total bytes of a configuration's int8 blob (its flash footprint).
///
/// # Errors
/// The configuration's [`ConfigError`].
pub const fn blob_bytes(config: &UNetConfig) -> Result<usize, ConfigError> {
    match blob_layout(config) {
        Ok(l) => Ok(l.total),
        Err(e) => Err(e),
    }
}

/// Encodes the 16-byte configuration block shared by both formats.
pub fn encode_config(config: &UNetConfig) -> [u8; CONFIG_LEN] {
    let mut b = [0u8; CONFIG_LEN];
    b[0] = config.levels;
    b[1] = config.in_channels;
    b[2] = config.out_channels;
    b[3] = config.innermost_kernel.0;
    b[4] = config.innermost_kernel.1;
    b[5] = if config.residual { FLAG_RESIDUAL } else { 0 };
    b[8..10].copy_from_slice(&config.base_features.to_le_bytes());
    b[10..12].copy_from_slice(&config.feature_cap.to_le_bytes());
    b[12..14].copy_from_slice(&config.height.to_le_bytes());
    b[14..16].copy_from_slice(&config.width.to_le_bytes());
    b
}

/// Decodes a configuration block (not validated yet).
///
/// # Errors
/// [`FormatError::Inconsistent`] when a reserved byte or an unknown flag bit
/// is not zero.
pub fn decode_config(b: &[u8; CONFIG_LEN]) -> Result<UNetConfig, FormatError> {
    if b[5] & !FLAG_RESIDUAL != 0 {
        return Err(FormatError::Inconsistent("unknown configuration flags"));
    }
    if b[6..8] != [0, 0] {
        return Err(FormatError::Inconsistent("configuration reserved bytes"));
    }
    let mut c = UNetConfig::paper();
    c.levels = b[0];
    c.in_channels = b[1];
    c.out_channels = b[2];
    c.innermost_kernel = (b[3], b[4]);
    c.base_features = u16_at(b, 8);
    c.feature_cap = u16_at(b, 10);
    c.height = u16_at(b, 12);
    c.width = u16_at(b, 14);
    c.residual = b[5] & FLAG_RESIDUAL != 0;
    Ok(c)
}

pub(crate) fn u16_at(b: &[u8], i: usize) -> u16 {
    u16::from_le_bytes([b[i], b[i + 1]])
}

pub(crate) fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

/// Checks the envelope shared by both formats: magic (bytes 0..4), version
/// (4..6), declared total length (8..12, CRC included) and the CRC-32 in the
/// last four bytes. Returns the blob.
///
/// # Errors
/// [`FormatError::Truncated`], [`FormatError::BadMagic`],
/// [`FormatError::UnsupportedVersion`], [`FormatError::TrailingBytes`],
/// [`FormatError::CrcMismatch`], in that order of checking.
pub fn check_envelope(
    blob: &[u8],
    magic: [u8; 4],
    version: u16,
    header_len: usize,
) -> Result<(), FormatError> {
    let found = blob.len();
    if found < 4 {
        return Err(FormatError::Truncated { needed: 4, found });
    }
    if blob[0..4] != magic {
        return Err(FormatError::BadMagic {
            found: [blob[0], blob[1], blob[2], blob[3]],
        });
    }
    if found < 6 {
        return Err(FormatError::Truncated { needed: 6, found });
    }
    let v = u16_at(blob, 4);
    if v != version {
        return Err(FormatError::UnsupportedVersion { found: v });
    }
    if found < header_len {
        return Err(FormatError::Truncated {
            needed: header_len,
            found,
        });
    }
    let declared = u32_at(blob, 8) as usize;
    if declared < header_len + 4 {
        return Err(FormatError::Inconsistent(
            "declared length is below the header's",
        ));
    }
    if found < declared {
        return Err(FormatError::Truncated {
            needed: declared,
            found,
        });
    }
    if found > declared {
        return Err(FormatError::TrailingBytes { declared, found });
    }
    let stored = u32_at(blob, declared - 4);
    let computed = crc32(&blob[..declared - 4]);
    if stored != computed {
        return Err(FormatError::CrcMismatch { stored, computed });
    }
    Ok(())
}

/// The canonical table entry of a stage.
fn table_entry(shape: &StageShape, sections: &StageSections) -> [u8; ENTRY_LEN] {
    let mut e = [0u8; ENTRY_LEN];
    e[0] = match shape.kind {
        StageKind::Down => 0,
        StageKind::Up => 1,
    };
    let (act, parts, split) = match shape.norm {
        None => (0, 0, 0),
        Some(n) => (
            match n.activation {
                Activation::LeakyRelu => 1,
                Activation::Relu => 2,
            },
            n.parts() as u8,
            n.split as u16,
        ),
    };
    e[1] = act;
    e[2] = parts;
    e[3] = shape.kernel.0 as u8;
    e[4] = shape.kernel.1 as u8;
    e[5] = shape.level;
    let dims = [
        shape.in_channels,
        shape.in_height,
        shape.in_width,
        shape.out_channels,
        shape.out_height,
        shape.out_width,
    ];
    for (i, d) in dims.iter().enumerate() {
        e[8 + 2 * i..10 + 2 * i].copy_from_slice(&(*d as u16).to_le_bytes());
    }
    e[20..22].copy_from_slice(&split.to_le_bytes());
    let norm = sections.norm.unwrap_or(Region { offset: 0, len: 0 });
    let regions = [norm, sections.params, sections.weights];
    for (i, r) in regions.iter().enumerate() {
        e[24 + 8 * i..28 + 8 * i].copy_from_slice(&(r.offset as u32).to_le_bytes());
        e[28 + 8 * i..32 + 8 * i].copy_from_slice(&(r.len as u32).to_le_bytes());
    }
    e
}

/// The canonical header of a configuration's blob.
fn header(config: &UNetConfig, layout: &BlobLayout) -> [u8; HEADER_LEN] {
    let mut h = [0u8; HEADER_LEN];
    h[0..4].copy_from_slice(&MAGIC);
    h[4..6].copy_from_slice(&VERSION.to_le_bytes());
    h[6..8].copy_from_slice(&(HEADER_LEN as u16).to_le_bytes());
    h[8..12].copy_from_slice(&(layout.total as u32).to_le_bytes());
    h[12..14].copy_from_slice(&(layout.count as u16).to_le_bytes());
    h[14..16].copy_from_slice(&(ENTRY_LEN as u16).to_le_bytes());
    h[16..32].copy_from_slice(&encode_config(config));
    h[32..36].copy_from_slice(&(layout.tanh.offset as u32).to_le_bytes());
    h
}

/// A parsed, fully checked int8 model borrowing its blob.
#[derive(Clone, Copy, Debug)]
pub struct Model<'a> {
    blob: &'a [u8],
    config: UNetConfig,
    plan: Plan,
    layout: BlobLayout,
}

impl<'a> Model<'a> {
    /// Checks `blob` and returns a view of it (see the module documentation).
    ///
    /// # Errors
    /// The first problem found, as a [`FormatError`]: envelope errors first
    /// (truncation, magic, version, length, CRC), then the configuration,
    /// the header and table, then each stage's parameters.
    pub fn parse(blob: &'a [u8]) -> Result<Self, FormatError> {
        check_envelope(blob, MAGIC, VERSION, HEADER_LEN)?;
        if u16_at(blob, 6) as usize != HEADER_LEN {
            return Err(FormatError::Inconsistent("header length"));
        }
        let mut block = [0u8; CONFIG_LEN];
        block.copy_from_slice(&blob[16..32]);
        let config = decode_config(&block)?;
        let plan = Plan::new(&config)?;
        let layout = blob_layout(&config)?;
        if u16_at(blob, 12) as usize != layout.count {
            return Err(FormatError::Inconsistent(
                "stage count does not match the configuration",
            ));
        }
        if u16_at(blob, 14) as usize != ENTRY_LEN {
            return Err(FormatError::Inconsistent("stage table entry length"));
        }
        if u32_at(blob, 8) as usize != layout.total {
            return Err(FormatError::Inconsistent(
                "total length does not match the configuration",
            ));
        }
        if blob[..HEADER_LEN] != header(&config, &layout) {
            return Err(FormatError::Inconsistent(
                "tanh table offset or reserved header bytes",
            ));
        }
        for (s, (shape, sections)) in plan
            .shapes()
            .stages()
            .iter()
            .zip(layout.stages())
            .enumerate()
        {
            let at = HEADER_LEN + ENTRY_LEN * s;
            if blob[at..at + ENTRY_LEN] != table_entry(shape, sections) {
                return Err(FormatError::BadStage {
                    stage: s,
                    what: "table entry does not match the configuration",
                });
            }
        }
        let model = Model {
            blob,
            config,
            plan,
            layout,
        };
        for s in 0..layout.count {
            model.check_stage(s)?;
        }
        if let OutputTable::Residual(t) = model.output_table() {
            if (0..=255u8).any(|q| correction_at(t, q).unsigned_abs() > MAX_CORRECTION as u16) {
                return Err(FormatError::Inconsistent(
                    "a correction of the residual output table is outside [-255, 255]",
                ));
            }
        }
        Ok(model)
    }

    fn check_stage(&self, s: usize) -> Result<(), FormatError> {
        let bad = |what| Err(FormatError::BadStage { stage: s, what });
        let sections = self.layout.stages[s];
        // The padding before each section (and, for the last stage, before the tanh
        // table) is zero, so an accepted blob is the one canonical encoding of its model.
        let mut at = match s {
            0 => HEADER_LEN + ENTRY_LEN * self.layout.count,
            _ => self.layout.stages[s - 1].weights.end(),
        };
        let last = (s + 1 == self.layout.count).then_some(self.layout.tanh);
        for r in sections
            .norm
            .into_iter()
            .chain([sections.params, sections.weights])
            .chain(last)
        {
            if self.blob[at..r.offset].iter().any(|&b| b != 0) {
                return bad("padding bytes are not zero");
            }
            at = r.end();
        }
        if let Some(r) = sections.norm {
            let b = &self.blob[r.range()];
            if !valid_scale(f32_at(b, 0)) {
                return bad("normalisation output scale is not finite and positive");
            }
            if b[5..8] != [0, 0, 0] {
                return bad("normalisation reserved bytes");
            }
            let parts = match self.plan.shapes().stages()[s].norm {
                Some(n) => n.parts(),
                None => 1,
            };
            for part in 0..2 {
                let e = eps_at(b, part);
                let ok = if part < parts {
                    e.is_valid()
                } else {
                    e == Epsilon::default()
                };
                if !ok {
                    return bad("normalisation epsilon out of range");
                }
            }
            let layer = self.norm_at(s, r);
            for c in 0..layer.channels {
                let (_, exponent, beta) = layer.channel(c);
                if !(-MAX_GAMMA_EXPONENT..=MAX_GAMMA_EXPONENT).contains(&exponent) {
                    return bad("normalisation gamma exponent out of range");
                }
                if !(-MAX_BIAS..=MAX_BIAS).contains(&beta) {
                    return bad("normalisation beta out of range");
                }
            }
        }
        let b = &self.blob[sections.params.range()];
        if !valid_scale(f32_at(b, 0)) {
            return bad("convolution output scale is not finite and positive");
        }
        if b[5..8] != [0, 0, 0] {
            return bad("convolution reserved bytes");
        }
        let layer = self.conv_at(s);
        for o in 0..layer.shape.out_channels {
            let (multiplier, _) = layer.requant(o);
            if multiplier < 0 {
                return bad("negative requantization multiplier");
            }
            if layer.shift[o] > MAX_SHIFT {
                return bad("requantization shift above 63");
            }
            if !(-MAX_BIAS..=MAX_BIAS).contains(&layer.bias(o)) {
                return bad("bias out of range");
            }
        }
        Ok(())
    }

    /// The configuration.
    pub fn config(&self) -> UNetConfig {
        self.config
    }

    /// The arena plan (and the stage shapes).
    pub fn plan(&self) -> &Plan {
        &self.plan
    }

    /// The section layout.
    pub fn layout(&self) -> &BlobLayout {
        &self.layout
    }

    /// The whole blob.
    pub fn blob(&self) -> &'a [u8] {
        self.blob
    }

    /// Number of stages.
    pub fn stage_count(&self) -> usize {
        self.layout.count
    }

    /// Arena bytes [`crate::run::run`] needs.
    pub fn arena_bytes(&self) -> usize {
        self.plan.arena_bytes()
    }

    fn conv_at(&self, s: usize) -> ConvLayer<'a> {
        let sections = self.layout.stages[s];
        let shape = self.plan.shapes().stages()[s];
        let o = shape.out_channels;
        let p = &self.blob[sections.params.range()];
        let input_zero_point = match sections.norm {
            Some(r) => self.blob[r.offset + 4] as i8 as i32,
            None => 0,
        };
        ConvLayer {
            shape,
            input_zero_point,
            output_zero_point: p[4] as i8 as i32,
            weights: &self.blob[sections.weights.range()],
            bias: &p[PARAMS_HEADER_LEN..PARAMS_HEADER_LEN + 4 * o],
            multiplier: &p[PARAMS_HEADER_LEN + 4 * o..PARAMS_HEADER_LEN + 8 * o],
            shift: &p[PARAMS_HEADER_LEN + 8 * o..PARAMS_HEADER_LEN + 9 * o],
        }
    }

    fn norm_at(&self, s: usize, r: Region) -> NormLayer<'a> {
        let shape = self.plan.shapes().stages()[s];
        let (channels, split, pixels, activation) = match shape.norm {
            Some(n) => (n.channels, n.split, n.pixels, n.activation),
            None => (0, 0, 0, Activation::Relu),
        };
        let b = &self.blob[r.range()];
        let h = NORM_HEADER_LEN;
        NormLayer {
            channels,
            pixels,
            split,
            eps: [eps_at(b, 0), eps_at(b, 1)],
            activation,
            output_zero_point: b[4] as i8 as i32,
            gamma_multiplier: &b[h..h + 4 * channels],
            beta: &b[h + 4 * channels..h + 8 * channels],
            gamma_exponent: &b[h + 8 * channels..h + 9 * channels],
        }
    }

    /// The convolution of stage `s` (`None` past the last stage).
    pub fn conv_layer(&self, s: usize) -> Option<ConvLayer<'a>> {
        (s < self.layout.count).then(|| self.conv_at(s))
    }

    /// The normalisation of stage `s` (`None` for stage 0 and past the end).
    pub fn norm_layer(&self, s: usize) -> Option<NormLayer<'a>> {
        if s >= self.layout.count {
            return None;
        }
        self.layout.stages[s].norm.map(|r| self.norm_at(s, r))
    }

    /// Informational float quantization `(scale, zero point)` of stage `s`'s
    /// convolution output (`real = scale * (q - zero_point)`); the kernels
    /// never use the scale.
    pub fn conv_output_quant(&self, s: usize) -> Option<(f32, i32)> {
        let r = self.layout.stages().get(s)?.params;
        let b = &self.blob[r.range()];
        Some((f32_at(b, 0), b[4] as i8 as i32))
    }

    /// Informational float quantization of stage `s`'s normalisation output.
    pub fn norm_output_quant(&self, s: usize) -> Option<(f32, i32)> {
        let r = self.layout.stages().get(s)?.norm?;
        let b = &self.blob[r.range()];
        Some((f32_at(b, 0), b[4] as i8 as i32))
    }

    /// The bytes of the output table: for a model without residual output the
    /// 256-entry `tanh` table (the output pixel for each pre-`tanh` int8 value
    /// `q`, indexed by `q as u8`); for a residual model the 512-byte correction
    /// table ([`OutputTable::Residual`]).
    pub fn tanh_table(&self) -> &'a [u8] {
        &self.blob[self.layout.tanh.range()]
    }

    /// The output table, with what it means.
    pub fn output_table(&self) -> OutputTable<'a> {
        let t = self.tanh_table();
        if self.config.residual {
            OutputTable::Residual(t)
        } else {
            OutputTable::Tanh(t)
        }
    }
}

/// How the last stage's int8 output `q` (pre-`tanh`) becomes output pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum OutputTable<'a> {
    /// [`TANH_LEN`] bytes: entry `q as u8` is the output pixel,
    /// `round(255 * clamp(tanh(s (q - z)) * 0.5 + 0.5, 0, 1))`.
    Tanh(&'a [u8]),
    /// [`CORRECTION_LEN`] bytes, a residual output: entry `q as u8` is a
    /// little-endian `i16` correction `round(255 * tanh(s (q - z)))` in
    /// `[-255, 255]`, and the output pixel is `clamp(p + correction, 0, 255)`
    /// for the input pixel `p` at the same channel and position.
    Residual(&'a [u8]),
}

impl OutputTable<'_> {
    /// Writes the output pixels for the last stage's int8 output `pre` and
    /// the network's input pixels `input` (planar CHW; with a residual output
    /// input and output have the same channels). Stops at the shortest slice.
    pub fn apply(&self, input: &[u8], pre: &[u8], output: &mut [u8]) {
        match *self {
            OutputTable::Tanh(t) => {
                for (pixel, &q) in output.iter_mut().zip(pre) {
                    *pixel = t[q as usize];
                }
            }
            OutputTable::Residual(t) => {
                for ((pixel, &q), &p) in output.iter_mut().zip(pre).zip(input) {
                    *pixel = (p as i16 + correction_at(t, q)).clamp(0, 255) as u8;
                }
            }
        }
    }
}

/// Entry `q` of a correction table.
fn correction_at(table: &[u8], q: u8) -> i16 {
    let i = 2 * q as usize;
    i16::from_le_bytes([table[i], table[i + 1]])
}

/// The epsilon of part `part` in a normalisation section.
fn eps_at(b: &[u8], part: usize) -> Epsilon {
    Epsilon {
        mantissa: u32_at(b, 8 + 8 * part),
        exponent: u32_at(b, 12 + 8 * part) as i32,
    }
}

fn f32_at(b: &[u8], i: usize) -> f32 {
    f32::from_bits(u32_at(b, i))
}

fn valid_scale(s: f32) -> bool {
    s.is_finite() && s > 0.0
}

#[cfg(feature = "std")]
pub use encode::{OutputMap, QuantConv, QuantNorm, QuantStage, QuantizedModel};

#[cfg(feature = "std")]
mod encode {
    //! Owned int8 model and its encoder (host side).
    use super::*;
    use crate::kernels::read_i32;
    use std::vec::Vec;

    /// Normalisation parameters of one stage, owned.
    #[derive(Clone, Debug, PartialEq)]
    pub struct QuantNorm {
        /// Informational output scale.
        pub output_scale: f32,
        /// Output zero point.
        pub output_zero_point: i8,
        /// `E` per part (the second is zero for a single part).
        pub eps: [Epsilon; 2],
        /// Q0.31 mantissas of `gamma / output_scale`, one per channel.
        pub gamma_multiplier: Vec<i32>,
        /// Exponents of `gamma / output_scale`, one per channel.
        pub gamma_exponent: Vec<i8>,
        /// `beta / output_scale` with 16 fraction bits, one per channel.
        pub beta: Vec<i32>,
    }

    /// Convolution parameters of one stage, owned.
    #[derive(Clone, Debug, PartialEq)]
    pub struct QuantConv {
        /// Informational output scale.
        pub output_scale: f32,
        /// Output zero point.
        pub output_zero_point: i8,
        /// Biases in accumulator units.
        pub bias: Vec<i32>,
        /// Requantization multipliers.
        pub multiplier: Vec<i32>,
        /// Requantization right shifts.
        pub shift: Vec<u8>,
        /// int8 weights `[out][in][rows][cols]`.
        pub weights: Vec<i8>,
    }

    /// One stage, owned.
    #[derive(Clone, Debug, PartialEq)]
    pub struct QuantStage {
        /// Normalisation (absent for stage 0).
        pub norm: Option<QuantNorm>,
        /// Convolution.
        pub conv: QuantConv,
    }

    /// The output table, owned ([`OutputTable`]).
    #[derive(Clone, Debug, PartialEq, Eq)]
    // 256 against 512 bytes, held once per model: not worth a box.
    #[allow(clippy::large_enum_variant)]
    pub enum OutputMap {
        /// Output pixel of each pre-`tanh` value, indexed by `q as u8`.
        Tanh([u8; TANH_LEN]),
        /// Correction added to the input pixel for each pre-`tanh` value,
        /// indexed by `q as u8` (a residual model).
        Residual([i16; 256]),
    }

    /// An owned int8 model: what the quantizer produces and [`Model`] reads.
    #[derive(Clone, Debug, PartialEq)]
    pub struct QuantizedModel {
        /// Configuration.
        pub config: UNetConfig,
        /// Stages in execution order.
        pub stages: Vec<QuantStage>,
        /// The output table; its kind must match [`UNetConfig::residual`].
        pub output: OutputMap,
    }

    impl QuantizedModel {
        /// Encodes the blob.
        ///
        /// # Errors
        /// [`FormatError::Config`] for an invalid configuration,
        /// [`FormatError::BadStage`] when a stage's arrays do not have the
        /// lengths its shape implies, [`FormatError::Inconsistent`] when the
        /// output table's kind does not match the configuration's residual
        /// flag. The values themselves are checked by
        /// [`Model::parse`], not here, so that tests can write bad blobs.
        pub fn to_bytes(&self) -> Result<Vec<u8>, FormatError> {
            let shapes = self.config.shapes()?;
            let layout = blob_layout(&self.config)?;
            if self.stages.len() != shapes.len() {
                return Err(FormatError::Inconsistent("stage count"));
            }
            let mut out = std::vec![0u8; layout.total];
            out[..HEADER_LEN].copy_from_slice(&header(&self.config, &layout));
            for (s, ((stage, shape), sections)) in self
                .stages
                .iter()
                .zip(shapes.stages())
                .zip(layout.stages())
                .enumerate()
            {
                let bad = |what| FormatError::BadStage { stage: s, what };
                let at = HEADER_LEN + ENTRY_LEN * s;
                out[at..at + ENTRY_LEN].copy_from_slice(&table_entry(shape, sections));
                match (&stage.norm, shape.norm, sections.norm) {
                    (Some(n), Some(ns), Some(r)) => {
                        let c = ns.channels;
                        if n.gamma_multiplier.len() != c
                            || n.gamma_exponent.len() != c
                            || n.beta.len() != c
                        {
                            return Err(bad("normalisation arrays have the wrong length"));
                        }
                        let b = &mut out[r.range()];
                        b[0..4].copy_from_slice(&n.output_scale.to_bits().to_le_bytes());
                        b[4] = n.output_zero_point as u8;
                        for (part, e) in n.eps.iter().enumerate() {
                            let at = 8 + 8 * part;
                            b[at..at + 4].copy_from_slice(&e.mantissa.to_le_bytes());
                            b[at + 4..at + 8].copy_from_slice(&e.exponent.to_le_bytes());
                        }
                        let h = NORM_HEADER_LEN;
                        for i in 0..c {
                            b[h + 4 * i..h + 4 * i + 4]
                                .copy_from_slice(&n.gamma_multiplier[i].to_le_bytes());
                            b[h + 4 * (c + i)..h + 4 * (c + i) + 4]
                                .copy_from_slice(&n.beta[i].to_le_bytes());
                            b[h + 8 * c + i] = n.gamma_exponent[i] as u8;
                        }
                    }
                    (None, None, None) => {}
                    _ => {
                        return Err(bad(
                            "normalisation present where the shape has none, or missing",
                        ))
                    }
                }
                let q = &stage.conv;
                let o = shape.out_channels;
                if q.bias.len() != o
                    || q.multiplier.len() != o
                    || q.shift.len() != o
                    || q.weights.len() != shape.weight_len()
                {
                    return Err(bad("convolution arrays have the wrong length"));
                }
                let b = &mut out[sections.params.range()];
                b[0..4].copy_from_slice(&q.output_scale.to_bits().to_le_bytes());
                b[4] = q.output_zero_point as u8;
                let h = PARAMS_HEADER_LEN;
                for i in 0..o {
                    b[h + 4 * i..h + 4 * i + 4].copy_from_slice(&q.bias[i].to_le_bytes());
                    b[h + 4 * (o + i)..h + 4 * (o + i) + 4]
                        .copy_from_slice(&q.multiplier[i].to_le_bytes());
                    b[h + 8 * o + i] = q.shift[i];
                }
                for (d, w) in out[sections.weights.range()].iter_mut().zip(&q.weights) {
                    *d = *w as u8;
                }
            }
            let table = &mut out[layout.tanh.range()];
            match (&self.output, self.config.residual) {
                (OutputMap::Tanh(t), false) => table.copy_from_slice(t),
                (OutputMap::Residual(t), true) => {
                    for (d, c) in table.chunks_exact_mut(2).zip(t) {
                        d.copy_from_slice(&c.to_le_bytes());
                    }
                }
                _ => {
                    return Err(FormatError::Inconsistent(
                        "output table kind does not match the residual flag",
                    ))
                }
            }
            let end = layout.total - 4;
            let crc = crc32(&out[..end]);
            out[end..].copy_from_slice(&crc.to_le_bytes());
            Ok(out)
        }

        /// Copies a parsed model into owned form (`to_bytes` gives the blob back).
        pub fn from_model(model: &Model<'_>) -> Self {
            let stages = (0..model.stage_count())
                .map(|s| {
                    let norm = model.norm_layer(s).map(|n| {
                        let (scale, zp) = model.norm_output_quant(s).unwrap_or((1.0, 0));
                        QuantNorm {
                            output_scale: scale,
                            output_zero_point: zp as i8,
                            eps: n.eps,
                            gamma_multiplier: (0..n.channels).map(|c| n.channel(c).0).collect(),
                            gamma_exponent: n.gamma_exponent.iter().map(|&e| e as i8).collect(),
                            beta: (0..n.channels).map(|c| n.channel(c).2).collect(),
                        }
                    });
                    let c = model.conv_at(s);
                    let (scale, zp) = model.conv_output_quant(s).unwrap_or((1.0, 0));
                    let o = c.shape.out_channels;
                    QuantStage {
                        norm,
                        conv: QuantConv {
                            output_scale: scale,
                            output_zero_point: zp as i8,
                            bias: (0..o).map(|i| c.bias(i)).collect(),
                            multiplier: (0..o).map(|i| read_i32(c.multiplier, i)).collect(),
                            shift: c.shift.to_vec(),
                            weights: c.weights.iter().map(|&w| w as i8).collect(),
                        },
                    }
                })
                .collect();
            let output = match model.output_table() {
                OutputTable::Tanh(t) => {
                    let mut table = [0u8; TANH_LEN];
                    table.copy_from_slice(t);
                    OutputMap::Tanh(table)
                }
                OutputTable::Residual(t) => {
                    OutputMap::Residual(core::array::from_fn(|q| correction_at(t, q as u8)))
                }
            };
            QuantizedModel {
                config: model.config(),
                stages,
                output,
            }
        }
    }
}
