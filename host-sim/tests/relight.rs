//! `host-sim relight` on the real fixture (8 TUM frames): the layout `train` reads, the
//! canonical frames, determinism, and the errors for broken sequences and output folders;
//! and on the 40 gray frames, relocalization with the CAT taught on their relightings.

mod common;
use clap::Parser;
use common::copy_dir;
use host_sim::commands::relight::{relight, RelightArgs};
use host_sim::data::camera::Camera;
use host_sim::data::image::{read_depth, read_rgb, write_rgb, RgbImage};
use host_sim::data::preprocess::Preprocess;
use host_sim::data::relight::output::MARKER;
use host_sim::data::relight::{Condition, RelightSummary, DEFAULT_CONDITIONS};
use host_sim::data::tum::{Sequence, SequenceOptions};
use std::path::{Path, PathBuf};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tum-fr1-rpy-head")
}

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("host-sim-relight-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: RelightArgs,
}

fn args(dataset: &Path, out: &Path, extra: &[&str]) -> RelightArgs {
    let (d, o) = (dataset.display().to_string(), out.display().to_string());
    let mut argv = vec!["relight", "--dataset", &d, "--out", &o, "--quiet"];
    argv.extend_from_slice(extra);
    Cli::parse_from(argv).args
}

fn run(dataset: &Path, out: &Path, extra: &[&str]) -> host_sim::Result<RelightSummary> {
    relight(&args(dataset, out, extra))
}

fn error(dataset: &Path, out: &Path, extra: &[&str]) -> String {
    run(dataset, out, extra)
        .err()
        .map(|e| e.to_string())
        .unwrap_or_else(|| "no error".into())
}

const SMALL: &[&str] = &["--camera", "tum-fr1", "--size", "160x120"];

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    v.sort();
    v
}

#[test]
fn the_real_fixture_becomes_training_scenes() {
    let out = temp_dir("fixture");
    let s = run(&fixture(), &out, SMALL).unwrap();
    assert_eq!((s.frames, s.skipped, s.scenes.len()), (8, 0, 1));
    let conditions = Condition::parse_list(DEFAULT_CONDITIONS).unwrap();
    assert_eq!(s.images, 8 * conditions.len());
    assert!(out.join(MARKER).is_file());
    let scene = out.join("tum-fr1-rpy-head-s1");
    assert_eq!(s.scenes[0], scene);
    assert!(scene.join("relight.json").is_file());
    assert_eq!(files(&out.join("panels")).len(), 2);

    // Every condition is a TUM sequence of the same frames, names and poses.
    let source = Sequence::open(
        &fixture(),
        &SequenceOptions {
            camera: Camera::preset("tum-fr1"),
            ..SequenceOptions::default()
        },
    )
    .unwrap();
    let prep = Preprocess {
        size: Some((160, 120)),
    };
    let mut static_imgs = Vec::new();
    for c in &conditions {
        let seq = Sequence::open(&scene.join(c.name()), &SequenceOptions::default()).unwrap();
        assert_eq!(seq.size, (160, 120));
        assert_eq!(seq.frames.len(), 8);
        assert!(seq.camera.distortion.is_none(), "frames are undistorted");
        for (k, f) in seq.frames.iter().enumerate() {
            assert_eq!(f.t, source.frames[k].t);
            assert_eq!(f.rgb.file_name(), source.frames[k].rgb.file_name());
            let gt = f.gt.unwrap();
            let want = source.frames[k].gt.unwrap();
            assert!((gt.translation.vector - want.translation.vector).norm() < 1e-4);
        }
        let imgs: Vec<RgbImage> = seq
            .frames
            .iter()
            .map(|f| read_rgb(&f.rgb).unwrap())
            .collect();
        if c.is_identity() {
            // The canonical condition is the original frame (preprocessed), depth too.
            for (k, img) in imgs.iter().enumerate() {
                let orig = source.load(k, &prep).unwrap();
                assert_eq!(img, &orig.rgb);
                let d = read_depth(&seq.frames[k].depth).unwrap();
                for (a, b) in d.data.iter().zip(&orig.depth) {
                    assert!((f32::from(*a) / 5000.0 - b).abs() <= 1e-4);
                }
            }
            static_imgs = imgs;
        } else {
            assert_ne!(imgs, static_imgs, "{} equals static", c.name());
        }
    }
    // The same seed gives the same bytes, for a part of the sequence relit alone too;
    // the next seed, in the same root, relights the same frames otherwise.
    let again = temp_dir("fixture-again");
    let s2 = run(
        &fixture(),
        &again,
        &[
            SMALL,
            &[
                "--first-frame",
                "3",
                "--frames",
                "2",
                "--panels",
                "0",
                "--seeds",
                "2",
            ],
        ]
        .concat(),
    )
    .unwrap();
    assert_eq!((s2.frames, s2.scenes.len()), (2, 2));
    let part = again.join("tum-fr1-rpy-head-s1");
    let other = again.join("tum-fr1-rpy-head-s2");
    let fourth = source.frames[3].rgb.file_name().unwrap();
    for c in ["local", "flashlight", "noise", "gamma"] {
        let a = read_rgb(&part.join(c).join("rgb").join(fourth)).unwrap();
        let b = read_rgb(&other.join(c).join("rgb").join(fourth)).unwrap();
        assert_ne!(a, b, "{c}: seeds 1 and 2 agree");
    }
    assert_eq!(
        read_rgb(&other.join("static/rgb").join(fourth)).unwrap(),
        static_imgs[3]
    );
    for c in &conditions {
        let listed = files(&part.join(c.name()).join("rgb"));
        assert_eq!(listed.len(), 2);
        for f in listed {
            let name = f.file_name().unwrap();
            let whole = scene.join(c.name()).join("rgb").join(name);
            assert_eq!(
                std::fs::read(&f).unwrap(),
                std::fs::read(&whole).unwrap(),
                "{}: {name:?} differs",
                c.name()
            );
        }
    }
    #[cfg(feature = "train")]
    {
        // `train` reads the output as it is.
        let sc = host_sim::train::data::load_scene(&scene, "static", (128, 96), 1, 1, 1).unwrap();
        assert_eq!(sc.conditions.len(), conditions.len());
        assert_eq!(sc.targets.len(), 8);
        let dirs = host_sim::train::data::scene_dirs(&out).unwrap();
        assert_eq!(dirs, s.scenes);
    }
    std::fs::remove_dir_all(&out).unwrap();
    std::fs::remove_dir_all(&again).unwrap();
}

#[test]
fn broken_sequences_get_errors_naming_the_file() {
    let root = temp_dir("broken");
    let seq = root.join("seq");
    copy_dir(&fixture(), &seq);
    let out = root.join("out");

    let e = error(&seq, &out, &["--size", "160x120"]);
    assert!(
        e.contains("camera.txt") && e.contains("--camera") && e.contains("seq"),
        "{e}"
    );

    // A frame of another size (the fifth).
    let listed = std::fs::read_to_string(seq.join("rgb.txt")).unwrap();
    let fifth = listed
        .lines()
        .filter(|l| !l.starts_with('#'))
        .nth(4)
        .unwrap()
        .split_whitespace()
        .nth(1)
        .unwrap()
        .to_string();
    let saved = std::fs::read(seq.join(&fifth)).unwrap();
    write_rgb(&seq.join(&fifth), &RgbImage::new(320, 240)).unwrap();
    let e = error(&seq, &out, SMALL);
    assert!(
        e.contains(&fifth) && e.contains("320x240") && e.contains("mixed sizes"),
        "{e}"
    );
    assert!(!out.exists(), "output written before the check");
    std::fs::write(seq.join(&fifth), saved).unwrap();

    for (file, want) in [
        ("depth.txt", "depth image for every frame"),
        ("groundtruth.txt", "camera poses"),
    ] {
        std::fs::rename(seq.join(file), root.join(file)).unwrap();
        let e = error(&seq, &out, SMALL);
        assert!(e.contains(file) && e.contains(want), "{e}");
        assert!(!out.exists());
        std::fs::rename(root.join(file), seq.join(file)).unwrap();
    }
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn the_output_folder_is_never_a_users() {
    let root = temp_dir("out");
    let seq = root.join("seq");
    copy_dir(&fixture(), &seq);
    // One frame, two conditions: `quick(size, frames)` and the same at 160x120, 1 frame.
    let quick = |size: &'static str, frames: &'static str| -> Vec<&'static str> {
        vec![
            "--camera",
            "tum-fr1",
            "--size",
            size,
            "--frames",
            frames,
            "--panels",
            "0",
            "--conditions",
            "static,gamma",
        ]
    };
    let one = &quick("160x120", "1");

    for out in [seq.clone(), seq.join("relit"), root.clone()] {
        let e = error(&seq, &out, &[one.as_slice(), &["--force"]].concat());
        assert!(e.contains("the dataset folder"), "{}: {e}", out.display());
    }
    assert!(!seq.join("relit").exists());

    // A user's folder: refused, then with --force written beside the user's file.
    let user = root.join("user");
    std::fs::create_dir_all(&user).unwrap();
    std::fs::write(user.join("notes.txt"), "mine").unwrap();
    let e = error(&seq, &user, one);
    assert!(e.contains("--force") && e.contains("not empty"), "{e}");
    assert_eq!(files(&user).len(), 1);
    run(&seq, &user, &[one.as_slice(), &["--force"]].concat()).unwrap();
    assert_eq!(
        std::fs::read_to_string(user.join("notes.txt")).unwrap(),
        "mine"
    );
    // Now it is this command's: a second run (another seed) needs no --force.
    run(&seq, &user, &[one.as_slice(), &["--seed", "5"]].concat()).unwrap();
    assert!(user.join("seq-s5/gamma/rgb.txt").is_file());
    assert!(user.join("seq-s1/gamma/rgb.txt").is_file());

    // Rerun at another size for one seed: the other seed's scene, whose `static` and
    // depth files were hard links to this one's, keeps its frames.
    run(&seq, &user, &[one.as_slice(), &["--seeds", "2"]].concat()).unwrap();
    let linked = files(&user.join("seq-s2/static/rgb"))[0].clone();
    run(&seq, &user, &quick("128x96", "1")).unwrap();
    assert_eq!(read_rgb(&linked).unwrap().width, 160);
    assert_eq!(
        read_rgb(&files(&user.join("seq-s1/static/rgb"))[0])
            .unwrap()
            .width,
        128
    );

    // Selections and names that make no scene.
    let e = error(&seq, &root.join("new"), &quick("160x120", "0"));
    assert!(e.contains("no frame selected"), "{e}");
    let e = error(
        &seq,
        &root.join("new"),
        &[one.as_slice(), &["--scene", "a/b"]].concat(),
    );
    assert!(e.contains("plain folder name"), "{e}");
    assert!(!root.join("new").exists());

    // An empty folder and a new one are fine; a file is not a folder.
    let empty = root.join("empty");
    std::fs::create_dir_all(&empty).unwrap();
    run(&seq, &empty, one).unwrap();
    let e = error(&seq, &user.join("notes.txt"), one);
    assert!(e.contains("not a folder"), "{e}");
    std::fs::remove_dir_all(&root).unwrap();
}

/// Teach and repeat with a CAT taught on the place itself: `models/fr1-rpy-relit` was
/// trained only on relit copies of the 40-frame gray fixture (seeds 1-4, its card says
/// how). Relit again with seed 11 (lights, curves and noise it never saw), the int8 CAT
/// relocalizes the repeat run against a map of the unchanged frames where the affine
/// brightness model alone loses track (the camera-mounted flashlight), and under a
/// moving light with a global change.
#[test]
fn a_cat_taught_on_relit_frames_of_a_place_holds_under_new_lights() {
    use host_sim::data::{load_dataset, DatasetSpec, LoadOptions};
    use host_sim::pipeline::{load_cats, MapFile, Pipeline, Precision, Variant};
    use tracker_core::Status;

    let gray = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tum-fr1-rpy-gray");
    let model = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/fr1-rpy-relit");
    let (mut cats, _) = load_cats(&model).unwrap();
    cats.retain(|c| c.precision() == Precision::Int8);
    let out = temp_dir("taught");
    let conditions = "static,flashlight,local_global";
    let s = run(
        &gray,
        &out,
        &[
            "--camera",
            "tum-fr1",
            "--size",
            "320x240",
            "--seed",
            "11",
            "--conditions",
            conditions,
            "--panels",
            "0",
        ],
    )
    .unwrap();
    let scene = &s.scenes[0];
    // (tracked before the first loss, tracked within 5 cm / 3 deg of the teach run) of
    // relocalizing `condition` with `variant` against a map of `static`.
    let reloc = |variant: Variant, size: (usize, usize), condition: &str| {
        let load = |c: &str| {
            let spec = DatasetSpec::Tum(scene.join(c));
            load_dataset(&spec, &LoadOptions::new(size)).unwrap()
        };
        let teach = load("static");
        let p = Pipeline::for_sequence(variant, &cats, &teach).unwrap();
        let (bytes, taught) = p.map(&p.input(&teach).unwrap(), true).unwrap();
        let map = MapFile {
            path: PathBuf::from("map"),
            bytes,
        };
        let repeat = load(condition);
        let run = p.reloc(&p.input(&repeat).unwrap(), &map, true).unwrap();
        let r = &run.records;
        let before = r.iter().take_while(|r| r.status == Status::Tracked).count();
        let close = run.tracked_near(&taught.records, 0.05, 3.0);
        assert_eq!(r.len(), 40);
        println!(
            "{}, {condition}: {before} of 40 tracked before the first loss, {close} tracked \
             within 5 cm / 3 deg of the teach run",
            variant.name()
        );
        (before, close)
    };
    let cat_size = cats[0].size();
    for condition in ["flashlight", "local_global"] {
        let (before, close) = reloc(Variant::Int8Cat, cat_size, condition);
        assert!(
            before >= 38 && close >= 38,
            "{condition}: {before}, {close}"
        );
    }
    // Where the affine model alone, at the paper's working size, falls below half.
    let (before, _) = reloc(Variant::Affine, (256, 192), "flashlight");
    assert!(before < 20, "affine under flashlight: {before} of 40");
    std::fs::remove_dir_all(&out).unwrap();
}
