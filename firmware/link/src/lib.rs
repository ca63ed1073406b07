//! `firmware-link`: the board as an autopilot's localization sensor. Everything between
//! the tracker's result and the UART that does not depend on the board: `no_std`, no heap,
//! tested on the host.
//!
//! - [`frames`]: the tracker's camera-to-map pose as the vehicle's body-to-local pose in the
//!   autopilot's frames (FRD or NED), the camera mounting, and the pose covariance from the
//!   solver's Hessian;
//! - [`quality`]: `ODOMETRY.quality` from the tracker's quality statistics;
//! - [`resets`]: `reset_counter`, incremented on recoveries and keyframe-map jumps;
//! - [`output`]: the MAVLink 2 messages (`HEARTBEAT` at 1 Hz of board time, `ODOMETRY` and
//!   optionally `VISION_POSITION_ESTIMATE` per tracked frame, nothing for a lost frame);
//! - [`queue`]: the transmit ring between the application and the UART driver, which takes
//!   a message whole or drops and counts it.
//!
//! The messages are built with the `mavlink` crate (re-exported as [`mavlink`]), so the
//! host tests decode them with the same definitions.
#![no_std]
#![forbid(unsafe_op_in_unsafe_fn)]
#![deny(missing_docs)]
#![allow(clippy::needless_range_loop)]

pub use mavlink;

pub mod frames;
pub mod output;
pub mod quality;
pub mod queue;
pub mod resets;

pub use frames::{LocalFrame, Mounting};
pub use output::{Config, Counts, FrameMessages, Output};
pub use queue::{Consumer, Full, Producer, TxQueue};
