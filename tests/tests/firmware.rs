//! The firmware runs the same CAT and tracker as the host. Each check builds the firmware
//! (board `qemu-mps2-an500`), runs it in QEMU (`mps2-an500`, Cortex-M7, `-icount shift=0`)
//! on frames streamed over semihosting, decodes its defmt log (`defmt-decoder`, with the
//! ELF's symbol table) and compares with the host on the same frames: CAT outputs byte for
//! byte (CRC-32), poses bit for bit. It also reports the per-frame cost and checks that a
//! corrupt stream, model blob or map, and a panic, are reported as errors and halt with a
//! failure status.
//!
//! Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` target (the README test command
//! installs both). Without them the test says it is skipped, unless `CAT_REQUIRE_QEMU=1`
//! (set by `scripts/test-all.sh`) makes that a failure.

use host_sim::stream::{encode, write, MODE_CAT, MODE_RELOC};
use tests::firmware::{build as build_firmware, instructions_per_tick, run_qemu, Log};
use tests::qemu::available;
use tests::scene::{build_map, cat_outputs, micro_cat, pose_line, static_and_global, H, W};
use tests::workspace;
use tracker_core::test_util::{render_room, room_path as room_pose, to_u8};
use tracker_core::{Buffers, Config, Frame, Gray, KeyPoint, PinholeCamera, Status, Tracker};

/// Median (over frames after the first) of the CAT and tracking instruction counts.
fn costs(out: &Log) -> (f64, f64) {
    let per_tick = instructions_per_tick(out);
    let mut cat = Vec::new();
    let mut track = Vec::new();
    for l in out.info("ticks ").iter().skip(1) {
        let v: Vec<f64> = l
            .split_whitespace()
            .skip(2)
            .filter_map(|w| w.parse().ok())
            .collect();
        cat.push(v[0] * per_tick);
        track.push(v[1] * per_tick);
    }
    let median = |mut v: Vec<f64>| {
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    (median(cat), median(track))
}

fn host_tracker(cam: PinholeCamera) -> Tracker<Vec<f32>, Vec<KeyPoint>> {
    let cfg = Config::embedded();
    let buf = Buffers {
        floats: vec![0.0f32; Buffers::<(), ()>::f32_len(W, H, cfg.levels)],
        points: vec![KeyPoint::default(); cfg.points_capacity()],
    };
    Tracker::new(cfg, cam, W, H, buf).unwrap()
}

#[test]
fn firmware_matches_the_host_bit_for_bit() {
    if !available() {
        return;
    }
    let tmp = std::env::temp_dir().join(format!("cat-fw-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let elf = build_firmware(None, None, false);

    // 1. VO without the CAT on the analytic test room.
    let f = 0.8125 * W as f32;
    let cam = PinholeCamera::new(f, f, (W as f32 - 1.0) / 2.0, (H as f32 - 1.0) / 2.0);
    let frames: Vec<(Vec<u8>, Vec<f32>)> = (0..12)
        .map(|i| {
            let mut g = vec![0.0f32; W * H];
            let mut d = vec![0.0f32; W * H];
            render_room(&cam, &room_pose(i), W, H, &mut g, &mut d);
            (to_u8(&g).collect(), d)
        })
        .collect();
    let mut tracker = host_tracker(cam);
    tracker.reset(room_pose(0));
    let expected: Vec<String> = frames
        .iter()
        .enumerate()
        .map(|(i, (g, d))| {
            pose_line(
                i,
                &tracker
                    .track(&Frame {
                        gray: Gray::U8(g),
                        depth: d,
                    })
                    .unwrap(),
            )
        })
        .collect();
    let refs: Vec<(&[u8], &[f32])> = frames
        .iter()
        .map(|(g, d)| (g.as_slice(), d.as_slice()))
        .collect();
    let bytes = encode(W, H, &cam, &room_pose(0), 0, &refs).unwrap();
    write(&tmp.join("frames.bin"), &bytes).unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(ok, "firmware failed:\n{out}");
    assert_eq!(out.info("pose "), expected, "VO poses differ from the host");
    assert!(
        expected.iter().all(|l| l.contains(" tracked ")),
        "{expected:?}"
    );
    let model_len = std::fs::metadata(workspace().join("models/micro/model.cat8"))
        .unwrap()
        .len();
    let banner = format!(
        "firmware qemu-mps2-an500: tracker-core {}, {W}x{H}, model {model_len} B, map 0 B, arena ",
        tracker_core::VERSION
    );
    assert!(
        matches!(out.info("firmware ")[..], [l] if l.starts_with(&banner)),
        "{out}"
    );
    assert_eq!(out.info("done "), [format!("done {}", expected.len())]);
    let (_, track) = costs(&out);
    println!(
        "firmware VO {W}x{H}: {} poses bit-identical; tracking {:.2} M instructions per frame",
        expected.len(),
        track / 1e6
    );

    // 2. The int8 CAT then VO, and relocalization against a map embedded in the image, on
    //    a rendered scene (static for the map, global for the run).
    let (canonical, global) = static_and_global(&tmp, 10);
    let cat = micro_cat();
    let (static_cat, global_cat) = (cat_outputs(&cat, &canonical), cat_outputs(&cat, &global));
    let crcs: Vec<String> = global_cat
        .iter()
        .enumerate()
        .map(|(i, c)| format!("cat {i} {:08x}", tracker_core::crc32(c)))
        .collect();
    let cam = global.camera;
    let start = host_sim::convert::to_se3(&global.initial_pose());
    let stream = |gray: &[Vec<u8>], mode: u32| {
        let refs: Vec<(&[u8], &[f32])> = gray
            .iter()
            .zip(&global.frames)
            .map(|(g, f)| (g.as_slice(), f.depth.as_slice()))
            .collect();
        encode(W, H, &cam, &start, mode, &refs).unwrap()
    };
    let raw_gray: Vec<Vec<u8>> = global.frames.iter().map(|f| f.gray.data.clone()).collect();
    write(&tmp.join("frames.bin"), &stream(&raw_gray, MODE_CAT)).unwrap();
    let mut tracker = host_tracker(cam);
    tracker.reset(start);
    let expected: Vec<String> = global_cat
        .iter()
        .zip(&global.frames)
        .enumerate()
        .map(|(i, (g, f))| {
            pose_line(
                i,
                &tracker
                    .track(&Frame {
                        gray: Gray::U8(g),
                        depth: &f.depth,
                    })
                    .unwrap(),
            )
        })
        .collect();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(ok, "firmware failed:\n{out}");
    assert_eq!(out.info("cat "), crcs, "CAT outputs differ from the host");
    assert_eq!(
        out.info("pose "),
        expected,
        "CAT + VO poses differ from the host"
    );
    let (cat_cost, track_cost) = costs(&out);
    let total = cat_cost + track_cost;
    println!(
        "firmware CAT + VO {W}x{H}: CAT outputs byte-identical, poses bit-identical; per frame {:.2} M (CAT) + {:.2} M (tracking) instructions = {:.1} frames/s at 480 MHz, 1 instruction/cycle",
        cat_cost / 1e6,
        track_cost / 1e6,
        480e6 / total
    );

    let (map, map_path) = build_map(&canonical, &static_cat, &tmp);
    let (records, _) = host_sim::reloc::run_reloc(
        &global,
        &map_path,
        &map,
        Config::embedded(),
        |i| Gray::U8(&global_cat[i]),
        true,
    )
    .unwrap();
    let elf = build_firmware(None, Some(&map_path), false);
    write(
        &tmp.join("frames.bin"),
        &stream(&raw_gray, MODE_CAT | MODE_RELOC),
    )
    .unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(ok, "firmware failed:\n{out}");
    let got = out.info("pose ");
    assert_eq!(got.len(), records.len());
    for (i, (g, r)) in got.iter().zip(&records).enumerate() {
        let t = host_sim::convert::to_se3(&r.pose);
        let status = if r.status == Status::Tracked {
            "tracked"
        } else {
            "lost"
        };
        // The host record went through f64; compare the status and the f32 pose it came from.
        assert!(
            g.starts_with(&format!("pose {i} {status} ")),
            "frame {i}: {g}"
        );
        let words: Vec<f32> = g
            .split_whitespace()
            .skip(3)
            .map(|w| f32::from_bits(u32::from_str_radix(w, 16).unwrap()))
            .collect();
        assert!(
            (words[9] - t.translation.x).abs() < 1e-6 && (words[11] - t.translation.z).abs() < 1e-6,
            "frame {i}: {g}"
        );
    }
    let tracked = got.iter().filter(|l| l.contains(" tracked ")).count();
    println!(
        "firmware CAT + relocalization: {tracked}/{} frames tracked, as on the host",
        got.len()
    );

    // 3. Bad input is reported and halts with a failure code.
    let corrupt_model = tmp.join("corrupt.cat8");
    let mut blob = std::fs::read(workspace().join("models/micro/model.cat8")).unwrap();
    blob[100] ^= 0x40;
    std::fs::write(&corrupt_model, &blob).unwrap();
    let bad = build_firmware(Some(&corrupt_model), None, false);
    let (ok, out) = run_qemu(&bad, &tmp);
    assert!(!ok && out.error("model blob rejected"), "{out}");
    let missing_model = tmp.join("empty.cat8");
    std::fs::write(&missing_model, []).unwrap();
    let bad = build_firmware(Some(&missing_model), None, false);
    let (ok, out) = run_qemu(&bad, &tmp);
    assert!(!ok && out.error("model blob rejected"), "{out}");
    let mut bad_map = map.clone();
    let last = bad_map.len() - 10;
    bad_map[last] ^= 0x01;
    std::fs::write(&map_path, &bad_map).unwrap();
    let bad = build_firmware(None, Some(&map_path), false);
    let (ok, out) = run_qemu(&bad, &tmp);
    assert!(!ok && out.error("map rejected"), "{out}");
    let elf = build_firmware(None, None, false);
    write(&tmp.join("frames.bin"), &stream(&raw_gray, MODE_RELOC)).unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(!ok && out.error("no map is embedded"), "{out}");
    let mut bytes = stream(&raw_gray, 0);
    bytes[0] ^= 0xff;
    write(&tmp.join("frames.bin"), &bytes).unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(!ok && out.error("frames.bin: bad magic"), "{out}");
    let good = stream(&raw_gray, 0);
    write(&tmp.join("frames.bin"), &good[..good.len() - 100]).unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(!ok && out.error("truncated frame data"), "{out}");
    std::fs::remove_file(tmp.join("frames.bin")).unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(!ok && out.error("cannot open frames.bin"), "{out}");

    // 4. A panic is reported over the log and halts with a failure code.
    let panicking = build_firmware(None, None, true);
    let (ok, out) = run_qemu(&panicking, &tmp);
    assert!(
        !ok && out.error("firmware panic") && out.error("self-test"),
        "{out}"
    );
    build_firmware(None, None, false);
    std::fs::remove_dir_all(&tmp).unwrap();
}
