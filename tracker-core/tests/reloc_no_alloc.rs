//! Relocalization allocates nothing: a counting global allocator around every call of
//! `Relocalizer::track` (tracked, lost and recovering frames, keyframe switches), of
//! `MapView::parse` and of `MapBuilder::push`.
//!
//! This is its own test binary because the crate itself forbids `unsafe` (and a global
//! allocator needs it) and because the allocator would count the whole binary's work.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use tracker_core::map::{MapBuilder, MapMeta, MapView};
use tracker_core::vo::{Buffers, Config, Frame, Status, Tracker};
use tracker_core::{Gray, KeyPoint, PinholeCamera, Relocalizer, Se3, So3, Vec3};

// The crate's analytic room renderer, compiled into this test (it names its imports
// `crate::camera`, `crate::lie` and `crate::math`).
use tracker_core::{camera, lie, math};
#[allow(dead_code)]
#[path = "../src/test_util.rs"]
mod test_util;

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

struct Counting;

// SAFETY: every call is forwarded unchanged to the system allocator; the counter is a
// const-initialised thread-local without destructor, so touching it never allocates.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static COUNTING: Counting = Counting;

/// Runs `f` and returns its result with the number of allocations it made on this thread.
fn counted<T>(f: impl FnOnce() -> T) -> (T, usize) {
    let before = ALLOCATIONS.with(Cell::get);
    let out = f();
    (out, ALLOCATIONS.with(Cell::get) - before)
}

const W: usize = 160;
const H: usize = 120;

fn path(i: usize) -> Se3 {
    let s = i as f32 / 20.0;
    Se3::new(
        So3::exp(Vec3::new(0.05, 0.3 + 0.3 * libm::sinf(0.7 * s), 0.02)),
        Vec3::new(0.4 * libm::sinf(0.8 * s), 0.1, -1.0 + 0.3 * s),
    )
}

#[test]
fn relocalization_does_not_allocate() {
    // The counter works.
    let (v, n) = counted(|| vec![1u8; 10]);
    assert!(n >= 1 && v.len() == 10);

    let cfg = Config::ethl();
    let cam = PinholeCamera::new(130.0, 130.0, 79.5, 59.5);
    let meta = MapMeta {
        camera: cam,
        width: W,
        height: H,
        levels: cfg.levels,
        depth: cfg.depth,
    };
    let frames = 40;
    let mut gray = vec![vec![0u8; W * H]; frames];
    let mut depth = vec![vec![0.0f32; W * H]; frames];
    let mut g = vec![0.0f32; W * H];
    for i in 0..frames {
        test_util::render_room(&cam, &path(i), W, H, &mut g, &mut depth[i]);
        for (o, v) in gray[i].iter_mut().zip(test_util::to_u8(&g)) {
            *o = v;
        }
    }

    // Teach.
    let buf = Buffers {
        floats: vec![0.0; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    let mut vo = Tracker::new(cfg, cam, W, H, buf).unwrap();
    vo.reset(path(0));
    let mut storage = vec![KeyPoint::default(); 8 * cfg.points_capacity()];
    let mut map = MapBuilder::<8>::new(meta, &mut storage).unwrap();
    for i in 0..frames {
        let r = vo
            .track(&Frame {
                gray: Gray::U8(&gray[i]),
                depth: &depth[i],
            })
            .unwrap();
        if r.new_keyframe {
            let kf = vo.keyframe().unwrap();
            let (pushed, n) = counted(|| map.push(&kf));
            pushed.unwrap();
            assert_eq!(n, 0, "MapBuilder::push allocated");
        }
    }
    assert!(map.len() >= 2, "{} keyframes", map.len());
    let mut bytes = vec![0u8; map.serialized_len()];
    let (written, n) = counted(|| map.serialize(&mut bytes));
    written.unwrap();
    assert_eq!(n, 0, "serialize allocated");

    // Repeat.
    let (view, n) = counted(|| MapView::parse(&bytes, &meta));
    let view = view.unwrap();
    assert_eq!(n, 0, "MapView::parse allocated");
    let buf = Buffers {
        floats: vec![0.0; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); tracker_core::KeyframeMap::max_keyframe_points(&view)],
    };
    let mut reloc = Relocalizer::new(&view, cfg, buf, path(0)).unwrap();
    let black = vec![0u8; W * H];
    for (i, frame) in gray.iter().enumerate() {
        let input = if (20..23).contains(&i) { &black } else { frame };
        let (r, n) = counted(|| reloc.track(Gray::U8(input)));
        let r = r.unwrap();
        assert_eq!(n, 0, "Relocalizer::track allocated on frame {i}");
        assert_eq!(
            r.track.status == Status::Tracked,
            !(20..23).contains(&i),
            "frame {i}"
        );
    }
    let s = reloc.stats();
    assert!(s.recoveries == 1 && s.keyframe_switches >= 1, "{s:?}");
}
