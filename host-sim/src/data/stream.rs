//! The frame stream the firmware reads over semihosting (`frames.bin`; the byte layout is
//! documented in `firmware/src/board/qemu.rs`).

use crate::{Error, Result};
use std::path::Path;
use tracker_core::{PinholeCamera, Se3};

/// Magic bytes of a frame stream.
pub const MAGIC: &[u8; 8] = b"CATFRM02";

/// Mode bit: run the CAT on each frame before tracking.
pub const MODE_CAT: u32 = 1;
/// Mode bit: relocalize against the map embedded in the firmware (else VO).
pub const MODE_RELOC: u32 = 2;
/// Mode bit: estimate an affine brightness change per frame in the tracker.
pub const MODE_AFFINE: u32 = 4;

/// Encodes a stream of `(gray, depth)` frames of `width x height`, starting at `initial`,
/// for the firmware `mode` ([`MODE_CAT`], [`MODE_RELOC`], [`MODE_AFFINE`]).
///
/// # Errors
/// [`Error::Invalid`] when a frame's buffers do not hold `width * height` samples.
pub fn encode(
    width: usize,
    height: usize,
    camera: &PinholeCamera,
    initial: &Se3,
    mode: u32,
    frames: &[(&[u8], &[f32])],
) -> Result<Vec<u8>> {
    let n = width * height;
    let mut out = Vec::with_capacity(88 + frames.len() * 5 * n);
    out.extend_from_slice(MAGIC);
    for v in [width as u32, height as u32, frames.len() as u32] {
        out.extend_from_slice(&v.to_le_bytes());
    }
    let floats = [camera.fx, camera.fy, camera.cx, camera.cy]
        .into_iter()
        .chain(initial.rotation.matrix.0.iter().flatten().copied())
        .chain(initial.translation.to_array());
    for v in floats {
        out.extend_from_slice(&v.to_le_bytes());
    }
    out.extend_from_slice(&mode.to_le_bytes());
    for (i, (gray, depth)) in frames.iter().enumerate() {
        if gray.len() != n || depth.len() != n {
            return Err(Error::Invalid(format!(
                "frame stream: frame {i} is not {width}x{height}"
            )));
        }
        out.extend_from_slice(gray);
        for d in depth.iter() {
            out.extend_from_slice(&d.to_le_bytes());
        }
    }
    Ok(out)
}

/// Writes an encoded stream to `path`.
///
/// # Errors
/// I/O errors naming the file.
pub fn write(path: &Path, bytes: &[u8]) -> Result<()> {
    std::fs::write(path, bytes).map_err(|e| Error::io(path, e))
}
