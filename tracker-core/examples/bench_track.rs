//! Per-frame tracking time on one core, at 256x192 and 640x480, on rendered frames of
//! the core's test room (`cargo run --release -p tracker-core --example bench_track --features test-util`).
//! Prints median and 90th-percentile times with the point counts and iterations per level.

use std::time::Instant;
use tracker_core::test_util::{render_room, to_u8};
use tracker_core::{Buffers, Config, Frame, Gray, KeyPoint, PinholeCamera, Status, Tracker};

use tracker_core::test_util::room_path as pose;

fn bench(w: usize, h: usize, frames: usize) {
    let f = 0.8125 * w as f32;
    let cam = PinholeCamera::new(f, f, (w as f32 - 1.0) / 2.0, (h as f32 - 1.0) / 2.0);
    let cfg = Config::ethl();
    let buf = Buffers {
        floats: vec![0.0f32; Buffers::<(), ()>::f32_len(w, h, cfg.levels)],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    let Ok(mut tracker) = Tracker::new(cfg, cam, w, h, buf) else {
        eprintln!("bench_track: {w}x{h} not supported");
        return;
    };
    let rendered: Vec<(Vec<u8>, Vec<f32>)> = (0..frames)
        .map(|i| {
            let mut g = vec![0.0f32; w * h];
            let mut d = vec![0.0f32; w * h];
            render_room(&cam, &pose(i), w, h, &mut g, &mut d);
            (to_u8(&g).collect(), d)
        })
        .collect();
    tracker.reset(pose(0));
    let mut times = Vec::new();
    let (mut points, mut iters, mut tracked) = (0u64, [0u64; 4], 0usize);
    for (g, d) in &rendered {
        let start = Instant::now();
        let r = tracker
            .track(&Frame {
                gray: Gray::U8(g),
                depth: d,
            })
            .expect("frame size");
        times.push(start.elapsed().as_secs_f64() * 1e3);
        tracked += (r.status == Status::Tracked) as usize;
        points += r.stats.levels[0].visible as u64;
        for (l, it) in iters.iter_mut().enumerate() {
            *it += r.stats.levels[l].iterations as u64;
        }
    }
    let n = times.len() - 1; // the first frame only builds the keyframe
    let mut t = times[1..].to_vec();
    t.sort_by(f64::total_cmp);
    println!(
        "{w}x{h}: median {:.3} ms, p90 {:.3} ms per frame over {n} frames ({tracked} tracked); {:.0} finest-level points; iterations per level {:?}",
        t[t.len() / 2],
        t[t.len() * 9 / 10],
        points as f64 / n as f64,
        iters.map(|v| (v as f64 / n as f64 * 10.0).round() / 10.0)
    );
}

fn main() {
    bench(256, 192, 120);
    bench(640, 480, 60);
}
