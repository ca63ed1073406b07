//! The dataset readers (ETHL, Virtual KITTI 1.3.1 and 2.0, KITTI odometry) on fixtures
//! written here in their published layouts, the stereo matcher on rendered pairs, and
//! stereo VO on a rendered street.
//!
//! The fixtures are rendered by a small ray caster over textured axis-aligned rectangles,
//! so ground truth (poses, depth, disparity) is known exactly.

mod common;
use common::copy_dir;
use host_sim::commands::track::{
    load, run_vo, SegmentArgs, SequenceArgs, TrackArgs, VariantArgs, VoArgs,
};
use host_sim::data::camera::Camera;
use host_sim::data::image::{write_depth, write_gray, write_rgb, DepthImage, GrayImage, RgbImage};
use host_sim::data::stereo::{disparity, StereoParams};
use host_sim::data::synth::layout::c_exp;
use host_sim::data::trajectory::Stamped;
use host_sim::data::{
    load_dataset, pair_conditions, ConditionFrames, DatasetKind, DatasetSpec, DepthKind,
    LoadOptions, LoadedSequence,
};
use host_sim::eval::{evaluate, EvalOptions};
use host_sim::pipeline::{FrameRecord, Pipeline, Variant};
use host_sim::Pose;
use nalgebra::{Matrix3, Translation3, UnitQuaternion, Vector3};
use std::path::{Path, PathBuf};
use tracker_core::{Config, Status};

// ---------------------------------------------------------------------------------------
// Fixture helpers
// ---------------------------------------------------------------------------------------

fn temp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("host-sim-ds-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn mkdir(p: &Path) -> &Path {
    std::fs::create_dir_all(p).unwrap();
    p
}

/// Row-major 3 x 4 of a pose.
fn rows_3x4(p: &Pose) -> [f64; 12] {
    let r = p.rotation.to_rotation_matrix();
    let m = r.matrix();
    let t = p.translation.vector;
    [
        m[(0, 0)],
        m[(0, 1)],
        m[(0, 2)],
        t.x,
        m[(1, 0)],
        m[(1, 1)],
        m[(1, 2)],
        t.y,
        m[(2, 0)],
        m[(2, 1)],
        m[(2, 2)],
        t.z,
    ]
}

fn pose(t: [f64; 3], axis_angle: [f64; 3]) -> Pose {
    Pose::from_parts(
        Translation3::new(t[0], t[1], t[2]),
        UnitQuaternion::from_scaled_axis(Vector3::from(axis_angle)),
    )
}

fn pose_error(a: &Pose, b: &Pose) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle().to_degrees())
}

fn err_of<T: std::fmt::Debug>(r: host_sim::Result<T>) -> String {
    r.unwrap_err().to_string()
}

// ---------------------------------------------------------------------------------------
// Ray caster
// ---------------------------------------------------------------------------------------

/// A rectangle in the plane `p[axis] = at`, spanning `lo..hi` in the other two axes (in
/// increasing axis order).
#[derive(Clone, Copy)]
struct Quad {
    axis: usize,
    at: f64,
    lo: [f64; 2],
    hi: [f64; 2],
}

struct Scene {
    quads: Vec<Quad>,
    /// Spatial frequency scale of the solid texture.
    scale: f64,
    /// Value where no rectangle is hit (sky).
    background: f64,
}

#[derive(Clone, Copy)]
struct Cam {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
}

impl Scene {
    /// A band-limited solid texture in [0.02, 0.98].
    fn texture(&self, p: Vector3<f64>) -> f64 {
        let s = self.scale;
        let waves: [([f64; 3], f64, f64); 5] = [
            ([1.7, 2.9, -1.1], 0.18, 0.3),
            ([-3.1, 1.3, 3.7], 0.12, 1.1),
            ([5.3, -4.1, 2.2], 0.08, 2.0),
            ([-7.9, 6.1, -5.3], 0.06, 0.0),
            ([11.3, 9.7, 8.9], 0.04, 0.7),
        ];
        0.5 + waves
            .iter()
            .map(|(k, a, ph)| a * (s * (k[0] * p.x + k[1] * p.y + k[2] * p.z) + ph).sin())
            .sum::<f64>()
    }

    /// Ray parameter and value of the nearest hit.
    fn cast(&self, o: Vector3<f64>, d: Vector3<f64>) -> Option<(f64, f64)> {
        let mut best: Option<f64> = None;
        for q in &self.quads {
            if d[q.axis].abs() < 1e-12 {
                continue;
            }
            let t = (q.at - o[q.axis]) / d[q.axis];
            if t <= 1e-9 || best.is_some_and(|b| t >= b) {
                continue;
            }
            let p = o + d * t;
            let others = [(q.axis + 1) % 3, (q.axis + 2) % 3];
            let (a, b) = (others[0].min(others[1]), others[0].max(others[1]));
            if (q.lo[0]..=q.hi[0]).contains(&p[a]) && (q.lo[1]..=q.hi[1]).contains(&p[b]) {
                best = Some(t);
            }
        }
        best.map(|t| (t, self.texture(o + d * t)))
    }

    /// Gray in [0, 1] (box filter over `ss x ss` samples per pixel) and depth along the
    /// optical axis at the pixel centre (0 where nothing is hit).
    fn render(&self, cam: Cam, c2w: &Pose, w: usize, h: usize, ss: usize) -> (Vec<f64>, Vec<f64>) {
        let o = c2w.translation.vector;
        let rot = c2w.rotation;
        let ray =
            |u: f64, v: f64| rot * Vector3::new((u - cam.cx) / cam.fx, (v - cam.cy) / cam.fy, 1.0);
        let mut gray = vec![0.0; w * h];
        let mut depth = vec![0.0; w * h];
        for y in 0..h {
            for x in 0..w {
                let mut sum = 0.0;
                for sy in 0..ss {
                    for sx in 0..ss {
                        let u = x as f64 - 0.5 + (sx as f64 + 0.5) / ss as f64;
                        let v = y as f64 - 0.5 + (sy as f64 + 0.5) / ss as f64;
                        sum += self.cast(o, ray(u, v)).map_or(self.background, |h| h.1);
                    }
                }
                gray[y * w + x] = sum / (ss * ss) as f64;
                // The ray's optical-axis component is 1: its parameter is the depth.
                depth[y * w + x] = self.cast(o, ray(x as f64, y as f64)).map_or(0.0, |h| h.0);
            }
        }
        (gray, depth)
    }
}

fn to_u8(v: f64) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

fn gray_image(w: usize, h: usize, g: &[f64]) -> GrayImage {
    GrayImage {
        width: w,
        height: h,
        data: g.iter().map(|&v| to_u8(v)).collect(),
    }
}

/// A tinted colour image from gray (so the channels differ).
fn rgb_image(w: usize, h: usize, g: &[f64]) -> RgbImage {
    RgbImage {
        width: w,
        height: h,
        data: g
            .iter()
            .flat_map(|&v| [to_u8(v * 1.05), to_u8(v), to_u8(v * 0.9 + 0.03)])
            .collect(),
    }
}

/// The inside of a box room, half-extents `half`, centred at the origin.
fn room(half: [f64; 3], scale: f64) -> Scene {
    let mut quads = Vec::new();
    for axis in 0..3 {
        let others = [(axis + 1) % 3, (axis + 2) % 3];
        let (a, b) = (others[0].min(others[1]), others[0].max(others[1]));
        for sign in [-1.0, 1.0] {
            quads.push(Quad {
                axis,
                at: sign * half[axis],
                lo: [-half[a], -half[b]],
                hi: [half[a], half[b]],
            });
        }
    }
    Scene {
        quads,
        scale,
        background: 0.5,
    }
}

// ---------------------------------------------------------------------------------------
// A minimal baseline JPEG encoder (4:4:4, quantisation 1, flat Huffman tables), for the
// Virtual KITTI 2.0 fixture: enough to make real JPEG files for the decoder to read.
// ---------------------------------------------------------------------------------------

fn zigzag() -> [usize; 64] {
    let mut z = [0usize; 64];
    let mut k = 0;
    for s in 0..15usize {
        let lo = s.saturating_sub(7);
        let hi = s.min(7);
        let rows: Vec<usize> = if s % 2 == 0 {
            (lo..=hi).rev().collect()
        } else {
            (lo..=hi).collect()
        };
        for i in rows {
            z[k] = i * 8 + (s - i);
            k += 1;
        }
    }
    z
}

struct Bits {
    out: Vec<u8>,
    acc: u32,
    n: u32,
}

impl Bits {
    fn put(&mut self, value: u32, len: u32) {
        for i in (0..len).rev() {
            self.acc = (self.acc << 1) | ((value >> i) & 1);
            self.n += 1;
            if self.n == 8 {
                let b = self.acc as u8;
                self.out.push(b);
                if b == 0xFF {
                    self.out.push(0);
                }
                self.acc = 0;
                self.n = 0;
            }
        }
    }
}

fn category(v: i32) -> u32 {
    32 - v.unsigned_abs().leading_zeros()
}

fn amplitude_bits(v: i32, s: u32) -> u32 {
    if v >= 0 {
        v as u32
    } else {
        (v + (1 << s) - 1) as u32
    }
}

fn encode_jpeg(img: &RgbImage) -> Vec<u8> {
    let (w, h) = (img.width, img.height);
    let zz = zigzag();
    let ac_symbols: Vec<u8> = std::iter::once(0x00u8)
        .chain(std::iter::once(0xF0))
        .chain((0..16u8).flat_map(|r| (1..=10u8).map(move |s| (r << 4) | s)))
        .collect();
    let ac_code = |sym: u8| ac_symbols.iter().position(|&s| s == sym).unwrap() as u32;
    let mut f = vec![0xFF, 0xD8];
    // APP0 JFIF.
    f.extend_from_slice(&[
        0xFF, 0xE0, 0, 16, b'J', b'F', b'I', b'F', 0, 1, 1, 0, 0, 1, 0, 1, 0, 0,
    ]);
    // DQT: all ones.
    f.extend_from_slice(&[0xFF, 0xDB, 0, 67, 0]);
    f.extend_from_slice(&[1u8; 64]);
    // SOF0.
    f.extend_from_slice(&[0xFF, 0xC0, 0, 17, 8]);
    f.extend_from_slice(&(h as u16).to_be_bytes());
    f.extend_from_slice(&(w as u16).to_be_bytes());
    f.push(3);
    for id in 1..=3u8 {
        f.extend_from_slice(&[id, 0x11, 0]);
    }
    // DHT: DC 0 (12 symbols of 4 bits), AC 0 (162 symbols of 8 bits).
    let mut dht = vec![0x00];
    let mut counts = [0u8; 16];
    counts[3] = 12;
    dht.extend_from_slice(&counts);
    dht.extend(0..12u8);
    dht.push(0x10);
    let mut counts = [0u8; 16];
    counts[7] = ac_symbols.len() as u8;
    dht.extend_from_slice(&counts);
    dht.extend_from_slice(&ac_symbols);
    f.extend_from_slice(&[0xFF, 0xC4]);
    f.extend_from_slice(&((dht.len() + 2) as u16).to_be_bytes());
    f.extend_from_slice(&dht);
    // SOS.
    f.extend_from_slice(&[0xFF, 0xDA, 0, 12, 3, 1, 0x00, 2, 0x00, 3, 0x00, 0, 63, 0]);
    let sample = |x: usize, y: usize, c: usize| -> f64 {
        let p = &img.data[(y.min(h - 1) * w + x.min(w - 1)) * 3..][..3];
        let (r, g, b) = (f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        match c {
            0 => 0.299 * r + 0.587 * g + 0.114 * b,
            1 => -0.168736 * r - 0.331264 * g + 0.5 * b + 128.0,
            _ => 0.5 * r - 0.418688 * g - 0.081312 * b + 128.0,
        }
    };
    let cosines: Vec<f64> = (0..64)
        .map(|i| {
            let (x, u) = (i / 8, i % 8);
            ((2 * x + 1) as f64 * u as f64 * std::f64::consts::PI / 16.0).cos()
        })
        .collect();
    let cu = |u: usize| {
        if u == 0 {
            std::f64::consts::FRAC_1_SQRT_2
        } else {
            1.0
        }
    };
    let mut bits = Bits {
        out: Vec::new(),
        acc: 0,
        n: 0,
    };
    let mut prev_dc = [0i32; 3];
    for by in (0..h).step_by(8) {
        for bx in (0..w).step_by(8) {
            for (c, prev) in prev_dc.iter_mut().enumerate() {
                let block: Vec<f64> = (0..64)
                    .map(|i| sample(bx + i % 8, by + i / 8, c) - 128.0)
                    .collect();
                let mut coef = [0i32; 64];
                for v in 0..8 {
                    for u in 0..8 {
                        let mut s = 0.0;
                        for y in 0..8 {
                            for x in 0..8 {
                                s += block[y * 8 + x] * cosines[x * 8 + u] * cosines[y * 8 + v];
                            }
                        }
                        coef[v * 8 + u] = (0.25 * cu(u) * cu(v) * s).round() as i32;
                    }
                }
                let diff = coef[0] - *prev;
                *prev = coef[0];
                let s = category(diff);
                bits.put(s, 4);
                bits.put(amplitude_bits(diff, s), s);
                let mut run = 0u8;
                for &k in &zz[1..] {
                    let v = coef[k];
                    if v == 0 {
                        run += 1;
                        continue;
                    }
                    while run > 15 {
                        bits.put(ac_code(0xF0), 8);
                        run -= 16;
                    }
                    let s = category(v);
                    bits.put(ac_code((run << 4) | s as u8), 8);
                    bits.put(amplitude_bits(v, s), s);
                    run = 0;
                }
                if run > 0 {
                    bits.put(ac_code(0x00), 8);
                }
            }
        }
    }
    if bits.n > 0 {
        let pad = 8 - bits.n;
        bits.put((1 << pad) - 1, pad);
    }
    f.extend_from_slice(&bits.out);
    f.extend_from_slice(&[0xFF, 0xD9]);
    f
}

// ---------------------------------------------------------------------------------------
// ETHL
// ---------------------------------------------------------------------------------------

const ETHL_SYN: Cam = Cam {
    fx: 481.20,
    fy: -480.00,
    cx: 319.50,
    cy: 239.50,
};

/// Camera-to-world of the synthetic ETHL path: forward, up (y) and a roll, so a mirrored
/// (flipped-image) solution is clearly wrong.
fn ethl_path(i: usize) -> Pose {
    let s = i as f64;
    pose(
        [0.01 * s, 0.012 * s, -1.0 + 0.01 * s],
        [0.004 * s, 0.006 * s, 0.008 * s],
    )
}

/// The flat archive layout of a synthetic ETHL sequence, `ROOT/ethl1_global`, listed by
/// `associations.txt` with frame-index timestamps (as ICL-NUIM), with ground truth.
fn write_ethl_syn(root: &Path, frames: usize) -> PathBuf {
    let dir = root.join("ethl1_global");
    mkdir(&dir.join("rgb"));
    mkdir(&dir.join("depth"));
    let scene = room([2.0, 1.5, 3.0], 2.5);
    let mut assoc = String::new();
    let mut gt = String::from("# timestamp tx ty tz qx qy qz qw\n");
    for i in 0..frames {
        let p = ethl_path(i);
        let (g, d) = scene.render(ETHL_SYN, &p, 640, 480, 1);
        write_rgb(&dir.join(format!("rgb/{i}.png")), &rgb_image(640, 480, &g)).unwrap();
        let depth = DepthImage {
            width: 640,
            height: 480,
            data: d.iter().map(|&z| (z * 5000.0).round() as u16).collect(),
        };
        write_depth(&dir.join(format!("depth/{i}.png")), &depth).unwrap();
        assoc += &format!("{i} rgb/{i}.png {i} depth/{i}.png\n");
        gt += &host_sim::data::trajectory::tum_line(&Stamped {
            t: i as f64,
            pose: p,
        });
        gt.push('\n');
    }
    std::fs::write(dir.join("associations.txt"), assoc).unwrap();
    std::fs::write(dir.join("groundtruth.txt"), gt).unwrap();
    dir
}

fn track_all(seq: &LoadedSequence, cfg: Config) -> Vec<FrameRecord> {
    let p = Pipeline::with_config(Variant::Plain, &[], cfg).unwrap();
    p.vo(&p.input(seq).unwrap(), true).unwrap().records
}

#[test]
fn ethl_synthetic_keeps_the_negative_fy_and_tracks() {
    let root = temp("ethl-syn");
    write_ethl_syn(&root, 10);
    let spec = DatasetSpec::parse(&format!("ethl:{}/ethl1/global", root.display())).unwrap();
    let seq = load_dataset(&spec, &LoadOptions::new((256, 192))).unwrap();
    assert_eq!(seq.kind, DatasetKind::Ethl);
    assert_eq!(seq.depth_kind, DepthKind::Metric);
    assert_eq!(seq.frames.len(), 10);
    assert!(seq.root.ends_with("ethl1_global"));
    // 640 x 480 -> 256 x 192 is a 0.4 scale; fy keeps its sign.
    let c = seq.camera;
    assert!((c.fx - 481.2 * 0.4).abs() < 1e-4 && (c.fy + 480.0 * 0.4).abs() < 1e-4);
    assert!((c.cx - 127.5).abs() < 1e-4 && (c.cy - 95.5).abs() < 1e-4);
    assert_eq!(seq.frames[3].t, 3.0);
    let (et, er) = pose_error(&seq.frames[3].gt.unwrap(), &ethl_path(3));
    assert!(
        et < 1e-8 && er < 1e-6,
        "ground truth off by {et} m {er} deg"
    );
    let records = track_all(&seq, seq.preset());
    let mut worst = (0.0f64, 0.0f64);
    for (i, r) in records.iter().enumerate() {
        assert_eq!(r.status, Status::Tracked, "frame {i}");
        let (et, er) = pose_error(&r.pose, &ethl_path(i));
        worst = (worst.0.max(et), worst.1.max(er));
    }
    // The same images with the sign of fy dropped (what silently flipping would assume):
    // the solution is the mirror image of the motion.
    let flipped = LoadOptions {
        camera: Some(Camera {
            size: Some((640, 480)),
            ..Camera::pinhole(481.2, 480.0, 319.5, 239.5)
        }),
        ..LoadOptions::new((256, 192))
    };
    let wrong = load_dataset(&spec, &flipped).unwrap();
    let wrong_err = track_all(&wrong, wrong.preset())
        .iter()
        .enumerate()
        .map(|(i, r)| pose_error(&r.pose, &ethl_path(i)).0)
        .fold(0.0, f64::max);
    println!(
        "ETHL synthetic, negative fy: worst error {:.4} m {:.3} deg; with fy > 0: {wrong_err:.4} m",
        worst.0, worst.1
    );
    assert!(worst.0 < 0.005 && worst.1 < 0.2, "{worst:?}");
    assert!(wrong_err > 5.0 * worst.0 && wrong_err > 0.02, "{wrong_err}");
    std::fs::remove_dir_all(&root).unwrap();
}

fn tum_fixture() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/tum-fr1-rpy-head")
}

/// The real ETHL sequences are TUM recordings: the real TUM fixture, laid out as
/// `ROOT/real/global`, loads with the ETHL real camera and the TUM association.
#[test]
fn ethl_real_layout_on_the_tum_fixture() {
    let root = temp("ethl-real");
    copy_dir(&tum_fixture(), &root.join("real/global"));
    let spec = DatasetSpec::parse(&format!("ethl:{}/real/global", root.display())).unwrap();
    let ethl = load_dataset(&spec, &LoadOptions::new((256, 192))).unwrap();
    let tum_opts = LoadOptions {
        camera: Some(Camera::parse_option("ethl-real").unwrap()),
        ..LoadOptions::new((256, 192))
    };
    let tum = load_dataset(&DatasetSpec::Tum(tum_fixture()), &tum_opts).unwrap();
    assert_eq!(ethl.frames.len(), 8);
    assert_eq!(ethl.camera, tum.camera);
    assert!((ethl.camera.fx - 538.7 * 0.4).abs() < 1e-4);
    for (a, b) in ethl.frames.iter().zip(&tum.frames) {
        assert_eq!(a, b);
    }
    assert!(ethl.frames.iter().all(|f| f.gt.is_some()));
    // The bare path is TUM, and gives the same frames as tum:.
    let bare = DatasetSpec::parse(&tum_fixture().display().to_string()).unwrap();
    assert_eq!(bare, DatasetSpec::Tum(tum_fixture()));
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn ethl_bad_input_is_a_clear_error() {
    let root = temp("ethl-bad");
    let dir = write_ethl_syn(&root, 2);
    let load = |text: String| {
        let spec = DatasetSpec::parse(&text).unwrap();
        load_dataset(&spec, &LoadOptions::new((256, 192)))
    };
    // A condition with no folder lists the ones that exist.
    let e = err_of(load(format!("ethl:{}/ethl1/local", root.display())));
    assert!(
        e.contains("condition local") && e.contains("global (") && e.contains("ethl1_global"),
        "{e}"
    );
    let e = err_of(load(format!("ethl:{}/ethl1/noon", root.display())));
    assert!(
        e.contains("unknown condition") && e.contains("flashlight"),
        "{e}"
    );
    // A name that tells neither camera.
    let other = root.join("office_global");
    copy_dir(&dir, &other);
    let e = err_of(load(format!("ethl:{}", other.display())));
    assert!(e.contains("--camera ethl-syn"), "{e}");
    // A malformed and a dangling association line.
    let assoc = dir.join("associations.txt");
    std::fs::write(&assoc, "0 rgb/0.png 0 depth/0.png\n1 rgb/1.png 1\n").unwrap();
    let e = err_of(load(format!("ethl:{}", dir.display())));
    assert!(
        e.contains("associations.txt:2") && e.contains("3 fields"),
        "{e}"
    );
    std::fs::write(
        &assoc,
        "0 rgb/0.png 0 depth/0.png\n1 rgb/7.png 1 depth/1.png\n",
    )
    .unwrap();
    let e = err_of(load(format!("ethl:{}", dir.display())));
    assert!(
        e.contains("associations.txt:2") && e.contains("rgb/7.png"),
        "{e}"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

// ---------------------------------------------------------------------------------------
// Virtual KITTI
// ---------------------------------------------------------------------------------------

/// A world-to-camera matrix line of the 1.3.1 extrinsics file (`frame` then 16 numbers).
fn vkitti_extrinsic_line(lead: &str, c2w: &Pose) -> String {
    let m = rows_3x4(&c2w.inverse());
    let mut s = lead.to_string();
    for v in m {
        s += &format!(" {}", (v * 1e7).round() / 1e7);
    }
    s + " 0 0 0 1"
}

fn vkitti_path(i: u32) -> Pose {
    pose(
        [0.3 * i as f64, -0.1, 1.5 * i as f64 + 100.0],
        [0.0, 0.02 * i as f64, 0.01],
    )
}

const VKITTI_HEADER_V1: &str =
    "frame r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1";

/// Depth values that cover the conversion: 0, centimetres, 199.99 m, the 200 m cut, far plane.
fn vkitti_depth(w: usize, h: usize, frame: u32) -> DepthImage {
    let mut d = DepthImage::new(w, h);
    for (k, v) in d.data.iter_mut().enumerate() {
        *v = match k % 5 {
            0 => 0,
            1 => 1234 + frame as u16,
            2 => 19_999,
            3 => 20_000,
            _ => 65_535,
        };
    }
    d
}

/// Virtual KITTI 1.3.1 layout, sequence 0001, conditions with frames `ids`.
fn write_vkitti_v1(root: &Path, cond: &str, ids: &[u32]) {
    let (w, h) = (1242, 375);
    let rgb_dir = root.join("vkitti_1.3.1_rgb/0001").join(cond);
    let depth_dir = root.join("vkitti_1.3.1_depthgt/0001").join(cond);
    mkdir(&rgb_dir);
    mkdir(&depth_dir);
    let mut ext = format!("{VKITTI_HEADER_V1}\n");
    for &i in ids {
        let mut img = RgbImage::new(w, h);
        for (k, v) in img.data.iter_mut().enumerate() {
            *v = ((k / 3 % w) as u32 / 5 + 40 * (k % 3) as u32 + i) as u8;
        }
        write_rgb(&rgb_dir.join(format!("{i:05}.png")), &img).unwrap();
        write_depth(
            &depth_dir.join(format!("{i:05}.png")),
            &vkitti_depth(w, h, i),
        )
        .unwrap();
        ext += &vkitti_extrinsic_line(&i.to_string(), &vkitti_path(i));
        ext.push('\n');
    }
    let ext_dir = mkdir(&root.join("vkitti_1.3.1_extrinsicsgt")).to_path_buf();
    std::fs::write(ext_dir.join(format!("0001_{cond}.txt")), ext).unwrap();
}

fn vk(root: &Path, seq: &str, cond: &str) -> DatasetSpec {
    DatasetSpec::parse(&format!("vkitti:{}/{seq}/{cond}", root.display())).unwrap()
}

#[test]
fn vkitti_1_3_1_reads_depth_poses_and_intrinsics() {
    let root = temp("vk1");
    write_vkitti_v1(&root, "clone", &[0, 1, 2]);
    let spec = vk(&root, "0001", "clone");
    // At the stored size nothing is resampled: the conversions are exact.
    let full = load_dataset(&spec, &LoadOptions::new((1242, 375))).unwrap();
    assert_eq!(
        (full.kind, full.width, full.height),
        (DatasetKind::Vkitti, 1242, 375)
    );
    assert_eq!(full.preset(), Config::vkitti());
    let c = full.camera;
    assert_eq!((c.fx, c.fy, c.cx, c.cy), (725.0, 725.0, 620.5, 187.0));
    for (i, f) in full.frames.iter().enumerate() {
        assert!((f.t - i as f64 * 0.1).abs() < 1e-12);
        let (et, er) = pose_error(&f.gt.unwrap(), &vkitti_path(i as u32));
        assert!(et < 1e-5 && er < 1e-4, "frame {i}: {et} m {er} deg");
        assert_eq!(f.depth[0], 0.0);
        assert!((f.depth[1] - (1234 + i) as f32 / 100.0).abs() < 1e-5);
        assert!((f.depth[2] - 199.99).abs() < 1e-4);
        assert_eq!((f.depth[3], f.depth[4]), (0.0, 0.0));
    }
    // The paper's working size: cover-resize by 0.512 and centre crop.
    let small = load_dataset(&spec, &LoadOptions::new((256, 192))).unwrap();
    let s = 192.0 / 375.0;
    let crop = (1242.0 * s - 256.0) / 2.0;
    let c = small.camera;
    assert!((f64::from(c.fx) - 725.0 * s).abs() < 1e-3);
    assert!((f64::from(c.cx) - ((620.5 + 0.5) * s - 0.5 - crop)).abs() < 1e-3);
    assert!((f64::from(c.cy) - ((187.0 + 0.5) * s - 0.5)).abs() < 1e-3);
    assert!(small.frames[0]
        .depth
        .iter()
        .all(|&d| d == 0.0 || (12.0..200.0).contains(&d)));
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn vkitti_bad_input_and_condition_pairing() {
    let root = temp("vk1-bad");
    write_vkitti_v1(&root, "clone", &[0, 1, 2, 3]);
    write_vkitti_v1(&root, "sunset", &[0, 1, 2, 3]);
    write_vkitti_v1(&root, "fog", &[0, 1, 2]);
    let opts = LoadOptions::new((256, 192));
    // A missing condition lists the ones there are.
    let e = err_of(load_dataset(&vk(&root, "0001", "morning"), &opts));
    assert!(
        e.contains("morning") && e.contains("clone, fog, sunset"),
        "{e}"
    );
    let e = err_of(load_dataset(&vk(&root, "0002", "clone"), &opts));
    assert!(e.contains("0002") && e.contains("0001"), "{e}");
    // Pairing: a frame missing from one condition is skipped and reported; a condition that
    // ends early is a count mismatch.
    std::fs::remove_file(root.join("vkitti_1.3.1_rgb/0001/sunset/00002.png")).unwrap();
    let ext = root.join("vkitti_1.3.1_extrinsicsgt/0001_sunset.txt");
    let text = std::fs::read_to_string(&ext).unwrap();
    let kept: Vec<&str> = text.lines().filter(|l| !l.starts_with("2 ")).collect();
    std::fs::write(&ext, kept.join("\n") + "\n").unwrap();
    let frames = |cond: &str| ConditionFrames::of(&vk(&root, "0001", cond), None).unwrap();
    let p = pair_conditions(&[frames("clone"), frames("sunset")]).unwrap();
    assert_eq!(p.ids, vec![0, 1, 3]);
    assert_eq!(p.skipped.len(), 1);
    assert!(p.skipped[0].0.ends_with("sunset") && p.skipped[0].1 == vec![2]);
    let e = err_of(pair_conditions(&[frames("clone"), frames("fog")]));
    assert!(
        e.contains("mismatched frame counts") && e.contains("fog"),
        "{e}"
    );
    // Within one condition: a depth image missing, an image without a pose, a broken header
    // and a broken line.
    std::fs::remove_file(root.join("vkitti_1.3.1_depthgt/0001/clone/00001.png")).unwrap();
    let e = err_of(load_dataset(&vk(&root, "0001", "clone"), &opts));
    assert!(
        e.contains("depthgt/0001/clone/00001.png") && e.contains("missing"),
        "{e}"
    );
    let fog_ext = root.join("vkitti_1.3.1_extrinsicsgt/0001_fog.txt");
    let text = std::fs::read_to_string(&fog_ext).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    std::fs::write(&fog_ext, lines[..3].join("\n") + "\n").unwrap();
    let e = err_of(load_dataset(&vk(&root, "0001", "fog"), &opts));
    assert!(
        e.contains("0001_fog.txt") && e.contains("no pose for frame 2"),
        "{e}"
    );
    std::fs::write(&fog_ext, lines[1..].join("\n") + "\n").unwrap();
    let e = err_of(load_dataset(&vk(&root, "0001", "fog"), &opts));
    assert!(e.contains("0001_fog.txt:1") && e.contains("header"), "{e}");
    let mut broken = lines.clone();
    broken[2] = "1 0.5 0 0";
    std::fs::write(&fog_ext, broken.join("\n") + "\n").unwrap();
    let e = err_of(load_dataset(&vk(&root, "0001", "fog"), &opts));
    assert!(
        e.contains("0001_fog.txt:3") && e.contains("expected 17 numbers"),
        "{e}"
    );
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn vkitti_2_reads_jpeg_colour_and_camera_0() {
    let root = temp("vk2");
    let (w, h) = (64, 48);
    let cond = root.join("Scene01/clone");
    let rgb_dir = mkdir(&cond.join("frames/rgb/Camera_0")).to_path_buf();
    let depth_dir = mkdir(&cond.join("frames/depth/Camera_0")).to_path_buf();
    let mut intr = String::from("frame cameraID K[0,0] K[1,1] K[0,2] K[1,2]\n");
    let mut extr = String::from(
        "frame cameraID r1,1 r1,2 r1,3 t1 r2,1 r2,2 r2,3 t2 r3,1 r3,2 r3,3 t3 0 0 0 1\n",
    );
    let mut sources = Vec::new();
    for i in 0..2u32 {
        let mut img = RgbImage::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let k = (y * w + x) * 3;
                let t = (x as f64 / 9.0).sin() * (y as f64 / 7.0 + i as f64).cos();
                img.data[k] = (128.0 + 90.0 * t) as u8;
                img.data[k + 1] = (60 + x + y) as u8;
                img.data[k + 2] = (200 - 2 * y) as u8;
            }
        }
        std::fs::write(rgb_dir.join(format!("rgb_{i:05}.jpg")), encode_jpeg(&img)).unwrap();
        write_depth(
            &depth_dir.join(format!("depth_{i:05}.png")),
            &vkitti_depth(w, h, i),
        )
        .unwrap();
        sources.push(img);
        for cam in 0..2 {
            intr += &format!("{i} {cam} 725.0087 725.0087 620.5 187\n");
            // Camera 1 sits 0.532725 m to the right: its pose must not be used.
            let p = vkitti_path(i) * Translation3::new(0.532725 * cam as f64, 0.0, 0.0);
            extr += &vkitti_extrinsic_line(&format!("{i} {cam}"), &p);
            extr.push('\n');
        }
    }
    std::fs::write(cond.join("intrinsic.txt"), &intr).unwrap();
    std::fs::write(cond.join("extrinsic.txt"), &extr).unwrap();
    let spec = vk(&root, "Scene01", "clone");
    let seq = load_dataset(&spec, &LoadOptions::new((w, h))).unwrap();
    let c = seq.camera;
    assert_eq!((c.fx, c.cx, c.cy), (725.0087, 620.5, 187.0));
    assert_eq!(seq.frames.len(), 2);
    for (i, f) in seq.frames.iter().enumerate() {
        let worst = f
            .rgb
            .data
            .iter()
            .zip(&sources[i].data)
            .map(|(&a, &b)| a.abs_diff(b))
            .max()
            .unwrap();
        assert!(worst <= 4, "frame {i}: JPEG pixels off by {worst}");
        let (et, _) = pose_error(&f.gt.unwrap(), &vkitti_path(i as u32));
        assert!(et < 1e-5, "frame {i}: pose of the wrong camera ({et} m)");
        assert!((f.depth[1] - (1234 + i) as f32 / 100.0).abs() < 1e-5);
        assert_eq!(f.depth[4], 0.0);
    }
    // Bad input: a broken JPEG, intrinsics that change, a missing condition.
    std::fs::write(rgb_dir.join("rgb_00001.jpg"), b"\xFF\xD8\xFF\xE0 broken").unwrap();
    let e = err_of(load_dataset(&spec, &LoadOptions::new((w, h))));
    assert!(e.contains("rgb_00001.jpg") && e.contains("JPEG"), "{e}");
    std::fs::write(
        cond.join("intrinsic.txt"),
        intr.replacen("1 0 725.0087", "1 0 700", 1),
    )
    .unwrap();
    let e = err_of(load_dataset(&spec, &LoadOptions::new((w, h))));
    assert!(e.contains("intrinsic.txt:4") && e.contains("change"), "{e}");
    let e = err_of(load_dataset(
        &vk(&root, "Scene01", "fog"),
        &LoadOptions::new((w, h)),
    ));
    assert!(e.contains("fog") && e.contains("clone"), "{e}");
    std::fs::remove_dir_all(&root).unwrap();
}

// ---------------------------------------------------------------------------------------
// Stereo matching
// ---------------------------------------------------------------------------------------

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Renders a rectified pair: the right camera is `baseline` to the right of the left one.
fn stereo_pair(
    scene: &Scene,
    cam: Cam,
    c2w: &Pose,
    baseline: f64,
    (w, h): (usize, usize),
    ss: usize,
) -> (GrayImage, GrayImage, Vec<f64>) {
    let (gl, dl) = scene.render(cam, c2w, w, h, ss);
    let right = c2w * Translation3::new(baseline, 0.0, 0.0);
    let (gr, _) = scene.render(cam, &right, w, h, ss);
    (gray_image(w, h, &gl), gray_image(w, h, &gr), dl)
}

#[test]
fn stereo_matcher_recovers_constant_and_piecewise_disparity() {
    let (w, h) = (200, 90);
    let cam = Cam {
        fx: 250.0,
        fy: 250.0,
        cx: 99.5,
        cy: 44.5,
    };
    let (b, z_far, z_near) = (0.3, 6.3, 2.9);
    // A wall at 6.3 m (d = 11.905 px) and a box face at 2.9 m (d = 25.862 px) over part of it.
    let wall = Quad {
        axis: 2,
        at: z_far,
        lo: [-50.0, -50.0],
        hi: [50.0, 50.0],
    };
    let face = Quad {
        axis: 2,
        at: z_near,
        lo: [-0.2, -0.3],
        hi: [0.9, 0.3],
    };
    let scene = |quads: Vec<Quad>| Scene {
        quads,
        scale: 3.0,
        background: 0.5,
    };
    let params = StereoParams::default();
    let r = params.block_size / 2;
    let x_min = r + params.num_disparities - 1;
    for (name, quads) in [("constant", vec![wall]), ("piecewise", vec![wall, face])] {
        let sc = scene(quads);
        let (left, right, depth) = stereo_pair(&sc, cam, &Pose::identity(), b, (w, h), 3);
        let d = disparity(&left, &right, &params).unwrap();
        let mut errors = [Vec::new(), Vec::new()];
        let (mut valid, mut interior) = (0, 0);
        for y in r..h - r {
            for x in x_min..w - r {
                // Away from depth edges by a block (a window straddling them is ambiguous).
                let z = depth[y * w + x];
                let edge = (-(r as isize) - 1..=r as isize + 1).any(|k| {
                    let (yy, xx) = ((y as isize + k).clamp(0, h as isize - 1) as usize, x);
                    let (yh, xh) = (y, (x as isize + k).clamp(0, w as isize - 1) as usize);
                    depth[yy * w + xx] != z || depth[yh * w + xh] != z
                });
                // The right image must see the same surface for the match to exist.
                let occluded = {
                    let dx = (cam.fx * b / z).ceil() as usize + r + 1;
                    (x.saturating_sub(dx)..=x).any(|xx| depth[y * w + xx] != z)
                };
                if edge || occluded {
                    continue;
                }
                interior += 1;
                let v = f64::from(d[y * w + x]);
                if v > 0.0 {
                    valid += 1;
                    let truth = cam.fx * b / z;
                    errors[(z == z_near) as usize].push((v - truth).abs());
                }
            }
        }
        let ratio = valid as f64 / interior as f64;
        let near = if errors[1].is_empty() {
            0.0
        } else {
            median(errors[1].clone())
        };
        let m = [median(errors[0].clone()), near];
        println!(
            "stereo {name}: {valid}/{interior} valid; median |error| {:.3} px over {} far pixels, \
             {:.3} px over {} near pixels",
            m[0],
            errors[0].len(),
            m[1],
            errors[1].len()
        );
        assert!(ratio > 0.9, "{name}: only {ratio} valid");
        assert!(m[0] < 0.25 && m[1] < 0.25, "{name}: median errors {m:?}");
        if name == "piecewise" {
            assert!(errors[1].len() > 200, "{} near samples", errors[1].len());
        }
        // Nearly all disparities within a pixel: no gross mismatches.
        let gross = errors.iter().flatten().filter(|&&e| e > 1.0).count();
        assert!(
            gross * 100 < valid,
            "{name}: {gross} of {valid} off by > 1 px"
        );
    }
}

// ---------------------------------------------------------------------------------------
// KITTI
// ---------------------------------------------------------------------------------------

const KITTI_CAM: Cam = Cam {
    fx: 300.0,
    fy: 300.0,
    cx: 191.5,
    cy: 71.5,
};
const KITTI_BASELINE: f64 = 0.54;
const KITTI_SIZE: (usize, usize) = (384, 144);

/// A straight street: ground 1.6 m below the camera, walls 6 m to each side, a far wall.
fn street() -> Scene {
    Scene {
        quads: vec![
            Quad {
                axis: 1,
                at: 1.6,
                lo: [-6.0, -20.0],
                hi: [6.0, 200.0],
            },
            Quad {
                axis: 0,
                at: -6.0,
                lo: [-8.0, -20.0],
                hi: [1.6, 200.0],
            },
            Quad {
                axis: 0,
                at: 6.0,
                lo: [-8.0, -20.0],
                hi: [1.6, 200.0],
            },
            Quad {
                axis: 2,
                at: 70.0,
                lo: [-6.0, -8.0],
                hi: [6.0, 1.6],
            },
        ],
        scale: 1.2,
        background: 0.85,
    }
}

/// Camera 0 to world: driving forward 0.5 m a frame, weaving gently.
fn street_path(i: usize) -> Pose {
    let s = i as f64;
    pose(
        [0.6 * (s / 12.0).sin(), 0.05 * (s / 9.0).sin(), 0.5 * s],
        [
            0.004 * (s / 7.0).sin(),
            0.05 * (s / 12.0).cos() - 0.05,
            0.003 * (s / 5.0).sin(),
        ],
    )
}

/// A `calib.txt` in the published format: `P0: ` then 12 numbers in `%e` with 12 decimals.
fn kitti_calib(fx: f64, cx: f64, cy: f64, baseline: f64) -> String {
    let p = |tx: f64, ty: f64, tz: f64| [fx, 0.0, cx, tx, 0.0, fx, cy, ty, 0.0, 0.0, 1.0, tz];
    let line = |key: &str, v: &[f64]| {
        let nums: Vec<String> = v.iter().map(|&x| c_exp(x, 12)).collect();
        format!("{key}: {}\n", nums.join(" "))
    };
    let tr = [
        4.276802385584e-04,
        -9.999672484946e-01,
        -8.084491683471e-03,
        -1.198459927713e-02,
        -7.210626507497e-03,
        8.081198471645e-03,
        -9.999413164504e-01,
        -5.403984729748e-02,
        9.999738645903e-01,
        4.859485810390e-04,
        -7.206933692422e-03,
        -2.921968648686e-01,
    ];
    line("P0", &p(0.0, 0.0, 0.0))
        + &line("P1", &p(-fx * baseline, 0.0, 0.0))
        + &line("P2", &p(45.38225, -0.1130887, 3.779761e-3))
        + &line("P3", &p(-337.2877, 2.369057, 4.915215e-3))
        + &line("Tr", &tr)
}

/// KITTI odometry layout `ROOT/sequences/07` and `ROOT/poses/07.txt`, rendered.
fn write_kitti(root: &Path, frames: usize) -> PathBuf {
    let seq = root.join("sequences/07");
    let (w, h) = KITTI_SIZE;
    let scene = street();
    mkdir(&seq.join("image_0"));
    mkdir(&seq.join("image_1"));
    mkdir(&root.join("poses"));
    std::fs::write(
        seq.join("calib.txt"),
        kitti_calib(KITTI_CAM.fx, KITTI_CAM.cx, KITTI_CAM.cy, KITTI_BASELINE),
    )
    .unwrap();
    let (mut times, mut poses) = (String::new(), String::new());
    let rendered: Vec<(GrayImage, GrayImage)> = {
        use rayon::prelude::*;
        (0..frames)
            .into_par_iter()
            .map(|i| {
                let (l, r, _) = stereo_pair(
                    &scene,
                    KITTI_CAM,
                    &street_path(i),
                    KITTI_BASELINE,
                    (w, h),
                    2,
                );
                (l, r)
            })
            .collect()
    };
    for (i, (l, r)) in rendered.iter().enumerate() {
        write_gray(&seq.join(format!("image_0/{i:06}.png")), l).unwrap();
        write_gray(&seq.join(format!("image_1/{i:06}.png")), r).unwrap();
        times += &format!("{}\n", c_exp(i as f64 * 0.103_6, 6));
        let nums: Vec<String> = rows_3x4(&street_path(i))
            .iter()
            .map(|&v| c_exp(v, 6))
            .collect();
        poses += &(nums.join(" ") + "\n");
    }
    std::fs::write(seq.join("times.txt"), times).unwrap();
    std::fs::write(root.join("poses/07.txt"), poses).unwrap();
    seq
}

#[test]
fn kitti_format_helpers_match_the_published_files() {
    assert_eq!(c_exp(718.856, 12), "7.188560000000e+02");
    assert_eq!(c_exp(-0.01198459927713, 12), "-1.198459927713e-02");
    assert_eq!(c_exp(0.0, 6), "0.000000e+00");
    let calib = kitti_calib(718.856, 607.1928, 185.2157, 386.1448 / 718.856);
    let first = calib.lines().next().unwrap();
    assert_eq!(
        first,
        "P0: 7.188560000000e+02 0.000000000000e+00 6.071928000000e+02 0.000000000000e+00 \
         0.000000000000e+00 7.188560000000e+02 1.852157000000e+02 0.000000000000e+00 \
         0.000000000000e+00 0.000000000000e+00 1.000000000000e+00 0.000000000000e+00"
    );
    assert!(calib
        .lines()
        .nth(1)
        .unwrap()
        .contains(" -3.861448000000e+02 "));
}

#[test]
fn kitti_reads_calibration_times_poses_and_disparity() {
    let root = temp("kitti");
    write_kitti(&root, 3);
    let spec = DatasetSpec::parse(&format!("kitti:{}/07", root.display())).unwrap();
    let (w, h) = KITTI_SIZE;
    let full = load_dataset(&spec, &LoadOptions::new((w, h))).unwrap();
    assert_eq!(full.kind, DatasetKind::Kitti);
    let DepthKind::Disparity { fx_baseline } = full.depth_kind else {
        panic!("KITTI depth is disparity: {:?}", full.depth_kind)
    };
    assert!((f64::from(fx_baseline) - 300.0 * 0.54).abs() < 1e-3);
    assert_eq!(full.preset(), Config::kitti(fx_baseline));
    assert_eq!(full.frames.len(), 3);
    assert!((full.frames[2].t - 0.2072).abs() < 1e-9);
    for (i, f) in full.frames.iter().enumerate() {
        let (et, er) = pose_error(&f.gt.unwrap(), &street_path(i));
        assert!(et < 1e-4 && er < 1e-3, "frame {i}: {et} m {er} deg");
    }
    // The disparity agrees with the rendered depth at full size...
    let (_, _, depth) = stereo_pair(
        &street(),
        KITTI_CAM,
        &street_path(0),
        KITTI_BASELINE,
        (w, h),
        1,
    );
    let errs: Vec<f64> = full.frames[0]
        .depth
        .iter()
        .zip(&depth)
        .filter(|(&d, &z)| d > 0.0 && z > 0.0)
        .map(|(&d, &z)| (f64::from(d) - 300.0 * 0.54 / z).abs())
        .collect();
    assert!(errs.len() > w * h / 3, "{} valid", errs.len());
    assert!(median(errs.clone()) < 0.25, "median {}", median(errs));
    // ... and scales with the working size (2/3), with fx * b in the same pixels.
    let small = load_dataset(&spec, &LoadOptions::new((256, 96))).unwrap();
    let DepthKind::Disparity { fx_baseline: fb } = small.depth_kind else {
        panic!()
    };
    assert!((f64::from(fb) - 200.0 * 0.54).abs() < 1e-3);
    assert!((small.camera.fx - 200.0).abs() < 1e-3);
    let (_, _, depth) = stereo_pair(
        &street(),
        Cam {
            fx: 200.0,
            fy: 200.0,
            cx: 127.5,
            cy: 47.5,
        },
        &street_path(0),
        KITTI_BASELINE,
        (256, 96),
        1,
    );
    let errs: Vec<f64> = small.frames[0]
        .depth
        .iter()
        .zip(&depth)
        .filter(|(&d, &z)| d > 0.0 && z > 0.0)
        .map(|(&d, &z)| (f64::from(d) - 200.0 * 0.54 / z).abs())
        .collect();
    assert!(
        median(errs.clone()) < 0.25,
        "working size median {}",
        median(errs)
    );
    // The affine conditions change the intensities, clamped.
    let dark_spec = DatasetSpec::parse(&format!("kitti:{}/07@dark", root.display())).unwrap();
    let dark = load_dataset(&dark_spec, &LoadOptions::new((w, h))).unwrap();
    for (a, b) in full.frames[0]
        .gray
        .data
        .iter()
        .zip(&dark.frames[0].gray.data)
    {
        let want = (0.8 * f64::from(*a) / 255.0 - 0.2).clamp(0.0, 1.0) * 255.0;
        assert!(
            (f64::from(*b) - want).abs() <= 1.0,
            "{a} -> {b}, want {want}"
        );
    }
    // --camera does not apply.
    let with_camera = LoadOptions {
        camera: Some(Camera::pinhole(1.0, 1.0, 0.0, 0.0)),
        ..LoadOptions::new((w, h))
    };
    assert!(err_of(load_dataset(&spec, &with_camera)).contains("calib.txt"));
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn kitti_bad_input_is_a_clear_error() {
    let root = temp("kitti-bad");
    let seq = write_kitti(&root, 2);
    let spec = DatasetSpec::parse(&format!("kitti:{}/07", root.display())).unwrap();
    let load = || err_of(load_dataset(&spec, &LoadOptions::new((256, 96))));
    let calib = seq.join("calib.txt");
    let good = std::fs::read_to_string(&calib).unwrap();
    let lines: Vec<&str> = good.lines().collect();
    // Unreadable calibration: missing, without P1, a short line, garbage.
    std::fs::remove_file(&calib).unwrap();
    let e = load();
    assert!(e.contains("calib.txt"), "{e}");
    std::fs::write(&calib, [lines[0], lines[2], lines[3]].join("\n")).unwrap();
    let e = load();
    assert!(e.contains("calib.txt") && e.contains("P1"), "{e}");
    std::fs::write(
        &calib,
        [lines[0], "P1: 7.0e+02 0 3.0e+02", lines[2]].join("\n"),
    )
    .unwrap();
    let e = load();
    assert!(e.contains("calib.txt:2") && e.contains("12 numbers"), "{e}");
    std::fs::write(&calib, "\u{0}\u{1}binary").unwrap();
    let e = load();
    assert!(e.contains("calib.txt:1"), "{e}");
    std::fs::write(
        &calib,
        [lines[0], &lines[1].replace(" -1.620", " 1.620"), lines[2]].join("\n"),
    )
    .unwrap();
    let e = load();
    assert!(e.contains("baseline"), "{e}");
    std::fs::write(&calib, &good).unwrap();
    // Counts that disagree: a missing right image, an extra frame, poses short by one.
    std::fs::remove_file(seq.join("image_1/000001.png")).unwrap();
    let e = load();
    assert!(
        e.contains("image_1/000001.png") && e.contains("times.txt"),
        "{e}"
    );
    std::fs::copy(
        seq.join("image_0/000001.png"),
        seq.join("image_1/000001.png"),
    )
    .unwrap();
    std::fs::copy(
        seq.join("image_0/000001.png"),
        seq.join("image_0/000002.png"),
    )
    .unwrap();
    let e = load();
    assert!(e.contains("times.txt") && e.contains("000002.png"), "{e}");
    std::fs::remove_file(seq.join("image_0/000002.png")).unwrap();
    let poses = root.join("poses/07.txt");
    let text = std::fs::read_to_string(&poses).unwrap();
    std::fs::write(&poses, text.lines().next().unwrap()).unwrap();
    let e = load();
    assert!(e.contains("poses/07.txt") && e.contains("1 poses"), "{e}");
    std::fs::write(&poses, "1 0 0 0 0 1 0 0 0 0 1\n").unwrap();
    let e = load();
    assert!(
        e.contains("poses/07.txt:1") && e.contains("12 numbers"),
        "{e}"
    );
    std::fs::write(&poses, text).unwrap();
    // A missing sequence lists the ones there are.
    let other = DatasetSpec::parse(&format!("kitti:{}/05", root.display())).unwrap();
    let e = err_of(load_dataset(&other, &LoadOptions::new((256, 96))));
    assert!(e.contains("sequences/05") && e.contains("07"), "{e}");
    std::fs::remove_dir_all(&root).unwrap();
}

/// Stereo VO on a rendered street through the KITTI reader: disparity by block matching,
/// the tracker's disparity variant (`Config::kitti`), and the paper's metrics.
#[test]
fn stereo_vo_on_a_synthetic_street_meets_the_target() {
    let root = temp("kitti-vo");
    let n = 32;
    write_kitti(&root, n);
    let dataset = format!("kitti:{}/07", root.display());
    let args = SequenceArgs {
        dataset: dataset.clone(),
        camera: None,
        size: Some((256, 96)),
        max_frames: None,
        quiet: true,
    };
    let track = TrackArgs {
        seq: args,
        variant: VariantArgs::default(),
        preset: None,
    };
    let seq = load(&track).unwrap().seq;
    let records = track_all(&seq, seq.preset());
    let est: Vec<Stamped> = records
        .iter()
        .filter(|r| r.status == Status::Tracked)
        .map(|r| Stamped {
            t: r.t,
            pose: r.pose,
        })
        .collect();
    let report = evaluate(
        &seq.groundtruth(),
        &est,
        &EvalOptions::with_segments(&[4.0, 8.0, 12.0]),
    )
    .unwrap();
    let (et, er) = pose_error(&records[n - 1].pose, &street_path(n - 1));
    let trans = report.trans_err_percent.unwrap();
    let rot = report.rot_err_deg_per_m.unwrap();
    println!(
        "stereo VO, {n} frames, {:.1} m: {:.1} % tracked, trans {trans:.3} %, rot {rot:.4} deg/m, \
         final {et:.3} m {er:.3} deg, {} keyframes",
        report.path_length_m,
        report.tracked_percent,
        records.iter().filter(|r| r.new_keyframe).count()
    );
    assert_eq!(report.tracked_percent, 100.0);
    // The target: under 2 % of distance (the paper's KITTI/VKITTI VO is of that order).
    assert!(trans < 2.0, "translational error {trans} %");
    assert!(rot < 0.1, "rotational error {rot} deg/m");
    // The command wires the same preset and the dataset's segment lengths.
    let out = temp("kitti-vo-out");
    run_vo(&VoArgs {
        track: TrackArgs {
            seq: SequenceArgs {
                max_frames: Some(8),
                ..track.seq
            },
            ..track
        },
        out: out.clone(),
        segments: SegmentArgs::default(),
        force: Default::default(),
    })
    .unwrap();
    let json = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    assert!(json.contains("\"tracked_percent\": 100.0"), "{json}");
    assert!(json.contains("800.0"), "KITTI segment lengths: {json}");
    std::fs::remove_dir_all(&root).unwrap();
}

#[test]
fn helpers_are_sound() {
    // The encoder's zigzag starts as the standard one and is a permutation.
    let z = zigzag();
    assert_eq!(&z[..10], &[0, 1, 8, 16, 9, 2, 3, 10, 17, 24]);
    let mut sorted = z;
    sorted.sort_unstable();
    assert!(sorted.iter().enumerate().all(|(i, &v)| i == v));
    assert_eq!(
        (category(0), category(-1), category(5), category(-1023)),
        (0, 1, 3, 10)
    );
    assert_eq!(amplitude_bits(-3, 2), 0);
    // rows_3x4 is row-major.
    let p = pose([1.0, 2.0, 3.0], [0.0, 0.0, std::f64::consts::FRAC_PI_2]);
    let m = rows_3x4(&p);
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    assert!((r * Vector3::x() - Vector3::y()).norm() < 1e-12);
    assert_eq!((m[3], m[7], m[11]), (1.0, 2.0, 3.0));
}
