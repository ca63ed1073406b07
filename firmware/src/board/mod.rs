//! The board layer: what the application needs from a board, and the two boards.
//!
//! The application ([`crate::app`]) is generic over four parts:
//! - a [`FrameSource`] (the camera): announces a [`Session`], then hands out one
//!   `WIDTH x HEIGHT` gray frame (and depth, where the board has it) at a time;
//! - a [`Clock`]: a monotonic counter for per-stage costs and board time (SysTick under
//!   QEMU `-icount`, the DWT cycle counter on the STM32H743);
//! - a status output: an `embedded-hal` 1.0 [`OutputPin`](embedded_hal::digital::OutputPin),
//!   driven high while tracking and low while lost (an LED);
//! - a [`Link`] to the autopilot (a UART) with the producer end ([`TxProducer`]) of its
//!   transmit queue: the application queues whole MAVLink messages, the board's interrupt
//!   handler or DMA takes them out, so sending never holds up a frame.
//!
//! `embedded-hal` 1.0 has no camera, clock or queued-transmit trait, so those are defined
//! here; the status output is the standard digital output. Each board module (chosen by
//! cargo feature) provides `Board` (its parts), `init()` (configures the chip and returns
//! them, once) and `halt(ok)` (ends the run: a semihosting exit under QEMU, a parked core
//! with the LED showing the outcome on the STM32H743).

use core::cell::UnsafeCell;
use core::sync::atomic::{AtomicBool, Ordering};
use tracker_core::{PinholeCamera, Se3};

#[cfg(any(feature = "qemu-mps2-an500", feature = "qemu-mps3-an547"))]
mod qemu;
#[cfg(any(feature = "qemu-mps2-an500", feature = "qemu-mps3-an547"))]
pub use qemu::{halt, init, Board, NAME};

/// The CAT's kernels on this board: the Helium backend on the Cortex-M55, the DSP
/// backend on the Cortex-M7 boards.
#[cfg(not(feature = "qemu-mps3-an547"))]
pub use cat_int8::kernels::dsp::Dsp as CatKernels;
/// The CAT's kernels on this board: the Helium backend on the Cortex-M55, the DSP
/// backend on the Cortex-M7 boards.
#[cfg(feature = "qemu-mps3-an547")]
pub use cat_int8::kernels::mve::Mve as CatKernels;

#[cfg(feature = "stm32h743")]
mod stm32h743;
#[cfg(feature = "stm32h743")]
pub use stm32h743::{halt, init, Board, NAME};

#[cfg(any(
    all(feature = "qemu-mps2-an500", feature = "stm32h743"),
    all(feature = "qemu-mps2-an500", feature = "qemu-mps3-an547"),
    all(feature = "qemu-mps3-an547", feature = "stm32h743")
))]
compile_error!("choose one board: build the others with `--no-default-features`");
#[cfg(not(any(
    feature = "qemu-mps2-an500",
    feature = "qemu-mps3-an547",
    feature = "stm32h743"
)))]
compile_error!(
    "choose a board: feature `qemu-mps2-an500` (default), `qemu-mps3-an547` or `stm32h743`"
);

/// Frame width (the micro CAT's input width).
pub const WIDTH: usize = 128;
/// Frame height (the micro CAT's input height).
pub const HEIGHT: usize = 96;
/// Pixels of one frame.
pub const PIXELS: usize = WIDTH * HEIGHT;

/// What the application runs on the frames.
#[derive(Clone, Copy, Debug, PartialEq, Eq, defmt::Format)]
pub struct Mode {
    /// Re-illuminate each frame with the int8 CAT before tracking.
    pub cat: bool,
    /// Relocalize against the map embedded in the image (else visual odometry, which needs
    /// depth).
    pub reloc: bool,
    /// Estimate an affine brightness change per frame in the tracker (`align.affine` of
    /// the board's preset), on the CAT's output when the CAT runs.
    pub affine: bool,
}

/// What a frame source announces before its first frame.
#[derive(Clone, Copy, Debug)]
pub struct Session {
    /// Pinhole intrinsics of the `WIDTH x HEIGHT` frames (a map must have been built with
    /// the same camera).
    pub camera: PinholeCamera,
    /// Camera-to-world pose of the first frame; `None` starts at the map's first keyframe
    /// (relocalization) or at the identity (VO).
    pub initial: Option<Se3>,
    /// What to run.
    pub mode: Mode,
    /// Number of frames, or `None` for a camera that runs until power-off.
    pub frames: Option<u32>,
}

/// One frame, borrowed from the source until the next call.
pub struct FrameRef<'a> {
    /// `WIDTH * HEIGHT` gray bytes, row-major.
    pub gray: &'a [u8; PIXELS],
    /// Metric depth per pixel (metres) where the board has a depth sensor.
    pub depth: Option<&'a [f32; PIXELS]>,
}

/// A camera: a session, then frames.
pub trait FrameSource {
    /// Why a frame could not be had (reported over the log).
    type Error: defmt::Format;

    /// The session's camera, start pose, mode and length; called once, first.
    fn session(&mut self) -> Result<Session, Self::Error>;

    /// Waits for the next frame and lends it until the next call.
    fn next_frame(&mut self) -> Result<FrameRef<'_>, Self::Error>;

    /// Whether `error` is transient (a dropped or damaged frame; the next one may be
    /// fine): the application skips the frame, counts it, and halts only after
    /// [`crate::app::MAX_CAMERA_ERRORS_IN_A_ROW`] in a row. Fatal by default.
    fn is_transient(_error: &Self::Error) -> bool {
        false
    }
}

/// A monotonic counter for per-stage costs and board time.
pub trait Clock {
    /// Counts per second of board time.
    const HZ: u64;

    /// Counts since the board started; never wraps within a run.
    fn now(&mut self) -> u64;
}

/// Bytes of the transmit queue to the autopilot (a power of two): about five frames of
/// messages, 50 ms of a 921 600 baud link.
pub const TX_BYTES: usize = 2048;
/// The transmit queue.
pub type TxQueue = firmware_link::TxQueue<TX_BYTES>;
/// The application's end of the transmit queue.
pub type TxProducer = firmware_link::Producer<'static, TX_BYTES>;
/// The driver's end of the transmit queue.
pub type TxConsumer = firmware_link::Consumer<'static, TX_BYTES>;

/// The serial link to the autopilot, fed from the transmit queue.
pub trait Link {
    /// Starts sending the queued bytes if the link is idle, and returns at once: the rest
    /// goes out from the UART's interrupt or DMA completion, one queued run after another.
    fn kick(&mut self);
}

/// A statically allocated value handed out at most once, as `&'static mut`: the way a
/// board hands out buffers too large for the stack.
pub struct Once<T> {
    taken: AtomicBool,
    value: UnsafeCell<T>,
}

// SAFETY: the value is only reachable through the one `&'static mut` that `take` hands
// out (guarded by the atomic flag), so sharing the `Once` across contexts is sound.
unsafe impl<T: Send> Sync for Once<T> {}

impl<T> Once<T> {
    /// A value to be taken later.
    pub const fn new(value: T) -> Once<T> {
        Once {
            taken: AtomicBool::new(false),
            value: UnsafeCell::new(value),
        }
    }

    /// The value, the first time; `None` after.
    // A `&mut` out of a `&` is the point: the flag makes it the only one ever handed out.
    #[allow(clippy::mut_from_ref)]
    pub fn take(&'static self) -> Option<&'static mut T> {
        if self.taken.swap(true, Ordering::AcqRel) {
            None
        } else {
            // SAFETY: the flag was clear, so no other reference to the value exists, and
            // it is set now, so none will be made again.
            Some(unsafe { &mut *self.value.get() })
        }
    }
}
