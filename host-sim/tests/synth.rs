//! Integration tests of the synthetic renderer: geometric self-consistency, determinism,
//! the lighting conditions, the TUM output layout and argument errors.

use clap::Parser;
use host_sim::commands::synth::SynthArgs;
use host_sim::data::camera::Camera;
use host_sim::data::image::{read_depth, read_rgb, GrayImage};
use host_sim::data::synth::{
    render_conditions, render_frame, scene_seed, synthesize, Condition, Lighting, Scene,
    SynthConfig,
};
use host_sim::data::trajectory::read_tum;
use nalgebra::Point3;
use std::path::{Path, PathBuf};

fn temp_dir(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("host-sim-synth-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn bilinear(img: &GrayImage, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor() as usize, y.floor() as usize);
    let (fx, fy) = (x - x0 as f64, y - y0 as f64);
    let p = |xx: usize, yy: usize| img.data[yy * img.width + xx] as f64;
    (1.0 - fy) * ((1.0 - fx) * p(x0, y0) + fx * p(x0 + 1, y0))
        + fy * ((1.0 - fx) * p(x0, y0 + 1) + fx * p(x0 + 1, y0 + 1))
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// Warps frame `a` into frame `b` with depth, intrinsics and the ground-truth pose of `b_pose`:
/// `(median |gray_a - gray_b(warped)|, fraction of pixels compared, fraction of in-view
/// pixels whose depth agrees)`.
fn warp_check(scene: &Scene, a: usize, b: usize, b_pose: usize) -> (f64, f64, f64) {
    let cam = scene.camera();
    let (ra, da) = render_frame(scene, a, Condition::plain(Lighting::Static));
    let (rb, db) = render_frame(scene, b, Condition::plain(Lighting::Static));
    let (ga, gb) = (ra.to_gray(), rb.to_gray());
    let t_ba = scene.pose(b_pose).inverse() * scene.pose(a);
    let (w, h) = (da.width, da.height);
    let mut diffs = Vec::new();
    let (mut in_view, mut depth_ok) = (0usize, 0usize);
    for y in 0..h {
        for x in 0..w {
            let z = da.data[y * w + x] as f64 / cam.depth_scale;
            if z <= 0.0 {
                continue;
            }
            let p = Point3::new(
                (x as f64 - cam.cx) / cam.fx * z,
                (y as f64 - cam.cy) / cam.fy * z,
                z,
            );
            let q = t_ba * p;
            let (u, v) = (cam.fx * q.x / q.z + cam.cx, cam.fy * q.y / q.z + cam.cy);
            if !(u >= 1.0 && v >= 1.0 && u < w as f64 - 2.0 && v < h as f64 - 2.0) {
                continue;
            }
            in_view += 1;
            let zb = db.data[v.round() as usize * w + u.round() as usize] as f64 / cam.depth_scale;
            if (zb - q.z).abs() > 0.01 * q.z {
                continue; // occluded in b (or at a depth edge)
            }
            depth_ok += 1;
            diffs.push((ga.data[y * w + x] as f64 - bilinear(&gb, u, v)).abs());
        }
    }
    let frac = diffs.len() as f64 / (w * h) as f64;
    (median(diffs), frac, depth_ok as f64 / in_view.max(1) as f64)
}

#[test]
fn static_frames_agree_through_depth_intrinsics_and_poses() {
    let scene = Scene::generate(scene_seed(1, 0), 160, 120).unwrap();
    for (a, b) in [(30, 33), (100, 110)] {
        let (med, frac, depth_agree) = warp_check(&scene, a, b, b);
        assert!(med < 2.5, "frames {a}->{b}: median photometric error {med}");
        assert!(
            frac > 0.5,
            "frames {a}->{b}: only {frac} of the pixels compared"
        );
        assert!(
            depth_agree > 0.85,
            "frames {a}->{b}: depth agrees for {depth_agree}"
        );
        // The check is sensitive: the pose of a frame a few steps off gives a clearly
        // larger error.
        let (bad, _, _) = warp_check(&scene, a, b, b + 4);
        assert!(
            bad > 2.0 * med.max(0.5),
            "frames {a}->{b}: wrong pose gives only {bad}"
        );
    }
}

#[test]
fn rendering_is_deterministic_across_runs_and_thread_counts() {
    let scene = Scene::generate(scene_seed(7, 2), 64, 48)
        .unwrap()
        .with_depth_noise(true);
    let conds = Condition::defaults();
    assert_eq!(
        render_conditions(&scene, 5, &conds),
        render_conditions(&scene, 5, &conds)
    );

    let run = |threads: usize, dir: &Path| {
        let cfg = SynthConfig {
            out: dir.to_path_buf(),
            scenes: 1,
            first_scene: 1,
            frames: 6,
            width: 48,
            height: 36,
            seed: 3,
            depth_noise: true,
            quiet: true,
            ..SynthConfig::default()
        };
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| synthesize(&cfg)).unwrap()
    };
    let (d1, d2) = (temp_dir("det1"), temp_dir("det2"));
    let s1 = run(1, &d1);
    let s2 = run(2, &d2);
    assert_eq!(s1.folders.len(), 7);
    let files = |root: &Path| {
        let mut out = Vec::new();
        let mut stack = vec![root.to_path_buf()];
        while let Some(d) = stack.pop() {
            for e in std::fs::read_dir(&d).unwrap() {
                let p = e.unwrap().path();
                if p.is_dir() {
                    stack.push(p);
                } else {
                    out.push(p.strip_prefix(root).unwrap().to_path_buf());
                }
            }
        }
        out.sort();
        out
    };
    let (f1, f2) = (files(&d1), files(&d2));
    assert_eq!(f1, f2);
    assert_eq!(f1.len(), 7 * (4 + 2 * 6));
    for f in &f1 {
        let (a, b) = (
            std::fs::read(d1.join(f)).unwrap(),
            std::fs::read(d2.join(f)).unwrap(),
        );
        assert!(a == b, "{} differs between 1 and 2 threads", f.display());
    }
    drop(s2);
    std::fs::remove_dir_all(&d1).unwrap();
    std::fs::remove_dir_all(&d2).unwrap();
}

/// Least-squares fit `c ~ a s + b` over pixels unclamped in both: `(a, b, rms residual)`.
fn affine_fit(s: &GrayImage, c: &GrayImage) -> (f64, f64, f64) {
    let pairs: Vec<(f64, f64)> = s
        .data
        .iter()
        .zip(&c.data)
        .filter(|(&x, &y)| x > 2 && x < 253 && y > 2 && y < 253)
        .map(|(&x, &y)| (x as f64, y as f64))
        .collect();
    assert!(pairs.len() > s.data.len() / 4, "too few unclamped pixels");
    let n = pairs.len() as f64;
    let (mx, my) = (
        pairs.iter().map(|p| p.0).sum::<f64>() / n,
        pairs.iter().map(|p| p.1).sum::<f64>() / n,
    );
    let sxy: f64 = pairs.iter().map(|p| (p.0 - mx) * (p.1 - my)).sum();
    let sxx: f64 = pairs.iter().map(|p| (p.0 - mx) * (p.0 - mx)).sum();
    let a = sxy / sxx;
    let b = my - a * mx;
    let rms = (pairs
        .iter()
        .map(|p| (p.1 - a * p.0 - b).powi(2))
        .sum::<f64>()
        / n)
        .sqrt();
    (a, b, rms)
}

#[test]
fn conditions_differ_from_static_and_affine_maps_are_exact() {
    let scene = Scene::generate(scene_seed(1, 1), 96, 72).unwrap();
    let conds = Condition::defaults();
    // A frame where the global factor is far from 1.
    let frame = (0..300)
        .max_by(|&a, &b| {
            let d = |i: usize| (scene.global_factor(i) - 1.0).abs();
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    let g = scene.global_factor(frame);
    assert!((g - 1.0).abs() > 0.3, "global factor {g}");
    let f = render_conditions(&scene, frame, &conds);
    let gray: Vec<GrayImage> = f.rgb.iter().map(|i| i.to_gray()).collect();
    let name = |i: usize| conds[i].name();
    assert_eq!(name(0), "static");
    // global: the static image scaled by g (on unclamped pixels).
    let (a, b, rms) = affine_fit(&gray[0], &gray[2]);
    assert!(
        (a - g).abs() < 0.05 * g && b.abs() < 4.0 && rms < 2.5,
        "global: {a} {b} {rms}, g {g}"
    );
    // Over several frames: every lighting differs from static, and for local, local_global
    // and flashlight no per-image affine map explains the difference.
    let frames = [0, 60, 120, 180, 240];
    let (mut mad, mut resid) = ([0.0; 5], [0.0; 5]);
    for &k in &frames {
        let imgs: Vec<GrayImage> = render_conditions(&scene, k, &conds[..5])
            .rgb
            .iter()
            .map(|i| i.to_gray())
            .collect();
        for i in 1..5 {
            mad[i] += imgs[0]
                .data
                .iter()
                .zip(&imgs[i].data)
                .map(|(&a, &b)| (a as f64 - b as f64).abs())
                .sum::<f64>()
                / imgs[0].data.len() as f64
                / frames.len() as f64;
            resid[i] += affine_fit(&imgs[0], &imgs[i]).2 / frames.len() as f64;
        }
    }
    for (i, m) in mad.iter().enumerate().skip(1) {
        assert!(*m > 8.0, "{} differs from static by only {m}", name(i));
    }
    for i in [1, 3, 4] {
        assert!(
            resid[i] > 8.0,
            "{}: an affine map leaves only {} rms",
            name(i),
            resid[i]
        );
    }
    // light and dark: exactly the clamped affine maps of static.
    for (i, (ga, gb)) in [(5usize, (1.5, 0.1)), (6, (0.8, -0.2))] {
        let base = &f.rgb[0];
        for (v, want) in f.rgb[i].data.iter().zip(&base.data) {
            let x: f64 = (ga * (*want as f64 / 255.0) + gb).clamp(0.0, 1.0);
            assert_eq!(*v, (x * 255.0 + 0.5) as u8, "{}", name(i));
        }
    }
    // A derived condition: global-dark is dark applied to global.
    let gd = render_frame(&scene, frame, Condition::parse("global-dark").unwrap()).0;
    for (v, want) in gd.data.iter().zip(&f.rgb[2].data) {
        let x: f64 = (0.8 * (*want as f64 / 255.0) - 0.2).clamp(0.0, 1.0);
        assert_eq!(*v, (x * 255.0 + 0.5) as u8);
    }
    // Every condition shares the same depth.
    assert_eq!(render_frame(&scene, frame, conds[4]).1, f.depth);
}

#[test]
fn trajectory_is_long_and_keeps_its_distance() {
    let scene = Scene::generate(scene_seed(1, 3), 64, 48).unwrap();
    let gt = scene.ground_truth(600);
    let len: f64 = gt
        .windows(2)
        .map(|w| (w[1].pose.translation.vector - w[0].pose.translation.vector).norm())
        .sum();
    assert!((4.5..9.0).contains(&len), "600 frames cover {len} m");
    let max_rot = gt
        .windows(2)
        .map(|w| w[0].pose.rotation.angle_to(&w[1].pose.rotation))
        .fold(0.0, f64::max);
    assert!(max_rot < 2f64.to_radians(), "{max_rot} rad per frame");
    let total_rot = gt[0].pose.rotation.angle_to(&gt[300].pose.rotation);
    assert!(total_rot > 5f64.to_radians(), "{total_rot}");
    for i in (0..600).step_by(15) {
        let (_, d) = render_frame(&scene, i, Condition::plain(Lighting::Flashlight));
        let min = d.data.iter().copied().min().unwrap() as f64 / 5000.0;
        assert!(min >= 0.6, "frame {i}: surface at {min} m");
        assert!(d.data.iter().all(|&v| v > 0), "frame {i}: missing depth");
    }
}

#[test]
fn depth_noise_follows_the_documented_model() {
    let clean = Scene::generate(scene_seed(2, 0), 96, 72).unwrap();
    let noisy = clean.clone().with_depth_noise(true);
    let c = Condition::plain(Lighting::Flashlight);
    let (mut sum2, mut n) = (0.0, 0.0);
    for i in [0, 40] {
        let (d0, d1) = (render_frame(&clean, i, c).1, render_frame(&noisy, i, c).1);
        for (&a, &b) in d0.data.iter().zip(&d1.data) {
            let z = a as f64 / 5000.0;
            let sigma = 0.0012 + 0.0019 * (z - 0.4) * (z - 0.4);
            let e = (b as f64 - a as f64) / 5000.0;
            sum2 += (e / sigma).powi(2);
            n += 1.0;
        }
    }
    let ratio = (sum2 / n).sqrt();
    assert!(
        (0.85..1.15).contains(&ratio),
        "noise / sigma_z has rms {ratio}"
    );
}

#[test]
fn output_follows_the_tum_layout() {
    let dir = temp_dir("layout");
    let cfg = SynthConfig {
        out: dir.clone(),
        scenes: 1,
        first_scene: 3,
        frames: 5,
        width: 40,
        height: 30,
        seed: 9,
        conditions: Condition::parse_list("static,global-dark,flashlight").unwrap(),
        depth_noise: false,
        quiet: true,
    };
    let summary = synthesize(&cfg).unwrap();
    assert_eq!(summary.frames, 5);
    assert_eq!(summary.condition_frames, 15);
    let names: Vec<String> = summary
        .folders
        .iter()
        .map(|f| f.strip_prefix(&dir).unwrap().display().to_string())
        .collect();
    assert_eq!(
        names,
        [
            "scene_03/static",
            "scene_03/global-dark",
            "scene_03/flashlight"
        ]
    );
    let scene = Scene::generate(scene_seed(9, 3), 40, 30).unwrap();
    let first_depth = read_depth(&summary.folders[0].join("depth/0.000000.png")).unwrap();
    for folder in &summary.folders {
        let cam = Camera::read(&folder.join("camera.txt")).unwrap();
        assert_eq!(cam, scene.camera());
        assert_eq!(cam.size, Some((40, 30)));
        assert!((cam.fx - 0.751875 * 40.0).abs() < 1e-12 && cam.cx == 19.5 && cam.cy == 14.5);
        let gt = read_tum(&folder.join("groundtruth.txt")).unwrap();
        assert_eq!(gt.len(), 5);
        for (i, s) in gt.iter().enumerate() {
            assert!((s.t - i as f64 / 30.0).abs() < 1e-6);
            let p = scene.pose(i);
            assert!((s.pose.translation.vector - p.translation.vector).norm() < 1e-8);
            assert!(s.pose.rotation.angle_to(&p.rotation) < 1e-7);
        }
        for (list, kind) in [("rgb.txt", "rgb"), ("depth.txt", "depth")] {
            let text = std::fs::read_to_string(folder.join(list)).unwrap();
            let lines: Vec<&str> = text.lines().filter(|l| !l.starts_with('#')).collect();
            assert!(text.starts_with("# "));
            assert_eq!(lines.len(), 5);
            let mut listed = Vec::new();
            for (i, l) in lines.iter().enumerate() {
                let (t, file) = l.split_once(' ').unwrap();
                assert_eq!(t, format!("{:.6}", i as f64 / 30.0));
                assert_eq!(file, format!("{kind}/{t}.png"));
                listed.push(file.trim_start_matches(&format!("{kind}/")).to_string());
                let path = folder.join(file);
                if kind == "rgb" {
                    let img = read_rgb(&path).unwrap();
                    assert_eq!((img.width, img.height), (40, 30));
                } else {
                    let d = read_depth(&path).unwrap();
                    assert_eq!((d.width, d.height), (40, 30));
                    if i == 0 {
                        assert_eq!(d, first_depth, "depth is shared by all conditions");
                    }
                }
            }
            let mut on_disk: Vec<String> = std::fs::read_dir(folder.join(kind))
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .collect();
            on_disk.sort();
            listed.sort();
            assert_eq!(on_disk, listed);
        }
    }
    assert_eq!(listed_name(1), "0.033333.png");
    std::fs::remove_dir_all(&dir).unwrap();
}

fn listed_name(i: usize) -> String {
    host_sim::data::synth::frame_file_name(i)
}

#[derive(Parser)]
struct Cli {
    #[command(flatten)]
    args: SynthArgs,
}

fn config_from(argv: &[&str]) -> Result<SynthConfig, clap::Error> {
    let mut full = vec!["synth", "--out", "/tmp/unused"];
    full.extend_from_slice(argv);
    Ok(Cli::try_parse_from(full)?.args.config())
}

#[test]
fn bad_arguments_give_clear_errors() {
    let ok = config_from(&[]).unwrap();
    assert_eq!(
        (ok.scenes, ok.frames, ok.width, ok.height, ok.seed),
        (6, 600, 320, 240, 1)
    );
    assert_eq!(ok.conditions, Condition::defaults());
    for (argv, want) in [
        (
            vec!["--size", "0x5"],
            "--size \"0x5\": sides must be positive",
        ),
        (vec!["--size", "abc"], "--size \"abc\""),
        (vec!["--size", "32xq"], "not a number"),
        (vec!["--size", "9000x10"], "at most 8192"),
        (
            vec!["--conditions", "static,sunny"],
            "unknown condition \"sunny\"",
        ),
        (vec!["--conditions", "static,static"], "listed twice"),
    ] {
        let e = config_from(&argv).unwrap_err().to_string();
        assert!(e.contains(want), "{argv:?}: {e}");
    }
    let mut cfg = config_from(&["--frames", "0"]).unwrap();
    assert!(synthesize(&cfg)
        .unwrap_err()
        .to_string()
        .contains("at least 1"));
    cfg.frames = 1;
    cfg.conditions.clear();
    assert!(synthesize(&cfg)
        .unwrap_err()
        .to_string()
        .contains("no condition"));
}
