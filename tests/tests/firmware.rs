//! The firmware runs the same CAT and tracker as the host. Each check builds the firmware
//! (board `qemu-mps2-an500`), runs it in QEMU (`mps2-an500`, Cortex-M7, `-icount shift=0`)
//! on frames streamed over semihosting, decodes its defmt log (`defmt-decoder`, with the
//! ELF's symbol table) and compares with the host on the same frames: CAT outputs byte for
//! byte (CRC-32), poses bit for bit. It also reports the per-frame cost and checks that a
//! corrupt stream, model blob or map, a panic, a HardFault and a stack overflow (caught by
//! the MPU guard below the stack, on both boards) are reported as errors and halt with a
//! failure status.
//!
//! The CAT + VO run is repeated on the Cortex-M55 board (`qemu-mps3-an547`: QEMU
//! `mps3-an547`, the CAT on cat-int8's Helium kernels), with the same checks.
//!
//! Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` and `thumbv8m.main-none-eabihf`
//! targets (the README test command installs them). Without them the test says it is skipped, unless `CAT_REQUIRE_QEMU=1`
//! (set by `scripts/test-all.sh`) makes that a failure.

use host_sim::convert::{to_pose, to_se3};
use host_sim::data::image::{GrayImage, RgbImage};
use host_sim::data::stream::{encode, write, MODE_AFFINE, MODE_CAT, MODE_RELOC};
use host_sim::data::tum::Frame;
use host_sim::data::{DatasetKind, DepthKind, LoadedSequence};
use host_sim::pipeline::{Pipeline, Variant};
use std::path::PathBuf;
use tests::firmware::{
    build as build_firmware, instructions_per_tick, run_qemu, run_qemu_on, Build, Log, SelfTest,
    MPS2, MPS3,
};
use tests::qemu::available;
use tests::scene::{board, build_map, micro_cat, pose_lines, static_and_global, H, W};
use tests::workspace;
use tracker_core::test_util::{render_room, room_path as room_pose, to_u8};
use tracker_core::{Config, PinholeCamera};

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

/// The analytic test room of `tracker-core` seen from its path, as a sequence.
fn room_sequence(cam: PinholeCamera, n: usize) -> LoadedSequence {
    let frames = (0..n)
        .map(|i| {
            let mut g = vec![0.0f32; W * H];
            let mut depth = vec![0.0f32; W * H];
            render_room(&cam, &room_pose(i), W, H, &mut g, &mut depth);
            let data: Vec<u8> = to_u8(&g).collect();
            let rgb = RgbImage {
                width: W,
                height: H,
                data: data.iter().flat_map(|&v| [v, v, v]).collect(),
            };
            let gray = GrayImage {
                width: W,
                height: H,
                data,
            };
            Frame {
                t: i as f64,
                rgb,
                gray,
                depth,
                width: W,
                height: H,
                gt: Some(to_pose(&room_pose(i))),
            }
        })
        .collect();
    LoadedSequence {
        root: PathBuf::from("test room"),
        camera: cam,
        width: W,
        height: H,
        frames,
        kind: DatasetKind::Tum,
        depth_kind: DepthKind::Metric,
    }
}

/// The firmware's stream of `seq` (its camera, start pose and depth) with its frames' own
/// gray images.
fn stream(seq: &LoadedSequence, mode: u32) -> Vec<u8> {
    let refs: Vec<(&[u8], &[f32])> = seq
        .frames
        .iter()
        .map(|f| (f.gray.data.as_slice(), f.depth.as_slice()))
        .collect();
    encode(W, H, &seq.camera, &to_se3(&seq.initial_pose()), mode, &refs).unwrap()
}

#[test]
fn firmware_matches_the_host_bit_for_bit() {
    if !available() {
        return;
    }
    let tmp = std::env::temp_dir().join(format!("cat-fw-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();
    let elf = build_firmware(None, None, false);

    // 1. VO without the CAT on the analytic test room, with the board's preset.
    let f = 0.8125 * W as f32;
    let cam = PinholeCamera::new(f, f, (W as f32 - 1.0) / 2.0, (H as f32 - 1.0) / 2.0);
    let room = room_sequence(cam, 12);
    let plain = Pipeline::with_config(Variant::Plain, &[], Config::embedded()).unwrap();
    let expected = pose_lines(&plain.vo(&plain.input(&room).unwrap(), true).unwrap());
    write(&tmp.join("frames.bin"), &stream(&room, 0)).unwrap();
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
    let cats = micro_cat();
    let board = board(&cats, &global);
    let global_in = board.input(&global).unwrap();
    let crcs: Vec<String> = (0..global.frames.len())
        .map(|i| {
            format!(
                "cat {i} {:08x}",
                tracker_core::crc32(&global_in.image(i).data)
            )
        })
        .collect();
    write(&tmp.join("frames.bin"), &stream(&global, MODE_CAT)).unwrap();
    let expected = pose_lines(&board.vo(&global_in, true).unwrap());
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
    // The same frames on the Cortex-M55 board (the CAT on the Helium kernels).
    let m55 = Build {
        board: MPS3,
        ..Build::default()
    }
    .run();
    let (ok, out55) = run_qemu_on(&MPS3, &m55, &tmp);
    assert!(ok, "Cortex-M55 firmware failed:\n{out55}");
    assert_eq!(
        out55.info("cat "),
        crcs,
        "Cortex-M55 CAT outputs differ from the host"
    );
    assert_eq!(
        out55.info("pose "),
        expected,
        "Cortex-M55 CAT + VO poses differ from the host"
    );
    let (cat_cost, track_cost) = costs(&out55);
    println!(
        "firmware on the Cortex-M55 (mps3-an547) CAT + VO {W}x{H}: CAT outputs byte-identical, poses bit-identical; per frame {:.2} M (CAT) + {:.2} M (tracking) instructions",
        cat_cost / 1e6,
        track_cost / 1e6
    );

    let map = build_map(&board, &canonical, &tmp);
    let host_reloc = board.reloc(&global_in, &map, true).unwrap();
    // The map keeps the frames' own points, and the board refines on them.
    let refined = host_reloc
        .records
        .iter()
        .filter(|r| r.stats.refined)
        .count();
    assert!(
        refined > 0,
        "no relocalized pose refined on the map's raw points"
    );
    let expected = pose_lines(&host_reloc);
    let elf = build_firmware(None, Some(&map.path), false);
    write(
        &tmp.join("frames.bin"),
        &stream(&global, MODE_CAT | MODE_RELOC),
    )
    .unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(ok, "firmware failed:\n{out}");
    let got = out.info("pose ");
    assert_eq!(
        got, expected,
        "CAT + relocalization poses differ from the host"
    );
    let tracked = got.iter().filter(|l| l.contains(" tracked ")).count();
    println!(
        "firmware CAT + relocalization: {tracked}/{} frames tracked ({refined} refined), poses bit-identical to the host",
        got.len()
    );
    // The same with the affine estimation on the CAT's output (mode bit 2): the host's
    // "int8 CAT + affine" variant.
    let affine = Pipeline::for_sequence(Variant::Int8CatAffine, &cats, &global).unwrap();
    let expected_affine = pose_lines(&affine.reloc(&global_in, &map, true).unwrap());
    assert_ne!(
        expected_affine, expected,
        "the affine model changes nothing"
    );
    write(
        &tmp.join("frames.bin"),
        &stream(&global, MODE_CAT | MODE_RELOC | MODE_AFFINE),
    )
    .unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(ok, "firmware failed:\n{out}");
    let got = out.info("pose ");
    assert_eq!(
        got, expected_affine,
        "CAT + affine + relocalization poses differ from the host"
    );
    let tracked = got.iter().filter(|l| l.contains(" tracked ")).count();
    let (_, track_cost) = costs(&out);
    println!(
        "firmware CAT + affine + relocalization: {tracked}/{} frames tracked, poses bit-identical to the host; tracking {:.2} M instructions per frame",
        got.len(),
        track_cost / 1e6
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
    let mut bad_map = map.bytes.clone();
    let last = bad_map.len() - 10;
    bad_map[last] ^= 0x01;
    std::fs::write(&map.path, &bad_map).unwrap();
    let bad = build_firmware(None, Some(&map.path), false);
    let (ok, out) = run_qemu(&bad, &tmp);
    assert!(!ok && out.error("map rejected"), "{out}");
    let elf = build_firmware(None, None, false);
    write(&tmp.join("frames.bin"), &stream(&global, MODE_RELOC)).unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(!ok && out.error("no map is embedded"), "{out}");
    let mut bytes = stream(&global, 0);
    bytes[0] ^= 0xff;
    write(&tmp.join("frames.bin"), &bytes).unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(!ok && out.error("frames.bin: bad magic"), "{out}");
    let good = stream(&global, 0);
    // A NaN in the initial pose (bytes 36.. hold the rotation) is refused by the header
    // check, not tracked from.
    let mut nan_pose = good.clone();
    nan_pose[40..44].copy_from_slice(&f32::NAN.to_le_bytes());
    write(&tmp.join("frames.bin"), &nan_pose).unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(!ok && out.error("initial pose not finite"), "{out}");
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
    // 5. Transient camera errors: frames skipped and counted; the board halts at
    // MAX_CAMERA_ERRORS_IN_A_ROW (3) in a row.
    write(&tmp.join("frames.bin"), &stream(&room, 0)).unwrap();
    let dropping = |faults: &[u32]| {
        let elf = Build {
            camera_faults: faults,
            ..Build::default()
        }
        .run();
        run_qemu(&elf, &tmp)
    };
    let (ok, out) = dropping(&[3, 4, 8]);
    assert!(ok, "firmware failed:\n{out}");
    let warned: Vec<&str> = out
        .0
        .iter()
        .filter(|(level, _)| *level == "warn")
        .map(|(_, m)| m.as_str())
        .collect();
    assert_eq!(warned.len(), 3, "{out}");
    assert!(
        warned[0].starts_with("frame 3 skipped: frames.bin: frame dropped"),
        "{out}"
    );
    assert_eq!(out.info("skipped "), ["skipped 3"], "{out}");
    assert_eq!(out.info("pose ").len(), room.frames.len() - 3, "{out}");
    let (ok, out) = dropping(&[3, 4, 5]);
    assert!(!ok && out.error("frame dropped"), "{out}");

    // 6. So is a HardFault (here an undefined instruction), with where it happened.
    let faulting = Build {
        self_test: SelfTest::Fault,
        ..Build::default()
    }
    .run();
    let (ok, out) = run_qemu(&faulting, &tmp);
    assert!(
        !ok && out.error("firmware hard fault: pc 0x") && out.error("(usage fault, cfsr"),
        "{out}"
    );

    // 7. A stack overflow (a self-test that recurses without end) runs into the MPU guard
    //    below the stack, on the Cortex-M7 (PMSAv7) and the Cortex-M55 (PMSAv8): reported,
    //    with the memory-protection fault, before it can touch a static.
    for board in [MPS2, MPS3] {
        let overflowing = Build {
            board,
            self_test: SelfTest::StackOverflow,
            ..Build::default()
        }
        .run();
        let (ok, out) = run_qemu_on(&board, &overflowing, &tmp);
        assert!(
            !ok && out.error("firmware stack overflow: sp 0x")
                && out.error("(memory-protection fault, cfsr"),
            "{} stack overflow not caught by its guard:\n{out}",
            board.feature
        );
        let caught = out.0.iter().find(|(l, _)| *l == "error").unwrap();
        println!("firmware {}: {}", board.feature, caught.1);
    }
    build_firmware(None, None, false);
    std::fs::remove_dir_all(&tmp).unwrap();
}
