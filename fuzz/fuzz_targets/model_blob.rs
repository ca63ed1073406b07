//! Fuzzes the int8 model blob parser, `cat_int8::Model::parse`, and runs what it accepts.
//!
//! The input is one flag byte, then the blob; the flags can fix its declared length and
//! its CRC-32 (`cat_fuzz::sealed_file`, `docs/model-format.md`), so that mutations reach
//! the checks behind the checksum. The contract checked, "once accepted, running cannot fail on the
//! blob's account":
//!
//! * every accessor of an accepted model answers (each stage's layers and quantization,
//!   the output table: `tanh` or, for a residual model, corrections), and the arena it asks for is the planner's for its configuration;
//! * the owned copy (`QuantizedModel::from_model`) encodes to the very same bytes;
//! * the model runs on a deterministic input with an arena of `arena_bytes` (filled with
//!   garbage) on the reference, fast (its widest build, the AVX2 one and, with the weights
//!   laid out once in garbage-filled storage, `Prepared`), DSP and Helium backends, which
//!   give the same bytes and statistics. Any panic is a bug.
//!
//! An accepted blob whose configuration would take long to run (the image size is free
//! of the blob's size) is parsed and checked but not run: see [`cat_fuzz::MAX_RUN_MACS`].
#![no_main]

use cat_int8::format::{output_table_len, QuantizedModel};
use cat_int8::kernels::fast::{Fast, InstructionSet, Limited};
use cat_int8::kernels::prepared::Prepared;
use cat_int8::kernels::{dsp::Dsp, mve::Mve, Kernels};
use cat_int8::{arena_bytes, run, run_with, Model};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((flags, blob)) = cat_fuzz::sealed_file(data) else {
        return;
    };
    let Ok(model) = Model::parse(&blob) else {
        return;
    };
    let config = model.config();
    assert_eq!(Ok(model.arena_bytes()), arena_bytes(&config));
    assert_eq!(model.blob().len(), blob.len());
    assert_eq!(model.stage_count(), 2 * config.levels as usize);
    for s in 0..model.stage_count() {
        assert!(model.conv_layer(s).is_some_and(|l| l.is_consistent()));
        assert!(model.conv_output_quant(s).is_some());
        assert_eq!(model.norm_layer(s).is_some(), s > 0);
        assert_eq!(model.norm_output_quant(s).is_some(), s > 0);
        if let Some(n) = model.norm_layer(s) {
            assert!(n.is_consistent());
        }
    }
    let end = model.stage_count();
    assert!(model.conv_layer(end).is_none() && model.norm_layer(end).is_none());
    assert_eq!(model.tanh_table().len(), output_table_len(&config));
    let owned = QuantizedModel::from_model(&model);
    assert_eq!(owned.to_bytes().as_deref(), Ok(&blob[..]), "round trip");

    let macs = config.macs().expect("an accepted configuration is valid");
    if macs > cat_fuzz::MAX_RUN_MACS {
        return;
    }
    let input = cat_fuzz::model_input(config.input_len(), flags);
    let mut arena = vec![0xA5u8; model.arena_bytes()];
    let mut expected = vec![0u8; config.output_len()];
    let stats = run(&model, &input, &mut expected, &mut arena).expect("buffers are sized");
    assert_eq!(stats.macs, macs);
    let mut storage = vec![0xC3u8; Prepared::bytes(&model)];
    let prepared = Prepared::new(&model, &mut storage).expect("storage of Prepared::bytes");
    let avx2 = Limited(InstructionSet::Avx2);
    let backends: [&dyn Kernels; 5] = [&Fast, &avx2, &prepared, &Dsp, &Mve];
    for kernels in backends {
        arena.fill(0x5A);
        let mut out = vec![0u8; config.output_len()];
        let s = run_with(kernels, &model, &input, &mut out, &mut arena).expect("buffers are sized");
        assert_eq!(out, expected, "backend differs from the reference");
        assert_eq!(s, stats);
    }
});
