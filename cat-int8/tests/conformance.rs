//! Conformance: every backend against the reference, bit for bit, on random
//! layers (convolutions, transposed convolutions, every innermost kernel
//! shape, normalisation stages) and on whole models (random ones and any
//! `models/*.cat8` or `models/*/*.cat8` shipped with the repository).
//! Saturation counts and run statistics must match too. A new backend is
//! added to `backends()`.

mod common;

use cat_int8::config::StageKind;
use cat_int8::format::QuantizedModel;
use cat_int8::kernels::fast::{Baseline, Fast, InstructionSet, Limited};
use cat_int8::kernels::mve::Mve;
use cat_int8::kernels::panel::{LANES, MR};
use cat_int8::kernels::prepared::Prepared;
use cat_int8::kernels::{direct, dsp::Dsp, generic::Reference, ConvLayer, Kernels, NormLayer};
use cat_int8::quant::{quantize, QuantOptions};
use cat_int8::rng::SplitMix64;
use cat_int8::{run_with, Model, UNetConfig};
use common::layers::{Limits, RandomConv, RandomNorm};
use common::{frames, random_model, small_config, to_u8};
use std::path::Path;

/// The direct driver with its portable register block and requantization
/// (the reference for a layer it does not take), so that its bands,
/// offsets and stores are checked on every host, not only on AVX2 ones; its
/// band storage holds arbitrary values on entry (the driver must not
/// depend on them).
struct DirectPortable;

/// Band storage of arbitrary contents for [`DirectPortable`].
fn dirty_band() -> Vec<direct::Word> {
    let mut rng = SplitMix64::new(0xBAD);
    (0..direct::BAND)
        .map(|_| [rng.next_u64() as i16, rng.next_u64() as i16])
        .collect()
}

impl DirectPortable {
    /// The driver's output for `layer` of either kind, `None` (nothing
    /// written) where it does not take the layer.
    fn direct(layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> Option<u64> {
        let (micro, requantize) = (direct::micro, direct::requantize);
        direct::run(
            layer,
            input,
            output,
            micro,
            requantize,
            None,
            &mut dirty_band(),
        )
    }
}

impl Kernels for DirectPortable {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        Self::direct(layer, input, output).unwrap_or_else(|| Reference.conv(layer, input, output))
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        Self::direct(layer, input, output)
            .unwrap_or_else(|| Reference.conv_transposed(layer, input, output))
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        Reference.norm_act(layer, data)
    }
}

/// Every backend but the reference (and [`Prepared`], which needs a
/// model: [`check_model`] adds it).
fn backends() -> Vec<(&'static str, Box<dyn Kernels>)> {
    vec![
        ("fast", Box::new(Fast)),
        ("direct portable", Box::new(DirectPortable)),
        ("fast avx2", Box::new(Limited(InstructionSet::Avx2))),
        ("fast baseline", Box::new(Baseline)),
        ("dsp", Box::new(Dsp)),
        ("mve", Box::new(Mve)),
        #[cfg(feature = "tract")]
        (
            "tract",
            Box::new(cat_int8::kernels::tract::Tract::new().expect("an int8 kernel")),
        ),
    ]
}

/// Runs `layer` through the reference and every backend; returns the
/// reference's saturation count.
fn check_conv(c: &RandomConv, what: &str) -> u64 {
    let (bias, multiplier) = c.bytes();
    let layer = c.layer(&bias, &multiplier);
    assert!(layer.is_consistent());
    let apply = |k: &dyn Kernels, out: &mut [u8]| match c.shape.kind {
        StageKind::Down => k.conv(&layer, &c.input, out),
        StageKind::Up => k.conv_transposed(&layer, &c.input, out),
    };
    let mut expected = vec![0u8; c.shape.output_len()];
    let saturated = apply(&Reference, &mut expected);
    for (name, k) in backends() {
        // Stale bytes must not survive: every output is written.
        let mut out = vec![0x5Au8; c.shape.output_len()];
        let got = apply(k.as_ref(), &mut out);
        assert_eq!(out, expected, "{name}, {what}: {:?}", c.shape);
        assert_eq!(got, saturated, "{name}, {what}: saturation count");
    }
    saturated
}

/// Normalises `data` by `layer` with every backend: outputs and saturation counts must
/// equal the reference's, which the call returns.
fn check_norm(layer: &NormLayer<'_>, data: &[u8], what: &str) -> u64 {
    let mut expected = data.to_vec();
    let saturated = Reference.norm_act(layer, &mut expected);
    for (name, k) in backends() {
        let mut got = data.to_vec();
        let count = k.norm_act(layer, &mut got);
        assert_eq!(got, expected, "{name}, {what}");
        assert_eq!(count, saturated, "{name}, {what}: saturation count");
    }
    saturated
}

fn check_random_convs(kind: StageKind, seed: u64) {
    let mut rng = SplitMix64::new(seed);
    let (mut saturated, mut blocks, mut wide) = (0, 0, 0);
    for (limits, cases) in [
        (Limits::SMALL, 300),
        (Limits::LARGE, 60),
        (Limits::WIDE, 20),
    ] {
        for case in 0..cases {
            let c = RandomConv::new(&mut rng, kind, limits);
            saturated += check_conv(&c, &format!("case {case}"));
            // Several channel groups of the panel driver and several strips,
            // strips starting mid-row.
            let (w, pixels) = (
                c.shape.out_width,
                c.shape.output_len() / c.shape.out_channels,
            );
            blocks += usize::from(
                c.shape.out_channels > 2 * MR && pixels > LANES && !LANES.is_multiple_of(w),
            );
            wide += usize::from(w > 64);
        }
    }
    assert!(
        blocks > 0 && wide > 0 && saturated > 0,
        "{blocks} {wide} {saturated}"
    );
}

#[test]
fn conv_layers_match_reference() {
    check_random_convs(StageKind::Down, 31);
}

#[test]
fn transposed_conv_layers_match_reference() {
    check_random_convs(StageKind::Up, 32);
}

#[test]
fn every_innermost_kernel_shape_matches_reference() {
    let mut rng = SplitMix64::new(33);
    let mut checked = 0;
    cat_int8::conformance::innermost(&mut rng, |rng, shape| {
        check_conv(&RandomConv::with_shape(rng, shape), "innermost");
        checked += 1;
        Ok::<(), ()>(())
    })
    .unwrap();
    assert!(checked > 40, "{checked}");
}

#[test]
fn layers_past_the_stack_buffers_match_reference() {
    let mut rng = SplitMix64::new(35);
    for s in cat_int8::conformance::past_the_buffers() {
        check_conv(
            &RandomConv::with_shape(&mut rng, s),
            "past the stack buffers",
        );
    }
}

#[test]
fn layers_in_several_direct_bands_match_reference() {
    let mut rng = SplitMix64::new(37);
    for s in cat_int8::conformance::direct_bands() {
        let c = RandomConv::with_shape(&mut rng, s);
        // The driver takes the layer (else the test would check the
        // reference against itself).
        let (bias, multiplier) = c.bytes();
        let layer = c.layer(&bias, &multiplier);
        let mut out = vec![0u8; s.output_len()];
        let taken = DirectPortable::direct(&layer, &c.input, &mut out);
        assert!(taken.is_some(), "{s:?}");
        check_conv(&c, "several direct bands");
    }
}

/// The optimised backend's wider builds on the layers that take their less
/// common paths: 33 to 48 channels in the lanes, a reduction longer than
/// the strips held at once, more channel blocks than one weight buffer holds,
/// and requantization shifts 0, 32, 33 and 63 (the edges of the VNNI build's
/// three requantization forms); each also through the other backends.
#[test]
fn layers_on_the_uncommon_paths_match_reference() {
    let shape = cat_int8::conformance::square;
    let mut rng = SplitMix64::new(36);
    for (i, s) in [
        shape(StageKind::Down, 40, (6, 8), 40, (3, 4)),
        shape(StageKind::Up, 24, (3, 4), 44, (6, 8)),
        shape(StageKind::Down, 140, (4, 4), 32, (2, 2)),
        shape(StageKind::Down, 70, (40, 40), 60, (20, 20)),
        shape(StageKind::Up, 70, (10, 10), 60, (20, 20)),
    ]
    .into_iter()
    .enumerate()
    {
        let mut c = RandomConv::with_shape(&mut rng, s);
        check_conv(&c, &format!("uncommon {i}"));
        // The edges of the requantization's forms: 0, 32, 33 and 63.
        c.shift[0] = 63;
        c.shift[s.out_channels - 1] = 0;
        check_conv(&c, &format!("uncommon {i}, shifts 0 and 63"));
        c.shift.fill(32);
        check_conv(&c, &format!("uncommon {i}, shift 32"));
        c.shift.fill(33);
        check_conv(&c, &format!("uncommon {i}, shift 33"));
    }
}

/// Transposed convolutions to one to eight output channels (the U-Net's
/// last two layers, which the VNNI build computes with the four parity
/// classes at once): input channels not a multiple of four, one and more
/// than one group of strips a row, odd output sides, every kernel size, and
/// the edges of the requantization's forms.
#[test]
fn transposed_convs_to_few_channels_match_reference() {
    use cat_int8::conformance::output_side;
    let mut rng = SplitMix64::new(37);
    let mut checked = 0;
    for (c, (ih, iw)) in [
        (16, (48, 64)),
        (1, (1, 1)),
        (3, (5, 7)),
        (5, (9, 70)),
        (17, (6, 130)),
        (8, (3, 16)),
        (70, (2, 3)),
    ] {
        for (kernel, o) in [
            ((4, 4), 1),
            ((3, 4), 1),
            ((4, 3), 2),
            ((2, 1), 3),
            ((1, 2), 1),
            ((3, 3), 8),
            ((4, 4), 5),
        ] {
            let (Some(oh), Some(ow)) = (
                output_side(StageKind::Up, ih, kernel.0),
                output_side(StageKind::Up, iw, kernel.1),
            ) else {
                continue;
            };
            let mut s = cat_int8::conformance::square(StageKind::Up, c, (ih, iw), o, (oh, ow));
            s.kernel = kernel;
            let mut conv = RandomConv::with_shape(&mut rng, s);
            check_conv(&conv, &format!("few channels {checked}"));
            for shift in [0, 32, 33, 62, 63] {
                conv.shift[o - 1] = shift;
                check_conv(&conv, &format!("few channels {checked}, shift {shift}"));
            }
            checked += 1;
        }
    }
    assert!(checked > 30, "{checked}");
}

/// [`check_norm`] of a random layer on its data.
fn check_random_norm(r: &RandomNorm, what: &str) -> u64 {
    let params = r.params();
    let layer = r.layer(&params);
    assert!(layer.is_consistent());
    check_norm(&layer, &r.data, what)
}

#[test]
fn norm_layers_match_reference() {
    let mut rng = SplitMix64::new(34);
    let (mut tables, mut direct, mut clipped) = (0, 0, 0);
    for case in 0..200u32 {
        let mut r = RandomNorm::new(&mut rng, 1500);
        if case.is_multiple_of(10) {
            // Constant channels and huge gains: the edge cases of the table.
            let q = rng.next_u64() as u8;
            r.data[..r.pixels].fill(q);
            r.gamma[0] *= 1e4;
        }
        clipped += check_random_norm(&r, &format!("case {case}: {} pixels", r.pixels));
        if r.pixels > 256 {
            tables += 1;
        } else {
            direct += 1;
        }
    }
    assert!(tables > 50 && direct > 10 && clipped > 0);
}

/// Layers of up to 80 channels, most not a multiple of 16: the VNNI
/// build finds the moments of up to 16 channels before normalising them.
#[test]
fn norm_layers_of_many_channels_match_reference() {
    let mut rng = SplitMix64::new(35);
    let mut uneven = 0;
    for case in 0..40u32 {
        let r = RandomNorm::with_parts(&mut rng, 400, 40);
        uneven += usize::from(r.channels > 16 && !r.channels.is_multiple_of(16));
        let params = r.params();
        let layer = r.layer(&params);
        check_norm(
            &layer,
            &r.data,
            &format!("case {case}: {} channels", r.channels),
        );
    }
    assert!(
        uneven > 20,
        "{uneven} layers past 16 channels, not a multiple"
    );
}

/// Layers of 1 to 64 pixels a channel, which the VNNI build normalises
/// with the channels in the vector lanes (16 channels a batch): every
/// channel size, channel counts from 1 to 80 (most not a multiple of 16),
/// and extreme channels: constant, all -128 or 127, alternating ends (the
/// largest spread), one outlier; gains of zero, tiny and huge.
#[test]
fn norm_layers_of_small_channels_match_reference() {
    let mut rng = SplitMix64::new(38);
    let (mut uneven, mut clipped) = (0, 0);
    for pixels in 1..=64usize {
        for round in 0..3 {
            let mut r = RandomNorm::with_parts(&mut rng, 2, 40);
            uneven += usize::from(!r.channels.is_multiple_of(16));
            r.pixels = pixels;
            let mut data = Vec::with_capacity(r.channels * pixels);
            for c in 0..r.channels {
                let kind = rng.next_u64() % 8;
                let base = rng.next_u64() as u8;
                data.extend((0..pixels).map(|p| match kind {
                    0 => base,
                    1 => 0x80,
                    2 => 0x7F,
                    3 => [0x80, 0x7F][(p + c) % 2],
                    4 if p == c % pixels => base ^ 0x80,
                    4 => base,
                    _ => (rng.next_u64() % (1 + (rng.next_u64() % 256))) as u8 ^ base,
                }));
                match (round, rng.next_u64() % 8) {
                    (_, 0) => r.gamma[c] = 0.0,
                    (1, 1) => r.gamma[c] *= 1e4,
                    (2, 1) => r.gamma[c] *= 1e-4,
                    _ => {}
                }
            }
            r.data = data;
            let what = format!("{pixels} pixels, round {round}: {} channels", r.channels);
            clipped += check_random_norm(&r, &what);
        }
    }
    assert!(
        uneven > 150 && clipped > 0,
        "{uneven} uneven, {clipped} clipped"
    );
}

/// The normalisation layers of a quantized model (the gains and epsilons a
/// quantizer writes, which the random layers above rarely draw) on random
/// data: every backend against the reference.
#[test]
fn norm_layers_of_a_quantized_model_match_reference() {
    let config = UNetConfig::micro();
    let float = random_model(config, 6);
    let q = quantize(&float, &frames(&config, 0, 2), &QuantOptions::default()).unwrap();
    let model = Model::parse(&q.blob).unwrap();
    let mut rng = SplitMix64::new(37);
    let mut checked = 0;
    for s in 0..model.stage_count() {
        let Some(layer) = model.norm_layer(s) else {
            continue;
        };
        for spread in [4u64, 60, 256] {
            let data: Vec<u8> = (0..layer.channels * layer.pixels)
                .map(|_| (rng.next_u64() % spread) as u8 ^ 0x80)
                .collect();
            check_norm(&layer, &data, &format!("stage {s}, spread {spread}"));
            checked += 1;
        }
    }
    assert!(checked >= 30, "{checked}");
}

/// Runs a blob on `inputs` with every backend; outputs and statistics must
/// equal the reference's. Returns the number of inputs checked.
fn check_model(blob: &[u8], inputs: &[Vec<u8>], what: &str) -> usize {
    let model = Model::parse(blob).unwrap_or_else(|e| panic!("{what}: {e}"));
    let config = model.config();
    let mut arena = vec![0u8; model.arena_bytes()];
    for (i, input) in inputs.iter().enumerate() {
        let mut expected = vec![0u8; config.output_len()];
        let stats = run_with(&Reference, &model, input, &mut expected, &mut arena).unwrap();
        // The prepared layout in storage filled with garbage first.
        let mut storage = vec![0x5Au8; Prepared::bytes(&model)];
        let prepared = Prepared::new(&model, &mut storage).unwrap();
        if Fast::widest() >= InstructionSet::Avx2 {
            assert_eq!(prepared.laid_out(), model.stage_count(), "{what}");
        }
        let mut all = backends();
        all.push(("fast prepared", Box::new(prepared)));
        for (name, k) in all {
            let mut out = vec![0u8; config.output_len()];
            arena.fill(0xA5);
            let got = run_with(k.as_ref(), &model, input, &mut out, &mut arena).unwrap();
            assert_eq!(out, expected, "{name}, {what}, input {i}");
            assert_eq!(got, stats, "{name}, {what}, input {i}: statistics");
        }
    }
    inputs.len()
}

/// Inputs for `config`: a smooth frame and uniform noise.
fn inputs(config: &UNetConfig, seed: u64) -> Vec<Vec<u8>> {
    let mut rng = SplitMix64::new(seed);
    let noise = (0..config.input_len())
        .map(|_| rng.next_u64() as u8)
        .collect();
    vec![to_u8(&frames(config, seed, 1)[0]), noise]
}

/// Overwrites every weight with a uniform int8 value and every zero point
/// with a random one: full-range products and heavy saturation.
fn scramble(model: &mut QuantizedModel, seed: u64) {
    let mut rng = SplitMix64::new(seed);
    for stage in &mut model.stages {
        for w in &mut stage.conv.weights {
            *w = rng.next_u64() as i8;
        }
        stage.conv.output_zero_point = rng.next_u64() as i8;
        if let Some(n) = &mut stage.norm {
            n.output_zero_point = rng.next_u64() as i8;
        }
    }
}

#[test]
fn whole_models_match_reference() {
    let mut odd = small_config(3);
    odd.innermost_kernel = (1, 2);
    let mut residual = small_config(3);
    residual.residual = true;
    for (name, config) in [
        ("micro", UNetConfig::micro()),
        ("small rgb", small_config(3)),
        ("small rgb, 1 x 2 innermost", odd),
        ("small rgb, residual output", residual),
    ] {
        let float = random_model(config, 5);
        let q = quantize(&float, &frames(&config, 0, 2), &QuantOptions::default()).unwrap();
        let input = inputs(&config, 40);
        check_model(&q.blob, &input, name);
        let mut scrambled = q.model.clone();
        scramble(&mut scrambled, 41);
        check_model(
            &scrambled.to_bytes().unwrap(),
            &input,
            &format!("{name}, scrambled"),
        );
    }
}

#[test]
fn shipped_models_match_reference() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models");
    let Ok(entries) = std::fs::read_dir(&dir) else {
        println!("skipped: no {} folder", dir.display());
        return;
    };
    // models/*.cat8 and models/*/*.cat8 (a model folder such as models/micro).
    let entries: Vec<_> = entries.filter_map(|e| e.ok().map(|e| e.path())).collect();
    let nested = entries
        .iter()
        .filter(|p| p.is_dir())
        .filter_map(|d| std::fs::read_dir(d).ok())
        .flat_map(|d| d.filter_map(|e| e.ok().map(|e| e.path())))
        .collect::<Vec<_>>();
    let mut paths: Vec<_> = entries
        .into_iter()
        .chain(nested)
        .filter(|p| p.extension().is_some_and(|e| e == "cat8"))
        .collect();
    paths.sort();
    if paths.is_empty() {
        println!("skipped: no .cat8 model in {}", dir.display());
    }
    for path in paths {
        let blob = std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let config = Model::parse(&blob)
            .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
            .config();
        let n = check_model(&blob, &inputs(&config, 50), &path.display().to_string());
        println!(
            "{}: {n} inputs bit-identical on every backend",
            path.display()
        );
    }
}
