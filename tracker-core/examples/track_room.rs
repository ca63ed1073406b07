//! Tracks a rendered sequence of the core's test room and prints every pose as the raw
//! bits of its `f32` values, so runs on different targets can be compared bit for bit
//! (`scripts/test-all.sh` runs it natively and under `qemu-aarch64`):
//! `cargo run --example track_room --features test-util`. Frames 20 to 22 are black, so
//! the masked pyramid, the lost frames and the recovery search are compared too.

use tracker_core::test_util::render_room;
use tracker_core::{Buffers, Config, Frame, Gray, KeyPoint, PinholeCamera, Tracker};

fn main() {
    let (w, h) = (160, 120);
    let cam = PinholeCamera::new(130.0, 130.0, 79.5, 59.5);
    let cfg = Config::ethl();
    let buf = Buffers {
        floats: vec![0.0f32; Buffers::<(), ()>::f32_len(w, h, cfg.levels)],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    let mut tracker = match Tracker::new(cfg, cam, w, h, buf) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("track_room: {e}");
            std::process::exit(1);
        }
    };
    let pose = tracker_core::test_util::room_path;
    tracker.reset(pose(0));
    let mut gray = vec![0.0f32; w * h];
    let mut depth = vec![0.0f32; w * h];
    for i in 0..40 {
        render_room(&cam, &pose(i), w, h, &mut gray, &mut depth);
        if (20..23).contains(&i) {
            gray.fill(0.0);
        }
        let g8: Vec<u8> = tracker_core::test_util::to_u8(&gray).collect();
        let r = match tracker.track(&Frame {
            gray: Gray::U8(&g8),
            depth: &depth,
        }) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("track_room: frame {i}: {e}");
                std::process::exit(1);
            }
        };
        let m = &r.camera_to_world.rotation.matrix.0;
        let t = r.camera_to_world.translation;
        let bits: Vec<String> = m
            .iter()
            .flatten()
            .chain([t.x, t.y, t.z].iter())
            .map(|v| format!("{:08x}", v.to_bits()))
            .collect();
        println!("{i} {:?} {}", r.status, bits.join(" "));
    }
}
