//! The firmware runs the same CAT and tracker as the host. Each check builds the firmware
//! (board `qemu-mps2-an500`), runs it in QEMU (`mps2-an500`, Cortex-M7, `-icount shift=0`)
//! on frames streamed over semihosting, decodes its defmt log (`defmt-decoder`, with the
//! ELF's symbol table) and compares with the host on the same frames: CAT outputs byte for
//! byte (CRC-32), poses bit for bit. It also reports the per-frame cost and checks that a
//! corrupt stream, model blob or map, and a panic, are reported as errors and halt with a
//! failure status.
//!
//! The CAT + VO run is repeated on the Cortex-M55 board (`qemu-mps3-an547`: QEMU
//! `mps3-an547`, the CAT on cat-int8's Helium kernels), with the same checks.
//!
//! Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` and `thumbv8m.main-none-eabihf`
//! targets (the README test command installs them). Without them the test says it is skipped, unless `CAT_REQUIRE_QEMU=1`
//! (set by `scripts/test-all.sh`) makes that a failure.

use host_sim::cat::{Cat, Precision};
use host_sim::stream::{encode, write, MODE_CAT, MODE_RELOC};
use host_sim::synth::{synthesize, Condition, SynthConfig};
use host_sim::vo::{LoadedSequence, SequenceArgs};
use std::path::{Path, PathBuf};
use std::process::Command;
use tests::qemu::{available, run_on};
use tests::workspace;
use tracker_core::test_util::{render_room, room_path as room_pose, to_u8};
use tracker_core::{
    Buffers, Config, Frame, Gray, KeyPoint, PinholeCamera, Status, TrackResult, Tracker,
};

const W: usize = 128;
const H: usize = 96;

/// A QEMU board of the firmware: its cargo feature, its target and QEMU's machine.
struct Qemu {
    feature: &'static str,
    target: &'static str,
    machine: &'static [&'static str],
}

/// The default board: `mps2-an500` (Cortex-M7).
const MPS2: Qemu = Qemu {
    feature: "qemu-mps2-an500",
    target: "thumbv7em-none-eabihf",
    machine: &["-machine", "mps2-an500", "-cpu", "cortex-m7"],
};

/// The Cortex-M55 board: `mps3-an547` (the CAT on the Helium kernels).
const MPS3: Qemu = Qemu {
    feature: "qemu-mps3-an547",
    target: "thumbv8m.main-none-eabihf",
    machine: &["-machine", "mps3-an547"],
};

/// Builds the firmware with the given embedded model and map (and, with `panic_selftest`,
/// an image that panics after boot); returns the ELF path.
fn build_firmware(model: Option<&Path>, map: Option<&Path>, panic_selftest: bool) -> PathBuf {
    build_firmware_for(&MPS2, model, map, panic_selftest)
}

/// [`build_firmware`] for `board`.
fn build_firmware_for(
    board: &Qemu,
    model: Option<&Path>,
    map: Option<&Path>,
    panic_selftest: bool,
) -> PathBuf {
    let mut cmd = Command::new(env!("CARGO"));
    cmd.args(["build", "--release", "--quiet", "--no-default-features"])
        .args(["--features", board.feature, "--target", board.target])
        .current_dir(workspace().join("firmware"));
    cmd.env_remove("CAT_FIRMWARE_MODEL")
        .env_remove("CAT_FIRMWARE_MAP")
        .env("DEFMT_LOG", "info")
        .env(
            "CAT_FIRMWARE_PANIC_SELFTEST",
            if panic_selftest { "1" } else { "0" },
        );
    if let Some(m) = model {
        cmd.env("CAT_FIRMWARE_MODEL", m);
    }
    if let Some(m) = map {
        cmd.env("CAT_FIRMWARE_MAP", m);
    }
    assert!(
        cmd.status().expect("cargo runs").success(),
        "firmware build failed"
    );
    workspace().join(format!("target/{}/release/firmware", board.target))
}

/// The firmware's decoded defmt log: `(level, message)` per frame.
struct Log(Vec<(&'static str, String)>);

impl Log {
    /// Decodes QEMU's standard output (the defmt stream) with `elf`'s symbol table.
    fn decode(elf: &Path, bytes: &[u8]) -> Log {
        let image = std::fs::read(elf).expect("the firmware ELF is readable");
        let table = defmt_decoder::Table::parse(&image)
            .expect("the firmware's defmt table parses")
            .expect("the firmware has a defmt table");
        let mut decoder = table.new_stream_decoder();
        decoder.received(bytes);
        let mut frames = Vec::new();
        loop {
            match decoder.decode() {
                Ok(f) => frames.push((
                    f.level().map_or("print", |l| l.as_str()),
                    f.display_message().to_string(),
                )),
                Err(defmt_decoder::DecodeError::UnexpectedEof) => break,
                Err(defmt_decoder::DecodeError::Malformed) => {
                    panic!("malformed defmt frame after {frames:?}")
                }
            }
        }
        Log(frames)
    }

    /// The `info` messages that start with `prefix`.
    fn info(&self, prefix: &str) -> Vec<&str> {
        self.0
            .iter()
            .filter(|(l, m)| *l == "info" && m.starts_with(prefix))
            .map(|(_, m)| m.as_str())
            .collect()
    }

    /// Whether an `error` message contains `what`.
    fn error(&self, what: &str) -> bool {
        self.0
            .iter()
            .any(|(l, m)| *l == "error" && m.contains(what))
    }
}

impl std::fmt::Display for Log {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        for (l, m) in &self.0 {
            writeln!(f, "{l:<5} {m}")?;
        }
        Ok(())
    }
}

fn run_qemu(elf: &Path, cwd: &Path) -> (bool, Log) {
    run_qemu_on(&MPS2, elf, cwd)
}

fn run_qemu_on(board: &Qemu, elf: &Path, cwd: &Path) -> (bool, Log) {
    let (ok, out) = run_on(board.machine, elf, cwd);
    (ok, Log::decode(elf, &out))
}

fn pose_line(i: usize, r: &TrackResult) -> String {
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
    format!("pose {i} {status} {}", words.join(" "))
}

/// Instructions per SysTick count, from the firmware's calibration loop.
fn instructions_per_tick(out: &Log) -> f64 {
    let cal: Vec<f64> = out
        .info("calibrate ")
        .first()
        .map(|l| {
            l.split_whitespace()
                .filter_map(|w| w.parse().ok())
                .collect()
        })
        .unwrap_or_default();
    assert_eq!(cal.len(), 2, "no calibration line:\n{out}");
    cal[0] / cal[1]
}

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

fn load(dir: &Path) -> LoadedSequence {
    LoadedSequence::load(&SequenceArgs {
        dataset: dir.display().to_string(),
        camera: None,
        size: (W, H),
        max_frames: None,
        quiet: true,
    })
    .unwrap()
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
    let data = tmp.join("synth");
    synthesize(&SynthConfig {
        out: data.clone(),
        scenes: 1,
        first_scene: 5,
        frames: 10,
        width: 160,
        height: 120,
        seed: 1,
        conditions: vec![
            Condition::parse("static").unwrap(),
            Condition::parse("global").unwrap(),
        ],
        depth_noise: false,
        quiet: true,
    })
    .unwrap();
    let cat = Cat::load(&workspace().join("models/micro"), Precision::Int8).unwrap();
    let canonical = load(&data.join("scene_05/static"));
    let global = load(&data.join("scene_05/global"));
    let cat_out = |seq: &LoadedSequence| -> Vec<Vec<u8>> {
        seq.frames
            .iter()
            .map(|f| cat.apply(&f.rgb).unwrap().data)
            .collect()
    };
    let (static_cat, global_cat) = (cat_out(&canonical), cat_out(&global));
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
    // The same frames on the Cortex-M55 board (the CAT on the Helium kernels).
    let m55 = build_firmware_for(&MPS3, None, None, false);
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

    let (map, _) = host_sim::reloc::build_map(
        &canonical,
        Config::embedded(),
        |i| Gray::U8(&static_cat[i]),
        true,
    )
    .unwrap();
    let map_path = tmp.join("map.bin");
    std::fs::write(&map_path, &map).unwrap();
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
