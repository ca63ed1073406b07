//! Tests of the CAT training code (`cargo test -p host-sim --features train`).
#![cfg(feature = "train")]

use burn::module::Module;
use burn::tensor::{Device, Tensor, TensorData};
use cat_int8::float::FloatModel;
use cat_int8::UNetConfig;
use clap::ValueEnum;
use host_sim::commands::cat::{self, CatArgs};
use host_sim::data::image::{read_png, write_depth, write_rgb, Decoded, DepthImage, RgbImage};
use host_sim::rng::Rng;
use host_sim::train::data::{batch, denormalise, load_scene, pairs, Batch};
use host_sim::train::export::export;
use host_sim::train::model::validate;
use host_sim::train::store::NetFile;
use host_sim::train::trainer::{adam, loss, psnr_table, train_step, validation_loss};
use host_sim::train::{load_model, save_model, train, ModelDir, NetPreset, TrainOptions, UNet};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// A tiny network for fast tests: 3 levels, 4 features capped at 8, gray, 16 x 24,
/// with dropout on the innermost level ([`TINY_DROPOUT`]).
fn tiny() -> UNetConfig {
    let mut c = UNetConfig::micro();
    c.levels = 3;
    c.base_features = 4;
    c.feature_cap = 8;
    c.in_channels = 1;
    c.out_channels = 1;
    c.height = 16;
    c.width = 24;
    c.innermost_kernel = (4, 4);
    c
}

/// Dropout levels of [`tiny`].
const TINY_DROPOUT: usize = 1;

/// `(rows, cols)` of the output of down level `level`.
fn level_size(cfg: &UNetConfig, level: usize) -> (usize, usize) {
    let s = cfg.shapes().unwrap().stages()[level];
    (s.out_height, s.out_width)
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("host-sim-train-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The canonical appearance of pixel (x, y) of frame `f` of scene `s`.
fn canonical(s: usize, f: usize, x: usize, y: usize) -> f32 {
    let v = 128.0
        + 60.0 * ((x as f32 * 0.4 + f as f32 * 0.3 + s as f32).sin())
        + 40.0 * ((y as f32 * 0.5 - s as f32 * 0.7).cos());
    v.clamp(0.0, 255.0)
}

/// Writes a scene in the synth layout: conditions `static`, `dark` (half as bright) and
/// `global` (0.6 v + 70), `frames` frames of `w x h`.
fn write_scene(root: &Path, s: usize, frames: usize, (w, h): (usize, usize)) {
    let conds: [(&str, f32, f32); 3] = [
        ("static", 1.0, 0.0),
        ("dark", 0.5, 0.0),
        ("global", 0.6, 70.0),
    ];
    for (name, a, b) in conds {
        let dir = root.join(format!("scene_{s:02}")).join(name);
        std::fs::create_dir_all(dir.join("rgb")).unwrap();
        std::fs::create_dir_all(dir.join("depth")).unwrap();
        let (mut rgb_txt, mut depth_txt) = (String::new(), String::new());
        for f in 0..frames {
            let mut img = RgbImage::new(w, h);
            for y in 0..h {
                for x in 0..w {
                    let v = (a * canonical(s, f, x, y) + b).clamp(0.0, 255.0) as u8;
                    let i = (y * w + x) * 3;
                    img.data[i..i + 3].copy_from_slice(&[v, v / 2 + 20, 255 - v]);
                }
            }
            let t = format!("{}.{:06}", 1000 + f, 0);
            write_rgb(&dir.join(format!("rgb/{t}.png")), &img).unwrap();
            let mut d = DepthImage::new(w, h);
            d.data.iter_mut().for_each(|v| *v = 5000);
            write_depth(&dir.join(format!("depth/{t}.png")), &d).unwrap();
            rgb_txt += &format!("{t} rgb/{t}.png\n");
            depth_txt += &format!("{t} depth/{t}.png\n");
        }
        std::fs::write(dir.join("rgb.txt"), rgb_txt).unwrap();
        std::fs::write(dir.join("depth.txt"), depth_txt).unwrap();
    }
}

fn params(m: &UNet) -> Vec<Vec<f32>> {
    let mut v = Vec::new();
    for d in &m.down {
        if let Some(n) = &d.norm {
            v.push(vals(n.gamma.as_ref().unwrap().val()));
            v.push(vals(n.beta.as_ref().unwrap().val()));
        }
        v.push(vals(d.conv.weight.val()));
        v.push(vals(d.conv.bias.as_ref().unwrap().val()));
    }
    for u in &m.up {
        v.push(vals(u.norm.gamma.as_ref().unwrap().val()));
        v.push(vals(u.norm.beta.as_ref().unwrap().val()));
        v.push(vals(u.conv.weight.val()));
        v.push(vals(u.conv.bias.as_ref().unwrap().val()));
    }
    v
}

fn vals<const D: usize>(t: Tensor<D>) -> Vec<f32> {
    t.into_data().as_slice::<f32>().unwrap().to_vec()
}

fn input(cfg: &UNetConfig, n: usize, seed: u64, device: &Device) -> Tensor<4> {
    let mut r = Rng::new(seed);
    let shape = [
        n,
        cfg.in_channels as usize,
        cfg.height as usize,
        cfg.width as usize,
    ];
    let v: Vec<f32> = (0..shape.iter().product())
        .map(|_| (r.unit() * 2.0 - 1.0) as f32)
        .collect();
    Tensor::from_data(TensorData::new(v, shape), device)
}

#[test]
fn paper_parameter_count() {
    let cfg = UNetConfig::paper();
    // Counted by hand from the paper's network (affine norms and biases included).
    assert_eq!(cfg.parameter_count().unwrap(), 39_741_443);
    let m = UNet::new(&cfg, 3, 1, &Device::flex()).unwrap();
    assert_eq!(m.num_params() as u64, cfg.parameter_count().unwrap());
    assert_eq!(level_size(&cfg, cfg.levels as usize - 1), (2, 2));
    assert_eq!(level_size(&cfg, 3), (12, 16));
}

#[test]
fn micro_parameter_count_and_shapes() {
    let cfg = UNetConfig::micro();
    let m = UNet::new(&cfg, 0, 1, &Device::flex()).unwrap();
    assert_eq!(m.num_params() as u64, cfg.parameter_count().unwrap());
    assert_eq!(level_size(&cfg, cfg.levels as usize - 1), (2, 2));
    let out = m.forward(input(&cfg, 2, 3, &Device::flex()));
    assert_eq!(out.dims(), [2, 1, 96, 128]);
}

/// One forward pass of the paper's network at batch 1 (192 x 256 RGB). Measured in the
/// dev profile on the 2-core machine: see the model card.
#[test]
fn paper_forward_pass() {
    let cfg = UNetConfig::paper();
    let device = Device::flex();
    let m = UNet::new(&cfg, 3, 1, &device).unwrap();
    let t0 = Instant::now();
    let out = m.forward(input(&cfg, 1, 5, &device));
    let v = vals(out.clone());
    eprintln!("paper forward pass: {:.2} s", t0.elapsed().as_secs_f64());
    assert_eq!(out.dims(), [1, 3, 192, 256]);
    assert!(v.iter().all(|x| x.is_finite() && x.abs() <= 1.0));
    // Not constant: the network responds to its input.
    let (lo, hi) = v
        .iter()
        .fold((f32::MAX, f32::MIN), |(a, b), &x| (a.min(x), b.max(x)));
    assert!(hi - lo > 1e-4, "output range {lo}..{hi}");
}

#[test]
fn invalid_configurations_are_rejected() {
    assert!(validate(&tiny(), TINY_DROPOUT).is_ok());
    let mut c = tiny();
    c.height = 18; // 18 -> 9 -> 4: the transposed convolution gives back 8, not 9
    assert!(validate(&c, 0).is_err());
    let mut c = tiny();
    c.levels = 1;
    assert!(validate(&c, 0).is_err());
    let e = validate(&tiny(), 4).unwrap_err().to_string();
    assert!(e.contains("4 dropout levels"), "{e}");
    assert!(UNet::new(&tiny(), 4, 1, &Device::flex()).is_err());
    assert!(NetPreset::from_str("huge", false).is_err());
    assert_eq!(NetPreset::from_str("micro", false), Ok(NetPreset::Micro));
}

#[test]
fn seeded_initialisation_is_deterministic() {
    let d = Device::flex();
    let a = params(&UNet::new(&tiny(), TINY_DROPOUT, 7, &d).unwrap());
    let b = params(&UNet::new(&tiny(), TINY_DROPOUT, 7, &d).unwrap());
    let c = params(&UNet::new(&tiny(), TINY_DROPOUT, 8, &d).unwrap());
    assert_eq!(a, b);
    assert_ne!(a, c);
}

#[test]
fn one_training_step_lowers_the_loss() {
    let cfg = tiny();
    let plain = Device::flex();
    let ad = plain.clone().autodiff();
    let mut model = UNet::new(&cfg, TINY_DROPOUT, 3, &ad).unwrap();
    let n = 4;
    let x = vals(input(&cfg, n, 11, &plain));
    // Target: a fixed function of the input (a darker, inverted image).
    let y: Vec<f32> = x.iter().map(|v| -0.5 * v + 0.1).collect();
    let loss = |m: &UNet| {
        let out = vals(m.valid().forward(Tensor::from_data(
            TensorData::new(x.clone(), [n, 1, cfg.height as usize, cfg.width as usize]),
            &plain,
        )));
        out.iter()
            .zip(&y)
            .map(|(a, b)| f64::from(a - b).powi(2))
            .sum::<f64>()
            / y.len() as f64
    };
    let before = loss(&model);
    let mut optim = adam(0.9);
    let mut rng = Rng::new(1);
    // Dropout off for this check: the loss is measured without it.
    model.dropout_from = cfg.levels as usize;
    let step_loss;
    (model, step_loss) = train_step(
        model,
        &mut optim,
        1e-4,
        0.0,
        Batch {
            x: x.clone(),
            y: y.clone(),
            n,
        },
        &cfg,
        &mut rng,
        &ad,
    );
    let after = loss(&model);
    assert!(
        (step_loss - before).abs() < 1e-6 * before.max(1.0),
        "{step_loss} vs {before}"
    );
    assert!(after < before, "loss {before} -> {after}");
}

#[test]
fn save_and_load_are_exact() {
    let dir = tmp("save");
    let cfg = tiny();
    let d = Device::flex();
    let m = UNet::new(&cfg, TINY_DROPOUT, 5, &d).unwrap();
    let p = dir.join("m.bpk");
    save_model(&m, &p).unwrap();
    save_model(&m, &p).unwrap(); // overwrites
    let back = load_model(&cfg, TINY_DROPOUT, &p, &d).unwrap();
    assert_eq!(params(&m), params(&back));
    let x = input(&cfg, 2, 9, &d);
    assert_eq!(vals(m.forward(x.clone())), vals(back.forward(x)));
    // Another configuration does not load, and the error names the file.
    let mut other = cfg;
    other.base_features = 2;
    other.feature_cap = 4;
    let e = load_model(&other, TINY_DROPOUT, &p, &d)
        .unwrap_err()
        .to_string();
    assert!(e.contains("m.bpk"), "{e}");
    let e = load_model(&cfg, TINY_DROPOUT, &dir.join("none.bpk"), &d)
        .unwrap_err()
        .to_string();
    assert!(e.contains("none.bpk"), "{e}");
}

#[test]
fn scenes_load_and_pair_every_condition_with_the_canonical_frame() {
    let root = tmp("scene");
    write_scene(&root, 0, 3, (30, 20));
    let sc = load_scene(&root.join("scene_00"), "static", (24, 16), 1, 1, 1).unwrap();
    assert_eq!(sc.conditions, ["dark", "global", "static"]);
    assert_eq!(sc.canonical, 2);
    assert_eq!(sc.targets.len(), 3);
    assert_eq!(sc.targets, sc.inputs[2]);
    let p = pairs(std::slice::from_ref(&sc));
    assert_eq!(p.len(), 9);
    let Batch { x, y, n } = batch(std::slice::from_ref(&sc), &p[..2], (24, 16), None);
    assert_eq!(n, 2);
    assert_eq!((x.len(), y.len()), (2 * 24 * 16, 2 * 24 * 16));
    assert!(x.iter().chain(&y).all(|v| (-1.0..=1.0).contains(v)));
    // A missing canonical condition is an error naming the scene folder.
    let e = load_scene(&root.join("scene_00"), "overcast", (24, 16), 1, 1, 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("scene_00") && e.contains("overcast"), "{e}");
    // A condition missing a canonical frame names its rgb.txt.
    let dark = root.join("scene_00/dark/rgb.txt");
    let text = std::fs::read_to_string(&dark).unwrap();
    std::fs::write(&dark, text.lines().take(2).collect::<Vec<_>>().join("\n")).unwrap();
    let e = load_scene(&root.join("scene_00"), "static", (24, 16), 1, 1, 1)
        .unwrap_err()
        .to_string();
    assert!(e.contains("dark/rgb.txt"), "{e}");
}

fn options(data: &Path, out: &Path, epochs: usize, resume: bool) -> TrainOptions {
    TrainOptions {
        data: data.to_path_buf(),
        out: out.to_path_buf(),
        net: tiny(),
        dropout_levels: TINY_DROPOUT,
        canonical: "static".into(),
        val_scene: None,
        epochs,
        batch: 4,
        lr: 1e-3,
        beta1: 0.9,
        grad_weight: 0.0,
        seed: 3,
        aug_scale: 1.25,
        frame_stride: 1,
        val_stride: 1,
        resume,
        quiet: true,
        device: Device::flex(),
    }
}

#[test]
fn training_keeps_the_best_epoch_resumes_and_runs_cat() {
    let root = tmp("run");
    let data = root.join("data");
    for s in 0..3 {
        write_scene(&data, s, 4, (30, 20));
    }
    // Three epochs in one go, and two then one resumed: the same run.
    let a = root.join("a");
    let ra = train(&options(&data, &a, 3, false)).unwrap();
    let b = root.join("b");
    train(&options(&data, &b, 2, false)).unwrap();
    let rb = train(&options(&data, &b, 3, true)).unwrap();
    assert_eq!(ra.state.log.len(), 3);
    assert_eq!(ra.state.val_scene, "scene_02");
    assert_eq!(ra.state.train_scenes, ["scene_00", "scene_01"]);
    let strip = |r: &host_sim::train::TrainReport| {
        r.state
            .log
            .iter()
            .map(|e| (e.train_loss, e.val_loss))
            .collect::<Vec<_>>()
    };
    // The resumed epochs' losses come back from state.json, whose parse may be an ulp
    // off; the weights below must be bit for bit the same.
    for (x, y) in strip(&ra).iter().zip(strip(&rb)) {
        assert!((x.0 - y.0).abs() <= 1e-12 * x.0 && (x.1 - y.1).abs() <= 1e-12 * x.1);
    }
    assert_eq!(rb.state.log.len(), 3);
    let d = Device::flex();
    let wa = params(&load_model(&tiny(), TINY_DROPOUT, &a.join("last.bpk"), &d).unwrap());
    let wb = params(&load_model(&tiny(), TINY_DROPOUT, &b.join("last.bpk"), &d).unwrap());
    assert_eq!(wa, wb);
    // The kept model is the epoch of least validation loss, and it is what model.bpk holds.
    let best = ra
        .state
        .log
        .iter()
        .min_by(|x, y| x.val_loss.total_cmp(&y.val_loss))
        .unwrap();
    assert_eq!(ra.state.best_epoch, best.epoch);
    let m = load_model(&tiny(), TINY_DROPOUT, &a.join("model.bpk"), &d).unwrap();
    let sc = load_scene(&data.join("scene_02"), "static", (24, 16), 1, 1, 1).unwrap();
    let scenes = [sc];
    let v = validation_loss(&m, &scenes, &pairs(&scenes), &tiny(), 4, 0.0, &d);
    assert!((v - best.val_loss).abs() < 1e-9, "{v} vs {}", best.val_loss);
    // Loss curve and PSNR table.
    let csv = std::fs::read_to_string(a.join("loss.csv")).unwrap();
    assert_eq!(csv.lines().count(), 4, "{csv}");
    assert!(csv.starts_with("epoch,train_loss,val_loss"));
    let psnr = std::fs::read_to_string(a.join("psnr.csv")).unwrap();
    assert_eq!(psnr.lines().count(), 4, "{psnr}");
    let rows: Vec<&str> = ra.psnr.iter().map(|r| r.condition.as_str()).collect();
    assert_eq!(rows, ["dark", "global", "static"]);
    // The canonical condition's input PSNR is infinite (input = target).
    assert!(ra.psnr[2].input.is_infinite());

    // `cat` on a folder writes one image of the network size per input.
    let out = root.join("cat");
    cat::run(&CatArgs {
        cat: a.clone(),
        input: data.join("scene_02/dark/rgb"),
        out: out.clone(),
        force: Default::default(),
        quiet: true,
    })
    .unwrap();
    let written: Vec<_> = std::fs::read_dir(&out)
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "png")
        })
        .collect();
    assert_eq!(written.len(), 4);
    assert!(out.join(".host-sim-cat").is_file());
    match read_png(&out.join("1000.000000.png")).unwrap() {
        Decoded::Gray(g) => assert_eq!((g.width, g.height), (24, 16)),
        other => panic!("expected a gray image, got {other:?}"),
    }
    // A model folder without a model is an error naming what is missing.
    let e = cat::run(&CatArgs {
        cat: root.join("nothing"),
        input: data.join("scene_02/dark/rgb"),
        out: out.clone(),
        force: Default::default(),
        quiet: true,
    })
    .unwrap_err()
    .to_string();
    assert!(e.contains("model.cat8") && e.contains("nothing"), "{e}");
}

#[test]
fn training_rejects_bad_options() {
    let root = tmp("bad");
    let data = root.join("data");
    write_scene(&data, 0, 2, (30, 20));
    // One scene: nothing to hold out.
    let e = train(&options(&data, &root.join("o"), 1, false))
        .unwrap_err()
        .to_string();
    assert!(e.contains("at least 2 scenes"), "{e}");
    write_scene(&data, 1, 2, (30, 20));
    let mut o = options(&data, &root.join("o"), 1, false);
    o.val_scene = Some("scene_09".into());
    let e = train(&o).unwrap_err().to_string();
    assert!(e.contains("scene_09"), "{e}");
    let e = train(&options(&data, &root.join("fresh"), 1, true))
        .unwrap_err()
        .to_string();
    assert!(e.contains("net.json"), "{e}");
    for (beta1, grad_weight, what) in [
        (1.0, 0.0, "beta1"),
        (-0.1, 0.0, "beta1"),
        (0.5, -1.0, "gradient loss weight"),
        (0.5, f64::NAN, "gradient loss weight"),
    ] {
        let mut o = options(&data, &root.join("o"), 1, false);
        (o.beta1, o.grad_weight) = (beta1, grad_weight);
        let e = train(&o).unwrap_err().to_string();
        assert!(e.contains(what), "{beta1} {grad_weight}: {e}");
    }
}

/// The loss on image gradients: a constant offset has no gradient error, so any weight
/// gives the L2 loss; a checkerboard error of +-a has pixel differences of +-2a, so the
/// loss is `a^2 + w (4a^2 + 4a^2) / 2 = a^2 (1 + 4w)`.
#[test]
fn gradient_loss_measures_the_error_of_pixel_differences() {
    let d = Device::flex();
    let (n, h, w) = (2, 6, 8);
    let target: Vec<f32> = (0..n * h * w)
        .map(|i| (i as f32 * 0.37).sin() * 0.5)
        .collect();
    let t = |v: Vec<f32>| Tensor::<4>::from_data(TensorData::new(v, [n, 1, h, w]), &d);
    let scalar = |l: Tensor<1>| f64::from(l.into_scalar::<f32>());
    let shifted: Vec<f32> = target.iter().map(|v| v + 0.25).collect();
    for weight in [0.0, 1.0, 3.0] {
        let l = scalar(loss(t(shifted.clone()), t(target.clone()), weight));
        assert!((l - 0.0625).abs() < 1e-6, "weight {weight}: {l}");
    }
    let a = 0.1f32;
    let checker: Vec<f32> = target
        .iter()
        .enumerate()
        .map(|(i, v)| {
            let (y, x) = ((i / w) % h, i % w);
            v + if (x + y) % 2 == 0 { a } else { -a }
        })
        .collect();
    for weight in [0.0, 0.5, 2.0] {
        let l = scalar(loss(t(checker.clone()), t(target.clone()), weight));
        let want = f64::from(a * a) * (1.0 + 4.0 * weight);
        assert!((l - want).abs() < 1e-6, "weight {weight}: {l} vs {want}");
    }
}

#[test]
fn presets_and_net_json() {
    assert_eq!(NetPreset::Micro.config(), UNetConfig::micro());
    assert_eq!(NetPreset::Micro.dropout_levels(), 0);
    assert_eq!(NetPreset::Paper.config(), UNetConfig::paper());
    assert_eq!(NetPreset::Paper.dropout_levels(), 3);
    let dir = tmp("net-json");
    let md = ModelDir::new(&dir);
    let f = NetFile {
        net: tiny(),
        dropout_levels: TINY_DROPOUT,
        canonical: "static".into(),
    };
    md.write_net(&f).unwrap();
    assert_eq!(md.read_net().unwrap(), f);
    let text = std::fs::read_to_string(dir.join("net.json")).unwrap();
    assert!(
        text.contains("\"dropout_levels\": 1") && text.contains("\"innermost_kernel\""),
        "{text}"
    );
    // The residual flag is written only when set, so earlier models' files read and
    // write as before.
    assert!(!text.contains("residual"), "{text}");
    let mut residual = f.clone();
    residual.net.residual = true;
    md.write_net(&residual).unwrap();
    let flagged = std::fs::read_to_string(dir.join("net.json")).unwrap();
    assert!(flagged.contains("\"residual\": true"), "{flagged}");
    assert_eq!(md.read_net().unwrap(), residual);
    md.write_net(&f).unwrap();
    // More dropout levels than levels: an error naming the file.
    std::fs::write(
        dir.join("net.json"),
        text.replace("\"dropout_levels\": 1", "\"dropout_levels\": 9"),
    )
    .unwrap();
    let e = md.read_net().unwrap_err().to_string();
    assert!(
        e.contains("net.json") && e.contains("9 dropout levels"),
        "{e}"
    );
}

/// The exported `.catf`, run through cat-int8's float reference, gives the burn output.
fn check_export(cfg: &UNetConfig, seed: u64, inputs: usize) {
    let d = Device::flex();
    let m = UNet::new(cfg, 0, seed, &d).unwrap();
    let dir = tmp(&format!("export-{seed}"));
    let p = dir.join("m.catf");
    export(&m, cfg, &p).unwrap();
    let f = FloatModel::read(&p).unwrap();
    let mut worst = 0f32;
    for k in 0..inputs {
        let x = input(cfg, 1, 100 + k as u64, &d);
        let burn_out: Vec<f32> = vals(m.forward(x.clone()))
            .into_iter()
            .map(denormalise)
            .collect();
        let unit: Vec<f32> = vals(x).iter().map(|v| v * 0.5 + 0.5).collect();
        let reference = f.forward(&unit).unwrap();
        assert_eq!(reference.len(), burn_out.len());
        for (a, b) in reference.iter().zip(&burn_out) {
            worst = worst.max((a - b).abs());
        }
    }
    eprintln!("export max abs diff: {worst:e}");
    assert!(worst < 1e-4, "max abs diff {worst}");
}

#[test]
fn export_matches_the_float_reference_tiny() {
    check_export(&tiny(), 21, 3);
}

#[test]
fn export_matches_the_float_reference_residual() {
    let mut cfg = tiny();
    cfg.residual = true;
    check_export(&cfg, 23, 3);
    let d = Device::flex();
    let mut m = UNet::new(&cfg, 0, 24, &d).unwrap();
    let dir = tmp("export-residual");
    let p = dir.join("m.catf");
    export(&m, &cfg, &p).unwrap();
    assert!(FloatModel::read(&p).unwrap().config().residual);
    // With the last convolution zeroed the correction is 0: the input passes through.
    let last = &mut m.up[0].conv;
    last.weight = last.weight.clone().map(|w| w.zeros_like());
    last.bias = last.bias.clone().map(|b| b.map(|b| b.zeros_like()));
    let x = input(&cfg, 2, 7, &d);
    let out = vals(m.forward(x.clone()));
    let x = vals(x);
    let worst = out
        .iter()
        .zip(&x)
        .map(|(a, b)| (a - b).abs())
        .fold(0f32, f32::max);
    assert!(worst < 1e-6, "max abs diff {worst}");
}

#[test]
fn export_matches_the_float_reference_micro() {
    check_export(&UNetConfig::micro(), 22, 3);
}

/// The shipped model (`models/micro`): the micro configuration, and its `.catf` export
/// runs in cat-int8's float reference as the burn weights do.
#[test]
fn shipped_micro_model_matches_its_export() {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/micro");
    let d = Device::flex();
    let (f, m) = ModelDir::new(&dir).load(&d).unwrap();
    assert_eq!(f.net, UNetConfig::micro());
    assert_eq!(f.dropout_levels, 0);
    assert_eq!(f.canonical, "static");
    let float = FloatModel::read(dir.join("model.catf")).unwrap();
    assert_eq!(float.config(), cat_int8::UNetConfig::micro());
    let mut worst = 0f32;
    for k in 0..3 {
        let x = input(&f.net, 1, 200 + k, &d);
        let ours: Vec<f32> = vals(m.forward(x.clone()))
            .into_iter()
            .map(denormalise)
            .collect();
        let unit: Vec<f32> = vals(x).iter().map(|v| v * 0.5 + 0.5).collect();
        for (a, b) in float.forward(&unit).unwrap().iter().zip(&ours) {
            worst = worst.max((a - b).abs());
        }
    }
    assert!(worst < 1e-4, "max abs diff {worst}");
}

/// The shipped model helps on its held-out scene: all 200 frames of `scene_03`,
/// rendered again by `host-sim synth` exactly as for training (model card), come out
/// closer to the canonical image than they went in, in every non-canonical condition,
/// and the canonical frames stay close to themselves. (On a few frames alone it need not:
/// where a condition barely differs from the canonical lighting, the input can be above
/// the model's ~26 dB reproduction accuracy.)
#[test]
#[ignore = "renders the whole held-out scene (1 400 frames, about 10 s); run by hand: cargo test -p host-sim --features train --test train -- --ignored"]
fn shipped_micro_model_helps_on_the_held_out_scene() {
    let root = tmp("held-out");
    host_sim::data::synth::synthesize(&host_sim::data::synth::SynthConfig {
        out: root.clone(),
        scenes: 1,
        first_scene: 3,
        frames: 200,
        width: 160,
        height: 120,
        seed: 1,
        conditions: host_sim::data::synth::Condition::defaults(),
        depth_noise: false,
        quiet: true,
    })
    .unwrap();
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/micro");
    let d = Device::flex();
    let (f, m) = ModelDir::new(&dir).load(&d).unwrap();
    let rows = psnr_table(&m, &root.join("scene_03"), &f.net, "static", 1, &d).unwrap();
    assert_eq!(rows.len(), 7);
    for r in &rows {
        eprintln!("{} {:.2} -> {:.2}", r.condition, r.input, r.output);
        if r.condition == "static" {
            assert!(r.output > 24.0, "canonical: {:.2} dB", r.output);
        } else {
            assert!(
                r.output > r.input + 3.0,
                "{}: {:.2} -> {:.2} dB",
                r.condition,
                r.input,
                r.output
            );
        }
    }
}

/// `host-sim study speed` measures every backend on the shipped model, one core,
/// and cross-checks their outputs: int8 backends bit-identical, burn against the
/// float reference within 1e-4, int8 against float at the model's accuracy.
#[test]
fn speed_study_measures_every_backend_on_one_core() {
    use host_sim::commands::study::speed::{
        measure, SpeedArgs, BURN_FLEX, FLOAT_REFERENCE, INT8_FAST,
    };
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/micro");
    let report = measure(&SpeedArgs {
        model: dir,
        runs: 1,
        out: PathBuf::new(),
        force: Default::default(),
    })
    .unwrap();
    let names: Vec<&str> = report.rows.iter().map(|r| r.name.as_str()).collect();
    for name in [FLOAT_REFERENCE, BURN_FLEX, INT8_FAST] {
        assert!(names.contains(&name), "{names:?}");
    }
    assert_eq!(report.macs, cat_int8::UNetConfig::micro().macs().unwrap());
    assert!(report.int8_identical);
    assert!(report.burn_vs_float < 1e-4, "{}", report.burn_vs_float);
    assert!(report.int8_psnr > 40.0, "{}", report.int8_psnr);
    assert_eq!(report.ratios(FLOAT_REFERENCE).unwrap().0, 1.0);
    assert_eq!(report.ratios(BURN_FLEX).unwrap().1, 1.0);
    // (The cores busy count the whole process, the other tests included, so
    // they are only printed here.)
    assert!(report.rows.iter().all(|r| r.time.as_secs_f64() > 0.0));
    let text = report.to_string();
    assert!(
        text.contains("| burn Flex (f32) |") && text.contains("peak"),
        "{text}"
    );
}

#[test]
fn checkpoints_are_stamped_and_checked_on_resume() {
    let root = tmp("stamp");
    let data = root.join("data");
    for s in 0..3 {
        write_scene(&data, s, 2, (30, 20));
    }
    let out = root.join("m");
    train(&options(&data, &out, 1, false)).unwrap();
    let state: host_sim::train::trainer::RunState =
        serde_json::from_str(&std::fs::read_to_string(out.join("state.json")).unwrap()).unwrap();
    let stamp = state.checkpoint.clone().expect("state.json stamped");
    assert_eq!(stamp.epoch, 1);
    let names: Vec<&str> = stamp.files.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["last.bpk", "last-optim.bpk", "model.bpk"]);
    // No temporary file is left behind.
    for e in std::fs::read_dir(&out).unwrap() {
        let name = e.unwrap().file_name().to_string_lossy().to_string();
        assert!(!name.contains(".tmp"), "{name} left behind");
    }
    // A weight file of another epoch (here: one byte changed) is refused by name.
    let last = out.join("last.bpk");
    let good = std::fs::read(&last).unwrap();
    let mut bad = good.clone();
    let mid = bad.len() / 2;
    bad[mid] ^= 1;
    std::fs::write(&last, &bad).unwrap();
    let e = train(&options(&data, &out, 2, true))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("last.bpk") && e.contains("does not match the checkpoint"),
        "{e}"
    );
    std::fs::write(&last, &good).unwrap();
    // A state.json whose stamp is of another epoch than its log.
    let mut other = state.clone();
    other.checkpoint.as_mut().unwrap().epoch = 2;
    let state_path = out.join("state.json");
    std::fs::write(&state_path, serde_json::to_string(&other).unwrap()).unwrap();
    let e = train(&options(&data, &out, 2, true))
        .unwrap_err()
        .to_string();
    assert!(e.contains("state.json") && e.contains("epoch 2"), "{e}");
    // An unstamped one (an older version's, or written by hand).
    other.checkpoint = None;
    std::fs::write(&state_path, serde_json::to_string(&other).unwrap()).unwrap();
    let e = train(&options(&data, &out, 2, true))
        .unwrap_err()
        .to_string();
    assert!(e.contains("no checkpoint stamp"), "{e}");
    // Restored: the resume goes on.
    std::fs::write(&state_path, serde_json::to_string(&state).unwrap()).unwrap();
    assert_eq!(
        train(&options(&data, &out, 2, true))
            .unwrap()
            .state
            .log
            .len(),
        2
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn train_refuses_a_non_empty_out_without_resume() {
    use clap::Parser;
    let root = tmp("refuse");
    // A copy of the shipped model folder's configuration stands for models/micro.
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("../models/micro/net.json");
    let out = root.join("micro");
    std::fs::create_dir_all(&out).unwrap();
    std::fs::copy(&shipped, out.join("net.json")).unwrap();
    let before = std::fs::read(out.join("net.json")).unwrap();
    let data = root.join("data");
    for s in 0..2 {
        write_scene(&data, s, 2, (30, 20));
    }
    let run = |extra: &[&str]| {
        let mut argv = vec!["host-sim", "train", "--epochs", "1", "--quiet"];
        argv.extend_from_slice(&["--data", data.to_str().unwrap()]);
        argv.extend_from_slice(&["--out", out.to_str().unwrap()]);
        argv.extend_from_slice(extra);
        let cli = host_sim::commands::Cli::try_parse_from(argv).unwrap();
        host_sim::commands::run(&cli.command).map_err(|e| e.to_string())
    };
    let e = run(&[]).unwrap_err();
    assert!(e.contains("not empty") && e.contains("--resume"), "{e}");
    // --resume into a folder without a checkpoint or marker: refused as well.
    let e = run(&["--resume"]).unwrap_err();
    assert!(e.contains("checkpoint"), "{e}");
    assert_eq!(std::fs::read(out.join("net.json")).unwrap(), before);
    // Into the data it reads: refused.
    let inside = data.join("model");
    let argv = [
        "host-sim",
        "train",
        "--data",
        data.to_str().unwrap(),
        "--out",
        inside.to_str().unwrap(),
        "--force",
    ];
    let cli = host_sim::commands::Cli::try_parse_from(argv).unwrap();
    let e = host_sim::commands::run(&cli.command)
        .unwrap_err()
        .to_string();
    assert!(e.contains("which host-sim train reads"), "{e}");
    std::fs::remove_dir_all(&root).unwrap();
}
