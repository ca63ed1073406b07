//! Cortex-M7 firmware: the same int8 CAT (`cat-int8`, DSP kernels) and tracker
//! (`tracker-core`) as `host-sim`, at 128x96, on one of two boards (cargo features):
//! - `qemu-mps2-an500` (default): QEMU `mps2-an500`; frames from a host file over
//!   semihosting, SysTick clock, log over semihosting (what `tests/tests/firmware.rs` runs);
//! - `stm32h743`: an STM32H743 with an 8-bit camera on DCMI (DMA into SRAM1), the DWT cycle
//!   counter, an LED, log over RTT (build with `--no-default-features --features stm32h743`).
//!
//! The application ([`app`]) is generic over the board layer ([`board`]): a frame source, a
//! clock, an `embedded-hal` status output and a serial link to an autopilot, over which
//! each tracked pose goes out as MAVLink 2 `ODOMETRY` ([`mav`], `firmware-link`). The model blob and the keyframe map are
//! embedded in flash at build time (see `build.rs`) and checked once at boot; a corrupt or
//! missing one is reported over the log (`defmt`) and the board halts. A panic or a
//! HardFault is reported the same way, a stack overflow too: the stack is guarded by the
//! MPU ([`fault`]).
#![no_std]
#![no_main]
#![deny(missing_docs)]

pub mod app;
pub mod board;
pub mod fault;
pub mod mav;

use core::sync::atomic::{AtomicBool, Ordering};

#[cortex_m_rt::entry]
fn main() -> ! {
    let board::Board {
        mut camera,
        mut clock,
        mut status,
        link,
        tx,
    } = match board::init() {
        Ok(b) => b,
        Err(e) => {
            defmt::error!("error: {=str}", e);
            board::halt(false)
        }
    };
    if cfg!(panic_selftest) {
        panic!("self-test (built with CAT_FIRMWARE_PANIC_SELFTEST=1)");
    }
    if cfg!(fault_selftest) {
        // An undefined instruction: a UsageFault, escalated to HardFault (not enabled).
        cortex_m::asm::udf();
    }
    if cfg!(stack_selftest) {
        defmt::info!("self-test: overflowing the stack");
        let n = recurse(u32::MAX);
        defmt::error!("error: the stack did not overflow ({=u32})", n);
        board::halt(false)
    }
    match app::run(board::NAME, &mut camera, &mut clock, &mut status, link, tx) {
        Ok(n) => {
            defmt::info!("done {=u32}", n);
            board::halt(true)
        }
        Err(e) => {
            defmt::error!("error: {}", e);
            board::halt(false)
        }
    }
}

/// Recurses `depth` levels with 256 bytes of stack each (the stack self-test, cfg
/// `stack_selftest`: far deeper than any board's stack).
#[inline(never)]
fn recurse(depth: u32) -> u32 {
    let mut frame = [0u8; 256];
    core::hint::black_box(&mut frame);
    if depth == 0 {
        return 0;
    }
    recurse(depth - 1).wrapping_add(u32::from(frame[depth as usize % 256]))
}

/// Set by the first panic or fault, so that a panic while logging halts instead of
/// recursing.
static PANICKED: AtomicBool = AtomicBool::new(false);

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    if !PANICKED.swap(true, Ordering::Relaxed) {
        defmt::error!("firmware panic: {}", defmt::Display2Format(info));
    }
    board::halt(false)
}
