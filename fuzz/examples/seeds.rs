//! Writes the seed corpus of the fuzz targets: small valid inputs, the same bytes on
//! every run. `cargo run --example seeds --no-default-features -- DIR` writes
//! `DIR/map_view/*` and `DIR/model_blob/*` (scripts/fuzz.sh passes `fuzz/corpus`).
//!
//! Every seed is a flag byte (see the targets: CRCs recomputed after a mutation) and a
//! file:
//! * maps: keyframes of the core's rendered test room, selected by the VO tracker at
//!   64 x 48 with a few points per level and collected by `MapBuilder`: three levels with
//!   metric depth (with the raw image's points of a refining tracker, and without as a
//!   version 1 file), one level with stereo disparity, and an empty map;
//! * models: `.cat8` blobs quantized from seeded random float models of two tiny
//!   configurations (gray 8 x 8 with 2 levels; RGB to gray 12 x 16 with 3 levels and the
//!   paper's 3 x 4 innermost kernel, per-tensor 6-bit weights) and the gray one with a
//!   residual output, a few hundred MACs each;
//! * float models: the `.catf` files of the float models those blobs come from;
//! * frame stream headers (`DIR/frame_header/*`, no flag byte): two valid ones.

use cat_int8::float::FloatModel;
use cat_int8::quant::{quantize, QuantOptions, WeightGranularity};
use cat_int8::UNetConfig;
use std::path::Path;
use tracker_core::map::{to_version_1, MapBuilder, MapMeta};
use tracker_core::test_util::{render_room, room_path, to_u8};
use tracker_core::{Buffers, Config, DepthSource, Frame, Gray, KeyPoint, PinholeCamera, Tracker};

/// Flag byte of the map seeds: recompute the CRCs after a mutation.
const MAP_FLAGS: u8 = 1;
/// Flag byte of the model seeds: fix the declared length, then the CRC.
const MODEL_FLAGS: u8 = 3;

fn main() {
    let Some(dir) = std::env::args().nth(1) else {
        eprintln!("usage: seeds DIR");
        std::process::exit(2);
    };
    let dir = Path::new(&dir);
    let mut written = 0;
    for (name, bytes) in map_seeds() {
        write(&dir.join("map_view"), name, MAP_FLAGS, &bytes);
        written += 1;
    }
    for (name, float, bytes) in model_seeds() {
        write(&dir.join("model_blob"), name, MODEL_FLAGS, &bytes);
        write(
            &dir.join("float_model"),
            name,
            MODEL_FLAGS,
            &float.to_bytes(),
        );
        written += 2;
    }
    for (name, bytes) in header_seeds() {
        let path = dir.join("frame_header").join(name);
        if let Err(e) = std::fs::create_dir_all(dir.join("frame_header"))
            .and_then(|_| std::fs::write(&path, bytes))
        {
            eprintln!("seeds: {}: {e}", path.display());
            std::process::exit(1);
        }
        written += 1;
    }
    println!("{written} seeds written to {}", dir.display());
}

fn write(dir: &Path, name: &str, flags: u8, bytes: &[u8]) {
    let path = dir.join(name);
    let mut data = vec![flags];
    data.extend_from_slice(bytes);
    if let Err(e) = std::fs::create_dir_all(dir).and_then(|_| std::fs::write(&path, &data)) {
        eprintln!("seeds: {}: {e}", path.display());
        std::process::exit(1);
    }
}

/// Valid frame stream headers (no flag byte: the target reads the header as is): VO from
/// the identity, and CAT with relocalization and the affine estimation from a turned pose.
fn header_seeds() -> Vec<(&'static str, [u8; firmware_link::stream::HEADER_LEN])> {
    use firmware_link::stream::{encode, Header};
    let vo = Header {
        width: 128,
        height: 96,
        frames: 10,
        camera: [104.0, 104.0, 63.5, 47.5],
        rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        translation: [0.0; 3],
        cat: false,
        reloc: false,
        affine: false,
    };
    let reloc = Header {
        rotation: [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]],
        translation: [1.5, -0.25, 0.75],
        cat: true,
        reloc: true,
        affine: true,
        ..vo
    };
    vec![
        ("header-vo", encode(&vo)),
        ("header-cat-reloc", encode(&reloc)),
    ]
}

/// Image size and camera of the map seeds.
const W: usize = 64;
const H: usize = 48;

fn map_seeds() -> Vec<(&'static str, Vec<u8>)> {
    let disparity = DepthSource::Disparity {
        fx_baseline: 12.0,
        sigma_px: 0.5,
    };
    let v2 = map(3, DepthSource::RGBD, &[0, 45], false);
    let mut v1 = vec![0u8; v2.len()];
    let n = to_version_1(&v2, &mut v1).expect("a map without raw points");
    v1.truncate(n);
    vec![
        ("map-3levels-metric", v2),
        (
            "map-3levels-metric-raw",
            map(3, DepthSource::RGBD, &[0, 45], true),
        ),
        ("map-3levels-metric-v1", v1),
        ("map-1level-disparity", map(1, disparity, &[10], false)),
        ("map-empty", map(2, DepthSource::RGBD, &[], false)),
    ]
}

/// A map of the keyframes the tracker makes at each of `frames` of the room path, with
/// the raw image's points (`Config::refine`, the frame itself as the raw image) when
/// `refine`.
fn map(levels: usize, depth: DepthSource, frames: &[usize], refine: bool) -> Vec<u8> {
    let cam = PinholeCamera::new(52.0, 52.0, 31.5, 23.5);
    let mut cfg = Config::ethl();
    cfg.levels = levels;
    cfg.depth = depth;
    cfg.select.max_points = [24, 12, 6, 0, 0, 0];
    cfg.refine = refine;
    let buf = Buffers {
        floats: vec![0.0f32; Buffers::<(), ()>::f32_len(W, H, levels)],
        points: vec![KeyPoint::default(); Buffers::<(), ()>::points_len(&cfg)],
    };
    let mut tracker = Tracker::new(cfg, cam, W, H, buf).expect("seed tracker");
    let meta = MapMeta {
        camera: cam,
        width: W,
        height: H,
        levels,
        depth,
    };
    let mut storage = vec![KeyPoint::default(); frames.len() * Buffers::<(), ()>::points_len(&cfg)];
    let mut builder = MapBuilder::<4>::new(meta, &mut storage).expect("seed map");
    let (mut gray, mut metres) = (vec![0.0f32; W * H], vec![0.0f32; W * H]);
    for &i in frames {
        render_room(&cam, &room_path(i), W, H, &mut gray, &mut metres);
        let values: Vec<f32> = match depth {
            DepthSource::Disparity { fx_baseline, .. } => {
                metres.iter().map(|&z| fx_baseline / z).collect()
            }
            DepthSource::Metric { .. } => metres.clone(),
        };
        let g8: Vec<u8> = to_u8(&gray).collect();
        tracker.reset(room_path(i));
        let frame = Frame {
            gray: Gray::U8(&g8),
            depth: &values,
        };
        tracker
            .track_refined(&frame, Gray::U8(&g8))
            .expect("seed frame");
        let kf = tracker
            .keyframe()
            .expect("the first frame makes a keyframe");
        builder.push(&kf).expect("seed keyframe");
    }
    let mut bytes = vec![0u8; builder.serialized_len()];
    builder.serialize(&mut bytes).expect("sized buffer");
    bytes
}

fn model_seeds() -> Vec<(&'static str, FloatModel, Vec<u8>)> {
    let mut gray = UNetConfig::micro();
    (gray.levels, gray.base_features, gray.feature_cap) = (2, 2, 4);
    (gray.height, gray.width, gray.innermost_kernel) = (8, 8, (4, 4));
    let mut rgb = gray;
    (rgb.levels, rgb.in_channels, rgb.height, rgb.width) = (3, 3, 12, 16);
    rgb.innermost_kernel = (3, 4);
    let mut coarse = QuantOptions::default();
    coarse.weight_granularity = WeightGranularity::PerTensor;
    coarse.weight_bits = 6;
    let mut residual = gray;
    residual.residual = true;
    let (gray, rgb, residual) = (model(gray, 1), model(rgb, 2), model(residual, 3));
    let (gray_blob, rgb_blob) = (blob(&gray, &QuantOptions::default()), blob(&rgb, &coarse));
    let residual_blob = blob(&residual, &QuantOptions::default());
    vec![
        ("model-gray-8x8", gray, gray_blob),
        ("model-rgb-12x16", rgb, rgb_blob),
        ("model-gray-8x8-residual", residual, residual_blob),
    ]
}

/// A random float model for `config` (seed `seed`).
fn model(config: UNetConfig, seed: u64) -> FloatModel {
    FloatModel::random(config, seed).expect("seed configuration")
}

/// The blob of `float`, calibrated on two smooth frames.
fn blob(float: &FloatModel, opts: &QuantOptions) -> Vec<u8> {
    let config = float.config();
    let calib: Vec<Vec<f32>> = (0..2)
        .map(|k| {
            (0..config.input_len())
                .map(|i| 0.5 + 0.4 * triangle(i as f32 * 0.37 + k as f32))
                .collect()
        })
        .collect();
    quantize(float, &calib, opts).expect("seed model").blob
}

/// A triangle wave in `[-1, 1]` (exact in every float implementation, unlike `sin`).
fn triangle(x: f32) -> f32 {
    let t = x - 4.0 * (x / 4.0).floor();
    (t - 2.0).abs() - 1.0
}
