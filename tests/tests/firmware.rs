//! The firmware runs the same tracker as the host: build it, run it in QEMU
//! (`mps2-an500`, Cortex-M7, `-icount shift=0`) on a rendered sequence streamed over
//! semihosting, and compare every pose bit for bit with the host's. Also reports the
//! per-frame cost, and checks that a corrupt stream is reported and halts cleanly.
//!
//! Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` target (the README test command
//! installs both). Without them the test says it is skipped, unless `CAT_REQUIRE_QEMU=1`
//! (set by `scripts/test-all.sh`) makes that a failure.

use std::path::{Path, PathBuf};
use std::process::Command;
use tracker_core::test_util::{render_room, to_u8};
use tracker_core::{
    Buffers, Config, Frame, Gray, KeyPoint, PinholeCamera, Se3, So3, Status, Tracker, Vec3,
};

const W: usize = 160;
const H: usize = 120;

fn workspace() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the workspace")
        .to_path_buf()
}

fn available() -> bool {
    let qemu = Command::new("qemu-system-arm")
        .arg("--version")
        .output()
        .is_ok();
    if !qemu {
        if std::env::var("CAT_REQUIRE_QEMU").as_deref() == Ok("1") {
            panic!("qemu-system-arm is required (CAT_REQUIRE_QEMU=1) but not installed");
        }
        println!("skipped: qemu-system-arm not installed (scripts/test-all.sh installs it)");
    }
    qemu
}

fn build_firmware() -> PathBuf {
    let dir = workspace().join("firmware");
    let status = Command::new(env!("CARGO"))
        .args(["build", "--release", "--quiet"])
        .current_dir(&dir)
        .status()
        .expect("cargo runs");
    assert!(status.success(), "firmware build failed");
    workspace().join("target/thumbv7em-none-eabihf/release/firmware")
}

fn run_qemu(elf: &Path, cwd: &Path) -> (bool, String) {
    let out = Command::new("timeout")
        .args([
            "300",
            "qemu-system-arm",
            "-machine",
            "mps2-an500",
            "-cpu",
            "cortex-m7",
            "-icount",
            "shift=0",
        ])
        .args([
            "-nographic",
            "-semihosting-config",
            "enable=on,target=native",
            "-kernel",
        ])
        .arg(elf)
        .current_dir(cwd)
        .output()
        .expect("qemu runs");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).into_owned(),
    )
}

fn pose(i: usize) -> Se3 {
    let s = i as f32 / 30.0;
    Se3::new(
        So3::exp(Vec3::new(
            0.1 * libm_sin(s),
            0.3 + 0.4 * libm_sin(0.7 * s),
            0.0,
        )),
        Vec3::new(
            0.5 * libm_sin(0.8 * s),
            0.2 * libm_sin(1.3 * s),
            -1.0 + 0.3 * s,
        ),
    )
}

fn libm_sin(x: f32) -> f32 {
    // The renderer only needs a smooth path; any sine works as long as host and stream agree.
    x.sin()
}

#[test]
fn firmware_poses_are_bit_identical_to_the_host() {
    if !available() {
        return;
    }
    let cam = PinholeCamera::new(130.0, 130.0, 79.5, 59.5);
    let frames: Vec<(Vec<u8>, Vec<f32>)> = (0..12)
        .map(|i| {
            let mut g = vec![0.0f32; W * H];
            let mut d = vec![0.0f32; W * H];
            render_room(&cam, &pose(i), W, H, &mut g, &mut d);
            (to_u8(&g).collect(), d)
        })
        .collect();
    // The host run: the same configuration as the firmware.
    let cfg = Config::embedded();
    let buf = Buffers {
        floats: vec![0.0f32; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    let mut tracker = Tracker::new(cfg, cam, W, H, buf).unwrap();
    tracker.reset(pose(0));
    let mut expected = Vec::new();
    for (i, (g, d)) in frames.iter().enumerate() {
        let r = tracker
            .track(&Frame {
                gray: Gray::U8(g),
                depth: d,
            })
            .unwrap();
        let m = &r.camera_to_world.rotation.matrix.0;
        let t = r.camera_to_world.translation;
        let words: Vec<String> = m
            .iter()
            .flatten()
            .chain([t.x, t.y, t.z].iter())
            .map(|v| format!("{:08x}", v.to_bits()))
            .collect();
        let status = if r.status == Status::Tracked {
            "tracked"
        } else {
            "lost"
        };
        expected.push(format!("pose {i} {status} {}", words.join(" ")));
    }
    let dir = std::env::temp_dir().join(format!("cat-fw-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let refs: Vec<(&[u8], &[f32])> = frames
        .iter()
        .map(|(g, d)| (g.as_slice(), d.as_slice()))
        .collect();
    let bytes = host_sim::stream::encode(W, H, &cam, &pose(0), &refs).unwrap();
    host_sim::stream::write(&dir.join("frames.bin"), &bytes).unwrap();

    let elf = build_firmware();
    let (ok, out) = run_qemu(&elf, &dir);
    assert!(ok, "firmware failed:\n{out}");
    let got: Vec<&str> = out.lines().filter(|l| l.starts_with("pose ")).collect();
    assert_eq!(got.len(), expected.len(), "{out}");
    for (g, e) in got.iter().zip(&expected) {
        assert_eq!(g, e, "firmware and host disagree");
    }
    assert!(
        expected.iter().all(|l| l.contains(" tracked ")),
        "{expected:?}"
    );
    let ticks: Vec<u64> = out
        .lines()
        .filter_map(|l| l.strip_prefix("ticks "))
        .filter_map(|l| l.split_whitespace().nth(1)?.parse().ok())
        .collect();
    let mut sorted = ticks[1..].to_vec();
    sorted.sort_unstable();
    // Instructions per SysTick count, from the firmware's calibration loop.
    let cal: Vec<f64> = out
        .lines()
        .find_map(|l| l.strip_prefix("calibrate "))
        .map(|l| {
            l.split_whitespace()
                .filter_map(|w| w.parse().ok())
                .collect()
        })
        .unwrap_or_default();
    assert_eq!(cal.len(), 2, "no calibration line:\n{out}");
    let per_tick = cal[0] / cal[1];
    let median = sorted[sorted.len() / 2] as f64 * per_tick;
    let max = sorted[sorted.len() - 1] as f64 * per_tick;
    println!(
        "firmware {W}x{H}: {} poses bit-identical to the host; tracking per frame: median {:.2} M instructions, max {:.2} M \
         ({:.1} frames/s at 480 MHz and 1 instruction/cycle)",
        got.len(),
        median / 1e6,
        max / 1e6,
        480e6 / median
    );

    // A corrupt stream is reported and halts with a failure code.
    let mut bad = bytes.clone();
    bad[0] ^= 0xff;
    host_sim::stream::write(&dir.join("frames.bin"), &bad).unwrap();
    let (ok, out) = run_qemu(&elf, &dir);
    assert!(!ok && out.contains("frames.bin: bad magic"), "{out}");
    host_sim::stream::write(&dir.join("frames.bin"), &bytes[..bytes.len() - 100]).unwrap();
    let (ok, out) = run_qemu(&elf, &dir);
    assert!(!ok && out.contains("truncated frame data"), "{out}");
    std::fs::remove_file(dir.join("frames.bin")).unwrap();
    let (ok, out) = run_qemu(&elf, &dir);
    assert!(!ok && out.contains("cannot open frames.bin"), "{out}");
    std::fs::remove_dir_all(&dir).unwrap();
}
