//! Localization on real images: the 40 frames of the TUM fr1/rpy fixture
//! (`tests/data/tum-fr1-rpy-gray`, 640x480, undistorted on load) with the real-camera
//! preset ([`Config::handheld`]): odometry tracks every frame; a map made from them and
//! relocalization of the same frames track every frame within 1 cm / 1 deg of the
//! odometry poses; with the paper's affine `dark` (0.8, -0.2) and `light` (1.5, 0.1,
//! clipping about a third of the pixels) applied to the repeat frames, at least 95 %.
//! Run with `--nocapture` for the figures. How the fixture was derived from the original
//! colour frames is in its README (and `tests/tum.rs` checks it when those are present).

use host_sim::data::camera::Camera;
use host_sim::data::kitti::{affine_condition, apply_affine};
use host_sim::data::{load_dataset, DatasetKind, DatasetSpec, LoadOptions, LoadedSequence};
use host_sim::eval::run::report_run;
use host_sim::eval::{evaluate, EvalOptions};
use host_sim::pipeline::{FrameRecord, MapFile, Pipeline, Variant};
use host_sim::Pose;
use std::path::{Path, PathBuf};
use tracker_core::{Config, Status};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tum-fr1-rpy-gray")
}

fn load(dir: &Path) -> LoadedSequence {
    let opts = LoadOptions {
        camera: Camera::preset("tum-fr1"),
        ..LoadOptions::new((640, 480))
    };
    load_dataset(&DatasetSpec::Tum(dir.to_path_buf()), &opts).unwrap()
}

/// Translation (m) and rotation (deg) between two poses.
fn diff(a: &Pose, b: &Pose) -> (f64, f64) {
    let e = a.inverse() * b;
    (e.translation.vector.norm(), e.rotation.angle().to_degrees())
}

fn tracked(r: &[FrameRecord]) -> usize {
    r.iter().filter(|r| r.status == Status::Tracked).count()
}

#[test]
fn teach_and_repeat_on_the_real_fixture() {
    let seq = load(&fixture());
    assert_eq!((seq.frames.len(), seq.width, seq.height), (40, 640, 480));
    let p = Pipeline::with_config(Variant::Plain, &[], Config::handheld()).unwrap();

    // Teach: odometry over every frame, keyframes into the map.
    let (bytes, teach) = p.map(&p.input(&seq).unwrap(), true).unwrap();
    let map = MapFile {
        path: PathBuf::from("map"),
        bytes,
    };
    let vo = &teach.records;
    let gt = seq.groundtruth();
    let est: Vec<_> = vo
        .iter()
        .filter(|r| r.status == Status::Tracked)
        .map(|r| host_sim::data::trajectory::Stamped {
            t: r.t,
            pose: r.pose,
        })
        .collect();
    let m = evaluate(&gt, &est, &EvalOptions::of(DatasetKind::Tum)).unwrap();
    let near_gt = vo
        .iter()
        .zip(&seq.frames)
        .filter(|(r, f)| {
            let (t, a) = diff(&f.gt.unwrap(), &r.pose);
            r.status == Status::Tracked && t <= 0.05 && a <= 3.0
        })
        .count();
    println!(
        "VO (handheld preset): {} of 40 tracked, {near_gt} tracked within 5 cm / 3 deg of ground \
         truth, {} keyframes, {} dips; RPE {:.2} mm / {:.3} deg per frame",
        tracked(vo),
        vo.iter().filter(|r| r.new_keyframe).count(),
        vo.iter().filter(|r| r.stats.dip).count(),
        m.rpe_trans_rmse_m.unwrap() * 1e3,
        m.rpe_rot_rmse_deg.unwrap()
    );
    assert_eq!(tracked(vo), 40);
    assert_eq!(near_gt, 40);
    // OpenCV 5.1's photometric odometry on these undistorted frames, frame to frame: 6.44 mm
    // / 0.467 deg (README); without the depth residual this tracker had 6.09 mm / 0.491 deg.
    let (rpe_t, rpe_r) = (m.rpe_trans_rmse_m.unwrap(), m.rpe_rot_rmse_deg.unwrap());
    assert!(
        rpe_t < 6.44e-3 && rpe_r < 0.467,
        "RPE {rpe_t} m / {rpe_r} deg"
    );

    // Repeat: the same frames, as they are and under the paper's affine conditions.
    for condition in ["same", "dark", "light"] {
        let mut repeat = load(&fixture());
        if let Some((a, b)) = affine_condition(condition) {
            for f in &mut repeat.frames {
                apply_affine(&mut f.gray, a, b);
            }
        }
        let clipped = repeat
            .frames
            .iter()
            .flat_map(|f| &f.gray.data)
            .filter(|&&v| v == 0 || v == 255)
            .count() as f64
            / (40 * 640 * 480) as f64;
        let run = p.reloc(&p.input(&repeat).unwrap(), &map, true).unwrap();
        let (rel, stats) = (&run.records, run.reloc.unwrap());
        let (within_1, within_5) = (
            run.tracked_near(vo, 0.01, 1.0),
            run.tracked_near(vo, 0.05, 3.0),
        );
        println!(
            "relocalization, {condition} ({:.0} % of pixels clipped): {} of 40 tracked, {within_1} \
             within 1 cm / 1 deg and {within_5} within 5 cm / 3 deg of the VO poses; \
             {} recoveries, {} alignments",
            100.0 * clipped,
            tracked(rel),
            stats.recoveries,
            stats.alignments
        );
        if condition == "same" {
            assert_eq!(within_1, 40);
        } else {
            assert!(tracked(rel) >= 38, "{condition}: {} tracked", tracked(rel));
            assert!(
                within_5 >= 38,
                "{condition}: {within_5} within 5 cm / 3 deg"
            );
        }
    }
    // The run's files are written as by `host-sim vo`.
    let out = std::env::temp_dir().join(format!("host-sim-real-{}", std::process::id()));
    let s = report_run(&out, "vo", &teach, &seq, &[0.25]).unwrap();
    assert_eq!(s.metrics.frames_tracked, 40);
    std::fs::remove_dir_all(&out).unwrap();
}
