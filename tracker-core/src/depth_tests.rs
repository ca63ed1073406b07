//! The depth residual ([`Config::depth_residual`]) on rendered frames of the test room.

use crate::lie::Se3;
use crate::pyramid::Gray;
use crate::test_util::{render_room, room_path, Rng};
use crate::vo::{Buffers, Config, Frame, Status, TrackResult, Tracker};
use crate::{KeyPoint, PinholeCamera};
use std::vec;
use std::vec::Vec;

const W: usize = 320;
const H: usize = 240;

fn camera() -> PinholeCamera {
    let f = 0.8125 * W as f32;
    PinholeCamera::new(f, f, (W as f32 - 1.0) / 2.0, (H as f32 - 1.0) / 2.0)
}

fn tracker(cfg: Config) -> Tracker<Vec<f32>, Vec<KeyPoint>> {
    let buf = Buffers {
        floats: vec![0.0; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    Tracker::new(cfg, camera(), W, H, buf).unwrap()
}

fn render(pose: &Se3) -> (Vec<f32>, Vec<f32>) {
    let (mut g, mut d) = (vec![0.0f32; W * H], vec![0.0f32; W * H]);
    render_room(&camera(), pose, W, H, &mut g, &mut d);
    (g, d)
}

/// The handheld preset (five levels, the affine model, the depth residual) with or
/// without the depth residual.
fn config(depth_residual: bool) -> Config {
    let mut c = Config::handheld();
    c.depth_residual = depth_residual;
    c
}

/// Tracks `frames` (gray, depth) from `start`; returns each frame's result.
fn results(cfg: Config, start: Se3, frames: &[(Vec<f32>, Vec<f32>)]) -> Vec<TrackResult> {
    let mut t = tracker(cfg);
    t.reset(start);
    frames
        .iter()
        .map(|(g, d)| {
            t.track(&Frame {
                gray: Gray::F32(g),
                depth: d,
            })
            .unwrap()
        })
        .collect()
}

/// [`results`]' poses and statuses.
fn run(cfg: Config, start: Se3, frames: &[(Vec<f32>, Vec<f32>)]) -> Vec<(Se3, Status)> {
    results(cfg, start, frames)
        .iter()
        .map(|r| (r.camera_to_world, r.status))
        .collect()
}

fn error(est: &Se3, truth: &Se3) -> (f32, f32) {
    let e = truth.inverse() * *est;
    (e.translation_norm(), e.rotation_angle().to_degrees())
}

/// With noisy live images (the photometric term weak) and exact depth, the depth
/// residual holds the pose: the mean error over a path is at most 0.35 times the
/// photometric alignment's (measured 0.22x in translation, 0.29x in rotation). A wrong
/// Jacobian fights the solver (checked: with the sign of its translation part flipped
/// 0.45x / 0.43x, of its rotation part 0.37x / 0.59x).
#[test]
fn depth_holds_the_pose_where_the_image_is_noisy() {
    let mut rng = Rng::new(7);
    let poses: Vec<Se3> = (0..12).map(|i| room_path(2 * i)).collect();
    let frames: Vec<_> = poses
        .iter()
        .enumerate()
        .map(|(i, p)| {
            let (mut g, d) = render(p);
            if i > 0 {
                for v in &mut g {
                    *v = (*v + 0.06 * rng.normal()).clamp(0.001, 0.999);
                }
            }
            (g, d)
        })
        .collect();
    let mean_error = |depth: bool| {
        let out = run(config(depth), poses[0], &frames);
        let mut sum = (0.0, 0.0);
        for ((pose, status), truth) in out.iter().zip(&poses).skip(1) {
            // The photometric run may lose frames (their poses the predictions).
            assert!(
                !depth || *status == Status::Tracked,
                "frame lost with depth"
            );
            let (et, er) = error(pose, truth);
            sum = (sum.0 + et, sum.1 + er);
        }
        let n = (poses.len() - 1) as f32;
        (sum.0 / n, sum.1 / n)
    };
    let (photo, with_depth) = (mean_error(false), mean_error(true));
    std::println!("mean error photometric {photo:?}, with the depth residual {with_depth:?}");
    assert!(
        with_depth.0 < 0.35 * photo.0 && with_depth.1 < 0.35 * photo.1,
        "photometric {photo:?} m / deg, with depth {with_depth:?}"
    );
}

/// Live depth that is no measurement (NaN, infinite, zero, negative) or out of the
/// preset's range (beyond 6 m, up to `f32::MAX`; nearer than 0.3 m) leaves every point
/// photometric: the poses are bit for bit those without the depth residual, never NaN.
#[test]
fn unusable_live_depth_leaves_the_photometric_alignment() {
    let poses: Vec<Se3> = (0..5).map(room_path).collect();
    let clean: Vec<_> = poses.iter().map(render).collect();
    let reference = run(config(false), poses[0], &clean);
    for bad in [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        0.0,
        -1.0,
        0.1,
        7.0,
        1e30,
        f32::MAX,
    ] {
        let frames: Vec<_> = clean
            .iter()
            .enumerate()
            .map(|(i, (g, d))| {
                // The first frame makes the keyframe and keeps its depth.
                let d = if i == 0 { d.clone() } else { vec![bad; W * H] };
                (g.clone(), d)
            })
            .collect();
        let out = run(config(true), poses[0], &frames);
        for (i, (a, b)) in out.iter().zip(&reference).enumerate() {
            assert!(a.0.is_finite(), "depth {bad}, frame {i}");
            assert_eq!(a, b, "depth {bad}, frame {i}");
        }
    }
}

/// A light the brightness model does not follow (a camera-mounted lamp: the image
/// brightened by `1 + STRENGTH (1 - r^2)` about its centre, `r` the distance from it over
/// the half-diagonal, then clipped) lowers the photometric inlier ratio of a frame at
/// the right pose below `min_inlier_ratio`. After a lost frame (a blackout: no dip rule)
/// its depth confirms it (every depth residual an inlier): tracked, as a depth-confirmed
/// frame, within 1 cm / 0.5 deg. Without the rule (or without the depth residual) it is
/// lost.
#[test]
fn depth_confirms_a_frame_under_a_lamp_the_affine_model_misses() {
    const STRENGTH: f32 = 1.5;
    let poses: Vec<Se3> = (0..3).map(|i| room_path(2 * i)).collect();
    let mut frames: Vec<_> = poses.iter().map(render).collect();
    frames[1].0.fill(0.0);
    let (cx, cy) = (W as f32 / 2.0, H as f32 / 2.0);
    let r2max = cx * cx + cy * cy;
    for (i, v) in frames[2].0.iter_mut().enumerate() {
        let (x, y) = ((i % W) as f32 - cx, (i / W) as f32 - cy);
        let lamp = 1.0 + STRENGTH * (1.0 - (x * x + y * y) / r2max);
        *v = (*v * lamp).min(0.999);
    }
    let last = |cfg: Config| results(cfg, poses[0], &frames).pop().unwrap();
    let r = last(config(true));
    let (et, er) = error(&r.camera_to_world, &poses[2]);
    std::println!(
        "lamp: {:?}, inlier ratio {:.3}, depth inlier ratio {:.3}, error {et:.4} m / {er:.3} deg",
        r.status,
        r.stats.inlier_ratio,
        r.stats.depth_inlier_ratio
    );
    assert_eq!(r.stats.frames_lost, 1, "{:?}", r.stats);
    assert!(r.stats.inlier_ratio < Config::handheld().quality.min_inlier_ratio);
    assert_eq!(r.status, Status::Tracked);
    assert!(r.stats.depth_confirmed && r.stats.depth_inlier_ratio >= 0.9);
    assert!(et < 0.01 && er < 0.5, "{et} m, {er} deg");
    let mut off = config(true);
    off.quality.min_depth_inlier_ratio = 2.0;
    assert!(matches!(last(off).status, Status::Lost(_)), "rule off");
    let photometric = last(config(false));
    assert!(matches!(photometric.status, Status::Lost(_)), "no depth");
    assert_eq!(photometric.stats.depth_inlier_ratio, 0.0);
}
