//! A whole rendered sequence meets the VO accuracy target of the tracking issue: under the
//! canonical lighting at the paper's 256x192, every frame tracked, translational error at
//! most 1.0 % of distance and rotational error at most 0.3 deg/m, on the first 300 frames of
//! scene 0 of the README's dataset (seed 1).

use host_sim::synth::{synthesize, Condition, SynthConfig};
use host_sim::vo::{run_vo, write_run, LoadedSequence, SequenceArgs};
use tracker_core::{Config, Gray};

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
    let seq = LoadedSequence::load(&SequenceArgs {
        dataset: tmp.join("scene_00/static").display().to_string(),
        camera: None,
        size: (256, 192),
        max_frames: None,
        quiet: true,
    })
    .unwrap();
    let records = run_vo(
        &seq,
        Config::ethl(),
        |i| Gray::U8(&seq.frames[i].gray.data),
        true,
        |_| Ok(()),
    )
    .unwrap();
    let s = write_run(
        &tmp.join("out"),
        "vo",
        &seq,
        &records,
        &host_sim::metrics::ETHL_SEGMENTS_M,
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
