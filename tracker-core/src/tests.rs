//! Tracking tests on analytically rendered frames of the test room.

use crate::lie::{Se3, So3};
use crate::math::Vec3;
use crate::pyramid::Gray;
use crate::test_util::{render_room, room_path, to_u8, Rng};
use crate::vo::{Buffers, Config, Frame, LostReason, Status, TrackError, Tracker};
use crate::{AlignConfig, KeyPoint, PinholeCamera};
use std::vec;
use std::vec::Vec;

const W: usize = 160;
const H: usize = 120;

/// Intrinsics for a `w x h` image with a 63 degree horizontal field of view.
fn camera_for(w: usize, h: usize) -> PinholeCamera {
    let f = 0.8125 * w as f32;
    PinholeCamera::new(f, f, (w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0)
}

fn camera() -> PinholeCamera {
    camera_for(W, H)
}

fn tracker_sized(cfg: Config, w: usize, h: usize) -> Tracker<Vec<f32>, Vec<KeyPoint>> {
    let buf = Buffers {
        floats: vec![0.0; Buffers::<(), ()>::f32_len(w, h, cfg.levels)],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    Tracker::new(cfg, camera_for(w, h), w, h, buf).unwrap()
}

fn tracker(cfg: Config) -> Tracker<Vec<f32>, Vec<KeyPoint>> {
    tracker_sized(cfg, W, H)
}

fn render_sized(pose: &Se3, w: usize, h: usize) -> (Vec<f32>, Vec<f32>) {
    let mut g = vec![0.0f32; w * h];
    let mut d = vec![0.0f32; w * h];
    render_room(&camera_for(w, h), pose, w, h, &mut g, &mut d);
    (g, d)
}

/// An 8-bit frame, as a camera delivers it.
fn render(pose: &Se3) -> (Vec<u8>, Vec<f32>) {
    let (g, d) = render_sized(pose, W, H);
    (to_u8(&g).collect(), d)
}

fn start_pose() -> Se3 {
    Se3::new(
        So3::exp(Vec3::new(0.05, 0.3, 0.02)),
        Vec3::new(0.2, 0.1, -1.0),
    )
}

fn pose_error(est: &Se3, truth: &Se3) -> (f32, f32) {
    let e = truth.inverse() * *est;
    (e.translation_norm(), e.rotation_angle().to_degrees())
}

#[test]
fn recovers_known_motion_on_noise_free_pair() {
    let a = start_pose();
    let motions = [
        [0.02, -0.01, 0.015, 0.01, -0.015, 0.005],
        [-0.03, 0.0, 0.02, 0.0, 0.02, -0.01],
        [0.0, 0.02, -0.03, -0.015, 0.0, 0.01],
    ];
    for xi in motions {
        let b = a * Se3::exp(&xi);
        let (w, h) = (640, 480);
        let mut cfg = Config::ethl();
        cfg.select.max_points = [60000, 20000, 6000, 1500, 0, 0];
        let mut t = tracker_sized(cfg, w, h);
        t.reset(a);
        let (ga, da) = render_sized(&a, w, h);
        let (gb, db) = render_sized(&b, w, h);
        let r0 = t
            .track(&Frame {
                gray: Gray::F32(&ga),
                depth: &da,
            })
            .unwrap();
        assert_eq!(r0.status, Status::Tracked);
        let r = t
            .track(&Frame {
                gray: Gray::F32(&gb),
                depth: &db,
            })
            .unwrap();
        assert_eq!(r.status, Status::Tracked, "{:?}", r.stats);
        let (et, er) = pose_error(&r.camera_to_world, &b);
        // At 640x480 the bilinear interpolation error of the box-filtered renders stays
        // below the targets (at 320x240 it alone is 1.1e-4 m, 1.6e-3 deg).
        std::println!("known motion {xi:?}: {et:.2e} m, {er:.2e} deg");
        assert!(
            et < 1e-4 && er < 1e-3,
            "motion {xi:?}: error {et} m, {er} deg {:?}",
            r.stats.levels
        );
    }
}

#[test]
fn tracks_a_smooth_sequence_with_low_drift() {
    let mut t = tracker(Config::ethl());
    let pose = room_path;
    t.reset(pose(0));
    let mut keyframes = 0;
    for i in 0..90 {
        let (g, d) = render(&pose(i));
        let r = t
            .track(&Frame {
                gray: Gray::U8(&g),
                depth: &d,
            })
            .unwrap();
        assert_eq!(r.status, Status::Tracked, "frame {i}: {:?}", r.stats);
        keyframes += r.new_keyframe as usize;
        let (et, er) = pose_error(&r.camera_to_world, &pose(i));
        assert!(et < 0.01 && er < 0.3, "frame {i}: {et} m {er} deg");
    }
    assert!(
        keyframes >= 3,
        "only {keyframes} keyframes for ~1 m of motion"
    );
}

#[test]
fn huber_threshold_really_downweights_outliers() {
    // A bright occluder over a twelfth of the second frame: with the reference's k = 10
    // nothing is down-weighted and the estimate is pulled far away; the default k is
    // pulled much less.
    let a = start_pose();
    let b = a * Se3::exp(&[0.02, 0.01, 0.02, 0.01, -0.01, 0.0]);
    let (ga, da) = render(&a);
    let (mut gb, db) = render(&b);
    let mut rng = Rng::new(7);
    for y in 20..60 {
        for x in 30..70 {
            gb[y * W + x] = (200.0 + 55.0 * rng.uniform()) as u8;
        }
    }
    let err = |k: f32| {
        let mut cfg = Config::ethl();
        cfg.align.huber_k = k;
        let mut t = tracker(cfg);
        t.reset(a);
        t.track(&Frame {
            gray: Gray::U8(&ga),
            depth: &da,
        })
        .unwrap();
        let r = t
            .track(&Frame {
                gray: Gray::U8(&gb),
                depth: &db,
            })
            .unwrap();
        pose_error(&r.camera_to_world, &b)
    };
    let (robust_t, robust_r) = err(AlignConfig::default().huber_k);
    let (plain_t, plain_r) = err(10.0);
    // Measured: k=0.5 7.3 mm 0.09 deg, k=1.345 19.8 mm 0.25 deg, k=10 48.9 mm 0.61 deg.
    std::println!("occluder: default k {robust_t:.5} m {robust_r:.4} deg; k=10 {plain_t:.5} m {plain_r:.4} deg");
    assert!(
        robust_t < 0.01 && robust_r < 0.15,
        "robust: {robust_t} m {robust_r} deg"
    );
    assert!(
        plain_t > 4.0 * robust_t,
        "k=10: {plain_t} m vs default: {robust_t} m"
    );
}

#[test]
fn bad_frames_are_lost_never_nan() {
    let mut t = tracker(Config::ethl());
    t.reset(start_pose());
    let (g, d) = render(&start_pose());
    for depth_value in [0.0f32, f32::NAN, -1.0, f32::INFINITY] {
        let bad_depth = vec![depth_value; W * H];
        t.reset(start_pose());
        let r = t
            .track(&Frame {
                gray: Gray::U8(&g),
                depth: &bad_depth,
            })
            .unwrap();
        assert_eq!(r.status, Status::Lost(LostReason::EmptyKeyframe));
        let r = t
            .track(&Frame {
                gray: Gray::U8(&g),
                depth: &bad_depth,
            })
            .unwrap();
        assert!(matches!(r.status, Status::Lost(_)));
        assert!(r.camera_to_world.is_finite());
    }
    // All black: no gradients, so no points.
    t.reset(start_pose());
    let black = vec![0u8; W * H];
    let r = t
        .track(&Frame {
            gray: Gray::U8(&black),
            depth: &d,
        })
        .unwrap();
    assert_eq!(r.status, Status::Lost(LostReason::EmptyKeyframe));
    // A good keyframe, then a black frame: lost, finite prediction.
    t.reset(start_pose());
    t.track(&Frame {
        gray: Gray::U8(&g),
        depth: &d,
    })
    .unwrap();
    let r = t
        .track(&Frame {
            gray: Gray::U8(&black),
            depth: &d,
        })
        .unwrap();
    assert!(matches!(r.status, Status::Lost(_)), "{:?}", r.status);
    assert!(r.camera_to_world.is_finite());
    // Wrong sizes are the caller's error.
    assert_eq!(
        t.track(&Frame {
            gray: Gray::U8(&g[1..]),
            depth: &d
        })
        .unwrap_err(),
        TrackError::FrameSize {
            what: "gray",
            expected: W * H,
            found: W * H - 1
        }
    );
    assert!(matches!(
        t.track(&Frame {
            gray: Gray::U8(&g),
            depth: &d[..10]
        }),
        Err(TrackError::FrameSize { what: "depth", .. })
    ));
}

#[test]
fn construction_checks_sizes_and_buffers() {
    let cfg = Config::ethl();
    let ok = || Buffers {
        floats: vec![0.0f32; Buffers::<(), ()>::f32_len(W, H, 4)],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    // Too small for 4 levels (coarsest would be 5 x 3).
    assert!(matches!(
        Tracker::new(cfg, camera(), 40, 24, ok()),
        Err(TrackError::UnsupportedSize { .. })
    ));
    let short = Buffers {
        floats: vec![0.0f32; 10],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    assert!(matches!(
        Tracker::new(cfg, camera(), W, H, short),
        Err(TrackError::BufferTooSmall { what: "f32", .. })
    ));
    let few = Buffers {
        floats: vec![0.0f32; Buffers::<(), ()>::f32_len(W, H, 4)],
        points: vec![KeyPoint::default(); 3],
    };
    assert!(matches!(
        Tracker::new(cfg, camera(), W, H, few),
        Err(TrackError::BufferTooSmall { .. })
    ));
    let nan_cam = PinholeCamera::new(f32::NAN, 1.0, 0.0, 0.0);
    assert!(matches!(
        Tracker::new(cfg, nan_cam, W, H, ok()),
        Err(TrackError::InvalidCamera)
    ));
}

#[test]
fn sizes_and_point_caps_past_usize_are_refused_not_wrapped() {
    let cfg = Config::ethl();
    // A `half x half` frame passes `supports`, but its sample count overflows `usize`
    // (2^32 x 2^32 on a 64-bit host, 2^16 x 2^16 on a 32-bit board).
    let half = 1usize << (usize::BITS / 2);
    assert!(crate::pyramid::supports(half, half, cfg.levels));
    assert_eq!(
        Buffers::<(), ()>::f32_len(half, half, cfg.levels),
        usize::MAX
    );
    let small = || Buffers {
        floats: vec![0.0f32; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    assert!(matches!(
        Tracker::new(cfg, camera(), half, half, small()),
        Err(TrackError::BufferTooSmall {
            what: "f32",
            needed: usize::MAX,
            ..
        })
    ));
    // Point caps whose sum overflows: saturated, so no buffer is big enough.
    let mut huge = Config::ethl();
    huge.select.max_points = [usize::MAX, 2, 0, 0, 0, 0];
    assert_eq!(huge.points_capacity(), usize::MAX);
    assert_eq!(Buffers::<(), ()>::points_len(&huge), usize::MAX);
    assert!(matches!(
        Tracker::new(huge, camera(), W, H, small()),
        Err(TrackError::BufferTooSmall {
            what: "keyframe point",
            needed: usize::MAX,
            ..
        })
    ));
}

#[test]
fn point_selection_with_inconsistent_slices_selects_nothing() {
    use crate::camera::DepthSource;
    use crate::keyframe::{select_level, LevelInput};
    let (g, d) = render_sized(&start_pose(), W, H);
    let input = |image, depth, width, height| LevelInput {
        image,
        depth,
        width,
        height,
        camera: camera(),
        source: DepthSource::RGBD,
    };
    let cfg = Config::ethl().select;
    let mut out = vec![KeyPoint::default(); 500];
    assert!(select_level(&input(&g, &d, W, H), &cfg, 500, &mut out) > 100);
    for (image, depth, w, h) in [
        (&g[..10], &d[..], W, H),
        (&g[..], &d[..W * H - 1], W, H),
        (&g[..], &d[..], W, H + 1),
        (&g[..], &d[..], usize::MAX, 5),
        (
            &g[..],
            &d[..],
            1 << (usize::BITS / 2),
            1 << (usize::BITS / 2),
        ),
    ] {
        assert_eq!(
            select_level(&input(image, depth, w, h), &cfg, 500, &mut out),
            0
        );
    }
}

/// Points and the image of one 64 x 48 level, for the solver tests.
fn one_level() -> (Vec<f32>, Vec<KeyPoint>, PinholeCamera) {
    use crate::camera::DepthSource;
    use crate::keyframe::{select_level, LevelInput};
    let (w, h) = (64, 48);
    let cam = camera_for(w, h);
    let (g, d) = render_sized(&start_pose(), w, h);
    let input = LevelInput {
        image: &g,
        depth: &d,
        width: w,
        height: h,
        camera: cam,
        source: DepthSource::RGBD,
    };
    let mut pts = vec![KeyPoint::default(); 300];
    let n = select_level(&input, &Config::ethl().select, 300, &mut pts);
    pts.truncate(n);
    (g, pts, cam)
}

#[test]
fn solver_limits_past_its_counters_end_without_overflow() {
    use crate::align::{align, Affine, LevelImage};
    use crate::pyramid::MAX_LEVELS;
    let (g, pts, cam) = one_level();
    assert!(pts.len() > 50);
    let levels = [LevelImage {
        image: crate::image::ImageView::new(&g, 64, 48).unwrap(),
        camera: cam,
        depth: None,
    }];
    let mut kf: [&[KeyPoint]; MAX_LEVELS] = [&[]; MAX_LEVELS];
    kf[0] = &pts;
    // Never converged (a zero step threshold), never out of iterations or rejections:
    // the u16 evaluation count must stop at its maximum, and the loop must end.
    let cfg = AlignConfig {
        max_iterations: usize::MAX,
        max_rejections: usize::MAX,
        step_epsilon: 0.0,
        min_points: 10,
        ..AlignConfig::DEFAULT
    };
    let init = Se3::new(
        So3::exp(Vec3::new(0.0, 0.01, 0.0)),
        Vec3::new(0.01, 0.0, 0.0),
    );
    let a = align(&levels, &kf, 1, init, Affine::IDENTITY, &cfg);
    let st = a.levels[0];
    assert!(
        st.used && !st.converged && a.ref_to_track.is_finite(),
        "{st:?}"
    );
    std::println!("evaluations: {}", st.iterations);
}

#[test]
fn assess_and_recovery_counts_take_any_values() {
    use crate::align::{Affine, Alignment, LevelStats};
    use crate::pyramid::MAX_LEVELS;
    use crate::vo::{assess, QualityConfig, RecoveryStats, TrackStats};
    let mut a = Alignment {
        ref_to_track: Se3::IDENTITY,
        affine: Affine::IDENTITY,
        levels: [LevelStats::default(); MAX_LEVELS],
        hessian: [[0.0; 6]; 6],
        residual_rms: 0.0,
    };
    a.levels[0] = LevelStats {
        visible: u32::MAX,
        clipped: u32::MAX,
        inliers: u32::MAX,
        used: true,
        ..LevelStats::default()
    };
    let (status, stats) = assess(&QualityConfig::DEFAULT, &a, Se3::IDENTITY, 1, true);
    assert_eq!(stats.visible_ratio, (2 * u32::MAX as u64) as f32);
    // The zero Hessian: no information.
    assert_eq!(status, Status::Lost(LostReason::IllConditioned));
    let mut r = RecoveryStats {
        dips: usize::MAX,
        searches: usize::MAX,
        frames_to_recover: usize::MAX,
        longest_recovery: 0,
    };
    let frame = TrackStats {
        dip: true,
        recovery: true,
        frames_lost: 3,
        ..TrackStats::NONE
    };
    assert!(r.record(true, &frame));
    assert_eq!(
        r,
        RecoveryStats {
            dips: usize::MAX,
            searches: usize::MAX,
            frames_to_recover: usize::MAX,
            longest_recovery: 3,
        }
    );
}

#[test]
fn depth_confirms_a_frame_the_light_hides_only_where_the_depth_agrees() {
    use crate::align::{Affine, Alignment, LevelStats};
    use crate::pyramid::MAX_LEVELS;
    use crate::vo::{assess, QualityConfig};
    let mut hessian = [[0.0; 6]; 6];
    for (i, row) in hessian.iter_mut().enumerate() {
        row[i] = 1.0;
    }
    let mut a = Alignment {
        ref_to_track: Se3::IDENTITY,
        affine: Affine::IDENTITY,
        levels: [LevelStats::default(); MAX_LEVELS],
        hessian,
        residual_rms: 1.0,
    };
    // A photometric inlier ratio of 0.3 (below 0.5, at least 0.25), not after a tracked
    // frame: lost, unless the frame's depth agrees.
    a.levels[0] = LevelStats {
        points: 1000,
        visible: 1000,
        inliers: 300,
        used: true,
        ..LevelStats::default()
    };
    let q = QualityConfig::DEFAULT;
    let decide = |a: &Alignment, q: &QualityConfig| assess(q, a, Se3::IDENTITY, 1000, false);
    let lost = Status::Lost(LostReason::LowInlierRatio);
    assert_eq!(decide(&a, &q).0, lost, "no depth residual");
    a.levels[0].depth_visible = 900;
    a.levels[0].depth_inliers = 850;
    let (status, stats) = decide(&a, &q);
    assert_eq!(status, Status::Tracked);
    assert!(stats.depth_confirmed && !stats.dip, "{stats:?}");
    assert!((stats.depth_inlier_ratio - 850.0 / 900.0).abs() < 1e-6);
    // The rule off.
    let off = QualityConfig {
        min_depth_inlier_ratio: 1.5,
        ..q
    };
    assert_eq!(decide(&a, &off).0, lost, "rule off");
    // Depth inliers below 0.9 of the depth residuals.
    a.levels[0].depth_inliers = 800;
    assert_eq!(decide(&a, &q).0, lost, "depth ratio 0.89");
    // Depth residuals at fewer than half the visible points.
    a.levels[0].depth_visible = 499;
    a.levels[0].depth_inliers = 499;
    assert_eq!(decide(&a, &q).0, lost, "depth at 499 of 1000 points");
    a.levels[0].depth_visible = 500;
    a.levels[0].depth_inliers = 500;
    assert_eq!(
        decide(&a, &q).0,
        Status::Tracked,
        "depth at 500 of 1000 points"
    );
    // Below 0.25 photometric inliers the depth does not confirm (a pose slid along a
    // wall keeps its depth).
    a.levels[0].inliers = 249;
    assert_eq!(decide(&a, &q).0, lost, "photometric ratio 0.249");
    a.levels[0].inliers = 250;
    assert_eq!(decide(&a, &q).0, Status::Tracked, "photometric ratio 0.25");
    // Only within a third of the jump limits (0.15 m), as a dip.
    a.ref_to_track = Se3::new(So3::IDENTITY, Vec3::new(0.06, 0.0, 0.0));
    assert_eq!(decide(&a, &q).0, lost, "6 cm from the prediction");
    a.ref_to_track = Se3::new(So3::IDENTITY, Vec3::new(0.04, 0.0, 0.0));
    assert_eq!(
        decide(&a, &q).0,
        Status::Tracked,
        "4 cm from the prediction"
    );
    // The other tests still apply: a residual past the limit is lost.
    a.residual_rms = 4.0;
    assert_eq!(decide(&a, &q).0, Status::Lost(LostReason::HighResidual));
}
