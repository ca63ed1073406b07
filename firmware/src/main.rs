//! Firmware entry point for QEMU `mps2-an500` (Cortex-M7).
//!
//! For now it proves that the `no_std` core links and runs on the target: it reports
//! the core's version over semihosting and exits. The tracking loop is added by the
//! firmware issue.
#![no_std]
#![no_main]

use cortex_m_rt::entry;
use cortex_m_semihosting::{debug, hprintln};

#[entry]
fn main() -> ! {
    hprintln!("firmware: tracker-core {}", tracker_core::VERSION);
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
