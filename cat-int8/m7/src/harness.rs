//! The parts of the Cortex-M kernel programs (`cat-int8/m7` and
//! `cat-int8/m55`, which includes this file) that do not depend on the
//! core: instruction counting by SysTick under QEMU's `-icount`, stack
//! painting, and the run that checks every backend against the reference on
//! the conformance layers and the shipped micro model and prints its
//! per-stage instruction counts (the output lines are listed in each
//! program's `main.rs`).

use crate::layers;
use cat_int8::kernels::{ConvLayer, Kernels, NormLayer};
use cat_int8::{run_with, Model, UNetConfig};
use core::cell::Cell;
use core::sync::atomic::{AtomicU32, Ordering};
use cortex_m::peripheral::syst::SystClkSource;
use cortex_m_rt::exception;
use cortex_m_semihosting::{debug, hprintln};

/// The configuration of the shipped micro CAT.
const CONFIG: UNetConfig = UNetConfig::micro();
const ARENA: usize = match cat_int8::plan::arena_bytes(&CONFIG) {
    Ok(n) => n,
    Err(_) => panic!("the micro configuration has an arena plan"),
};
static mut CAT_ARENA: [u8; ARENA] = [0; ARENA];
static mut IMAGE: [u8; CONFIG.input_len()] = [0; CONFIG.input_len()];
static mut EXPECTED: [u8; CONFIG.output_len()] = [0; CONFIG.output_len()];
static mut OUTPUT: [u8; CONFIG.output_len()] = [0; CONFIG.output_len()];

/// SysTick wrap-arounds (the counter is 24 bits).
static WRAPS: AtomicU32 = AtomicU32::new(0);
const RELOAD: u32 = 0x00ff_ffff;

#[exception]
fn SysTick() {
    WRAPS.fetch_add(1, Ordering::Relaxed);
}

/// SysTick counts since start.
fn ticks() -> u64 {
    loop {
        let w = WRAPS.load(Ordering::Relaxed);
        let v = cortex_m::peripheral::SYST::get_current();
        if WRAPS.load(Ordering::Relaxed) == w {
            return w as u64 * (RELOAD as u64 + 1) + (RELOAD - v) as u64;
        }
    }
}

/// Instructions executed in a 2-instruction calibration loop.
const CALIBRATION: u64 = 1_000_000;

/// Ticks of [`CALIBRATION`] instructions.
fn calibrate() -> u64 {
    let start = ticks();
    let mut n: u32 = (CALIBRATION / 2) as u32;
    // SAFETY: a register-only countdown loop; no memory is touched.
    unsafe {
        core::arch::asm!("1:", "subs {0}, {0}, #1", "bne 1b", inout(reg) n);
    }
    let _ = n;
    ticks() - start
}

pub fn fail(msg: &dyn core::fmt::Display) -> ! {
    hprintln!("error: {}", msg);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}

/// Bytes of stack below `main`'s frame painted to find how much an inference uses.
const PAINTED: usize = 192 * 1024;
const PAINT: u32 = 0x5A5A_A5A5;

/// Fills the `PAINTED` bytes below `top` (under the caller's stack pointer) with `PAINT`.
#[inline(never)]
fn paint_stack(top: usize) {
    for at in (top - PAINTED..top).step_by(4) {
        // SAFETY: the words below the stack pointer are free stack (no heap, one thread;
        // an interrupt pushes below the stack pointer while this code waits) and the
        // painted range lies inside RAM (4 MiB above a few hundred KiB of statics).
        unsafe { core::ptr::write_volatile(at as *mut u32, PAINT) };
    }
}

/// Bytes below `top` down to the deepest word that is no longer `PAINT`.
#[inline(never)]
fn stack_used(top: usize) -> usize {
    let deepest = (top - PAINTED..top)
        .step_by(4)
        // SAFETY: reads of the free stack words painted by `paint_stack`.
        .find(|&at| unsafe { core::ptr::read_volatile(at as *const u32) } != PAINT)
        .unwrap_or(top);
    top - deepest
}

/// Most kernel calls per inference recorded.
const CALLS: usize = 2 * cat_int8::config::MAX_STAGES;

/// A backend that records the SysTick count of every call.
struct Timed<'k> {
    inner: &'k dyn Kernels,
    calls: Cell<usize>,
    log: [Cell<u64>; CALLS],
}

impl<'k> Timed<'k> {
    fn new(inner: &'k dyn Kernels) -> Self {
        Timed {
            inner,
            calls: Cell::new(0),
            log: [const { Cell::new(0) }; CALLS],
        }
    }

    fn time<T>(&self, f: impl FnOnce() -> T) -> T {
        let t0 = ticks();
        let r = f();
        let i = self.calls.get();
        if i < CALLS {
            self.log[i].set(ticks() - t0);
        }
        self.calls.set(i + 1);
        r
    }
}

impl Kernels for Timed<'_> {
    fn conv(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        self.time(|| self.inner.conv(layer, input, output))
    }

    fn conv_transposed(&self, layer: &ConvLayer<'_>, input: &[u8], output: &mut [u8]) -> u64 {
        self.time(|| self.inner.conv_transposed(layer, input, output))
    }

    fn norm_act(&self, layer: &NormLayer<'_>, data: &mut [u8]) -> u64 {
        self.time(|| self.inner.norm_act(layer, data))
    }
}

/// A smooth test frame with some texture (no floating point).
fn test_frame(image: &mut [u8]) {
    let w = CONFIG.width as usize;
    let mut state = 0x1234_5678u32;
    for (i, p) in image.iter_mut().enumerate() {
        let (y, x) = ((i / w) as u32, (i % w) as u32);
        state ^= state << 13;
        state ^= state >> 17;
        state ^= state << 5;
        *p = (((x * 3 + y * 2) ^ (x * y / 7)) as u8).wrapping_add((state >> 29) as u8);
    }
}

/// Runs the program: `asm_check` is the check of the core's inline
/// assembly against its portable definitions (comparisons made, or the name
/// of the first that differs), `checked` the backends run on the
/// conformance layers, `all` those run on the micro model (the reference
/// first), `model` the micro CAT's blob.
pub fn run(
    asm_check: Result<usize, &'static str>,
    checked: &[(&str, &dyn Kernels)],
    all: &[(&str, &dyn Kernels)],
    model: &[u8],
) -> ! {
    let mut core =
        cortex_m::Peripherals::take().unwrap_or_else(|| fail(&"peripherals taken twice"));
    core.SYST.set_clock_source(SystClkSource::Core);
    core.SYST.set_reload(RELOAD);
    core.SYST.clear_current();
    core.SYST.enable_interrupt();
    core.SYST.enable_counter();
    // The counter reads 0 until its first reload.
    while cortex_m::peripheral::SYST::get_current() == 0 {}
    let cal = calibrate();
    hprintln!("calibrate {} instructions {} ticks", CALIBRATION, cal);
    let instructions = |t: u64| t * CALIBRATION / cal;

    match asm_check {
        Ok(n) => hprintln!("instructions {} ok", n),
        Err(e) => fail(&format_args!("mismatch: {} differs from its definition", e)),
    }
    for &(name, k) in checked {
        match layers::check(k) {
            Ok(n) => hprintln!("conformance {} {} layers ok", name, n),
            Err(e) => fail(&format_args!("mismatch {}: {}", name, e)),
        }
    }

    let model =
        Model::parse(model).unwrap_or_else(|e| fail(&format_args!("model blob rejected: {}", e)));
    // SAFETY: `main` runs once and these statics are only borrowed here.
    let (arena, image, expected, output) = unsafe {
        (
            &mut *core::ptr::addr_of_mut!(CAT_ARENA),
            &mut *core::ptr::addr_of_mut!(IMAGE),
            &mut *core::ptr::addr_of_mut!(EXPECTED),
            &mut *core::ptr::addr_of_mut!(OUTPUT),
        )
    };
    test_frame(image);
    let mut reference_stats = None;
    for &(name, k) in all {
        let timed = Timed::new(k);
        // The painted range starts below this frame and the helpers' own frames.
        let top = cortex_m::register::msp::read() as usize - 256;
        paint_stack(top);
        let t0 = ticks();
        let stats = run_with(&timed, &model, image, output, arena)
            .unwrap_or_else(|e| fail(&format_args!("run: {}", e)));
        let total = ticks() - t0;
        let stack = stack_used(top);
        match reference_stats {
            None => {
                expected.copy_from_slice(output);
                reference_stats = Some(stats);
            }
            Some(r) => {
                if output != expected || stats != r {
                    fail(&format_args!(
                        "mismatch {}: micro model output differs",
                        name
                    ));
                }
            }
        }
        hprintln!("model {} {:08x} ok", name, cat_int8::crc32(output));
        let mut call = 0;
        for (s, shape) in model.plan().shapes().stages().iter().enumerate() {
            let norm = if shape.norm.is_some() {
                call += 1;
                instructions(timed.log[call - 1].get())
            } else {
                0
            };
            call += 1;
            let conv = instructions(timed.log[call - 1].get());
            hprintln!(
                "stage {} {} {:?} {}x{}x{} -> {}x{}x{} k{}x{} macs {} norm {} conv {}",
                name,
                s,
                shape.kind,
                shape.in_channels,
                shape.in_height,
                shape.in_width,
                shape.out_channels,
                shape.out_height,
                shape.out_width,
                shape.kernel.0,
                shape.kernel.1,
                shape.macs(),
                norm,
                conv
            );
        }
        hprintln!(
            "total {} {} instructions {} macs",
            name,
            instructions(total),
            stats.macs
        );
        hprintln!("stack {} {}", name, stack);
    }
    hprintln!("done");
    debug::exit(debug::EXIT_SUCCESS);
    loop {
        cortex_m::asm::wfi();
    }
}

#[panic_handler]
fn panic(info: &core::panic::PanicInfo) -> ! {
    hprintln!("panic: {}", info);
    debug::exit(debug::EXIT_FAILURE);
    loop {
        cortex_m::asm::wfi();
    }
}
