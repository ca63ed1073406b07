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
//! folder the renders are cached in (default `target/heldout`; seed `S` in `seedS/`, the
//! layout `host-sim demo --seed S --scene 0 --data DIR` writes, so its renders can be
//! reused).

use host_sim::demo::ensure_rendered;
use host_sim::reloc::{build_map, run_reloc};
use host_sim::tables::{load_cats, Variant};
use host_sim::vo::{LoadedSequence, SequenceArgs};
use std::path::{Path, PathBuf};
use tests::workspace;
use tracker_core::{Config, Gray, Status};

const CONDITIONS: [&str; 3] = ["global", "local_global", "local"];

fn load(dir: &Path, size: (usize, usize)) -> LoadedSequence {
    LoadedSequence::load(&SequenceArgs {
        dataset: dir.display().to_string(),
        camera: None,
        size,
        max_frames: None,
        quiet: true,
    })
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
    let (cats, _) = load_cats(&workspace().join("models/micro")).unwrap();
    let (_, cat) = cats
        .iter()
        .find(|(v, _)| *v == Variant::Int8Cat)
        .expect("the shipped int8 CAT");
    let size = cat.size();
    // tracked[condition][affine] per seed.
    let mut tracked = vec![[Vec::new(), Vec::new()]; CONDITIONS.len()];
    println!(
        "| seed | condition | int8 CAT: tracked (%) | and within 5 cm / 3 deg (%) | \
         int8 CAT + affine: tracked (%) | and within 5 cm / 3 deg (%) |"
    );
    println!("|---|---|---|---|---|---|");
    for &seed in &seeds {
        let scene = ensure_rendered(
            &data.join(format!("seed{seed}")),
            0,
            seed,
            300,
            (320, 240),
            true,
        )
        .unwrap();
        let teach = load(&scene.join("static"), size);
        let grays: Vec<_> = teach
            .frames
            .iter()
            .map(|f| cat.apply(&f.rgb).unwrap())
            .collect();
        let (map, taught) =
            build_map(&teach, Config::ethl(), |i| Gray::U8(&grays[i].data), true).unwrap();
        for (k, cond) in CONDITIONS.iter().enumerate() {
            let seq = load(&scene.join(cond), size);
            let grays: Vec<_> = seq
                .frames
                .iter()
                .map(|f| cat.apply(&f.rgb).unwrap())
                .collect();
            let mut row = [0.0; 2];
            let mut near = [0.0; 2];
            for (a, affine) in [false, true].into_iter().enumerate() {
                let mut cfg = Config::ethl();
                cfg.align.affine = affine;
                let (records, _) = run_reloc(
                    &seq,
                    Path::new("map"),
                    &map,
                    cfg,
                    |i| Gray::U8(&grays[i].data),
                    true,
                )
                .unwrap();
                let n = records
                    .iter()
                    .filter(|r| r.status == Status::Tracked)
                    .count();
                let close = records
                    .iter()
                    .zip(&taught)
                    .filter(|(r, t)| {
                        let e = t.pose.inverse() * r.pose;
                        r.status == Status::Tracked
                            && e.translation.vector.norm() <= 0.05
                            && e.rotation.angle().to_degrees() <= 3.0
                    })
                    .count();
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
        for (a, name) in ["int8 CAT", "int8 CAT + affine"].iter().enumerate() {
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
