//! QEMU `mps2-an500` (Cortex-M7), or `mps3-an547` (Cortex-M55, feature
//! `qemu-mps3-an547`): frames from a host file over semihosting, the SysTick counter as
//! the clock, the FPGA I/O LED 0 as the status output; the log (defmt over semihosting)
//! goes to QEMU's standard output and the run ends with a semihosting exit. The two
//! machines differ only in the LED register's address (and the memory map, in
//! `boards/*/memory.x`).
//!
//! # Frame stream (`frames.bin` in QEMU's working folder, little-endian)
//! Written by `host_sim::stream::encode`.
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `CATFRM02` |
//! | 8 | 4 | width (u32), must equal [`WIDTH`] |
//! | 12 | 4 | height (u32), must equal [`HEIGHT`] |
//! | 16 | 4 | frame count (u32) |
//! | 20 | 16 | fx, fy, cx, cy (f32) |
//! | 36 | 48 | initial camera-to-world pose: rotation row-major (9 f32), translation (3 f32) |
//! | 84 | 4 | mode (u32): bit 0 = run the CAT first, bit 1 = relocalize against the embedded map (else VO); other bits must be 0 |
//! | 88 | ... | per frame: `width*height` gray bytes, then `width*height` depths (f32, metres) |
//!
//! Under `-icount shift=0` QEMU advances SysTick by one count per executed instruction
//! (the application's calibration loop measures the ratio), so the per-stage counts are
//! deterministic.

use super::{Clock, FrameRef, FrameSource, Mode, Once, Session, HEIGHT, PIXELS, WIDTH};
use core::convert::Infallible;
use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::SYST;
use cortex_m_rt::exception;
use defmt_semihosting as _;
use embedded_hal::digital::{ErrorType, OutputPin};
use semihosting::fs::File;
use semihosting::io::Read;
use tracker_core::{Mat3, PinholeCamera, Se3, So3, Vec3};

/// The board's name in the log.
#[cfg(not(feature = "qemu-mps3-an547"))]
pub const NAME: &str = "qemu-mps2-an500";
/// The board's name in the log.
#[cfg(feature = "qemu-mps3-an547")]
pub const NAME: &str = "qemu-mps3-an547";

const HEADER: usize = 88;
const MAGIC: &[u8; 8] = b"CATFRM02";

/// The board's parts for the application.
pub struct Board {
    /// Frames from `frames.bin` over semihosting.
    pub camera: HostFrames,
    /// SysTick, extended to 64 bits.
    pub clock: SysTickClock,
    /// FPGA I/O LED 0.
    pub status: FpgaLed,
}

static GRAY: Once<[u8; PIXELS]> = Once::new([0; PIXELS]);
static DEPTH: Once<[f32; PIXELS]> = Once::new([0.0; PIXELS]);

/// Configures SysTick and hands out the parts; fails when called twice.
pub fn init() -> Result<Board, &'static str> {
    let core = cortex_m::Peripherals::take().ok_or("board: peripherals taken twice")?;
    let mut syst = core.SYST;
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(RELOAD);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
    // The counter reads 0 until its first reload from RELOAD: wait for it, or the clock's
    // first reading would be RELOAD counts ahead of the next one.
    while SYST::get_current() == 0 {}
    Ok(Board {
        camera: HostFrames {
            file: None,
            gray: GRAY.take().ok_or("board: frame buffer taken twice")?,
            depth: DEPTH.take().ok_or("board: depth buffer taken twice")?,
        },
        clock: SysTickClock,
        status: FpgaLed,
    })
}

/// Ends the run: a semihosting exit with status 0 (`ok`) or 1.
pub fn halt(ok: bool) -> ! {
    semihosting::process::exit(if ok { 0 } else { 1 })
}

/// The frame stream `frames.bin`, read over semihosting.
pub struct HostFrames {
    file: Option<File>,
    gray: &'static mut [u8; PIXELS],
    depth: &'static mut [f32; PIXELS],
}

fn f32_at(b: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

fn u32_at(b: &[u8], i: usize) -> u32 {
    u32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

impl FrameSource for HostFrames {
    type Error = &'static str;

    fn session(&mut self) -> Result<Session, &'static str> {
        let mut file = File::open(c"frames.bin").map_err(|_| "cannot open frames.bin")?;
        let mut header = [0u8; HEADER];
        file.read_exact(&mut header)
            .map_err(|_| "frames.bin: truncated header")?;
        if &header[..8] != MAGIC {
            return Err("frames.bin: bad magic");
        }
        if u32_at(&header, 8) as usize != WIDTH || u32_at(&header, 12) as usize != HEIGHT {
            return Err("frames.bin: frame size differs from the firmware's");
        }
        let mode = u32_at(&header, 84);
        if mode & !3 != 0 {
            return Err("frames.bin: unknown mode bits");
        }
        let mut m = Mat3::IDENTITY;
        for (k, v) in m.0.iter_mut().flatten().enumerate() {
            *v = f32_at(&header, 36 + 4 * k);
        }
        let t = Vec3::new(
            f32_at(&header, 72),
            f32_at(&header, 76),
            f32_at(&header, 80),
        );
        self.file = Some(file);
        Ok(Session {
            camera: PinholeCamera::new(
                f32_at(&header, 20),
                f32_at(&header, 24),
                f32_at(&header, 28),
                f32_at(&header, 32),
            ),
            initial: Some(Se3::new(So3 { matrix: m }, t)),
            mode: Mode {
                cat: mode & 1 != 0,
                reloc: mode & 2 != 0,
            },
            frames: Some(u32_at(&header, 16)),
        })
    }

    fn next_frame(&mut self) -> Result<FrameRef<'_>, &'static str> {
        const TRUNCATED: &str = "frames.bin: truncated frame data";
        let file = self.file.as_mut().ok_or("frames.bin: no session")?;
        file.read_exact(self.gray).map_err(|_| TRUNCATED)?;
        // Depth in chunks through a small stack buffer (no second frame-sized buffer).
        let mut chunk = [0u8; 1024];
        for out in self.depth.chunks_mut(chunk.len() / 4) {
            let bytes = &mut chunk[..4 * out.len()];
            file.read_exact(bytes).map_err(|_| TRUNCATED)?;
            for (k, d) in out.iter_mut().enumerate() {
                *d = f32_at(bytes, 4 * k);
            }
        }
        Ok(FrameRef {
            gray: self.gray,
            depth: Some(self.depth),
        })
    }
}

/// SysTick wrap-arounds (the counter is 24 bits).
static WRAPS: AtomicU32 = AtomicU32::new(0);
const RELOAD: u32 = 0x00ff_ffff;

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// SysTick counts since [`init`], wrap-arounds counted by the exception handler.
pub struct SysTickClock;

impl Clock for SysTickClock {
    fn now(&mut self) -> u64 {
        loop {
            let w = WRAPS.load(Ordering::Relaxed);
            let v = SYST::get_current();
            if WRAPS.load(Ordering::Relaxed) == w {
                return w as u64 * (RELOAD as u64 + 1) + (RELOAD - v) as u64;
            }
        }
    }
}

/// LED 0 of the FPGA I/O block (register `FPGAIO_LED0`, bit 0: at `0x4002_8000` on the
/// MPS2, `0x4930_2000` on the MPS3 AN547).
pub struct FpgaLed;

#[cfg(not(feature = "qemu-mps3-an547"))]
const FPGAIO_LED0: *mut u32 = 0x4002_8000 as *mut u32;
#[cfg(feature = "qemu-mps3-an547")]
const FPGAIO_LED0: *mut u32 = 0x4930_2000 as *mut u32;

impl FpgaLed {
    fn update(bit_set: bool) {
        // SAFETY: FPGAIO_LED0 is the FPGA I/O LED register, always mapped on the machine
        // the image is built for; it is only accessed here, from the one thread of the
        // firmware.
        unsafe {
            let v = FPGAIO_LED0.read_volatile();
            FPGAIO_LED0.write_volatile(if bit_set { v | 1 } else { v & !1 });
        }
    }
}

impl ErrorType for FpgaLed {
    type Error = Infallible;
}

impl OutputPin for FpgaLed {
    fn set_low(&mut self) -> Result<(), Infallible> {
        FpgaLed::update(false);
        Ok(())
    }

    fn set_high(&mut self) -> Result<(), Infallible> {
        FpgaLed::update(true);
        Ok(())
    }
}
