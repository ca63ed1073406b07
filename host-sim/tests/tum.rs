//! The TUM RGB-D reader on real data (the fr1/rpy fixture) and on small broken sequences.

use host_sim::data::camera::{Camera, CALIBRATION_FILE};
use host_sim::data::image::{
    read_depth, write_depth, write_gray, write_rgb, DepthImage, GrayImage, RgbImage,
};
use host_sim::data::preprocess::{Preprocess, PAPER_SIZE};
use host_sim::data::trajectory::{read_tum, Stamped};
use host_sim::data::tum::{Sequence, SequenceOptions};
use host_sim::data::SequenceReader;
use std::path::{Path, PathBuf};

fn fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tum-fr1-rpy-head")
}

fn gray_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tum-fr1-rpy-gray")
}

fn fr1() -> SequenceOptions {
    SequenceOptions {
        camera: Some(Camera::parse_option("tum-fr1").unwrap()),
        ..SequenceOptions::default()
    }
}

fn valid_fraction(depth: &[f32]) -> f64 {
    depth.iter().filter(|&&d| d > 0.0).count() as f64 / depth.len() as f64
}

/// The interpolated pose must lie between the two ground-truth poses around `t`.
fn check_between(gt: &[Stamped], t: f64, pose: &host_sim::Pose) {
    let k = gt
        .iter()
        .position(|s| s.t > t)
        .expect("frame inside the GT range");
    let (a, b) = (&gt[k - 1], &gt[k]);
    assert!(
        a.t <= t && b.t - a.t < 0.011,
        "GT around {t}: {} {}",
        a.t,
        b.t
    );
    let f = (t - a.t) / (b.t - a.t);
    let (pa, pb) = (a.pose.translation.vector, b.pose.translation.vector);
    let want = pa + (pb - pa) * f;
    assert!((pose.translation.vector - want).norm() < 1e-9);
    let whole = a.pose.rotation.angle_to(&b.pose.rotation);
    let to_a = a.pose.rotation.angle_to(&pose.rotation);
    let to_b = b.pose.rotation.angle_to(&pose.rotation);
    assert!((to_a - f * whole).abs() < 1e-9 && (to_b - (1.0 - f) * whole).abs() < 1e-9);
}

#[test]
fn fixture_opens_with_tum_fr1_camera() {
    let seq = Sequence::open(&fixture(), &fr1()).unwrap();
    assert_eq!(seq.frames.len(), 8);
    assert_eq!(seq.size, (640, 480));
    assert_eq!(seq.camera.fx, 517.3);
    assert!(seq.camera.is_distorted());
    let gt = read_tum(&fixture().join("groundtruth.txt")).unwrap();
    for (i, f) in seq.frames.iter().enumerate() {
        // In this recording depth lags colour by tens of microseconds.
        assert!(
            (f.t - f.t_depth).abs() < 1e-3,
            "frame {i}: {} {}",
            f.t,
            f.t_depth
        );
        assert!(f.rgb.ends_with(format!("rgb/{:.6}.png", f.t)));
        assert!(f.depth.ends_with(format!("depth/{:.6}.png", f.t_depth)));
        check_between(&gt, f.t, &f.gt.expect("ground truth at every frame"));
    }
    assert!(seq.frames.windows(2).all(|w| w[0].t < w[1].t));
    let stamped = seq.groundtruth();
    assert_eq!(stamped.len(), 8);
    assert_eq!(stamped[3].t, seq.frames[3].t);
}

#[test]
fn fixture_needs_a_camera() {
    let e = Sequence::open(&fixture(), &SequenceOptions::default())
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("--camera") && e.contains("tum-fr1-rpy-head"),
        "{e}"
    );
}

#[test]
fn fixture_frame_loads_undistorted_and_resized() {
    let seq = Sequence::open(&fixture(), &fr1()).unwrap();
    let full = seq.load(0, &Preprocess::default()).unwrap();
    assert_eq!((full.width, full.height), (640, 480));
    assert_eq!(full.depth.len(), 640 * 480);
    assert_eq!(full.gray, full.rgb.to_gray());
    assert_eq!(full.gt, seq.frames[0].gt);
    let cam = seq.working_camera(&Preprocess::default()).unwrap();
    assert_eq!(cam.distortion, None);
    assert_eq!((cam.fx, cam.cy), (517.3, 255.3));

    // Undistortion moves pixels: the stored depth and the loaded one differ, but keep
    // about the same coverage (the corners map outside the sensor and become invalid).
    let raw = read_depth(&seq.frames[0].depth).unwrap();
    let raw_m: Vec<f32> = raw.data.iter().map(|&v| v as f32 / 5000.0).collect();
    let (f_raw, f_full) = (valid_fraction(&raw_m), valid_fraction(&full.depth));
    assert!(full.depth != raw_m);
    assert!((0.5..0.99).contains(&f_full), "valid depth {f_full}");
    assert!((f_full - f_raw).abs() < 0.05, "{f_full} vs stored {f_raw}");
    assert!(full
        .depth
        .iter()
        .all(|&d| d == 0.0 || (0.3..10.0).contains(&d)));
    // The undistorted corners have no source pixel.
    assert_eq!(full.rgb.pixel(0, 0), &[0, 0, 0][..]);

    let paper = Preprocess::paper();
    let small = seq.load(0, &paper).unwrap();
    assert_eq!((small.width, small.height), PAPER_SIZE);
    assert_eq!(small.depth.len(), 256 * 192);
    let f_small = valid_fraction(&small.depth);
    assert!((f_small - f_full).abs() < 0.03, "{f_small} vs {f_full}");
    // Depth is picked, never averaged: every value exists in the full-size map.
    let mut values: Vec<u32> = full.depth.iter().map(|d| d.to_bits()).collect();
    values.sort_unstable();
    assert!(small
        .depth
        .iter()
        .all(|d| values.binary_search(&d.to_bits()).is_ok()));
    // The area filter keeps the mean brightness (0.4 tiles the image exactly).
    let mean =
        |img: &RgbImage| img.data.iter().map(|&v| v as f64).sum::<f64>() / img.data.len() as f64;
    assert!((mean(&small.rgb) - mean(&full.rgb)).abs() < 0.5);
    let cam = seq.working_camera(&paper).unwrap();
    assert!((cam.fx - 517.3 * 0.4).abs() < 1e-9 && (cam.cx - (319.1 * 0.4 - 0.5)).abs() < 1e-9);
    assert_eq!(cam.size, Some((256, 192)));
    // Same input, same output.
    let plan = seq.plan(&paper).unwrap();
    assert_eq!(seq.load_with(0, &plan).unwrap(), small);
    assert!(seq.load(8, &paper).is_err());
}

/// Where the 40-frame fixture lives when the shared data folder is present.
fn shared_fixture() -> Option<PathBuf> {
    let workspace = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
    [
        workspace.join("../shared/data/tum-fr1-rpy-head"),
        PathBuf::from("/work/shared/data/tum-fr1-rpy-head"),
    ]
    .into_iter()
    .find(|p| p.join("rgb.txt").is_file())
}

#[test]
fn full_shared_fixture_if_present() {
    let Some(dir) = shared_fixture() else {
        println!(
            "skipped: fixture not found at ../shared/data/tum-fr1-rpy-head (from the workspace root) \
             or /work/shared/data/tum-fr1-rpy-head"
        );
        return;
    };
    let seq = Sequence::open(&dir, &fr1()).unwrap();
    assert_eq!(seq.frames.len(), 40);
    let gt = read_tum(&dir.join("groundtruth.txt")).unwrap();
    let mut depths: Vec<&Path> = seq.frames.iter().map(|f| f.depth.as_path()).collect();
    depths.sort();
    depths.dedup();
    assert_eq!(depths.len(), 40, "a depth frame used twice");
    for f in &seq.frames {
        assert!((f.t - f.t_depth).abs() < 0.02);
        check_between(&gt, f.t, &f.gt.unwrap());
    }
    // The cut fixture is the head of this one.
    let head = Sequence::open(&fixture(), &fr1()).unwrap();
    for (a, b) in head.frames.iter().zip(&seq.frames) {
        assert_eq!((a.t, a.t_depth, a.gt), (b.t, b.t_depth, b.gt));
    }
    let plan = seq.plan(&Preprocess::paper()).unwrap();
    for i in [0, 20, 39] {
        let f = seq.load_with(i, &plan).unwrap();
        let v = valid_fraction(&f.depth);
        assert!((0.5..0.99).contains(&v), "frame {i}: valid depth {v}");
    }
}

#[test]
fn gray_fixture_is_the_shared_originals_luma_if_present() {
    // The 40-frame teach-and-repeat fixture of `tests/real_fixture.rs` (see its README).
    use host_sim::data::image::{read_depth, read_png, read_rgb, Decoded};
    let Some(dir) = shared_fixture() else {
        println!(
            "skipped: original fixture not found at ../shared/data/tum-fr1-rpy-head (from the \
             workspace root) or /work/shared/data/tum-fr1-rpy-head"
        );
        return;
    };
    for list in ["rgb.txt", "depth.txt", "groundtruth.txt"] {
        let read = |d: &Path| std::fs::read(d.join(list)).unwrap();
        assert!(read(&gray_fixture()) == read(&dir), "{list} differs");
    }
    let names = |sub: &str| {
        let mut v: Vec<_> = std::fs::read_dir(gray_fixture().join(sub))
            .unwrap()
            .map(|e| e.unwrap().file_name())
            .collect();
        v.sort();
        v
    };
    let (rgb, depth) = (names("rgb"), names("depth"));
    assert_eq!((rgb.len(), depth.len()), (40, 40));
    for name in &rgb {
        // The reader's own luma of the original colour frame, stored as an 8-bit gray PNG.
        let Decoded::Gray(ours) = read_png(&gray_fixture().join("rgb").join(name)).unwrap() else {
            panic!("{name:?} is not an 8-bit gray PNG");
        };
        let theirs = read_rgb(&dir.join("rgb").join(name)).unwrap().to_gray();
        assert!(ours == theirs, "{name:?}");
    }
    for name in &depth {
        // The original 16-bit depth, recompressed.
        let path = |d: &Path| d.join("depth").join(name);
        assert!(read_depth(&path(&gray_fixture())).unwrap() == read_depth(&path(&dir)).unwrap());
    }
}

// ---- Small synthetic sequences, good and broken ----

/// A fresh temp folder holding a valid 3-frame 8 x 6 sequence with calibration and GT.
fn make_seq(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("host-sim-tum-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("rgb")).unwrap();
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    let (mut rgb_list, mut depth_list) = (
        String::from("# color images\n# timestamp filename\n"),
        String::from("# depth maps\n# timestamp filename\n"),
    );
    for i in 0..3 {
        let t = 10.0 + i as f64 / 30.0;
        let mut rgb = RgbImage::new(8, 6);
        rgb.data
            .iter_mut()
            .enumerate()
            .for_each(|(k, v)| *v = (k * 5 + i) as u8);
        let mut depth = DepthImage::new(8, 6);
        depth
            .data
            .iter_mut()
            .enumerate()
            .for_each(|(k, v)| *v = if k % 7 == 0 { 0 } else { 5000 + 100 * k as u16 });
        write_rgb(&dir.join(format!("rgb/{i}.png")), &rgb).unwrap();
        write_depth(&dir.join(format!("depth/{i}.png")), &depth).unwrap();
        rgb_list += &format!("{t:.6} rgb/{i}.png\n");
        depth_list += &format!("{:.6} depth/{i}.png\n", t + 0.004);
    }
    std::fs::write(dir.join("rgb.txt"), rgb_list).unwrap();
    std::fs::write(dir.join("depth.txt"), depth_list).unwrap();
    // GT 0.08 s apart along x, identity rotation, from 9.97 s to 10.05 s: covers frames 0 and 1.
    std::fs::write(
        dir.join("groundtruth.txt"),
        "# timestamp tx ty tz qx qy qz qw\n\
         9.97 0 0 0 0 0 0 1\n\
         10.05 1 0 0 0 0 0 1\n",
    )
    .unwrap();
    std::fs::write(
        dir.join(CALIBRATION_FILE),
        "width 8\nheight 6\nfx 10\nfy 10\ncx 3.5\ncy 2.5\n",
    )
    .unwrap();
    dir
}

fn open_err(dir: &Path) -> String {
    Sequence::open(dir, &SequenceOptions::default())
        .unwrap_err()
        .to_string()
}

fn replace_line(path: &Path, line: usize, text: &str) {
    let old = std::fs::read_to_string(path).unwrap();
    let mut lines: Vec<&str> = old.lines().collect();
    lines[line - 1] = text;
    std::fs::write(path, lines.join("\n") + "\n").unwrap();
}

#[test]
fn synthetic_sequence_opens_and_loads() {
    let dir = make_seq("good");
    let seq = Sequence::open(&dir, &SequenceOptions::default()).unwrap();
    assert_eq!(seq.frames.len(), 3);
    assert_eq!((seq.camera.fx, seq.camera.size), (10.0, Some((8, 6))));
    // Frame 0 at 10.0 s is 3/8 of the way between the GT poses, frame 1 at 10.0333 s is
    // 0.0633 / 0.08 of the way; frame 2 is after the last GT pose.
    let x = |i: usize| seq.frames[i].gt.map(|p| p.translation.vector.x);
    assert!((x(0).unwrap() - 0.375).abs() < 1e-9);
    assert!((x(1).unwrap() - (10.033333 - 9.97) / 0.08).abs() < 1e-9);
    assert_eq!(x(2), None);
    assert_eq!(seq.groundtruth().len(), 2);
    // A gap limit below the GT spacing leaves every frame without ground truth.
    let tight = SequenceOptions {
        max_gt_gap: 0.05,
        ..SequenceOptions::default()
    };
    assert!(Sequence::open(&dir, &tight)
        .unwrap()
        .groundtruth()
        .is_empty());

    let f = seq.load(1, &Preprocess::default()).unwrap();
    assert_eq!((f.width, f.height, f.t), (8, 6, seq.frames[1].t));
    assert_eq!(f.rgb.data[7], 36);
    assert_eq!((f.depth[0], f.depth[1], f.depth[7]), (0.0, 1.02, 0.0));

    // depth_scale comes from the calibration; --camera wins over the file.
    std::fs::write(
        dir.join(CALIBRATION_FILE),
        "fx 10\nfy 10\ncx 3.5\ncy 2.5\ndepth_scale 1000\n",
    )
    .unwrap();
    let seq = Sequence::open(&dir, &SequenceOptions::default()).unwrap();
    assert_eq!(seq.load(1, &Preprocess::default()).unwrap().depth[1], 5.1);
    let opts = SequenceOptions {
        camera: Some(Camera::parse_option("11,12,3.5,2.5").unwrap()),
        ..SequenceOptions::default()
    };
    let seq = Sequence::open(&dir, &opts).unwrap();
    assert_eq!((seq.camera.fx, seq.camera.depth_scale), (11.0, 5000.0));
    // Association window: depth lags colour by 4 ms.
    let narrow = SequenceOptions {
        max_dt: 0.003,
        ..SequenceOptions::default()
    };
    let e = Sequence::open(&dir, &narrow).unwrap_err().to_string();
    assert!(
        e.contains("rgb.txt") && e.contains("depth.txt") && e.contains("0.003"),
        "{e}"
    );
    let bad = SequenceOptions {
        max_dt: 0.0,
        ..SequenceOptions::default()
    };
    assert!(Sequence::open(&dir, &bad)
        .unwrap_err()
        .to_string()
        .starts_with("usage:"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn malformed_list_line_names_file_and_line() {
    let dir = make_seq("malformed");
    let rgb = dir.join("rgb.txt");
    replace_line(&rgb, 4, "10.033333");
    let e = open_err(&dir);
    assert!(
        e.contains("rgb.txt:4") && e.contains("timestamp path"),
        "{e}"
    );
    replace_line(&rgb, 4, "ten rgb/1.png");
    let e = open_err(&dir);
    assert!(
        e.contains("rgb.txt:4") && e.contains("bad timestamp"),
        "{e}"
    );
    replace_line(&rgb, 4, "9.0 rgb/1.png");
    let e = open_err(&dir);
    assert!(e.contains("rgb.txt:4") && e.contains("increase"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_png_names_list_line_and_image() {
    let dir = make_seq("missing");
    std::fs::remove_file(dir.join("depth/2.png")).unwrap();
    let e = open_err(&dir);
    assert!(
        e.contains("depth.txt:5") && e.contains("depth/2.png") && e.contains("not found"),
        "{e}"
    );
    std::fs::remove_file(dir.join("depth.txt")).unwrap();
    let e = open_err(&dir);
    assert!(e.contains("depth.txt"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn wrong_bit_depth_names_the_image() {
    let dir = make_seq("bitdepth");
    // 8-bit depth on a later frame: found when that frame is loaded.
    write_gray(&dir.join("depth/1.png"), &GrayImage::new(8, 6)).unwrap();
    // 16-bit colour.
    write_depth(&dir.join("rgb/2.png"), &DepthImage::new(8, 6)).unwrap();
    let seq = Sequence::open(&dir, &SequenceOptions::default()).unwrap();
    let prep = Preprocess::default();
    let e = seq.load(1, &prep).unwrap_err().to_string();
    assert!(e.contains("depth/1.png") && e.contains("16-bit"), "{e}");
    let e = seq.load(2, &prep).unwrap_err().to_string();
    assert!(e.contains("rgb/2.png") && e.contains("8-bit"), "{e}");
    // On the first frame it is found when opening.
    write_gray(&dir.join("depth/0.png"), &GrayImage::new(8, 6)).unwrap();
    let e = open_err(&dir);
    assert!(e.contains("depth/0.png") && e.contains("16-bit"), "{e}");
    // Not a PNG at all.
    std::fs::write(dir.join("rgb/0.png"), b"not a png").unwrap();
    let e = open_err(&dir);
    assert!(e.contains("rgb/0.png"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn wrong_size_names_the_image() {
    let dir = make_seq("size");
    write_rgb(&dir.join("rgb/2.png"), &RgbImage::new(10, 6)).unwrap();
    write_depth(&dir.join("depth/1.png"), &DepthImage::new(8, 5)).unwrap();
    let seq = Sequence::open(&dir, &SequenceOptions::default()).unwrap();
    let prep = Preprocess::paper();
    let e = seq.load(2, &prep).unwrap_err().to_string();
    assert!(
        e.contains("rgb/2.png") && e.contains("10x6") && e.contains("8x6"),
        "{e}"
    );
    let e = seq.load(1, &prep).unwrap_err().to_string();
    assert!(e.contains("depth/1.png") && e.contains("8x5"), "{e}");
    // Different from camera.txt's width and height.
    std::fs::write(
        dir.join(CALIBRATION_FILE),
        "width 16\nheight 12\nfx 10\nfy 10\ncx 3.5\ncy 2.5\n",
    )
    .unwrap();
    let e = open_err(&dir);
    assert!(
        e.contains("rgb/0.png") && e.contains("camera.txt") && e.contains("16x12"),
        "{e}"
    );
    // A preset is for 640 x 480 images.
    let e = Sequence::open(&dir, &fr1()).unwrap_err().to_string();
    assert!(
        e.contains("rgb/0.png") && e.contains("--camera") && e.contains("640x480"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn non_unit_quaternion_names_groundtruth_line() {
    let dir = make_seq("quat");
    replace_line(&dir.join("groundtruth.txt"), 3, "10.05 1 0 0 0 0 0.5 1");
    let e = open_err(&dir);
    assert!(
        e.contains("groundtruth.txt:3") && e.contains("quaternion"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn empty_or_unassociated_sequence_is_an_error() {
    let dir = make_seq("empty");
    std::fs::write(
        dir.join("rgb.txt"),
        "# color images\n# timestamp filename\n",
    )
    .unwrap();
    let e = open_err(&dir);
    assert!(e.contains("rgb.txt") && e.contains("no frames"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
    let dir = make_seq("unassociated");
    std::fs::write(dir.join("depth.txt"), "# depth\n20.0 depth/0.png\n").unwrap();
    let e = open_err(&dir);
    assert!(
        e.contains("rgb.txt") && e.contains("depth.txt") && e.contains("no colour frame"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn missing_or_broken_calibration_is_an_error() {
    let dir = make_seq("calib");
    std::fs::write(
        dir.join(CALIBRATION_FILE),
        "fx 10\nfy ten\ncx 3.5\ncy 2.5\n",
    )
    .unwrap();
    let e = open_err(&dir);
    assert!(e.contains("camera.txt:2"), "{e}");
    // --camera wins over a broken file.
    assert!(Sequence::open(
        &dir,
        &SequenceOptions {
            camera: Some(Camera::pinhole(10.0, 10.0, 3.5, 2.5)),
            ..SequenceOptions::default()
        }
    )
    .is_ok());
    std::fs::remove_file(dir.join(CALIBRATION_FILE)).unwrap();
    let e = open_err(&dir);
    assert!(
        e.starts_with("usage:") && e.contains("--camera") && e.contains("calib"),
        "{e}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
