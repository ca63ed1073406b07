//! The board as an autopilot's localization sensor, in QEMU: the firmware (board
//! `qemu-mps2-an500`, CAT and relocalization against an embedded map, as on the
//! STM32H743) sends MAVLink 2 over its UART0, which QEMU writes to a file
//! (`-serial file:...`); the test decodes every byte of it with the `mavlink` crate the
//! firmware uses and checks:
//! - framing: every byte belongs to a whole message with a valid CRC, and the sequence
//!   numbers run without a gap;
//! - content: one `ODOMETRY` (and one `VISION_POSITION_ESTIMATE`) per tracked frame, none
//!   for a lost one; the poses behind them equal the host's bit for bit (the firmware's
//!   log carries them), and the messages equal what `firmware-link` makes of the host's
//!   results bit for bit, and a double-precision conversion to 1e-6; `reset_counter`
//!   counts the recovery after the blacked-out frames as the tracker does;
//! - rates: `HEARTBEAT` once per second of board time;
//! - cost: the message path's instructions against the frame's, and capture-to-sent time;
//! - a UART that takes no bytes for a second: whole messages are dropped and counted,
//!   nothing truncated reaches the wire, and tracking goes on unchanged.
//!
//! Needs `qemu-system-arm` and the `thumbv7em-none-eabihf` target, like
//! `tests/tests/firmware.rs`; without them the test says it is skipped, unless
//! `CAT_REQUIRE_QEMU=1` makes that a failure.

use firmware_link::mavlink::dialects::common::{
    MavFrame, MavMessage, ODOMETRY_DATA, VISION_POSITION_ESTIMATE_DATA,
};
use firmware_link::mavlink::{MAVLinkV2MessageRaw, MavlinkVersion, Message, MAV_STX_V2};
use firmware_link::resets::ResetCounter;
use firmware_link::{Config as LinkConfig, Mounting, Output, TxQueue};
use host_sim::data::stream::{encode, write, MODE_CAT, MODE_RELOC};
use host_sim::data::LoadedSequence;
use host_sim::pipeline::{MapFile, Pipeline, Track};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use std::path::Path;
use tests::firmware::{instructions_per_tick, run_qemu, Build, Log, UART0_FILE};
use tests::qemu::available;
use tests::scene::{board, build_map, micro_cat, pose_lines, static_and_global, H, W};
use tracker_core::map::MapView;
use tracker_core::{Config, Se3, Status};

const FRAMES: usize = 40;
/// Frames replaced by black ones: lost, then a recovery.
const DARK: std::ops::Range<usize> = 20..23;
/// The QEMU board's clock: a 480 MHz core at one instruction per cycle, SysTick counting
/// once per 40 instructions.
const HZ: u64 = 12_000_000;
/// The stall test's window in which the UART takes no bytes: from this fraction of the
/// normal run's board time, for this fraction of it (so that the queue drains before the
/// run ends, however fast the frames).
const STALL: (f64, f64) = (0.3, 0.4);

/// A byte stream split into MAVLink 2 frames.
#[derive(Default)]
struct Wire {
    messages: Vec<(u8, MavMessage)>,
    crc_errors: usize,
    stray_bytes: usize,
    truncated: usize,
}

fn decode(bytes: &[u8]) -> Wire {
    let mut w = Wire::default();
    let mut at = 0;
    while at < bytes.len() {
        if bytes[at] != MAV_STX_V2 {
            w.stray_bytes += 1;
            at += 1;
            continue;
        }
        // Unsigned frames: 10 header bytes, the payload, 2 CRC bytes.
        let len = bytes.get(at + 1).map(|&n| 12 + n as usize);
        let Some(len) = len.filter(|l| at + l <= bytes.len()) else {
            w.truncated += 1;
            break;
        };
        let mut raw = MAVLinkV2MessageRaw::new();
        raw.as_mut_slice()[..len].copy_from_slice(&bytes[at..at + len]);
        let parsed = (raw.incompatibility_flags() == 0 && raw.has_valid_crc::<MavMessage>())
            .then(|| MavMessage::parse(MavlinkVersion::V2, raw.message_id(), raw.payload()));
        match parsed {
            Some(Ok(m)) => {
                w.messages.push((raw.sequence(), m));
                at += len;
            }
            _ => {
                w.crc_errors += 1;
                at += 1;
            }
        }
    }
    w
}

impl Wire {
    fn check_framing(&self, what: &str) {
        assert_eq!(
            (self.crc_errors, self.stray_bytes, self.truncated),
            (0, 0, 0),
            "{what}: CRC errors, stray bytes, truncated frames"
        );
        for (k, (seq, _)) in self.messages.iter().enumerate() {
            assert_eq!(*seq, k as u8, "{what}: sequence number of message {k}");
        }
    }

    fn count(&self, name: &str) -> usize {
        self.messages
            .iter()
            .filter(|(_, m)| m.message_name() == name)
            .count()
    }

    fn odometry(&self) -> Vec<&ODOMETRY_DATA> {
        self.messages
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::ODOMETRY(o) => Some(o),
                _ => None,
            })
            .collect()
    }

    fn vision_position_estimates(&self) -> Vec<&VISION_POSITION_ESTIMATE_DATA> {
        self.messages
            .iter()
            .filter_map(|(_, m)| match m {
                MavMessage::VISION_POSITION_ESTIMATE(v) => Some(v),
                _ => None,
            })
            .collect()
    }
}

/// One QEMU run: its log and what its UART sent.
struct Run {
    log: Log,
    wire: Wire,
}

fn run(elf: &Path, dir: &Path) -> Run {
    let _ = std::fs::remove_file(dir.join(UART0_FILE));
    let (ok, log) = run_qemu(elf, dir);
    assert!(ok, "firmware failed:\n{log}");
    let bytes = std::fs::read(dir.join(UART0_FILE)).expect("QEMU wrote the UART file");
    Run {
        log,
        wire: decode(&bytes),
    }
}

/// The numbers of the log lines starting with `prefix` (words that parse as `T`).
fn numbers<T: std::str::FromStr>(log: &Log, prefix: &str) -> Vec<Vec<T>> {
    log.info(prefix)
        .iter()
        .map(|l| {
            l[prefix.len()..]
                .split_whitespace()
                .filter_map(|w| w.parse().ok())
                .collect()
        })
        .collect()
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Frame indices of the `odometry` log lines with outcome `what` (queued or dropped).
fn odometry_frames(log: &Log, what: &str) -> Vec<usize> {
    log.info("odometry ")
        .iter()
        .filter(|l| l.ends_with(what))
        .map(|l| l.split_whitespace().nth(1).unwrap().parse().unwrap())
        .collect()
}

/// The host's relocalization of `seq` by the board's pipeline `p` against `map`: the run,
/// and per frame the pose of the map keyframe it was aligned against.
fn host_reloc(p: &Pipeline<'_>, map: &MapFile, seq: &LoadedSequence) -> (Track, Vec<Option<Se3>>) {
    let track = p.reloc(&p.input(seq).unwrap(), map, true).unwrap();
    let view = MapView::parse(&map.bytes, &p.map_meta(seq)).unwrap();
    let references = track
        .records
        .iter()
        .map(|r| {
            r.keyframe
                .and_then(|k| view.keyframe(k))
                .map(|e| e.camera_to_world)
        })
        .collect();
    (track, references)
}

/// What `firmware-link` makes of the host's results, with the firmware's capture times.
fn host_messages(
    track: &Track,
    references: &[Option<Se3>],
    captures: &[(usize, u64)],
    vpe: bool,
) -> (Vec<MavMessage>, ResetCounter) {
    let mut q = Box::new(TxQueue::<{ 1 << 16 }>::new());
    let (p, mut c) = q.split();
    let mut cfg = LinkConfig::DEFAULT;
    cfg.quality = Config::embedded().quality;
    cfg.vision_position_estimate = vpe;
    let mut out = Output::new(cfg, p, HZ);
    let mut bytes = Vec::new();
    for (i, (r, reference)) in track.records.iter().zip(references).enumerate() {
        let capture = captures
            .iter()
            .find(|(k, _)| *k == i)
            .map_or(0, |(_, us)| us * (HZ / 1_000_000));
        out.frame(capture, &r.result(), *reference, r.keyframe);
        while !c.ready().is_empty() {
            let n = c.ready().len();
            bytes.extend_from_slice(c.ready());
            c.consume(n, 0);
        }
    }
    let wire = decode(&bytes);
    wire.check_framing("host");
    let resets = *out.resets();
    (wire.messages.into_iter().map(|(_, m)| m).collect(), resets)
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Whether two messages carry the same pose data bit for bit (everything but the time).
fn same_pose(a: &MavMessage, b: &MavMessage) -> bool {
    match (a, b) {
        (MavMessage::ODOMETRY(a), MavMessage::ODOMETRY(b)) => {
            bits(&[a.x, a.y, a.z]) == bits(&[b.x, b.y, b.z])
                && bits(&a.q) == bits(&b.q)
                && bits(&a.pose_covariance) == bits(&b.pose_covariance)
                && (a.quality, a.reset_counter, a.frame_id, a.child_frame_id)
                    == (b.quality, b.reset_counter, b.frame_id, b.child_frame_id)
        }
        (MavMessage::VISION_POSITION_ESTIMATE(a), MavMessage::VISION_POSITION_ESTIMATE(b)) => {
            bits(&[a.x, a.y, a.z, a.roll, a.pitch, a.yaw])
                == bits(&[b.x, b.y, b.z, b.roll, b.pitch, b.yaw])
                && bits(&a.covariance) == bits(&b.covariance)
                && a.reset_counter == b.reset_counter
        }
        _ => false,
    }
}

/// The body-to-local pose in double precision, straight from the frame definitions.
fn reference_pose(m: &Mounting, camera_to_map: &Se3) -> (Vector3<f64>, UnitQuaternion<f64>) {
    let parts = |t: &Se3| {
        (
            Matrix3::from_fn(|i, j| t.rotation.matrix.0[i][j] as f64),
            Vector3::from_fn(|i, _| t.translation.to_array()[i] as f64),
        )
    };
    let (rl, tl) = parts(&m.map_to_local);
    let (rc, tc) = parts(camera_to_map);
    let (rb, tb) = parts(&m.body_to_camera);
    let r = rl * rc * rb;
    let t = rl * (rc * tb + tc) + tl;
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    (t, q)
}

#[test]
fn mavlink_over_the_uart_matches_the_host() {
    if !available() {
        return;
    }
    let tmp = std::env::temp_dir().join(format!("cat-mav-{}", std::process::id()));
    std::fs::create_dir_all(&tmp).unwrap();

    // A rendered scene: the map from `static`, the run in `global` with a few black frames.
    let (canonical, mut global) = static_and_global(&tmp, FRAMES);
    for f in &mut global.frames[DARK] {
        f.rgb.data.fill(0);
        f.gray.data.fill(0);
    }
    let cats = micro_cat();
    let board = board(&cats, &global);
    let map = build_map(&board, &canonical, &tmp);
    let start = host_sim::convert::to_se3(&global.initial_pose());
    let refs: Vec<(&[u8], &[f32])> = global
        .frames
        .iter()
        .map(|f| (f.gray.data.as_slice(), f.depth.as_slice()))
        .collect();
    let stream = encode(W, H, &global.camera, &start, MODE_CAT | MODE_RELOC, &refs).unwrap();
    write(&tmp.join("frames.bin"), &stream).unwrap();
    let (host, references) = host_reloc(&board, &map, &global);
    let stats = host.reloc.unwrap();
    let tracked: Vec<usize> = (0..FRAMES)
        .filter(|&i| host.records[i].status == Status::Tracked)
        .collect();
    assert!(
        DARK.clone().all(|i| !tracked.contains(&i)) && tracked.contains(&DARK.end),
        "the scenario needs the dark frames lost and a recovery after: tracked {tracked:?}"
    );

    // 1. The run, with VISION_POSITION_ESTIMATE beside ODOMETRY.
    let elf = Build {
        map: Some(&map.path),
        features: &["vision-position-estimate"],
        ..Build::default()
    }
    .run();
    let Run { log, wire } = run(&elf, &tmp);
    wire.check_framing("firmware");
    let expected_poses = pose_lines(&host);
    assert_eq!(
        log.info("pose "),
        expected_poses,
        "poses differ from the host's"
    );

    // One ODOMETRY and one VISION_POSITION_ESTIMATE per tracked frame, in frame order.
    let sent_frames = odometry_frames(&log, "queued");
    assert_eq!(sent_frames, tracked, "ODOMETRY frames (log)");
    let odometry = wire.odometry();
    let vpe = wire.vision_position_estimates();
    assert_eq!((odometry.len(), vpe.len()), (tracked.len(), tracked.len()));
    let captures: Vec<(usize, u64)> = tracked
        .iter()
        .zip(&odometry)
        .map(|(&i, o)| (i, o.time_usec))
        .collect();
    assert!(
        captures.windows(2).all(|w| w[0].1 < w[1].1),
        "capture times increase"
    );
    let (expected, resets) = host_messages(&host, &references, &captures, true);
    let pose_messages: Vec<&MavMessage> = wire
        .messages
        .iter()
        .map(|(_, m)| m)
        .filter(|m| m.message_name() != "HEARTBEAT")
        .collect();
    assert_eq!(pose_messages.len(), expected.len());
    for (k, (a, b)) in pose_messages.iter().zip(&expected).enumerate() {
        assert!(same_pose(a, b), "message {k}: firmware {a:?}\nhost {b:?}");
    }
    // The conversion itself, against double precision.
    let mounting = Mounting::FORWARD;
    for (&i, o) in tracked.iter().zip(&odometry) {
        let (t, q) = reference_pose(&mounting, &host.records[i].camera_to_world);
        let s = if q.w < 0.0 { -1.0 } else { 1.0 };
        let got = [o.x, o.y, o.z, o.q[0], o.q[1], o.q[2], o.q[3]];
        let want = [t.x, t.y, t.z, s * q.w, s * q.i, s * q.j, s * q.k];
        for (a, b) in got.iter().zip(want) {
            assert!(
                (*a as f64 - b).abs() <= 1e-6,
                "frame {i}: {got:?} vs {want:?}"
            );
        }
        assert_eq!(
            (o.frame_id, o.child_frame_id),
            (MavFrame::MAV_FRAME_LOCAL_FRD, MavFrame::MAV_FRAME_BODY_FRD)
        );
        assert!(
            (1..=100).contains(&o.quality),
            "frame {i}: quality {}",
            o.quality
        );
        let var = [0, 6, 11, 15, 18, 20].map(|k| o.pose_covariance[k]);
        assert!(
            var.iter().all(|v| *v > 0.0 && v.is_finite()),
            "frame {i}: {var:?}"
        );
    }
    for (o, v) in odometry.iter().zip(&vpe) {
        let q = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
            o.q[0] as f64,
            o.q[1] as f64,
            o.q[2] as f64,
            o.q[3] as f64,
        ));
        let (roll, pitch, yaw) = q.euler_angles();
        for (a, b) in [v.roll, v.pitch, v.yaw].iter().zip([roll, pitch, yaw]) {
            assert!(
                (*a as f64 - b).abs() <= 1e-5,
                "{v:?} vs {roll} {pitch} {yaw}"
            );
        }
        assert_eq!((v.usec, v.reset_counter), (o.time_usec, o.reset_counter));
    }
    // reset_counter: the tracker's recoveries (and jumps between map keyframes).
    let last_reset = odometry.last().unwrap().reset_counter;
    assert_eq!(resets.recoveries() as usize, stats.recoveries, "recoveries");
    assert_eq!(last_reset as u32, resets.recoveries() + resets.jumps());
    assert!(resets.recoveries() >= 1);
    let after_dark = tracked.iter().position(|&i| i == DARK.end).unwrap();
    assert_eq!(
        odometry[after_dark].reset_counter,
        odometry[after_dark - 1].reset_counter + 1,
        "the recovery after the dark frames resets"
    );

    // HEARTBEAT at 1 Hz of board time (checked between frames: at most a frame late).
    let beats: Vec<u64> = numbers::<u64>(&log, "heartbeat ")
        .iter()
        .map(|v| v[0])
        .collect();
    assert!(log.info("heartbeat ").iter().all(|l| l.ends_with("queued")));
    assert_eq!(wire.count("HEARTBEAT"), beats.len());
    let per_tick = instructions_per_tick(&log);
    assert!(
        (per_tick - 480e6 / HZ as f64).abs() < 0.01,
        "{per_tick} instructions per clock count: the board's clock rate assumes {}",
        480e6 / HZ as f64
    );
    let ticks: Vec<Vec<f64>> = numbers::<f64>(&log, "ticks ");
    let frame_us = |v: &Vec<f64>| (v[1] + v[2] + v[3]) / (HZ as f64 / 1e6);
    let longest_frame_us = ticks.iter().map(frame_us).fold(0.0, f64::max);
    let last_capture = captures.last().unwrap().1;
    for (k, &t) in beats.iter().enumerate().skip(1) {
        let due = k as u64 * 1_000_000;
        assert!(
            t >= due && ((t - due) as f64) < 1.5 * longest_frame_us,
            "heartbeat {k} at {t} us (frames take up to {longest_frame_us:.0} us)"
        );
    }
    assert!(
        beats.len() >= 3 && last_capture < beats.len() as u64 * 1_000_000,
        "a heartbeat for every second: {beats:?}, last capture at {last_capture} us"
    );
    let rate = (beats.len() - 1) as f64 / ((beats[beats.len() - 1] - beats[0]) as f64 / 1e6);

    // Cost: the message path against the frame, and capture-to-sent.
    let stage = |k: usize| median(ticks.iter().skip(1).map(|v| v[k] * per_tick).collect());
    let (cat_i, track_i, mav_i) = (stage(1), stage(2), stage(3));
    let overhead = mav_i / (cat_i + track_i);
    let sent: Vec<Vec<f64>> = numbers::<f64>(&log, "sent ");
    assert_eq!(sent.len(), tracked.len(), "a sent line per ODOMETRY");
    assert!(log.info("unsent ").is_empty());
    for (s, &i) in sent.iter().zip(&tracked) {
        assert_eq!(s[0] as usize, i);
        let v = &ticks[i];
        let work = v[1] + v[2];
        assert!(
            s[1] >= work && s[1] <= work + v[3],
            "frame {i}: sent {} ticks, stages {v:?}",
            s[1]
        );
    }
    let latency = median(sent.iter().map(|s| s[1] * per_tick).collect());
    let done: Vec<Vec<u64>> = numbers::<u64>(&log, "link done ");
    assert_eq!(
        done,
        [vec![
            beats.len() as u64,
            tracked.len() as u64,
            tracked.len() as u64,
            0,
            std::fs::metadata(tmp.join(UART0_FILE)).unwrap().len()
        ]]
    );
    println!(
        "mavlink over UART0: {} messages ({} HEARTBEAT, {} ODOMETRY, {} VISION_POSITION_ESTIMATE), 0 CRC errors, sequence without gaps; \
         {}/{FRAMES} frames tracked, each with one ODOMETRY, poses bit-identical to the host's before conversion and within 1e-6 of double precision after; \
         reset_counter {last_reset} ({} recovery, {} keyframe-map jumps)",
        wire.messages.len(),
        beats.len(),
        odometry.len(),
        vpe.len(),
        tracked.len(),
        resets.recoveries(),
        resets.jumps(),
    );
    println!(
        "mavlink heartbeat: {} in {:.2} s of board time, {rate:.3} Hz",
        beats.len(),
        last_capture as f64 / 1e6
    );
    println!(
        "mavlink cost per frame: CAT {:.2} M + tracking {:.2} M = {:.2} M instructions; message path {:.1} k (+{:.3} %); \
         capture to sent {:.2} M instructions = {:.1} ms at 480 MHz",
        cat_i / 1e6,
        track_i / 1e6,
        (cat_i + track_i) / 1e6,
        mav_i / 1e3,
        100.0 * overhead,
        latency / 1e6,
        latency / 480e3
    );
    assert!(
        overhead <= 0.02,
        "the message path adds {:.2} %",
        100.0 * overhead
    );

    // 2. A UART that takes no bytes for a while (no VISION_POSITION_ESTIMATE).
    let run_ms = last_capture as f64 / 1e3;
    let stall_ms = ((STALL.0 * run_ms) as u64, (STALL.1 * run_ms) as u64);
    let stalled = Build {
        map: Some(&map.path),
        uart_stall: Some(stall_ms),
        ..Build::default()
    }
    .run();
    let Run {
        log: slog,
        wire: swire,
    } = run(&stalled, &tmp);
    swire.check_framing("stalled UART");
    assert_eq!(slog.info("pose "), expected_poses, "tracking changed");
    let queued = odometry_frames(&slog, "queued");
    let dropped = odometry_frames(&slog, "dropped");
    let mut all = [queued.clone(), dropped.clone()].concat();
    all.sort();
    assert_eq!(all, tracked);
    assert!(!dropped.is_empty(), "the stall drops messages:\n{slog}");
    let sodo = swire.odometry();
    assert_eq!(sodo.len(), queued.len());
    assert_eq!(swire.count("VISION_POSITION_ESTIMATE"), 0);
    // Each ODOMETRY that went out is the one of the normal run for that frame.
    for (&i, o) in queued.iter().zip(&sodo) {
        let k = tracked.iter().position(|&t| t == i).unwrap();
        let normal = MavMessage::ODOMETRY(odometry[k].clone());
        assert!(
            same_pose(&MavMessage::ODOMETRY((*o).clone()), &normal),
            "frame {i}"
        );
    }
    let beat_lines = slog.info("heartbeat ");
    let beats_dropped = beat_lines.iter().filter(|l| l.ends_with("dropped")).count();
    assert_eq!(swire.count("HEARTBEAT"), beat_lines.len() - beats_dropped);
    let sdone = &numbers::<u64>(&slog, "link done ")[0];
    assert_eq!(
        sdone[3] as usize,
        dropped.len() + beats_dropped,
        "drops counted"
    );
    assert_eq!(
        sdone[4],
        std::fs::metadata(tmp.join(UART0_FILE)).unwrap().len()
    );
    let sticks: Vec<Vec<f64>> = numbers::<f64>(&slog, "ticks ");
    let worst_mav = sticks.iter().map(|v| v[3] * per_tick).fold(0.0, f64::max);
    assert!(
        worst_mav <= 0.02 * (cat_i + track_i),
        "a full queue costs {worst_mav} instructions"
    );
    let late = numbers::<f64>(&slog, "sent ")
        .iter()
        .map(|s| s[1] * per_tick / 480e3)
        .fold(0.0, f64::max);
    println!(
        "mavlink, UART taking no bytes for {} ms: {} of {} ODOMETRY and {beats_dropped} HEARTBEAT dropped whole and counted, \
         0 CRC errors, 0 truncated frames, poses unchanged; message path at most {:.1} k instructions; latest ODOMETRY out {late:.0} ms after capture",
        stall_ms.1,
        dropped.len(),
        tracked.len(),
        worst_mav / 1e3
    );

    Build::default().run();
    std::fs::remove_dir_all(&tmp).unwrap();
}
