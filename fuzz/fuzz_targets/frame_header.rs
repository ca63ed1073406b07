//! Fuzzes the frame stream header parser of the QEMU boards,
//! `firmware_link::stream::parse` (`frames.bin`), for the firmware's 128 x 96 frames.
//!
//! The input is the header's bytes (shorter inputs are padded with zeros, longer ones cut).
//! The contract checked: no panic; an accepted header has the firmware's frame size, only
//! the three known mode bits, finite intrinsics with positive focal lengths, and a finite
//! initial pose whose rotation is one (`is_rotation`); and it encodes to the very same
//! bytes.
#![no_main]

use firmware_link::stream::{encode, is_rotation, parse, HEADER_LEN};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let mut header = [0u8; HEADER_LEN];
    let n = data.len().min(HEADER_LEN);
    header[..n].copy_from_slice(&data[..n]);
    let Ok(h) = parse(&header, 128, 96) else {
        return;
    };
    assert_eq!((h.width, h.height), (128, 96));
    assert!(h.camera.iter().all(|v| v.is_finite()) && h.camera[0] > 0.0 && h.camera[1] > 0.0);
    assert!(is_rotation(&h.rotation));
    assert!(h.translation.iter().all(|v| v.is_finite()));
    assert_eq!(encode(&h), header, "round trip");
});
