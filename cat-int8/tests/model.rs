//! Whole-model tests: quantize a random float model, run it in int8, compare
//! with the float reference.

mod common;

use cat_int8::float::FloatModel;
use cat_int8::quant::{self, QuantError, QuantOptions, RangeMethod, WeightGranularity};
use cat_int8::{run, Model, RunError, UNetConfig};
use common::{frames, psnr, random_model, small_config, to_u8};
use std::time::Instant;

/// PSNR of the int8 output against the float output, and the SNR relative to
/// the float output's own variance (a random net's output has a small range,
/// which flatters PSNR).
fn compare(float: &FloatModel, blob: &[u8], eval: &[Vec<f32>]) -> (f64, f64, u8) {
    let model = Model::parse(blob).unwrap();
    let config = float.config();
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut out = vec![0u8; config.output_len()];
    let (mut p, mut snr, mut worst) = (0.0, 0.0, 0u8);
    for frame in eval {
        let input = to_u8(frame);
        run(&model, &input, &mut out, &mut arena).unwrap();
        let f = float.forward(frame).unwrap();
        let got: Vec<f32> = out.iter().map(|&v| v as f32 / 255.0).collect();
        p += psnr(&got, &f);
        let mean = f.iter().map(|&v| v as f64).sum::<f64>() / f.len() as f64;
        let var = f.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / f.len() as f64;
        let mse = got
            .iter()
            .zip(&f)
            .map(|(&a, &b)| (a as f64 - b as f64).powi(2))
            .sum::<f64>()
            / f.len() as f64;
        snr += 10.0 * (var / mse).log10();
        let fu8 = cat_int8::float::output_to_u8(&f);
        worst = worst.max(
            out.iter()
                .zip(&fu8)
                .map(|(a, b)| a.abs_diff(*b))
                .max()
                .unwrap(),
        );
    }
    let n = eval.len() as f64;
    (p / n, snr / n, worst)
}

#[test]
fn micro_int8_tracks_float_reference() {
    let config = UNetConfig::micro();
    let calib = frames(&config, 0, 6);
    let eval = frames(&config, 100, 3);
    for (name, float) in [
        ("reference init", FloatModel::random(config, 1).unwrap()),
        ("random biases", random_model(config, 2)),
    ] {
        let t = Instant::now();
        let q = quant::quantize(&float, &calib, &QuantOptions::default()).unwrap();
        let quantize_time = t.elapsed();
        let (p, snr, worst) = compare(&float, &q.blob, &eval);
        println!(
            "micro, {name}: int8 vs float PSNR {p:.1} dB, SNR {snr:.1} dB, worst pixel {worst} \
             levels (quantized in {quantize_time:.2?})"
        );
        // Observed: about 48 dB PSNR and 27 dB SNR.
        assert!(p > 40.0, "{name}: PSNR {p}");
        assert!(snr > 20.0, "{name}: SNR {snr}");
    }
}

#[test]
fn options_all_produce_valid_models() {
    let config = small_config(3);
    let float = random_model(config, 3);
    let calib = frames(&config, 0, 4);
    let eval = frames(&config, 50, 2);
    let mut by_bits = Vec::new();
    for method in [
        RangeMethod::MinMax,
        RangeMethod::Percentile(99.99),
        RangeMethod::Mse,
    ] {
        for granularity in [WeightGranularity::PerChannel, WeightGranularity::PerTensor] {
            for bits in [8, 6, 4] {
                for bias_correction in [false, true] {
                    let mut o = QuantOptions::default();
                    o.activation_range = method;
                    o.weight_granularity = granularity;
                    o.weight_bits = bits;
                    o.bias_correction = bias_correction;
                    let q = quant::quantize(&float, &calib, &o).unwrap();
                    let limit = (1i32 << (bits - 1)) - 1;
                    assert!(q
                        .model
                        .stages
                        .iter()
                        .flat_map(|s| &s.conv.weights)
                        .all(|&w| (w as i32).abs() <= limit));
                    let (p, _, _) = compare(&float, &q.blob, &eval);
                    assert!(p > 25.0, "{o:?}: {p}");
                    if method == RangeMethod::Mse
                        && granularity == WeightGranularity::PerChannel
                        && !bias_correction
                    {
                        by_bits.push((bits, p));
                    }
                }
            }
        }
    }
    println!("PSNR by weight bits: {by_bits:?}");
    assert!(
        by_bits[0].1 > by_bits[2].1,
        "8-bit must beat 4-bit: {by_bits:?}"
    );
}

#[test]
fn report_lists_every_stage() {
    let config = small_config(1);
    let float = random_model(config, 4);
    let q = quant::quantize(&float, &frames(&config, 0, 2), &QuantOptions::default()).unwrap();
    let text = q.report.to_string();
    println!("{text}");
    assert_eq!(q.report.stages.len(), 8);
    assert!(q.report.stages[0].norm_output.is_none());
    for st in &q.report.stages {
        let t = st.conv_output;
        assert!(t.range.0 <= 0.0 && t.range.1 >= 0.0 && t.scale > 0.0);
        assert!(t.observed.0 <= t.observed.1);
    }
    // Up-path normalisation outputs follow a ReLU: zero point -128.
    assert!(q.report.stages[4..]
        .iter()
        .all(|s| s.norm_output.unwrap().zero_point == -128));
    assert_eq!(text.lines().count(), 3 + 8);
}

#[test]
fn tanh_table_maps_pre_tanh_values_to_pixels() {
    let config = small_config(1);
    let float = random_model(config, 5);
    let q = quant::quantize(&float, &frames(&config, 0, 2), &QuantOptions::default()).unwrap();
    let model = Model::parse(&q.blob).unwrap();
    let (scale, zp) = model.conv_output_quant(model.stage_count() - 1).unwrap();
    let table = model.tanh_table();
    for q in -128i32..=127 {
        let x = scale as f64 * (q - zp) as f64;
        let want = (255.0 * (x.tanh() * 0.5 + 0.5)).round() as i32;
        assert!(
            (table[q as i8 as u8 as usize] as i32 - want).abs() <= 0,
            "{q}"
        );
    }
    // Monotone in q.
    for q in -128i32..127 {
        assert!(table[q as i8 as u8 as usize] <= table[(q + 1) as i8 as u8 as usize]);
    }
}

#[test]
fn run_checks_buffers_up_front() {
    let config = small_config(1);
    let q = quant::quantize(
        &random_model(config, 6),
        &frames(&config, 0, 1),
        &QuantOptions::default(),
    )
    .unwrap();
    let model = Model::parse(&q.blob).unwrap();
    let n = model.arena_bytes();
    let input = vec![7u8; config.input_len()];
    let mut out = vec![0u8; config.output_len()];
    let mut arena = vec![0u8; n + 100];
    assert_eq!(
        run(&model, &input[1..], &mut out, &mut arena),
        Err(RunError::InputLength {
            expected: 768,
            found: 767
        })
    );
    let mut short = vec![0u8; config.output_len() - 1];
    assert!(matches!(
        run(&model, &input, &mut short, &mut arena),
        Err(RunError::OutputLength { .. })
    ));
    assert_eq!(
        run(&model, &input, &mut out, &mut arena[..n - 1]),
        Err(RunError::ArenaTooSmall {
            needed: n,
            found: n - 1
        })
    );
    assert_eq!(
        out,
        vec![0u8; config.output_len()],
        "nothing written on error"
    );
    let stats = run(&model, &input, &mut out, &mut arena[..n]).unwrap();
    assert_eq!(stats.macs, config.macs().unwrap());
    let e = RunError::ArenaTooSmall {
        needed: 9,
        found: 3,
    }
    .to_string();
    assert!(e.contains('9') && e.contains('3'));
}

#[test]
fn run_does_not_depend_on_arena_contents() {
    let config = small_config(3);
    let float = random_model(config, 7);
    let q = quant::quantize(&float, &frames(&config, 0, 2), &QuantOptions::default()).unwrap();
    let model = Model::parse(&q.blob).unwrap();
    let input = to_u8(&frames(&config, 9, 1)[0]);
    let mut a = vec![0u8; model.arena_bytes()];
    let mut b: Vec<u8> = (0..model.arena_bytes() + 31)
        .map(|i| (i * 37) as u8)
        .collect();
    let mut out_a = vec![0u8; config.output_len()];
    let mut out_b = vec![1u8; config.output_len()];
    let sa = run(&model, &input, &mut out_a, &mut a).unwrap();
    let sb = run(&model, &input, &mut out_b, &mut b).unwrap();
    assert_eq!(out_a, out_b);
    assert_eq!(sa, sb);
    // Different inputs give different outputs (the network is not constant).
    let other = to_u8(&frames(&config, 10, 1)[0]);
    run(&model, &other, &mut out_b, &mut b).unwrap();
    assert_ne!(out_a, out_b);
}

#[test]
fn quantizer_rejects_bad_input() {
    let config = small_config(1);
    let float = random_model(config, 8);
    let calib = frames(&config, 0, 1);
    let o = QuantOptions::default();
    assert_eq!(
        quant::quantize(&float, &[], &o).unwrap_err(),
        QuantError::NoCalibration
    );
    let e = quant::quantize(&float, &[vec![0.5; 10]], &o).unwrap_err();
    assert_eq!(
        e,
        QuantError::FrameLength {
            index: 0,
            expected: 768,
            found: 10
        }
    );
    assert!(e.to_string().contains("frame 0"));
    let mut nan = calib[0].clone();
    nan[5] = f32::NAN;
    assert_eq!(
        quant::quantize(&float, &[calib[0].clone(), nan], &o).unwrap_err(),
        QuantError::NonFiniteFrame { index: 1 }
    );
    let mut bad = o;
    bad.weight_bits = 5;
    assert_eq!(
        quant::quantize(&float, &calib, &bad).unwrap_err(),
        QuantError::WeightBits(5)
    );
    bad = o;
    bad.activation_range = RangeMethod::Percentile(120.0);
    assert!(matches!(
        quant::quantize(&float, &calib, &bad),
        Err(QuantError::Percentile(_))
    ));
    let mut broken = float.clone();
    broken.stages_mut()[3].weight_mut()[0] = f32::INFINITY;
    assert_eq!(
        quant::quantize(&broken, &calib, &o).unwrap_err(),
        QuantError::NonFiniteModel { stage: 3 }
    );
}

/// Cross-platform regression: the same seeds must give the same blob and
/// output bytes on every platform (x86_64, aarch64, Cortex-M). Computed on
/// x86_64 and checked under qemu-aarch64; a change of the quantizer or the
/// kernels changes them deliberately.
#[test]
fn seeded_model_gives_known_bytes() {
    let config = small_config(3);
    let float = random_model(config, 9);
    let q = quant::quantize(&float, &frames(&config, 0, 3), &QuantOptions::default()).unwrap();
    let model = Model::parse(&q.blob).unwrap();
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut out = vec![0u8; config.output_len()];
    run(
        &model,
        &to_u8(&frames(&config, 77, 1)[0]),
        &mut out,
        &mut arena,
    )
    .unwrap();
    // Both files end in the CRC of their contents; the output is hashed here.
    let stored = |b: &[u8]| u32::from_le_bytes(b[b.len() - 4..].try_into().unwrap());
    let float_crc = stored(&float.to_bytes());
    let blob_crc = stored(&q.blob);
    let out_crc = cat_int8::crc32(&out);
    println!("float {float_crc:08x} blob {blob_crc:08x} output {out_crc:08x}");
    assert_eq!(
        (float_crc, blob_crc, out_crc),
        (0x986d_29e6, 0x6ac9_bbe7, 0x5d38_736f)
    );
}

/// Frames on the u8 grid, as `check` feeds them to both models.
fn on_grid(frames: Vec<Vec<f32>>, lo: f32, span: f32) -> Vec<Vec<u8>> {
    frames
        .into_iter()
        .map(|f| to_u8(&f.iter().map(|&v| lo + span * v).collect::<Vec<f32>>()))
        .collect()
}

/// The per-stage check finds what a calibration does not cover: min-max
/// ranges without headroom clip nothing of their own calibration frames, frames
/// of higher contrast than the calibration's are clipped and lose accuracy,
/// and headroom widens every range by its factor and clips less.
#[test]
fn check_finds_frames_the_calibration_does_not_cover() {
    let config = small_config(1);
    let float = random_model(config, 11);
    // Low-contrast calibration frames, full-contrast held-out ones.
    let calib = on_grid(frames(&config, 0, 4), 0.4, 0.2);
    let held = on_grid(frames(&config, 50, 4), 0.0, 1.0);
    let calib_f: Vec<Vec<f32>> = calib
        .iter()
        .map(|f| cat_int8::float::input_from_u8(f))
        .collect();
    let mut o = QuantOptions::default();
    o.activation_range = RangeMethod::MinMax;
    o.headroom = 1.0;
    let tight = quant::quantize(&float, &calib_f, &o).unwrap();
    o.headroom = 2.0;
    let wide = quant::quantize(&float, &calib_f, &o).unwrap();
    let last = tight.report.stages.len() - 1;
    for (s, (t, w)) in tight
        .report
        .stages
        .iter()
        .zip(&wide.report.stages)
        .enumerate()
    {
        let pairs = [(t.conv_output, w.conv_output, s == last)]
            .into_iter()
            .chain(t.norm_output.zip(w.norm_output).map(|(a, b)| (a, b, false)));
        for (a, b, pre_tanh) in pairs {
            assert_eq!(a.observed, b.observed);
            // The pre-tanh range is clipped where tanh saturates.
            let limit = if pre_tanh {
                quant::TANH_CLIP as f32
            } else {
                f32::INFINITY
            };
            assert_eq!((2.0 * a.range.0).max(-limit), b.range.0, "stage {s}");
            assert_eq!((2.0 * a.range.1).min(limit), b.range.1, "stage {s}");
        }
    }
    let tight_model = Model::parse(&tight.blob).unwrap();
    let own = quant::check(&float, &tight_model, &calib).unwrap();
    println!("calibration frames:\n{own}");
    for st in &own.stages {
        assert_eq!(st.output.clipped, 0, "{own}");
        assert_eq!(st.input.map_or(0, |t| t.clipped), 0, "{own}");
    }
    let tight_held = quant::check(&float, &tight_model, &held).unwrap();
    let wide_held = quant::check(&float, &Model::parse(&wide.blob).unwrap(), &held).unwrap();
    println!("held-out frames, no headroom:\n{tight_held}\nheadroom 2:\n{wide_held}");
    let (stage, clipped) = tight_held.worst_clipping().unwrap();
    assert!(clipped > 1.0, "stage {stage}: {clipped} %");
    assert!(tight_held.psnr_db() < own.psnr_db() - 3.0);
    let total = |r: &quant::CheckReport| -> u64 {
        r.stages
            .iter()
            .map(|s| s.output.clipped + s.input.map_or(0, |t| t.clipped))
            .sum()
    };
    assert!(total(&wide_held) < total(&tight_held) / 2);
    assert!(wide_held.psnr_db() > tight_held.psnr_db());
}

#[test]
fn headroom_below_one_is_rejected() {
    let config = small_config(1);
    let float = random_model(config, 12);
    let mut o = QuantOptions::default();
    for h in [0.5, f64::NAN, f64::INFINITY] {
        o.headroom = h;
        let e = quant::quantize(&float, &frames(&config, 0, 1), &o).unwrap_err();
        assert!(matches!(e, QuantError::Headroom(_)), "{e}");
    }
}

/// `run_observed` runs the same inference as `run` and shows each stage's
/// convolution input and output once, in order, with the shapes' lengths.
#[test]
fn run_observed_shows_every_stage() {
    let config = small_config(1);
    let float = random_model(config, 13);
    let q = quant::quantize(&float, &frames(&config, 0, 2), &QuantOptions::default()).unwrap();
    let model = Model::parse(&q.blob).unwrap();
    let input = to_u8(&frames(&config, 60, 1)[0]);
    let mut arena = vec![0u8; model.arena_bytes()];
    let mut expected = vec![0u8; config.output_len()];
    let stats = run(&model, &input, &mut expected, &mut arena).unwrap();
    let mut seen = Vec::new();
    let mut out = vec![0u8; config.output_len()];
    let observed = cat_int8::run_observed(
        &cat_int8::kernels::generic::Reference,
        &model,
        &input,
        &mut out,
        &mut arena,
        |s, conv_in, conv_out| seen.push((s, conv_in.to_vec(), conv_out.len())),
    )
    .unwrap();
    assert_eq!((out, observed), (expected, stats));
    let shapes = config.shapes().unwrap();
    assert_eq!(seen.len(), shapes.len());
    for (k, (s, conv_in, out_len)) in seen.iter().enumerate() {
        let sh = shapes.stages()[k];
        assert_eq!(
            (*s, conv_in.len(), *out_len),
            (k, sh.input_len(), sh.output_len())
        );
    }
    // Stage 0 reads the image as p - 128.
    let image: Vec<u8> = input.iter().map(|&p| p ^ 0x80).collect();
    assert_eq!(seen[0].1, image);
}
