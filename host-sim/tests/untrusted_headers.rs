//! Image and model headers are checked against limits before anything is allocated for
//! them: the expected frame size where it is known, the documented caps otherwise.

use cat_int8::float::FloatModel;
use cat_int8::quant::{quantize, QuantOptions};
use cat_int8::UNetConfig;
use host_sim::data::image::{read_png, read_rgb_sized, MAX_IMAGE_SIDE};
use host_sim::pipeline::cat::{Cat, Precision, MAX_INPUT_SIDE};
use std::path::PathBuf;

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("host-sim-hdr-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A PNG chunk: length, type, data, CRC-32 of type and data.
fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut v = (data.len() as u32).to_be_bytes().to_vec();
    v.extend_from_slice(kind);
    v.extend_from_slice(data);
    let mut crc_in = kind.to_vec();
    crc_in.extend_from_slice(data);
    v.extend_from_slice(&cat_int8::crc32(&crc_in).to_be_bytes());
    v
}

/// A small PNG file that declares `w` x `h` 8-bit RGB pixels and holds a few bytes.
fn png_declaring(w: u32, h: u32) -> Vec<u8> {
    let mut ihdr = w.to_be_bytes().to_vec();
    ihdr.extend_from_slice(&h.to_be_bytes());
    ihdr.extend_from_slice(&[8, 2, 0, 0, 0]);
    let mut v = b"\x89PNG\r\n\x1a\n".to_vec();
    v.extend(chunk(b"IHDR", &ihdr));
    v.extend(chunk(b"IDAT", &[0x78, 0x9c, 0x63, 0, 0, 0, 1, 0, 1]));
    v.extend(chunk(b"IEND", &[]));
    v
}

#[test]
fn png_dimensions_are_capped_and_checked_before_decoding() {
    let d = tmp("png");
    let big = d.join("big.png");
    // 9000 x 9000 RGB: 243 MB of pixels from a 70-byte file.
    std::fs::write(&big, png_declaring(9000, 9000)).unwrap();
    let e = read_png(&big).unwrap_err().to_string();
    assert!(e.contains("big.png") && e.contains("9000x9000"), "{e}");
    assert!(e.contains(&format!("{MAX_IMAGE_SIDE} px per side")), "{e}");
    // Where the size is known, any other is refused from the header.
    let small = d.join("small.png");
    std::fs::write(&small, png_declaring(700, 500)).unwrap();
    let e = read_rgb_sized(&small, Some((640, 480)))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("image is 700x500, the sequence's frames are 640x480"),
        "{e}"
    );
    std::fs::remove_dir_all(&d).unwrap();
}

/// A gray baseline JPEG header declaring `w` x `h` (SOI, DQT, SOF0, DHT, SOS), no data.
fn jpeg_declaring(w: u16, h: u16) -> Vec<u8> {
    let mut v = vec![0xFF, 0xD8];
    v.extend_from_slice(&[0xFF, 0xDB, 0, 67, 0]);
    v.extend_from_slice(&[1u8; 64]);
    v.extend_from_slice(&[0xFF, 0xC0, 0, 11, 8]);
    v.extend_from_slice(&h.to_be_bytes());
    v.extend_from_slice(&w.to_be_bytes());
    v.extend_from_slice(&[1, 1, 0x11, 0]);
    // One DC and one AC table, each with one 1-bit code.
    for class in [0x00u8, 0x10] {
        v.extend_from_slice(&[0xFF, 0xC4, 0, 20, class, 1]);
        v.extend_from_slice(&[0u8; 15]);
        v.push(0);
    }
    v.extend_from_slice(&[0xFF, 0xDA, 0, 8, 1, 1, 0x00, 0, 63, 0]);
    v.extend_from_slice(&[0u8; 16]);
    v.extend_from_slice(&[0xFF, 0xD9]);
    v
}

#[test]
fn jpeg_dimensions_are_capped_before_decoding() {
    let d = tmp("jpeg");
    // Virtual KITTI layout: colour frames are JPEG.
    let big = d.join("big.jpg");
    std::fs::write(&big, jpeg_declaring(16384, 16384)).unwrap();
    let e = host_sim::data::vkitti::read_jpeg(&big)
        .unwrap_err()
        .to_string();
    assert!(e.contains("big.jpg") && e.contains("16384x16384"), "{e}");
    std::fs::remove_dir_all(&d).unwrap();
}

/// A float model of `width` x `height` input, and its int8 blob.
fn model(width: u16, height: u16) -> (FloatModel, Vec<u8>) {
    let mut cfg = UNetConfig::micro();
    cfg.width = width;
    cfg.height = height;
    let float = FloatModel::random(cfg, 7).unwrap();
    let calib = vec![vec![0.25f32; cfg.input_len()]];
    let blob = quantize(&float, &calib, &QuantOptions::default())
        .unwrap()
        .blob;
    (float, blob)
}

#[test]
fn model_input_sizes_are_capped_before_the_arena_is_allocated() {
    let d = tmp("model");
    let side = (MAX_INPUT_SIDE + 64) as u16;
    let (float, blob) = model(side, 96);
    let (f, b) = (d.join("wide.catf"), d.join("wide.cat8"));
    std::fs::write(&f, float.to_bytes()).unwrap();
    std::fs::write(&b, &blob).unwrap();
    for (path, p) in [(&f, Precision::Float), (&b, Precision::Int8)] {
        let e = Cat::load_file(path, p).unwrap_err().to_string();
        assert!(
            e.contains("wide.cat") && e.contains(&format!("{side}x96")),
            "{e}"
        );
    }
    // A model within the caps loads.
    let (_, ok) = model(128, 96);
    std::fs::write(&b, &ok).unwrap();
    Cat::load_file(&b, Precision::Int8).unwrap();
    std::fs::remove_dir_all(&d).unwrap();
}

#[test]
fn an_overlong_list_line_is_not_echoed_whole() {
    use host_sim::data::{load_dataset, DatasetSpec, LoadOptions};
    let d = tmp("longline");
    let long = "x".repeat(4 << 20);
    for (list, line) in [
        ("rgb.txt", format!("0.0 rgb/a.png {long}\n")),
        ("rgb.txt", format!("{long} rgb/a.png\n")),
    ] {
        std::fs::write(d.join(list), line).unwrap();
        std::fs::write(d.join("depth.txt"), "0.0 depth/a.png\n").unwrap();
        let e = load_dataset(&DatasetSpec::Tum(d.clone()), &LoadOptions::new((64, 48)))
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("rgb.txt:1") && e.contains("bytes in all"),
            "{}",
            &e[..200]
        );
        assert!(e.len() < 400, "an error of {} bytes", e.len());
    }
    std::fs::remove_dir_all(&d).unwrap();
}
