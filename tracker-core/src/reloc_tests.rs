//! Teach and repeat on analytically rendered frames of the test room: a map is built by
//! visual odometry along a path, serialized, parsed back and relocalized against.

use crate::lie::{Se3, So3};
use crate::map::{KeyframeMap, MapBuilder, MapMeta, MapView};
use crate::math::Vec3;
use crate::pyramid::Gray;
use crate::reloc::{RelocError, RelocResult, Relocalizer, SEARCH_STARTS};
use crate::test_util::{render_room, to_u8};
use crate::vo::{Buffers, Config, Frame, LostReason, Status, TrackError, Tracker};
use crate::{KeyPoint, KeyframeView, PinholeCamera};
use std::sync::OnceLock;
use std::vec;
use std::vec::Vec;

pub(crate) const W: usize = 160;
pub(crate) const H: usize = 120;
const FRAMES: usize = 90;

pub(crate) fn camera() -> PinholeCamera {
    let f = 0.8125 * W as f32;
    PinholeCamera::new(f, f, (W as f32 - 1.0) / 2.0, (H as f32 - 1.0) / 2.0)
}

pub(crate) fn meta(cfg: &Config) -> MapMeta {
    MapMeta {
        camera: camera(),
        width: W,
        height: H,
        levels: cfg.levels,
        depth: cfg.depth,
    }
}

/// The path of `tracks_a_smooth_sequence_with_low_drift`.
fn path(i: usize) -> Se3 {
    crate::test_util::room_path(i)
}

/// An 8-bit gray frame and its depth, seen from `pose`.
pub(crate) fn render(pose: &Se3) -> (Vec<u8>, Vec<f32>) {
    let mut g = vec![0.0f32; W * H];
    let mut d = vec![0.0f32; W * H];
    render_room(&camera(), pose, W, H, &mut g, &mut d);
    (to_u8(&g).collect(), d)
}

pub(crate) fn pose_error(est: &Se3, truth: &Se3) -> (f32, f32) {
    let e = truth.inverse() * *est;
    (e.translation_norm(), e.rotation_angle().to_degrees())
}

/// The teach pass, run once for all tests: the gray frames of the path and the map file
/// visual odometry built from them.
struct Teach {
    gray: Vec<Vec<u8>>,
    map: Vec<u8>,
    keyframes: usize,
}

const MAX_KEYFRAMES: usize = 32;

fn teach() -> &'static Teach {
    static TEACH: OnceLock<Teach> = OnceLock::new();
    TEACH.get_or_init(|| {
        let cfg = Config::ethl();
        let buf = Buffers {
            floats: vec![0.0; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
            points: vec![KeyPoint::default(); cfg.points_capacity()],
        };
        let mut vo = Tracker::new(cfg, camera(), W, H, buf).unwrap();
        vo.reset(path(0));
        let mut storage = vec![KeyPoint::default(); 16 * cfg.points_capacity()];
        let mut map = MapBuilder::<MAX_KEYFRAMES>::new(meta(&cfg), &mut storage).unwrap();
        let mut gray = Vec::new();
        for i in 0..FRAMES {
            let (g, d) = render(&path(i));
            let r = vo
                .track(&Frame {
                    gray: Gray::U8(&g),
                    depth: &d,
                })
                .unwrap();
            assert_eq!(r.status, Status::Tracked, "teach frame {i}");
            if r.new_keyframe {
                map.push(&vo.keyframe().unwrap()).unwrap();
            }
            gray.push(g);
        }
        let mut bytes = vec![0u8; map.serialized_len()];
        map.serialize(&mut bytes).unwrap();
        Teach {
            gray,
            map: bytes,
            keyframes: map.len(),
        }
    })
}

pub(crate) type Reloc<'m, M> = Relocalizer<'m, M, Vec<f32>, Vec<KeyPoint>>;

pub(crate) fn relocalizer<M: KeyframeMap>(map: &M, cfg: Config, initial: Se3) -> Reloc<'_, M> {
    let buf = Buffers {
        floats: vec![0.0; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); map.max_keyframe_points()],
    };
    Relocalizer::new(map, cfg, buf, initial).unwrap()
}

fn parsed(t: &Teach) -> MapView<'_> {
    MapView::parse(&t.map, &meta(&Config::ethl())).unwrap()
}

/// Largest translation (m) and rotation (deg) error over the frames that `truth` covers.
fn max_errors(results: &[RelocResult], truth: impl Fn(usize) -> Se3) -> (f32, f32) {
    results
        .iter()
        .enumerate()
        .fold((0.0f32, 0.0f32), |(mt, mr), (i, r)| {
            let (et, er) = pose_error(&r.track.camera_to_world, &truth(i));
            (mt.max(et), mr.max(er))
        })
}

#[test]
fn relocalizes_the_mapping_frames() {
    let t = teach();
    let view = parsed(t);
    assert_eq!(view.len(), t.keyframes);
    assert!(t.keyframes >= 3, "{} keyframes", t.keyframes);
    let mut reloc = relocalizer(&view, Config::ethl(), path(0));
    let mut results = Vec::new();
    let mut used = [false; MAX_KEYFRAMES];
    for (i, g) in t.gray.iter().enumerate() {
        let r = reloc.track(Gray::U8(g)).unwrap();
        assert_eq!(
            r.track.status,
            Status::Tracked,
            "frame {i}: {:?}",
            r.track.stats
        );
        assert!(!r.track.new_keyframe);
        used[r.keyframe.unwrap()] = true;
        results.push(r);
    }
    let (et, er) = max_errors(&results, path);
    std::println!(
        "same frames: {} keyframes, max error {:.2} mm {:.3} deg, {:?}",
        t.keyframes,
        et * 1e3,
        er,
        reloc.stats()
    );
    // Measured: about 2 mm and 0.1 deg (the map's own odometry drift).
    assert!(et < 0.01 && er < 0.3, "{et} m {er} deg");
    let s = reloc.stats();
    assert_eq!(
        (s.frames, s.tracked, s.lost, s.recoveries),
        (FRAMES, FRAMES, 0, 0)
    );
    // The nearest-keyframe search walks along the map.
    assert!(
        used.iter().filter(|&&u| u).count() >= t.keyframes - 1,
        "{used:?}"
    );
    assert!(s.keyframe_switches >= t.keyframes - 2, "{s:?}");
}

#[test]
fn relocalizes_an_offset_repeat_of_the_path() {
    let t = teach();
    let view = parsed(t);
    // The repeat pass follows the taught path displaced by 3 cm and turned by 1 degree
    // (about the room's centre, so the cameras also move by up to 2 cm more).
    let axis = Vec3::new(0.3, -0.8, 0.5);
    let offset = Se3::new(
        So3::exp(axis * (1f32.to_radians() / axis.norm())),
        Vec3::new(0.02, -0.015, 0.0166),
    );
    assert!((offset.translation_norm() - 0.03).abs() < 1e-3);
    assert!((offset.rotation_angle().to_degrees() - 1.0).abs() < 0.01);
    // Every other frame (twice the speed) keeps the test fast and still covers the map.
    let truth = |i: usize| offset * path(2 * i);
    let mut reloc = relocalizer(&view, Config::ethl(), truth(0));
    let mut results = Vec::new();
    for i in 0..FRAMES / 2 {
        let (g, _) = render(&truth(i));
        let r = reloc.track(Gray::U8(&g)).unwrap();
        assert_eq!(
            r.track.status,
            Status::Tracked,
            "frame {i}: {:?}",
            r.track.stats
        );
        results.push(r);
    }
    let (et, er) = max_errors(&results, truth);
    std::println!(
        "offset repeat: max error {:.2} mm {:.3} deg, {:?}",
        et * 1e3,
        er,
        reloc.stats()
    );
    assert!(et < 0.01 && er < 0.3, "{et} m {er} deg");
    // Without relocalization the offset would stay: the estimate moved away from the map.
    let first = results[0].track.camera_to_world;
    let kf = view.keyframe(results[0].keyframe.unwrap()).unwrap();
    assert!(pose_error(&first, &kf.camera_to_world).0 > 0.02);
}

#[test]
fn lost_frames_are_reported_and_recovered() {
    let t = teach();
    let view = parsed(t);
    let mut reloc = relocalizer(&view, Config::ethl(), path(0));
    let black = vec![0u8; W * H];
    let mut noise = vec![0u8; W * H];
    let mut rng = crate::test_util::Rng::new(5);
    noise.iter_mut().for_each(|v| *v = rng.next_u64() as u8);
    let blind = 40..46;
    let mut results = Vec::new();
    for (i, g) in t.gray.iter().enumerate() {
        let frame = match i {
            40..43 => &black,
            43..46 => &noise,
            _ => g,
        };
        let r = reloc.track(Gray::U8(frame)).unwrap();
        if blind.contains(&i) {
            assert!(matches!(r.track.status, Status::Lost(_)), "frame {i}");
            // The first blind frame tries the candidates at the prediction; the next ones
            // search (the black frames are masked: their coarse alignments find nothing
            // to refine).
            let first = i == blind.start;
            assert_eq!(r.track.stats.recovery, !first, "frame {i}");
            let most = if first { 3 } else { SEARCH_STARTS + 2 };
            assert!(
                (1..=most).contains(&r.attempts),
                "frame {i}: {}",
                r.attempts
            );
            assert_eq!(r.track.stats.frames_lost as usize, i - blind.start);
            assert!(r.track.camera_to_world.is_finite());
        } else {
            assert_eq!(
                r.track.status,
                Status::Tracked,
                "frame {i}: {:?}",
                r.track.stats
            );
        }
        results.push(r);
    }
    let s = *reloc.stats();
    std::println!("blind frames: {s:?}");
    assert_eq!((s.tracked, s.lost, s.recoveries), (FRAMES - 6, 6, 1));
    assert_eq!(
        (s.recovery.frames_to_recover, s.recovery.longest_recovery),
        (6, 6)
    );
    // The light returned at frame 46 and the search found the map at once.
    assert_eq!(results[46].track.stats.frames_lost, 6);
    assert!(results[46].track.stats.recovery);
    // While blind, the constant velocity prediction carries on along the path.
    let (et, _) = max_errors(&results[40..46], |i| path(40 + i));
    assert!(et < 0.02, "prediction drifted {et} m");
    let (et, er) = max_errors(&results[46..], |i| path(46 + i));
    assert!(et < 0.01 && er < 0.3, "after recovery: {et} m {er} deg");
}

#[test]
fn builder_and_parsed_view_relocalize_identically() {
    let t = teach();
    let view = parsed(t);
    let cfg = Config::ethl();
    let mut storage = vec![KeyPoint::default(); view.point_count()];
    let mut builder = MapBuilder::<MAX_KEYFRAMES>::new(*view.meta(), &mut storage).unwrap();
    let mut scratch = vec![KeyPoint::default(); view.max_keyframe_points()];
    for i in 0..view.len() {
        builder
            .push(&view.load_keyframe(i, &mut scratch).unwrap())
            .unwrap();
    }
    let mut a = relocalizer(&view, cfg, path(0));
    let mut b = relocalizer(&builder, cfg, path(0));
    for g in t.gray.iter().take(30) {
        let ra = a.track(Gray::U8(g)).unwrap();
        let rb = b.track(Gray::U8(g)).unwrap();
        assert_eq!(ra, rb);
    }
    assert_eq!(a.stats(), b.stats());
}

#[test]
fn affine_model_relocalizes_a_darker_repeat() {
    let t = teach();
    let view = parsed(t);
    let lost = |affine: bool| {
        let mut cfg = Config::ethl();
        cfg.align.affine = affine;
        let mut reloc = relocalizer(&view, cfg, path(0));
        let mut dark = vec![0u8; W * H];
        let mut worst = 0.0f32;
        for (i, g) in t.gray.iter().enumerate() {
            for (d, &v) in dark.iter_mut().zip(g) {
                *d = ((v as f32) * 0.5 + 0.5) as u8;
            }
            let r = reloc.track(Gray::U8(&dark)).unwrap();
            if r.track.status == Status::Tracked {
                worst = worst.max(pose_error(&r.track.camera_to_world, &path(i)).0);
            }
        }
        (*reloc.stats(), worst)
    };
    let (plain, plain_err) = lost(false);
    let (affine, affine_err) = lost(true);
    std::println!(
        "gain 0.5: without affine {} of {FRAMES} lost ({} recoveries, worst tracked {:.1} mm); \
         with affine {} lost (worst {:.1} mm)",
        plain.lost,
        plain.recoveries,
        plain_err * 1e3,
        affine.lost,
        affine_err * 1e3
    );
    assert!(affine.lost < plain.lost, "{affine:?} vs {plain:?}");
    assert_eq!(affine.lost, 0, "{affine:?}");
    assert!(affine_err < 0.01, "{affine_err} m");
}

/// A map of keyframes at the given camera-to-world poses, each with a grid of points 2 m
/// in front of its camera over its whole image (or none, when `points` is false).
fn keyframes_at<'a>(storage: &'a mut [KeyPoint], at: &[Se3], points: bool) -> MapBuilder<'a, 8> {
    let cam = camera();
    let grid: Vec<KeyPoint> = (0..12)
        .flat_map(|y| (0..16).map(move |x| (x, y)))
        .map(|(x, y)| KeyPoint {
            p: cam
                .unproject(5.0 + 10.0 * x as f32, 5.0 + 10.0 * y as f32, 2.0)
                .to_array(),
            ..KeyPoint::default()
        })
        .collect();
    let coarse: Vec<KeyPoint> = grid.iter().copied().step_by(4).collect();
    let mut map = MapBuilder::<8>::new(meta(&Config::ethl()), storage).unwrap();
    for pose in at {
        let mut levels: [&[KeyPoint]; 6] = [&[]; 6];
        if points {
            levels[0] = &grid[..];
            levels[3] = &coarse[..];
        }
        map.push(&KeyframeView {
            camera_to_world: *pose,
            levels,
            raw: &[],
        })
        .unwrap();
    }
    map
}

/// A camera at `p` turned by `yaw` radians about the vertical axis.
fn yawed(p: [f32; 3], yaw: f32) -> Se3 {
    Se3::new(So3::exp(Vec3::new(0.0, yaw, 0.0)), Vec3::from_array(p))
}

#[test]
fn candidates_are_ranked_by_shared_view() {
    use core::f32::consts::PI;
    let half = PI / 2.0;
    // The live camera looks along -z. 0: 5 cm away, looking the other way (+z); 1: 0.25 m ahead, looking the live camera's way at the
    // same scene; 2: beside the live camera, turned 90 degrees away (looking along +x);
    // 3: looking -z from 0.9 m beside it (shares part of the view); 4: like 1, 0.5 m
    // ahead.
    let poses = [
        yawed([0.0, 0.0, 0.0], 0.0),
        yawed([0.0, 0.0, -0.2], PI),
        yawed([0.0, 0.0, 0.05], half),
        yawed([0.9, 0.0, 0.05], PI),
        yawed([0.0, 0.0, -0.45], PI),
    ];
    let mut storage = vec![KeyPoint::default(); 5 * 240];
    let map = keyframes_at(&mut storage, &poses, true);
    let live = yawed([0.0, 0.0, 0.05], PI);
    // A flat gray frame never tracks, so every candidate is tried, best first, and the
    // first one tried is reported.
    let gray = vec![128u8; W * H];
    let mut order = Vec::new();
    for n in 1..=4 {
        let mut reloc = relocalizer(&map, Config::ethl(), live).with_candidates(n);
        let r = reloc.track(Gray::U8(&gray)).unwrap();
        assert!(matches!(r.track.status, Status::Lost(_)));
        assert!(!r.track.stats.recovery);
        order.push((r.keyframe, r.attempts));
    }
    // Keyframes 1 and 4 share the whole view (ties go to the nearer, 1), 3 a part of it;
    // 0 and 2 share none and are never tried, whatever the candidate count.
    assert_eq!(
        order,
        [(Some(1), 1), (Some(1), 2), (Some(1), 3), (Some(1), 3)]
    );
    // Ranking by position alone would have picked keyframe 2 (at the live camera's
    // position, looking 90 degrees away) first, then 0 (5 cm away, looking back).
    let nearest = (0..poses.len())
        .min_by(|&a, &b| {
            let d = |i: usize| (poses[i].translation - live.translation).norm();
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    assert_eq!(nearest, 2);
    // A prediction that shares no view with any keyframe searches at once (from the
    // keyframes' own poses), and so do keyframes without points.
    for (points, from) in [
        (true, yawed([0.0, 0.0, 0.05], half / 2.0 + PI / 2.0)),
        (false, live),
    ] {
        let mut storage = vec![KeyPoint::default(); 5 * 240];
        let map = keyframes_at(&mut storage, &poses[..1], points);
        let mut reloc = relocalizer(&map, Config::ethl(), from);
        let r = reloc.track(Gray::U8(&gray)).unwrap();
        assert!(r.track.stats.recovery, "points {points}");
        assert_eq!(r.track.camera_to_world, from);
    }
}

#[test]
fn an_empty_map_is_lost_every_frame_and_keeps_predicting() {
    let cfg = Config::ethl();
    let map = MapBuilder::<1>::new(meta(&cfg), &mut []).unwrap();
    let start = path(0);
    let mut reloc = relocalizer(&map, cfg, start);
    let gray = vec![128u8; W * H];
    for _ in 0..3 {
        let r = reloc.track(Gray::U8(&gray)).unwrap();
        assert_eq!(r.track.status, Status::Lost(LostReason::EmptyKeyframe));
        assert_eq!((r.keyframe, r.attempts), (None, 0));
        assert_eq!(r.track.camera_to_world, start);
    }
    assert_eq!(reloc.stats().lost, 3);
}

#[test]
fn construction_and_frame_errors() {
    let cfg = Config::ethl();
    let mut storage = [KeyPoint::default(); 4];
    let mut map = MapBuilder::<2>::new(meta(&cfg), &mut storage).unwrap();
    let pts = [KeyPoint {
        p: [0.0, 0.0, 1.0],
        ..KeyPoint::default()
    }; 4];
    let mut levels: [&[KeyPoint]; 6] = [&[]; 6];
    levels[0] = &pts;
    map.push(&KeyframeView {
        camera_to_world: Se3::IDENTITY,
        levels,
        raw: &[],
    })
    .unwrap();
    let floats = || vec![0.0f32; Buffers::<(), ()>::f32_len(W, H, 4)];
    let mut three = cfg;
    three.levels = 3;
    let e = Relocalizer::new(
        &map,
        three,
        Buffers {
            floats: floats(),
            points: vec![KeyPoint::default(); 4],
        },
        Se3::IDENTITY,
    )
    .err();
    assert_eq!(e, Some(RelocError::LevelsMismatch { map: 4, config: 3 }));
    let e = Relocalizer::new(
        &map,
        cfg,
        Buffers {
            floats: floats(),
            points: vec![KeyPoint::default(); 3],
        },
        Se3::IDENTITY,
    )
    .err();
    assert!(matches!(
        e,
        Some(RelocError::Track(TrackError::BufferTooSmall {
            what: "keyframe point",
            needed: 4,
            given: 3
        }))
    ));
    let e = Relocalizer::new(
        &map,
        cfg,
        Buffers {
            floats: vec![0.0f32; 100],
            points: vec![KeyPoint::default(); 4],
        },
        Se3::IDENTITY,
    )
    .err();
    assert!(matches!(
        e,
        Some(RelocError::Track(TrackError::BufferTooSmall {
            what: "f32",
            ..
        }))
    ));
    let mut reloc = relocalizer(&map, cfg, Se3::IDENTITY);
    assert_eq!(
        reloc.track(Gray::U8(&[0u8; 10])).unwrap_err(),
        TrackError::FrameSize {
            what: "gray",
            expected: W * H,
            found: 10
        }
    );
    assert_eq!(reloc.stats().frames, 0);
}

/// Per-frame time of odometry and of relocalization on the same frames. Run with
/// `cargo test --release -p tracker-core reloc_frame_time -- --ignored --nocapture`.
#[test]
#[ignore = "timing; run in --release"]
fn reloc_frame_time() {
    use std::time::Instant;
    let t = teach();
    let cfg = Config::ethl();
    let depths: Vec<Vec<f32>> = (0..FRAMES).map(|i| render(&path(i)).1).collect();
    let view = parsed(t);
    let reps = 5;
    let mut vo_s = f64::INFINITY;
    let mut reloc_s = f64::INFINITY;
    for _ in 0..reps {
        let buf = Buffers {
            floats: vec![0.0; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
            points: vec![KeyPoint::default(); cfg.points_capacity()],
        };
        let mut vo = Tracker::new(cfg, camera(), W, H, buf).unwrap();
        vo.reset(path(0));
        let start = Instant::now();
        for (g, d) in t.gray.iter().zip(&depths) {
            vo.track(&Frame {
                gray: Gray::U8(g),
                depth: d,
            })
            .unwrap();
        }
        vo_s = vo_s.min(start.elapsed().as_secs_f64());
        let mut reloc = relocalizer(&view, cfg, path(0));
        let start = Instant::now();
        for g in &t.gray {
            reloc.track(Gray::U8(g)).unwrap();
        }
        reloc_s = reloc_s.min(start.elapsed().as_secs_f64());
    }
    std::println!(
        "{W}x{H}, {FRAMES} frames, best of {reps}: VO {:.3} ms/frame, relocalization {:.3} ms/frame",
        vo_s * 1e3 / FRAMES as f64,
        reloc_s * 1e3 / FRAMES as f64
    );
}

/// A map whose answers disagree with each other: huge point counts (their sums overflow
/// `usize`) or counts larger than what its loads write.
struct Lying<'a> {
    inner: MapView<'a>,
    huge: bool,
}

impl KeyframeMap for Lying<'_> {
    fn meta(&self) -> &MapMeta {
        self.inner.meta()
    }
    fn keyframe_count(&self) -> usize {
        self.inner.len()
    }
    fn keyframe_entry(&self, i: usize) -> Option<crate::map::KeyframeEntry> {
        let mut e = self.inner.keyframe(i)?;
        for c in &mut e.counts[..4] {
            *c = if self.huge {
                usize::MAX / 2
            } else {
                2 * *c + 1
            };
        }
        Some(e)
    }
    fn max_keyframe_points(&self) -> usize {
        self.inner.max_keyframe_points()
    }
    fn keyframe_point(&self, i: usize, j: usize) -> Option<KeyPoint> {
        self.inner.keyframe_point(i, j)
    }
    fn load_levels<'s>(
        &self,
        i: usize,
        first_level: usize,
        out: &'s mut [KeyPoint],
    ) -> Option<KeyframeView<'s>> {
        self.inner.load_levels(i, first_level, out)
    }
}

/// A [`Lying`] map with the trait's own `load_levels` (the one every map but `MapView`
/// uses).
struct DefaultLoad<'a, 'b>(&'a Lying<'b>);

impl KeyframeMap for DefaultLoad<'_, '_> {
    fn meta(&self) -> &MapMeta {
        self.0.meta()
    }
    fn keyframe_count(&self) -> usize {
        self.0.keyframe_count()
    }
    fn keyframe_entry(&self, i: usize) -> Option<crate::map::KeyframeEntry> {
        self.0.keyframe_entry(i)
    }
    fn max_keyframe_points(&self) -> usize {
        self.0.max_keyframe_points()
    }
    fn keyframe_point(&self, i: usize, j: usize) -> Option<KeyPoint> {
        self.0.keyframe_point(i, j)
    }
}

#[test]
fn a_map_whose_counts_lie_never_panics() {
    let t = teach();
    let cfg = Config::ethl();
    for huge in [true, false] {
        let map = Lying {
            inner: parsed(t),
            huge,
        };
        if huge {
            // The sum saturates instead of wrapping; the points are out of reach, so no
            // level can be loaded (the coarser ones start past `usize::MAX`).
            assert_eq!(map.keyframe_entry(0).unwrap().point_count(), usize::MAX);
            let mut out = vec![KeyPoint::default(); map.max_keyframe_points()];
            for first in 0..=crate::pyramid::MAX_LEVELS + 1 {
                let load = DefaultLoad(&map).load_levels(0, first, &mut out);
                assert!(load.is_none(), "from level {first}");
            }
        }
        let mut reloc = relocalizer(&map, cfg, path(0));
        for g in t.gray.iter().take(6) {
            let r = reloc.track(Gray::U8(g)).unwrap();
            assert!(r.track.camera_to_world.is_finite(), "huge {huge}");
        }
    }
}
