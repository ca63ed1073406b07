//! The refinement on the raw image ([`Config::refine`]) on rendered frames of the test
//! room: the tracking image stands in for a CAT's output with a view-dependent error, the
//! raw image is the render itself.

use crate::map::{MapBuilder, MapView};
use crate::pyramid::Gray;
use crate::reloc::{RelocResult, Relocalizer};
use crate::reloc_tests::{camera, meta, pose_error, render, H, W};
use crate::test_util::room_path;
use crate::vo::{Buffers, Config, Frame, Status, TrackError, TrackResult, Tracker};
use crate::KeyPoint;
use std::vec;
use std::vec::Vec;

fn tracker(cfg: Config) -> Tracker<Vec<f32>, Vec<KeyPoint>> {
    let buf = Buffers {
        floats: vec![0.0; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); Buffers::<(), ()>::points_len(&cfg)],
    };
    let mut t = Tracker::new(cfg, camera(), W, H, buf).unwrap();
    t.reset(room_path(0));
    t
}

fn refining() -> Config {
    let mut c = Config::ethl();
    c.refine = true;
    c
}

/// The raw render and the tracking image of frame `i`: the raw image times a gain that
/// rises from 0.9 at the left edge to 1.1 at the right one, fixed in the image (not
/// in the scene, as a CAT's error is a function of the view), so it breaks brightness
/// constancy as the camera moves.
fn frame(i: usize) -> (Vec<u8>, Vec<u8>, Vec<f32>) {
    let (raw, depth) = render(&room_path(i));
    let seen = raw
        .iter()
        .enumerate()
        .map(|(k, &v)| {
            let gain = 0.9 + 0.2 * (k % W) as f32 / (W - 1) as f32;
            (v as f32 * gain).round().min(254.0) as u8
        })
        .collect();
    (raw, seen, depth)
}

/// Tracks frames `0..n` on their tracking images, refined on the raw ones when
/// `with_raw` (a raw image changed by `alter` first).
fn run(
    cfg: Config,
    n: usize,
    with_raw: bool,
    alter: impl Fn(usize, &mut [u8]),
) -> Vec<TrackResult> {
    let mut t = tracker(cfg);
    (0..n)
        .map(|i| {
            let (mut raw, seen, depth) = frame(i);
            alter(i, &mut raw);
            let f = Frame {
                gray: Gray::U8(&seen),
                depth: &depth,
            };
            if with_raw {
                t.track_refined(&f, Gray::U8(&raw)).unwrap()
            } else {
                t.track(&f).unwrap()
            }
        })
        .collect()
}

fn final_error(results: &[TrackResult]) -> f32 {
    let last = results.len() - 1;
    pose_error(&results[last].camera_to_world, &room_path(last)).0
}

#[test]
fn refinement_on_the_raw_image_removes_a_view_dependent_error() {
    let n = 60;
    let biased = run(refining(), n, false, |_, _| {});
    let refined = run(refining(), n, true, |_, _| {});
    // The raw images tracked as they are: what the refinement can at best reach.
    let raw = track_all(Config::ethl(), n, None);
    let (e_biased, e_refined, e_raw) = (
        final_error(&biased),
        final_error(&refined),
        final_error(&raw),
    );
    let count = refined.iter().filter(|r| r.stats.refined).count();
    std::println!(
        "after {n} frames: {e_biased:.4} m on the tracking image, {e_refined:.4} m refined ({count} refined), {e_raw:.4} m on the raw images"
    );
    assert!(biased.iter().all(|r| !r.stats.refined));
    assert!(count >= n - 2, "{count} of {n} frames refined");
    assert!(
        e_refined < 0.2 * e_biased && e_refined < 2.0 * e_raw + 1e-3,
        "refined {e_refined} m, tracking image alone {e_biased} m, raw images {e_raw} m"
    );
}

#[test]
fn a_raw_image_the_affine_model_cannot_explain_is_not_refined_on() {
    // A bright patch over a fifth of the raw image from frame 1 on (a lamp the CAT's
    // output does not show): the raw image's inlier ratio falls below the bar, so every
    // pose is the tracking image's, bit for bit.
    let patch = |i: usize, raw: &mut [u8]| {
        if i > 0 {
            for y in 20..80 {
                for v in &mut raw[y * W + 40..y * W + 100] {
                    *v = v.saturating_add(90);
                }
            }
        }
    };
    let n = 12;
    let refined = run(refining(), n, true, patch);
    let plain = run(refining(), n, false, |_, _| {});
    assert!(refined.iter().all(|r| !r.stats.refined));
    for (a, b) in refined.iter().zip(&plain) {
        assert_eq!(a.camera_to_world, b.camera_to_world);
        assert_eq!(a.status, b.status);
    }
}

#[test]
fn without_refine_the_raw_image_is_not_used() {
    let n = 8;
    let with_raw = run(Config::ethl(), n, true, |_, _| {});
    let without = run(Config::ethl(), n, false, |_, _| {});
    assert_eq!(with_raw, without);
}

#[test]
fn refinement_storage_and_raw_size_are_checked() {
    let cfg = refining();
    assert_eq!(
        Buffers::<(), ()>::points_len(&cfg),
        cfg.points_capacity() + cfg.select.max_points[0]
    );
    let few = Buffers {
        floats: vec![0.0f32; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    assert!(matches!(
        Tracker::new(cfg, camera(), W, H, few),
        Err(TrackError::BufferTooSmall {
            what: "keyframe point",
            ..
        })
    ));
    let mut t = tracker(cfg);
    let (raw, seen, depth) = frame(0);
    let f = Frame {
        gray: Gray::U8(&seen),
        depth: &depth,
    };
    assert!(matches!(
        t.track_refined(&f, Gray::U8(&raw[..W])),
        Err(TrackError::FrameSize {
            what: "raw gray",
            ..
        })
    ));
    let r = t.track_refined(&f, Gray::U8(&raw)).unwrap();
    assert_eq!(r.camera_to_world, room_path(0));
}

/// The map file of a teach pass over frames `0..n` of the path on the tracking images,
/// refined on the raw ones under `cfg.refine` (so that the keyframes keep raw-image
/// points). The keyframes are stored at their true poses (a surveyed map), so that the
/// repeat pass's error is its own.
fn teach(cfg: Config, n: usize) -> std::vec::Vec<u8> {
    let mut t = tracker(cfg);
    let mut storage = vec![KeyPoint::default(); 32 * Buffers::<(), ()>::points_len(&cfg)];
    let mut map = MapBuilder::<32>::new(meta(&cfg), &mut storage).unwrap();
    for i in 0..n {
        let (raw, seen, depth) = frame(i);
        let f = Frame {
            gray: Gray::U8(&seen),
            depth: &depth,
        };
        let r = t.track_refined(&f, Gray::U8(&raw)).unwrap();
        assert_eq!(r.status, Status::Tracked, "teach frame {i}");
        if r.new_keyframe || i == 0 {
            // The keyframe is frame i.
            map.push(&crate::KeyframeView {
                camera_to_world: room_path(i),
                ..t.keyframe().unwrap()
            })
            .unwrap();
        }
    }
    let mut bytes = vec![0u8; map.serialized_len()];
    map.serialize(&mut bytes).unwrap();
    bytes
}

/// Relocalizes frames `0..n` of the path against `map` on their tracking images, refined
/// on the raw ones when `with_raw` (each raw value `v` seen as `light(v)`).
fn repeat_lit(
    map: &[u8],
    cfg: Config,
    n: usize,
    with_raw: bool,
    light: impl Fn(u8) -> u8,
) -> Vec<RelocResult> {
    let view = MapView::parse(map, &meta(&cfg)).unwrap();
    let buf = Buffers {
        floats: vec![0.0; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); view.max_keyframe_points()],
    };
    let mut r = Relocalizer::new(&view, cfg, buf, room_path(0)).unwrap();
    (0..n)
        .map(|i| {
            let (raw, seen, _) = frame(i);
            let raw: Vec<u8> = raw.into_iter().map(&light).collect();
            if with_raw {
                r.track_refined(Gray::U8(&seen), Gray::U8(&raw)).unwrap()
            } else {
                r.track(Gray::U8(&seen)).unwrap()
            }
        })
        .collect()
}

/// [`repeat_lit`] in the map's light.
fn repeat(map: &[u8], cfg: Config, n: usize, with_raw: bool) -> Vec<RelocResult> {
    repeat_lit(map, cfg, n, with_raw, |v| v)
}

/// Mean translation error (m) of the poses against the path.
fn mean_error(results: &[RelocResult]) -> f32 {
    let sum: f32 = results
        .iter()
        .enumerate()
        .map(|(i, r)| pose_error(&r.track.camera_to_world, &room_path(i)).0)
        .sum();
    sum / results.len() as f32
}

#[test]
fn relocalization_refines_on_the_maps_raw_points() {
    let n = 40;
    let map = teach(refining(), n);
    assert!(MapView::parse(&map, &meta(&refining()))
        .unwrap()
        .keyframe(0)
        .is_some_and(|e| e.raw > 0));
    let biased = repeat(&map, refining(), n, false);
    let refined = repeat(&map, refining(), n, true);
    let (e_biased, e_refined) = (mean_error(&biased), mean_error(&refined));

    let count = refined.iter().filter(|r| r.track.stats.refined).count();
    std::println!(
        "relocalization over {n} frames: mean error {e_biased:.4} m on the tracking image, {e_refined:.4} m refined ({count} refined)"
    );
    assert!(biased.iter().all(|r| r.track.status == Status::Tracked));
    assert!(refined.iter().all(|r| r.track.status == Status::Tracked));
    assert!(biased.iter().all(|r| !r.track.stats.refined));
    assert!(count >= n - 2, "{count} of {n} frames refined");
    assert!(
        e_refined < 0.3 * e_biased,
        "refined {e_refined} m, tracking image alone {e_biased} m"
    );
    // The repeat run's camera darker than the teach run's (gain 0.6, bias 10 levels):
    // the refinement fits the change though the preset tracks without the affine model.
    assert!(!refining().align.affine);
    let dark = repeat_lit(&map, refining(), n, true, |v| (0.6 * v as f32 + 10.0) as u8);
    let e_dark = mean_error(&dark);
    let count = dark.iter().filter(|r| r.track.stats.refined).count();
    std::println!("the same, darker: mean error {e_dark:.4} m ({count} refined)");
    assert!(count >= n - 2, "{count} of {n} darker frames refined");
    assert!(e_dark < 0.3 * e_biased, "darker: {e_dark} m");
}

#[test]
fn relocalization_is_not_refined_on_a_raw_image_unlike_the_map() {
    // A lamp over a fifth of the repeat run's raw images, which the tracking images do
    // not show: the raw image meets the map's points too poorly, so no pose is refined
    // and every pose is the tracking image's, bit for bit.
    let n = 12;
    let map = teach(refining(), n);
    let view = MapView::parse(&map, &meta(&refining())).unwrap();
    let buf = Buffers {
        floats: vec![0.0; Buffers::<(), ()>::f32_len(W, H, refining().levels)],
        points: vec![KeyPoint::default(); view.max_keyframe_points()],
    };
    let mut r = Relocalizer::new(&view, refining(), buf, room_path(0)).unwrap();
    let lit: Vec<RelocResult> = (0..n)
        .map(|i| {
            let (mut raw, seen, _) = frame(i);
            for y in 20..80 {
                for v in &mut raw[y * W + 40..y * W + 100] {
                    *v = v.saturating_add(90);
                }
            }
            r.track_refined(Gray::U8(&seen), Gray::U8(&raw)).unwrap()
        })
        .collect();
    assert!(lit.iter().all(|r| !r.track.stats.refined));
    // (The work differs: the refusals' alignments are counted.)
    for (a, b) in lit.iter().zip(&repeat(&map, refining(), n, false)) {
        assert_eq!(
            (a.track.camera_to_world, a.track.status, a.keyframe),
            (b.track.camera_to_world, b.track.status, b.keyframe)
        );
    }
}

#[test]
fn a_map_without_raw_points_is_not_refined_on() {
    // Taught without refinement: the keyframes have no raw-image points, so a
    // refining relocalizer gives the unrefined poses bit for bit.
    let n = 12;
    let map = teach(Config::ethl(), n);
    let refined = repeat(&map, refining(), n, true);
    let plain = repeat(&map, refining(), n, false);
    assert_eq!(refined, plain);
    // And a relocalizer without `refine` ignores the raw image against a map with them.
    let map = teach(refining(), n);
    assert_eq!(
        repeat(&map, Config::ethl(), n, true),
        repeat(&map, Config::ethl(), n, false)
    );
}

#[test]
fn relocalization_checks_the_raw_size() {
    let cfg = refining();
    let map = teach(cfg, 2);
    let view = MapView::parse(&map, &meta(&cfg)).unwrap();
    let buf = Buffers {
        floats: vec![0.0; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); view.max_keyframe_points()],
    };
    let mut r = Relocalizer::new(&view, cfg, buf, room_path(0)).unwrap();
    let (raw, seen, _) = frame(0);
    assert!(matches!(
        r.track_refined(Gray::U8(&seen), Gray::U8(&raw[1..])),
        Err(TrackError::FrameSize {
            what: "raw gray",
            ..
        })
    ));
    assert_eq!(r.stats().frames, 0);
}

/// A tracking image made from a frame's index and its raw render.
type MakeTracking<'a> = &'a dyn Fn(usize, &[u8]) -> Vec<u8>;

/// Frames `0..n` tracked on the raw renders alone (`tracking` None) or on tracking images
/// made by `tracking` from the raw one and the frame index, refined on the raw ones under
/// `cfg.refine`; every frame must be tracked.
fn track_all(cfg: Config, n: usize, tracking: Option<MakeTracking<'_>>) -> Vec<TrackResult> {
    let mut t = tracker(cfg);
    (0..n)
        .map(|i| {
            let (raw, _, depth) = frame(i);
            let r = match tracking {
                None => t.track(&Frame {
                    gray: Gray::U8(&raw),
                    depth: &depth,
                }),
                Some(make) => {
                    let seen = make(i, &raw);
                    let f = Frame {
                        gray: Gray::U8(&seen),
                        depth: &depth,
                    };
                    t.track_refined(&f, Gray::U8(&raw))
                }
            }
            .unwrap();
            assert_eq!(r.status, Status::Tracked, "frame {i}");
            r
        })
        .collect()
}

/// The keyframes of `results`, their lowest inlier ratio after the first frame and the
/// last pose's error.
fn keyframes(results: &[TrackResult]) -> (Vec<usize>, f32, f32) {
    let kf = (0..results.len())
        .filter(|&i| results[i].new_keyframe)
        .collect();
    let low = results[1..]
        .iter()
        .map(|r| r.stats.inlier_ratio)
        .fold(1.0, f32::min);
    (kf, low, final_error(results))
}

/// Tracking images made from the raw ones with noise of their own in every frame (+-`amp`
/// levels): a CAT's output that is not the same picture of the scene from one view to
/// the next.
fn noisy(amp: f32) -> impl Fn(usize, &[u8]) -> Vec<u8> {
    move |i, raw| {
        raw.iter()
            .enumerate()
            .map(|(k, &v)| {
                let h = ((k + 7919 * i) as u32).wrapping_mul(2_654_435_761) >> 16;
                let noise = (h & 0xff) as f32 / 255.0 * 2.0 - 1.0;
                (v as f32 + amp * noise).round().clamp(1.0, 254.0) as u8
            })
            .collect()
    }
}

#[test]
fn keyframes_follow_the_raw_image_where_it_meets_the_keyframe() {
    // With +-22 levels of noise the tracking images' inlier ratio against the keyframe
    // falls to 0.57-0.58, under the keyframe bar (0.6) but above the margin (0.55,
    // halfway to the tracking bar), while the raw images meet the keyframe nearly
    // everywhere: the refined poses' keyframes are made where the raw images' own
    // tracker makes them (the motion tests), not on the tracking images' ratio.
    let n = 90;
    let (on_raw, _, e_raw) = keyframes(&track_all(Config::ethl(), n, None));
    let (alone, low, e_alone) = keyframes(&track_all(Config::ethl(), n, Some(&noisy(22.0))));
    let (refined, low_refined, e_refined) =
        keyframes(&track_all(refining(), n, Some(&noisy(22.0))));
    std::println!(
        "keyframes on the raw images {on_raw:?} ({e_raw:.4} m), on the tracking images {alone:?} ({e_alone:.4} m, lowest inlier ratio {low:.3}), refined {refined:?} ({e_refined:.4} m, {low_refined:.3})"
    );
    assert!(
        low < 0.6 && (0.55..0.6).contains(&low_refined),
        "{low} {low_refined}"
    );
    assert!(
        alone.len() >= on_raw.len() + 2,
        "{alone:?} against {on_raw:?}"
    );
    assert_eq!(refined, on_raw);
    assert!(
        e_refined < 0.6 * e_alone,
        "refined {e_refined} m, alone {e_alone} m"
    );
    // With +-28 levels the ratio falls below the margin on some frames: each of them
    // refreshes the keyframe for the tracking image's sake, refined or not.
    let results = track_all(refining(), n, Some(&noisy(28.0)));
    let below: Vec<&TrackResult> = results[1..]
        .iter()
        .filter(|r| !r.stats.dip && r.stats.inlier_ratio < 0.55)
        .collect();
    assert!(below.len() >= 3, "{} frames below the margin", below.len());
    assert!(below.iter().all(|r| r.stats.refined && r.new_keyframe));
}
