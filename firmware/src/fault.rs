//! The guarded stack and the HardFault handler, the same on every board.
//!
//! # Stack guard
//! Each board's `memory.x` puts the stack at the bottom of its RAM block (section `.stack`,
//! flip-link's layout) and the statics above it, so that a stack overflow runs down out of
//! the RAM instead of into `.bss`. [`guard_stack`] makes the [`GUARD_BYTES`] below the
//! stack's bottom (addresses that hold no RAM on any of the boards) an MPU region that
//! faults on a write: no access on the Cortex-M7 (PMSAv7), read-only on the Cortex-M55
//! (PMSAv8, which has no no-access encoding). The guard is at least the largest stack
//! frame of the image (42.5 KiB on the Cortex-M7 and 119.5 KiB on the Cortex-M55, in the
//! CAT's convolutions; `scripts/elf-sections.py` checks every image of the test command
//! against the [`STACK_GUARD_BYTES`] it holds), so a frame cannot step over it; the rest
//! of the address map keeps the default attributes (`PRIVDEFENA`), so nothing else
//! changes. MemManage is left disabled: the fault escalates to HardFault,
//! during which the MPU is off (`HFNMIENA` clear).
//!
//! # HardFault
//! [`HardFault`] switches to a fresh stack from the stack's top (the faulting one may be
//! full; nothing returns to it) before any Rust code runs, then logs one `error` line and
//! halts the board with a failure:
//! - `firmware stack overflow: sp <sp> below the stack's bottom <bottom> (<cause>, cfsr
//!   <cfsr>)` when the faulting stack pointer lies below the stack (the exception frame,
//!   which could not be stacked there, is not read);
//! - `firmware hard fault: pc <pc> lr <lr> xpsr <xpsr> (<cause>, cfsr <cfsr>)` otherwise.
//!
//! `<cause>` names the fault that escalated (from the CFSR's three fields):
//! `memory-protection fault` (an MPU region, the guard among them), `bus fault`, `usage
//! fault`, or `hard fault` (none of them).

use core::sync::atomic::Ordering;
use cortex_m::peripheral::{MPU, SCB};
use cortex_m_rt::ExceptionFrame;

/// Bytes of the MPU guard region below the stack: a power of two (PMSAv7's region sizes),
/// at least the largest stack frame of the image.
#[cfg(not(feature = "qemu-mps3-an547"))]
pub const GUARD_BYTES: u32 = 64 * 1024;
/// Bytes of the MPU guard region below the stack: at least the largest stack frame of the
/// image (the Helium convolutions keep their bands and patches on the stack).
#[cfg(feature = "qemu-mps3-an547")]
pub const GUARD_BYTES: u32 = 128 * 1024;

/// [`GUARD_BYTES`] as a symbol of the image, for `scripts/elf-sections.py`, which checks
/// that no function's stack frame is larger.
#[used]
#[unsafe(no_mangle)]
pub static STACK_GUARD_BYTES: u32 = GUARD_BYTES;

extern "C" {
    /// The stack's bottom (lowest address), from `memory.x`.
    static _stack_end: u32;
    /// The stack's top (its initial pointer), from `memory.x`.
    static _stack_start: u32;
}

/// The stack's bottom and top addresses.
fn stack_bounds() -> (u32, u32) {
    // Only the symbols' addresses are taken; no memory is read.
    (
        core::ptr::addr_of!(_stack_end) as u32,
        core::ptr::addr_of!(_stack_start) as u32,
    )
}

/// Makes the [`GUARD_BYTES`] below the stack's bottom an MPU region that faults on a write
/// and enables the MPU (MPU region 0; the rest of the map keeps its default attributes).
///
/// # Errors
/// When the stack's bottom is not aligned to [`GUARD_BYTES`] (a `memory.x` that does not
/// start the stack at the start of its RAM block).
pub fn guard_stack(mpu: &mut MPU) -> Result<(), &'static str> {
    let (bottom, _) = stack_bounds();
    if bottom % GUARD_BYTES != 0 {
        return Err("board: the stack's bottom is not aligned to its MPU guard");
    }
    let base = bottom - GUARD_BYTES;
    const ENABLE: u32 = 1;
    const PRIVDEFENA: u32 = 1 << 2;
    // SAFETY: region 0 covers only addresses below the stack, where nothing is stored;
    // with PRIVDEFENA every other address keeps the default map the firmware runs on. The
    // barriers make the new map apply to the next instruction.
    unsafe {
        mpu.rnr.write(0);
        #[cfg(not(feature = "qemu-mps3-an547"))]
        {
            // PMSAv7: XN, AP = 000 (no access), SIZE = log2(bytes) - 1, enabled.
            const XN: u32 = 1 << 28;
            let size = (GUARD_BYTES.trailing_zeros() - 1) << 1;
            mpu.rbar.write(base);
            mpu.rasr.write(XN | size | ENABLE);
        }
        #[cfg(feature = "qemu-mps3-an547")]
        {
            // PMSAv8: AP = 10 (read-only, privileged), XN; the limit is the last 32-byte
            // block's address; attribute index 0 (MAIR0's first byte: Device-nGnRnE).
            const AP_RO: u32 = 0b10 << 1;
            const XN: u32 = 1;
            mpu.mair[0].write(0);
            mpu.rbar.write(base | AP_RO | XN);
            mpu.rlar.write((bottom - 32) | ENABLE);
        }
        mpu.ctrl.write(ENABLE | PRIVDEFENA);
    }
    cortex_m::asm::dsb();
    cortex_m::asm::isb();
    Ok(())
}

/// The HardFault vector: takes the faulting context's stack pointer (the exception frame,
/// if it could be stacked), drops a pending lazy save of the FP registers (it would write
/// to that frame), moves to a fresh stack from the stack's top and enters `hard_fault`.
///
/// # Safety
/// Only the core calls it, as the HardFault vector: it throws the interrupted context's
/// stack away and never returns.
#[unsafe(naked)]
#[unsafe(no_mangle)]
pub unsafe extern "C" fn HardFault() -> ! {
    core::arch::naked_asm!(
        "tst lr, #4",
        "ite eq",
        "mrseq r0, msp",
        "mrsne r0, psp",
        // FPCCR (0xe000ef34): clear LSPACT (bit 0).
        "movw r1, #0xef34",
        "movt r1, #0xe000",
        "ldr r2, [r1]",
        "bic r2, r2, #1",
        "str r2, [r1]",
        "movw r1, #:lower16:_stack_start",
        "movt r1, #:upper16:_stack_start",
        "mov sp, r1",
        "b {handler}",
        handler = sym hard_fault,
    )
}

/// Which fault escalated to the HardFault, from the CFSR (MMFSR, BFSR, UFSR).
fn cause(cfsr: u32) -> &'static str {
    if cfsr & 0xff != 0 {
        "memory-protection fault"
    } else if cfsr & 0xff00 != 0 {
        "bus fault"
    } else if cfsr >> 16 != 0 {
        "usage fault"
    } else {
        "hard fault"
    }
}

/// Logs the fault (see the module docs) and halts the board with a failure.
extern "C" fn hard_fault(sp: u32) -> ! {
    // SAFETY: a read of the CFSR, which only this handler looks at.
    let cfsr = unsafe { (*SCB::PTR).cfsr.read() };
    let (bottom, top) = stack_bounds();
    let frame_bytes = core::mem::size_of::<ExceptionFrame>() as u32;
    if !crate::PANICKED.swap(true, Ordering::Relaxed) {
        if sp < bottom {
            defmt::error!(
                "firmware stack overflow: sp {=u32:#010x} below the stack's bottom {=u32:#010x} ({=str}, cfsr {=u32:#010x})",
                sp,
                bottom,
                cause(cfsr),
                cfsr
            );
        } else if sp <= top - frame_bytes {
            // SAFETY: the frame lies within the stack, where the core stacked it.
            let frame = unsafe { &*(sp as *const ExceptionFrame) };
            defmt::error!(
                "firmware hard fault: pc {=u32:#010x} lr {=u32:#010x} xpsr {=u32:#010x} ({=str}, cfsr {=u32:#010x})",
                frame.pc(),
                frame.lr(),
                frame.xpsr(),
                cause(cfsr),
                cfsr
            );
        } else {
            defmt::error!(
                "firmware hard fault: sp {=u32:#010x} above the stack's top {=u32:#010x} ({=str}, cfsr {=u32:#010x})",
                sp,
                top,
                cause(cfsr),
                cfsr
            );
        }
    }
    crate::board::halt(false)
}
