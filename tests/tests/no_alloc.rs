//! Proves that `Tracker::track` allocates nothing after construction: a counting global
//! allocator wraps the system one, and a whole rendered sequence (with a few black frames:
//! lost frames and the recovery search) is tracked while counting.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use tracker_core::test_util::{render_room, to_u8};
use tracker_core::{
    Buffers, Config, Frame, Gray, KeyPoint, PinholeCamera, Se3, So3, Status, Tracker, Vec3,
};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::SeqCst) {
            ALLOCATIONS.fetch_add(1, Ordering::SeqCst);
        }
        // SAFETY: forwarding the caller's layout to the system allocator unchanged.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

/// Black frames, so that lost frames and the recovery search are counted too.
const BLACKOUT: core::ops::Range<usize> = 12..15;

#[test]
fn track_allocates_nothing() {
    let (w, h) = (160, 120);
    let cam = PinholeCamera::new(130.0, 130.0, 79.5, 59.5);
    for affine in [false, true] {
        let mut cfg = Config::ethl();
        cfg.align.affine = affine;
        let buf = Buffers {
            floats: vec![0.0f32; Buffers::<(), ()>::f32_len(w, h, cfg.levels)],
            points: vec![KeyPoint::default(); cfg.points_capacity()],
        };
        let mut tracker = Tracker::new(cfg, cam, w, h, buf).unwrap();
        // Render everything first: only `track` runs while counting.
        let frames: Vec<(Vec<u8>, Vec<f32>)> = (0..25)
            .map(|i| {
                let pose = Se3::new(
                    So3::exp(Vec3::new(0.0, 0.01 * i as f32, 0.0)),
                    Vec3::new(0.01 * i as f32, 0.0, -1.0),
                );
                let mut g = vec![0.0f32; w * h];
                let mut d = vec![0.0f32; w * h];
                render_room(&cam, &pose, w, h, &mut g, &mut d);
                if BLACKOUT.contains(&i) {
                    g.fill(0.0);
                }
                (to_u8(&g).collect(), d)
            })
            .collect();
        let mut statuses = Vec::with_capacity(frames.len());
        ALLOCATIONS.store(0, Ordering::SeqCst);
        COUNTING.store(true, Ordering::SeqCst);
        for (g, d) in &frames {
            let r = tracker.track(&Frame {
                gray: Gray::U8(g),
                depth: d,
            });
            statuses.push(r.map(|r| r.status));
        }
        COUNTING.store(false, Ordering::SeqCst);
        assert_eq!(
            ALLOCATIONS.load(Ordering::SeqCst),
            0,
            "track allocated (affine: {affine})"
        );
        // Black frames are lost (and run the recovery search), the rest tracked.
        for (i, s) in statuses.iter().enumerate() {
            assert_eq!(
                *s == Ok(Status::Tracked),
                !BLACKOUT.contains(&i),
                "frame {i}: {statuses:?}"
            );
        }
    }
}
