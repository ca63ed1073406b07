//! QEMU `mps2-an500` (Cortex-M7), or `mps3-an547` (Cortex-M55, feature
//! `qemu-mps3-an547`): frames from a host file over semihosting, the SysTick counter as
//! the clock, the FPGA I/O LED 0 as the status output, UART0 (CMSDK APB UART) as the
//! autopilot link; the log (defmt over semihosting) goes to QEMU's standard output and
//! the run ends with a semihosting exit. The two machines differ only in the addresses
//! and interrupt numbers of the LED and the UART (and the memory map, in
//! `boards/*/memory.x`).
//!
//! # Autopilot link
//! UART0 (`0x4000_4000` on `mps2-an500`, `0x4930_3000` on `mps3-an547`; QEMU's first
//! `-serial`, e.g. `-serial file:mavlink.bin`; add `-monitor none` so that `-nographic`
//! leaves standard output to the log) sends the transmit queue from its TX interrupt
//! ([`UART0_TX_IRQ`]), one byte per interrupt, 8N1 at [`BAUD`]. QEMU's model sends each
//! byte at once, so a frame's messages are out before the application goes on. A build
//! with `CAT_FIRMWARE_UART_STALL=START_MS,LEN_MS` (see `build.rs`) holds the UART for that
//! window of board time, as a link that takes no bytes, to test the transmit queue's drops.
//!
//! # Frame stream (`frames.bin` in QEMU's working folder, little-endian)
//! Written by `host_sim::data::stream::encode`.
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0 | 8 | magic `CATFRM02` |
//! | 8 | 4 | width (u32), must equal [`WIDTH`] |
//! | 12 | 4 | height (u32), must equal [`HEIGHT`] |
//! | 16 | 4 | frame count (u32) |
//! | 20 | 16 | fx, fy, cx, cy (f32) |
//! | 36 | 48 | initial camera-to-world pose: rotation row-major (9 f32), translation (3 f32) |
//! | 84 | 4 | mode (u32): bit 0 = run the CAT first, bit 1 = relocalize against the embedded map (else VO), bit 2 = affine brightness estimation in the tracker; other bits must be 0 |
//! | 88 | ... | per frame: `width*height` gray bytes, then `width*height` depths (f32, metres) |
//!
//! The header is checked by `firmware_link::stream::parse` (finite intrinsics with
//! positive focal lengths, a finite initial pose whose rotation is one).
//!
//! Under `-icount shift=0` every instruction takes 1 ns of QEMU's virtual time and SysTick
//! counts at the board's 25 MHz, so one count is 40 executed instructions (the
//! application's calibration loop measures the ratio) and the per-stage counts are
//! deterministic. Board time is that of a 480 MHz core at one instruction per cycle, the
//! figure the README's frame rates use: 480 M instructions a second, 12 M counts
//! ([`Clock::HZ`]).

use super::{
    Clock, FrameRef, FrameSource, Link, Mode, Once, Session, TxConsumer, TxProducer, TxQueue,
    HEIGHT, PIXELS, WIDTH,
};
use core::cell::RefCell;
use core::convert::Infallible;
use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::interrupt::{InterruptNumber, Mutex};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m::peripheral::{NVIC, SYST};
use cortex_m_rt::exception;
use defmt_semihosting as _;
use embedded_hal::digital::{ErrorType, OutputPin};
use firmware_link::stream::{self, HeaderError, HEADER_LEN};
use semihosting::fs::File;
use semihosting::io::Read;
use tracker_core::{Mat3, PinholeCamera, Se3, So3, Vec3};

/// The board's name in the log.
#[cfg(not(feature = "qemu-mps3-an547"))]
pub const NAME: &str = "qemu-mps2-an500";
/// The board's name in the log.
#[cfg(feature = "qemu-mps3-an547")]
pub const NAME: &str = "qemu-mps3-an547";

/// The board's parts for the application.
pub struct Board {
    /// Frames from `frames.bin` over semihosting.
    pub camera: HostFrames,
    /// SysTick, extended to 64 bits.
    pub clock: SysTickClock,
    /// FPGA I/O LED 0.
    pub status: FpgaLed,
    /// UART0, sending the transmit queue.
    pub link: Uart0,
    /// The application's end of the transmit queue.
    pub tx: TxProducer,
}

static GRAY: Once<[u8; PIXELS]> = Once::new([0; PIXELS]);
static DEPTH: Once<[f32; PIXELS]> = Once::new([0.0; PIXELS]);
static TX: Once<TxQueue> = Once::new(TxQueue::new());

/// Guards the stack ([`crate::fault::guard_stack`]), configures SysTick and hands out the
/// parts; fails when called twice.
pub fn init() -> Result<Board, &'static str> {
    let mut core = cortex_m::Peripherals::take().ok_or("board: peripherals taken twice")?;
    crate::fault::guard_stack(&mut core.MPU)?;
    let mut syst = core.SYST;
    syst.set_clock_source(SystClkSource::Core);
    syst.set_reload(RELOAD);
    syst.clear_current();
    syst.enable_interrupt();
    syst.enable_counter();
    // The counter reads 0 until its first reload from RELOAD: wait for it, or the clock's
    // first reading would be RELOAD counts ahead of the next one.
    while SYST::get_current() == 0 {}
    let (tx, rx) = TX
        .take()
        .ok_or("board: transmit queue taken twice")?
        .split();
    uart0_init(rx);
    Ok(Board {
        camera: HostFrames {
            file: None,
            index: 0,
            gray: GRAY.take().ok_or("board: frame buffer taken twice")?,
            depth: DEPTH.take().ok_or("board: depth buffer taken twice")?,
        },
        clock: SysTickClock,
        status: FpgaLed,
        link: Uart0,
        tx,
    })
}

/// Ends the run: a semihosting exit with status 0 (`ok`) or 1.
pub fn halt(ok: bool) -> ! {
    semihosting::process::exit(if ok { 0 } else { 1 })
}

/// The frame stream `frames.bin`, read over semihosting.
pub struct HostFrames {
    file: Option<File>,
    /// Index of the next frame of the stream.
    index: u32,
    gray: &'static mut [u8; PIXELS],
    depth: &'static mut [f32; PIXELS],
}

fn f32_at(b: &[u8], i: usize) -> f32 {
    f32::from_le_bytes([b[i], b[i + 1], b[i + 2], b[i + 3]])
}

impl FrameSource for HostFrames {
    type Error = &'static str;

    fn session(&mut self) -> Result<Session, &'static str> {
        let mut file = File::open(c"frames.bin").map_err(|_| "cannot open frames.bin")?;
        let mut header = [0u8; HEADER_LEN];
        file.read_exact(&mut header)
            .map_err(|_| "frames.bin: truncated header")?;
        // Every field checked (the initial pose too: a NaN is refused here).
        let h = stream::parse(&header, WIDTH, HEIGHT).map_err(HeaderError::message)?;
        self.file = Some(file);
        let [fx, fy, cx, cy] = h.camera;
        let [tx, ty, tz] = h.translation;
        Ok(Session {
            camera: PinholeCamera::new(fx, fy, cx, cy),
            initial: Some(Se3::new(
                So3 {
                    matrix: Mat3(h.rotation),
                },
                Vec3::new(tx, ty, tz),
            )),
            mode: Mode {
                cat: h.cat,
                reloc: h.reloc,
                affine: h.affine,
            },
            frames: Some(h.frames),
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
        let index = self.index;
        self.index = index.wrapping_add(1);
        if CAMERA_FAULTS.contains(&index) {
            return Err(DROPPED);
        }
        Ok(FrameRef {
            gray: self.gray,
            depth: Some(self.depth),
        })
    }

    fn is_transient(error: &&'static str) -> bool {
        *error == DROPPED
    }
}

/// The transient error of a frame dropped by `CAT_FIRMWARE_CAMERA_FAULTS`.
const DROPPED: &str = "frames.bin: frame dropped (injected camera fault)";

include!(concat!(env!("OUT_DIR"), "/camera_faults.rs"));

/// Executed instructions per SysTick count under `-icount shift=0`: 1 ns per instruction,
/// SysTick at the board's 25 MHz.
const INSTRUCTIONS_PER_COUNT: u64 = 40;

/// SysTick wrap-arounds (the counter is 24 bits).
static WRAPS: AtomicU32 = AtomicU32::new(0);
const RELOAD: u32 = 0x00ff_ffff;

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// SysTick counts since [`init`] (also read by the UART interrupt handler).
fn ticks() -> u64 {
    loop {
        let w = WRAPS.load(Ordering::Relaxed);
        let v = SYST::get_current();
        if WRAPS.load(Ordering::Relaxed) == w {
            return w as u64 * (RELOAD as u64 + 1) + (RELOAD - v) as u64;
        }
    }
}

/// SysTick counts since [`init`], wrap-arounds counted by the exception handler.
pub struct SysTickClock;

impl Clock for SysTickClock {
    /// 480 MHz at one instruction per cycle, 40 instructions per count.
    const HZ: u64 = 480_000_000 / INSTRUCTIONS_PER_COUNT;

    fn now(&mut self) -> u64 {
        ticks()
    }
}

// The CMSDK APB UART's registers (ARM DDI 0479C) at UART0.
#[cfg(not(feature = "qemu-mps3-an547"))]
const UART0: usize = 0x4000_4000;
#[cfg(feature = "qemu-mps3-an547")]
const UART0: usize = 0x4930_3000;
const DATA: *mut u32 = UART0 as *mut u32;
const CTRL: *mut u32 = (UART0 + 0x8) as *mut u32;
const INTSTATUS: *mut u32 = (UART0 + 0xc) as *mut u32;
const BAUDDIV: *mut u32 = (UART0 + 0x10) as *mut u32;
const CTRL_TX_EN: u32 = 1 << 0;
const CTRL_TX_INTEN: u32 = 1 << 2;
const INT_TX: u32 = 1 << 0;
/// The UART's APB clock on mps2-an500.
const PCLK_HZ: u32 = 25_000_000;
/// The link's baud rate (8N1).
pub const BAUD: u32 = 921_600;

/// UART0's TX interrupt line (no device crate names it).
#[cfg(not(feature = "qemu-mps3-an547"))]
pub const UART0_TX_IRQ: u16 = 1;
/// UART0's TX interrupt line (no device crate names it).
#[cfg(feature = "qemu-mps3-an547")]
pub const UART0_TX_IRQ: u16 = 34;

/// UART0's TX interrupt.
#[derive(Clone, Copy)]
struct Uart0TxIrq;

// SAFETY: UART0_TX_IRQ is UART0's TX interrupt line on the machine the image is built
// for, a valid external interrupt.
unsafe impl InterruptNumber for Uart0TxIrq {
    fn number(self) -> u16 {
        UART0_TX_IRQ
    }
}

include!(concat!(env!("OUT_DIR"), "/uart_stall.rs"));

/// Whether the test window of `CAT_FIRMWARE_UART_STALL` holds the UART at clock `now`.
fn stalled(now: u64) -> bool {
    UART_STALL_MS.is_some_and(|(start, len)| {
        let ms = now / (SysTickClock::HZ / 1000);
        (start..start + len).contains(&ms)
    })
}

/// The UART's share of the transmit queue, reached from the interrupt handler.
struct Uart0Tx {
    rx: TxConsumer,
    /// A byte is in the UART and its TX interrupt will fetch the next.
    busy: bool,
}

static UART0_TX: Mutex<RefCell<Option<Uart0Tx>>> = Mutex::new(RefCell::new(None));

impl Uart0Tx {
    /// Hands the next queued byte to the UART, or goes idle.
    fn send_next(&mut self) {
        let now = ticks();
        let next = if stalled(now) {
            None
        } else {
            self.rx.ready().first().copied()
        };
        self.busy = next.is_some();
        if let Some(byte) = next {
            // SAFETY: UART0's data register; only this driver writes it.
            unsafe { DATA.write_volatile(byte as u32) };
            self.rx.consume(1, now as u32);
        }
    }
}

fn uart0_init(rx: TxConsumer) {
    // SAFETY: UART0's registers, set up once before its interrupt is unmasked.
    unsafe {
        BAUDDIV.write_volatile(PCLK_HZ / BAUD);
        CTRL.write_volatile(CTRL_TX_EN | CTRL_TX_INTEN);
    }
    cortex_m::interrupt::free(|cs| {
        UART0_TX
            .borrow(cs)
            .replace(Some(Uart0Tx { rx, busy: false }))
    });
    // SAFETY: the handler only touches UART0 and the queue's consumer, which is ready.
    unsafe { NVIC::unmask(Uart0TxIrq) };
}

/// UART0 as the autopilot link (see the module docs).
pub struct Uart0;

impl Link for Uart0 {
    fn kick(&mut self) {
        cortex_m::interrupt::free(|cs| {
            if let Some(tx) = UART0_TX.borrow(cs).borrow_mut().as_mut() {
                if !tx.busy {
                    tx.send_next();
                }
            }
        });
    }
}

/// Every external interrupt comes here (this board has no device crate to name them);
/// only UART0's TX interrupt is enabled.
#[exception]
unsafe fn DefaultHandler(irqn: i16) {
    if irqn != UART0_TX_IRQ as i16 {
        panic!("unexpected interrupt or exception {}", irqn);
    }
    // SAFETY: UART0's interrupt status register (write 1 to clear); only this handler
    // clears it. Cleared before the next byte, whose completion sets it again.
    unsafe { INTSTATUS.write_volatile(INT_TX) };
    cortex_m::interrupt::free(|cs| {
        if let Some(tx) = UART0_TX.borrow(cs).borrow_mut().as_mut() {
            tx.send_next();
        }
    });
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
