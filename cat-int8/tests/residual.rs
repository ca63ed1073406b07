//! Residual output (`UNetConfig::residual`): the network's correction is added
//! to its input. A zero correction passes the image through exactly, in float
//! and in int8 on every backend; the flag round-trips through both files and
//! is checked on reading; a quantized residual model tracks its float model.

mod common;

use cat_int8::config::ConfigError;
use cat_int8::float::FloatModel;
use cat_int8::format::{
    blob_bytes, OutputMap, OutputTable, QuantizedModel, CORRECTION_LEN, TANH_LEN,
};
use cat_int8::kernels::{
    dsp::Dsp, fast::Fast, generic::Reference, mve::Mve, prepared::Prepared, Kernels,
};
use cat_int8::quant::{self, QuantOptions};
use cat_int8::rng::SplitMix64;
use cat_int8::{run, run_with, FormatError, Model, UNetConfig};
use common::{fix_crc, frames, psnr, random_model, small_config, to_u8};

/// Offset of the configuration's flag byte in both files.
const FLAGS: usize = 16 + 5;

fn residual(mut config: UNetConfig) -> UNetConfig {
    config.residual = true;
    config
}

/// `float` with the last stage's weights and biases zeroed: `z = 0` everywhere.
fn zero_last_stage(mut float: FloatModel) -> FloatModel {
    let last = float.stages_mut().last_mut().unwrap();
    last.weight_mut().fill(0.0);
    last.bias_mut().fill(0.0);
    float
}

/// The output of `blob` on `input` with every backend (the prepared one included).
fn outputs(blob: &[u8], input: &[u8]) -> Vec<(&'static str, Vec<u8>)> {
    let model = Model::parse(blob).unwrap();
    let mut storage = vec![0u8; Prepared::bytes(&model)];
    let prepared = Prepared::new(&model, &mut storage).unwrap();
    let backends: Vec<(&'static str, &dyn Kernels)> = vec![
        ("reference", &Reference),
        ("fast", &Fast),
        ("dsp", &Dsp),
        ("mve", &Mve),
        ("prepared", &prepared),
    ];
    let mut arena = vec![0u8; model.arena_bytes()];
    backends
        .into_iter()
        .map(|(name, k)| {
            let mut out = vec![0u8; model.config().output_len()];
            run_with(k, &model, input, &mut out, &mut arena).unwrap();
            (name, out)
        })
        .collect()
}

#[test]
fn zero_correction_passes_the_input_through() {
    for channels in [1, 3] {
        let config = residual(small_config(channels));
        let float = zero_last_stage(random_model(config, 3));
        let calib = frames(&config, 0, 3);
        for f in &calib {
            assert_eq!(&float.forward(f).unwrap(), f, "float, {channels} channels");
        }
        let q = quant::quantize(&float, &calib, &QuantOptions::default()).unwrap();
        // A smooth frame and full-range noise (0 and 255 included).
        let mut rng = SplitMix64::new(4);
        let mut noise: Vec<u8> = (0..config.input_len())
            .map(|_| rng.next_u64() as u8)
            .collect();
        noise[0] = 0;
        noise[1] = 255;
        for input in [to_u8(&frames(&config, 50, 1)[0]), noise] {
            for (name, out) in outputs(&q.blob, &input) {
                assert_eq!(out, input, "int8 {name}, {channels} channels");
            }
        }
        // Without the flag the same weights give a flat grey image instead.
        let mut plain = config;
        plain.residual = false;
        let mut bytes = float.to_bytes();
        bytes[FLAGS] = 0;
        fix_crc(&mut bytes);
        let direct = FloatModel::from_bytes(&bytes).unwrap();
        assert_eq!(direct.config(), plain);
        assert!(direct.forward(&calib[0]).unwrap().iter().all(|&y| y == 0.5));
    }
}

#[test]
fn every_backend_gives_the_same_residual_output() {
    let config = residual(small_config(3));
    let float = random_model(config, 8);
    let q = quant::quantize(&float, &frames(&config, 0, 2), &QuantOptions::default()).unwrap();
    let input = to_u8(&frames(&config, 60, 1)[0]);
    let all = outputs(&q.blob, &input);
    for (name, out) in &all[1..] {
        assert_eq!(out, &all[0].1, "{name}");
    }
    // The output is the input moved by the table's corrections, clamped.
    let model = Model::parse(&q.blob).unwrap();
    let OutputTable::Residual(table) = model.output_table() else {
        panic!("a residual model has a correction table");
    };
    assert_eq!(table.len(), CORRECTION_LEN);
    assert_ne!(all[0].1, input, "a random correction changes the image");
}

#[test]
fn residual_int8_tracks_float_reference() {
    let config = residual(UNetConfig::micro());
    let calib = frames(&config, 0, 6);
    let eval = frames(&config, 100, 3);
    for (name, float) in [
        ("reference init", FloatModel::random(config, 1).unwrap()),
        ("random biases", random_model(config, 2)),
    ] {
        let q = quant::quantize(&float, &calib, &QuantOptions::default()).unwrap();
        let model = Model::parse(&q.blob).unwrap();
        let mut arena = vec![0u8; model.arena_bytes()];
        let mut out = vec![0u8; config.output_len()];
        let (mut p, mut change) = (0.0, 0.0);
        for frame in &eval {
            let input = to_u8(frame);
            run(&model, &input, &mut out, &mut arena).unwrap();
            let f = float.forward(frame).unwrap();
            let got: Vec<f32> = out.iter().map(|&v| v as f32 / 255.0).collect();
            p += psnr(&got, &f);
            change += psnr(&f, frame);
        }
        let (p, change) = (p / eval.len() as f64, change / eval.len() as f64);
        println!(
            "micro residual, {name}: int8 vs float PSNR {p:.1} dB (float output vs its input \
             {change:.1} dB)"
        );
        assert!(p > 40.0, "{name}: PSNR {p}");
        // The float correction is not negligible: the comparison measures something.
        assert!(
            change < p,
            "{name}: correction {change} dB, int8 error {p} dB"
        );
    }
}

#[test]
fn residual_flag_round_trips_through_both_files() {
    let config = residual(small_config(3));
    let float = random_model(config, 5);
    let bytes = float.to_bytes();
    assert_eq!(bytes[FLAGS], 1);
    let back = FloatModel::from_bytes(&bytes).unwrap();
    assert!(back.config().residual);
    assert_eq!(back, float);

    let q = quant::quantize(&float, &frames(&config, 0, 2), &QuantOptions::default()).unwrap();
    assert_eq!(q.blob[FLAGS], 1);
    assert!(matches!(q.model.output, OutputMap::Residual(_)));
    let model = Model::parse(&q.blob).unwrap();
    assert_eq!(model.config(), config);
    assert_eq!(q.blob.len(), blob_bytes(&config).unwrap());
    let owned = QuantizedModel::from_model(&model);
    assert_eq!(owned, q.model);
    assert_eq!(owned.to_bytes().unwrap(), q.blob);

    // The same network without the flag: the old layout, flag byte zero, a 256-byte table.
    let mut plain = config;
    plain.residual = false;
    assert_eq!(
        blob_bytes(&config).unwrap(),
        blob_bytes(&plain).unwrap() + CORRECTION_LEN - TANH_LEN
    );
    let old = random_model(plain, 5);
    assert_eq!(old.to_bytes()[FLAGS], 0);
    let qo = quant::quantize(&old, &frames(&plain, 0, 2), &QuantOptions::default()).unwrap();
    assert_eq!(qo.blob[FLAGS], 0);
    assert_eq!(
        Model::parse(&qo.blob).unwrap().output_table(),
        OutputTable::Tanh(&qo.blob[qo.blob.len() - 4 - TANH_LEN..qo.blob.len() - 4])
    );
    // An owned model whose table kind contradicts the flag does not encode.
    let mut wrong = qo.model.clone();
    wrong.output = OutputMap::Residual([0; 256]);
    assert_eq!(
        wrong.to_bytes(),
        Err(FormatError::Inconsistent(
            "output table kind does not match the residual flag"
        ))
    );
}

#[test]
fn bad_residual_files_are_rejected() {
    let config = residual(small_config(1));
    let float = random_model(config, 6);
    let q = quant::quantize(&float, &frames(&config, 0, 2), &QuantOptions::default()).unwrap();
    let edit = |blob: &[u8], f: &dyn Fn(&mut Vec<u8>)| {
        let mut b = blob.to_vec();
        f(&mut b);
        fix_crc(&mut b);
        Model::parse(&b).err()
    };
    // Unknown flag bits.
    assert_eq!(
        edit(&q.blob, &|b| b[FLAGS] = 3),
        Some(FormatError::Inconsistent("unknown configuration flags"))
    );
    // A correction beyond the u8 range, either way (i16::MIN has no i16 magnitude).
    let end = q.blob.len() - 4;
    for bad in [256i16, -256, i16::MIN, i16::MAX] {
        assert_eq!(
            edit(&q.blob, &|b| b[end - 2..end]
                .copy_from_slice(&bad.to_le_bytes())),
            Some(FormatError::Inconsistent(
                "a correction of the residual output table is outside [-255, 255]"
            )),
            "correction {bad}"
        );
    }
    assert_eq!(
        edit(&q.blob, &|b| b[end - 2..end]
            .copy_from_slice(&(-255i16).to_le_bytes())),
        None
    );
    // The flag set on a blob laid out without it: the length disagrees.
    let mut plain = config;
    plain.residual = false;
    let old = quant::quantize(
        &random_model(plain, 6),
        &frames(&plain, 0, 2),
        &QuantOptions::default(),
    )
    .unwrap();
    assert!(edit(&old.blob, &|b| b[FLAGS] = 1).is_some());
    // A residual network must map its channels one to one.
    let mut rgb_to_gray = small_config(3);
    rgb_to_gray.out_channels = 1;
    rgb_to_gray.residual = true;
    assert_eq!(
        rgb_to_gray.validate(),
        Err(ConfigError::Residual {
            input: 3,
            output: 1
        })
    );
    let mut f = FloatModel::zeros(small_config(3)).unwrap().to_bytes();
    f[16 + 2] = 1; // one output channel: a valid RGB to gray network...
    f[FLAGS] = 1; // ...that cannot be residual
    fix_crc(&mut f);
    assert_eq!(
        FloatModel::from_bytes(&f).err(),
        Some(FormatError::Config(ConfigError::Residual {
            input: 3,
            output: 1
        }))
    );
}
