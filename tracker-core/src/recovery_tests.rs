//! The tracked/lost decision and the recovery on rendered frames of the test room: a
//! camera turning in place, blackouts, clipped light, motion blur, and poses that are not
//! numbers.

use crate::lie::{Se3, So3};
use crate::map::{MapBuilder, MapView};
use crate::math::Vec3;
use crate::pyramid::Gray;
use crate::reloc::RelocResult;
use crate::reloc_tests::{camera, meta, pose_error, relocalizer, render, H, W};
use crate::test_util::room_path;
use crate::vo::{Buffers, Config, Frame, Status, TrackResult, Tracker, VoStats};
use crate::{KeyPoint, KeyframeView};
use core::f32::consts::PI;
use std::vec;
use std::vec::Vec;

/// The real-camera preset at the test renders' 160x120, which hold 4 pyramid levels
/// (the preset's fifth needs sides divisible by 16).
fn handheld() -> Config {
    let mut c = Config::handheld();
    c.levels = 4;
    c
}

fn tracker(cfg: Config, start: Se3) -> Tracker<Vec<f32>, Vec<KeyPoint>> {
    let buf = Buffers {
        floats: vec![0.0; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    let mut t = Tracker::new(cfg, camera(), W, H, buf).unwrap();
    t.reset(start);
    t
}

/// Runs odometry over `frames` (gray, depth) from `start`.
fn odometry(
    cfg: Config,
    start: Se3,
    frames: &[(Vec<u8>, Vec<f32>)],
) -> (Vec<TrackResult>, VoStats) {
    let mut vo = tracker(cfg, start);
    let results = frames
        .iter()
        .map(|(g, d)| {
            vo.track(&Frame {
                gray: Gray::U8(g),
                depth: d,
            })
            .unwrap()
        })
        .collect();
    (results, *vo.stats())
}

/// Asserts that no frame from `from` on did more than 5 times the mean work of the
/// frames `normal` (the recovery budget).
fn assert_within_budget(evaluations: &[u32], normal: core::ops::Range<usize>, from: usize) {
    let mean = evaluations[normal.clone()].iter().sum::<u32>() as f32 / normal.len() as f32;
    for (i, &e) in evaluations.iter().enumerate().skip(from) {
        assert!(
            e as f32 <= 5.0 * mean,
            "frame {i}: {e} evaluations, normal {mean}"
        );
    }
}

/// Runs odometry over `frames` (gray, depth) and returns every result and the map file
/// of its keyframes.
fn teach(cfg: Config, start: Se3, frames: &[(Vec<u8>, Vec<f32>)]) -> (Vec<TrackResult>, Vec<u8>) {
    let mut vo = tracker(cfg, start);
    let mut storage = vec![KeyPoint::default(); 40 * cfg.points_capacity()];
    let mut map = MapBuilder::<40>::new(meta(&cfg), &mut storage).unwrap();
    let mut results = Vec::new();
    for (g, d) in frames {
        let r = vo
            .track(&Frame {
                gray: Gray::U8(g),
                depth: d,
            })
            .unwrap();
        if r.new_keyframe {
            map.push(&vo.keyframe().unwrap()).unwrap();
        }
        results.push(r);
    }
    let mut bytes = vec![0u8; map.serialized_len()];
    map.serialize(&mut bytes).unwrap();
    (results, bytes)
}

/// Frames of the test room's path, with frames `black` all black.
fn room_frames(n: usize, black: core::ops::Range<usize>) -> Vec<(Vec<u8>, Vec<f32>)> {
    (0..n)
        .map(|i| {
            let (mut g, d) = render(&room_path(i));
            if black.contains(&i) {
                g.fill(0);
            }
            (g, d)
        })
        .collect()
}

/// The walk of the turning test: 0.5 m forward looking along +z, a half turn in place,
/// and 0.5 m back looking along -z.
fn turn_path(i: usize) -> Se3 {
    let (walk, turn) = (25, 50);
    let (z, yaw) = if i < walk {
        (-0.6 + 0.02 * i as f32, 0.0)
    } else if i < walk + turn {
        (-0.1, PI * (i - walk) as f32 / turn as f32)
    } else {
        (-0.1 - 0.02 * (i - walk - turn) as f32, PI)
    };
    Se3::new(So3::exp(Vec3::new(0.0, yaw, 0.0)), Vec3::new(0.3, 0.1, z))
}

const TURN_FRAMES: usize = 100;

#[test]
fn a_camera_turning_in_place_relocalizes_every_frame() {
    let cfg = Config::ethl();
    let frames: Vec<_> = (0..TURN_FRAMES).map(|i| render(&turn_path(i))).collect();
    let (taught, bytes) = teach(cfg, turn_path(0), &frames);
    assert!(taught.iter().all(|r| r.status == Status::Tracked));
    let map = MapView::parse(&bytes, &meta(&cfg)).unwrap();
    // The repeat walks the same way 1.5 cm to the side, between the taught frames.
    let shift = Se3::new(So3::IDENTITY, Vec3::new(0.015, -0.005, 0.0));
    let truth = |i: usize| {
        let (a, b) = (turn_path(i), turn_path(i + 1));
        let half = So3::exp(((a.rotation.inverse() * b.rotation).log()) * 0.5);
        shift * Se3::new(a.rotation * half, (a.translation + b.translation) * 0.5)
    };
    // Where the position-nearest keyframe looks the other way (more than 90 degrees
    // from the true view).
    let mut away = 0;
    let mut reloc = relocalizer(&map, cfg, truth(0));
    let mut results: Vec<RelocResult> = Vec::new();
    for i in 0..TURN_FRAMES - 1 {
        let t = truth(i);
        let nearest = (0..map.len())
            .map(|k| map.keyframe(k).unwrap().camera_to_world)
            .min_by(|a, b| {
                let d = |p: &Se3| (p.translation - t.translation).norm();
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        away += (pose_error(&nearest, &t).1 > 90.0) as usize;
        let r = reloc.track(Gray::U8(&render(&t).0)).unwrap();
        assert_eq!(
            r.track.status,
            Status::Tracked,
            "frame {i}: {:?}",
            r.track.stats
        );
        let (et, er) = pose_error(&r.track.camera_to_world, &t);
        assert!(et < 0.02 && er < 1.0, "frame {i}: {et} m {er} deg");
        results.push(r);
    }
    std::println!(
        "turning in place: {} keyframes, position-nearest looks away on {away} of {} frames; {:?}",
        map.len(),
        TURN_FRAMES - 1,
        reloc.stats()
    );
    assert!(
        away >= 10,
        "only {away} frames where the nearest keyframe looks away"
    );
    assert_eq!(reloc.stats().lost, 0);
}

/// The first frame from `start` on that is tracked, and that every frame after it is.
fn recovered_at(status: impl Fn(usize) -> Status, start: usize, end: usize) -> usize {
    let first = (start..end)
        .find(|&i| status(i) == Status::Tracked)
        .expect("tracking never came back");
    for i in first..end {
        assert_eq!(
            status(i),
            Status::Tracked,
            "frame {i} lost after the recovery"
        );
    }
    first
}

#[test]
fn odometry_recovers_from_blackouts_at_the_right_pose() {
    // 6 black frames (the tracker keeps its keyframe), and 20 (longer than any restart
    // limit: a black frame never restarts it), with a dataset preset and the real-camera
    // one.
    for (dark, cfg) in [(6, Config::ethl()), (20, Config::ethl()), (20, handheld())] {
        let black = 40..40 + dark;
        let (results, s) = odometry(cfg, room_path(0), &room_frames(90, black.clone()));
        for (i, r) in results.iter().enumerate() {
            if black.contains(&i) {
                assert!(matches!(r.status, Status::Lost(_)), "frame {i}");
                assert!(!r.new_keyframe, "frame {i}: a lost frame made a keyframe");
                assert!(r.camera_to_world.is_finite());
            } else if i < black.start {
                assert_eq!(r.status, Status::Tracked, "frame {i}");
            }
        }
        let first = recovered_at(|i| results[i].status, black.end, 90);
        assert!(
            first < black.end + 3,
            "{dark} dark frames: recovered at {first}"
        );
        for (i, r) in results.iter().enumerate().skip(first) {
            let (et, er) = pose_error(&r.camera_to_world, &room_path(i));
            assert!(et < 0.01 && er < 0.3, "frame {i}: {et} m {er} deg");
        }
        std::println!(
            "VO, {dark} black frames: recovered at +{}; {s:?}",
            first - black.end
        );
        assert_eq!((s.recoveries, s.restarts, s.lost), (1, 0, dark));
        assert_eq!(s.recovery.frames_to_recover, dark + first - black.end);
        let work: Vec<u32> = results.iter().map(|r| r.stats.evaluations).collect();
        assert_within_budget(&work, 5..40, 40);
    }
}

#[test]
fn relocalization_recovers_from_a_blackout() {
    let cfg = Config::ethl();
    let (_, bytes) = teach(cfg, room_path(0), &room_frames(90, 0..0));
    let map = MapView::parse(&bytes, &meta(&cfg)).unwrap();
    for dark in [6, 20] {
        let black = 30..30 + dark;
        let frames = room_frames(90, black.clone());
        let mut reloc = relocalizer(&map, cfg, room_path(0));
        let results: Vec<RelocResult> = frames
            .iter()
            .map(|(g, _)| reloc.track(Gray::U8(g)).unwrap())
            .collect();
        let first = recovered_at(|i| results[i].track.status, black.end, 90);
        let s = *reloc.stats();
        std::println!(
            "relocalization, {dark} black frames: recovered at +{}; {s:?}",
            first - black.end
        );
        assert!(
            first < black.end + 3,
            "{dark} dark frames: recovered at {first}"
        );
        for (i, r) in results.iter().enumerate() {
            assert_eq!(
                r.track.status == Status::Tracked,
                !(black.start..first).contains(&i)
            );
            if r.track.status == Status::Tracked {
                let (et, er) = pose_error(&r.track.camera_to_world, &room_path(i));
                assert!(et < 0.01 && er < 0.3, "frame {i}: {et} m {er} deg");
            }
        }
        assert_eq!(s.recoveries, 1);
        assert_eq!(s.recovery.frames_to_recover, first - black.start);
        let work: Vec<u32> = results.iter().map(|r| r.track.stats.evaluations).collect();
        assert_within_budget(&work, 5..30, 30);
    }
}

/// A camera that speeds up along the taught path, is blacked out, and comes back the
/// other way at the same speed: the velocity before the blackout points the wrong way.
/// After the recovery the relocalizer must not apply it again (the frame after the
/// recovery would fail the jump test, and so would every frame after each further
/// recovery: tracked and lost in turn); every frame from the recovery on tracks.
#[test]
fn a_stale_velocity_is_not_applied_after_a_recovery() {
    let cfg = Config::ethl();
    let (_, bytes) = teach(cfg, room_path(0), &room_frames(90, 0..0));
    let map = MapView::parse(&bytes, &meta(&cfg)).unwrap();
    // Path indices: speeding up to 8 a frame (about 11 cm), 4 dark frames at the far end,
    // then back at 8 a frame (a stale velocity predicts about 19 cm from the truth, past
    // the 15 cm jump limit).
    let mut path = vec![0, 1, 3, 6, 10, 15, 21, 28, 36, 44, 52, 60];
    let dark = path.len()..path.len() + 4;
    path.extend([60; 4]);
    path.extend((0..7).map(|k| 52 - 8 * k));
    let mut reloc = relocalizer(&map, cfg, room_path(0));
    let results: Vec<RelocResult> = path
        .iter()
        .enumerate()
        .map(|(i, &p)| {
            let (mut g, _) = render(&room_path(p));
            if dark.contains(&i) {
                g.fill(0);
            }
            reloc.track(Gray::U8(&g)).unwrap()
        })
        .collect();
    let status: Vec<Status> = results.iter().map(|r| r.track.status).collect();
    let first = recovered_at(|i| status[i], dark.end, path.len());
    assert!(first < dark.end + 3, "recovered at {first}: {status:?}");
    for (i, r) in results.iter().enumerate() {
        assert_eq!(
            r.track.status == Status::Tracked,
            !(dark.start..first).contains(&i),
            "frame {i}: {status:?}"
        );
        if r.track.status == Status::Tracked {
            let (et, er) = pose_error(&r.track.camera_to_world, &room_path(path[i]));
            assert!(et < 0.01 && er < 0.3, "frame {i}: {et} m {er} deg");
        }
    }
    assert_eq!(reloc.stats().recoveries, 1);
}

/// Poses no camera has: NaN, infinite, huge, at the limit of `f32`.
fn bad_poses() -> Vec<Se3> {
    let nan_rotation = So3 {
        matrix: crate::math::Mat3([[f32::NAN; 3]; 3]),
    };
    vec![
        Se3::new(nan_rotation, Vec3::ZERO),
        Se3::new(So3::IDENTITY, Vec3::new(f32::NAN, 0.0, 0.0)),
        Se3::new(So3::IDENTITY, Vec3::new(0.0, f32::INFINITY, 0.0)),
        Se3::new(So3::IDENTITY, Vec3::new(0.0, 0.0, -f32::INFINITY)),
        Se3::new(So3::IDENTITY, Vec3::new(1e30, -1e30, 1e30)),
        Se3::new(
            So3::exp(Vec3::new(0.3, 2.0, -1.0)),
            Vec3::new(f32::MAX, f32::MAX, -f32::MAX),
        ),
    ]
}

#[test]
fn broken_poses_never_panic_nor_give_nan() {
    let mut with_depth = Config::ethl();
    with_depth.depth_residual = true;
    for cfg in [Config::ethl(), with_depth] {
        broken_poses_with(cfg);
    }
}

/// [`broken_poses_never_panic_nor_give_nan`] with `cfg` (relocalization given the frames'
/// depth).
fn broken_poses_with(cfg: Config) {
    let frames = room_frames(30, 0..0);
    // Odometry started at a broken pose.
    for (k, start) in bad_poses().into_iter().enumerate() {
        let (results, _) = odometry(cfg, start, &frames[..8]);
        for (i, r) in results.iter().enumerate() {
            assert!(r.camera_to_world.is_finite(), "start {k}, frame {i}");
        }
    }
    // A map with a keyframe at a huge (finite) pose beside the good ones.
    let (_, bytes) = teach(cfg, room_path(0), &frames);
    let good = MapView::parse(&bytes, &meta(&cfg)).unwrap();
    let mut storage = vec![KeyPoint::default(); good.point_count() + good.max_keyframe_points()];
    let mut map = MapBuilder::<40>::new(meta(&cfg), &mut storage).unwrap();
    let mut scratch = vec![KeyPoint::default(); good.max_keyframe_points()];
    for i in 0..good.len() {
        let kf = good.load_keyframe(i, &mut scratch).unwrap();
        map.push(&kf).unwrap();
        let far = KeyframeView {
            camera_to_world: Se3::new(kf.camera_to_world.rotation, Vec3::new(3e38, -3e38, 3e38)),
            levels: kf.levels,
            raw: kf.raw,
        };
        if i == 0 {
            map.push(&far).unwrap();
        }
    }
    // Non-finite keyframe poses cannot get into a map.
    let nan_kf = KeyframeView {
        camera_to_world: bad_poses()[1],
        levels: [&[]; 6],
        raw: &[],
    };
    assert!(map.push(&nan_kf).is_err());
    // Relocalization started at a broken guess: never NaN, and a finite guess or an
    // unknown one (NaN) is found again by the search from the keyframes' poses.
    for (k, start) in bad_poses().into_iter().enumerate() {
        let mut reloc = relocalizer(&map, cfg, start);
        let mut tracked = 0;
        for (i, (g, d)) in frames.iter().enumerate() {
            let frame = Frame {
                gray: Gray::U8(g),
                depth: d,
            };
            let r = reloc.track_rgbd(&frame, None).unwrap();
            assert!(r.track.camera_to_world.is_finite(), "start {k}, frame {i}");
            if r.track.status == Status::Tracked {
                tracked += 1;
                let (et, er) = pose_error(&r.track.camera_to_world, &room_path(i));
                assert!(
                    et < 0.01 && er < 0.3,
                    "start {k}, frame {i}: {et} m {er} deg"
                );
            }
        }
        assert!(
            tracked >= 20,
            "start {k}: {tracked} of 30 tracked, {:?}",
            reloc.stats()
        );
        // A depth of the wrong size is the caller's error, named.
        let (g, d) = &frames[0];
        let short = Frame {
            gray: Gray::U8(g),
            depth: &d[1..],
        };
        assert!(matches!(
            reloc.track_rgbd(&short, None),
            Err(crate::vo::TrackError::FrameSize { what: "depth", .. })
        ));
    }
}

/// `g` with Gaussian noise of `sigma` gray levels (kept off the clipping values).
fn noisy(g: &[u8], sigma: f32, seed: u64) -> Vec<u8> {
    let mut rng = crate::test_util::Rng::new(seed);
    g.iter()
        .map(|&v| (v as f32 + sigma * rng.normal()).clamp(1.0, 254.0) as u8)
        .collect()
}

#[test]
fn a_momentary_dip_is_tracked_and_changes_nothing() {
    // Frame 45 is a bad frame: sensor noise of 16 % of the range (like a motion-blurred
    // frame of a real camera, its inlier ratio dips while its pose stays right).
    let frames = room_frames(60, 0..0);
    let run = |cfg: Config| {
        let mut bad = frames.clone();
        bad[45].0 = noisy(&frames[45].0, 41.0, 3);
        odometry(cfg, room_path(0), &bad)
    };
    let (results, stats) = run(Config::ethl());
    let dip = &results[45];
    std::println!(
        "dip: inlier ratio {:.2}, {:?}",
        dip.stats.inlier_ratio,
        dip.status
    );
    assert!(dip.stats.inlier_ratio < Config::ethl().quality.min_inlier_ratio);
    assert_eq!(dip.status, Status::Tracked);
    assert!(dip.stats.dip && !dip.new_keyframe);
    assert_eq!((stats.lost, stats.recovery.dips), (0, 1));
    for (i, r) in results.iter().enumerate() {
        let (et, er) = pose_error(&r.camera_to_world, &room_path(i));
        assert!(et < 0.01 && er < 0.3, "frame {i}: {et} m {er} deg");
    }
    // The real-camera preset aligns on the frames' depth too, which agrees at the
    // noisy frame: without the dip rule its depth confirms it.
    let mut strict = handheld();
    strict.quality.min_dip_inlier_ratio = strict.quality.min_inlier_ratio;
    let (results, _) = run(strict);
    assert_eq!(results[45].status, Status::Tracked);
    assert!(results[45].stats.depth_confirmed && !results[45].stats.dip);
    // Without both rules the same frame is lost. With the real-camera preset that
    // changes nothing either: the keyframe stays (for up to `restart_after_lost - 1`
    // lost frames), and the next frame is tracked against it.
    strict.quality.min_depth_inlier_ratio = 2.0;
    let (results, stats) = run(strict);
    assert!(matches!(results[45].status, Status::Lost(_)));
    assert!(!results[45].new_keyframe);
    assert_eq!((stats.lost, stats.restarts, stats.recoveries), (1, 0, 1));
    assert_eq!(results[46].status, Status::Tracked);
    // The dataset presets start over at the first lost frame whose search failed: here
    // from the noisy frame (the cost that the dip rule and the handheld preset avoid).
    let mut strict = Config::ethl();
    strict.quality.min_dip_inlier_ratio = strict.quality.min_inlier_ratio;
    let (results, stats) = run(strict);
    assert!(matches!(results[45].status, Status::Lost(_)));
    assert!(results[45].new_keyframe && stats.restarts >= 1);
}

#[test]
fn a_view_of_another_place_is_not_tracked() {
    // Frame 45 shows the room from 25 cm and 20 degrees off the path: far outside what
    // the motion predicts, so neither the decision nor the dip rule accept it, and (with
    // the real-camera preset, which keeps its keyframe over short losses) the keyframe
    // survives it.
    let mut frames = room_frames(60, 0..0);
    let elsewhere = room_path(45) * Se3::exp(&[0.15, -0.1, 0.17, 0.2, -0.25, 0.1]);
    frames[45] = render(&elsewhere);
    let (results, _) = odometry(handheld(), room_path(0), &frames);
    for (i, r) in results.iter().enumerate() {
        if i == 45 {
            assert!(matches!(r.status, Status::Lost(_)), "{:?}", r.stats);
            assert!(!r.new_keyframe);
        } else {
            assert_eq!(r.status, Status::Tracked, "frame {i}");
            let (et, er) = pose_error(&r.camera_to_world, &room_path(i));
            assert!(et < 0.01 && er < 0.3, "frame {i}: {et} m {er} deg");
        }
    }
}

/// `I' = clamp(a I + b)` on 8-bit intensities, as the paper's affine conditions.
fn affine_light(g: &[u8], a: f32, b: f32) -> Vec<u8> {
    g.iter()
        .map(|&v| ((a * v as f32 / 255.0 + b).clamp(0.0, 1.0) * 255.0 + 0.5) as u8)
        .collect()
}

#[test]
fn clipped_light_relocalizes_with_masking_and_the_affine_model() {
    let cfg = Config::ethl();
    let frames = room_frames(90, 0..0);
    let (_, bytes) = teach(cfg, room_path(0), &frames);
    let map = MapView::parse(&bytes, &meta(&cfg)).unwrap();
    let run = |(a, b): (f32, f32), mask: bool| {
        let mut rcfg = cfg;
        rcfg.align.affine = true;
        rcfg.mask_saturated = mask;
        let mut reloc = relocalizer(&map, rcfg, room_path(0));
        let mut worst = (0.0f32, 0.0f32);
        let mut clipped = 0.0;
        for (i, (g, _)) in frames.iter().enumerate() {
            let lit = affine_light(g, a, b);
            clipped += lit.iter().filter(|&&v| v == 0 || v == 255).count() as f32;
            let r = reloc.track(Gray::U8(&lit)).unwrap();
            if r.track.status == Status::Tracked {
                let (et, er) = pose_error(&r.track.camera_to_world, &room_path(i));
                worst = (worst.0.max(et), worst.1.max(er));
            }
        }
        let s = *reloc.stats();
        (s.tracked, worst, clipped / (frames.len() * W * H) as f32)
    };
    for (name, ab) in [("light", (1.5, 0.1)), ("dark", (0.8, -0.2))] {
        let (masked, worst, clipped) = run(ab, true);
        let (plain, plain_worst, _) = run(ab, false);
        std::println!(
            "{name}: {:.0} % of pixels clipped; masked {masked} of 90 tracked (worst {:.1} mm \
             {:.2} deg), unmasked {plain} (worst {:.1} mm {:.2} deg)",
            100.0 * clipped,
            worst.0 * 1e3,
            worst.1,
            plain_worst.0 * 1e3,
            plain_worst.1
        );
        assert_eq!(masked, 90, "{name}");
        assert!(worst.0 < 0.01 && worst.1 < 0.3, "{name}: {worst:?}");
        if name == "light" {
            // Measured: 2.1 mm masked, 38.6 mm with the clipped pixels in the cost.
            assert!(
                plain_worst.0 > 4.0 * worst.0,
                "{plain_worst:?} vs {worst:?}"
            );
        }
    }
}
