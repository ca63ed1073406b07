//! Fuzzes the float model parser, `cat_int8::float::FloatModel::from_bytes` (`.catf`), and
//! runs what it accepts.
//!
//! The input is one flag byte, then the file; the flags can fix its declared length and
//! its CRC-32 (`cat_fuzz::sealed_file`), so that mutations reach the checks behind the
//! checksum. The contract checked:
//!
//! * the parser never allocates more than the file's own values need (a small file that
//!   declares a huge network is rejected before allocating it; libFuzzer's `-rss_limit_mb`
//!   and `-malloc_limit_mb` catch a violation);
//! * an accepted model holds exactly the configuration's parameters and encodes to the
//!   very same bytes;
//! * it runs (the float reference forward pass) on a deterministic input, giving an output
//!   of the configuration's size. Any panic is a bug.
//!
//! An accepted model whose configuration would take long to run is checked but not run:
//! see [`cat_fuzz::MAX_RUN_MACS`].
#![no_main]

use cat_int8::float::FloatModel;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Some((flags, file)) = cat_fuzz::sealed_file(data) else {
        return;
    };
    let Ok(model) = FloatModel::from_bytes(&file) else {
        return;
    };
    let config = model.config();
    let params = config
        .parameter_count()
        .expect("an accepted configuration is valid");
    assert_eq!(model.value_count() as u64, params);
    assert_eq!(model.to_bytes(), file, "round trip");

    let macs = config.macs().expect("an accepted configuration is valid");
    if macs > cat_fuzz::MAX_RUN_MACS {
        return;
    }
    let input = cat_fuzz::model_input(config.input_len(), flags);
    let out = model
        .forward_u8(&input)
        .expect("the input has the model's size");
    assert_eq!(out.len(), config.output_len());
});
