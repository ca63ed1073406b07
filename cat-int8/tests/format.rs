//! Both model files: round trips, and rejection of truncated, corrupted,
//! wrong-version and inconsistent files; random mutations never panic.

mod common;

use cat_int8::float::{FileError, FloatModel};
use cat_int8::format::{QuantizedModel, ENTRY_LEN, HEADER_LEN, NORM_HEADER_LEN, PARAMS_HEADER_LEN};
use cat_int8::quant::{self, QuantOptions};
use cat_int8::rng::SplitMix64;
use cat_int8::{run, FormatError, Model};
use common::{fix_crc, frames, random_model, small_config};

fn small_blob(seed: u64) -> Vec<u8> {
    let config = small_config(3);
    let float = random_model(config, seed);
    quant::quantize(&float, &frames(&config, 0, 2), &QuantOptions::default())
        .unwrap()
        .blob
}

#[test]
fn blob_round_trips() {
    let config = small_config(3);
    let float = random_model(config, 1);
    let q = quant::quantize(&float, &frames(&config, 0, 2), &QuantOptions::default()).unwrap();
    let model = Model::parse(&q.blob).unwrap();
    assert_eq!(model.config(), config);
    assert_eq!(q.blob.len(), cat_int8::format::blob_bytes(&config).unwrap());
    let owned = QuantizedModel::from_model(&model);
    assert_eq!(owned, q.model);
    assert_eq!(owned.to_bytes().unwrap(), q.blob);
    // Every section starts 16-aligned, and the weights are the blob's bytes.
    for (s, sec) in model.layout().stages().iter().enumerate() {
        assert_eq!(sec.params.offset % 16, 0);
        assert_eq!(sec.weights.offset % 16, 0);
        let layer = model.conv_layer(s).unwrap();
        assert!(layer.is_consistent());
        assert!(std::ptr::eq(
            layer.weights.as_ptr(),
            q.blob[sec.weights.offset..].as_ptr()
        ));
        if let Some(n) = model.norm_layer(s) {
            assert!(n.is_consistent());
        }
    }
    assert!(model.norm_layer(0).is_none() && model.conv_layer(8).is_none());
}

#[test]
fn blob_needs_no_alignment() {
    // `include_bytes!` data has alignment 1: parse and run at an odd address.
    let config = small_config(3);
    let blob = small_blob(10);
    let mut shifted = vec![0u8; blob.len() + 1];
    let odd = usize::from((shifted.as_ptr() as usize).is_multiple_of(2));
    shifted[odd..odd + blob.len()].copy_from_slice(&blob);
    let copy = &shifted[odd..odd + blob.len()];
    assert_eq!(copy.as_ptr() as usize % 2, 1);
    let (a, b) = (Model::parse(&blob).unwrap(), Model::parse(copy).unwrap());
    let input: Vec<u8> = (0..config.input_len()).map(|i| (i * 5) as u8).collect();
    let mut arena = vec![0u8; a.arena_bytes() + 1];
    let (mut out_a, mut out_b) = (
        vec![0u8; config.output_len()],
        vec![0u8; config.output_len()],
    );
    run(&a, &input, &mut out_a, &mut arena[..a.arena_bytes()]).unwrap();
    run(&b, &input, &mut out_b, &mut arena[1..]).unwrap();
    assert_eq!(out_a, out_b);
}

#[test]
fn flipped_bytes_are_rejected() {
    let blob = small_blob(2);
    let mut positions: Vec<usize> = (0..64).collect();
    positions.extend((64..blob.len()).step_by(97));
    positions.extend(blob.len() - 8..blob.len());
    for &i in &positions {
        for flip in [0x01u8, 0x80, 0xFF] {
            let mut b = blob.clone();
            b[i] ^= flip;
            let e = Model::parse(&b).expect_err("a flipped byte must be rejected");
            let expected_kind = match i {
                0..=3 => matches!(e, FormatError::BadMagic { .. }),
                4..=5 => matches!(e, FormatError::UnsupportedVersion { .. }),
                8..=11 => matches!(
                    e,
                    FormatError::Truncated { .. }
                        | FormatError::TrailingBytes { .. }
                        | FormatError::Inconsistent(_)
                ),
                _ => matches!(e, FormatError::CrcMismatch { .. }),
            };
            assert!(expected_kind, "byte {i} ^ {flip:#x}: {e}");
        }
    }
}

#[test]
fn truncated_blobs_are_rejected_at_every_length() {
    let blob = small_blob(3);
    for len in 0..blob.len() {
        match Model::parse(&blob[..len]) {
            Err(FormatError::Truncated { needed, found }) => {
                assert_eq!(found, len);
                assert!(needed > len);
            }
            other => panic!("length {len}: {other:?}"),
        }
    }
    let mut longer = blob.clone();
    longer.push(0);
    assert!(matches!(
        Model::parse(&longer),
        Err(FormatError::TrailingBytes { .. })
    ));
}

#[test]
fn wrong_version_is_rejected() {
    let mut blob = small_blob(4);
    blob[4..6].copy_from_slice(&2u16.to_le_bytes());
    fix_crc(&mut blob);
    let e = Model::parse(&blob).unwrap_err();
    assert_eq!(e, FormatError::UnsupportedVersion { found: 2 });
    assert!(e.to_string().contains("version 2"));
    blob[0] = b'X';
    assert!(matches!(
        Model::parse(&blob),
        Err(FormatError::BadMagic { .. })
    ));
}

/// Edits one field of a valid blob, fixes the CRC, and returns the error.
fn edited(blob: &[u8], edit: impl FnOnce(&mut Vec<u8>)) -> FormatError {
    let mut b = blob.to_vec();
    edit(&mut b);
    fix_crc(&mut b);
    Model::parse(&b).expect_err("edit must be rejected")
}

#[test]
fn inconsistent_contents_behind_a_valid_crc_are_rejected() {
    let blob = small_blob(5);
    let model = Model::parse(&blob).unwrap();
    let st = model.layout().stages()[2];
    let params = st.params.offset;
    let norm = st.norm.unwrap().offset;
    let out_ch = model.plan().shapes().stages()[2].out_channels;
    let bad_stage = |e: FormatError| matches!(e, FormatError::BadStage { stage: 2, .. });

    // Configuration: an odd height.
    let e = edited(&blob, |b| b[28..30].copy_from_slice(&23u16.to_le_bytes()));
    assert!(matches!(e, FormatError::Config(_)), "{e}");
    // Another valid configuration than the tables were written for.
    let e = edited(&blob, |b| b[24..26].copy_from_slice(&2u16.to_le_bytes()));
    assert!(matches!(e, FormatError::Inconsistent(_)), "{e}");
    // Header fields.
    let e = edited(&blob, |b| b[6] = 40);
    assert_eq!(e, FormatError::Inconsistent("header length"));
    let e = edited(&blob, |b| b[40] = 1);
    assert!(matches!(e, FormatError::Inconsistent(_)), "{e}");
    let e = edited(&blob, |b| b[32] ^= 0x10);
    assert!(matches!(e, FormatError::Inconsistent(_)), "{e}");
    // Stage table: a channel count.
    let e = edited(&blob, |b| b[HEADER_LEN + 2 * ENTRY_LEN + 8] ^= 1);
    assert!(bad_stage(e), "{e}");
    // Parameters.
    let shift_at = params + PARAMS_HEADER_LEN + 8 * out_ch;
    let e = edited(&blob, |b| b[shift_at] = 64);
    assert!(bad_stage(e), "{e}");
    let e = edited(&blob, |b| {
        b[params + PARAMS_HEADER_LEN + 4 * out_ch + 3] = 0x80; // negative multiplier
    });
    assert!(bad_stage(e), "{e}");
    let e = edited(&blob, |b| {
        let at = params + PARAMS_HEADER_LEN;
        b[at..at + 4].copy_from_slice(&((1i32 << 30) + 1).to_le_bytes());
    });
    assert!(bad_stage(e), "{e}");
    let e = edited(&blob, |b| {
        b[params..params + 4].copy_from_slice(&f32::NAN.to_bits().to_le_bytes())
    });
    assert!(bad_stage(e), "{e}");
    let e = edited(&blob, |b| b[params + 5] = 1);
    assert!(bad_stage(e), "{e}");
    // Normalisation: epsilon mantissa 0, exponent too large, second part on a
    // single-part norm, gamma exponent, beta.
    let e = edited(&blob, |b| b[norm + 8..norm + 12].fill(0));
    assert!(bad_stage(e), "{e}");
    let e = edited(&blob, |b| {
        b[norm + 12..norm + 16].copy_from_slice(&29i32.to_le_bytes())
    });
    assert!(bad_stage(e), "{e}");
    let e = edited(&blob, |b| b[norm + 16] = 1);
    assert!(bad_stage(e), "{e}");
    let channels = model.plan().shapes().stages()[2].in_channels;
    let e = edited(&blob, |b| {
        b[norm + NORM_HEADER_LEN + 8 * channels] = 65;
    });
    assert!(bad_stage(e), "{e}");
    let e = edited(&blob, |b| {
        let at = norm + NORM_HEADER_LEN + 4 * channels;
        b[at..at + 4].copy_from_slice(&i32::MIN.to_le_bytes());
    });
    assert!(bad_stage(e), "{e}");
    assert!(e.to_string().starts_with("stage 2: "));
}

#[test]
fn padding_between_sections_must_be_zero() {
    // Found by the `model_blob` fuzz target: a blob with a non-zero padding byte was
    // accepted, so two different blobs parsed to one model and `to_bytes` of the
    // parsed model did not give the blob back.
    let blob = small_blob(8);
    let model = Model::parse(&blob).unwrap();
    let layout = *model.layout();
    // Every gap (stage it belongs to, start, end): after the table, between sections,
    // before the tanh table.
    let mut gaps = Vec::new();
    let mut at = HEADER_LEN + ENTRY_LEN * model.stage_count();
    for (s, sec) in layout.stages().iter().enumerate() {
        for r in sec.norm.into_iter().chain([sec.params, sec.weights]) {
            if r.offset > at {
                gaps.push((s, at, r.offset));
            }
            at = r.end();
        }
    }
    if layout.tanh().offset > at {
        gaps.push((model.stage_count() - 1, at, layout.tanh().offset));
    }
    assert!(gaps.len() > 10, "{gaps:?}");
    for &(s, start, end) in &gaps {
        for pos in [start, end - 1] {
            let e = edited(&blob, |b| b[pos] = 0x40);
            assert!(
                matches!(e, FormatError::BadStage { stage, what } if stage == s && what.contains("padding")),
                "byte {pos}: {e}"
            );
        }
    }
}

#[test]
fn random_mutations_never_panic() {
    // A deterministic stand-in for a fuzzer: random edits, half of them with
    // the CRC repaired so that the structural checks and the runner are
    // reached. Every accepted blob must run without panicking.
    let blob = small_blob(6);
    let config = small_config(3);
    let mut rng = SplitMix64::new(7);
    let input: Vec<u8> = (0..config.input_len()).map(|i| (i * 11) as u8).collect();
    let mut out = vec![0u8; config.output_len()];
    let mut arena = vec![0u8; cat_int8::arena_bytes(&config).unwrap()];
    let (mut accepted, mut rejected) = (0, 0);
    for round in 0..3000u32 {
        let mut b = blob.clone();
        let edits = rng.range_i64(1, 4);
        for _ in 0..edits {
            let n = b.len() as i64;
            if n == 0 {
                break;
            }
            match rng.range_i64(0, 3) {
                0 => {
                    let i = rng.range_i64(0, n - 1) as usize;
                    b[i] = rng.next_u64() as u8;
                }
                1 => {
                    // Edit near the parameter sections, where the range checks live.
                    let i = rng.range_i64((HEADER_LEN as i64).min(n - 1), 2000.min(n - 1));
                    b[i as usize] ^= 1 << rng.range_i64(0, 7);
                }
                2 => {
                    let len = rng.range_i64(0, n) as usize;
                    b.truncate(len);
                }
                _ => {
                    let i = rng.range_i64(0, 47.min(n - 1)) as usize;
                    b[i] = rng.next_u64() as u8;
                }
            }
        }
        if round.is_multiple_of(2) && b.len() >= HEADER_LEN + 4 {
            fix_crc(&mut b);
        }
        match Model::parse(&b) {
            Ok(m) => {
                accepted += 1;
                run(&m, &input, &mut out, &mut arena).unwrap();
            }
            Err(e) => {
                rejected += 1;
                assert!(!e.to_string().is_empty());
            }
        }
    }
    println!("mutations: {accepted} accepted (and run), {rejected} rejected");
    assert!(accepted > 0 && rejected > 0);
}

#[test]
fn float_model_round_trips_through_bytes_and_files() {
    let config = small_config(3);
    let float = random_model(config, 8);
    let bytes = float.to_bytes();
    assert_eq!(
        bytes.len(),
        32 + 4 * config.parameter_count().unwrap() as usize + 4
    );
    assert_eq!(
        float.value_count() as u64,
        config.parameter_count().unwrap()
    );
    assert_eq!(FloatModel::from_bytes(&bytes).unwrap(), float);
    let dir = std::env::temp_dir().join(format!("cat-int8-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("model.catf");
    float.write(&path).unwrap();
    assert_eq!(FloatModel::read(&path).unwrap(), float);
    std::fs::write(&path, &bytes[..100]).unwrap();
    let e = FloatModel::read(&path).unwrap_err();
    assert!(matches!(
        e,
        FileError::Format {
            source: FormatError::Truncated { .. },
            ..
        }
    ));
    assert!(e.to_string().contains("model.catf"), "{e}");
    let missing = FloatModel::read(dir.join("missing.catf")).unwrap_err();
    assert!(matches!(missing, FileError::Io { .. }));
    assert!(missing.to_string().contains("missing.catf"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn float_model_rejects_bad_files() {
    let float = random_model(small_config(1), 9);
    let bytes = float.to_bytes();
    for len in (0..bytes.len()).step_by(7) {
        assert!(matches!(
            FloatModel::from_bytes(&bytes[..len]),
            Err(FormatError::Truncated { .. })
        ));
    }
    for i in (0..bytes.len()).step_by(53).chain(0..32) {
        let mut b = bytes.clone();
        b[i] ^= 0x20;
        assert!(FloatModel::from_bytes(&b).is_err(), "byte {i}");
    }
    let mut b = bytes.clone();
    b[4] = 9;
    fix_crc(&mut b);
    assert_eq!(
        FloatModel::from_bytes(&b),
        Err(FormatError::UnsupportedVersion { found: 9 })
    );
    // A NaN parameter behind a valid CRC.
    let mut b = bytes.clone();
    let at = b.len() - 8;
    b[at..at + 4].copy_from_slice(&f32::NAN.to_bits().to_le_bytes());
    fix_crc(&mut b);
    assert!(matches!(
        FloatModel::from_bytes(&b),
        Err(FormatError::BadStage { stage: 7, .. })
    ));
    // A wrong value count behind a valid CRC.
    let mut b = bytes.clone();
    b[12] ^= 1;
    fix_crc(&mut b);
    assert!(matches!(
        FloatModel::from_bytes(&b),
        Err(FormatError::Inconsistent(_))
    ));
    // An int8 blob is not a float model, and vice versa.
    assert!(matches!(
        Model::parse(&bytes),
        Err(FormatError::BadMagic { .. })
    ));
}
