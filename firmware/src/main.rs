//! Firmware for QEMU `mps2-an500` (Cortex-M7): runs the same `tracker-core` visual
//! odometry as `host-sim` on frames read from the host over semihosting, and reports
//! every pose (as raw `f32` bits, for bit-for-bit comparison with the host) and the
//! SysTick count of each frame.
//!
//! # Frame stream (`frames.bin`, little-endian)
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `CATFRM01` |
//! | 8 | 4 | width (u32), must equal [`WIDTH`] |
//! | 12 | 4 | height (u32), must equal [`HEIGHT`] |
//! | 16 | 4 | frame count (u32) |
//! | 20 | 16 | fx, fy, cx, cy (f32) |
//! | 36 | 48 | initial camera-to-world pose: rotation row-major (9 f32), translation (3 f32) |
//! | 84 | ... | per frame: `width*height` gray bytes, then `width*height` depths (f32, metres) |
//!
//! Output lines (semihosting stdout): `calibrate <instructions> instructions <ticks> ticks`
//! (a 2-instruction loop run 500 000 times, to convert SysTick counts into executed
//! instructions), `pose <i> <status> <12 hex words>` and `ticks <i> <systick counts>`;
//! a bad or missing stream is reported and the firmware exits with a failure code.
#![no_std]
#![no_main]

mod semihost;

use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::{entry, exception};
use cortex_m_semihosting::{debug, hprintln};
use semihost::HostFile;
use tracker_core::{
    Buffers, Config, Frame, Gray, KeyPoint, Mat3, PinholeCamera, Se3, So3, Status, Tracker, Vec3,
};

/// Frame width the firmware is built for.
pub const WIDTH: usize = 160;
/// Frame height the firmware is built for.
pub const HEIGHT: usize = 120;
const PIXELS: usize = WIDTH * HEIGHT;
const LEVELS: usize = 4;
const FLOATS: usize = Buffers::<(), ()>::f32_len(WIDTH, HEIGHT, LEVELS);
const POINTS: usize = 1200 + 600 + 300 + 150;
const HEADER: usize = 84;

static mut TRACKER_FLOATS: [f32; FLOATS] = [0.0; FLOATS];
static mut TRACKER_POINTS: [KeyPoint; POINTS] = [KeyPoint::ZERO; POINTS];
static mut GRAY: [u8; PIXELS] = [0; PIXELS];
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

fn fail(msg: &str) -> ! {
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

#[entry]
fn main() -> ! {
    let mut core = cortex_m::Peripherals::take().unwrap_or_else(|| fail("peripherals taken twice"));
    core.SYST.set_clock_source(SystClkSource::Core);
    core.SYST.set_reload(RELOAD);
    core.SYST.clear_current();
    core.SYST.enable_interrupt();
    core.SYST.enable_counter();

    hprintln!(
        "firmware: tracker-core {}, {}x{}",
        tracker_core::VERSION,
        WIDTH,
        HEIGHT
    );
    // Calibration: a loop of exactly 2 instructions per iteration, so the host can turn
    // SysTick counts into executed instructions (under `-icount` they are proportional).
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
    let mut file =
        HostFile::open(b"frames.bin\0").unwrap_or_else(|_| fail("cannot open frames.bin"));
    let mut header = [0u8; HEADER];
    file.read_exact(&mut header)
        .unwrap_or_else(|_| fail("frames.bin: truncated header"));
    if &header[..8] != b"CATFRM01" {
        fail("frames.bin: bad magic");
    }
    if u32_at(&header, 8) as usize != WIDTH || u32_at(&header, 12) as usize != HEIGHT {
        fail("frames.bin: frame size differs from the firmware's");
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
    let t = Vec3::new(
        f32_at(&header, 72),
        f32_at(&header, 76),
        f32_at(&header, 80),
    );
    let initial = Se3::new(So3 { matrix: m }, t);

    // SAFETY: `main` runs once and these statics are only ever borrowed here, so each
    // mutable reference is unique for the rest of the program.
    let (floats, points, gray, depth_bytes, depth) = unsafe {
        (
            &mut *core::ptr::addr_of_mut!(TRACKER_FLOATS),
            &mut *core::ptr::addr_of_mut!(TRACKER_POINTS),
            &mut *core::ptr::addr_of_mut!(GRAY),
            &mut *core::ptr::addr_of_mut!(DEPTH_BYTES),
            &mut *core::ptr::addr_of_mut!(DEPTH),
        )
    };
    let cfg = Config::embedded();
    let mut tracker = Tracker::new(cfg, camera, WIDTH, HEIGHT, Buffers { floats, points })
        .unwrap_or_else(|_| fail("tracker rejected the configuration"));
    tracker.reset(initial);

    for i in 0..count {
        if file.read_exact(gray).is_err() || file.read_exact(depth_bytes).is_err() {
            fail("frames.bin: truncated frame data");
        }
        for (k, d) in depth.iter_mut().enumerate() {
            *d = f32_at(depth_bytes, 4 * k);
        }
        let start = ticks();
        let r = tracker
            .track(&Frame {
                gray: Gray::U8(gray),
                depth,
            })
            .unwrap_or_else(|_| fail("frame size"));
        let spent = ticks() - start;
        let status = match r.status {
            Status::Tracked => "tracked",
            Status::Lost(_) => "lost",
        };
        let rm = &r.camera_to_world.rotation.matrix.0;
        let tv = r.camera_to_world.translation;
        let w = |v: f32| v.to_bits();
        hprintln!(
            "pose {} {} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x} {:08x}",
            i,
            status,
            w(rm[0][0]),
            w(rm[0][1]),
            w(rm[0][2]),
            w(rm[1][0]),
            w(rm[1][1]),
            w(rm[1][2]),
            w(rm[2][0]),
            w(rm[2][1]),
            w(rm[2][2]),
            w(tv.x),
            w(tv.y),
            w(tv.z)
        );
        hprintln!("ticks {} {}", i, spent);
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
