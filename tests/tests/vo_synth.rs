//! A whole rendered sequence meets the VO accuracy target of the tracking issue: under the
//! canonical lighting at the paper's 256x192, every frame tracked, translational error at
//! most 1.0 % of distance and rotational error at most 0.3 deg/m, on the first 300 frames of
//! scene 0 of the README's dataset (seed 1).

use host_sim::data::synth::{synthesize, Condition, SynthConfig};
use host_sim::data::{load_dataset, DatasetKind, DatasetSpec, LoadOptions};
use host_sim::eval::run::report_run;
use host_sim::pipeline::{Pipeline, Variant};
use tracker_core::Config;

#[test]
fn static_sequence_meets_the_accuracy_target() {
    let tmp = std::env::temp_dir().join(format!("cat-vo-synth-{}", std::process::id()));
    synthesize(&SynthConfig {
        out: tmp.clone(),
        scenes: 1,
        first_scene: 0,
        frames: 300,
        width: 320,
        height: 240,
        seed: 1,
        conditions: vec![Condition::parse("static").unwrap()],
        depth_noise: false,
        quiet: true,
    })
    .unwrap();
    let seq = load_dataset(
        &DatasetSpec::Tum(tmp.join("scene_00/static")),
        &LoadOptions::new((256, 192)),
    )
    .unwrap();
    assert_eq!(seq.preset(), Config::ethl());
    let p = Pipeline::for_sequence(Variant::Plain, &[], &seq).unwrap();
    let track = p.vo(&p.input(&seq).unwrap(), true).unwrap();
    let s = report_run(
        &tmp.join("out"),
        "vo",
        &track,
        &seq,
        DatasetKind::Tum.segments(),
    )
    .unwrap();
    let m = &s.metrics;
    println!(
        "static, 300 frames, {:.2} m: {:.1} % tracked, {:?} % dist, {:?} deg/m",
        m.path_length_m, m.tracked_percent, m.trans_err_percent, m.rot_err_deg_per_m
    );
    assert_eq!(m.frames_tracked, m.frames_total);
    assert!(
        m.trans_err_percent.expect("segments defined") <= 1.0,
        "{m:?}"
    );
    assert!(
        m.rot_err_deg_per_m.expect("segments defined") <= 0.3,
        "{m:?}"
    );
    std::fs::remove_dir_all(&tmp).unwrap();
}
