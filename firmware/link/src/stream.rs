//! The header of the frame stream the QEMU boards read (`frames.bin`, written by
//! `host_sim::data::stream::encode`; the byte layout is the table in
//! `firmware/src/board/qemu.rs`), parsed and checked here, where the host tests and the
//! fuzzer (`fuzz/fuzz_targets/frame_header.rs`) reach it.
//!
//! Nothing in the header is trusted: the frame size must be the firmware's, unknown mode
//! bits are refused, the intrinsics must be finite with positive focal lengths, and the
//! initial pose must be finite with a rotation that is orthonormal and right-handed
//! (within [`ROTATION_TOLERANCE`]), so that a NaN or garbage pose never reaches the tracker.

/// Magic bytes of a frame stream.
pub const MAGIC: &[u8; 8] = b"CATFRM02";
/// Length of the header (bytes).
pub const HEADER_LEN: usize = 88;
/// Largest deviation of an entry of `RᵀR` from the identity's, and of `det R` from 1,
/// accepted for the initial rotation (the host writes `f32` from `f64`: about 1e-7).
pub const ROTATION_TOLERANCE: f32 = 1e-3;

/// A checked stream header.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Header {
    /// Frame width (the firmware's).
    pub width: u32,
    /// Frame height (the firmware's).
    pub height: u32,
    /// Frames that follow.
    pub frames: u32,
    /// `fx, fy, cx, cy`.
    pub camera: [f32; 4],
    /// Initial camera-to-world rotation, row-major.
    pub rotation: [[f32; 3]; 3],
    /// Initial camera-to-world translation.
    pub translation: [f32; 3],
    /// Mode bit 0: run the CAT first.
    pub cat: bool,
    /// Mode bit 1: relocalize against the embedded map.
    pub reloc: bool,
    /// Mode bit 2: estimate an affine brightness change per frame in the tracker (on the
    /// CAT's output with bit 0).
    pub affine: bool,
}

/// What is wrong with a header.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum HeaderError {
    /// Not `CATFRM02`.
    Magic,
    /// A frame size other than the firmware's.
    Size,
    /// Mode bits other than 0, 1 and 2.
    ModeBits,
    /// Intrinsics that are not finite, or a focal length that is not positive.
    Camera,
    /// An initial pose that is not finite, or a rotation that is not one.
    Pose,
}

impl HeaderError {
    /// The message the firmware logs.
    pub const fn message(self) -> &'static str {
        match self {
            HeaderError::Magic => "frames.bin: bad magic",
            HeaderError::Size => "frames.bin: frame size differs from the firmware's",
            HeaderError::ModeBits => "frames.bin: unknown mode bits",
            HeaderError::Camera => "frames.bin: intrinsics not finite or focal length not positive",
            HeaderError::Pose => "frames.bin: initial pose not finite or not a rotation",
        }
    }
}

fn f32_at(b: &[u8; HEADER_LEN], i: usize) -> f32 {
    f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

fn u32_at(b: &[u8; HEADER_LEN], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

/// Whether `r` is a rotation: finite, `RᵀR = I` and `det R = 1` within
/// [`ROTATION_TOLERANCE`].
pub fn is_rotation(r: &[[f32; 3]; 3]) -> bool {
    if !r.iter().flatten().all(|v| v.is_finite()) {
        return false;
    }
    for i in 0..3 {
        for j in 0..3 {
            let dot: f32 = (0..3).map(|k| r[k][i] * r[k][j]).sum();
            let want = if i == j { 1.0 } else { 0.0 };
            // Finite (checked above), so no NaN gets past this comparison.
            if (dot - want).abs() > ROTATION_TOLERANCE {
                return false;
            }
        }
    }
    let det = r[0][0] * (r[1][1] * r[2][2] - r[1][2] * r[2][1])
        - r[0][1] * (r[1][0] * r[2][2] - r[1][2] * r[2][0])
        + r[0][2] * (r[1][0] * r[2][1] - r[1][1] * r[2][0]);
    (det - 1.0).abs() <= ROTATION_TOLERANCE
}

/// Parses and checks a header for a firmware of `width x height` frames.
///
/// # Errors
/// The first check that fails, in the order of [`HeaderError`].
pub fn parse(b: &[u8; HEADER_LEN], width: usize, height: usize) -> Result<Header, HeaderError> {
    if &b[..8] != MAGIC {
        return Err(HeaderError::Magic);
    }
    let (w, h) = (u32_at(b, 8), u32_at(b, 12));
    if w as usize != width || h as usize != height {
        return Err(HeaderError::Size);
    }
    let mode = u32_at(b, 84);
    if mode & !7 != 0 {
        return Err(HeaderError::ModeBits);
    }
    let camera = [f32_at(b, 20), f32_at(b, 24), f32_at(b, 28), f32_at(b, 32)];
    if !(camera.iter().all(|v| v.is_finite()) && camera[0] > 0.0 && camera[1] > 0.0) {
        return Err(HeaderError::Camera);
    }
    let mut rotation = [[0.0f32; 3]; 3];
    for (k, v) in rotation.iter_mut().flatten().enumerate() {
        *v = f32_at(b, 36 + 4 * k);
    }
    let translation = [f32_at(b, 72), f32_at(b, 76), f32_at(b, 80)];
    if !is_rotation(&rotation) || !translation.iter().all(|v| v.is_finite()) {
        return Err(HeaderError::Pose);
    }
    Ok(Header {
        width: w,
        height: h,
        frames: u32_at(b, 16),
        camera,
        rotation,
        translation,
        cat: mode & 1 != 0,
        reloc: mode & 2 != 0,
        affine: mode & 4 != 0,
    })
}

/// The header's bytes (what [`parse`] reads back).
pub fn encode(h: &Header) -> [u8; HEADER_LEN] {
    let mut b = [0u8; HEADER_LEN];
    b[..8].copy_from_slice(MAGIC);
    let mode = u32::from(h.cat) | (u32::from(h.reloc) << 1) | (u32::from(h.affine) << 2);
    for (i, v) in [(8, h.width), (12, h.height), (16, h.frames), (84, mode)] {
        b[i..i + 4].copy_from_slice(&v.to_le_bytes());
    }
    let floats = h
        .camera
        .iter()
        .chain(h.rotation.iter().flatten())
        .chain(h.translation.iter());
    for (k, v) in floats.enumerate() {
        b[20 + 4 * k..24 + 4 * k].copy_from_slice(&v.to_le_bytes());
    }
    b
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header() -> Header {
        Header {
            width: 128,
            height: 96,
            frames: 3,
            camera: [100.0, 100.0, 63.5, 47.5],
            rotation: [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]],
            translation: [0.5, -1.0, 2.0],
            cat: true,
            reloc: false,
            affine: true,
        }
    }

    #[test]
    fn round_trip_and_every_check() {
        let h = header();
        let b = encode(&h);
        assert_eq!(parse(&b, 128, 96), Ok(h));
        assert_eq!(parse(&b, 160, 120), Err(HeaderError::Size));
        let mut m = b;
        m[0] = b'X';
        assert_eq!(parse(&m, 128, 96), Err(HeaderError::Magic));
        for bit in 3..32 {
            let mut m = b;
            m[84..88].copy_from_slice(&(1u32 << bit | 5).to_le_bytes());
            assert_eq!(parse(&m, 128, 96), Err(HeaderError::ModeBits), "bit {bit}");
        }
        // Each known bit reads back as its own flag.
        for (mode, cat, reloc, affine) in [
            (1, true, false, false),
            (2, false, true, false),
            (4, false, false, true),
        ] {
            let mut m = b;
            m[84..88].copy_from_slice(&(mode as u32).to_le_bytes());
            let got = parse(&m, 128, 96).unwrap();
            assert_eq!(
                (got.cat, got.reloc, got.affine),
                (cat, reloc, affine),
                "mode {mode}"
            );
        }
        let mut bad = h;
        bad.camera[0] = 0.0;
        assert_eq!(parse(&encode(&bad), 128, 96), Err(HeaderError::Camera));
        // A NaN anywhere in the pose, a scaled, sheared or mirrored rotation: refused.
        for k in 0..12 {
            let mut p = h;
            if k < 9 {
                p.rotation[k / 3][k % 3] = f32::NAN;
            } else {
                p.translation[k - 9] = f32::INFINITY;
            }
            assert_eq!(parse(&encode(&p), 128, 96), Err(HeaderError::Pose), "{k}");
        }
        let mut p = h;
        p.rotation[2][2] = -1.0;
        assert_eq!(parse(&encode(&p), 128, 96), Err(HeaderError::Pose));
        p.rotation[2][2] = 1.01;
        assert_eq!(parse(&encode(&p), 128, 96), Err(HeaderError::Pose));
        assert!(HeaderError::Pose.message().contains("initial pose"));
    }
}
