//! Fuzzes the keyframe map parser, `tracker_core::map::MapView::parse`.
//!
//! The input is one flag byte, then the map file. Flag bit 0: recompute the file's three
//! CRC-32s first (`map::reseal`, from the counts in its header), so that mutations reach
//! the checks behind the checksums. The contract checked:
//!
//! * `map::read_meta` and `MapView::parse` agree: when the header is rejected, parse
//!   rejects the file with the same error, whatever sensor it expects;
//! * a map built for another sensor is `CameraMismatch` (or an earlier error);
//! * "parse once, then accessors cannot fail": for an accepted map, every keyframe entry,
//!   every keyframe's points (into scratch of `max_keyframe_points`), the meta and the
//!   counts are there and are what the checks promise, out-of-range indices and short
//!   scratch give `None`, and copying the map through a `MapBuilder` writes the same
//!   bytes back. Any panic is a bug.
#![no_main]

use libfuzzer_sys::fuzz_target;
use tracker_core::map::{read_meta, reseal, KeyframeMap, MapBuilder, MapError, MapView};
use tracker_core::pyramid::MAX_LEVELS;
use tracker_core::KeyPoint;

/// Keyframe table capacity of the copy: more than a map within libFuzzer's input sizes has.
const COPY_KEYFRAMES: usize = 512;

fuzz_target!(|data: &[u8]| {
    let Some((&flags, file)) = data.split_first() else {
        return;
    };
    let mut bytes = file.to_vec();
    if flags & 1 != 0 {
        reseal(&mut bytes);
    }
    let meta = match read_meta(&bytes) {
        Ok(m) => m,
        Err(e) => {
            // Any sensor will do: the header fails before it is compared.
            let mut any = tracker_core::map::MapMeta {
                camera: tracker_core::PinholeCamera::new(100.0, 100.0, 40.0, 30.0),
                width: 80,
                height: 60,
                levels: 2,
                depth: tracker_core::DepthSource::RGBD,
            };
            assert_eq!(MapView::parse(&bytes, &any).unwrap_err(), e);
            any.levels = 1;
            assert_eq!(MapView::parse(&bytes, &any).unwrap_err(), e);
            return;
        }
    };
    let mut other = meta;
    other.width += 8;
    assert!(matches!(
        MapView::parse(&bytes, &other),
        Err(MapError::CameraMismatch { .. })
    ));
    let Ok(view) = MapView::parse(&bytes, &meta) else {
        return;
    };
    walk(&view);
    copy_back(&view);
});

/// Every accessor of an accepted map, checked against what parse promises.
fn walk(view: &MapView<'_>) {
    let meta = *view.meta();
    assert_eq!(KeyframeMap::meta(view), &meta);
    assert_eq!(view.keyframe_count(), view.len());
    assert_eq!(view.is_empty(), view.keyframe(0).is_none());
    let max = view.max_keyframe_points();
    assert_eq!(KeyframeMap::max_keyframe_points(view), max);
    let mut scratch = vec![KeyPoint::default(); max];
    let (mut total, mut largest) = (0, None);
    for i in 0..view.len() {
        let e = view.keyframe(i).expect("keyframe in range");
        assert_eq!(view.keyframe_entry(i), Some(e));
        assert!(e.camera_to_world.is_finite());
        assert!(e.counts[meta.levels..].iter().all(|&c| c == 0));
        let n = e.point_count();
        assert!(n <= max);
        if n == max {
            largest = Some(i);
        }
        total += n;
        let kf = view
            .load_keyframe(i, &mut scratch)
            .expect("scratch of max_keyframe_points holds every keyframe");
        assert_eq!(kf.camera_to_world, e.camera_to_world);
        for l in 0..MAX_LEVELS {
            assert_eq!(kf.levels[l].len(), e.counts[l]);
        }
        assert_eq!(kf.raw.len(), e.raw);
        for p in kf.levels.iter().chain([&kf.raw]).flat_map(|l| l.iter()) {
            assert!(p.to_floats().iter().all(|v| v.is_finite()));
            assert!(p.p[2] > 0.0 && p.depth_sigma >= 0.0);
        }
        let again = KeyframeMap::load_keyframe(view, i, &mut scratch).expect("same keyframe");
        assert_eq!(again.point_count(), n);
        // Point by point and level by level, the same points (the raw image's last).
        let all: Vec<[u32; KeyPoint::FLOATS]> = again
            .levels
            .iter()
            .chain([&again.raw])
            .flat_map(|l| l.iter())
            .map(|p| p.to_floats().map(f32::to_bits))
            .collect();
        for (j, want) in all.iter().enumerate() {
            let p = view.keyframe_point(i, j).expect("point in range");
            assert_eq!(&p.to_floats().map(f32::to_bits), want);
        }
        assert!(view.keyframe_point(i, n).is_none());
        let mut coarse = vec![KeyPoint::default(); max];
        for first in 0..=MAX_LEVELS {
            let kf = view
                .load_levels(i, first, &mut coarse)
                .expect("scratch of max_keyframe_points holds every level range");
            let skip: usize = e.counts[..first].iter().sum();
            // The raw image's points come with level 0 only.
            let end = if first == 0 { n } else { n - e.raw };
            let got: Vec<_> = kf
                .levels
                .iter()
                .chain([&kf.raw])
                .flat_map(|l| l.iter())
                .map(|p| p.to_floats().map(f32::to_bits))
                .collect();
            assert_eq!(got, all[skip..end], "levels from {first}");
        }
    }
    assert_eq!(total, view.point_count());
    assert!(view.keyframe(view.len()).is_none());
    assert!(view.keyframe(usize::MAX).is_none());
    assert!(view.load_keyframe(view.len(), &mut scratch).is_none());
    assert!(view.keyframe_point(view.len(), 0).is_none());
    assert!(view.load_levels(view.len(), 0, &mut scratch).is_none());
    if let (Some(i), true) = (largest, max > 0) {
        assert!(view.load_keyframe(i, &mut scratch[..max - 1]).is_none());
    }
}

/// Copies the map keyframe by keyframe into a builder: the builder takes every keyframe
/// (it applies the same checks) and writes the very same bytes.
fn copy_back(view: &MapView<'_>) {
    if view.len() > COPY_KEYFRAMES {
        return;
    }
    let mut scratch = vec![KeyPoint::default(); view.max_keyframe_points()];
    let mut storage = vec![KeyPoint::default(); view.point_count()];
    let mut map =
        MapBuilder::<COPY_KEYFRAMES>::new(*view.meta(), &mut storage).expect("parsed meta");
    for i in 0..view.len() {
        let kf = view.load_keyframe(i, &mut scratch).expect("in range");
        map.push(&kf).expect("a parsed keyframe fits the builder");
    }
    let mut out = vec![0u8; map.serialized_len()];
    assert_eq!(map.serialize(&mut out), Ok(out.len()));
    if view.version() == tracker_core::map::FORMAT_VERSION {
        assert_eq!(out, view.bytes(), "round trip through MapBuilder");
    } else {
        // A version 1 file comes back as version 2: the same keyframes, a raw count more
        // a record.
        let again = MapView::parse(&out, view.meta()).expect("the builder's own file");
        assert_eq!(out.len(), view.bytes().len() + 4 * view.len());
        for i in 0..view.len() {
            assert_eq!(again.keyframe(i), view.keyframe(i));
        }
    }
}
