//! STM32H743 (pins of a NUCLEO-H743ZI2): an 8-bit parallel camera on DCMI with DMA into a
//! static buffer, the DWT cycle counter as the clock, LED LD1 as the status output, the
//! log over RTT (`defmt-rtt`, read by `probe-rs`).
//!
//! Clocks and pins go through `stm32h7xx-hal`; that HAL has no DCMI driver, so the DCMI,
//! DMA1 stream 0 and DMAMUX1 are programmed here through its register-level PAC
//! (`stm32h7xx_hal::pac`, RM0433 chapters 15, 16 and 34).
//!
//! # Camera
//! The sensor must already stream 8-bit gray (Y8, one byte per pixel clock) frames with
//! HSYNC/VSYNC, at least `CROP_X + 128` pixels by `CROP_Y + 96` lines (for example QQVGA
//! 160x120 with the centred crop below). Its register set-up over SCCB/I2C is specific to
//! each sensor and is not done here; the board only provides its clock (XCLK, 16 MHz on
//! MCO1/PA8). A YUV 4:2:2 sensor would need `DCMI_CR.BSM = 01` (keep every other byte) and
//! twice the horizontal crop counts.
//!
//! The DCMI runs in snapshot mode: each [`FrameSource::next_frame`] arms DMA1 stream 0
//! (DCMI data register to the 12 288-byte frame buffer in SRAM1, 32-bit words, FIFO on)
//! and one capture of the 128x96 crop window, waits for the frame and the transfer to
//! complete (or an overrun, a sync or DMA error, or a one-second timeout, each reported),
//! invalidates the buffer's data-cache lines, and lends the buffer. Capture and processing
//! alternate (no double buffering): the frame rate is the sensor's frame time plus the
//! processing time. No depth: the board
//! runs the CAT and relocalization against the embedded map.
//!
//! | signal | pin (AF13) | | signal | pin (AF13) |
//! |---|---|---|---|---|
//! | PIXCLK | PA6 | | D3 | PC9 |
//! | HSYNC | PA4 | | D4 | PE4 |
//! | VSYNC | PB7 | | D5 | PD3 |
//! | D0 | PC6 | | D6 | PE5 |
//! | D1 | PC7 | | D7 | PE6 |
//! | D2 | PC8 | | XCLK | PA8 (MCO1, AF0) |
//!
//! LD1 (green, PB0) is high while tracking; LD3 (red, PB14) lights when the run halts on an
//! error. The core runs at 480 MHz (VOS0) with the instruction and data caches on; the RTT
//! buffer lives in DTCM, which is never cached (see `boards/stm32h743/memory.x`).
//!
//! # Watchdog
//! IWDG1 runs with a [`WATCHDOG_MS`] (2 s) timeout from the end of [`init`] and is fed at
//! each [`FrameSource::next_frame`] call, once per frame (a frame lost to a transient
//! error included). A hang (in the CAT, the tracker, a driver) resets the chip; so does a
//! halt, after the timeout (the core parks without feeding it): the firmware starts over
//! and logs `board: restarted by the watchdog` (`warn`) at boot. It stops while a
//! debugger halts the core.
//!
//! # Autopilot link
//! USART2, 8N1 at [`BAUD`] baud: TX on PD5, RX on PD6 (AF7; RX is configured but not read
//! yet); connect TX to the autopilot's telemetry RX, and ground. The transmit queue lives in
//! SRAM1 and goes out by DMA1 stream 1 (DMAMUX1 request `usart2_tx_dma`): [`Link::kick`]
//! starts a transfer of the queued bytes up to the ring's end (after cleaning their data
//! cache lines) and returns; the transfer-complete interrupt (`DMA1_STR1`) releases them and
//! starts the next run. The core never waits for the UART.

use super::{
    Clock, FrameRef, FrameSource, Link, Mode, Session, TxConsumer, TxProducer, TxQueue, HEIGHT,
    PIXELS, WIDTH,
};
use core::cell::RefCell;
use core::convert::Infallible;
use core::mem::MaybeUninit;
use core::sync::atomic::{AtomicBool, Ordering};
use cortex_m::interrupt::Mutex;
use cortex_m::peripheral::{DCB, DWT, NVIC, SCB};
use defmt_rtt as _;
use embedded_hal::digital::{ErrorType, OutputPin};
use stm32h7xx_hal::gpio::{Output, Pin, PushPull, Speed};
use stm32h7xx_hal::independent_watchdog::IndependentWatchdog;
use stm32h7xx_hal::pac;
use stm32h7xx_hal::pac::interrupt;
use stm32h7xx_hal::prelude::*;
use stm32h7xx_hal::rcc::{ResetEnable, ResetReason};
use tracker_core::PinholeCamera;

/// The board's name in the log.
pub const NAME: &str = "stm32h743";

/// Intrinsics of the 128x96 frames. Placeholder values for a lens with about 63 degrees of
/// horizontal field of view: replace them with the calibration of the camera, which must
/// be the one the embedded map was built with (the map check compares them).
const CAMERA: PinholeCamera = PinholeCamera::new(104.0, 104.0, 63.5, 47.5);
/// Pixel clocks skipped at the start of each line before the crop window.
const CROP_X: u16 = 16;
/// Lines skipped at the start of each frame before the crop window.
const CROP_Y: u16 = 12;
/// Sensor signal polarities (`DCMI_CR.VSPOL`, `HSPOL`, `PCKPOL`); set them to the sensor's.
const VSYNC_ACTIVE_HIGH: bool = false;
const HSYNC_ACTIVE_HIGH: bool = false;
const PIXCLK_RISING: bool = true;
/// Cycles to wait for one frame before reporting a timeout (one second at 480 MHz).
const FRAME_TIMEOUT: u64 = 480_000_000;
/// The watchdog's timeout (IWDG1, clocked by the 32 kHz LSI): twice the frame timeout.
/// It is fed at each frame request, so the longest time between feeds is one frame's
/// processing (about 0.1 s) plus the wait for the next frame (at most
/// [`FRAME_TIMEOUT`], 1 s); the LSI's spread (RM0433: 29.5 to 34.5 kHz) still leaves
/// more than 1.8 s.
const WATCHDOG_MS: u32 = 2000;
/// 32-bit words of one frame.
const FRAME_WORDS: u16 = (PIXELS / 4) as u16;

/// The DCMI frame buffer: 32-byte aligned and a whole number of cache lines, so that it
/// can be invalidated without touching a neighbour.
#[repr(C, align(32))]
struct DmaFrame([u8; PIXELS]);
const _: () = assert!(
    PIXELS.is_multiple_of(32) && PIXELS.is_multiple_of(4) && PIXELS / 4 <= u16::MAX as usize
);

/// In SRAM1 (NOLOAD: not initialised; the DMA writes all of it before it is read).
#[link_section = ".sram1"]
static mut DCMI_FRAME: MaybeUninit<DmaFrame> = MaybeUninit::uninit();

/// The link's baud rate (8N1).
pub const BAUD: u32 = 921_600;

/// The transmit queue, in SRAM1 where DMA1 reaches it (NOLOAD: written by [`take_tx`]).
#[link_section = ".sram1"]
static mut TX_RING: MaybeUninit<TxQueue> = MaybeUninit::uninit();
static TX_TAKEN: AtomicBool = AtomicBool::new(false);

/// The transmit queue, initialised, the first time; `None` after.
fn take_tx() -> Option<&'static mut TxQueue> {
    if TX_TAKEN.swap(true, Ordering::AcqRel) {
        return None;
    }
    let ring = core::ptr::addr_of_mut!(TX_RING).cast::<TxQueue>();
    // SAFETY: the flag was clear, so no reference to the storage exists and none will be
    // made again; it is initialised before the reference is made.
    unsafe {
        ring.write(TxQueue::new());
        Some(&mut *ring)
    }
}

/// The board's parts for the application.
pub struct Board {
    /// The DCMI camera.
    pub camera: Dcmi,
    /// The DWT cycle counter, extended to 64 bits.
    pub clock: DwtClock,
    /// LD1.
    pub status: Led,
    /// USART2 with DMA, sending the transmit queue.
    pub link: Usart2,
    /// The application's end of the transmit queue.
    pub tx: TxProducer,
}

/// Guards the stack ([`crate::fault::guard_stack`]), configures clocks, caches, pins,
/// DCMI and DMA, starts the watchdog and hands out the parts; fails when called twice.
pub fn init() -> Result<Board, &'static str> {
    let mut cp = cortex_m::Peripherals::take().ok_or("board: core peripherals taken twice")?;
    let dp = pac::Peripherals::take().ok_or("board: device peripherals taken twice")?;
    crate::fault::guard_stack(&mut cp.MPU)?;

    cp.SCB.enable_icache();
    cp.SCB.enable_dcache(&mut cp.CPUID);
    cp.DCB.enable_trace();
    DWT::unlock();
    cp.DWT.enable_cycle_counter();

    let pwrcfg = dp.PWR.constrain().vos0(&dp.SYSCFG).freeze();
    let mut rcc = dp.RCC.constrain();
    if matches!(
        rcc.get_reset_reason(),
        ResetReason::IndependentWatchdogReset
    ) {
        defmt::warn!(
            "board: restarted by the watchdog (no frame for {=u32} ms, or a halt)",
            WATCHDOG_MS
        );
    }
    let ccdr = rcc
        .sys_ck(480.MHz())
        .mco1_from_hsi(16.MHz())
        .freeze(pwrcfg, &dp.SYSCFG);
    // The HAL has no DCMI record: enable its clock, and SRAM1's, in RCC_AHB2ENR directly.
    // SAFETY: a read-modify-write of two enable bits, during start-up (nothing else runs);
    // the HAL touches AHB2ENR only through peripheral records, none of which is used.
    let rcc = unsafe { &*pac::RCC::ptr() };
    rcc.ahb2enr
        .modify(|_, w| w.dcmien().set_bit().sram1en().set_bit());
    let _ = rcc.ahb2enr.read(); // the clocks are on once the write has landed
    let _dma1 = ccdr.peripheral.DMA1.reset().enable();

    let gpioa = dp.GPIOA.split(ccdr.peripheral.GPIOA);
    let gpiob = dp.GPIOB.split(ccdr.peripheral.GPIOB);
    let gpioc = dp.GPIOC.split(ccdr.peripheral.GPIOC);
    let gpiod = dp.GPIOD.split(ccdr.peripheral.GPIOD);
    let gpioe = dp.GPIOE.split(ccdr.peripheral.GPIOE);
    // The pins keep their mode once configured; the typed handles are not needed after.
    let _ = gpioa.pa8.into_alternate::<0>().speed(Speed::High); // XCLK, 16 MHz
    let _ = gpioa.pa6.into_alternate::<13>(); // PIXCLK
    let _ = gpioa.pa4.into_alternate::<13>(); // HSYNC
    let _ = gpiob.pb7.into_alternate::<13>(); // VSYNC
    let _ = gpioc.pc6.into_alternate::<13>(); // D0
    let _ = gpioc.pc7.into_alternate::<13>(); // D1
    let _ = gpioc.pc8.into_alternate::<13>(); // D2
    let _ = gpioc.pc9.into_alternate::<13>(); // D3
    let _ = gpioe.pe4.into_alternate::<13>(); // D4
    let _ = gpiod.pd3.into_alternate::<13>(); // D5
    let _ = gpioe.pe5.into_alternate::<13>(); // D6
    let _ = gpioe.pe6.into_alternate::<13>(); // D7
    let _ = gpiob.pb14.into_push_pull_output(); // LD3, lit by `halt(false)`
    let status = Led(gpiob.pb0.into_push_pull_output());

    let dcmi = dp.DCMI;
    // SAFETY (the `bits` calls): each value is in its field's range (checked by the
    // constant asserts on WIDTH, HEIGHT and the crop offsets below).
    dcmi.cr.write(|w| unsafe {
        w.cm()
            .set_bit() // snapshot: one frame per capture
            .crop()
            .set_bit()
            .ess()
            .clear_bit() // hardware HSYNC/VSYNC
            .jpeg()
            .clear_bit()
            .edm()
            .bits(0b00) // 8-bit data
            .fcrc()
            .bits(0b00) // every frame
            .bsm()
            .bits(0b00) // every byte
            .vspol()
            .bit(VSYNC_ACTIVE_HIGH)
            .hspol()
            .bit(HSYNC_ACTIVE_HIGH)
            .pckpol()
            .bit(PIXCLK_RISING)
    });
    dcmi.cwstrt
        .write(|w| unsafe { w.vst().bits(CROP_Y).hoffcnt().bits(CROP_X) });
    dcmi.cwsize.write(|w| unsafe {
        w.vline()
            .bits(HEIGHT as u16 - 1)
            .capcnt()
            .bits(WIDTH as u16 - 1)
    });

    let dma = dp.DMA1;
    dma.st[0].cr.write(|w| w.en().disabled());
    while dma.st[0].cr.read().en().is_enabled() {}
    dp.DMAMUX1.ccr[0].write(|w| w.dmareq_id().dcmi_dma());
    // SAFETY: the address of the DCMI data register.
    dma.st[0]
        .par
        .write(|w| unsafe { w.pa().bits(dcmi.dr.as_ptr() as u32) });
    dma.st[0].fcr.write(|w| w.dmdis().disabled().fth().full());
    // RM0433: the DMA and the DCMI registers are set up before DCMI_CR.ENABLE.
    dcmi.cr.modify(|_, w| w.enable().set_bit());

    // The autopilot link: USART2 (the HAL sets clock, baud rate and 8N1, and enables it),
    // its TX DMA requests, and DMA1 stream 1 from memory to its transmit data register.
    let mut serial = dp
        .USART2
        .serial(
            (
                gpiod.pd5.into_alternate::<7>(),
                gpiod.pd6.into_alternate::<7>(),
            ),
            BAUD.bps(),
            ccdr.peripheral.USART2,
            &ccdr.clocks,
        )
        .map_err(|_| "board: USART2 cannot run at the link's baud rate")?;
    serial.enable_dma_tx();
    dma.st[1].cr.write(|w| w.en().disabled());
    while dma.st[1].cr.read().en().is_enabled() {}
    dp.DMAMUX1.ccr[1].write(|w| w.dmareq_id().usart2_tx_dma());
    // SAFETY: the address of USART2's transmit data register.
    dma.st[1].par.write(|w| unsafe {
        w.pa()
            .bits(core::ptr::addr_of!((*pac::USART2::ptr()).tdr) as u32)
    });
    let (tx, rx) = take_tx()
        .ok_or("board: transmit queue taken twice")?
        .split();
    cortex_m::interrupt::free(|cs| {
        USART2_TX
            .borrow(cs)
            .replace(Some(Usart2Tx { rx, inflight: 0 }))
    });
    // SAFETY: the handler only touches DMA1 stream 1 and the queue's consumer, both ready.
    unsafe { NVIC::unmask(pac::Interrupt::DMA1_STR1) };

    // IWDG1 stops while a debugger halts the core (probe-rs at a breakpoint).
    dp.DBGMCU.apb4fz1.modify(|_, w| w.dbg_iwdg1().set_bit());
    let mut watchdog = IndependentWatchdog::new(dp.IWDG);
    watchdog.start(WATCHDOG_MS.millis());

    Ok(Board {
        camera: Dcmi {
            dcmi,
            dma,
            scb: cp.SCB,
            watchdog,
        },
        clock: DwtClock { last: 0, high: 0 },
        status,
        link: Usart2,
        tx,
    })
}

const _: () =
    assert!(CROP_X < 1 << 14 && CROP_Y < 1 << 13 && WIDTH <= 1 << 14 && HEIGHT <= 1 << 14);

/// Ends the run: LD3 shows a failure; under a debugger a breakpoint (success) or a fault
/// (failure) ends `probe-rs run`, else the core sleeps until the watchdog, no longer fed,
/// resets the chip (after [`WATCHDOG_MS`]).
pub fn halt(ok: bool) -> ! {
    if !ok {
        // SAFETY: a write to GPIOB's set/reset register only sets PB14 (LD3), an output
        // that only this function drives.
        unsafe { (*pac::GPIOB::ptr()).bsrr.write(|w| w.bs14().set_bit()) };
    }
    if DCB::is_debugger_attached() {
        if ok {
            cortex_m::asm::bkpt();
        } else {
            cortex_m::asm::udf();
        }
    }
    loop {
        cortex_m::asm::wfi();
    }
}

/// Why the camera gave no frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq, defmt::Format)]
pub enum CameraError {
    /// No complete frame within the timeout (no sensor, no clock, or no sync signals).
    Timeout,
    /// The DCMI FIFO overflowed: the DMA did not keep up with the pixel clock.
    Overrun,
    /// Embedded-sync error (never set with hardware sync; reported if it happens).
    Sync,
    /// DMA1 stream 0 reported a transfer error.
    Dma,
    /// The frame ended before the DMA had moved all its words (`left` remained): the
    /// sensor's window is smaller than the crop.
    Short {
        /// Words not transferred.
        left: u16,
    },
}

/// The DCMI camera (snapshot mode, DMA1 stream 0 into [`DCMI_FRAME`]); it feeds the
/// watchdog at each frame it is asked for.
pub struct Dcmi {
    dcmi: pac::DCMI,
    dma: pac::DMA1,
    scb: SCB,
    watchdog: IndependentWatchdog,
}

impl Dcmi {
    fn frame_ptr() -> *mut DmaFrame {
        // Only the address is taken; no reference to the static is made.
        core::ptr::addr_of_mut!(DCMI_FRAME).cast::<DmaFrame>()
    }

    fn stop(&mut self) {
        self.dma.st[0].cr.modify(|_, w| w.en().disabled());
        while self.dma.st[0].cr.read().en().is_enabled() {}
    }
}

impl FrameSource for Dcmi {
    type Error = CameraError;

    fn session(&mut self) -> Result<Session, CameraError> {
        Ok(Session {
            camera: CAMERA,
            initial: None,
            mode: Mode {
                cat: true,
                reloc: true,
                // The board's preset as the paper runs the CAT; `true` adds the affine
                // estimation on the CAT's output (the README's "int8 CAT + affine").
                affine: false,
            },
            frames: None,
        })
    }

    fn next_frame(&mut self) -> Result<FrameRef<'_>, CameraError> {
        self.watchdog.feed();
        let frame = Dcmi::frame_ptr();
        let st = &self.dma.st[0];
        self.dma.lifcr.write(|w| {
            w.ctcif0()
                .clear()
                .chtif0()
                .clear()
                .cteif0()
                .clear()
                .cdmeif0()
                .clear()
                .cfeif0()
                .clear()
        });
        // SAFETY: the address of the frame buffer, in SRAM1 (reachable by DMA1).
        st.m0ar.write(|w| unsafe { w.m0a().bits(frame as u32) });
        st.ndtr.write(|w| w.ndt().bits(FRAME_WORDS));
        st.cr.write(|w| {
            w.dir()
                .peripheral_to_memory()
                .psize()
                .bits32()
                .msize()
                .bits32()
                .pinc()
                .fixed()
                .minc()
                .incremented()
                .circ()
                .disabled()
                .pfctrl()
                .dma()
                .pl()
                .high()
                .en()
                .enabled()
        });
        self.dcmi.icr.write(|w| {
            w.frame_isc()
                .set_bit()
                .ovr_isc()
                .set_bit()
                .err_isc()
                .set_bit()
                .vsync_isc()
                .set_bit()
                .line_isc()
                .set_bit()
        });
        self.dcmi.cr.modify(|_, w| w.capture().set_bit());

        let start = DWT::cycle_count();
        let outcome = loop {
            let ris = self.dcmi.ris.read();
            let isr = self.dma.lisr.read();
            if ris.ovr_ris().bit_is_set() {
                break Err(CameraError::Overrun);
            }
            if ris.err_ris().bit_is_set() {
                break Err(CameraError::Sync);
            }
            if isr.teif0().bit_is_set() {
                break Err(CameraError::Dma);
            }
            if ris.frame_ris().bit_is_set() {
                // The last words may still be in the DMA FIFO: wait for the transfer.
                while self.dma.lisr.read().tcif0().bit_is_clear()
                    && self.dma.lisr.read().teif0().bit_is_clear()
                {
                    if DWT::cycle_count().wrapping_sub(start) as u64 > FRAME_TIMEOUT {
                        break;
                    }
                }
                let left = st.ndtr.read().ndt().bits();
                break if left == 0 {
                    Ok(())
                } else {
                    Err(CameraError::Short { left })
                };
            }
            if DWT::cycle_count().wrapping_sub(start) as u64 > FRAME_TIMEOUT {
                break Err(CameraError::Timeout);
            }
        };
        if let Err(e) = outcome {
            self.dcmi.cr.modify(|_, w| w.capture().clear_bit());
            self.stop();
            return Err(e);
        }
        self.stop();
        // SAFETY: the DMA wrote every byte of the buffer (NDTR reached 0) and is stopped.
        // The CPU never writes the buffer, so its cache holds no dirty line of it; lines it
        // may have fetched (speculatively) during the transfer are dropped here, and it
        // is 32-byte aligned and a whole number of lines, so no neighbour is touched. The
        // buffer is only reachable through this borrow of `self`.
        let gray = unsafe {
            self.scb
                .invalidate_dcache_by_address(frame as usize, PIXELS);
            &(*frame).0
        };
        Ok(FrameRef { gray, depth: None })
    }

    fn is_transient(error: &CameraError) -> bool {
        // A lost or cut frame; a DMA transfer error is a fault of the board.
        !matches!(error, CameraError::Dma)
    }
}

/// The DWT cycle counter, extended to 64 bits in software (call [`Clock::now`] at least
/// once every 2^32 cycles, 8.9 s at 480 MHz; the application does, every frame).
pub struct DwtClock {
    last: u32,
    high: u64,
}

impl Clock for DwtClock {
    const HZ: u64 = 480_000_000;

    fn now(&mut self) -> u64 {
        let v = DWT::cycle_count();
        if v < self.last {
            self.high += 1 << 32;
        }
        self.last = v;
        self.high + v as u64
    }
}

/// LD1 (green, PB0) behind the `embedded-hal` 1.0 digital output trait (the HAL itself
/// implements `embedded-hal` 0.2).
pub struct Led(Pin<'B', 0, Output<PushPull>>);

impl ErrorType for Led {
    type Error = Infallible;
}

impl OutputPin for Led {
    fn set_low(&mut self) -> Result<(), Infallible> {
        self.0.set_low();
        Ok(())
    }

    fn set_high(&mut self) -> Result<(), Infallible> {
        self.0.set_high();
        Ok(())
    }
}

/// The UART's share of the transmit queue, reached from the DMA interrupt handler.
struct Usart2Tx {
    rx: TxConsumer,
    /// Bytes of the DMA transfer in flight (0: idle).
    inflight: usize,
}

static USART2_TX: Mutex<RefCell<Option<Usart2Tx>>> = Mutex::new(RefCell::new(None));

impl Usart2Tx {
    /// Starts a DMA transfer of the next queued run, unless one is in flight or nothing is
    /// queued.
    fn start(&mut self) {
        let run = self.rx.ready();
        if self.inflight > 0 || run.is_empty() {
            return;
        }
        let (addr, len) = (run.as_ptr() as usize, run.len());
        // SAFETY: cleaning data cache lines only writes dirty lines back to memory (here:
        // the queued bytes the DMA is about to read; neighbours are unaffected); it touches
        // no state the owner of the SCB relies on.
        unsafe {
            cortex_m::Peripherals::steal()
                .SCB
                .clean_dcache_by_address(addr, len)
        };
        // SAFETY: DMA1 stream 1 and its flags are used by this driver only (the camera has
        // stream 0; LIFCR bits written as 0 do nothing). The run stays queued, so valid,
        // until the completion handler consumes it. `len` fits NDTR (the queue is smaller).
        let dma = unsafe { &*pac::DMA1::ptr() };
        clear_stream1_flags(dma);
        let st = &dma.st[1];
        st.m0ar.write(|w| unsafe { w.m0a().bits(addr as u32) });
        st.ndtr.write(|w| w.ndt().bits(len as u16));
        st.cr.write(|w| {
            w.dir()
                .memory_to_peripheral()
                .psize()
                .bits8()
                .msize()
                .bits8()
                .pinc()
                .fixed()
                .minc()
                .incremented()
                .circ()
                .disabled()
                .pfctrl()
                .dma()
                .pl()
                .medium()
                .tcie()
                .enabled()
                .teie()
                .enabled()
                .en()
                .enabled()
        });
        self.inflight = len;
    }
}

const _: () = assert!(super::TX_BYTES <= u16::MAX as usize);

/// Clears DMA1 stream 1's interrupt flags (the bits written as 0, stream 0's among them,
/// are left alone).
fn clear_stream1_flags(dma: &pac::dma1::RegisterBlock) {
    dma.lifcr.write(|w| {
        w.ctcif1()
            .clear()
            .chtif1()
            .clear()
            .cteif1()
            .clear()
            .cdmeif1()
            .clear()
            .cfeif1()
            .clear()
    });
}

/// USART2 as the autopilot link (see the module docs).
pub struct Usart2;

impl Link for Usart2 {
    fn kick(&mut self) {
        cortex_m::interrupt::free(|cs| {
            if let Some(tx) = USART2_TX.borrow(cs).borrow_mut().as_mut() {
                tx.start();
            }
        });
    }
}

/// DMA1 stream 1 finished (or failed) a transfer: release its bytes, start the next run.
/// A failed transfer's bytes are released too: resending part of a message would only
/// corrupt the next one, and the autopilot drops the broken frame by its CRC.
#[interrupt]
fn DMA1_STR1() {
    // SAFETY: DMA1's status register (read only) and stream 1's flags, which only this
    // driver uses.
    let dma = unsafe { &*pac::DMA1::ptr() };
    let isr = dma.lisr.read();
    let done = isr.tcif1().bit_is_set() || isr.teif1().bit_is_set();
    clear_stream1_flags(dma);
    if done {
        cortex_m::interrupt::free(|cs| {
            if let Some(tx) = USART2_TX.borrow(cs).borrow_mut().as_mut() {
                let n = core::mem::take(&mut tx.inflight);
                tx.rx.consume(n, DWT::cycle_count());
                tx.start();
            }
        });
    }
}
