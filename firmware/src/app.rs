//! The application, the same on every board: check the embedded model blob (and map), then
//! for each frame run the int8 CAT (DSP kernels) and the tracker (VO, or relocalization
//! against the embedded map), drive the status output and log the results.
//!
//! # Log (defmt, `info` level)
//! - `firmware <board>: tracker-core <version>, 128x96, model <n> B, map <n> B, arena <n> B`
//! - `calibrate 1000000 instructions <n> ticks`: a 2-instruction loop timed with the board
//!   clock, to turn clock counts into executed instructions (under QEMU `-icount`) or to
//!   give cycles per instruction (DWT on hardware);
//! - per frame `i`: `cat <i> <crc32 hex>` (with the CAT: CRC-32 of its output), `pose <i>
//!   <tracked|lost> <12 hex words>` (the raw `f32` bits of the camera-to-world rotation,
//!   row-major, then translation), `ticks <i> <CAT ticks> <tracking ticks> <message
//!   ticks>` (the last: building and queueing the frame's MAVLink messages and starting
//!   the link), and the autopilot link's lines ([`crate::mav`]);
//! - a frame the camera lost with a transient error: `frame <i> skipped: <why>` (`warn`),
//!   and `skipped <n>` at the end; [`MAX_CAMERA_ERRORS_IN_A_ROW`] in a row halt the board;
//! - `done <frames>` at the end of a finite session; any failure is one `error` line
//!   (see [`Failure`]) and the board halts.

use crate::board::{
    CatKernels, Clock, FrameSource, Link, Session, TxProducer, HEIGHT, PIXELS, WIDTH,
};
use crate::mav::Mav;
use cat_int8::{FormatError, Model, RunError, UNetConfig};
use core::mem::MaybeUninit;
use core::sync::atomic::{AtomicBool, Ordering};
use defmt::Display2Format;
use embedded_hal::digital::{OutputPin, PinState};
use tracker_core::map::{MapError, MapMeta, MapView};
use tracker_core::reloc::{RelocError, Relocalizer};
use tracker_core::{
    Buffers, Config, Frame, Gray, KeyPoint, Se3, Status, TrackError, TrackResult, Tracker,
};

/// The tracker preset the board runs, with the storage for the refinement of the CAT's
/// poses on the camera's own frames (`tracker_core::vo`, "Refinement on the raw image":
/// on in visual odometry with the CAT); every buffer size below follows from it.
const PRESET: Config = {
    let mut c = Config::embedded();
    c.refine = true;
    c
};
const FLOATS: usize = Buffers::<(), ()>::f32_len(WIDTH, HEIGHT, PRESET.levels);
const POINTS: usize = Buffers::<(), ()>::points_len(&PRESET);
const CAT_CONFIG: UNetConfig = UNetConfig::micro();
const ARENA: usize = match cat_int8::plan::arena_bytes(&CAT_CONFIG) {
    Ok(n) => n,
    Err(_) => panic!("the micro configuration has an arena plan"),
};
// The preset, the CAT and the board's frame must fit together; checked at build time, so a
// change to one of them that breaks the others fails the build instead of the board.
const _: () = {
    assert!(
        tracker_core::pyramid::supports(WIDTH, HEIGHT, PRESET.levels),
        "the board's frame is too small for the preset's pyramid levels"
    );
    assert!(
        CAT_CONFIG.width as usize == WIDTH && CAT_CONFIG.height as usize == HEIGHT,
        "the CAT's input size is not the board's frame size"
    );
    assert!(
        CAT_CONFIG.in_channels == 1 && CAT_CONFIG.out_channels == 1,
        "the board feeds the CAT gray frames and tracks its gray output"
    );
    assert!(POINTS > 0, "the preset selects no keyframe points");
};

/// The int8 CAT blob, in flash (on the Cortex-M55 board in the SRAM section `.blobs`:
/// its 512 KiB ITCM, where the image must start, holds the code).
#[cfg_attr(feature = "qemu-mps3-an547", link_section = ".blobs")]
static MODEL_BYTES: [u8; include_bytes!(concat!(env!("OUT_DIR"), "/model.cat8")).len()] =
    *include_bytes!(concat!(env!("OUT_DIR"), "/model.cat8"));
static MODEL: &[u8] = &MODEL_BYTES;
/// The keyframe map for relocalization, in flash (empty when none was embedded; in
/// `.blobs` as the model on the Cortex-M55 board).
#[cfg_attr(feature = "qemu-mps3-an547", link_section = ".blobs")]
static MAP_BYTES: [u8; include_bytes!(concat!(env!("OUT_DIR"), "/map.bin")).len()] =
    *include_bytes!(concat!(env!("OUT_DIR"), "/map.bin"));
static MAP: &[u8] = &MAP_BYTES;

/// The application's RAM: tracker buffers, the CAT arena and the CAT output frame. Every
/// field is made of `f32` and `u8` only (`KeyPoint` is 13 `f32`), so all-zero bytes are a
/// valid value.
struct AppRam {
    floats: [f32; FLOATS],
    points: [KeyPoint; POINTS],
    arena: [u8; ARENA],
    cat_out: [u8; PIXELS],
}

/// The storage of [`AppRam`], in section `.app_ram`, which each board's `memory.x` places
/// in its largest RAM block (NOLOAD: the start-up code leaves it alone; [`take_ram`]
/// zeroes it).
#[link_section = ".app_ram"]
static mut RAM: MaybeUninit<AppRam> = MaybeUninit::uninit();
static RAM_TAKEN: AtomicBool = AtomicBool::new(false);

/// The application's RAM, zeroed, the first time; `None` after.
fn take_ram() -> Option<&'static mut AppRam> {
    if RAM_TAKEN.swap(true, Ordering::AcqRel) {
        return None;
    }
    let ram = core::ptr::addr_of_mut!(RAM).cast::<AppRam>();
    // SAFETY: the flag was clear, so no reference to the storage exists and none will be
    // made again; all-zero bytes are a valid `AppRam` (see its docs).
    unsafe {
        ram.write_bytes(0, 1);
        Some(&mut *ram)
    }
}

/// Transient camera errors in a row (see [`crate::board::FrameSource::is_transient`]) at
/// which the board halts; fewer are skipped (each logged as a `warn` line, the total as
/// `skipped N` at the end).
pub const MAX_CAMERA_ERRORS_IN_A_ROW: u32 = 3;

/// Why the application stopped; logged as one `error` line before the board halts.
#[derive(Debug)]
pub enum Failure<E> {
    /// The application's RAM was already handed out ([`run`] called twice).
    RamTaken,
    /// The embedded model blob failed its checks.
    Model(FormatError),
    /// The blob is valid but not the `micro` configuration the buffers are sized for.
    ModelConfig,
    /// The frame source failed.
    Source(E),
    /// Relocalization was asked for but the image holds no map.
    NoMap,
    /// The embedded map failed its checks.
    Map(MapError),
    /// The relocalizer rejected the map or its buffers.
    Reloc(RelocError),
    /// The odometry tracker rejected the camera or its buffers.
    Tracker(TrackError),
    /// Visual odometry was asked for but the frame came without depth.
    NoDepth,
    /// The CAT failed on a frame.
    Cat(u32, RunError),
    /// Tracking failed on a frame.
    Track(u32, TrackError),
    /// The status output could not be driven.
    Status,
}

impl<E: defmt::Format> defmt::Format for Failure<E> {
    fn format(&self, f: defmt::Formatter) {
        match self {
            Failure::RamTaken => defmt::write!(f, "application RAM taken twice"),
            Failure::Model(e) => defmt::write!(f, "model blob rejected: {}", Display2Format(e)),
            Failure::ModelConfig => defmt::write!(
                f,
                "model blob is not the micro configuration this firmware is built for"
            ),
            Failure::Source(e) => defmt::write!(f, "frame source: {}", e),
            Failure::NoMap => defmt::write!(
                f,
                "relocalization asked for, but no map is embedded in the image"
            ),
            Failure::Map(e) => defmt::write!(f, "map rejected: {}", Display2Format(e)),
            Failure::Reloc(e) => defmt::write!(f, "relocalizer: {}", Display2Format(e)),
            Failure::Tracker(e) => defmt::write!(f, "tracker: {}", Display2Format(e)),
            Failure::NoDepth => defmt::write!(
                f,
                "visual odometry needs depth, and this frame source gives none"
            ),
            Failure::Cat(i, e) => defmt::write!(f, "frame {}: CAT: {}", i, Display2Format(e)),
            Failure::Track(i, e) => defmt::write!(f, "frame {}: {}", i, Display2Format(e)),
            Failure::Status => defmt::write!(f, "status output failed"),
        }
    }
}

/// Either tracker, behind one call.
enum Localizer<'m> {
    Vo(Tracker<&'static mut [f32; FLOATS], &'static mut [KeyPoint; POINTS]>),
    Reloc(
        Relocalizer<'m, MapView<'m>, &'static mut [f32; FLOATS], &'static mut [KeyPoint; POINTS]>,
    ),
}

/// Clock counts of 1 000 000 executed instructions (a 2-instruction loop).
fn calibrate(clock: &mut impl Clock) -> u64 {
    let start = clock.now();
    let mut n: u32 = 500_000;
    // SAFETY: a register-only countdown loop; no memory is touched.
    unsafe {
        core::arch::asm!("1:", "subs {0}, {0}, #1", "bne 1b", inout(reg) n);
    }
    let _ = n;
    clock.now() - start
}

fn report(i: u32, r: &TrackResult) {
    let status = match r.status {
        Status::Tracked => "tracked",
        Status::Lost(_) => "lost",
    };
    let m = &r.camera_to_world.rotation.matrix.0;
    let t = r.camera_to_world.translation;
    let w = |v: f32| v.to_bits();
    defmt::info!(
        "pose {=u32} {=str} {=u32:08x} {=u32:08x} {=u32:08x} {=u32:08x} {=u32:08x} {=u32:08x} {=u32:08x} {=u32:08x} {=u32:08x} {=u32:08x} {=u32:08x} {=u32:08x}",
        i,
        status,
        w(m[0][0]),
        w(m[0][1]),
        w(m[0][2]),
        w(m[1][0]),
        w(m[1][1]),
        w(m[1][2]),
        w(m[2][0]),
        w(m[2][1]),
        w(m[2][2]),
        w(t.x),
        w(t.y),
        w(t.z)
    );
}

/// Runs the session the frame source announces on `board`'s parts, sending each tracked
/// pose over `link` (queued in `tx`); returns the number of frames processed (a camera
/// without a frame count runs until power-off).
///
/// # Errors
/// The first [`Failure`]; nothing is left half-reported (each frame's lines come after it
/// is processed).
pub fn run<S: FrameSource, C: Clock, L: OutputPin, K: Link>(
    board: &str,
    source: &mut S,
    clock: &mut C,
    status: &mut L,
    link: K,
    tx: TxProducer,
) -> Result<u32, Failure<S::Error>> {
    defmt::info!(
        "firmware {=str}: tracker-core {=str}, {=usize}x{=usize}, model {=usize} B, map {=usize} B, arena {=usize} B",
        board,
        tracker_core::VERSION,
        WIDTH,
        HEIGHT,
        MODEL.len(),
        MAP.len(),
        ARENA
    );
    defmt::info!(
        "calibrate {=u32} instructions {=u64} ticks",
        1_000_000u32,
        calibrate(clock)
    );
    let model = Model::parse(MODEL).map_err(Failure::Model)?;
    if model.config() != CAT_CONFIG {
        return Err(Failure::ModelConfig);
    }
    let AppRam {
        floats,
        points,
        arena,
        cat_out,
    } = take_ram().ok_or(Failure::RamTaken)?;

    let Session {
        camera,
        initial,
        mode,
        frames,
    } = source.session().map_err(Failure::Source)?;
    let mut cfg = PRESET;
    cfg.align.affine = mode.affine;
    // Without the CAT the tracked image is the frame itself: nothing to refine on.
    cfg.refine = mode.cat;
    let buffers = Buffers { floats, points };
    let meta = MapMeta {
        camera,
        width: WIDTH,
        height: HEIGHT,
        levels: cfg.levels,
        depth: cfg.depth,
    };
    let view;
    let mut localizer = if mode.reloc {
        if MAP.is_empty() {
            return Err(Failure::NoMap);
        }
        view = MapView::parse(MAP, &meta).map_err(Failure::Map)?;
        let start = initial
            .or_else(|| view.keyframe(0).map(|k| k.camera_to_world))
            .unwrap_or(Se3::IDENTITY);
        Localizer::Reloc(Relocalizer::new(&view, cfg, buffers, start).map_err(Failure::Reloc)?)
    } else {
        let mut t = Tracker::new(cfg, camera, WIDTH, HEIGHT, buffers).map_err(Failure::Tracker)?;
        t.reset(initial.unwrap_or(Se3::IDENTITY));
        Localizer::Vo(t)
    };

    let mut mav = Mav::new(link, tx, cfg.quality, C::HZ);
    mav.tick(clock.now());
    let mut i = 0u32;
    let (mut skipped, mut in_a_row) = (0u32, 0u32);
    while frames.is_none_or(|n| i < n) {
        let frame = match source.next_frame() {
            Ok(frame) => frame,
            Err(e) if S::is_transient(&e) && in_a_row + 1 < MAX_CAMERA_ERRORS_IN_A_ROW => {
                defmt::warn!("frame {=u32} skipped: {}", i, e);
                (skipped, in_a_row) = (skipped + 1, in_a_row + 1);
                i = i.wrapping_add(1);
                continue;
            }
            Err(e) => return Err(Failure::Source(e)),
        };
        in_a_row = 0;
        let t0 = clock.now();
        let raw = frame.gray;
        let image: &[u8] = if mode.cat {
            cat_int8::run_with(&CatKernels, &model, frame.gray, cat_out, arena)
                .map_err(|e| Failure::Cat(i, e))?;
            cat_out
        } else {
            frame.gray
        };
        let t1 = clock.now();
        // The result, and the keyframe it was aligned against (pose and map index).
        let (r, reference, keyframe) = match &mut localizer {
            Localizer::Vo(t) => {
                let reference = t.keyframe().map(|k| k.camera_to_world);
                let frame = Frame {
                    gray: Gray::U8(image),
                    depth: frame.depth.ok_or(Failure::NoDepth)?,
                };
                // The camera's own frame, for the refinement of the CAT's pose (not used
                // without the CAT, `cfg.refine` off).
                let r = t
                    .track_refined(&frame, Gray::U8(raw))
                    .map_err(|e| Failure::Track(i, e))?;
                (r, reference, None)
            }
            Localizer::Reloc(r) => {
                // Refined on the map's raw-image points where it has them.
                let res = r
                    .track_refined(Gray::U8(image), Gray::U8(raw))
                    .map_err(|e| Failure::Track(i, e))?;
                let reference = res.keyframe.and_then(|k| r.map().keyframe(k));
                (
                    res.track,
                    reference.map(|k| k.camera_to_world),
                    res.keyframe,
                )
            }
        };
        let t2 = clock.now();
        let t3 = mav.frame(clock, i, t0, &r, reference, keyframe);
        status
            .set_state(PinState::from(r.status == Status::Tracked))
            .map_err(|_| Failure::Status)?;
        if mode.cat {
            defmt::info!("cat {=u32} {=u32:08x}", i, tracker_core::crc32(cat_out));
        }
        report(i, &r);
        defmt::info!(
            "ticks {=u32} {=u64} {=u64} {=u64}",
            i,
            t1 - t0,
            t2 - t1,
            t3 - t2
        );
        mav.tick(clock.now());
        i = i.wrapping_add(1);
    }
    mav.finish(clock);
    if skipped > 0 {
        defmt::info!("skipped {=u32}", skipped);
    }
    Ok(i)
}
