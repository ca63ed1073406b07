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

use host_sim::convert::{to_pose, to_se3};
use host_sim::data::image::{GrayImage, RgbImage};
use host_sim::data::stream::{encode, write, MODE_CAT, MODE_RELOC};
use host_sim::data::synth::{synthesize, Condition, SynthConfig};
use host_sim::data::tum::Frame;
use host_sim::data::{
    load_dataset, DatasetKind, DatasetSpec, DepthKind, LoadOptions, LoadedSequence,
};
use host_sim::pipeline::{Cat, FrameRecord, MapFile, Pipeline, Precision, Track, Variant};
use std::path::{Path, PathBuf};
use std::process::Command;
use tests::qemu::{available, run_bytes};
use tests::workspace;
use tracker_core::test_util::{render_room, room_path as room_pose, to_u8};
use tracker_core::{Config, PinholeCamera, Status};

const W: usize = 128;
const H: usize = 96;

/// Builds the firmware with the given embedded model and map (and, with `panic_selftest`,
/// an image that panics after boot); returns the ELF path.
fn build_firmware(model: Option<&Path>, map: Option<&Path>, panic_selftest: bool) -> PathBuf {
    let mut cmd = Command::new(env!("CARGO"));
    cmd.args(["build", "--release", "--quiet"])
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
    workspace().join("target/thumbv7em-none-eabihf/release/firmware")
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
    let (ok, out) = run_bytes(elf, cwd);
    (ok, Log::decode(elf, &out))
}

/// The firmware's `pose` line of a host record: the raw bits of the tracker's `f32` pose.
fn pose_line(i: usize, r: &FrameRecord) -> String {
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

/// The `pose` lines of every frame of a host run.
fn pose_lines(track: &Track) -> Vec<String> {
    track
        .records
        .iter()
        .enumerate()
        .map(|(i, r)| pose_line(i, r))
        .collect()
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

/// The analytic test room of `tracker-core` seen from its path, as a sequence.
fn room_sequence(cam: PinholeCamera, n: usize) -> LoadedSequence {
    let frames = (0..n)
        .map(|i| {
            let mut g = vec![0.0f32; W * H];
            let mut depth = vec![0.0f32; W * H];
            render_room(&cam, &room_pose(i), W, H, &mut g, &mut depth);
            let data: Vec<u8> = to_u8(&g).collect();
            let gray = GrayImage {
                width: W,
                height: H,
                data: data.clone(),
            };
            let rgb = RgbImage {
                width: W,
                height: H,
                data: data.iter().flat_map(|&v| [v, v, v]).collect(),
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

fn load(dir: &Path) -> LoadedSequence {
    load_dataset(
        &DatasetSpec::Tum(dir.to_path_buf()),
        &LoadOptions::new((W, H)),
    )
    .unwrap()
}

/// The firmware's stream of `seq` (start pose and depth from it) with `gray` as the
/// frames' intensities.
fn stream(seq: &LoadedSequence, gray: &[&[u8]], mode: u32) -> Vec<u8> {
    let refs: Vec<(&[u8], &[f32])> = gray
        .iter()
        .zip(&seq.frames)
        .map(|(g, f)| (*g, f.depth.as_slice()))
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
    let track = plain.vo(&plain.input(&room).unwrap(), true).unwrap();
    let expected = pose_lines(&track);
    let grays: Vec<&[u8]> = room.frames.iter().map(|f| f.gray.data.as_slice()).collect();
    write(&tmp.join("frames.bin"), &stream(&room, &grays, 0)).unwrap();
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
    let cats = [Cat::load(&workspace().join("models/micro"), Precision::Int8).unwrap()];
    let canonical = load(&data.join("scene_05/static"));
    let global = load(&data.join("scene_05/global"));
    // The host's int8 pipeline on this data is the board's: the firmware's preset.
    let board = Pipeline::for_sequence(Variant::Int8Cat, &cats, &global).unwrap();
    assert_eq!(board.config, Config::embedded());
    let global_in = board.input(&global).unwrap();
    let crcs: Vec<String> = (0..global.frames.len())
        .map(|i| {
            format!(
                "cat {i} {:08x}",
                tracker_core::crc32(&global_in.image(i).data)
            )
        })
        .collect();
    let raw_gray: Vec<&[u8]> = global
        .frames
        .iter()
        .map(|f| f.gray.data.as_slice())
        .collect();
    write(
        &tmp.join("frames.bin"),
        &stream(&global, &raw_gray, MODE_CAT),
    )
    .unwrap();
    let track = board.vo(&global_in, true).unwrap();
    let expected = pose_lines(&track);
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

    let (map, _) = board.map(&board.input(&canonical).unwrap(), true).unwrap();
    let map_path = tmp.join("map.bin");
    std::fs::write(&map_path, &map).unwrap();
    let map_file = MapFile {
        path: map_path.clone(),
        bytes: map.clone(),
    };
    let reloc = board.reloc(&global_in, &map_file, true).unwrap();
    let expected = pose_lines(&reloc);
    let elf = build_firmware(None, Some(&map_path), false);
    write(
        &tmp.join("frames.bin"),
        &stream(&global, &raw_gray, MODE_CAT | MODE_RELOC),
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
        "firmware CAT + relocalization: {tracked}/{} frames tracked, poses bit-identical to the host",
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
    write(
        &tmp.join("frames.bin"),
        &stream(&global, &raw_gray, MODE_RELOC),
    )
    .unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(!ok && out.error("no map is embedded"), "{out}");
    let mut bytes = stream(&global, &raw_gray, 0);
    bytes[0] ^= 0xff;
    write(&tmp.join("frames.bin"), &bytes).unwrap();
    let (ok, out) = run_qemu(&elf, &tmp);
    assert!(!ok && out.error("frames.bin: bad magic"), "{out}");
    let good = stream(&global, &raw_gray, 0);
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
