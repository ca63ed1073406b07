//! Relocalization with the int8 CAT on rendered scenes the model never saw (scene 0 of
//! seeds other than the training seed 1), with and without the affine brightness model on
//! top of the CAT: the held-out target of the localization issue is that under `global`
//! and `local_global` the worst scene is within 10 points of the best. Beside the frames
//! tracked it prints how many of them are within 5 cm / 3 deg of the teach run's own
//! poses (the map's frame: every condition of a scene follows the same camera path).
//!
//! A measurement of minutes (five scenes rendered at 320x240, 300 frames each, the first
//! time), so it is not part of the test command:
//! `cargo test --release -p tests --test heldout_cat -- --ignored --nocapture`.
//! `CAT_HELDOUT_SEEDS` (default `2,3,4,5,6`) picks the seeds and `CAT_HELDOUT_DATA` the
//! folder the renders are cached in (default `target/heldout`; seed `S` in `seed_S/`, the
//! layout `host-sim demo --seed S --scenes 0 --data DIR` writes, so the two share their
//! renders); `CAT_HELDOUT_MODEL` a model folder other than the shipped `models/micro`;
//! `CAT_HELDOUT_SIZE` (for example `256x192`) a working size that is a whole multiple of
//! the model's (the CAT's output carried up to it by the guided filter,
//! `host_sim::pipeline::guided`, and tracked with the dataset's preset) in place of the
//! model's own.

use host_sim::data::synth::ensure_rendered;
use host_sim::data::{load_dataset, DatasetSpec, LoadOptions, LoadedSequence};
use host_sim::pipeline::{load_cats, MapFile, Pipeline, Precision, Variant};
use std::path::{Path, PathBuf};
use tests::workspace;
use tracker_core::Status;

const CONDITIONS: [&str; 3] = ["global", "local_global", "local"];

fn load(dir: &Path, size: (usize, usize)) -> LoadedSequence {
    load_dataset(
        &DatasetSpec::Tum(dir.to_path_buf()),
        &LoadOptions::new(size),
    )
    .unwrap()
}

#[test]
#[ignore = "a measurement of minutes; run in --release with --ignored --nocapture"]
fn int8_cat_relocalizes_every_held_out_scene() {
    let seeds: Vec<u64> = std::env::var("CAT_HELDOUT_SEEDS")
        .unwrap_or_else(|_| "2,3,4,5,6".into())
        .split(',')
        .map(|s| {
            s.trim()
                .parse()
                .expect("CAT_HELDOUT_SEEDS: comma-separated seeds")
        })
        .collect();
    assert!(!seeds.contains(&1), "seed 1 is the training seed");
    let data = std::env::var("CAT_HELDOUT_DATA")
        .map(PathBuf::from)
        .unwrap_or_else(|_| workspace().join("target/heldout"));
    let model = std::env::var("CAT_HELDOUT_MODEL")
        .map(PathBuf::from)
        .unwrap_or_else(|_| workspace().join("models/micro"));
    let (mut cats, _) = load_cats(&model).unwrap();
    cats.retain(|c| c.precision() == Precision::Int8);
    let size = match std::env::var("CAT_HELDOUT_SIZE") {
        Ok(s) => host_sim::convert::parse_size(&s).expect("CAT_HELDOUT_SIZE: WxH"),
        Err(_) => cats.first().expect("the shipped int8 CAT").size(),
    };
    // tracked[condition][affine] per seed.
    let mut tracked = vec![[Vec::new(), Vec::new()]; CONDITIONS.len()];
    println!(
        "| seed | condition | int8 CAT: tracked (%) | and within 5 cm / 3 deg (%) | \
         int8 CAT + affine: tracked (%) | and within 5 cm / 3 deg (%) |"
    );
    println!("|---|---|---|---|---|---|");
    for &seed in &seeds {
        let scene = ensure_rendered(
            &data.join(format!("seed_{seed}")),
            0,
            seed,
            300,
            (320, 240),
            false,
            true,
        )
        .unwrap();
        let teach = load(&scene.join("static"), size);
        // The board's pipeline: the int8 CAT with the tracker preset the variant runs.
        let p = Pipeline::for_sequence(Variant::Int8Cat, &cats, &teach).unwrap();
        let (bytes, taught) = p.map(&p.input(&teach).unwrap(), true).unwrap();
        let map = MapFile {
            path: PathBuf::from("map"),
            bytes,
        };
        for (k, cond) in CONDITIONS.iter().enumerate() {
            let seq = load(&scene.join(cond), size);
            let input = p.input(&seq).unwrap();
            let mut row = [0.0; 2];
            let mut near = [0.0; 2];
            for (a, variant) in [Variant::Int8Cat, Variant::Int8CatAffine]
                .into_iter()
                .enumerate()
            {
                let run = Pipeline::for_sequence(variant, &cats, &seq)
                    .unwrap()
                    .reloc(&input, &map, true)
                    .unwrap();
                let records = &run.records;
                let n = records
                    .iter()
                    .filter(|r| r.status == Status::Tracked)
                    .count();
                let close = run.tracked_near(&taught.records, 0.05, 3.0);
                row[a] = 100.0 * n as f64 / records.len() as f64;
                near[a] = 100.0 * close as f64 / records.len() as f64;
                tracked[k][a].push(row[a]);
            }
            println!(
                "| {seed} | {cond} | {:.2} | {:.2} | {:.2} | {:.2} |",
                row[0], near[0], row[1], near[1]
            );
        }
    }
    for (k, cond) in CONDITIONS.iter().enumerate() {
        for (a, name) in [Variant::Int8Cat, Variant::Int8CatAffine]
            .map(Variant::name)
            .iter()
            .enumerate()
        {
            let v = &tracked[k][a];
            let (lo, hi) = (
                v.iter().copied().fold(f64::INFINITY, f64::min),
                v.iter().copied().fold(0.0, f64::max),
            );
            println!("{cond}, {name}: worst {lo:.2} %, best {hi:.2} % over seeds {seeds:?}");
        }
    }
    // The target: under global and local_global the worst scene within 10 points of the
    // best (the int8 CAT alone, as the paper runs it).
    for k in 0..2 {
        let v = &tracked[k][0];
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(0.0, f64::max);
        assert!(hi - lo <= 10.0, "{}: {v:?}", CONDITIONS[k]);
    }
}
