//! The autopilot link in the application: `firmware-link`'s MAVLink messages queued for
//! each tracked frame and each second of board time, the board's [`Link`] kicked after
//! each, and their timing in the log.
//!
//! # Configuration
//! [`MOUNTING`] says how the camera sits on the vehicle and how the map lies in the
//! autopilot's frame (the default: a forward-looking camera, the map made from the camera
//! at its origin, poses in local FRD); the cargo feature `vision-position-estimate` adds a
//! `VISION_POSITION_ESTIMATE` to each `ODOMETRY`. The rest is `firmware_link::Config::DEFAULT`
//! (system 1, component 197) with the tracker preset's quality thresholds.
//!
//! # Log (defmt, `info` level)
//! - `heartbeat <board time, µs> <queued|dropped>` for each `HEARTBEAT`;
//! - `odometry <i> <quality> <reset_counter> <queued|dropped>` for each tracked frame (a
//!   lost frame sends nothing and logs nothing here);
//! - `sent <i> <ticks>`: clock counts from frame `i`'s capture to the hand-over of its
//!   `ODOMETRY`'s last byte to the UART, logged as soon as the application sees it (at
//!   once under QEMU, whose UART takes bytes instantly; by the next frame on hardware);
//!   `unsent <i>` when the next frame's `ODOMETRY` was queued first (a stalled link);
//! - `link done <heartbeats> <odometry> <vision_position_estimates> <dropped> <bytes>` at
//!   the end of a finite session: messages queued by kind, messages dropped because the
//!   queue was full, bytes handed to the UART.

use crate::board::{Clock, Link, TxProducer, TX_BYTES};
use firmware_link::{Config, Mounting, Output};
use tracker_core::vo::QualityConfig;
use tracker_core::{Se3, TrackResult};

/// How the camera is mounted and the map placed: edit for the vehicle (see
/// `firmware_link::frames` for the frames and the README's drone section).
pub const MOUNTING: Mounting = Mounting::FORWARD;

/// An `ODOMETRY` whose hand-over time is not known yet.
#[derive(Clone, Copy)]
struct Pending {
    frame: u32,
    capture: u64,
    end: u32,
}

/// The link's state over a session.
pub struct Mav<L: Link> {
    out: Output<'static, TX_BYTES>,
    link: L,
    pending: Option<Pending>,
}

fn outcome<T, E>(r: &Result<T, E>) -> &'static str {
    if r.is_ok() {
        "queued"
    } else {
        "dropped"
    }
}

impl<L: Link> Mav<L> {
    /// The link over `link`, queueing into `tx`, for a tracker with thresholds `quality`
    /// and a board clock of `hz` counts per second.
    pub fn new(link: L, tx: TxProducer, quality: QualityConfig, hz: u64) -> Self {
        let mut cfg = Config::DEFAULT;
        cfg.mounting = MOUNTING;
        cfg.quality = quality;
        cfg.vision_position_estimate = cfg!(feature = "vision-position-estimate");
        Mav {
            out: Output::new(cfg, tx, hz),
            link,
            pending: None,
        }
    }

    /// Logs the pending frame's capture-to-sent time once its `ODOMETRY` is out.
    fn report_sent(&mut self) {
        if let Some(p) = self.pending {
            let q = self.out.queue();
            if q.has_sent(p.end) {
                let (_, stamp) = q.sent();
                defmt::info!(
                    "sent {=u32} {=u32}",
                    p.frame,
                    stamp.wrapping_sub(p.capture as u32)
                );
                self.pending = None;
            }
        }
    }

    /// Between frames: queues a `HEARTBEAT` if one is due at clock count `now`.
    pub fn tick(&mut self, now: u64) {
        self.report_sent();
        if let Some(sent) = self.out.heartbeat(now) {
            self.link.kick();
            defmt::info!(
                "heartbeat {=u64} {=str}",
                self.out.micros(now),
                outcome(&sent)
            );
        }
    }

    /// After tracking frame `i` (captured at clock count `capture`; aligned against the
    /// keyframe at `reference`, map keyframe `keyframe`): queues its messages and starts
    /// the link. Returns the clock count when that was done (before its log lines).
    pub fn frame<C: Clock>(
        &mut self,
        clock: &mut C,
        i: u32,
        capture: u64,
        result: &TrackResult,
        reference: Option<Se3>,
        keyframe: Option<usize>,
    ) -> u64 {
        let messages = self.out.frame(capture, result, reference, keyframe);
        self.link.kick();
        let done = clock.now();
        if let Some(m) = messages {
            defmt::info!(
                "odometry {=u32} {=i8} {=u8} {=str}",
                i,
                m.quality,
                m.reset_counter,
                outcome(&m.odometry)
            );
            if let Some(v) = m.vision_position_estimate {
                defmt::info!("vision_position_estimate {=u32} {=str}", i, outcome(&v));
            }
            if let Ok(end) = m.odometry {
                if let Some(p) = self.pending.replace(Pending {
                    frame: i,
                    capture,
                    end,
                }) {
                    defmt::info!("unsent {=u32}", p.frame);
                }
            }
        }
        self.report_sent();
        done
    }

    /// At the end of a finite session: lets the link empty the queue (for at most a tenth
    /// of a second of board time) and logs the totals.
    pub fn finish<C: Clock>(&mut self, clock: &mut C) {
        let until = clock.now() + C::HZ / 10;
        while self.out.queue().queued() > 0 && clock.now() < until {
            self.link.kick();
        }
        self.report_sent();
        let c = self.out.counts();
        let q = self.out.queue();
        defmt::info!(
            "link done {=u32} {=u32} {=u32} {=u32} {=u32}",
            c.heartbeats,
            c.odometry,
            c.vision_position_estimates,
            q.dropped(),
            q.sent().0
        );
    }
}
