//! `host-sim quantize` end to end: a tiny random float model and a folder of
//! PNGs (or a TUM sequence) in, a blob that `cat-int8` parses and runs out.

use cat_int8::float::output_to_u8;
use cat_int8::float::FloatModel;
use cat_int8::quant::check;
use cat_int8::{run, Model, UNetConfig};
use host_sim::commands::quantize::{load_frames, quantize, Method, QuantizeArgs, WeightBits};
use host_sim::data::image::{write_rgb, RgbImage};
use host_sim::data::synth::{synthesize, Condition, SynthConfig};
use host_sim::runs::write_atomically as write_atomic;
use std::path::{Path, PathBuf};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("host-sim-quantize-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A 3-level model of 16 x 24 pixels.
fn tiny_config(channels: u8) -> UNetConfig {
    let mut c = UNetConfig::micro();
    c.levels = 3;
    c.base_features = 4;
    c.feature_cap = 8;
    c.in_channels = channels;
    c.out_channels = channels;
    c.height = 16;
    c.width = 24;
    c.innermost_kernel = (4, 4);
    c
}

/// Colour gradients with a pattern, of a few sizes and aspect ratios.
fn write_pngs(dir: &Path) {
    for (i, (w, h)) in [(48, 32), (40, 30), (30, 40)].into_iter().enumerate() {
        let mut img = RgbImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let p = (y * w + x) * 3;
                let v = ((x * 255 / w) ^ (y * 97 / h + 13 * i)) as u8;
                img.data[p..p + 3].copy_from_slice(&[v, (y * 255 / h) as u8, 255 - v]);
            }
        }
        write_rgb(&dir.join(format!("frame{i}.png")), &img).unwrap();
    }
}

fn args(model: &Path, calib: &Path, out: &Path) -> QuantizeArgs {
    QuantizeArgs {
        cat: model.to_path_buf(),
        calib: calib.to_path_buf(),
        out: out.to_path_buf(),
        method: Method::Mse,
        percentile: 99.99,
        per_tensor: false,
        weight_bits: WeightBits::Eight,
        bias_correction: false,
        headroom: 1.25,
        frames: 64,
        check: None,
        check_frames: 64,
        force: Default::default(),
    }
}

#[test]
fn quantizes_a_float_model_from_a_png_folder() {
    let dir = temp_dir("png");
    let calib = dir.join("calib");
    std::fs::create_dir_all(&calib).unwrap();
    write_pngs(&calib);
    for (channels, name) in [(1, "gray"), (3, "rgb")] {
        let config = tiny_config(channels);
        let float = FloatModel::random(config, 9).unwrap();
        let model_path = dir.join(format!("{name}.catf"));
        float.write(&model_path).unwrap();
        let out = dir.join(format!("{name}.cat8"));
        let outcome = quantize(&args(&model_path, &calib, &out)).unwrap();
        assert_eq!(outcome.frames.len(), 3);
        assert!(outcome.frames.windows(2).all(|w| w[0] < w[1]), "name order");
        let blob = std::fs::read(&out).unwrap();
        assert_eq!(blob, outcome.quantized.blob);
        let model = Model::parse(&blob).unwrap();
        assert_eq!(model.config(), config);
        // The blob runs.
        let mut arena = vec![0u8; model.arena_bytes()];
        let mut output = vec![0u8; config.output_len()];
        let stats = run(
            &model,
            &vec![100u8; config.input_len()],
            &mut output,
            &mut arena,
        )
        .unwrap();
        assert_eq!(stats.macs, config.macs().unwrap());
        // The report covers every stage and the memory.
        let report = outcome.quantized.report.to_string();
        assert_eq!(outcome.quantized.report.stages.len(), 6);
        assert!(
            report.contains("flash") && report.contains("RAM"),
            "{report}"
        );
        assert_eq!(outcome.quantized.report.frames, 3);
    }
    // Nothing but the inputs and outputs is left (no temporary files).
    let mut names: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    names.sort();
    assert_eq!(
        names,
        ["calib", "gray.cat8", "gray.catf", "rgb.cat8", "rgb.catf"]
    );
}

#[test]
fn options_select_the_quantizer_settings() {
    let dir = temp_dir("options");
    // The calibration frames in their own folder: quantize writes nothing into what it
    // reads.
    let calib = dir.join("calib");
    std::fs::create_dir_all(&calib).unwrap();
    write_pngs(&calib);
    let config = tiny_config(1);
    let model_path = dir.join("m.catf");
    FloatModel::random(config, 4)
        .unwrap()
        .write(&model_path)
        .unwrap();
    let out = dir.join("m.cat8");
    let mut a = args(&model_path, &calib, &out);
    a.method = Method::Percentile;
    a.percentile = 99.9;
    a.per_tensor = true;
    a.weight_bits = WeightBits::Four;
    a.bias_correction = true;
    a.frames = 2;
    let outcome = quantize(&a).unwrap();
    let report = &outcome.quantized.report;
    assert_eq!(outcome.frames.len(), 2);
    assert_eq!(report.options.weight_bits, 4);
    assert!(report.options.bias_correction);
    // 4-bit weights: at most 7 in magnitude.
    let q = &outcome.quantized.model;
    assert!(q
        .stages
        .iter()
        .flat_map(|s| &s.conv.weights)
        .all(|w| w.abs() <= 7));
    Model::parse(&std::fs::read(&out).unwrap()).unwrap();

    // Bad options are usage errors.
    for (percentile, frames, headroom) in [
        (40.0, 1, 1.5),
        (99.9, 0, 1.5),
        (99.9, 1, 0.9),
        (99.9, 1, f64::NAN),
    ] {
        let mut b = args(&model_path, &calib, &out);
        b.method = Method::Percentile;
        b.percentile = percentile;
        b.frames = frames;
        b.headroom = headroom;
        let e = quantize(&b).unwrap_err().to_string();
        assert!(e.starts_with("usage:"), "{e}");
    }
}

#[test]
fn quantizes_from_a_tum_sequence() {
    let fixture = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tum-fr1-rpy-head");
    let dir = temp_dir("tum");
    let model_path = dir.join("m.catf");
    let config = tiny_config(1);
    FloatModel::random(config, 5)
        .unwrap()
        .write(&model_path)
        .unwrap();
    let out = dir.join("m.cat8");
    let mut a = args(&model_path, &fixture, &out);
    a.frames = 3;
    let outcome = quantize(&a).unwrap();
    assert_eq!(outcome.frames.len(), 3);
    assert!(outcome
        .frames
        .iter()
        .all(|p| p.starts_with(fixture.join("rgb"))));
    assert_eq!(
        Model::parse(&std::fs::read(&out).unwrap())
            .unwrap()
            .config(),
        config
    );
}

/// A `host-sim synth` root (scenes of condition sequences) calibrates with
/// frames from every sequence, and `--check` compares the blob with the float
/// model on held-out frames.
#[test]
fn quantizes_from_a_dataset_root_and_checks_held_out_frames() {
    let dir = temp_dir("root");
    let root = dir.join("synth");
    synthesize(&SynthConfig {
        out: root.clone(),
        scenes: 3,
        frames: 2,
        width: 48,
        height: 32,
        conditions: Condition::parse_list("static,global").unwrap(),
        quiet: true,
        ..SynthConfig::default()
    })
    .unwrap();
    let model_path = dir.join("m.catf");
    let config = tiny_config(1);
    FloatModel::random(config, 8)
        .unwrap()
        .write(&model_path)
        .unwrap();
    let mut a = args(&model_path, &root, &dir.join("m.cat8"));
    a.frames = 6;
    a.check = Some(root.join("scene_02"));
    a.check_frames = 3;
    let outcome = quantize(&a).unwrap();
    // 12 frames in 6 sequences, 6 taken evenly: one from each sequence.
    let parents: Vec<_> = outcome
        .frames
        .iter()
        .map(|p| p.parent().unwrap().parent().unwrap().to_path_buf())
        .collect();
    let mut expected = Vec::new();
    for scene in ["scene_00", "scene_01", "scene_02"] {
        for cond in ["global", "static"] {
            expected.push(root.join(scene).join(cond));
        }
    }
    assert_eq!(parents, expected);
    let check = outcome.check.expect("a check report");
    assert_eq!(check.frames, 3);
    assert_eq!(check.stages.len(), 6);
    assert_eq!(
        check.histogram.iter().sum::<u64>(),
        3 * config.output_len() as u64
    );
    assert!(check.psnr_db() > 20.0, "{check}");
}

/// The shipped int8 CAT against its float model on frames of scene 3, which the
/// model never trained on: at least 40 dB output PSNR (the target), and
/// no tensor clipped beyond the tails its calibration gives up. Its stripes and
/// checkers drive the up path's tensors to 3 to 5 times the ranges a calibration
/// on scenes 0 and 1 gives; the blob calibrated so gave 32 dB here, with 0.3 to
/// 1 % of those tensors clipped. The shipped blob's ranges are the calibration's
/// 99.99th percentiles widened by 1.25 (the card's recipe), which leave outside
/// the last 0.01 % of each tail of the calibration values, so held-out frames
/// may clip a few hundredths of a percent, ten times less than that gap.
#[test]
fn shipped_int8_model_covers_a_held_out_scene() {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    let float = FloatModel::read(workspace.join("models/micro/model.catf")).unwrap();
    let blob = std::fs::read(workspace.join("models/micro/model.cat8")).unwrap();
    let model = Model::parse(&blob).unwrap();
    let dir = temp_dir("held-out");
    synthesize(&SynthConfig {
        out: dir.clone(),
        scenes: 1,
        first_scene: 3,
        frames: 2,
        conditions: Condition::parse_list(&host_sim::data::synth::DEMO_CONDITIONS.join(","))
            .unwrap(),
        quiet: true,
        ..SynthConfig::default()
    })
    .unwrap();
    let (_, frames) = load_frames(&dir.join("scene_03"), 100, &float.config()).unwrap();
    assert_eq!(
        frames.len(),
        2 * host_sim::data::synth::DEMO_CONDITIONS.len()
    );
    let pixels: Vec<Vec<u8>> = frames.iter().map(|f| output_to_u8(f)).collect();
    let report = check(&float, &model, &pixels).unwrap();
    println!("{report}");
    assert!(report.psnr_db() >= 40.0, "{report}");
    let (stage, clipped) = report.worst_clipping().unwrap();
    assert!(clipped < 0.03, "stage {stage} clips {clipped} %\n{report}");
}

#[test]
fn errors_name_the_file() {
    let dir = temp_dir("errors");
    let calib = dir.join("calib");
    std::fs::create_dir_all(&calib).unwrap();
    write_pngs(&calib);
    let model_path = dir.join("m.catf");
    FloatModel::random(tiny_config(1), 6)
        .unwrap()
        .write(&model_path)
        .unwrap();
    let out = dir.join("m.cat8");

    let missing = dir.join("missing.catf");
    let e = quantize(&args(&missing, &calib, &out))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.catf"), "{e}");

    let corrupt = dir.join("corrupt.catf");
    let mut bytes = std::fs::read(&model_path).unwrap();
    bytes[40] ^= 1;
    std::fs::write(&corrupt, &bytes).unwrap();
    let e = quantize(&args(&corrupt, &calib, &out))
        .unwrap_err()
        .to_string();
    assert!(e.contains("corrupt.catf") && e.contains("CRC"), "{e}");

    let empty = dir.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    let e = quantize(&args(&model_path, &empty, &out))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("empty") && e.contains("no calibration images"),
        "{e}"
    );

    std::fs::write(calib.join("zz-broken.png"), b"not a png").unwrap();
    let e = quantize(&args(&model_path, &calib, &out))
        .unwrap_err()
        .to_string();
    assert!(e.contains("zz-broken.png"), "{e}");

    // A two-channel model cannot take gray or RGB frames.
    let two = dir.join("two.catf");
    FloatModel::random(tiny_config(2), 7)
        .unwrap()
        .write(&two)
        .unwrap();
    std::fs::remove_file(calib.join("zz-broken.png")).unwrap();
    let e = quantize(&args(&two, &calib, &out)).unwrap_err().to_string();
    assert!(e.contains("two.catf") && e.contains("2-channel"), "{e}");

    // No blob was written by any failed run.
    assert!(!out.exists());
    // An unwritable destination names itself and leaves no temporary file.
    // (Missing folders are created, so block the path with a regular file instead.)
    std::fs::write(dir.join("no-such-dir"), b"a file, not a folder").unwrap();
    let blocked = dir.join("no-such-dir").join("m.cat8");
    let e = quantize(&args(&model_path, &calib, &blocked))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no-such-dir"), "{e}");
}

#[test]
fn atomic_write_replaces_the_whole_file() {
    let dir = temp_dir("atomic");
    let path = dir.join("blob.cat8");
    std::fs::write(&path, vec![7u8; 1000]).unwrap();
    write_atomic(&path, b"short").unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), b"short");
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
}
