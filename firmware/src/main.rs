//! Firmware for QEMU `mps2-an500` (Cortex-M7): the same int8 CAT (`cat-int8`, DSP
//! kernels) and tracker (`tracker-core`) as `host-sim`, on frames read from the host over
//! semihosting. It reports every CAT output (CRC-32) and pose (raw `f32` bits) so the host
//! can compare them byte for byte, and the SysTick count of each stage.
//!
//! The model blob and the keyframe map are embedded in flash at build time (see
//! `build.rs`) and checked once at boot; a corrupt or missing one is reported and the
//! firmware halts with a failure code.
//!
//! # Frame stream (`frames.bin`, little-endian)
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `CATFRM02` |
//! | 8 | 4 | width (u32), must equal [`WIDTH`] |
//! | 12 | 4 | height (u32), must equal [`HEIGHT`] |
//! | 16 | 4 | frame count (u32) |
//! | 20 | 16 | fx, fy, cx, cy (f32) |
//! | 36 | 48 | initial camera-to-world pose: rotation row-major (9 f32), translation (3 f32) |
//! | 84 | 4 | mode (u32): bit 0 = run the CAT first, bit 1 = relocalize against the embedded map (else VO) |
//! | 88 | ... | per frame: `width*height` gray bytes, then `width*height` depths (f32, metres) |
//!
//! Output lines (semihosting stdout): `calibrate <instructions> instructions <ticks> ticks`
//! (a 2-instruction loop, to turn SysTick counts into executed instructions under
//! `-icount`), then per frame `cat <i> <crc32 hex>` (with the CAT), `pose <i> <status>
//! <12 hex words>` and `ticks <i> <cat ticks> <track ticks>`, and `done <count>`.
#![no_std]
#![no_main]

mod semihost;

use cat_int8::kernels::dsp::Dsp;
use cat_int8::{Model, UNetConfig};
use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::{entry, exception};
use cortex_m_semihosting::{debug, hprintln};
use semihost::HostFile;
use tracker_core::map::{MapMeta, MapView};
use tracker_core::reloc::Relocalizer;
use tracker_core::{
    Buffers, Config, Frame, Gray, KeyPoint, Mat3, PinholeCamera, Se3, So3, Status, TrackResult,
    Tracker, Vec3,
};

/// Frame width (the micro CAT's input width).
pub const WIDTH: usize = 128;
/// Frame height (the micro CAT's input height).
pub const HEIGHT: usize = 96;
const PIXELS: usize = WIDTH * HEIGHT;
const LEVELS: usize = 4;
const FLOATS: usize = Buffers::<(), ()>::f32_len(WIDTH, HEIGHT, LEVELS);
const POINTS: usize = 1200 + 600 + 300 + 150;
const HEADER: usize = 88;
const CAT_CONFIG: UNetConfig = UNetConfig::micro();
const ARENA: usize = match cat_int8::plan::arena_bytes(&CAT_CONFIG) {
    Ok(n) => n,
    Err(_) => panic!("the micro configuration has an arena plan"),
};

/// The int8 CAT blob, in flash.
static MODEL: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/model.cat8"));
/// The keyframe map for relocalization, in flash (empty when none was embedded).
static MAP: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/map.bin"));

static mut TRACKER_FLOATS: [f32; FLOATS] = [0.0; FLOATS];
static mut TRACKER_POINTS: [KeyPoint; POINTS] = [KeyPoint::ZERO; POINTS];
static mut CAT_ARENA: [u8; ARENA] = [0; ARENA];
static mut GRAY: [u8; PIXELS] = [0; PIXELS];
static mut CAT_OUT: [u8; PIXELS] = [0; PIXELS];
static mut DEPTH_BYTES: [u8; 4 * PIXELS] = [0; 4 * PIXELS];
static mut DEPTH: [f32; PIXELS] = [0.0; PIXELS];

/// SysTick wrap-arounds (the counter is 24 bits).
static WRAPS: AtomicU32 = AtomicU32::new(0);
const RELOAD: u32 = 0x00ff_ffff;

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// SysTick counts since start (wrap-arounds counted by the exception handler).
fn ticks() -> u64 {
    loop {
        let w = WRAPS.load(Ordering::Relaxed);
        let v = cortex_m::peripheral::SYST::get_current();
        if WRAPS.load(Ordering::Relaxed) == w {
            return w as u64 * (RELOAD as u64 + 1) + (RELOAD - v) as u64;
        }
    }
}

fn fail(msg: &dyn core::fmt::Display) -> ! {
    hprintln!("error: {}", msg);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}

fn f32_at(b: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

fn report(i: u32, r: &TrackResult) {
    let status = match r.status {
        Status::Tracked => "tracked",
        Status::Lost(_) => "lost",
    };
    let m = &r.camera_to_world.rotation.matrix.0;
    let t = r.camera_to_world.translation;
    let w = |v: f32| v.to_bits();
    hprintln!(
        "pose {} {} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x}",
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

/// Either tracker, behind one call.
enum Localizer<'m> {
    Vo(Tracker<&'static mut [f32; FLOATS], &'static mut [KeyPoint; POINTS]>),
    Reloc(
        Relocalizer<'m, MapView<'m>, &'static mut [f32; FLOATS], &'static mut [KeyPoint; POINTS]>,
    ),
}

#[entry]
fn main() -> ! {
    let mut core =
        cortex_m::Peripherals::take().unwrap_or_else(|| fail(&"peripherals taken twice"));
    core.SYST.set_clock_source(SystClkSource::Core);
    core.SYST.set_reload(RELOAD);
    core.SYST.clear_current();
    core.SYST.enable_interrupt();
    core.SYST.enable_counter();

    hprintln!(
        "firmware: tracker-core {}, {}x{}, model {} B, map {} B, arena {} B",
        tracker_core::VERSION,
        WIDTH,
        HEIGHT,
        MODEL.len(),
        MAP.len(),
        ARENA
    );
    // Calibration: exactly 2 instructions per iteration.
    let start = ticks();
    let mut n: u32 = 500_000;
    // SAFETY: a register-only countdown loop; no memory is touched.
    unsafe {
        core::arch::asm!("1:", "subs {0}, {0}, #1", "bne 1b", inout(reg) n);
    }
    let _ = n;
    hprintln!(
        "calibrate {} instructions {} ticks",
        1_000_000u32,
        ticks() - start
    );

    let model =
        Model::parse(MODEL).unwrap_or_else(|e| fail(&format_args!("model blob rejected: {}", e)));
    if model.config() != CAT_CONFIG {
        fail(&"model blob is not the micro configuration this firmware is built for");
    }

    let mut file =
        HostFile::open(b"frames.bin\0").unwrap_or_else(|_| fail(&"cannot open frames.bin"));
    let mut header = [0u8; HEADER];
    file.read_exact(&mut header)
        .unwrap_or_else(|_| fail(&"frames.bin: truncated header"));
    if &header[..8] != b"CATFRM02" {
        fail(&"frames.bin: bad magic");
    }
    if u32_at(&header, 8) as usize != WIDTH || u32_at(&header, 12) as usize != HEIGHT {
        fail(&"frames.bin: frame size differs from the firmware's");
    }
    let count = u32_at(&header, 16);
    let camera = PinholeCamera::new(
        f32_at(&header, 20),
        f32_at(&header, 24),
        f32_at(&header, 28),
        f32_at(&header, 32),
    );
    let mut m = Mat3::IDENTITY;
    for (k, v) in m.0.iter_mut().flatten().enumerate() {
        *v = f32_at(&header, 36 + 4 * k);
    }
    let initial = Se3::new(
        So3 { matrix: m },
        Vec3::new(
            f32_at(&header, 72),
            f32_at(&header, 76),
            f32_at(&header, 80),
        ),
    );
    let mode = u32_at(&header, 84);
    let use_cat = mode & 1 != 0;

    // SAFETY: `main` runs once and these statics are only ever borrowed here, so each
    // mutable reference is unique for the rest of the program.
    let (floats, points, arena, gray, cat_out, depth_bytes, depth) = unsafe {
        (
            &mut *core::ptr::addr_of_mut!(TRACKER_FLOATS),
            &mut *core::ptr::addr_of_mut!(TRACKER_POINTS),
            &mut *core::ptr::addr_of_mut!(CAT_ARENA),
            &mut *core::ptr::addr_of_mut!(GRAY),
            &mut *core::ptr::addr_of_mut!(CAT_OUT),
            &mut *core::ptr::addr_of_mut!(DEPTH_BYTES),
            &mut *core::ptr::addr_of_mut!(DEPTH),
        )
    };
    let cfg = Config::embedded();
    let buffers = Buffers { floats, points };
    let meta = MapMeta {
        camera,
        width: WIDTH,
        height: HEIGHT,
        levels: cfg.levels,
        depth: cfg.depth,
    };
    let view;
    let mut localizer = if mode & 2 != 0 {
        if MAP.is_empty() {
            fail(&"relocalization asked for, but no map is embedded in the image");
        }
        view = MapView::parse(MAP, &meta)
            .unwrap_or_else(|e| fail(&format_args!("map rejected: {}", e)));
        Localizer::Reloc(
            Relocalizer::new(&view, cfg, buffers, initial)
                .unwrap_or_else(|e| fail(&format_args!("relocalizer: {}", e))),
        )
    } else {
        let mut t = Tracker::new(cfg, camera, WIDTH, HEIGHT, buffers)
            .unwrap_or_else(|e| fail(&format_args!("tracker: {}", e)));
        t.reset(initial);
        Localizer::Vo(t)
    };

    for i in 0..count {
        if file.read_exact(gray).is_err() || file.read_exact(depth_bytes).is_err() {
            fail(&"frames.bin: truncated frame data");
        }
        for (k, d) in depth.iter_mut().enumerate() {
            *d = f32_at(depth_bytes, 4 * k);
        }
        let t0 = ticks();
        let image: &[u8] = if use_cat {
            cat_int8::run_with(&Dsp, &model, gray, cat_out, arena)
                .unwrap_or_else(|e| fail(&format_args!("CAT: {}", e)));
            hprintln!("cat {} {:08x}", i, tracker_core::crc32::crc32(cat_out));
            cat_out
        } else {
            gray
        };
        let t1 = ticks();
        let r = match &mut localizer {
            Localizer::Vo(t) => t.track(&Frame {
                gray: Gray::U8(image),
                depth,
            }),
            Localizer::Reloc(r) => r.track(Gray::U8(image)).map(|r| r.track),
        }
        .unwrap_or_else(|e| fail(&format_args!("frame {}: {}", i, e)));
        let t2 = ticks();
        report(i, &r);
        hprintln!("ticks {} {} {}", i, t1 - t0, t2 - t1);
    }
    hprintln!("done {}", count);
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("firmware panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
