//! The lighting model on analytic depth: a plane under a point light against the
//! Lambertian falloff computed by hand, a box on a wall casting the shadow that ray
//! casting gives, normals at depth edges and holes, determinism.

use super::shade::{irradiance, visible, Light, ShadowParams};
use super::*;
use crate::data::camera::Camera;
use crate::data::synth::Affine;

const W: usize = 96;
const H: usize = 72;

fn camera() -> Camera {
    Camera::pinhole(90.0, 90.0, (W as f64 - 1.0) / 2.0, (H as f64 - 1.0) / 2.0)
}

/// The normalised ray of pixel `(u, v)`.
fn ray(u: usize, v: usize) -> [f64; 3] {
    let c = camera();
    [(u as f64 - c.cx) / c.fx, (v as f64 - c.cy) / c.fy, 1.0]
}

fn dot3(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

fn unit(a: [f64; 3]) -> [f64; 3] {
    let n = dot3(a, a).sqrt();
    [a[0] / n, a[1] / n, a[2] / n]
}

/// The slanted plane `n . P = n . (0, 0, 2)`.
fn plane_normal() -> [f64; 3] {
    unit([0.35, -0.25, -1.0])
}

fn plane_depth(u: usize, v: usize) -> f64 {
    let n = plane_normal();
    2.0 * n[2] / dot3(n, ray(u, v))
}

/// Depth of the plane at every pixel, quantised like a 16-bit TUM depth PNG.
fn plane() -> Vec<f32> {
    (0..H)
        .flat_map(|v| (0..W).map(move |u| ((plane_depth(u, v) * 5000.0).round() / 5000.0) as f32))
        .collect()
}

fn gray(value: u8) -> RgbImage {
    RgbImage {
        width: W,
        height: H,
        data: vec![value; W * H * 3],
    }
}

fn params() -> Params {
    Params::for_width(W)
}

fn light() -> Light {
    Light {
        pos: [0.6, -0.4, 0.8],
        power: 1.3,
        d0: 0.2,
        spot: None,
    }
}

/// The Lambertian irradiance of [`light`] at pixel `(u, v)` of the plane, by hand.
fn by_hand(u: usize, v: usize) -> f64 {
    let r = ray(u, v);
    let z = plane_depth(u, v);
    let p = [r[0] * z, r[1] * z, z];
    let l = light().pos.map(f64::from);
    let d = [l[0] - p[0], l[1] - p[1], l[2] - p[2]];
    let r2 = dot3(d, d);
    let cos = dot3(plane_normal(), unit(d)).max(0.0);
    1.3 * cos / (r2 + 0.04)
}

#[test]
fn plane_under_a_point_light_has_the_lambertian_falloff() {
    let rays = Rays::new(&camera(), W, H);
    let geo = Geometry::new(&rays, &plane(), &params().geometry).unwrap();
    // Normals: within 0.5 degree of the plane's everywhere.
    let want = plane_normal();
    for (i, n) in geo.normals.iter().enumerate() {
        let c = dot3(want, n.map(f64::from));
        assert!(c > (0.5f64).to_radians().cos(), "pixel {i}: normal {n:?}");
    }
    let (e, shadowed) = irradiance(&geo, &rays, &[light()], &ShadowParams::default(), 0.04);
    assert!(shadowed.iter().all(|&s| s == 0.0), "a plane shadows itself");
    let (mut lo, mut hi) = (f64::MAX, 0.0f64);
    for v in 0..H {
        for u in 0..W {
            let (got, want) = (f64::from(e[v * W + u]), by_hand(u, v));
            assert!(
                (got - want).abs() <= 0.005 * want + 1e-6,
                "({u}, {v}): {got} against {want} by hand"
            );
            lo = lo.min(want);
            hi = hi.max(want);
        }
    }
    // The falloff is strong over the image, so a wrong exponent or normal would show.
    assert!(hi > 2.0 * lo, "{lo} {hi}");

    // Through the whole model: a uniformly gray image has the albedo `rho` everywhere,
    // so `local` with the original light off is `255 (rho E)^(1 / 2.2)` by hand.
    let frame = Frame::new(&rays, gray(120), &plane(), &params()).unwrap();
    let rho = f64::from(AlbedoParams::default().mean_albedo);
    assert!(frame
        .linear
        .albedo
        .iter()
        .all(|&a| (f64::from(a) - rho).abs() < 1e-4));
    let lights = LightsAt {
        moving: vec![light()],
        room: 0.0,
        global: 1.0,
        flashlight: light(),
        flash_ambient: 0.0,
    };
    let rig = rig(1);
    let local = Condition::parse("local").unwrap();
    let img = &frame
        .relight(&rays, &rig, &lights, 0, &[local], &params())
        .images[0];
    for v in 0..H {
        for u in 0..W {
            let want = 255.0 * (rho * by_hand(u, v)).min(1.0).powf(1.0 / 2.2);
            let got = f64::from(img.data[(v * W + u) * 3]);
            assert!(
                (got - want).abs() <= 1.0,
                "({u}, {v}): {got} against {want}"
            );
        }
    }
}

/// A wall at 3 m with a block on it (the box `[-0.3, 0.3]^2 x [2.6, 3]`): the depth the
/// camera sees, by ray casting.
fn wall_with_block() -> Vec<f32> {
    let mut out = Vec::with_capacity(W * H);
    for v in 0..H {
        for u in 0..W {
            let r = ray(u, v);
            out.push(match slab(&[0.0; 3], &r, 1e9) {
                Some(t) => t as f32,
                None => 3.0,
            });
        }
    }
    out
}

const BOX: ([f64; 3], [f64; 3]) = ([-0.3, -0.3, 2.6], [0.3, 0.3, 3.0]);

/// The first `t` in `(1e-9, t_max)` at which `o + t d` enters [`BOX`] (slab test).
fn slab(o: &[f64; 3], d: &[f64; 3], t_max: f64) -> Option<f64> {
    let (mut t0, mut t1) = (1e-9f64, t_max);
    for k in 0..3 {
        if d[k].abs() < 1e-12 {
            if o[k] < BOX.0[k] || o[k] > BOX.1[k] {
                return None;
            }
            continue;
        }
        let (a, b) = ((BOX.0[k] - o[k]) / d[k], (BOX.1[k] - o[k]) / d[k]);
        t0 = t0.max(a.min(b));
        t1 = t1.min(a.max(b));
    }
    (t0 < t1).then_some(t0)
}

#[test]
fn a_block_on_a_wall_casts_the_shadow_ray_casting_gives() {
    let rays = Rays::new(&camera(), W, H);
    let depth = wall_with_block();
    let geo = Geometry::new(&rays, &depth, &params().geometry).unwrap();
    let l = [1.5f32, 0.0, 1.0];
    let sp = ShadowParams::default();
    let is_wall = |i: usize| depth[i] >= 2.999;
    let truth_at = |u: usize, v: usize| {
        let r = ray(u, v);
        let p = [r[0] * 3.0, r[1] * 3.0, 3.0];
        let d = [
            f64::from(l[0]) - p[0],
            f64::from(l[1]) - p[1],
            f64::from(l[2]) - p[2],
        ];
        // Leave the wall by a hair so the slab test does not hit the block's back.
        let o = [p[0] + 1e-6 * d[0], p[1] + 1e-6 * d[1], p[2] + 1e-6 * d[2]];
        slab(&o, &d, 1.0).is_some()
    };
    let truth: Vec<bool> = (0..W * H).map(|i| truth_at(i % W, i / W)).collect();
    let (mut both, mut either, mut far_wrong) = (0usize, 0usize, Vec::new());
    for v in 0..H {
        for u in 0..W {
            let i = v * W + u;
            if !is_wall(i) {
                continue; // the block itself
            }
            // Normals of the wall are (0, 0, -1) right up to the block's edge.
            let n = geo.normals[i];
            assert!(n[2] < -0.999, "({u}, {v}): wall normal {n:?}");
            let model = !visible(&geo, &rays, geo.point(&rays, i), l, &sp, 0.04);
            both += usize::from(truth[i] && model);
            either += usize::from(truth[i] || model);
            // More than 2 pixels from the true shadow's edge, the model must agree.
            let near_edge = (v.saturating_sub(2)..(v + 3).min(H)).any(|vv| {
                (u.saturating_sub(2)..(u + 3).min(W))
                    .any(|uu| is_wall(vv * W + uu) && truth[vv * W + uu] != truth[i])
            });
            if !near_edge && truth[i] != model {
                far_wrong.push((u, v));
            }
        }
    }
    let iou = both as f64 / either.max(1) as f64;
    assert!(both > 150, "only {both} shadowed wall pixels");
    assert!(
        far_wrong.is_empty(),
        "wrong away from the shadow's edge: {far_wrong:?}"
    );
    // The bias (1 % of depth) shortens the shadow where rays graze the block's front.
    assert!(iou > 0.8, "shadow IoU {iou}");
}

#[test]
fn normals_survive_holes_and_missing_depth_is_an_error() {
    let rays = Rays::new(&camera(), W, H);
    let mut depth = plane();
    for v in 20..40 {
        for u in 30..55 {
            depth[v * W + u] = 0.0;
        }
    }
    depth[5] = f32::NAN;
    // A pole one pixel wide, 0.6 m in front of the plane: no neighbour across it is on
    // its surface, so its normals must not lean towards the plane behind.
    for v in 45..65 {
        depth[v * W + 70] -= 0.6;
    }
    let geo = Geometry::new(&rays, &depth, &params().geometry).unwrap();
    for v in 46..64 {
        let i = v * W + 70;
        let p = geo.point(&rays, i).map(f64::from);
        let c = -dot3(unit(p), geo.normals[i].map(f64::from));
        assert!(
            c > 0.9,
            "pole pixel ({}, {v}): normal {:?}",
            70,
            geo.normals[i]
        );
    }
    let want = plane_normal();
    let worst = geo
        .normals
        .iter()
        .enumerate()
        .filter(|(i, _)| (i % W).abs_diff(70) > 2)
        .map(|(_, n)| dot3(want, n.map(f64::from)))
        .fold(1.0f64, f64::min);
    assert!(worst > (3.0f64).to_radians().cos(), "worst cosine {worst}");
    assert!(!geo.measured[25 * W + 40] && geo.measured[0]);
    assert!(Geometry::new(&rays, &vec![0.0; W * H], &params().geometry).is_none());
}

fn rig(seed: u64) -> Rig {
    Rig::generate(
        seed,
        SceneBounds {
            camera_centre: [0.0; 3],
            scene_centre: [0.0, 0.0, 2.0],
            median_depth: 2.0,
            irradiance: 0.5,
        },
    )
}

#[test]
fn relighting_is_deterministic_and_seeds_differ() {
    let rays = Rays::new(&camera(), W, H);
    let mut rgb = gray(0);
    for (k, v) in rgb.data.iter_mut().enumerate() {
        *v = ((k * 37) % 251) as u8;
    }
    let frame = Frame::new(&rays, rgb.clone(), &wall_with_block(), &params()).unwrap();
    let conditions = Condition::parse_list(DEFAULT_CONDITIONS).unwrap();
    let run = |seed: u64, t: f64| {
        let r = rig(seed);
        frame
            .relight(
                &rays,
                &r,
                &r.at(t, &crate::Pose::identity()),
                7,
                &conditions,
                &params(),
            )
            .images
    };
    let a = run(3, 0.5);
    assert_eq!(a, run(3, 0.5), "same seed, other bytes");
    let b = run(4, 0.5);
    let later = run(3, 2.5);
    for ((c, x), (y, z)) in conditions.iter().zip(&a).zip(b.iter().zip(&later)) {
        let name = c.name();
        match name.as_str() {
            "static" => {
                assert_eq!(x, &rgb);
                assert_eq!(x, y);
            }
            "light" | "dark" => {
                let aff = if name == "light" {
                    Affine::Light
                } else {
                    Affine::Dark
                };
                let want: Vec<u8> = rgb.data.iter().map(|&v| aff.apply(v)).collect();
                assert_eq!(x.data, want);
                assert_eq!(x, y, "{name} depends on the seed");
            }
            _ => {
                assert_ne!(x, y, "{name}: seeds 3 and 4 give the same image");
                assert_ne!(x.data, rgb.data, "{name} left the image unchanged");
            }
        }
        if ["local", "global", "local_global"].contains(&name.as_str()) {
            assert_ne!(x, z, "{name} does not change over time");
        }
    }
}

#[test]
fn noise_depends_on_the_seed_and_frame_not_on_the_other_conditions() {
    let rays = Rays::new(&camera(), W, H);
    let frame = Frame::new(&rays, gray(90), &plane(), &params()).unwrap();
    let noise = Condition::parse("noise").unwrap();
    let all = Condition::parse_list("static,local,noise").unwrap();
    let r = rig(3);
    let lights = r.at(0.0, &crate::Pose::identity());
    let noisy = |r: &Rig, index: u64| {
        frame
            .relight(
                &rays,
                r,
                &lights,
                index,
                std::slice::from_ref(&noise),
                &params(),
            )
            .images
            .remove(0)
    };
    let alone = noisy(&r, 5);
    let among = frame.relight(&rays, &r, &lights, 5, &all, &params());
    assert_eq!(alone, among.images[2]);
    assert_ne!(alone, noisy(&r, 6), "frames 5 and 6 have the same noise");
    // Another seed with the same noise parameters: other samples.
    let mut r4 = r.clone();
    r4.seed = 4;
    assert_ne!(alone, noisy(&r4, 5));
}

#[test]
fn lights_stay_put_in_the_scene_as_the_camera_moves() {
    use nalgebra::{Point3, Vector3};
    let r = rig(9);
    let poses = [
        crate::Pose::identity(),
        crate::Pose::new(Vector3::new(0.4, -0.2, 1.0), Vector3::new(0.1, 0.7, -0.3)),
    ];
    let world: Vec<Vec<Point3<f64>>> = poses
        .iter()
        .map(|p| {
            r.at(1.5, p)
                .moving
                .iter()
                .map(|l| p * Point3::from(Vector3::from(l.pos.map(f64::from))))
                .collect()
        })
        .collect();
    for (a, b) in world[0].iter().zip(&world[1]) {
        assert!((a - b).norm() < 1e-5, "{a} {b}");
    }
    // ... and move over time.
    let later = r.at(3.0, &poses[0]).moving[0].pos;
    assert!(later != r.at(1.5, &poses[0]).moving[0].pos);
    // The flashlight rides with the camera.
    assert_eq!(
        r.at(1.5, &poses[1]).flashlight,
        r.at(1.5, &poses[0]).flashlight
    );
}
